"""Prediction model and offset-free targets of the linear MPC.

Part of the mav_control_rw baseline (:mod:`psta.controllers.mpc`, whose docstring
has the sources, the frames and the deviations from the original code).

**Prediction model** (continuous time, state
``x = [p, v, phi_W, theta_W]`` in R^8, roll/pitch expressed in the yaw frame,
input ``u = [phi_cmd, theta_cmd, a_z - g]``, disturbance ``d`` in R^3, world
accelerations):

.. math::

    \\dot p = v, \\quad
    \\dot v_x = -k_x v_x + g\\,\\theta_W + d_x, \\quad
    \\dot v_y = -k_y v_y - g\\,\\phi_W + d_y, \\quad
    \\dot v_z = -k_z v_z + u_3 + d_z,

    \\dot\\phi_W = (K_\\phi \\phi_{cmd} - \\phi_W)/\\tau_\\phi, \\qquad
    \\dot\\theta_W = (K_\\theta \\theta_{cmd} - \\theta_W)/\\tau_\\theta

with ``k = (0.01, 0.01, 0)`` 1/s, ``tau = (0.2, 0.23)`` s, ``K = (0.85, 0.86)``.
It is discretised with a zero-order hold at ``T_s = 0.1`` s,
``A = e^{A_c T_s}``, ``[B, B_d] = \\int_0^{T_s} e^{A_c s} ds\\,[B_c, B_{d,c}]``
(the original approximates the integral by a 100-point Riemann sum; we take
the exact value from one augmented matrix exponential).

**Offset-free target** (per preview point ``r_i = [p_ref, v_ref]``):

.. math::

    \\begin{bmatrix} A - I & B \\\\ C & 0 \\end{bmatrix}
    \\begin{bmatrix} x_{ss} \\\\ u_{ss} \\end{bmatrix} =
    \\begin{bmatrix} -B_d \\hat d \\\\ r_i \\end{bmatrix},
    \\qquad C = [I_6\\; 0],

solved in the least-squares sense with the left pseudo-inverse (14 equations,
11 unknowns; exact when ``r_i`` is a steady state).  ``\\hat d`` is the
observer's force estimate, minus ``diag(K_i) \\int e_p dt`` when the
integrator is on (error ``e_p = p_ref - p``, reset outside a ball of 0.4 m,
clamped to +-2 m s, ``K_i = 0.2``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

NX, NU, ND, NY = 8, 3, 3, 6  #: MPC state, input, disturbance, tracked-output sizes


def continuous_model(g, tau, gain, drag):
    """Continuous-time ``(A_c, B_c, B_d,c)`` of the 8-state model (module docstring).

    Parameters
    ----------
    g : float
        Gravity, m/s^2.
    tau : (2,) array_like
        Roll and pitch time constants, s.
    gain : (2,) array_like
        Roll and pitch steady-state gains, 1.
    drag : (3,) array_like
        Linear drag per unit mass, 1/s, world axes.
    """
    A = np.zeros((NX, NX))
    A[0:3, 3:6] = np.eye(3)
    A[3:6, 3:6] = -np.diag(drag)
    A[3, 7] = g
    A[4, 6] = -g
    A[6, 6], A[7, 7] = -1.0 / tau[0], -1.0 / tau[1]
    B = np.zeros((NX, NU))
    B[5, 2] = 1.0
    B[6, 0], B[7, 1] = gain[0] / tau[0], gain[1] / tau[1]
    Bd = np.zeros((NX, ND))
    Bd[3:6, :] = np.eye(3)
    return A, B, Bd


def discretize(Ac, Bc, Ts):
    """Zero-order-hold discretisation from one matrix exponential.

    .. math::

        \\exp\\left(\\begin{bmatrix} A_c & B_c \\\\ 0 & 0 \\end{bmatrix} T_s\\right)
        = \\begin{bmatrix} A & B \\\\ 0 & I \\end{bmatrix}
    """
    n, m = Bc.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = Ac, Bc
    from scipy.linalg import expm  # here: listing the controllers imports no SciPy

    E = expm(big * Ts)
    return E[:n, :n], E[:n, n:]


class MPCModel(NamedTuple):
    """Discrete model, weights and limits of the MPC (numpy arrays)."""

    A: np.ndarray  #: (8, 8)
    B: np.ndarray  #: (8, 3)
    Bd: np.ndarray  #: (8, 3), m/s^2 disturbance -> state
    Q: np.ndarray  #: (8, 8) state weight
    R: np.ndarray  #: (3, 3) input weight
    R_delta: np.ndarray  #: (3, 3) input-rate weight
    P: np.ndarray  #: (8, 8) terminal weight, DARE solution
    K_lqr: np.ndarray  #: (3, 8) ``u - u_ss = -K (x - x_ss)``
    ss_pinv: np.ndarray  #: (11, 14) left pseudo-inverse of the steady-state matrix
    u_min: np.ndarray  #: (3,) rad, rad, m/s^2 (``a_z - g``)
    u_max: np.ndarray  #: (3,)
    Ts: float  #: prediction step, s
    n_points: int  #: prediction points ``x_0 .. x_{N-1}`` (``N - 1`` moves)
    g: float  #: m/s^2


def build_model(g: dict, gravity: float) -> MPCModel:
    """:class:`MPCModel` from resolved gains (:data:`psta.controllers.mpc.MPC_SCHEMA`)."""
    Ac, Bc, Bdc = continuous_model(gravity, (g["roll_time_constant_s"], g["pitch_time_constant_s"]),
                                   (g["roll_gain"], g["pitch_gain"]), g["drag_coefficients_1_s"])
    Ts = g["prediction_step_s"]
    A, BB = discretize(Ac, np.hstack([Bc, Bdc]), Ts)
    B, Bd = BB[:, :NU], BB[:, NU:]
    Q = np.diag([*g["q_position"], *g["q_velocity"], *g["q_attitude"]])
    R = np.diag(g["r_command"])
    R_delta = np.diag(g["r_delta_command"])
    from scipy.linalg import solve_discrete_are

    P = solve_discrete_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(B.T @ P @ B + R, B.T @ P @ A)
    C = np.hstack([np.eye(NY), np.zeros((NY, NX - NY))])
    M = np.block([[A - np.eye(NX), B], [C, np.zeros((NY, NU))]])
    ss_pinv = np.linalg.solve(M.T @ M, M.T)
    roll, pitch = math.radians(g["roll_max_deg"]), math.radians(g["pitch_max_deg"])
    u_min = np.array([-roll, -pitch, g["thrust_min_m_s2"] - gravity])
    u_max = np.array([roll, pitch, g["thrust_max_m_s2"] - gravity])
    return MPCModel(A=A, B=B, Bd=Bd, Q=Q, R=R, R_delta=R_delta, P=P, K_lqr=K, ss_pinv=ss_pinv,
                    u_min=u_min, u_max=u_max, Ts=Ts, n_points=int(g["horizon_points"]),
                    g=gravity)


def steady_state(model: MPCModel, d, refs):
    """Offset-free targets for the preview points.

    Parameters
    ----------
    model : MPCModel
    d : (3,) array_like
        Disturbance, m/s^2, world.
    refs : (n, 6) array_like
        ``[p_ref (m), v_ref (m/s)]`` per preview point, world.

    Returns
    -------
    x_ss : (n, 8) ndarray
    u_ss : (n, 3) ndarray
        Least-squares solution of
        ``[A - I, B; C, 0] [x; u] = [-B_d d; r]`` for each point.
    """
    refs = np.atleast_2d(np.asarray(refs, dtype=float))
    rhs = np.empty((NX + NY, refs.shape[0]))
    rhs[:NX] = (-model.Bd @ np.asarray(d, dtype=float))[:, None]
    rhs[NX:] = refs.T
    sol = model.ss_pinv @ rhs
    return sol[:NX].T, sol[NX:].T

