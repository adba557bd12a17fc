"""Linear MPC with a Kalman disturbance observer: the mav_control_rw baseline.

A re-creation, from the facts in ``shared/docs/reference-systems.md`` (C) and
the structure of ``ethz-asl/mav_control_rw`` (``mav_linear_mpc``,
``mav_disturbance_observer``, ``mav_lowlevel_attitude_controller``), of the
disturbance-rejection MPC that Hentzen et al. 2019 compare against.  It is
*not* jittable: it solves a QP with OSQP on the host every control step and
returns a :class:`~psta.vehicles.types.Wrench` of numpy floats.

Frames: world z up (ENU), body FLU, as in mav_control_rw (RotorS is ENU/FLU).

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

**QP** (solved every control step, ``N = 20`` prediction points ``x_0 ..
x_{19}`` 0.1 s apart, i.e. ``M = N - 1 = 19`` moves, the dimensions of the
original's CVXGEN solver):

.. math::

    \\min_{u_0..u_{M-1}} \\sum_{k=1}^{M-1} \\|x_k - x_{ss,k}\\|_Q^2
      + \\|x_M - x_{ss,M}\\|_P^2
      + \\sum_{k=0}^{M-1} \\|u_k - u_{ss}\\|_R^2 + \\|u_k - u_{k-1}\\|_{R_\\Delta}^2

subject to ``x_{k+1} = A x_k + B u_k + B_d \\hat d``, ``x_0`` the measured state,
``u_{-1}`` the command of the previous *control* step (0.01 s earlier), and
``|phi_cmd|, |theta_cmd| <= 25 deg``, ``a_z in [5, 20] m/s^2``.
``Q = diag(40, 40, 60, 20, 20, 25, 20, 20)``, ``R = diag(35, 35, 2)``,
``R_Delta = diag(0.3, 0.3, 0.0025)`` (the original scales it by
``1/T * T = 1``, an operator-precedence slip we keep: the weight is used as
printed), ``P`` solves the discrete algebraic Riccati equation of
``(A, B, Q, R)`` and ``K_LQR = (B^T P B + R)^{-1} B^T P A``.

How the 0.01 s loop and the 0.1 s model meet (as in ``MPCQueue``): the
controller runs at the control period ``dt`` (``ctx.dt``); each step it takes
the reference at ``t + i T_s``, ``i = 0..N-1`` (every ``T_s/dt``-th entry of the
original's ``dt``-spaced queue), solves the QP from the current measurement and
applies ``u_0`` for one control period only (receding horizon); the rate
penalty couples ``u_0`` to the previous control step's command.  Our
:class:`~psta.vehicles.types.Reference` is one instant, so the preview is its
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

**Inner attitude PID** (``mav_lowlevel_attitude_controller``): its output is an
angular acceleration, rad/s^2 (the original multiplies it by the inertia and
subtracts ``J^{-1}(omega x J omega)`` before its rotor allocation):

.. math::

    \\alpha = \\begin{bmatrix}
      60 e_\\phi - 25 p + 1.0 \\Sigma e_\\phi \\\\
      60 e_\\theta - 22 q + 1.0 \\Sigma e_\\theta \\\\
      1.0 (r_c - r) \\end{bmatrix}, \\quad
    |\\Sigma e| \\le 0.6, \\qquad
    M_u = J \\alpha - \\omega \\times J \\omega

(``gyroscopic = "original"``; ``"compensate"`` adds it, the sign that cancels
the gyroscopic torque; ``"none"`` drops it).  ``e = (phi_c, theta_c) - (phi,
theta)``; ``p, q, r`` body rates.  The original sums the error once per call of
its odometry-rate loop (100 Hz); we add ``e dt / 0.01 s`` so the integral gain
is the same at any control rate.  The moment goes to our plant's ``Wrench``
directly (on the rotor plant, its inverse allocation plays the part of the
original's ``allocation^+ K^{-1} I`` map).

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

Deviations from the code, each small and on purpose: the drag enters the
prediction as ``-D v`` (the original adds ``+D v`` in its state prediction
while its covariance model uses ``-D``); the innovation is taken against the
prediction ``x^-`` (the original subtracts ``H x`` of the previous posterior;
``observer.innovation = "previous"`` restores that); the attitude innovation
is wrapped to ``(-pi, pi]``; the observer's first prediction uses a hover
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

Solve statistics: every step records the wall time of the OSQP update and
solve (``MPCStats``); :func:`solve_stats` reports the median, the 99th
percentile and the number of LQR fallbacks.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from psta.controllers.base import Controller, ControllerContext, register
from psta.schema import Field
from psta.vehicles.types import Measurement, Reference, Wrench

NX, NU, ND, NY = 8, 3, 3, 6  #: MPC state, input, disturbance, tracked-output sizes
NK, NZ = 18, 9  #: observer state and measurement sizes
OBSERVER_REFERENCE_PERIOD_S = 0.01  #: the period the published observer noises are per-step for
PID_REFERENCE_PERIOD_S = 0.01  #: the period the published PID sums its error at


# --- the prediction model -------------------------------------------------------------------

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
    E = sla.expm(big * Ts)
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
    """:class:`MPCModel` from resolved gains (see the schema)."""
    Ac, Bc, Bdc = continuous_model(gravity, (g["roll_time_constant_s"], g["pitch_time_constant_s"]),
                                   (g["roll_gain"], g["pitch_gain"]), g["drag_coefficients_1_s"])
    Ts = g["prediction_step_s"]
    A, BB = discretize(Ac, np.hstack([Bc, Bdc]), Ts)
    B, Bd = BB[:, :NU], BB[:, NU:]
    Q = np.diag([*g["q_position"], *g["q_velocity"], *g["q_attitude"]])
    R = np.diag(g["r_command"])
    R_delta = np.diag(g["r_delta_command"])
    P = sla.solve_discrete_are(A, B, Q, R)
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


# --- the QP -----------------------------------------------------------------------------------

class QPSolver:
    """The MPC's QP in OSQP, built once, warm-started, vectors updated each step.

    Decision variables ``z = [u_0 .. u_{M-1}, x_1 .. x_M]`` (``M = N - 1``), cost
    ``1/2 z^T W z - c^T z`` (half the module docstring's cost), constraints
    ``x_{k+1} - A x_k - B u_k = B_d d`` (``A x_0`` moved to the right-hand side
    for ``k = 0``) and the input box.  Only ``q = -c`` and the equality bounds
    change between steps.
    """

    def __init__(self, model: MPCModel, settings: dict):
        self.model = model
        M = model.n_points - 1
        if M < 1:
            raise ValueError("the MPC needs at least 2 prediction points")
        self.M = M
        nu, nx = NU * M, NX * M
        self.nu, self.nx = nu, nx
        # Hessian W
        Ruu = sp.kron(sp.eye(M), model.R + 2.0 * model.R_delta).tolil()
        Ruu[nu - NU:, nu - NU:] = model.R + model.R_delta
        off = sp.kron(sp.eye(M, k=-1) + sp.eye(M, k=1), -model.R_delta)
        Wu = (Ruu.tocsc() + off).tocsc()
        Wx = sp.block_diag([sp.kron(sp.eye(M - 1), model.Q), model.P]).tocsc() if M > 1 \
            else sp.csc_matrix(model.P)
        W = sp.block_diag([Wu, Wx], format="csc")
        # equality constraints
        Aeq_u = sp.kron(sp.eye(M), -model.B)
        Aeq_x = sp.eye(nx) - sp.kron(sp.eye(M, k=-1), model.A)
        Aeq = sp.hstack([Aeq_u, Aeq_x])
        Abox = sp.hstack([sp.eye(nu), sp.csc_matrix((nu, nx))])
        Acon = sp.vstack([Aeq, Abox], format="csc")
        self._l = np.concatenate([np.zeros(nx), np.tile(model.u_min, M)])
        self._u = np.concatenate([np.zeros(nx), np.tile(model.u_max, M)])
        from psta._extras import require

        osqp = require("osqp", "the MPC controller")
        self._osqp = osqp
        self.solver = osqp.OSQP()
        self.solver.setup(sp.triu(W, format="csc"), np.zeros(nu + nx), Acon, self._l.copy(),
                          self._u.copy(), **settings)

    def vectors(self, x0, x_ss, u_ss, u_prev, d):
        """Linear cost ``q`` and equality right-hand side for the current data.

        ``x_ss`` is ``(N, 8)`` (row 0 unused: ``x_0`` is fixed), ``u_ss`` ``(3,)``.
        """
        m = self.model
        M = self.M
        c_u = np.tile(m.R @ u_ss, M)
        c_u[:NU] += m.R_delta @ u_prev
        c_x = np.empty(NX * M)
        c_x[: NX * (M - 1)] = (x_ss[1:M] @ m.Q).ravel()  # Q symmetric
        c_x[NX * (M - 1):] = m.P @ x_ss[M]
        q = -np.concatenate([c_u, c_x])
        bd = m.Bd @ d
        beq = np.tile(bd, M)
        beq[:NX] += m.A @ x0
        return q, beq

    def solve(self, x0, x_ss, u_ss, u_prev, d):
        """Solve from the current data.

        Returns
        -------
        u : (M, 3) ndarray or None
            The input sequence, None when OSQP did not solve the problem.
        status : str
            OSQP's status text.
        """
        q, beq = self.vectors(x0, x_ss, u_ss, u_prev, d)
        self._l[: self.nx] = beq
        self._u[: self.nx] = beq
        self.solver.update(q=q, l=self._l, u=self._u)
        res = self.solver.solve(raise_error=False)
        status = self._osqp.SolverStatus
        ok = res.info.status_val in (status.OSQP_SOLVED, status.OSQP_SOLVED_INACCURATE)
        x = res.x
        if not ok or x is None or not np.all(np.isfinite(x[: self.nu])):
            return None, str(res.info.status)
        return x[: self.nu].reshape(self.M, NU).copy(), str(res.info.status)


# --- the Kalman disturbance observer ----------------------------------------------------------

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
        F=sla.expm(Fc * dt), Qd=Qd, Rd=Rd, P0=P0, omega_n=wn, zeta=zeta,
        gain=np.array([o["roll_gain"], o["pitch_gain"], o["yaw_gain"]]), drag=drag,
        omega_limit=np.asarray(o["omega_limit_rad_s"]),
        force_limit=np.asarray(o["force_limit_m_s2"]),
        moment_limit=np.asarray(o["moment_limit_rad_s2"]), dt=float(dt), g=float(gravity),
        innovation_prior=o["innovation"] == "predicted")


def observer_reset(ob: ObserverModel, p, v, rpy, w):
    """Filter state ``[p, v, rpy, omega, 0, 0]`` and covariance ``diag(P_0)``."""
    x = np.concatenate([p, v, rpy, w, np.zeros(6)])
    return x, np.diag(ob.P0)


def wrap(a):
    """Wrap angles to ``(-pi, pi]``, rad."""
    return np.arctan2(np.sin(a), np.cos(a))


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
    target = np.array([cmd[0], cmd[1], att[2] + wrap(cmd[2] - att[2])])
    wn2 = ob.omega_n * ob.omega_n
    alpha = -2.0 * ob.zeta * ob.omega_n * w - wn2 * att + ob.gain * wn2 * target + Mx
    x_pred = np.concatenate([p + v * dt + 0.5 * acc * dt * dt, v + acc * dt,
                             att + w * dt + 0.5 * alpha * dt * dt, w + alpha * dt, F, Mx])
    P = ob.F @ P @ ob.F.T
    P[np.diag_indices(NK)] += ob.Qd
    S = P[:NZ, :NZ] + np.diag(ob.Rd)
    K = np.linalg.solve(S, P[:NZ, :]).T  # P H^T S^{-1}, S and P symmetric
    y = z - (x_pred if ob.innovation_prior else x)[:NZ]
    y[6:9] = wrap(y[6:9])
    x_new = x_pred + K @ y
    P = P - K @ P[:NZ, :]
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(x_new)):
        return x_new, P, False
    x_new[9:12] = np.clip(x_new[9:12], -ob.omega_limit, ob.omega_limit)
    x_new[12:15] = np.clip(x_new[12:15], -ob.force_limit, ob.force_limit)
    x_new[15:18] = np.clip(x_new[15:18], -ob.moment_limit, ob.moment_limit)
    return x_new, P, True


# --- statistics, parameters, state ------------------------------------------------------------

@dataclass
class MPCStats:
    """Per-step solve times and LQR fallbacks, accumulated over every call (mutable)."""

    solve_time_s: list = field(default_factory=list)  #: wall time of OSQP update + solve, s
    step_time_s: list = field(default_factory=list)  #: wall time of the whole step, s
    fallbacks: int = 0  #: steps where OSQP failed and the LQR was used
    observer_resets: int = 0  #: steps where the observer state was not finite
    statuses: dict = field(default_factory=dict)  #: OSQP status text -> count

    @property
    def steps(self) -> int:
        return len(self.solve_time_s)

    def reset(self) -> None:
        """Forget everything recorded so far."""
        self.solve_time_s.clear()
        self.step_time_s.clear()
        self.fallbacks = self.observer_resets = 0
        self.statuses.clear()

    def summary(self) -> dict:
        """Median and 99th percentile of the solve and step times (s), and the counters."""
        st, tt = np.asarray(self.solve_time_s), np.asarray(self.step_time_s)
        q = lambda a, p: float(np.percentile(a, p)) if a.size else float("nan")  # noqa: E731
        return {"steps": self.steps, "solve_median_s": q(st, 50), "solve_p99_s": q(st, 99),
                "step_median_s": q(tt, 50), "step_p99_s": q(tt, 99),
                "fallbacks": self.fallbacks, "observer_resets": self.observer_resets,
                "statuses": dict(self.statuses)}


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


def euler_zyx(R):
    """``(roll, pitch, yaw)`` of ``R = Rz Ry Rx`` (body -> world), rad."""
    return np.array([math.atan2(R[2, 1], R[2, 2]), -math.asin(max(-1.0, min(1.0, R[2, 0]))),
                     math.atan2(R[1, 0], R[0, 0])])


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
    rpy = euler_zyx(Rwb)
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
    yaw_rate_c = float(np.clip(params.yaw_gain * wrap(yaw_ref - yaw) + float(ref.yaw_rate),
                               -params.yaw_rate_max, params.yaw_rate_max))
    # inner attitude PID -> angular acceleration (rad/s^2) -> moment (N m)
    g = params.pid
    e_att = np.array([roll_c - roll, pitch_c - pitch])
    lim = g["max_integrator_error"]
    att_int = np.clip(state.att_int + e_att * (params.dt / PID_REFERENCE_PERIOD_S), -lim, lim)
    alpha = np.array([
        g["roll_gain"] * e_att[0] - g["p_gain"] * w[0] + g["roll_int_gain"] * att_int[0],
        g["pitch_gain"] * e_att[1] - g["q_gain"] * w[1] + g["pitch_int_gain"] * att_int[1],
        g["r_gain"] * (yaw_rate_c - w[2]),
    ])
    moment = params.J @ alpha + params.gyro_sign * np.cross(w, params.J @ w)
    # the thrust the actuator can give; the observer is told this one (module docstring)
    thrust = min(max(params.mass * T, params.thrust_min), params.thrust_max)
    new = MPCState(started=True, kf_x=kf_x, kf_cov=kf_cov,
                   cmd=np.array([roll_c, pitch_c, yaw_ref, thrust / params.mass]),
                   u_prev=np.asarray(u, float), pos_int=pos_int, att_int=att_int, stats=stats)
    stats.step_time_s.append(time.perf_counter() - t_start)
    return new, Wrench(thrust=np.float64(thrust), moment=moment)


def solve_stats(obj: Any) -> dict:
    """Solve-time statistics of an MPC: a :class:`Controller`, its params, its state or stats.

    Returns
    -------
    dict
        ``steps``, ``solve_median_s``, ``solve_p99_s`` (wall time of the OSQP
        update and solve per step, s), ``step_median_s``, ``step_p99_s``,
        ``fallbacks`` (LQR steps), ``observer_resets`` and OSQP ``statuses``.
    """
    if isinstance(obj, MPCStats):
        return obj.summary()
    if isinstance(obj, Controller):
        obj = obj.params
    return obj.stats.summary()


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
def make_mpc(ctx: ControllerContext, gains: dict) -> Controller:
    """The mav_control_rw linear MPC with its observer and attitude PID (not jittable)."""
    g = gains
    if g["thrust_max_m_s2"] <= g["thrust_min_m_s2"]:
        raise ValueError(f"controller 'mpc' gains: thrust_max_m_s2 ({g['thrust_max_m_s2']}) "
                         f"must exceed thrust_min_m_s2 ({g['thrust_min_m_s2']})")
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
    return Controller(name="mpc", params=params, state=state, step=mpc_step, jittable=False,
                      gains=gains)
