"""Oracles for the mav_control_rw linear MPC baseline (``psta.controllers.mpc``).

(a) with no active constraint the QP's first input is the closed-form
    minimiser of the same cost (and, without the rate penalty, the LQR law,
    since the terminal weight is the Riccati solution); the offset-free
    target is the exact steady state;
(b) the Kalman observer's force estimate converges to a constant external
    acceleration within a settling time derived from its noise settings;
(c) hover from a 1 m offset converges, within bounds derived from the
    closed-loop LQR time constant and the integrator;
(d) the solve-time statistics and the LQR-fallback counter.

The closed loops run through :func:`psta.sim.runner.rollout` with the
rigid-body plant.  The MPC is not jittable, so the runner steps from Python;
we hand it the same Eq. (1) plant with its step compiled once
(:class:`JitRigidPlant`), since the uncompiled step costs about a second.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
import scipy.linalg as sla

from psta._jax import jax, jnp
from psta.controllers import mpc, mpc_model, mpc_stats
from psta.controllers.base import ControllerContext, build_controller
from psta.core.types import Reference
from psta.experiments.assembly import fly
from psta.geometry.so3 import wrap_angle
from psta.scenarios.loader import build_scenario
from psta.vehicles.plant import RigidBodyPlant
from psta.vehicles.presets import preset
from psta.vehicles.quadrotor import no_external, quad_step

DT = 0.01


@functools.partial(jax.jit, static_argnames=("dt", "substeps", "external"))
def _plant_step(params, state, cmd, t, dt, substeps, external):
    return quad_step(params, state, cmd, t, dt, substeps, external)


class JitRigidPlant(RigidBodyPlant):
    """:class:`RigidBodyPlant` with its step compiled (same equations, same integrator)."""

    def step(self, state, cmd, t):
        return _plant_step(self.params, state, cmd, jnp.asarray(t, jnp.float64), self.dt,
                           self.substeps, self.external)


def _ctx(vehicle):
    return ControllerContext(model=vehicle, dt=DT, vehicle="hummingbird")


def _hover_scenario(start, point, yaw, duration):
    sc = build_scenario({
        "name": "mpc-hover", "duration_s": duration, "control_rate_hz": 1.0 / DT,
        "vehicle": {"preset": "hummingbird"}, "initial": {"position_m": list(start)},
        "trajectory": {"kind": "hover", "point_m": list(point), "yaw_rad": yaw},
    })
    # the reference is evaluated from the Python loop too: compile it once
    return dataclasses.replace(sc, trajectory=jax.jit(sc.trajectory))


# --- (a) the QP against closed forms ---------------------------------------------------------

def _condensed_solution(m: mpc_model.MPCModel, x0, x_ss, u_ss, u_prev, d):
    """Minimiser of the MPC cost without the input box, by the normal equations.

    ``x_k = A^k x_0 + sum_{j<k} A^{k-1-j} (B u_j + B_d d)``, ``k = 1..M``;
    cost ``sum_{k<M} |x_k - xs_k|_Q^2 + |x_M - xs_M|_P^2 + sum |u_k - u_ss|_R^2
    + |u_k - u_{k-1}|_{R_Delta}^2`` with ``u_{-1} = u_prev``.
    """
    M, nx, nu = m.n_points - 1, m.A.shape[0], m.B.shape[1]
    Sx = np.zeros((M * nx, nx))
    Su = np.zeros((M * nx, M * nu))
    Sd = np.zeros(M * nx)
    Ak = np.eye(nx)
    powers = [np.linalg.matrix_power(m.A, i) for i in range(M)]
    for k in range(1, M + 1):
        Ak = m.A @ Ak
        Sx[(k - 1) * nx:k * nx] = Ak
        for j in range(k):
            Su[(k - 1) * nx:k * nx, j * nu:(j + 1) * nu] = powers[k - 1 - j] @ m.B
        Sd[(k - 1) * nx:k * nx] = sum(powers[i] for i in range(k)) @ (m.Bd @ d)
    Qbar = sla.block_diag(*([m.Q] * (M - 1) + [m.P]))
    Rbar = sla.block_diag(*([m.R] * M))
    Rdbar = sla.block_diag(*([m.R_delta] * M))
    D = np.eye(M * nu) - np.eye(M * nu, k=-nu)
    E = np.zeros((M * nu, nu))
    E[:nu] = np.eye(nu)
    Xs = x_ss[1:M + 1].ravel()
    H = Su.T @ Qbar @ Su + Rbar + D.T @ Rdbar @ D
    g = Su.T @ Qbar @ (Xs - Sx @ x0 - Sd) + Rbar @ np.tile(u_ss, M) + D.T @ Rdbar @ E @ u_prev
    return np.linalg.solve(H, g).reshape(M, nu)


def test_model_and_steady_state_oracles():
    c = build_controller("mpc", _ctx(preset("hummingbird")))
    m = c.params.model
    g = float(preset("hummingbird").g)
    # discretisation: A = expm(Ac Ts) and B = int_0^Ts expm(Ac s) ds Bc (fine quadrature)
    Ac, Bc, _ = mpc_model.continuous_model(g, (0.2, 0.23), (0.85, 0.86), (0.01, 0.01, 0.0))
    assert np.allclose(m.A, sla.expm(Ac * 0.1), atol=1e-12)
    s = np.linspace(0.0, 0.1, 2001)
    integral = np.trapezoid(np.stack([sla.expm(Ac * si) for si in s]), s, axis=0)
    assert np.allclose(m.B, integral @ Bc, atol=1e-8)
    # the terminal weight solves the DARE
    P, A, B, Q, R = m.P, m.A, m.B, m.Q, m.R
    res = A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(B.T @ P @ B + R, B.T @ P @ A) + Q - P
    assert np.max(np.abs(res)) < 1e-8 * np.max(np.abs(P))
    # offset-free target for a constant disturbance at hover: an exact equilibrium with
    # phi_W = d_y / g, theta_W = -d_x / g, commands divided by the attitude gains
    d = np.array([0.4, -0.3, 0.2])
    x_ss, u_ss = mpc_model.steady_state(m, d, [[1.0, -2.0, 3.0, 0.0, 0.0, 0.0]])
    x_ss, u_ss = x_ss[0], u_ss[0]
    assert np.allclose(m.A @ x_ss + m.B @ u_ss + m.Bd @ d, x_ss, atol=1e-12)
    assert np.allclose(x_ss[:6], [1.0, -2.0, 3.0, 0.0, 0.0, 0.0], atol=1e-12)
    assert np.allclose(u_ss, [d[1] / (0.85 * g), -d[0] / (0.86 * g), -d[2]], atol=1e-12)


def test_first_input_equals_unconstrained_solution():
    c = build_controller("mpc", _ctx(preset("hummingbird")))
    m, qp = c.params.model, c.params.qp
    ref = Reference(p=np.array([0.0, 0.0, 1.0]), v=np.array([0.3, -0.2, 0.1]),
                    a=np.array([0.1, 0.2, 0.0]), j=np.array([0.0, -0.05, 0.02]),
                    yaw=0.0, yaw_rate=0.0)
    d = np.array([0.15, -0.1, 0.05])
    x_ss, u_ss = mpc_model.steady_state(m, d, mpc.preview(ref, m.Ts, m.n_points, 3))
    x0 = x_ss[0] + np.array([0.05, -0.03, 0.04, 0.02, 0.01, -0.02, 0.01, -0.005])
    u_prev = u_ss[0] + np.array([0.002, -0.001, 0.01])
    u_qp, status = qp.solve(x0, x_ss, u_ss[0], u_prev, d)
    u_cf = _condensed_solution(m, x0, x_ss, u_ss[0], u_prev, d)
    # no constraint active (else the comparison would not hold)
    margin = np.minimum(u_cf - m.u_min, m.u_max - u_cf)
    assert status == "solved" and np.all(margin > 0.05)
    assert np.max(np.abs(u_qp[0] - u_cf[0])) < 1e-6
    assert np.max(np.abs(u_qp - u_cf)) < 1e-5


def test_without_rate_penalty_the_mpc_is_the_lqr():
    # terminal weight = DARE solution  =>  the finite-horizon optimum is the LQR law
    c = build_controller("mpc", _ctx(preset("hummingbird")), {"r_delta_command": 0.0})
    m, qp = c.params.model, c.params.qp
    x_ss, u_ss = mpc_model.steady_state(m, np.zeros(3), [[0.5, 0.2, 1.0, 0, 0, 0]] * m.n_points)
    x0 = x_ss[0] + np.array([0.05, -0.04, 0.03, 0.02, 0.0, -0.01, 0.01, 0.0])
    u_qp, _ = qp.solve(x0, x_ss, u_ss[0], np.zeros(3), np.zeros(3))
    u_lqr = u_ss[0] - m.K_lqr @ (x0 - x_ss[0])
    assert np.all(np.abs(u_lqr) < 0.5 * m.u_max)
    assert np.max(np.abs(u_qp[0] - u_lqr)) < 1e-6


def test_constraints_hold_when_active():
    c = build_controller("mpc", _ctx(preset("hummingbird")))
    m, qp = c.params.model, c.params.qp
    x_ss, u_ss = mpc_model.steady_state(m, np.zeros(3), [[5.0, -5.0, 4.0, 0, 0, 0]] * m.n_points)
    u, status = qp.solve(np.zeros(8), x_ss, u_ss[0], np.zeros(3), np.zeros(3))
    assert status == "solved"
    tol = 1e-6
    assert np.all(u >= m.u_min - tol) and np.all(u <= m.u_max + tol)
    # a 5 m step asks for more than 25 deg: the first roll/pitch/thrust inputs sit on the box
    assert np.allclose(np.abs(u[0]), np.abs([m.u_max[0], m.u_max[1], m.u_max[2]]), atol=1e-4)


# --- (b) the observer -------------------------------------------------------------------------

def observer_force_time_constant(o: dict, dt: float, drag: float) -> float:
    """Time constant of the force estimate from the observer's noise settings.

    The 18-state filter's model and measurement matrices are block-diagonal
    between the translational ``[p, v, F]`` axes and the attitude axes, so per
    axis the force estimate follows the 3-state filter with ``q = (q_p, q_v,
    q_F)``, ``r = (r_p, r_v)``.  Its steady-state gain comes from the DARE; the
    error of the posterior evolves as ``e_{k+1} = (I - K H) F e_k``, and the
    slowest eigenvalue ``rho`` gives ``tau = -dt / ln rho``.
    """
    Fc = np.array([[0.0, 1.0, 0.0], [0.0, -drag, 1.0], [0.0, 0.0, 0.0]])
    F = sla.expm(Fc * dt)
    H = np.eye(3)[:2]
    Q = np.diag([o["q_position"], o["q_velocity"], o["q_force"]])
    R = np.diag([o["r_position"], o["r_velocity"]])
    Pm = sla.solve_discrete_are(F.T, H.T, Q, R)
    K = Pm @ H.T @ np.linalg.inv(H @ Pm @ H.T + R)
    rho = np.max(np.abs(np.linalg.eigvals((np.eye(3) - K @ H) @ F)))
    return -dt / np.log(rho)


def test_observer_converges_to_constant_force():
    vehicle = preset("hummingbird")
    c = build_controller("mpc", _ctx(vehicle))
    tau = max(observer_force_time_constant(c.gains["observer"], DT, k) for k in (0.0, 0.01))
    assert 0.3 < tau < 1.0  # about 0.5 s with the published noises
    t_settle = 5.0 * tau  # exp(-5) < 1 % of the initial error, linear error dynamics

    f = jnp.array([0.3, -0.2, 0.25])  # N, world
    external = lambda t: (f, jnp.zeros(3))  # noqa: E731
    sc = _hover_scenario((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), 0.0, float(np.ceil(2.0 * t_settle)))
    estimates = []

    def step(params, state, meas, ref):
        state, cmd = mpc.mpc_step(params, state, meas, ref)
        estimates.append(state.kf_x[12:15].copy())
        return state, cmd

    log = fly(sc, c._replace(step=step), plant=JitRigidPlant(vehicle, DT, 10, external))
    est = np.asarray(estimates)
    a_true = np.asarray(f) / float(vehicle.mass)
    err = np.linalg.norm(est - a_true, axis=1) / np.linalg.norm(a_true)
    late = log.t >= t_settle
    # 5 %: the 1 % of the linear error dynamics plus the model's mismatch in the transient
    # (rotor lag of the thrust, drag term 0.01 v of a vehicle the force pushes)
    assert np.max(err[late]) < 0.05
    assert err[-1] < 0.01
    # and not faster than the derived time scale would allow: still far off at tau / 4
    assert err[int(round(0.25 * tau / DT))] > 0.3
    # the vehicle was pushed but held.  Not to zero: the model's attitude gains (0.85, 0.86)
    # are below the PID's unit steady-state gain, so the offset-free target asks for more
    # tilt than the force needs and the loop settles where its position feedback takes the
    # surplus back: about 8 mm for this force (LQR gains; the slow integrator then bleeds it)
    assert np.linalg.norm(log.p[-1] - log.ref_p[-1]) < 0.02


# --- (c) hover from a 1 m offset, (d) statistics ---------------------------------------------

OFFSET = np.array([0.6, -0.48, 0.64])  # |OFFSET| = 1 m
START = np.array([0.0, 0.0, 1.0])
HOVER_S = 8.0


@pytest.fixture(scope="module")
def hover_runs():
    vehicle = preset("hummingbird")
    sc = _hover_scenario(START, START + OFFSET, 0.5, HOVER_S)
    plant = JitRigidPlant(vehicle, DT, sc.substeps, no_external)
    out = {}
    for name, over in (("default", {}), ("no-integrator", {"integrator": False})):
        c = build_controller("mpc", _ctx(sc.vehicle), over)
        out[name] = (c, fly(sc, c, plant=plant), sc)
    return out


@pytest.mark.xdist_group("mpc-hover")  # one worker flies hover_runs (--dist loadgroup)
def test_hover_from_offset_converges(hover_runs):
    c, log, sc = hover_runs["default"]
    m = c.params.model
    # slowest closed-loop mode of the LQR on the prediction model (about 0.7 s)
    tau_cl = -m.Ts / np.log(np.max(np.abs(np.linalg.eigvals(m.A - m.B @ m.K_lqr))))
    assert tau_cl < 1.0
    e = log.ref_p - log.p
    dist = np.linalg.norm(e, axis=1)
    tilt = np.degrees(np.arccos(np.clip(log.R[:, 2, 2], -1.0, 1.0)))
    yaw = np.arctan2(log.R[:, 1, 0], log.R[:, 0, 0])
    # the commanded tilt is boxed at 25 deg; the attitude loop follows it with some overshoot
    assert np.max(tilt) < 30.0
    # thrust in the MPC's range [5, 20] m/s^2 (x mass) up to the 1/(cos cos) factor
    lo, hi = 5.0 * float(sc.vehicle.mass), 20.0 * float(sc.vehicle.mass) / np.cos(np.radians(30))
    assert np.all(log.cmd_thrust > lo) and np.all(log.cmd_thrust < hi)
    # without the integrator: plain exponential convergence; after the approach (< 3 s) the
    # residual of 1 m is below exp(-5 s / tau_cl) ~ 1e-3 m, we allow 5 mm
    _, log_ni, _ = hover_runs["no-integrator"]
    dist_ni = np.linalg.norm(log_ni.ref_p - log_ni.p, axis=1)
    assert dist_ni[-1] < 0.005
    assert np.max((log_ni.p - log_ni.ref_p) @ OFFSET) < 0.01  # no overshoot past the target
    # with the integrator (Ki = 0.2, inside the 0.4 m ball): it winds up during the approach,
    # int e ~ 0.4^2 / (2 * 0.5 m/s) ~ 0.16 m s -> Ki int e ~ 0.03 m/s^2 of extra push until the
    # observer absorbs it; against the loop's stiffness (1/tau_cl^2 ~ 2 s^-2) that is ~ 1.5 cm
    assert np.max((log.p - log.ref_p) @ OFFSET) < 0.03
    assert dist[-1] < 0.02
    assert np.max(dist[log.t > HOVER_S - 1.0]) < 0.02
    assert np.linalg.norm(log.v[-1]) < 0.01
    # yaw: psi'' = r_gain (K_yaw (psi_ref - psi) - psi'), zeta omega_n = r_gain / 2; the
    # 0.5 rad step decays inside 0.5 exp(-zeta omega_n t) / sqrt(1 - zeta^2); twice that
    pid = c.gains["attitude_pid"]
    wn = np.sqrt(pid["r_gain"] * c.gains["K_yaw"])
    zeta = pid["r_gain"] / (2.0 * wn)
    envelope = 0.5 * np.exp(-zeta * wn * HOVER_S) / np.sqrt(1.0 - zeta**2)
    assert abs(wrap_angle(yaw[-1] - 0.5, xp=np)) < 2.0 * envelope


@pytest.mark.xdist_group("mpc-hover")  # one worker flies hover_runs (--dist loadgroup)
def test_solve_stats_and_fallback_counter(hover_runs):
    c, log, _ = hover_runs["default"]
    s = mpc_stats.solve_stats(c)
    assert s == mpc_stats.solve_stats(c.params) == mpc_stats.solve_stats(c.state.stats)
    assert s["steps"] == len(log.t)
    assert s["fallbacks"] == 0 and s["observer_resets"] == 0
    assert s["statuses"] == {"solved": len(log.t)}
    # one solve time and one step time per step; the summary is their median and 99th
    # percentile (no bound on how long they take: the machine decides that)
    t, step = np.asarray(c.params.stats.solve_time_s), np.asarray(c.params.stats.step_time_s)
    assert t.shape == step.shape == (len(log.t),)
    assert np.all(np.isfinite(t)) and np.all(t > 0.0)
    assert s["solve_median_s"] == np.percentile(t, 50) and s["solve_p99_s"] == np.percentile(t, 99)
    assert s["step_median_s"] == np.percentile(step, 50)
    assert np.all(t <= step)  # the solve is timed inside the step

    # one OSQP iteration never converges: every step falls back to the LQR, which still holds
    vehicle = preset("hummingbird")
    cf = build_controller("mpc", _ctx(vehicle), {"solver": {"max_iter": 1, "polish": False}})
    sc = _hover_scenario(START, START + 0.3 * OFFSET, 0.0, 3.0)
    logf = fly(sc, cf, plant=JitRigidPlant(vehicle, DT, sc.substeps, no_external))
    sf = mpc_stats.solve_stats(cf)
    assert sf["fallbacks"] == sf["steps"] == len(logf.t)
    assert "solved" not in sf["statuses"]
    assert np.linalg.norm(logf.ref_p[-1] - logf.p[-1]) < 0.05
    cf.params.stats.reset()
    assert mpc_stats.solve_stats(cf)["steps"] == 0 and mpc_stats.solve_stats(cf)["fallbacks"] == 0
