"""Vehicle parameter sets and the validated constructor of :class:`QuadParams`.

Presets (facts: ``../shared/docs/reference-systems.md``):

``paper``
    the paper's numerical vehicle, m = 3.81 kg, J = 0.1 I kg m^2 (Section IV;
    this J is the value nonlinearquad's SMC *models*), with the platform's
    drag 0.85 N s/m and clamps ``|T| <= 40 N`` (symmetric, as on the
    platform) and ``|M_i| <= 2 N m``; wrench actuator (the platform has no
    mixer).
``platform``
    nonlinearquad's true plant: as ``paper`` with
    J = diag(0.060224, 0.122198, 0.132166) kg m^2.
``hummingbird``
    RotorS's hummingbird: 0.68 kg body + 4 x 0.009 kg rotors + 0.015 kg IMU
    = 0.731 kg, J = diag(0.007, 0.007, 0.012), "+" layout with 0.17 m arms,
    kf = 8.54858e-06 N/(rad/s)^2, km = 0.016 m, spin (-1, +1, -1, +1),
    838 rad/s, motor lag 0.0125 s up / 0.025 s down; no drag.  With rotors the thrust
    and moment limits default to the rotors' authority: ``4 kf Omega_max^2 = 24.0 N``,
    ``kf l Omega_max^2 = 1.02 N m`` (roll, pitch), ``2 kf km Omega_max^2 = 0.19 N m`` (yaw).
``crazyflie``
    a Crazyflie 2.1 with 2.1+ propellers (:mod:`psta.crazyflie.params`: identified
    ``drone_models`` cf2x_P250 mass, inertia, thrust curve, lag and drag; the firmware's
    arm, per-motor thrust range and yaw coefficient): X layout in the firmware's motor
    order, 0.0318 kg, thrust up to 4 x 0.12 N.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from psta.core.constants import GRAVITY_M_S2
from psta.core.errors import ValidationError, closest
from psta.laws.validation import check, check_choice
from psta.vehicles import validity
from psta.vehicles.rotors import allocation_matrix, plus_layout

if TYPE_CHECKING:
    from psta.vehicles.quadrotor import QuadParams


class RotorSpec(NamedTuple):
    """Rotor geometry and motor model of a "+" quadrotor."""

    arm_m: float  #: arm length, m
    directions: tuple  #: spin directions, RotorS order (+x, +y, -x, -y)
    kf: float  #: thrust coefficient, N/(rad/s)^2
    km: float  #: moment-to-thrust ratio, m
    speed_max: float  #: rad/s
    tau_up: float  #: s
    tau_down: float  #: s


HUMMINGBIRD_ROTORS = RotorSpec(0.17, (-1.0, 1.0, -1.0, 1.0), 8.54858e-06, 0.016, 838.0,
                               0.0125, 0.025)


class RotorSet(NamedTuple):
    """Any rotor geometry: ``n`` rotors with their own coefficients (body FLU, SI units)."""

    positions_m: np.ndarray  #: (n, 2) rotor positions x, y in the body frame, m
    directions: np.ndarray  #: (n,) spin directions, +1 counter-clockwise seen from above
    kf: np.ndarray  #: (n,) thrust coefficients, N/(rad/s)^2
    km: np.ndarray  #: (n,) moment-to-thrust ratios, m
    speed_max: float  #: rad/s, largest rotor speed
    tau_up: float  #: s, motor time constant speeding up (0: ideal)
    tau_down: float  #: s, slowing down


def rotor_set(spec) -> RotorSet:
    """A :class:`RotorSet` from a :class:`RotorSpec` (a "+" quadrotor) or a RotorSet."""
    if isinstance(spec, RotorSet):
        return spec
    n = len(spec.directions)
    return RotorSet(plus_layout(spec.arm_m), np.asarray(spec.directions, float),
                    np.full(n, spec.kf), np.full(n, spec.km), spec.speed_max, spec.tau_up,
                    spec.tau_down)


#: quad_params' names of the physical description's fields (psta.vehicles.validity)
PARAM_NAMES = {"mass_kg": "mass", "inertia_kgm2": "J", "thrust_min_N": "thrust_min",
               "thrust_max_N": "thrust_max", "gravity_m_s2": "g",
               "rotor_speed_max_rad_s": "rotor_speed_max"}


def quad_params(**kw) -> QuadParams:
    """Validated :class:`QuadParams` (:func:`validated_params`); errors name its arguments."""
    try:
        return validated_params(**kw)
    except ValidationError as exc:
        raise exc.renamed(PARAM_NAMES) from None


def validated_params(**kw) -> QuadParams:
    """:class:`QuadParams` (float64 JAX arrays) of :func:`validated_numbers` ``(**kw)``."""
    return params_of(validated_numbers(**kw))


def params_of(numbers: dict) -> QuadParams:
    """:class:`QuadParams` of float64 JAX arrays from :func:`validated_numbers`' dict."""
    from psta._jax import jax, x64  # here: validating a vehicle needs no JAX
    from psta.vehicles.quadrotor import QuadParams

    with x64():  # one transfer of every field: no per-field, per-shape copy program
        return QuadParams(**jax.device_put({k: np.asarray(v, np.float64)
                                            for k, v in numbers.items()}))


def validated_numbers(*, mass, J, g=GRAVITY_M_S2, drag=0.0, thrust_min=-np.inf, thrust_max=np.inf,
                      moment_max=np.inf, actuator="wrench",
                      rotors: RotorSpec | RotorSet | None = None) -> dict[str, np.ndarray]:
    """:class:`QuadParams`' fields as float64 NumPy arrays, checked by
    :mod:`psta.vehicles.validity`, the one validator of every vehicle (a physical inertia, a
    thrust range that can hold the weight, positive rotor coefficients); its
    :class:`~psta.core.errors.ValidationError` (a ``ValueError``) names the physical
    description's field (``mass_kg``, ``inertia_kgm2`` ...).

    ``J`` may be a 3-vector (principal moments) or a 3 x 3 matrix.
    """
    law = "vehicle"
    m = validity.number("mass_kg", mass)
    J = validity.inertia_matrix(J)
    check_choice(law, "actuator", actuator, ("wrench", "rotors"))
    if actuator == "rotors" and rotors is None:
        raise ValidationError(law, "rotors", None, "a RotorSpec or RotorSet with actuator = "
                              "'rotors'")
    tmin = validity.number("thrust_min_N", thrust_min, low=-np.inf, strict=False,
                           allow_inf=True)
    tmax = validity.number("thrust_max_N", thrust_max, allow_inf=True)
    mmax = np.broadcast_to(check(law, "moment_max", moment_max, low=0.0, strict=True,
                                 allow_inf=True), (3,))
    if actuator == "rotors":  # the rotors' own authority bounds what a clamp may allow
        rs = rotor_set(rotors)
        for i in range(len(rs.directions)):
            validity.number(f"rotors[{i}].kf", np.asarray(rs.kf)[i])
            validity.number(f"rotors[{i}].km", np.asarray(rs.km)[i])
        validity.number("rotor_speed_max_rad_s", rs.speed_max)
        A = allocation_matrix(rs.positions_m, rs.directions, 1.0, 1.0)
        A = A * np.asarray(rs.kf)[None, :]
        A[3] = -np.asarray(rs.directions) * np.asarray(rs.km) * np.asarray(rs.kf)
        w2 = float(rs.speed_max) ** 2
        tmax = min(float(tmax), float(A[0].sum()) * w2)
        mmax = np.minimum(mmax, 0.5 * np.abs(A[1:]).sum(axis=1) * w2)
        speed_max, tau_up, tau_down = rs.speed_max, rs.tau_up, rs.tau_down
        A_inv = np.linalg.inv(A) if A.shape[1] == 4 else np.linalg.pinv(A)  # n != 4: least squares
    else:  # a wrench actuator has no rotors: an identity "allocation", never used
        A, A_inv, speed_max, tau_up, tau_down = np.eye(4), np.eye(4), 1.0, 0.0, 0.0
    g = validity.number("gravity_m_s2", g)
    validity.thrust_range(float(m), g, float(tmin), float(tmax), actuator == "rotors")
    f = lambda x: np.array(x, dtype=np.float64)  # noqa: E731
    return dict(
        mass=f(m), J=f(J), g=f(g),
        drag=f(np.broadcast_to(check(law, "drag", drag, low=0.0, strict=False), (3,))),
        thrust_min=f(tmin), thrust_max=f(tmax), moment_max=f(mmax),
        rotors=f(1.0 if actuator == "rotors" else 0.0),
        allocation=f(A), allocation_inv=f(A_inv),
        rotor_speed_max=f(check(law, "rotor_speed_max", speed_max, low=0.0, strict=True)),
        tau_up=f(check(law, "tau_up", tau_up, low=0.0, strict=False)),
        tau_down=f(check(law, "tau_down", tau_down, low=0.0, strict=False)),
    )


PLATFORM_J = (0.060224, 0.122198, 0.132166)


def crazyflie_rotors() -> RotorSet:
    """The Crazyflie 2.1's rotors (:mod:`psta.crazyflie.params`), firmware order M1..M4."""
    from psta.crazyflie import params as cf

    tau = cf.MOTOR_TIME_CONSTANT_S
    return RotorSet(np.asarray(cf.MOTOR_XY_M), -np.asarray(cf.YAW_SIGN), np.full(4, cf.KF),
                    np.full(4, cf.THRUST2TORQUE_M), cf.SPEED_MAX_RAD_S, tau, tau)


def preset(name: str, **overrides) -> QuadParams:
    """A named parameter set (module docstring), with keyword overrides."""
    base = {
        "paper": dict(mass=3.81, J=(0.1, 0.1, 0.1), drag=0.85, thrust_min=-40.0,
                      thrust_max=40.0, moment_max=2.0),
        "platform": dict(mass=3.81, J=PLATFORM_J, drag=0.85, thrust_min=-40.0,
                         thrust_max=40.0, moment_max=2.0),
        "hummingbird": dict(mass=0.731, J=(0.007, 0.007, 0.012), actuator="rotors",
                            rotors=HUMMINGBIRD_ROTORS, thrust_min=0.0),
    }
    if name == "crazyflie":
        from psta.crazyflie import params as cf

        base[name] = dict(mass=cf.MASS_KG, J=cf.INERTIA_KGM2, actuator="rotors",
                          rotors=crazyflie_rotors(), thrust_min=0.0,
                          drag=cf.DRAG_NS_PER_M)
    if name not in PRESETS:
        raise ValidationError("vehicle", "preset", name, f"one of {list(PRESETS)}",
                              closest(name, PRESETS))
    return quad_params(**{**base[name], **overrides})


PRESETS = ("paper", "platform", "hummingbird", "crazyflie")
