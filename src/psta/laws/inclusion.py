"""Closed-form solution of the scalar inclusion behind every implicit STA step.

All implicit super-twisting steps in this package (PSTA, STA) reduce to one
monotone scalar inclusion in the unknown ``w``:

.. math::

    w + \\beta \\lfloor w \\rceil^{1/2} + \\gamma\\, \\mathrm{Sgn}(w) \\ni r,
    \\qquad \\beta, \\gamma \\ge 0,

with the set-valued sign ``Sgn(0) = [-1, 1]``.  The left side is maximal
monotone, so the solution is unique (derivation: docs/psta-discretization,
section 2; Brogliato, Polyakov, Efimov 2020 for the STA).
"""

from __future__ import annotations

from psta._jax import jnp

TINY = 1e-300  #: floor of divisors (XLA's CPU backend flushes subnormals to zero)


def solve_sta_inclusion(r, beta, gamma):
    """Solve ``w + beta |w|^(1/2) sgn(w) + gamma Sgn(w) ∋ r`` element-wise.

    Parameters
    ----------
    r : array_like
        Right-hand side.
    beta, gamma : array_like
        Non-negative coefficients (broadcast against ``r``).

    Returns
    -------
    w : Array
        The unique solution.
    selection : Array
        The selected element of ``Sgn(w)``: ``r / gamma`` when ``|r| <= gamma``
        (then ``w = 0``), else ``sgn(r)``.

    Notes
    -----
    For ``|r| > gamma`` put ``w = sgn(r) q^2`` with ``q > 0`` the root of
    ``q^2 + beta q + gamma = |r|``.  The root is evaluated as
    ``2 e / (beta + sqrt(beta^2 + 4 e))``, ``e = |r| - gamma``, which has no
    cancellation when ``e << beta^2``; ``hypot`` avoids overflow.
    """
    r = jnp.asarray(r)
    excess = jnp.maximum(jnp.abs(r) - gamma, 0.0)
    den = beta + jnp.hypot(beta, 2.0 * jnp.sqrt(excess))
    q = jnp.where(den > 0.0, 2.0 * excess / jnp.where(den > 0.0, den, 1.0), 0.0)
    w = jnp.sign(r) * q * q
    inside = jnp.abs(r) <= gamma
    # XLA flushes subnormals to zero, so guard the division with a normal floor
    ratio = jnp.clip(r / jnp.maximum(gamma, TINY), -1.0, 1.0)
    selection = jnp.where(inside, ratio, jnp.sign(r))
    return w, selection


def spow(x, p):
    """Signed power ``|x|^p sgn(x)`` (the paper's ``⌊x⌉^p``, with ``⌊0⌉^p = 0``)."""
    return jnp.sign(x) * jnp.abs(x) ** p
