"""A multirotor from its physical description: mass, inertia, rotors or wrench limits.

One validated path from physical parameters to :class:`QuadParams`, shared by
:class:`psta.Vehicle` (the public API) and a scenario file's ``[vehicle]``
table.  Frames: body FLU (x forward, y left, z up); units SI.  Errors are
:class:`~psta.core.errors.ValidationError` (a ``ValueError``; ``PhysicalError``, its
name here, is the same class) naming the field, the value and what is allowed; callers
restate where the field came from.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from psta.core.constants import GRAVITY_M_S2
from psta.core.errors import ValidationError, closest
from psta.vehicles.presets import RotorSet, params_of, validated_numbers
from psta.vehicles.rotors import LAYOUTS
from psta.vehicles.validity import WHERE, PhysicalError, inertia_matrix, number

if TYPE_CHECKING:
    from psta.vehicles.quadrotor import QuadParams

__all__ = ["PhysicalError", "Rotor", "inertia_matrix", "physical_numbers", "physical_params",
           "rotor_list"]

MAX_ROTORS = 64  #: rotors of a physical description


class Rotor(NamedTuple):
    """One rotor, body FLU, SI units."""

    position_m: Sequence[float]  #: (x, y) or (x, y, z) in the body frame, m (z is unused)
    direction: float  #: +1 counter-clockwise seen from above, -1 clockwise
    kf: float  #: thrust coefficient, N/(rad/s)^2: thrust kf Omega^2 along body z
    km: float  #: moment-to-thrust ratio, m: reaction moment -direction km kf Omega^2 about z


def rotor_list(rotors, arm_m=None, kf=None, km=None) -> tuple[Rotor, ...]:
    """The rotors of a layout preset (``quad+``, ``quadx``, ``hexa``) or of a list, checked.

    A list holds :class:`Rotor` s, ``(position, direction, kf, km)`` tuples or
    dicts with those keys.  The layout must make thrust and all three moments
    (rank 4 allocation).
    """
    if isinstance(rotors, str):
        if rotors not in LAYOUTS:
            raise ValidationError(WHERE, "rotors", rotors,
                                  f"one of {sorted(LAYOUTS)} or a list of rotors",
                                  closest(rotors, LAYOUTS))
        arm = number("arm_m", arm_m)
        kf_, km_ = number("kf", kf), number("km", km)
        pos, dirs = LAYOUTS[rotors]
        return tuple(Rotor(tuple(arm * p), d, kf_, km_) for p, d in zip(pos, dirs, strict=True))
    if not isinstance(rotors, list | tuple) or len(rotors) > MAX_ROTORS:
        raise ValidationError(WHERE, "rotors", rotors, f"one of {sorted(LAYOUTS)} or a list of "
                              f"at most {MAX_ROTORS} rotors")
    out = []
    for i, r in enumerate(rotors):
        try:
            r = Rotor(**r) if isinstance(r, dict) else r if isinstance(r, Rotor) else Rotor(*r)
        except TypeError:
            raise ValidationError(WHERE, f"rotors[{i}]", r,
                                  "position_m, direction, kf, km") from None
        pos = np.asarray(r.position_m, dtype=float) if np.ndim(r.position_m) == 1 else None
        if pos is None or len(pos) not in (2, 3) or not np.all(np.isfinite(pos)):
            raise ValidationError(WHERE, f"rotors[{i}].position_m", r.position_m,
                                  "(x, y) or (x, y, z), m")
        if isinstance(r.direction, bool) or r.direction not in (1, -1, 1.0, -1.0):
            raise ValidationError(WHERE, f"rotors[{i}].direction", r.direction,
                                  "+1 (ccw) or -1 (cw)")
        number(f"rotors[{i}].kf", r.kf)
        number(f"rotors[{i}].km", r.km)
        out.append(r)
    if len(out) < 4:
        raise ValidationError(WHERE, "rotors", len(out),
                              "at least 4 rotors (thrust and three moments)")
    A = np.stack([np.ones(len(out)), [r.position_m[1] for r in out],
                  [-r.position_m[0] for r in out], [-r.direction * r.km for r in out]])
    if np.linalg.matrix_rank(A) < 4:
        raise ValidationError(WHERE, "rotors", [tuple(r.position_m) for r in out],
                              "a layout that can make thrust and all three moments (rank 4)")
    return tuple(out)


def physical_params(*args, **kwargs) -> tuple[QuadParams, tuple[Rotor, ...]]:
    """``(QuadParams, rotors)`` from a physical description (:func:`physical_numbers`)."""
    numbers, rotors = physical_numbers(*args, **kwargs)
    return params_of(numbers), rotors


def physical_numbers(mass_kg, inertia_kgm2, *, rotors=None, arm_m=None, kf=None, km=None,
                     rotor_speed_max_rad_s=None, motor_time_constant_s=0.0, thrust_max_N=None,
                     thrust_min_N=None, moment_max_Nm=None, drag_Ns_per_m=0.0,
                     gravity_m_s2=GRAVITY_M_S2) -> tuple[dict[str, np.ndarray], tuple[Rotor, ...]]:
    """``(QuadParams' fields as NumPy arrays, rotors)`` from a physical description
    (:class:`psta.Vehicle`'s fields), validated; NumPy only.

    With rotors the thrust and moment limits default to the rotors' authority
    (:func:`psta.vehicles.presets.validated_numbers`) and the thrust floor to 0;
    without rotors (a wrench actuator) ``thrust_max_N`` and ``moment_max_Nm``
    are required and the floor defaults to ``-thrust_max_N``.
    """
    taus = np.asarray(motor_time_constant_s, float) if np.ndim(motor_time_constant_s) <= 1 \
        else np.full(3, np.nan)
    if taus.size not in (1, 2) or np.any(~np.isfinite(taus)) or np.any(taus < 0):
        raise ValidationError(WHERE, "motor_time_constant_s", motor_time_constant_s,
                              "a number >= 0 (s) or (speeding up, slowing down)")
    taus = np.broadcast_to(taus, (2,))
    drag = number("drag_Ns_per_m", drag_Ns_per_m, strict=False)
    # mass, inertia, gravity, thrust range: checked by validated_numbers (psta.vehicles.validity)
    kw: dict[str, Any] = dict(mass=mass_kg, J=inertia_kgm2, g=gravity_m_s2, drag=drag)
    if thrust_max_N is not None:
        kw["thrust_max"] = number("thrust_max_N", thrust_max_N, allow_inf=True)
    if moment_max_Nm is not None:
        mm = np.asarray(moment_max_Nm, float)
        if mm.size not in (1, 3) or np.any(~(mm > 0)):
            raise ValidationError(WHERE, "moment_max_Nm", moment_max_Nm,
                                  "numbers > 0 (N m), one or per axis")
        kw["moment_max"] = np.broadcast_to(mm.reshape(-1), (3,))
    if thrust_min_N is not None:
        tmin = number("thrust_min_N", thrust_min_N, low=-np.inf, strict=False)
    if rotors is None:
        if thrust_max_N is None or moment_max_Nm is None:
            raise ValidationError(WHERE, "rotors", None, "a layout ('quad+', 'quadx', 'hexa') or "
                                  "a list of rotors; or thrust_max_N and moment_max_Nm for a "
                                  "wrench actuator")
        kw["thrust_min"] = -float(kw["thrust_max"]) if thrust_min_N is None else tmin
        return validated_numbers(**kw), ()
    rl = rotor_list(rotors, arm_m, kf, km)
    speed = number("rotor_speed_max_rad_s", rotor_speed_max_rad_s)
    rs = RotorSet(np.array([r.position_m[:2] for r in rl], float),
                  np.array([r.direction for r in rl], float), np.array([r.kf for r in rl], float),
                  np.array([r.km for r in rl], float), speed, float(taus[0]), float(taus[1]))
    kw["thrust_min"] = 0.0 if thrust_min_N is None else tmin
    return validated_numbers(**kw, actuator="rotors", rotors=rs), rl
