"""Unit double integrator ``p'' = u + d(t)``: the 1-D test plant of the laws.

The step is exact for a zero-order-held ``u`` and the disturbance

.. math:: d(t) = d_0 + A \\sin(\\omega t),

so a closed loop on this plant differs from the continuous one only through
the controller's discretization and its zero-order hold.
"""

from __future__ import annotations

from typing import NamedTuple

from psta._jax import jnp


class Disturbance1D(NamedTuple):
    """``d(t) = d0 + A sin(omega t)``, in the plant's acceleration unit."""

    d0: float = 0.0  #: constant part
    A: float = 0.0  #: sinusoid amplitude
    omega: float = 1.0  #: sinusoid angular frequency, rad/s (> 0)


def double_integrator_step(p, v, u, t, h, dist: Disturbance1D):
    """Exact step of ``p'' = u + d(t)`` over ``[t, t + h]`` with ``u`` held.

    Returns
    -------
    p, v : Array
        Position and velocity at ``t + h``.
    """
    d0, A, w = dist
    c0, c1 = jnp.cos(w * t), jnp.cos(w * (t + h))
    s0, s1 = jnp.sin(w * t), jnp.sin(w * (t + h))
    dv = (u + d0) * h + A / w * (c0 - c1)
    dp = v * h + 0.5 * (u + d0) * h * h + A / w * h * c0 - A / (w * w) * (s1 - s0)
    return p + dp, v + dv
