"""Rotor model, paper Eq. (2) generalised: allocation, inverse allocation, motor lag.

Rotor ``i`` sits at ``(x_i, y_i)`` in the body frame (FLU) and spins with
direction ``d_i`` (+1 counter-clockwise seen from above, RotorS's
convention).  With thrust ``kf Omega_i^2`` along body z and the reaction
moment ``-d_i km kf Omega_i^2`` about body z, the wrench is ``A Omega^2``:

.. math::

    \\begin{bmatrix} f_u \\\\ M_{u,1} \\\\ M_{u,2} \\\\ M_{u,3} \\end{bmatrix}
    = \\begin{bmatrix} k_f & \\cdots \\\\ k_f y_i & \\cdots \\\\
      -k_f x_i & \\cdots \\\\ -d_i k_f k_m & \\cdots \\end{bmatrix}
      \\begin{bmatrix} \\Omega_1^2 \\\\ \\vdots \\\\ \\Omega_4^2 \\end{bmatrix}

The paper's Eq. (2) (rotor 1 at +x, 2 at -y, 3 at -x, 4 at +y; ``k_b``,
``k_d = k_b k_m``) is the case ``d = (+1, -1, +1, -1)``.
"""

from __future__ import annotations

import numpy as np


def allocation_matrix(positions_xy, directions, kf: float, km: float) -> np.ndarray:
    """``A`` with ``[T, Mx, My, Mz] = A Omega^2`` (rows), one column per rotor.

    Parameters
    ----------
    positions_xy : (n, 2) array_like
        Rotor positions in the body frame, m.
    directions : (n,) array_like
        Spin directions, +1 counter-clockwise from above, -1 clockwise.
    kf : float
        Thrust coefficient, N/(rad/s)^2.
    km : float
        Moment-to-thrust ratio, m.
    """
    xy = np.asarray(positions_xy, dtype=float)
    d = np.asarray(directions, dtype=float)
    ones = np.ones(len(d))
    return kf * np.stack([ones, xy[:, 1], -xy[:, 0], -d * km])


def plus_layout(arm_m: float) -> np.ndarray:
    """Positions of a "+" quadrotor: rotors at +x, +y, -x, -y (RotorS order)."""
    return arm_m * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


def ring_layout(arm_m: float, n: int, first_deg: float) -> np.ndarray:
    """``n`` rotors evenly on a circle of radius ``arm_m``, the first at ``first_deg``
    from body x towards body y (FLU), counter-clockwise seen from above."""
    a = np.radians(first_deg) + 2.0 * np.pi * np.arange(n) / n
    return arm_m * np.stack([np.cos(a), np.sin(a)], axis=1)


#: rotor layouts by name: (positions of a unit arm, spin directions, +1 counter-clockwise
#: seen from above); neighbours spin opposite ways so the yaw moments cancel at hover
LAYOUTS = {
    "quad+": (plus_layout(1.0), (-1.0, 1.0, -1.0, 1.0)),  # RotorS: +x cw, +y ccw, ...
    "quadx": (ring_layout(1.0, 4, 45.0), (-1.0, 1.0, -1.0, 1.0)),  # front-left first
    "hexa": (ring_layout(1.0, 6, 0.0), (-1.0, 1.0, -1.0, 1.0, -1.0, 1.0)),
}


def rotor_speed_command(A_inv, wrench_vec, speed_max, xp=None):
    """Inverse allocation with limits: ``Omega = sqrt(clip(A^{-1} w, 0, Omega_max^2))``
    (``xp``: the array module, default ``jax.numpy``; ``numpy`` for host code)."""
    if xp is None:
        from psta._jax import jnp as xp  # here: the layouts above are NumPy, importable without JAX

    sq = xp.einsum("...ij,...j->...i", A_inv, wrench_vec)
    return xp.sqrt(xp.clip(sq, 0.0, speed_max**2))


def motor_lag(speed, speed_cmd, dt, tau_up, tau_down):
    """RotorS's asymmetric first-order motor: ``x += (1 - exp(-dt/tau)) (u - x)``.

    ``tau = tau_up`` when speeding up, ``tau_down`` otherwise; ``tau = 0`` is
    an ideal motor.
    """
    from psta._jax import jnp

    tau = jnp.where(speed_cmd > speed, tau_up, tau_down)
    alpha = jnp.where(tau > 0.0, -jnp.expm1(-dt / jnp.where(tau > 0.0, tau, 1.0)), 1.0)
    return speed + alpha * (speed_cmd - speed)
