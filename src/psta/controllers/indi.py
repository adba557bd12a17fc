r"""Incremental nonlinear dynamic inversion (``indi``): Tal & Karaman 2021, a baseline.

E. Tal and S. Karaman, "Accurate tracking of aggressive quadrotor trajectories
using incremental nonlinear dynamic inversion and differential flatness",
IEEE TCST 29(3), 2021 (arXiv:1809.04048), Sec. IV; the filtering and the
synchronisation of the actuator signal follow E. Smeur, Q. Chu, G. de Croon,
"Adaptive incremental nonlinear dynamic inversion for attitude control of
micro air vehicles", JGCD 39(3), 2016, and Smeur, de Croon, Chu, "Cascaded
incremental nonlinear dynamic inversion for MAV disturbance rejection",
Control Eng. Practice 73, 2018.  World z up, body FLU.

Every measured signal and the actuator estimate pass through the *same*
second-order low-pass filter, so their increments are synchronous
(:func:`lowpass`):

.. math::

    H(s) = \frac{\omega_f^2}{s^2 + 2\zeta_f\omega_f s + \omega_f^2}.

Outer loop (position, velocity, acceleration; Tal & Karaman's linear-acceleration
INDI): the acceleration command, then the thrust-vector increment from the
filtered measured acceleration ``a_f = H[R f_sp - g e3]`` (accelerometer,
:class:`~psta.core.types.Measurement`'s ``f_sp``) and the filtered thrust
vector of the actuators ``tau_f = H[T_act R e3 / m]``:

.. math::

    a_c = \ddot p_d + K_p (p_d - p) + K_v (\dot p_d - v), \qquad
    \tau_c = \tau_f + a_c - a_f \quad (\mathrm{m/s^2,\ world}),

    T_c = m\,\tau_c \cdot b_{3d}, \qquad b_{3d} = \tau_c / \lVert\tau_c\rVert
    \ \text{(tilt-limited)}, \qquad R_d = R_d(b_{3d}, \psi_d).

Inner loop (angular-acceleration INDI): the attitude error of Lee et al. and the
rate error against the flatness rate of the reference (Mellinger & Kumar 2011:
``h = (j_d - (b_3d . j_d) b_3d) / |a_d + g e_3|``, ``omega_d = (-h . b_2d,
h . b_1d, psi_d' b_3d . e_3)``), then the moment increment from the filtered
rate derivative ``H[s omega]`` (the filter's own derivative state: no extra
differentiation) and the filtered actuator moment:

.. math::

    \alpha_c = -K_R e_R - K_\omega (\omega - R^T R_d \omega_d), \qquad
    M_c = H[M_{act}] + J (\alpha_c - H[\dot\omega]).

The actuators are not measured here (Tal & Karaman read the motor speeds from
optical encoders): ``T_act, M_act`` are the controller's own previous command
as the nominal rotors can produce it (:func:`psta.controllers.observer.achievable`)
through a first-order motor model with the nominal time constant, Smeur et al.'s
actuator model.  The reference's snap feed-forward (Tal & Karaman's angular
acceleration feed-forward) is left out: a :class:`~psta.core.types.Reference`
ends at the jerk.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from psta._jax import jnp
from psta.controllers import control_math as cm
from psta.controllers import design
from psta.controllers.base import ControllerContext, ControllerFns, register
from psta.controllers.observer import achievable
from psta.core.arrays import f64
from psta.core.errors import ValidationError
from psta.core.types import Measurement, Reference, Wrench
from psta.geometry import so3
from psta.schema import Field

E3 = np.array([0.0, 0.0, 1.0])  #: world z (NumPy: no JAX backend at import)
FILTER_DAMPING = 0.55  #: zeta_f of the second-order filter (Smeur et al. 2016)


class INDIParams(NamedTuple):
    """Gains, filter and nominal model of :func:`indi_step` (arrays; batchable)."""

    K_p: jnp.ndarray  #: (3,) position gain, 1/s^2, world axes
    K_v: jnp.ndarray  #: (3,) velocity gain, 1/s, world axes
    K_R: jnp.ndarray  #: (3,) attitude gain, rad/s^2 per rad, body axes
    K_w: jnp.ndarray  #: (3,) rate gain, 1/s, body axes
    Ad: jnp.ndarray  #: (2, 2) filter transition over one period (value, derivative)
    Bd: jnp.ndarray  #: (2,) filter input over one period
    motor: jnp.ndarray  #: share of the gap the actuator model closes per period, 1 - e^(-T_s/tau)
    mass: jnp.ndarray  #: nominal mass, kg
    J: jnp.ndarray  #: (3, 3) nominal inertia, kg m^2, body
    g: jnp.ndarray  #: m/s^2
    thrust_min: jnp.ndarray  #: N
    thrust_max: jnp.ndarray  #: N
    moment_max: jnp.ndarray  #: (3,) N m
    tan_tilt_max: jnp.ndarray  #: tangent of the largest commanded tilt
    model: Any  #: nominal QuadParams (rotor allocation and limits, for ``achievable``)


class INDIState(NamedTuple):
    """Filter states (row 0 the filtered value, row 1 its derivative) and the actuator model."""

    accel: jnp.ndarray  #: (2, 3) H of the measured acceleration, m/s^2 (and m/s^3), world
    tau: jnp.ndarray  #: (2, 3) H of the actuators' thrust vector per unit mass, m/s^2, world
    rate: jnp.ndarray  #: (2, 3) H of the body rate, rad/s (and rad/s^2), body
    moment: jnp.ndarray  #: (2, 3) H of the actuators' moment, N m, body
    act: Wrench  #: modelled actuator output, N and N m
    prev: Wrench  #: previous command as the nominal actuators can produce it
    started: jnp.ndarray  #: 0.0 before the first step


def lowpass(omega: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    r"""``(Ad, Bd)``: :math:`H(s)` (module docstring) in state form, exact for a held input.

    State ``x = (y, y')``, :math:`\dot x = A x + B u` with
    ``A = [[0, 1], [-omega^2, -2 zeta omega]]``, ``B = (0, omega^2)``;
    ``Ad = exp(A T_s)``, ``Bd = A^{-1} (Ad - I) B`` (zero-order hold).
    """
    A = np.array([[0.0, 1.0], [-omega * omega, -2.0 * zeta * omega]])
    B = np.array([0.0, omega * omega])
    from scipy.linalg import expm  # here: listing the controllers imports no SciPy

    Ad = expm(A * dt)
    return Ad, np.linalg.solve(A, (Ad - np.eye(2)) @ B)


def filter_step(params: INDIParams, x, u, started):
    """One period of the filter for each column of ``u``; at the first step ``x = (u, 0)``."""
    return jnp.where(started > 0.5, params.Ad @ x + params.Bd[:, None] * u[None, :],
                     jnp.stack([u, jnp.zeros_like(u)]))


def actuators(act: Wrench, prev: Wrench, motor) -> Wrench:
    """The actuators' output after the last period: a first-order model of the held
    command ``prev`` from ``act`` (``motor``: the share of the gap closed per period)."""
    return Wrench(thrust=act.thrust + motor * (prev.thrust - act.thrust),
                  moment=act.moment + motor * (prev.moment - act.moment))


def specific_force(meas: Measurement):
    """The accelerometer's reading of ``meas`` (m/s^2, body), or why there is none."""
    if meas.f_sp is None:
        raise ValueError("controller 'indi' needs the accelerometer: Measurement field 'f_sp' "
                         "is None (this source has no specific force); allowed: a plant's "
                         "measurement (rigid or manipulator)")
    return meas.f_sp


def flatness_rate(R_d, ref: Reference, g):
    """Desired body rate from the reference's jerk and yaw rate, rad/s, desired body frame."""
    b1, b2, b3 = R_d[:, 0], R_d[:, 1], R_d[:, 2]
    t = jnp.linalg.norm(ref.a + g * E3)
    h = (ref.j - (b3 @ ref.j) * b3) / jnp.where(t > 1e-6, t, 1e-6)
    return jnp.stack([-(h @ b2), h @ b1, ref.yaw_rate * b3[2]])


def indi_step(params: INDIParams, state: INDIState, meas: Measurement, ref: Reference):
    """One control step: ``(state, Wrench)`` (module docstring)."""
    p, go = params, state.started
    act = actuators(state.act, state.prev, p.motor)
    b3 = meas.R @ E3
    accel = filter_step(p, state.accel, meas.R @ specific_force(meas) - p.g * E3, go)
    tau = filter_step(p, state.tau, act.thrust / p.mass * b3, go)
    rate = filter_step(p, state.rate, meas.w, go)
    moment = filter_step(p, state.moment, act.moment, go)
    # outer loop: thrust-vector increment
    a_c = ref.a + p.K_p * (ref.p - meas.p) + p.K_v * (ref.v - meas.v)
    tau_c = tau[0] + a_c - accel[0]
    n = jnp.linalg.norm(tau_c)
    b3d = cm.limit_tilt(tau_c / jnp.where(n > 1e-9, n, 1.0), p.tan_tilt_max)
    thrust = jnp.clip(p.mass * (tau_c @ b3d), p.thrust_min, p.thrust_max)
    R_d = cm.desired_attitude(b3d, jnp.asarray(ref.yaw, b3d.dtype))
    # inner loop: angular-acceleration increment
    w_d = meas.R.T @ R_d @ flatness_rate(R_d, ref, p.g)
    alpha_c = -p.K_R * so3.attitude_error(meas.R, R_d) - p.K_w * (meas.w - w_d)
    M = jnp.clip(moment[0] + p.J @ (alpha_c - rate[1]), -p.moment_max, p.moment_max)
    cmd = Wrench(thrust=thrust, moment=M)
    new = INDIState(accel=accel, tau=tau, rate=rate, moment=moment, act=act,
                    prev=achievable(p.model, cmd), started=jnp.asarray(1.0))
    return new, cmd


def _vec(doc):
    return Field("floats", None, low=0.0, size=3, broadcast=True, doc=doc)


INDI_SCHEMA = {
    "position_gain_per_s2": _vec("K_p, world axes"),
    "velocity_gain_per_s": _vec("K_v, world axes"),
    "attitude_gain_per_s2": _vec("K_R, body axes (angular acceleration per rad)"),
    "rate_gain_per_s": _vec("K_omega, body axes"),
    "filter_rad_s": Field("float", None, low=0.0, strict=True,
                          doc="omega_f of the second-order filter H(s)"),
    "filter_damping": Field("float", FILTER_DAMPING, low=0.0, strict=True, doc="zeta_f"),
    "tilt_max_deg": Field("float", None, low=0.0, high=89.0, strict=True,
                          doc="largest commanded tilt (default: control_math.tilt_limit_deg)"),
}


def filter_bandwidth(dt: float, latency_s: float) -> float:
    r"""``omega_f``, rad/s: the design rule's delay bound on the filter, and a tenth of the rate.

    .. math::

        \omega_f = \min\Big(\frac{0.8}{\tau_{lat} + T_s/2},\ \frac{2\pi}{10\,T_s}\Big)

    The filtered increments close a loop of bandwidth ``omega_f`` around the
    measured acceleration; the part of the delay the actuator model does not
    hold (the latency and the hold; the motor lag is modelled) may take
    ``PHASE_BUDGET_RAD`` = 0.8 rad of phase there, as in
    :func:`psta.controllers.design.design_point`.
    """
    tau = float(latency_s) + 0.5 * float(dt)
    return float(min(design.PHASE_BUDGET_RAD / max(tau, 1e-9),
                     design.RATE_FRACTION * 2.0 * np.pi / float(dt)))


def indi_defaults(ctx: ControllerContext) -> dict:
    """The design rule (:func:`psta.controllers.design.design_point`): damping 1 at the
    design frequencies, per unit mass and inertia (``K_p = omega_p^2``, ``K_v = 2 omega_p``,
    ``K_R = omega_a^2``, ``K_omega = 2 omega_a``), and :func:`filter_bandwidth`."""
    d = design.design_point(ctx.model, ctx.dt, ctx.latency_s)
    Kp, Kv, _ = design.pd(d.omega_pos)
    KR, Kw, _ = design.pd(d.omega_att)
    return {"position_gain_per_s2": [float(Kp)] * 3, "velocity_gain_per_s": [float(Kv)] * 3,
            "attitude_gain_per_s2": KR.tolist(), "rate_gain_per_s": Kw.tolist(),
            "filter_rad_s": filter_bandwidth(ctx.dt, ctx.latency_s)}


@register("indi", "incremental nonlinear dynamic inversion (Tal & Karaman 2021), a baseline",
          INDI_SCHEMA, indi_defaults)
def make_indi(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The INDI controller of the module docstring."""
    m = ctx.model
    dt, mass, g = float(ctx.dt), float(m.mass), float(m.g)
    w_f = gains["filter_rad_s"]
    if w_f * dt >= np.pi:
        raise ValidationError("controller 'indi' gains", "filter_rad_s", w_f,
                              f"< pi / dt = {np.pi / dt:g} (below the Nyquist frequency)")
    Ad, Bd = lowpass(w_f, gains["filter_damping"], dt)
    tmax = design.thrust_authority(m)
    tilt = gains["tilt_max_deg"]
    if tilt is None:
        tilt = cm.tilt_limit_deg(tmax / (mass * g))
    tau_m = float(m.tau_up) if float(m.rotors) > 0.5 else 0.0
    floor = cm.thrust_floor(mass * g, float(m.rotors) > 0.5)
    params = INDIParams(
        K_p=f64(gains["position_gain_per_s2"]), K_v=f64(gains["velocity_gain_per_s"]),
        K_R=f64(gains["attitude_gain_per_s2"]), K_w=f64(gains["rate_gain_per_s"]),
        Ad=f64(Ad), Bd=f64(Bd), motor=f64(1.0 - np.exp(-dt / tau_m) if tau_m > 0.0 else 1.0),
        mass=f64(mass), J=f64(m.J), g=f64(g), thrust_min=f64(max(float(m.thrust_min), floor)),
        thrust_max=f64(tmax), moment_max=f64(design.moment_authority(m)),
        tan_tilt_max=f64(np.tan(np.radians(tilt))), model=m)
    z, z23 = f64(np.zeros(3)), f64(np.zeros((2, 3)))
    hover = Wrench(thrust=f64(mass * g), moment=z)
    state = INDIState(accel=z23, tau=z23, rate=z23, moment=z23, act=hover, prev=hover,
                      started=f64(0.0))
    return ControllerFns(name="indi", params=params, state=state, step=indi_step,
                         jittable=True, gains=gains)
