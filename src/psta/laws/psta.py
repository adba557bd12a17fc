"""Proxy-based super-twisting algorithm (PSTA), one channel or many.

Continuous law (paper ``equ:u01_law``, with erratum 3 of
docs/psta-discretization applied to the output):

.. math::

    \\dot a_2 &= -c\\, a_2 + \\kappa_1 \\lfloor s \\rceil^{1/2} + v,
    \\qquad s = \\sigma_1 - a_2 - H \\dot a_2, \\\\
    \\dot v &\\in \\kappa_2\\, \\mathrm{Sgn}(u^\\ast / B - v), \\\\
    u &= K a_2 + B \\dot a_2, \\qquad u^\\ast = \\mathrm{Proj}_{[-F, F]}(u),

with ``c = K/B``, ``kappa_1 = F1/B``, ``kappa_2 = F2/B``.  ``a_2 = q - p`` is
the offset between the virtual proxy ``q`` and the plant ``p``; ``sigma_1`` is
the plant's sliding variable ``(p_d - p) + H (pd_dot - p_dot)``.

Three discretizations with step ``h`` (``scheme``):

``"implicit"``
    the exact implicit-Euler step (``equ:nominal_02`` solved in closed form,
    docs/psta-discretization section 2).  First-order convergent and free of
    numerical chattering.  Default.
``"printed"``
    the paper's closed form ``nominal_imp_lemma`` with errata 1-3 fixed
    (missing term of ``rho``, step factors on ``kappa_1, kappa_2``, output
    without the extra ``v``) and its approximation
    ``|y_k|^{1/2} -> |rho_{k-1}|^{1/2}`` *kept*.  Chattering-free, but a
    different discrete system: it does not converge to the continuous law as
    ``h -> 0`` (erratum 4).
``"explicit"``
    forward Euler of the same law: the chattering reference.

The implicit and printed steps return the proxy's rate ``a_2'`` from the step's own
quantities (the implicit ODE, :func:`_implicit_free`), and the output is
``u = K a_2 + B a_2'`` with ``a_2 = a_2^- + h a_2'``: the same numbers as the
discretization note's ``u = K a_2 + B (a_2 - a_2^-)/h``, without dividing a difference of
nearly equal offsets by ``h`` (in float32 at 1 kHz that difference is rounding noise,
amplified by ``B/h``).

Saturation is the conditioned super-twisting algorithm (``sat_active02``):
when ``|u| > F`` the output is ``u* = F sgn(u)`` and the integrator ``v``
moves towards ``u*/B`` by at most ``h kappa_2`` per step, so it cannot wind
up.  What the proxy does while saturated is the option ``saturated_proxy``:

``"coupled"`` (default)
    the proxy obeys the saturated coupling, ``K a_2 + B (a_2 - a_2^-)/h = u*``,
    as in Kikuuwe's PSMC: the proxy is dragged along with the plant and
    ``|a_2|`` stays bounded by about ``F/K``, so after a long saturation the
    law resumes from a proxy that is near the plant, without a stored offset
    to unwind.
``"kept"``
    the paper's text: ``a_2`` keeps the value of the unsaturated step.

Integral gain ``L`` (beyond the paper, which sets ``L = 0``; its
``PSMC_Continuous_Time`` has it): with ``a_1' = a_2`` the model part of the
proxy becomes ``-(K a_2 + L a_1)/B`` and the output ``u = L a_1 + K a_2 + B
a_2'``, so a constant disturbance no longer leaves the ``-d/K`` error.  In
the implicit step ``a_1 = a_1^- + h a_2`` is substituted, which only shifts
``c -> c' = c + h L / B`` and adds ``(L / B) a_1^-`` to the model part ``c' a_2^-``
(:func:`_model_part`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta._jax import jnp
from psta.core.arrays import f64
from psta.laws.inclusion import TINY, solve_sta_inclusion, spow
from psta.laws.saturation import conditioned_integrator, guard, project
from psta.laws.validation import check_choice, checked

SCHEMES = ("implicit", "printed", "explicit")
SATURATED_PROXY = ("coupled", "kept")


class PSTAParams(NamedTuple):
    """Continuous-time PSTA gains (paper ``equ:u01_law``), scalars or per channel.

    Units are those of the channel: for a position channel with ``sigma`` in m
    and ``u`` in m/s^2, ``K`` is 1/s^2, ``B`` 1/s, ``H`` s, ``F1``
    m^{1/2}/s^2, ``F2`` m/s^3 and ``F`` m/s^2.
    """

    K: jnp.ndarray  #: proportional gain of the proxy coupling (>= 0)
    B: jnp.ndarray  #: derivative gain of the proxy coupling (> 0)
    H: jnp.ndarray  #: sliding-surface time constant, s (>= 0)
    F1: jnp.ndarray  #: super-twisting proportional gain (>= 0)
    F2: jnp.ndarray  #: super-twisting integral gain (>= 0)
    F: jnp.ndarray  #: saturation level of the output (> 0)
    h: jnp.ndarray  #: control step, s (> 0)
    L: jnp.ndarray  #: integral gain on the proxy (>= 0; the paper: 0), unit of u / (sigma s)


class PSTAState(NamedTuple):
    """Proxy state of the PSTA, shape of the channels."""

    a: jnp.ndarray  #: proxy offset ``a_2 = q - p``, unit of sigma
    v: jnp.ndarray  #: super-twisting integrator ``v``, unit of u / B
    u: jnp.ndarray  #: last output ``u*``, unit of u
    a1: jnp.ndarray  #: integral of the proxy offset ``a_1``, unit of sigma x s


def psta_params(K, B, H, F1, F2, F, h, L=0.0) -> PSTAParams:
    """Validate and pack PSTA gains; raises ``ValueError`` naming a bad one."""
    return PSTAParams(**checked("PSTA", dict(K=K, B=B, H=H, F1=F1, F2=F2, F=F, h=h, L=L),
                                positive=("B", "F", "h")))


def psta_init(params: PSTAParams, shape=()) -> PSTAState:
    """Zero proxy state (proxy on the plant, integrator empty) for ``shape`` channels."""
    z = f64(np.zeros(np.broadcast_shapes(np.shape(params.K), tuple(shape))))
    return PSTAState(a=z, v=z, u=z, a1=z)


def _model_part(p: PSTAParams, a0, a1_0):
    """``(m0, 1 + h c')``: the proxy's model part ``m0 = c' a0 + (L/B) a1_0`` at the implicit
    step, ``c' = (K + h L)/B`` (``a_1 = a_1^- + h a_2`` substituted: ``L`` folded in)."""
    c = (p.K + p.h * p.L) / p.B
    return c * a0 + p.L / p.B * a1_0, 1.0 + p.h * c


def _implicit_free(p: PSTAParams, a0, v0, sigma, a1_0):
    """Unsaturated implicit-Euler step (docs/psta-discretization section 2): ``(a', v)``.

    The section's inclusion in ``w = h s_k``, divided by ``h``, in the sliding variable
    ``s = s_k`` itself:

    .. math::

        s + \\lambda_1 \\kappa_1 \\lfloor s\\rceil^{1/2}
          + \\lambda_1 h \\kappa_2\\, \\mathrm{Sgn}(s) \\ni
        \\sigma_1 - a_0 - \\lambda_1 (v_0 - m_0),
        \\qquad \\lambda_1 = \\frac{H + h}{1 + h c'}

    then ``v = v0 + h kappa_2 Sgn(s)`` and the proxy's rate from the implicit ODE,
    ``a' = (v - m0 + kappa_1 ⌊s⌉^{1/2}) / (1 + h c')`` (:func:`_model_part`), which
    equals the section's ``(a - a0)/h`` without forming that difference: in float32 the
    difference of two nearly equal offsets divided by a small ``h`` is rounding noise.
    """
    h, H = p.h, p.H
    k1, k2 = p.F1 / p.B, p.F2 / p.B
    m0, one_hc = _model_part(p, a0, a1_0)
    lam1 = (H + h) / one_hc
    s, sel = solve_sta_inclusion(sigma - a0 - lam1 * (v0 - m0), lam1 * k1, lam1 * h * k2)
    v = v0 + h * k2 * sel
    return (v - m0 + k1 * spow(s, 0.5)) / one_hc, v


def _printed_free(p: PSTAParams, a0, v0, sigma, a1_0):
    """The paper's ``nominal_imp_lemma`` with errata 1-3 fixed, approximation kept: ``(a', v)``.

    .. math::

        \\rho_{k-1} &= \\lambda_1 (a_{k-1} + h v_{k-1}) - (h\\sigma_{1,k} + H a_{k-1})
            \\quad\\text{(erratum 1)}\\\\
        \\kappa_3 &= \\lambda_1(\\sqrt h\\,\\kappa_1 |\\rho_{k-1}|^{1/2} + h^2 \\kappa_2)
            \\quad\\text{(erratum 2)}\\\\
        a_k &= \\lambda_2 z_k - \\lambda_2 \\mathrm{Proj}_{[-\\kappa_3,\\kappa_3]}(\\rho_{k-1}),
            \\quad z_k = h\\sigma_{1,k} + H a_{k-1} + \\rho_{k-1}\\\\
        v_k &= v_{k-1} - h\\kappa_2\\, \\mathrm{Proj}(\\rho_{k-1}) / \\kappa_3

    evaluated divided by ``h`` (``rho = h (lambda_1 (v0 - m0) - (sigma - a0))``,
    ``kappa_3 = h lambda_1 (kappa_1 |rho/h|^{1/2} + h kappa_2)``), and ``a_k`` as its rate
    ``(a_k - a_{k-1})/h = (v0 - m0)/(1 + h c') - Proj(rho/h)/(H + h)`` (as
    :func:`_implicit_free`: no difference of nearly equal offsets).
    """
    h, H = p.h, p.H
    k1, k2 = p.F1 / p.B, p.F2 / p.B
    m0, one_hc = _model_part(p, a0, a1_0)
    lam1 = (H + h) / one_hc
    rho = lam1 * (v0 - m0) - (sigma - a0)  # erratum 1, divided by h
    kappa3 = lam1 * (k1 * jnp.sqrt(jnp.abs(rho)) + h * k2)  # erratum 2, divided by h
    proj = jnp.clip(rho, -kappa3, kappa3)
    sel = jnp.clip(proj / jnp.maximum(kappa3, TINY), -1.0, 1.0)
    return (v0 - m0) / one_hc - proj / (H + h), v0 - h * k2 * sel


def _saturated(p, a0, v0, a1_0, a, v, u, lo, hi, saturated_proxy):
    """Conditioned-STA tail shared by the implicit and printed schemes."""
    u_star = project(u, p.F, lo, hi)
    sat = u_star != u
    v_sat = conditioned_integrator(v0, u_star / p.B, p.h * p.F2 / p.B)
    if saturated_proxy == "coupled":  # L a1_0 + K a + B (a - a0)/h = u* (a1 held)
        h = p.h
        a_sat = (h * u_star - h * p.L * a1_0 + p.B * a0) / (h * p.K + p.B)
        a = jnp.where(sat, a_sat, a)
    return a, jnp.where(sat, v_sat, v), u_star, sat


def psta_step(
    params: PSTAParams,
    state: PSTAState,
    sigma,
    lo=None,
    hi=None,
    *,
    scheme: str = "implicit",
    saturated_proxy: str = "coupled",
):
    """One PSTA step: ``(params, state, sigma) -> (state, u*)``.

    Parameters
    ----------
    params : PSTAParams
        Gains, broadcast against ``sigma``.
    state : PSTAState
        Proxy state after the previous step.
    sigma : array_like
        Sliding variable ``sigma_1,k`` of each channel.
    lo, hi : array_like, optional
        Extra run-time bounds on the output, intersected with ``[-F, F]``.
        The conditioned integrator sees the tightened bound, so a cascade
        that saturates downstream (thrust, tilt) feeds that back here.
    scheme : {"implicit", "printed", "explicit"}
        Discretization (module docstring).
    saturated_proxy : {"coupled", "kept"}
        Proxy behaviour while saturated (module docstring).

    Returns
    -------
    state : PSTAState
    u : Array
        The output ``u*_k``, always within ``[-F, F]``.  A non-finite
        ``sigma`` (or a non-finite result) leaves the state unchanged and
        repeats the previous output in that channel.
    """
    p, a0, v0, a1_0 = params, state.a, state.v, state.a1
    sigma = jnp.asarray(sigma, dtype=jnp.float64)
    if scheme == "explicit":
        a, v, u, a1 = _explicit(p, a0, v0, a1_0, sigma, lo, hi, saturated_proxy)
    else:
        free = _implicit_free if scheme == "implicit" else _printed_free
        a_dot, v = free(p, a0, v0, sigma, a1_0)
        a = a0 + p.h * a_dot
        u = p.L * (a1_0 + p.h * a) + p.K * a + p.B * a_dot  # erratum 3
        a, v, u, sat = _saturated(p, a0, v0, a1_0, a, v, u, lo, hi, saturated_proxy)
        a1 = jnp.where(sat, a1_0, a1_0 + p.h * a)  # held while saturated: no wind-up
    new = guard(PSTAState(a=a, v=v, u=u, a1=a1), state, sigma)
    return new, new.u


def _explicit(p: PSTAParams, a0, v0, a1_0, sigma, lo, hi, saturated_proxy):
    """Forward-Euler step: rates from the state at the start of the step.

    ``a_dot`` solves ``a_dot = -m0 + kappa_1 ⌊sigma - a0 - H a_dot⌉^{1/2} + v0``
    with the model part ``m0 = (K a0 + L a1)/B``, i.e.
    ``s + H kappa_1 ⌊s⌉^{1/2} = sigma - a0 - H (v0 - m0)`` in ``s``; the output
    is ``u = L a1 + K a0 + B a_dot``; ``v`` steps by ``h kappa_2 sgn(s)``, or by
    ``h kappa_2 sgn(u*/B - v0)`` while saturated.
    """
    k1, k2 = p.F1 / p.B, p.F2 / p.B
    model = (p.K * a0 + p.L * a1_0) / p.B
    s, _ = solve_sta_inclusion(sigma - a0 - p.H * (v0 - model), p.H * k1, 0.0)
    a_dot = -model + k1 * spow(s, 0.5) + v0
    u = p.B * (model + a_dot)
    u_star = project(u, p.F, lo, hi)
    sat = u_star != u
    if saturated_proxy == "coupled":
        a_dot = jnp.where(sat, u_star / p.B - model, a_dot)
    v = v0 + p.h * k2 * jnp.sign(jnp.where(sat, u_star / p.B - v0, s))
    return a0 + p.h * a_dot, v, u_star, jnp.where(sat, a1_0, a1_0 + p.h * a0)


def psta_options(scheme: str, saturated_proxy: str) -> dict:
    """Validate the static options of :func:`psta_step`."""
    return {
        "scheme": check_choice("PSTA", "scheme", scheme, SCHEMES),
        "saturated_proxy": check_choice(
            "PSTA", "saturated_proxy", saturated_proxy, SATURATED_PROXY
        ),
    }
