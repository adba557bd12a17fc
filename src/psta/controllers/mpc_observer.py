"""The MPC's 18-state Kalman disturbance observer (mav_disturbance_observer).

Part of the mav_control_rw baseline (:mod:`psta.controllers.mpc`, whose docstring
has the sources, the frames and the deviations from the original code).

**Kalman observer** (18 states ``[p, v, rpy, omega, F (m/s^2, world), M
(rad/s^2)]``, measurements ``z = [p, v, rpy]``, random-walk disturbances), run
every control step with the previous step's command ``[phi_c, theta_c,
psi_ref, T]``:

.. math::

    a = R\\,T e_3 - g e_3 - D v + F, \\quad
    \\dot\\omega_i = -2\\zeta_i\\omega_{n,i}\\omega_i - \\omega_{n,i}^2 \\eta_i
      + k_i \\omega_{n,i}^2 \\eta_{c,i} + M_i,

predicted by ``v += a dt``, ``p += v dt + a dt^2/2`` (same for the attitude),
covariance ``P = F P F^T + Q_d`` with ``F = e^{F_c dt}``, gain
``K = P H^T (H P H^T + R_d)^{-1}``, update ``x = x^- + K (z - H x^-)``,
``P = (I - K H) P``; then ``|omega| <= (3, 3, 2)`` rad/s,
``|F| <= (5, 5, 3)`` m/s^2, ``|M| <= 20`` rad/s^2; a non-finite state resets
the filter.  Models: roll ``(7.07, 0.72, 0.8)``, pitch ``(7.07, 0.76, 0.84)``,
yaw ``(5, 0.95, 1)`` as ``(omega_n rad/s, zeta, gain)``; noises per 0.01 s
step: ``q = (0.01, 0.025, 0.015, 0.02, 0.1, 0.1)``,
``r = (0.001, 0.0012, 0.01)``, ``P_0 = 0.1 I``.  ``Q_d`` is scaled by
``dt / 0.01 s`` and ``R_d`` by ``0.01 s / dt`` (identical at 100 Hz, the same
continuous-time filter at other rates).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta.geometry.so3 import wrap_angle

NK, NZ = 18, 9  #: observer state and measurement sizes
OBSERVER_REFERENCE_PERIOD_S = 0.01  #: the period the published observer noises are per-step for


class ObserverModel(NamedTuple):
    """Matrices and limits of the 18-state Kalman observer (numpy arrays)."""

    F: np.ndarray  #: (18, 18) ``exp(F_c dt)``, covariance transition
    Qd: np.ndarray  #: (18,) process noise variance per control step
    Rd: np.ndarray  #: (9,) measurement noise variance per control step
    P0: np.ndarray  #: (18,) initial covariance diagonal
    omega_n: np.ndarray  #: (3,) rad/s, attitude model natural frequencies
    zeta: np.ndarray  #: (3,) 1
    gain: np.ndarray  #: (3,) 1
    drag: np.ndarray  #: (3,) 1/s
    omega_limit: np.ndarray  #: (3,) rad/s
    force_limit: np.ndarray  #: (3,) m/s^2
    moment_limit: np.ndarray  #: (3,) rad/s^2
    dt: float  #: s
    g: float  #: m/s^2
    innovation_prior: bool  #: innovation against the prediction (True) or previous posterior


def observer_model(o: dict, dt: float, gravity: float) -> ObserverModel:
    """:class:`ObserverModel` from the resolved ``observer`` gains and the control period."""
    from scipy.linalg import expm  # here: listing the controllers imports no SciPy

    wn = np.array([o["roll_omega_rad_s"], o["pitch_omega_rad_s"], o["yaw_omega_rad_s"]])
    zeta = np.array([o["roll_damping"], o["pitch_damping"], o["yaw_damping"]])
    drag = np.asarray(o["drag_coefficients_1_s"])
    Fc = np.zeros((NK, NK))
    Fc[0:3, 3:6] = np.eye(3)
    Fc[3:6, 3:6] = -np.diag(drag)
    Fc[3:6, 12:15] = np.eye(3)
    Fc[6:9, 9:12] = np.eye(3)
    Fc[9:12, 6:9] = -np.diag(wn * wn)
    Fc[9:12, 9:12] = -np.diag(2.0 * zeta * wn)
    Fc[9:12, 15:18] = np.eye(3)
    scale = dt / OBSERVER_REFERENCE_PERIOD_S
    rep = lambda keys: np.repeat([o[k] for k in keys], 3)  # noqa: E731
    Qd = rep(("q_position", "q_velocity", "q_attitude", "q_angular_velocity", "q_force",
              "q_torque")) * scale
    Rd = rep(("r_position", "r_velocity", "r_attitude")) / scale
    P0 = rep(("P0_position", "P0_velocity", "P0_attitude", "P0_angular_velocity", "P0_force",
              "P0_torque"))
    return ObserverModel(
        F=expm(Fc * dt), Qd=Qd, Rd=Rd, P0=P0, omega_n=wn, zeta=zeta,
        gain=np.array([o["roll_gain"], o["pitch_gain"], o["yaw_gain"]]), drag=drag,
        omega_limit=np.asarray(o["omega_limit_rad_s"]),
        force_limit=np.asarray(o["force_limit_m_s2"]),
        moment_limit=np.asarray(o["moment_limit_rad_s2"]), dt=float(dt), g=float(gravity),
        innovation_prior=o["innovation"] == "predicted")


def observer_reset(ob: ObserverModel, p, v, rpy, w):
    """Filter state ``[p, v, rpy, omega, 0, 0]`` and covariance ``diag(P_0)``."""
    x = np.concatenate([p, v, rpy, w, np.zeros(6)])
    return x, np.diag(ob.P0)


def observer_step(ob: ObserverModel, x, P, z, R_wb, cmd):
    """One predict/update cycle of the Kalman observer.

    Parameters
    ----------
    ob : ObserverModel
    x : (18,) ndarray
        Previous estimate ``[p, v, rpy, omega, F (m/s^2 world), M (rad/s^2)]``.
    P : (18, 18) ndarray
        Its covariance.
    z : (9,) ndarray
        Measurement ``[p (m), v (m/s), rpy (rad)]``, world.
    R_wb : (3, 3) ndarray
        Measured attitude, body -> world.
    cmd : (4,) ndarray
        Command applied over the last period: ``[roll, pitch, yaw (rad), T (m/s^2)]``.

    Returns
    -------
    x, P : the new estimate and covariance; ``ok`` False when it was not finite.
    """
    dt = ob.dt
    p, v, att, w, F, Mx = x[0:3], x[3:6], x[6:9], x[9:12], x[12:15], x[15:18]
    acc = R_wb[:, 2] * cmd[3] - np.array([0.0, 0.0, ob.g]) - ob.drag * v + F
    target = np.array([cmd[0], cmd[1], att[2] + wrap_angle(cmd[2] - att[2], xp=np)])
    wn2 = ob.omega_n * ob.omega_n
    alpha = -2.0 * ob.zeta * ob.omega_n * w - wn2 * att + ob.gain * wn2 * target + Mx
    x_pred = np.concatenate([p + v * dt + 0.5 * acc * dt * dt, v + acc * dt,
                             att + w * dt + 0.5 * alpha * dt * dt, w + alpha * dt, F, Mx])
    P = ob.F @ P @ ob.F.T
    P[np.diag_indices(NK)] += ob.Qd
    S = P[:NZ, :NZ] + np.diag(ob.Rd)
    K = np.linalg.solve(S, P[:NZ, :]).T  # P H^T S^{-1}, S and P symmetric
    y = z - (x_pred if ob.innovation_prior else x)[:NZ]
    y[6:9] = wrap_angle(y[6:9], xp=np)
    x_new = x_pred + K @ y
    P = P - K @ P[:NZ, :]
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(x_new)):
        return x_new, P, False
    x_new[9:12] = np.clip(x_new[9:12], -ob.omega_limit, ob.omega_limit)
    x_new[12:15] = np.clip(x_new[12:15], -ob.force_limit, ob.force_limit)
    x_new[15:18] = np.clip(x_new[15:18], -ob.moment_limit, ob.moment_limit)
    return x_new, P, True

