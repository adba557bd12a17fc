"""A multirotor from its physical description: mass, inertia, rotors or wrench limits.

One validated path from physical parameters to :class:`QuadParams`, shared by
:class:`psta.Vehicle` (the public API) and a scenario file's ``[vehicle]``
table.  Frames: body FLU (x forward, y left, z up); units SI.  Errors are
:class:`PhysicalError` (a ``ValueError``) naming the field, the value and what
is allowed; callers prefix where the field came from.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from psta._jax import in_x64
from psta.vehicles.presets import RotorSet, quad_params
from psta.vehicles.quadrotor import QuadParams
from psta.vehicles.rotors import LAYOUTS


class Rotor(NamedTuple):
    """One rotor, body FLU, SI units."""

    position_m: Sequence[float]  #: (x, y) or (x, y, z) in the body frame, m (z is unused)
    direction: float  #: +1 counter-clockwise seen from above, -1 clockwise
    kf: float  #: thrust coefficient, N/(rad/s)^2: thrust kf Omega^2 along body z
    km: float  #: moment-to-thrust ratio, m: reaction moment -direction km kf Omega^2 about z


class PhysicalError(ValueError):
    """A bad physical parameter: ``field``, ``value`` and what is ``allowed``."""

    def __init__(self, field: str, value, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"field '{field}': {value!r}; allowed: {allowed}")


def _positive(field: str, value, allow_inf: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise PhysicalError(field, value, "a number > 0") from None
    if not x > 0 or (np.isinf(x) and not allow_inf) or np.isnan(x):
        raise PhysicalError(field, value, "a finite number > 0" if not allow_inf else
                            "a number > 0")
    return x


def inertia_matrix(value) -> np.ndarray:
    """The 3 x 3 inertia (kg m^2) from 3 principal moments or a matrix, checked SPD."""
    try:
        J = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PhysicalError("inertia_kgm2", value, "3 principal moments or a 3 x 3 matrix, "
                            "kg m^2") from None
    if J.shape not in ((3,), (3, 3)):
        raise PhysicalError("inertia_kgm2", value, "3 principal moments or a 3 x 3 matrix")
    Jm = np.diag(J) if J.shape == (3,) else J
    if not (np.all(np.isfinite(Jm)) and np.allclose(Jm, Jm.T)
            and np.all(np.linalg.eigvalsh(0.5 * (Jm + Jm.T)) > 0)):
        raise PhysicalError("inertia_kgm2", J.tolist(), "a symmetric positive-definite inertia")
    return Jm


def rotor_list(rotors, arm_m=None, kf=None, km=None) -> tuple[Rotor, ...]:
    """The rotors of a layout preset (``quad+``, ``quadx``, ``hexa``) or of a list, checked.

    A list holds :class:`Rotor` s, ``(position, direction, kf, km)`` tuples or
    dicts with those keys.  The layout must make thrust and all three moments
    (rank 4 allocation).
    """
    if isinstance(rotors, str):
        if rotors not in LAYOUTS:
            raise PhysicalError("rotors", rotors, f"one of {sorted(LAYOUTS)} or a list of rotors")
        arm = _positive("arm_m", arm_m)
        kf_, km_ = _positive("kf", kf), _positive("km", km)
        pos, dirs = LAYOUTS[rotors]
        return tuple(Rotor(tuple(arm * p), d, kf_, km_) for p, d in zip(pos, dirs, strict=True))
    out = []
    for i, r in enumerate(rotors):
        try:
            r = Rotor(**r) if isinstance(r, dict) else r if isinstance(r, Rotor) else Rotor(*r)
        except TypeError:
            raise PhysicalError(f"rotors[{i}]", r, "position_m, direction, kf, km") from None
        pos = np.asarray(r.position_m, dtype=float) if np.ndim(r.position_m) == 1 else None
        if pos is None or len(pos) not in (2, 3) or not np.all(np.isfinite(pos)):
            raise PhysicalError(f"rotors[{i}].position_m", r.position_m, "(x, y) or (x, y, z), m")
        if r.direction not in (1, -1, 1.0, -1.0):
            raise PhysicalError(f"rotors[{i}].direction", r.direction, "+1 (ccw) or -1 (cw)")
        _positive(f"rotors[{i}].kf", r.kf)
        _positive(f"rotors[{i}].km", r.km)
        out.append(r)
    if len(out) < 4:
        raise PhysicalError("rotors", len(out), "at least 4 rotors (thrust and three moments)")
    A = np.stack([np.ones(len(out)), [r.position_m[1] for r in out],
                  [-r.position_m[0] for r in out], [-r.direction * r.km for r in out]])
    if np.linalg.matrix_rank(A) < 4:
        raise PhysicalError("rotors", [tuple(r.position_m) for r in out],
                            "a layout that can make thrust and all three moments (rank 4)")
    return tuple(out)


@in_x64
def physical_params(mass_kg, inertia_kgm2, *, rotors=None, arm_m=None, kf=None, km=None,
                    rotor_speed_max_rad_s=None, motor_time_constant_s=0.0, thrust_max_N=None,
                    thrust_min_N=None, moment_max_Nm=None, drag_Ns_per_m=0.0,
                    gravity_m_s2=9.81) -> tuple[QuadParams, tuple[Rotor, ...]]:
    """``(QuadParams, rotors)`` from a physical description (:class:`psta.Vehicle`'s fields).

    With rotors the thrust and moment limits default to the rotors' authority
    (:func:`psta.vehicles.presets.quad_params`) and the thrust floor to 0;
    without rotors (a wrench actuator) ``thrust_max_N`` and ``moment_max_Nm``
    are required and the floor defaults to ``-thrust_max_N``.
    """
    mass = _positive("mass_kg", mass_kg)
    J = inertia_matrix(inertia_kgm2)
    taus = np.asarray(motor_time_constant_s, float) if np.ndim(motor_time_constant_s) <= 1 \
        else np.full(3, np.nan)
    if taus.size not in (1, 2) or np.any(~np.isfinite(taus)) or np.any(taus < 0):
        raise PhysicalError("motor_time_constant_s", motor_time_constant_s,
                            "a number >= 0 (s) or (speeding up, slowing down)")
    taus = np.broadcast_to(taus, (2,))
    try:
        drag = float(drag_Ns_per_m)
    except (TypeError, ValueError):
        drag = np.nan
    if not drag >= 0 or not np.isfinite(drag):
        raise PhysicalError("drag_Ns_per_m", drag_Ns_per_m, "a finite number >= 0 (N s/m)")
    kw: dict[str, Any] = dict(mass=mass, J=J, g=_positive("gravity_m_s2", gravity_m_s2),
                              drag=drag)
    if thrust_max_N is not None:
        kw["thrust_max"] = _positive("thrust_max_N", thrust_max_N, allow_inf=True)
    if moment_max_Nm is not None:
        mm = np.asarray(moment_max_Nm, float)
        if mm.size not in (1, 3) or np.any(~(mm > 0)):
            raise PhysicalError("moment_max_Nm", moment_max_Nm,
                                "numbers > 0 (N m), one or per axis")
        kw["moment_max"] = np.broadcast_to(mm.reshape(-1), (3,))
    if thrust_min_N is not None:
        tmin = float(thrust_min_N)
        if not np.isfinite(tmin) or tmin >= kw.get("thrust_max", np.inf):
            raise PhysicalError("thrust_min_N", thrust_min_N, "a finite number below thrust_max_N")
    if rotors is None:
        if thrust_max_N is None or moment_max_Nm is None:
            raise PhysicalError("rotors", None, "a layout ('quad+', 'quadx', 'hexa') or a list "
                                "of rotors; or thrust_max_N and moment_max_Nm for a wrench "
                                "actuator")
        kw["thrust_min"] = -float(kw["thrust_max"]) if thrust_min_N is None else tmin
        return quad_params(**kw), ()
    rl = rotor_list(rotors, arm_m, kf, km)
    speed = _positive("rotor_speed_max_rad_s", rotor_speed_max_rad_s)
    rs = RotorSet(np.array([r.position_m[:2] for r in rl], float),
                  np.array([r.direction for r in rl], float), np.array([r.kf for r in rl], float),
                  np.array([r.km for r in rl], float), speed, float(taus[0]), float(taus[1]))
    kw["thrust_min"] = 0.0 if thrust_min_N is None else tmin
    return quad_params(**kw, actuator="rotors", rotors=rs), rl
