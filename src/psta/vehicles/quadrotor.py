"""Rigid-body quadrotor on SE(3), paper Eq. (1), with rotors and actuator clamps.

.. math::

    \\dot p = v, \\quad \\dot R = R \\hat\\omega, \\quad
    m \\dot v = -m g e_3 + f_u R e_3 + f_{ext} - D v, \\quad
    J \\dot\\omega = -\\omega \\times J \\omega + M_u + M_{ext}

World z up, body FLU, ``f_ext`` in the world frame, ``M_ext`` in the body
frame; ``D`` is a linear drag (the platform's ``mu = 0.85 N s/m``), zero in
the paper's Eq. (1).

Integration: Runge-Kutta-Munthe-Kaas of order 4 (RKMK4).  Over one
sub-step ``R = R_0 exp(theta^)`` and the classic RK4 runs on
``(p, v, theta, omega)`` with ``theta' = Jr^{-1}(theta) omega``; the new
attitude is ``R_0 exp(theta_1^)``, which stays on SO(3) to round-off.  The
command is held over the control period; the plant takes ``substeps``
sub-steps per control step, and the motor lag advances every sub-step.

Actuators (``actuator`` in :func:`quad_params`):

``"wrench"``
    the commanded wrench is applied, clamped to ``thrust in [T_min, T_max]``
    and ``|M_i| <= M_max,i`` (the platform nonlinearquad's model: no mixer).
``"rotors"``
    Eq. (2): inverse allocation with rotor-speed limits, asymmetric
    first-order motor lag, forward allocation, then the same clamps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from psta._jax import jax, jnp
from psta.core.types import Measurement, Wrench
from psta.geometry import so3
from psta.vehicles.rotors import motor_lag, rotor_speed_command

E3 = np.array([0.0, 0.0, 1.0])  #: world z (NumPy: no JAX backend at import)


class QuadParams(NamedTuple):
    """Physical parameters of the rigid-body plant (all arrays; batchable)."""

    mass: jnp.ndarray  #: kg
    J: jnp.ndarray  #: (3, 3) inertia about the CoM, body frame, kg m^2
    g: jnp.ndarray  #: gravity, m/s^2
    drag: jnp.ndarray  #: (3,) linear drag, N s/m, world axes
    thrust_min: jnp.ndarray  #: N
    thrust_max: jnp.ndarray  #: N
    moment_max: jnp.ndarray  #: (3,) N m
    rotors: jnp.ndarray  #: 1.0 = rotor model (Eq. 2), 0.0 = wrench actuator
    allocation: jnp.ndarray  #: (4, 4) [T, Mx, My, Mz] = A Omega^2
    allocation_inv: jnp.ndarray  #: (4, 4)
    rotor_speed_max: jnp.ndarray  #: rad/s
    tau_up: jnp.ndarray  #: s, motor time constant when speeding up (0 = ideal)
    tau_down: jnp.ndarray  #: s, when slowing down


class QuadState(NamedTuple):
    """Plant state."""

    p: jnp.ndarray  #: (3,) m, world
    v: jnp.ndarray  #: (3,) m/s, world
    R: jnp.ndarray  #: (3, 3) body -> world
    w: jnp.ndarray  #: (3,) rad/s, body
    rotor_speed: jnp.ndarray  #: (4,) rad/s (unused by the wrench actuator)
    #: (3,) specific force at the state's instant, m/s^2, body (:func:`specific_force`;
    #: zero, as in free fall, until a step or :func:`hover_start` sets it)
    f_sp: jnp.ndarray = np.zeros(3)


ExternalWrench = Callable[[jnp.ndarray], tuple[jnp.ndarray, jnp.ndarray]]


def no_external(t):
    """No external wrench: ``(0 N, 0 N m)``."""
    return jnp.zeros(3), jnp.zeros(3)


def quad_state(p=(0, 0, 0), v=(0, 0, 0), rpy=(0, 0, 0), w=(0, 0, 0), rotor_speed=(0, 0, 0, 0),
               xp=jnp):
    """Plant state from position, velocity, ZYX Euler angles ``(roll, pitch, yaw)`` and rates
    (``xp``: the array module, ``numpy`` for host code such as the scenario loader)."""
    f = lambda x: xp.asarray(x, dtype=xp.float64)  # noqa: E731
    return QuadState(p=f(p), v=f(v), R=so3.from_euler_zyx(f(rpy), xp=xp), w=f(w),
                     rotor_speed=f(rotor_speed))


def inertia_inverse(J):
    """Inverse of a symmetric positive-definite 3 x 3 inertia, branch-free (1/(kg m^2)).

    LU without pivoting (safe for SPD matrices) with reciprocal pivots:
    ``J = L U``, ``J^{-1} = U^{-1} L^{-1}``.  For a diagonal ``J`` the result
    is exactly ``diag(1/J_ii)``, so ``J^{-1} @ x`` rounds as the LAPACK
    solve it replaces (OpenBLAS's triangular solve multiplies by the
    reciprocal pivots).  Pure element-wise JAX: no LAPACK call, so XLA fuses
    it and batches it under ``vmap``.
    """
    a = jnp.asarray(J)
    r0 = 1.0 / a[..., 0, 0]
    l10, l20 = a[..., 1, 0] * r0, a[..., 2, 0] * r0
    u11 = a[..., 1, 1] - l10 * a[..., 0, 1]
    u12 = a[..., 1, 2] - l10 * a[..., 0, 2]
    r1 = 1.0 / u11
    l21 = (a[..., 2, 1] - l20 * a[..., 0, 1]) * r1
    r2 = 1.0 / (a[..., 2, 2] - l20 * a[..., 0, 2] - l21 * u12)
    # U^{-1} (upper) and L^{-1} (unit lower)
    ui01 = -a[..., 0, 1] * r0 * r1
    ui12 = -u12 * r1 * r2
    ui02 = -(a[..., 0, 1] * ui12 + a[..., 0, 2] * r2) * r0
    li10, li21 = -l10, -l21
    li20 = l10 * l21 - l20
    z = jnp.zeros_like(r0)
    Ui = jnp.stack([jnp.stack([r0, ui01, ui02], -1), jnp.stack([z, r1, ui12], -1),
                    jnp.stack([z, z, r2], -1)], -2)
    one = jnp.ones_like(r0)
    Li = jnp.stack([jnp.stack([one, z, z], -1), jnp.stack([li10, one, z], -1),
                    jnp.stack([li20, li21, one], -1)], -2)
    return Ui @ Li


def _exp_e3(theta):
    """``exp(theta^) e3``, the third column of :func:`psta.geometry.so3.exp`.

    .. math:: e^{\\hat\\theta} e_3 = e_3 + a\\, \\theta \\times e_3
        + b\\, \\theta \\times (\\theta \\times e_3)
        = \\begin{pmatrix} a \\theta_y + b \\theta_x \\theta_z \\\\
          -a \\theta_x + b \\theta_y \\theta_z \\\\
          1 - b (\\theta_y^2 + \\theta_x^2) \\end{pmatrix}

    (``a, b`` :func:`psta.geometry.so3._sinc_terms`): the products of
    ``exp``'s matrix with its zeros left out, summed in the same order.
    """
    a, b = so3._sinc_terms(jnp.sum(theta * theta, -1))
    x, y, z = theta[..., 0], theta[..., 1], theta[..., 2]
    return jnp.stack([a * y + b * (z * x), b * (z * y) - a * x,
                      1.0 - b * (y * y + x * x)], -1)


def _derivs(params: QuadParams, R0, x, wrench: Wrench, f_ext, M_ext, J_inv, at_R0=False):
    """Time derivative of ``(p, v, theta, omega)`` at ``R = R0 exp(theta^)``.

    Only the body z axis ``R e3 = R0 (exp(theta^) e3)`` is needed; computing that
    column alone gives the same sums, in the same order, as ``(R0 exp(theta^)) e3``.
    ``at_R0``: ``theta`` is zero (RKMK4's first stage), where ``exp(0^) = I`` and
    ``Jr^{-1}(0) = I``, so ``R e3 = R0 e3`` and ``theta' = omega`` are taken as they are.
    """
    _p, v, theta, w = x
    body_z = R0[..., :, 2] if at_R0 else R0 @ _exp_e3(theta)
    force = wrench.thrust * body_z + f_ext - params.drag * v
    dv = force / params.mass - params.g * E3
    Jw = params.J @ w
    dw = J_inv @ (wrench.moment + M_ext - jnp.cross(w, Jw))
    return (v, dv, w if at_R0 else so3.right_jacobian_inv(theta) @ w, dw)


def rkmk4_substep(params: QuadParams, state: QuadState, wrench: Wrench, t, dt,
                  external: ExternalWrench = no_external, J_inv=None) -> QuadState:
    """One RKMK4 sub-step of Eq. (1) with the wrench held and ``external(t)`` sampled.

    ``J_inv`` is :func:`inertia_inverse` of ``params.J`` (computed here when
    not given; :func:`quad_step` computes it once per control period).
    """
    R0 = state.R
    x0 = (state.p, state.v, jnp.zeros(3), state.w)
    J_inv = inertia_inverse(params.J) if J_inv is None else J_inv

    def f(ext, x, at_R0=False):
        return _derivs(params, R0, x, wrench, *ext, J_inv, at_R0)

    def add(x, k, c):
        return tuple(a + c * b for a, b in zip(x, k, strict=True))

    mid = external(t + 0.5 * dt)  # stages 2 and 3 sample the same instant
    k1 = f(external(t), x0, at_R0=True)
    k2 = f(mid, add(x0, k1, 0.5 * dt))
    k3 = f(mid, add(x0, k2, 0.5 * dt))
    k4 = f(external(t + dt), add(x0, k3, dt))
    x1 = tuple(
        a + dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        for a, b1, b2, b3, b4 in zip(x0, k1, k2, k3, k4, strict=True)
    )
    return state._replace(p=x1[0], v=x1[1], R=R0 @ so3.exp(x1[2]), w=x1[3])


def clamp_wrench(params: QuadParams, wrench: Wrench) -> Wrench:
    """The actuator clamps: thrust in ``[T_min, T_max]``, ``|M_i| <= M_max,i``."""
    return Wrench(
        thrust=jnp.clip(wrench.thrust, params.thrust_min, params.thrust_max),
        moment=jnp.clip(wrench.moment, -params.moment_max, params.moment_max),
    )


def actuate(params: QuadParams, rotor_speed, cmd: Wrench, dt):
    """Advance the actuators one sub-step: ``(rotor_speed, applied wrench)``.

    With ``rotors = 1`` the command goes through inverse allocation, the speed
    limit and the motor lag, and the applied wrench is ``A Omega^2``; with
    ``rotors = 0`` it is the command itself.  Both are then clamped.
    """
    vec = jnp.concatenate([jnp.atleast_1d(cmd.thrust), cmd.moment])
    target = rotor_speed_command(params.allocation_inv, vec, params.rotor_speed_max)
    speed = motor_lag(rotor_speed, target, dt, params.tau_up, params.tau_down)
    out = params.allocation @ (speed * speed)
    use = params.rotors > 0.5
    applied = Wrench(thrust=jnp.where(use, out[0], cmd.thrust),
                     moment=jnp.where(use, out[1:], cmd.moment))
    return jnp.where(use, speed, rotor_speed), clamp_wrench(params, applied)


def specific_force(params: QuadParams, R, v, thrust, f_ext):
    r"""What an accelerometer at the centre of mass reads, m/s^2, body (Eq. (1)).

    .. math::

        f_{sp} = R^T (\dot v + g e_3) = \frac{f_u}{m} e_3 + \frac{1}{m} R^T (f_{ext} - D v)

    ``thrust`` N along body z, ``f_ext`` N world, ``v`` m/s world.  Gravity is
    not sensed: in hover the reading is ``+g e3``.
    """
    return thrust / params.mass * E3 + R.T @ (f_ext - params.drag * v) / params.mass


def hover_start(params: QuadParams, state: QuadState, xp=jnp) -> QuadState:
    """``state`` with the rotors at hover speed and the accelerometer reading hover thrust.

    The specific force of :func:`specific_force` with the thrust ``m g`` and no
    external force: the instant before the first step of a flight that starts in
    hover (no spin-up transient).  ``xp``: the array module of ``params`` and ``state``
    (``numpy`` for host code).
    """
    f_sp = specific_force(params, state.R, state.v, params.mass * params.g, xp.zeros(3))
    return state._replace(rotor_speed=hover_rotor_speed(params, xp), f_sp=f_sp)


def quad_step(params: QuadParams, state: QuadState, cmd: Wrench, t, dt, substeps: int = 1,
              external: ExternalWrench = no_external):
    """Advance the plant over one control period ``dt`` with ``cmd`` held.

    Returns
    -------
    state : QuadState
        State at ``t + dt``, its specific force (:func:`specific_force`) from the
        last sub-step's applied thrust and ``external(t + dt)``.
    applied : Wrench
        Mean wrench the actuators produced over the period.
    """
    h = dt / substeps
    J_inv = inertia_inverse(params.J)

    def body(i, carry):
        st, thrust_sum, moment_sum, _last = carry
        speed, applied = actuate(params, st.rotor_speed, cmd, h)
        st = rkmk4_substep(params, st._replace(rotor_speed=speed), applied, t + i * h, h, external,
                           J_inv)
        return st, thrust_sum + applied.thrust, moment_sum + applied.moment, applied.thrust

    state, ts, ms, last = jax.lax.fori_loop(0, substeps, body, (state, 0.0, jnp.zeros(3), 0.0))
    f_end, _ = external(t + dt)
    state = state._replace(f_sp=specific_force(params, state.R, state.v, last, f_end))
    return state, Wrench(thrust=ts / substeps, moment=ms / substeps)


def measure(state: QuadState) -> Measurement:
    """Noise-free measurement of the base: pose, velocities and specific force."""
    return Measurement(p=state.p, v=state.v, R=state.R, w=state.w, f_sp=state.f_sp)


def hover_rotor_speed(params: QuadParams, xp=jnp):
    """Rotor speeds that produce ``m g`` with zero moment (rad/s; ``xp``: the array module)."""
    mass, g, A_inv, speed_max = (xp.asarray(x) for x in (params.mass, params.g,
                                                         params.allocation_inv,
                                                         params.rotor_speed_max))
    vec = xp.concatenate([xp.atleast_1d(mass * g), xp.zeros(3)])
    return rotor_speed_command(A_inv, vec, speed_max, xp)


def as_numpy(params: QuadParams) -> dict:
    """Parameters as plain floats/lists (for reports and ``metrics.json``)."""
    return {k: np.asarray(v).tolist() for k, v in params._asdict().items()}
