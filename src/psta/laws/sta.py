"""Classic super-twisting controller (STA), explicit and implicit steps.

Sign convention of this package: ``sigma`` is desired minus actual, so the
plant's sliding dynamics are ``sigma' = -b u + perturbation``, and

.. math::

    u = k_1 \\lfloor \\sigma \\rceil^{1/2} + v, \\qquad \\dot v = k_2\\, \\mathrm{sgn}(\\sigma).

Schemes (``scheme``):

``"explicit"``
    forward Euler: ``u_k = k1 ⌊sigma_k⌉^{1/2} + v_k``, ``v_{k+1} = v_k + h k2 sgn(sigma_k)``.
``"implicit"``
    Brogliato, Polyakov & Efimov (IEEE TAC 2020): the sliding variable at the
    end of the step is predicted with the nominal model ``sigma' = -b u``,
    ``x = sigma_k - h b u_k``, and the law is evaluated at ``x``:

    .. math::

        x + h b k_1 \\lfloor x\\rceil^{1/2} + h^2 b k_2\\, \\mathrm{Sgn}(x) \\ni
            \\sigma_k - h b v_{k-1},\\qquad
        v_k = v_{k-1} + h k_2 \\,\\mathrm{Sgn}(x), \\quad u_k = k_1 \\lfloor x\\rceil^{1/2} + v_k.

Optional saturation ``|u| <= F``.  With ``conditioned=True`` the integrator
is conditioned on the saturated output as in Seeber & Reichhartinger 2020
(``v' ∈ k2 Sgn(u* - v)``); with ``conditioned=False`` it integrates as if
unsaturated (the wind-up reference).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta._jax import jnp
from psta.core.arrays import f64
from psta.laws.inclusion import solve_sta_inclusion, spow
from psta.laws.saturation import conditioned_integrator, guard, project
from psta.laws.validation import check, check_choice

SCHEMES = ("implicit", "explicit")


class STAParams(NamedTuple):
    """Super-twisting gains, scalars or per channel."""

    k1: jnp.ndarray  #: proportional gain, unit of u / unit of sigma^{1/2} (>= 0)
    k2: jnp.ndarray  #: integral gain, unit of u / s (>= 0)
    h: jnp.ndarray  #: control step, s (> 0)
    F: jnp.ndarray  #: saturation level (> 0, inf for none)
    b: jnp.ndarray  #: nominal input gain of ``sigma' = -b u`` used by the implicit step (> 0)


class STAState(NamedTuple):
    """Integrator and last output of the STA."""

    v: jnp.ndarray  #: integral term, unit of u
    u: jnp.ndarray  #: last output


def sta_params(k1, k2, h, F=None, b=1.0) -> STAParams:
    """Validate and pack STA gains; ``F=None`` means no saturation."""
    return STAParams(
        k1=f64(check("STA", "k1", k1, low=0.0, strict=False)),
        k2=f64(check("STA", "k2", k2, low=0.0, strict=False)),
        h=f64(check("STA", "h", h, low=0.0, strict=True)),
        F=f64(np.inf if F is None else check("STA", "F", F, low=0.0, strict=True)),
        b=f64(check("STA", "b", b, low=0.0, strict=True)),
    )


def sta_init(params: STAParams, shape=()) -> STAState:
    """Zero integrator for ``shape`` channels."""
    z = f64(np.zeros(np.broadcast_shapes(np.shape(params.k1), tuple(shape))))
    return STAState(v=z, u=z)


def sta_step(
    params: STAParams,
    state: STAState,
    sigma,
    lo=None,
    hi=None,
    *,
    scheme: str = "implicit",
    conditioned: bool = True,
):
    """One STA step ``(params, state, sigma) -> (state, u*)``; see the module docstring."""
    p, v0 = params, state.v
    sigma = jnp.asarray(sigma, dtype=jnp.float64)
    if scheme == "implicit":
        hb = p.h * p.b
        x, sel = solve_sta_inclusion(sigma - hb * v0, hb * p.k1, hb * p.h * p.k2)
        v_free = v0 + p.h * p.k2 * sel
        u = p.k1 * spow(x, 0.5) + v_free
    else:
        v_free = v0 + p.h * p.k2 * jnp.sign(sigma)
        u = p.k1 * spow(sigma, 0.5) + v0
    u_star = project(u, p.F, lo, hi)
    if conditioned:
        step = p.h * p.k2
        if scheme == "implicit":
            v_sat = conditioned_integrator(v0, u_star, step)
        else:
            v_sat = v0 + step * jnp.sign(u_star - v0)
        v_free = jnp.where(u_star != u, v_sat, v_free)
    new = guard(STAState(v=v_free, u=u_star), state, sigma)
    return new, new.u


def sta_options(scheme: str) -> dict:
    """Validate the static options of :func:`sta_step`."""
    return {"scheme": check_choice("STA", "scheme", scheme, SCHEMES)}
