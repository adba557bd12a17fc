"""Yaw profiles for any trajectory kind: a constant turn rate, or facing the velocity.

Each takes a trajectory ``t -> Reference`` and returns one with its yaw and yaw
rate replaced (branch-free JAX, like the kinds of :mod:`psta.scenarios.trajectories`).
"""

from __future__ import annotations

import numpy as np

from psta._jax import jnp
from psta.scenarios.piecewise import PiecewisePoly, piecewise_evaluator
from psta.scenarios.trajectories import Trajectory


def with_yaw_rate(traj: Trajectory, yaw0: float, rate_rad_s: float) -> Trajectory:
    r"""``traj`` with yaw turning at a constant rate: :math:`\psi = \psi_0 + \dot\psi t`."""

    def ref(t):
        r = traj(t)
        z = 0.0 * t
        return r._replace(yaw=jnp.asarray(yaw0 + rate_rad_s * t + z, dtype=jnp.float64),
                          yaw_rate=jnp.asarray(rate_rad_s + z, dtype=jnp.float64))

    return ref


MAX_YAW_SAMPLES = 20_000  #: samples of the heading over one span (:func:`facing_velocity`)


def heading_samples(traj: Trajectory, t, min_speed_m_s: float, fallback: float):
    r"""Unwrapped heading of the horizontal velocity and its rate at the times ``t`` (NumPy).

    .. math::

        \psi = \operatorname{atan2}(v_y, v_x), \qquad
        \dot\psi = \frac{v_x a_y - v_y a_x}{v_x^2 + v_y^2}

    where the horizontal speed exceeds ``min_speed_m_s``; elsewhere the last
    such heading is held (rate 0), before the first one the first one (the
    direction it will first move in), and ``fallback`` when it never moves.
    ``np.unwrap`` removes the 2 pi jumps of atan2.
    """
    from psta._jax import jax

    r = jax.jit(jax.vmap(traj))(jnp.asarray(t, dtype=jnp.float64))
    v, a = np.asarray(r.v), np.asarray(r.a)
    speed2 = v[:, 0] ** 2 + v[:, 1] ** 2
    moving = speed2 > min_speed_m_s**2
    if not moving.any():
        return np.full(len(t), float(fallback)), np.zeros(len(t))
    idx = np.where(moving, np.arange(len(t)), 0)
    idx = np.maximum.accumulate(idx)
    first = int(np.argmax(moving))
    idx[:first] = first
    psi = np.unwrap(np.arctan2(v[idx, 1], v[idx, 0]))
    with np.errstate(all="ignore"):
        rate = np.where(moving, (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / speed2, 0.0)
    return psi, rate


def _hermite_pp(t, psi, rate) -> PiecewisePoly:
    """Cubic Hermite pieces through values ``psi`` and slopes ``rate`` at ``t`` (C1)."""
    h = np.diff(t)
    y0, y1, m0, m1 = psi[:-1], psi[1:], rate[:-1] * h, rate[1:] * h
    c = np.stack([y0, m0, 3 * (y1 - y0) - 2 * m0 - m1, 2 * (y0 - y1) + m0 + m1], axis=1)
    return PiecewisePoly(np.asarray(t, float), c[:, :, None])


def facing_velocity(traj: Trajectory, start_s: float, end_s: float, period_s: float | None,
                    min_speed_m_s: float = 0.05, fallback: float = 0.0) -> Trajectory:
    r"""``traj`` with yaw facing its horizontal velocity (:func:`heading_samples`).

    Unwrapping needs the history of the heading, so it is sampled once, at
    build time, and interpolated at run time by cubic Hermite pieces through
    the sampled heading and its analytic rate (the shared piecewise
    evaluator; yaw rate is the exact derivative of the interpolated yaw, and
    on a circle both are exact).  Sampling spacing:
    ``max(1 ms, span / 20000)``, at least 2000 pieces per span.

    * Motion that ends (``period_s`` None): the span is ``[start_s, end_s]``,
      where the trajectory moves; outside it the heading holds (rate 0).
    * Periodic motion (``period_s = P``): two periods are sampled, the first
      (which starts from the direction it will first move in) and the second
      (which starts from the heading held at the end of the previous
      period); every later period repeats the second, advanced by its net
      turn :math:`\Delta\psi` (``2 pi`` per loop of a circle, 0 for a figure
      eight): :math:`\psi(t) = \psi_2(P + ((t - P) \bmod P)) + m \Delta\psi`,
      :math:`m = \lfloor (t - P) / P \rfloor`, branch-free in JAX, so any
      duration costs the same.
    """
    span = 2.0 * period_s if period_s is not None else max(end_s - start_s, 0.0)
    if span <= 0.0:
        return with_yaw_rate(traj, fallback, 0.0)
    n = 2 * (int(min(MAX_YAW_SAMPLES, max(2000, np.ceil(span / 1e-3)))) // 2)  # even
    t0 = 0.0 if period_s is not None else start_s
    ts = t0 + np.linspace(0.0, span, n + 1)
    psi, rate = heading_samples(traj, ts, min_speed_m_s, fallback)
    head = piecewise_evaluator(_hermite_pp(ts, psi, rate), 1)
    if period_s is None:
        def ref(t):
            r, y = traj(t), head(t)
            return r._replace(yaw=y[0, 0], yaw_rate=y[1, 0])

        return ref

    P = float(period_s)
    turn = float(psi[-1] - psi[n // 2])

    def ref(t):
        later = t >= P
        m = jnp.floor((t - P) / P)
        local = jnp.where(later, P + jnp.clip((t - P) - m * P, 0.0, P), t)
        y = head(local)
        return traj(t)._replace(yaw=y[0, 0] + jnp.where(later, m, 0.0) * turn,
                                yaw_rate=y[1, 0])

    return ref
