"""Saturation, conditioned integration and the non-finite guard shared by the laws.

These three pieces are the common tail of every 1-D law step here:

* the output projection ``u* = Proj_A(u)`` onto ``A = [max(-F, lo), min(F, hi)]``
  (paper, text after ``equ:u01_law``; ``lo``/``hi`` let a cascade tighten the
  bound at run time, e.g. the thrust left after vertical priority);
* the conditioned update of the super-twisting integrator while saturated
  (paper ``sat_active02``; Seeber & Reichhartinger 2020);
* the guard that keeps the previous state and output when an input or the
  new state is not finite, so a NaN never reaches the actuators.
"""

from __future__ import annotations

from psta._jax import jax, jnp


def project(u, F, lo=None, hi=None):
    """Project ``u`` onto ``[max(-F, lo), min(F, hi)]``.

    .. math:: u^\\ast = \\mathrm{Proj}_{\\mathcal A}(u)

    The result always lies in ``[-F, F]``, also when ``lo > hi`` (then it is
    ``min(F, hi)``).
    """
    lower = -F if lo is None else jnp.maximum(-F, lo)
    upper = F if hi is None else jnp.minimum(F, hi)
    return jnp.minimum(jnp.maximum(u, lower), upper)


def conditioned_integrator(v0, target, step):
    """Implicit-Euler step of ``v' ∈ k2 Sgn(target - v)`` with ``step = h k2``.

    .. math:: v_k = v_{k-1} + \\mathrm{Proj}_{[-h\\kappa_2, h\\kappa_2]}(u^\\ast/B - v_{k-1})

    (paper ``sat_active02`` with ``kappa_2 = F2/B`` the continuous gain,
    erratum 5 of docs/psta-discretization.)
    """
    return v0 + jnp.clip(target - v0, -step, step)


def guard(new_state, old_state, *inputs):
    """Keep ``old_state`` wherever an input or a field of ``new_state`` is not finite.

    The check is per channel (element-wise over the broadcast shape), so one
    bad channel does not freeze the others.
    """
    ok = None
    for x in (*inputs, *jax.tree_util.tree_leaves(new_state)):
        fin = jnp.isfinite(x)
        ok = fin if ok is None else ok & fin
    return jax.tree_util.tree_map(lambda n, o: jnp.where(ok, n, o), new_state, old_state)
