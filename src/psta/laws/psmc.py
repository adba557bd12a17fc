"""Proxy-based sliding mode control (PSMC), Kikuuwe et al. 2010.

Continuous law (paper ``PSMC_Continuous_Time``):

.. math::

    \\sigma_1 &= p_d - p + H(\\dot p_d - \\dot p), \\\\
    0 &= L a_1 + K \\dot a_1 + B \\ddot a_1
         - F\\,\\mathrm{sgn}(\\sigma_1 - \\dot a_1 - H \\ddot a_1), \\\\
    u &= L a_1 + K \\dot a_1 + B \\ddot a_1,

with ``a_1' = a_2 = q - p`` (proxy minus plant) and ``a_1`` its integral.

Implicit (proxy-based) discretization with backward differences
``a_1,k = a_1,k-1 + h a_2,k`` and ``a_1'' ≈ (a_2,k - a_2,k-1)/h``.  With
``G = K + B/h + L h`` the inclusion in ``w = sigma - a_2 - H a_2'`` is
``u_free - G h w/(H + h) ∈ F Sgn(w)``; its solution is

.. math::

    u^\\ast_k &= \\mathrm{Proj}_{[-F, F]}(u_{free}), \\quad
    u_{free} = L a_{1,k-1} - \\tfrac{B}{h} a_{2,k-1}
              + G \\frac{h\\sigma_{1,k} + H a_{2,k-1}}{H + h}, \\\\
    a_{2,k} &= \\frac{h\\sigma_{1,k} + H a_{2,k-1} - h w_k}{H + h}, \\quad
    w_k = \\frac{(u_{free} - u^\\ast_k)(H + h)}{G h}.

While unsaturated ``w = 0`` and the proxy follows ``a_2 + H a_2' = sigma_1``,
so with a backward-difference velocity ``a_2 = p_d - p`` exactly and the
output is the discrete PID ``L sum(h e) + K e + B (e_k - e_{k-1})/h``.
While saturated ``a_1`` is held (conditional integration, as in
:mod:`psta.laws.psta`) and the proxy obeys ``L a_1 + K a_2 + B a_2' = u*``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta._jax import jnp
from psta.core.arrays import f64
from psta.laws.saturation import guard, project
from psta.laws.validation import checked


class PSMCParams(NamedTuple):
    """PSMC gains, scalars or per channel (units as in :class:`PSTAParams`; ``L`` 1/s^3)."""

    K: jnp.ndarray  #: proportional gain (>= 0)
    B: jnp.ndarray  #: derivative gain (> 0)
    H: jnp.ndarray  #: sliding-surface time constant, s (>= 0)
    F: jnp.ndarray  #: force limit (> 0)
    h: jnp.ndarray  #: control step, s (> 0)
    L: jnp.ndarray  #: integral gain (>= 0)


class PSMCState(NamedTuple):
    """Proxy state of the PSMC."""

    a1: jnp.ndarray  #: integral of the proxy offset, unit of sigma x s
    a2: jnp.ndarray  #: proxy offset ``q - p``, unit of sigma
    u: jnp.ndarray  #: last output


def psmc_params(K, B, H, F, h, L=0.0) -> PSMCParams:
    """Validate and pack PSMC gains; raises ``ValueError`` naming a bad one."""
    return PSMCParams(**checked("PSMC", dict(K=K, B=B, H=H, F=F, h=h, L=L),
                                positive=("B", "F", "h")))


def psmc_init(params: PSMCParams, shape=()) -> PSMCState:
    """Zero proxy state for ``shape`` channels."""
    z = f64(np.zeros(np.broadcast_shapes(np.shape(params.K), tuple(shape))))
    return PSMCState(a1=z, a2=z, u=z)


def psmc_step(params: PSMCParams, state: PSMCState, sigma, lo=None, hi=None):
    """One PSMC step ``(params, state, sigma) -> (state, u*)``; see the module docstring.

    ``lo``/``hi`` tighten the bound at run time as in :func:`psta_step`; a
    non-finite ``sigma`` keeps the state and repeats the previous output.
    """
    p = params
    sigma = jnp.asarray(sigma, dtype=jnp.float64)
    G = p.K + p.B / p.h + p.L * p.h
    base = (p.h * sigma + p.H * state.a2) / (p.H + p.h)
    u_free = p.L * state.a1 - p.B / p.h * state.a2 + G * base
    u = project(u_free, p.F, lo, hi)
    sat = u != u_free
    # saturated: the proxy obeys the coupling with a_1 held, L a_1 + K a_2 + B a_2' = u*
    a2_sat = (u - p.L * state.a1 + p.B / p.h * state.a2) / (p.K + p.B / p.h)
    a2 = jnp.where(sat, a2_sat, base - (u_free - u) / G)
    a1 = jnp.where(sat, state.a1, state.a1 + p.h * a2)  # held while saturated: no wind-up
    new = guard(PSMCState(a1=a1, a2=a2, u=u), state, sigma)
    return new, new.u
