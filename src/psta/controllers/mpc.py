"""Linear MPC with a Kalman disturbance observer: the mav_control_rw baseline.

A re-creation, from the facts in ``shared/docs/reference-systems.md`` (C) and
the structure of ``ethz-asl/mav_control_rw`` (``mav_linear_mpc``,
``mav_disturbance_observer``, ``mav_lowlevel_attitude_controller``), of the
disturbance-rejection MPC that Hentzen et al. 2019 compare against.  It is
*not* jittable: it solves a QP with OSQP on the host every control step and
returns a :class:`~psta.core.types.Wrench` of numpy floats.

Frames: world z up (ENU), body FLU, as in mav_control_rw (RotorS is ENU/FLU).

The pieces, one module each: the prediction model and the offset-free targets
(:mod:`~psta.controllers.mpc_model`), the QP (:mod:`~psta.controllers.mpc_qp`),
the Kalman disturbance observer (:mod:`~psta.controllers.mpc_observer`), the inner
attitude PID (:mod:`~psta.controllers.mpc_attitude`) and the solve statistics
(:mod:`~psta.controllers.mpc_stats`); this module holds the gains, the step that
joins them and the registration as ``mpc``.

How the 0.01 s loop and the 0.1 s model meet (as in ``MPCQueue``): the
controller runs at the control period ``dt`` (``ctx.dt``); each step it takes
the reference at ``t + i T_s``, ``i = 0..N-1`` (every ``T_s/dt``-th entry of the
original's ``dt``-spaced queue), solves the QP from the current measurement and
applies ``u_0`` for one control period only (receding horizon); the rate
penalty couples ``u_0`` to the previous control step's command.  Our
:class:`~psta.core.types.Reference` is one instant, so the preview is its
Taylor polynomial ``p(t + tau) = p + v tau + a tau^2/2 + j tau^3/6`` (velocity:
its derivative), truncated at ``preview_order`` (0: the point is held, which
is what the original does with a single ``setCommandTrajectoryPoint``).

**Output mapping** (``phi, theta, psi`` measured ZYX Euler angles):

.. math::

    T = \\frac{u_3 + g}{\\cos\\phi\\cos\\theta}, \\quad
    u_x = u_2 g / T, \\; u_y = u_1 g / T, \\quad
    \\phi_c = u_x \\sin\\psi + u_y \\cos\\psi, \\;
    \\theta_c = u_x \\cos\\psi - u_y \\sin\\psi,

thrust ``f = m T`` N along body z (``m = ctx.model.mass`` unless the gains set
``mass_kg``; the original's file says 0.7 kg), clipped to the vehicle's
``[T_min, T_max]`` (``ctx.model``; the observer is fed the clipped value, so an
unreachable command is not mistaken for a disturbance), yaw rate
``r_c = clip(1.8 wrap(psi_ref - psi) + r_ref, +-90 deg/s)``.

Deviations from the code, each small and on purpose: the drag enters the
prediction as ``-D v`` (the original adds ``+D v`` in its state prediction
while its covariance model uses ``-D``); the innovation is taken against the
prediction ``x^-`` (the original subtracts ``H x`` of the previous posterior;
``observer.innovation = "previous"`` restores that); the attitude innovation
is wrapped to ``[-pi, pi]``; the observer's first prediction uses a hover
command at the measured attitude (the original starts from a zero command, a
free-fall prediction); the thrust is clipped to the vehicle's limits before
it reaches the observer (the original feeds the observer the unclipped
command);
``dt`` is ``ctx.dt`` (the original measures wall time and clamps it to
``[5, 15] ms``); the LQR fallback is ``u = u_ss + K_LQR (x_ss,0 - x_0)``
clipped to the limits (the original uses the last horizon target and no
``u_ss``); gravity is the vehicle's (the original hard-codes 9.8066).
The MPC stays with the published hummingbird defaults for every vehicle
(they are the only published set); override them with the gains.

Behaviour worth knowing when comparing: the model's attitude gains (0.85,
0.86) are below the unit steady-state gain of the PID loop it drives, so under
a constant force the offset-free target asks for more tilt than needed and the
loop settles with a small position offset (about 2 cm per m/s^2 of external
acceleration on the hummingbird) that only the slow integrator removes; the
yaw loop (``K_yaw = 1.8``, ``r_gain = 1``) is slow and under-damped
(``omega_n = 1.34`` rad/s, ``zeta = 0.37``).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from psta.controllers.base import ControllerContext, ControllerFns, register
from psta.controllers.mpc_attitude import attitude_pid
from psta.controllers.mpc_model import MPCModel, build_model, steady_state
from psta.controllers.mpc_observer import (
    ObserverModel,
    observer_model,
    observer_reset,
    observer_step,
)
from psta.controllers.mpc_qp import QPSolver
from psta.controllers.mpc_stats import MPCStats
from psta.core.errors import ValidationError
from psta.core.types import Measurement, Reference, Wrench
from psta.geometry.so3 import to_euler_zyx, wrap_angle
from psta.schema import Field

# --- parameters, state ------------------------------------------------------------------------

class MPCParams(NamedTuple):
    """Everything the MPC step needs (host objects; not a JAX pytree)."""

    model: MPCModel
    qp: QPSolver
    observer: ObserverModel
    mass: float  #: kg, for the thrust mapping
    thrust_min: float  #: N, the vehicle's actuator limits (``ctx.model``)
    thrust_max: float  #: N
    J: np.ndarray  #: (3, 3) kg m^2, for the PID's moment
    gyro_sign: float  #: -1 (original), +1 (compensate), 0 (none)
    pid: dict  #: attitude PID gains
    yaw_gain: float  #: 1/s
    yaw_rate_max: float  #: rad/s
    Ki: np.ndarray  #: (3,) 1/s^2, integrator gains (x, y, z)
    integrator: bool
    offset_free: bool
    antiwindup_ball: float  #: m
    integration_limit: float  #: m s
    preview_order: int
    dt: float  #: control period, s
    stats: MPCStats


class MPCState(NamedTuple):
    """Host-side state carried between steps (numpy arrays)."""

    started: bool
    kf_x: np.ndarray  #: (18,) observer estimate
    kf_cov: np.ndarray  #: (18, 18) its covariance
    cmd: np.ndarray  #: (4,) last ``[roll, pitch, yaw_ref (rad), T (m/s^2)]``, for the observer
    u_prev: np.ndarray  #: (3,) last linearised input ``[phi_W, theta_W, a_z - g]``
    pos_int: np.ndarray  #: (3,) m s, position-error integral
    att_int: np.ndarray  #: (2,) rad, PID roll/pitch error sums
    stats: MPCStats  #: the shared statistics (same object as ``params.stats``)


def preview(ref: Reference, Ts: float, n: int, order: int):
    """``(n, 6)`` preview ``[p, v]`` at ``t + i T_s`` from the Taylor polynomial of ``ref``."""
    tau = (Ts * np.arange(n))[:, None]
    p, v, a, j = (np.asarray(x, dtype=float) for x in (ref.p, ref.v, ref.a, ref.j))
    if order <= 0:
        return np.hstack([np.tile(p, (n, 1)), np.tile(v, (n, 1))])
    pos = p + v * tau
    vel = np.tile(v, (n, 1))
    if order >= 2:
        pos = pos + 0.5 * a * tau**2
        vel = vel + a * tau
    if order >= 3:
        pos = pos + j * tau**3 / 6.0
        vel = vel + 0.5 * j * tau**2
    return np.hstack([pos, vel])


# --- the step ---------------------------------------------------------------------------------

def mpc_step(params: MPCParams, state: MPCState, meas: Measurement, ref: Reference):
    """One control step: observer, targets, QP (or LQR), output mapping, attitude PID.

    Returns ``(state, Wrench)`` with the thrust in N along body z and the moment
    in N m, body frame (module docstring).
    """
    t_start = time.perf_counter()
    m, ob, stats = params.model, params.observer, params.stats
    p, v = np.asarray(meas.p, dtype=float), np.asarray(meas.v, dtype=float)
    Rwb, w = np.asarray(meas.R, dtype=float), np.asarray(meas.w, dtype=float)
    rpy = to_euler_zyx(Rwb, xp=np)
    roll, pitch, yaw = rpy
    # observer (reset on the first call and when it diverges)
    kf_x, kf_cov, cmd_prev = state.kf_x, state.kf_cov, state.cmd
    if not state.started:
        kf_x, kf_cov = observer_reset(ob, p, v, rpy, w)
        cmd_prev = np.array([roll, pitch, yaw, m.g / (math.cos(roll) * math.cos(pitch))])
    z = np.concatenate([p, v, rpy])
    kf_x, kf_cov, ok = observer_step(ob, kf_x, kf_cov, z, Rwb, cmd_prev)
    if not ok:
        stats.observer_resets += 1
        kf_x, kf_cov = observer_reset(ob, p, v, rpy, np.zeros(3))
    d = kf_x[12:15].copy() if params.offset_free else np.zeros(3)
    # integrator
    pos_int = state.pos_int
    if params.integrator:
        e = np.asarray(ref.p, dtype=float) - p
        pos_int = pos_int + e * params.dt if np.linalg.norm(e) < params.antiwindup_ball \
            else np.zeros(3)
        pos_int = np.clip(pos_int, -params.integration_limit, params.integration_limit)
        d = d - params.Ki * pos_int
    # targets and QP
    refs = preview(ref, m.Ts, m.n_points, params.preview_order)
    x_ss, u_ss_all = steady_state(m, d, refs)
    u_ss = u_ss_all[0]
    cy, sy = math.cos(yaw), math.sin(yaw)
    x0 = np.concatenate([p, v, [cy * roll - sy * pitch, cy * pitch + sy * roll]])
    t0 = time.perf_counter()
    useq, status = params.qp.solve(x0, x_ss, u_ss, state.u_prev, d)
    stats.solve_time_s.append(time.perf_counter() - t0)
    stats.statuses[status] = stats.statuses.get(status, 0) + 1
    if useq is None:
        stats.fallbacks += 1
        u = np.clip(u_ss + m.K_lqr @ (x_ss[0] - x0), m.u_min, m.u_max)
    else:
        u = useq[0]
    # output mapping: thrust, roll/pitch back to the body-yaw frame, yaw P loop
    T = (u[2] + m.g) / (math.cos(roll) * math.cos(pitch))
    ux, uy = u[1] * m.g / T, u[0] * m.g / T
    roll_c, pitch_c = ux * sy + uy * cy, ux * cy - uy * sy
    yaw_ref = float(ref.yaw)
    yaw_rate_c = float(np.clip(
        params.yaw_gain * wrap_angle(yaw_ref - yaw, xp=np) + float(ref.yaw_rate),
        -params.yaw_rate_max, params.yaw_rate_max))
    # inner attitude PID -> angular acceleration (rad/s^2) -> moment (N m)
    e_att = np.array([roll_c - roll, pitch_c - pitch])
    att_int, moment = attitude_pid(params.pid, state.att_int, e_att, w, yaw_rate_c, params.dt,
                                   params.J, params.gyro_sign)
    # the thrust the actuator can give; the observer is told this one (module docstring)
    thrust = min(max(params.mass * T, params.thrust_min), params.thrust_max)
    new = MPCState(started=True, kf_x=kf_x, kf_cov=kf_cov,
                   cmd=np.array([roll_c, pitch_c, yaw_ref, thrust / params.mass]),
                   u_prev=np.asarray(u, float), pos_int=pos_int, att_int=att_int, stats=stats)
    stats.step_time_s.append(time.perf_counter() - t_start)
    return new, Wrench(thrust=np.float64(thrust), moment=moment)


# --- gains, registration ----------------------------------------------------------------------

def _f(default, **kw):
    return Field("float", default, **kw)


def _v(default, size=3, **kw):
    return Field("floats", list(default), size=size, broadcast=True, **kw)


POS = dict(low=0.0, strict=True)
NONNEG = dict(low=0.0)

OBSERVER_SCHEMA = {
    "roll_omega_rad_s": _f(7.07, **POS), "roll_damping": _f(0.72, **POS), "roll_gain": _f(0.8),
    "pitch_omega_rad_s": _f(7.07, **POS), "pitch_damping": _f(0.76, **POS),
    "pitch_gain": _f(0.84),
    "yaw_omega_rad_s": _f(5.0, **POS), "yaw_damping": _f(0.95, **POS), "yaw_gain": _f(1.0),
    "drag_coefficients_1_s": _v((0.01, 0.01, 0.0), **NONNEG),
    "q_position": _f(0.01, **POS), "q_velocity": _f(0.025, **POS),
    "q_attitude": _f(0.015, **POS), "q_angular_velocity": _f(0.02, **POS),
    "q_force": _f(0.1, **POS), "q_torque": _f(0.1, **POS),
    "r_position": _f(0.001, **POS), "r_velocity": _f(0.0012, **POS),
    "r_attitude": _f(0.01, **POS),
    "P0_position": _f(0.1, **POS), "P0_velocity": _f(0.1, **POS), "P0_attitude": _f(0.1, **POS),
    "P0_angular_velocity": _f(0.1, **POS), "P0_force": _f(0.1, **POS),
    "P0_torque": _f(0.1, **POS),
    "omega_limit_rad_s": _v((3.0, 3.0, 2.0), **POS),
    "force_limit_m_s2": _v((5.0, 5.0, 3.0), **POS),
    "moment_limit_rad_s2": _v((20.0, 20.0, 20.0), **POS),
    "innovation": Field("str", "predicted", choices=("predicted", "previous"),
                        doc="innovation against the prediction (Kalman) or, as the original "
                            "code does, against the previous estimate"),
}

PID_SCHEMA = {
    "roll_gain": _f(60.0, **NONNEG), "pitch_gain": _f(60.0, **NONNEG),
    "p_gain": _f(25.0, **NONNEG), "q_gain": _f(22.0, **NONNEG), "r_gain": _f(1.0, **NONNEG),
    "roll_int_gain": _f(1.0, **NONNEG), "pitch_int_gain": _f(1.0, **NONNEG),
    "max_integrator_error": _f(0.6, **NONNEG),
    "gyroscopic": Field("str", "original", choices=("original", "compensate", "none"),
                        doc="M = J alpha - w x Jw (original), + w x Jw, or no term"),
}

SOLVER_SCHEMA = {
    "eps_abs": _f(1e-6, **POS), "eps_rel": _f(1e-6, **POS),
    "max_iter": Field("int", 4000, low=1),
    "polish": Field("bool", True),
}

MPC_SCHEMA = {
    "mass_kg": Field("float", None, low=0.0, strict=True,
                     doc="mass of the thrust mapping (default: the model's; the file: 0.7)"),
    "gravity_m_s2": Field("float", None, low=0.0, strict=True,
                          doc="gravity (default: the model's; the original: 9.8066)"),
    "inertia_kgm2": Field("floats", None, size=3, low=0.0, strict=True,
                          doc="principal inertia of the PID's moment (default: the model's J)"),
    "prediction_step_s": _f(0.1, **POS),
    "horizon_points": Field("int", 20, low=2, doc="prediction points x_0..x_{N-1}"),
    "preview_order": Field("int", 3, low=0, high=3,
                           doc="Taylor order of the reference preview (0: hold the point)"),
    "roll_time_constant_s": _f(0.2, **POS), "pitch_time_constant_s": _f(0.23, **POS),
    "roll_gain": _f(0.85, **POS), "pitch_gain": _f(0.86, **POS),
    "drag_coefficients_1_s": _v((0.01, 0.01, 0.0), **NONNEG),
    "q_position": _v((40.0, 40.0, 60.0), **NONNEG),
    "q_velocity": _v((20.0, 20.0, 25.0), **NONNEG),
    "q_attitude": _v((20.0, 20.0), size=2, **NONNEG),
    "r_command": _v((35.0, 35.0, 2.0), **POS),
    "r_delta_command": _v((0.3, 0.3, 0.0025), **NONNEG),
    "roll_max_deg": _f(25.0, low=0.0, strict=True, high=89.0),
    "pitch_max_deg": _f(25.0, low=0.0, strict=True, high=89.0),
    "thrust_min_m_s2": _f(5.0, **NONNEG), "thrust_max_m_s2": _f(20.0, **POS),
    "yaw_rate_max_deg_s": _f(90.0, **POS), "K_yaw": _f(1.8, **NONNEG),
    "offset_free": Field("bool", True), "integrator": Field("bool", True),
    "Ki_xy": _f(0.2, **NONNEG), "Ki_z": _f(0.2, **NONNEG),
    "antiwindup_ball_m": _f(0.4, **NONNEG), "integration_limit_m_s": _f(2.0, **NONNEG),
    "observer": OBSERVER_SCHEMA,
    "attitude_pid": PID_SCHEMA,
    "solver": SOLVER_SCHEMA,
}


def _mpc_defaults(ctx: ControllerContext) -> dict:
    """The published hummingbird gains; the thrust box no wider than the actuator allows.

    ``thrust_max_m_s2 = min(20, T_max / m)`` when the vehicle states a finite
    ``T_max`` (the ``paper`` vehicle: 40 N / 3.81 kg = 10.5 m/s^2); otherwise the
    MPC would plan with thrust it does not have.
    """
    t_max = float(ctx.model.thrust_max) / float(ctx.model.mass)
    return {"thrust_max_m_s2": min(20.0, t_max)} if np.isfinite(t_max) else {}


@register("mpc", "linear MPC + Kalman disturbance observer (mav_control_rw, Hentzen et al. "
          "2019), OSQP", MPC_SCHEMA, _mpc_defaults)
def make_mpc(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The mav_control_rw linear MPC with its observer and attitude PID (not jittable)."""
    g = gains
    if g["thrust_max_m_s2"] <= g["thrust_min_m_s2"]:
        raise ValidationError("controller 'mpc' gains", "thrust_max_m_s2",
                              g["thrust_max_m_s2"], f"> thrust_min_m_s2 = {g['thrust_min_m_s2']}")
    gravity = float(ctx.model.g) if g["gravity_m_s2"] is None else g["gravity_m_s2"]
    mass = float(ctx.model.mass) if g["mass_kg"] is None else g["mass_kg"]
    J = np.asarray(ctx.model.J, dtype=float) if g["inertia_kgm2"] is None \
        else np.diag(g["inertia_kgm2"])
    model = build_model(g, gravity)
    s = g["solver"]
    qp = QPSolver(model, dict(verbose=False, warm_starting=True, polishing=s["polish"],
                              eps_abs=s["eps_abs"], eps_rel=s["eps_rel"],
                              max_iter=s["max_iter"]))
    ob = observer_model(g["observer"], ctx.dt, gravity)
    stats = MPCStats()
    params = MPCParams(
        model=model, qp=qp, observer=ob, mass=mass, J=J,
        thrust_min=float(ctx.model.thrust_min), thrust_max=float(ctx.model.thrust_max),
        gyro_sign={"original": -1.0, "compensate": 1.0, "none": 0.0}[
            g["attitude_pid"]["gyroscopic"]],
        pid=dict(g["attitude_pid"]), yaw_gain=g["K_yaw"],
        yaw_rate_max=math.radians(g["yaw_rate_max_deg_s"]),
        Ki=np.array([g["Ki_xy"], g["Ki_xy"], g["Ki_z"]]), integrator=g["integrator"],
        offset_free=g["offset_free"], antiwindup_ball=g["antiwindup_ball_m"],
        integration_limit=g["integration_limit_m_s"], preview_order=g["preview_order"],
        dt=float(ctx.dt), stats=stats)
    x0, P0 = observer_reset(ob, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    state = MPCState(started=False, kf_x=x0, kf_cov=P0,
                     cmd=np.array([0.0, 0.0, 0.0, gravity]), u_prev=np.zeros(3),
                     pos_int=np.zeros(3), att_int=np.zeros(2), stats=stats)
    return ControllerFns(name="mpc", params=params, state=state, step=mpc_step, jittable=False,
                      gains=gains)
