"""Closed loop of one 1-D law on the double integrator, compiled with ``lax.scan``.

Used by the law tests, the law benchmark and the law demo.  The sliding
variable is the plant's ``sigma = (p_d - p) + H (0 - p_dot)`` for a constant
target ``p_d``; a "wall" holds the plant at rest until ``release_s`` (the
wind-up test of docs/psta-discretization, section 2).
"""

from __future__ import annotations

from typing import NamedTuple

from psta._jax import jax, jnp
from psta.vehicles.double_integrator import Disturbance1D, double_integrator_step


class ChannelLog(NamedTuple):
    """Samples at ``t_k = k h`` (before the step): time, plant, sliding variable, output."""

    t: jnp.ndarray
    p: jnp.ndarray
    v: jnp.ndarray
    sigma: jnp.ndarray
    u: jnp.ndarray


def simulate_channel(
    step,
    params,
    state0,
    *,
    h: float,
    n_steps: int,
    target: float,
    H: float,
    dist: Disturbance1D | None = None,
    release_s: float = 0.0,
) -> ChannelLog:
    """Run ``n_steps`` of ``step(params, state, sigma) -> (state, u)`` in closed loop.

    All inputs broadcast, so ``params`` with a leading batch axis runs a
    batch of independent channels.
    """
    dist = Disturbance1D() if dist is None else dist
    shape = jnp.broadcast_shapes(*(jnp.shape(x) for x in jax.tree_util.tree_leaves(params)))
    zero = jnp.zeros(shape)

    def body(carry, k):
        state, p, v = carry
        t = k * h
        sigma = (target - p) - H * v
        state, u = step(params, state, sigma)
        p1, v1 = double_integrator_step(p, v, u, t, h, dist)
        held = t + h <= release_s
        p1, v1 = jnp.where(held, p, p1), jnp.where(held, v, v1)
        return (state, p1, v1), ChannelLog(t=t + zero, p=p, v=v, sigma=sigma, u=u)

    _, log = jax.lax.scan(body, (state0, zero, zero), jnp.arange(n_steps))
    return log
