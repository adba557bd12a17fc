"""Piecewise polynomials: one JAX evaluator for minimum snap, CSV splines and yaw profiles.

:class:`PiecewisePoly` holds the pieces in a local normalized power basis;
:func:`piecewise_evaluator` evaluates it and its derivatives branch-free in JAX;
:func:`from_scipy` and :func:`spline_pp` build one from SciPy's splines.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from psta._jax import jnp


class PiecewisePoly(NamedTuple):
    r"""Piecewise polynomial in a local normalized power basis (NumPy arrays, float64).

    On piece ``i``, ``T_i <= t <= T_{i+1}``, ``h_i = T_{i+1} - T_i > 0``:

    .. math::

        y(t) = \sum_{k=0}^{D} c_{i,k}\, u^k, \qquad u = \frac{t - T_i}{h_i} \in [0, 1],

    so the coefficients of every piece are of the size of the values
    themselves whatever ``h_i`` is (better conditioned than powers of
    ``t - T_i``).
    """

    breaks: np.ndarray  #: (K + 1,) strictly increasing breakpoints ``T_i``, s
    coeffs: np.ndarray  #: (K, D + 1, dim) ``c_{i,k}``, lowest power first

    def derivative_coeffs(self, n: int) -> np.ndarray:
        r"""Coefficients (same layout) of ``d^n y / dt^n = h_i^{-n} d^n y / du^n``."""
        D1 = self.coeffs.shape[1]
        k = np.arange(D1)
        fall = np.ones(D1)  # k (k - 1) ... (k - n + 1)
        for m in range(n):
            fall = fall * (k - m)
        out = np.zeros_like(self.coeffs)
        if n < D1:
            out[:, : D1 - n] = (self.coeffs * fall[None, :, None])[:, n:]
        h = np.diff(self.breaks)
        return out / h[:, None, None] ** n


def piecewise_evaluator(pp: PiecewisePoly, order: int = 3) -> Callable:
    r"""``t -> (order + 1, dim)`` array of ``y, y', ..., y^{(order)}`` (JAX, branch-free).

    The piece is found with ``jnp.searchsorted`` and evaluated by Horner's
    rule.  Outside ``[T_0, T_K]`` the value holds its end value and every
    derivative is zero ("at rest"); inside, the derivatives are those of the
    polynomial piece (at a breakpoint, of the piece to its right; at ``T_K``
    of the last piece).
    """
    T = jnp.asarray(pp.breaks, dtype=jnp.float64)
    C = jnp.asarray(np.stack([pp.derivative_coeffs(n) for n in range(order + 1)]),
                    dtype=jnp.float64)  # (order + 1, K, D + 1, dim)
    H = jnp.asarray(np.diff(pp.breaks), dtype=jnp.float64)
    K, D1 = pp.coeffs.shape[:2]
    mask = jnp.asarray([0.0] + [1.0] * order, dtype=jnp.float64)[:, None]

    def evaluate(t):
        tc = jnp.clip(t, T[0], T[-1])
        i = jnp.clip(jnp.searchsorted(T, tc, side="right") - 1, 0, K - 1)
        u = (tc - T[i]) / H[i]
        Ci = C[:, i]  # (order + 1, D + 1, dim)
        y = Ci[:, D1 - 1]
        for k in range(D1 - 2, -1, -1):
            y = y * u + Ci[:, k]
        inside = ((t >= T[0]) & (t <= T[-1])).astype(jnp.float64)
        return y * (1.0 - mask + mask * inside)

    return evaluate



def from_scipy(breaks: np.ndarray, c: np.ndarray) -> PiecewisePoly:
    """:class:`PiecewisePoly` from ``scipy.interpolate.PPoly`` arrays ``x``, ``c``.

    SciPy's ``c`` has shape ``(D + 1, K, dim)``, highest power of ``t - x_i``
    first; zero-length pieces (repeated knots) are dropped.
    """
    x = np.asarray(breaks, float)
    c = np.asarray(c, float)
    keep = np.diff(x) > 0.0
    h = np.diff(x)[keep]
    low_first = np.moveaxis(c[::-1][:, keep], 0, 1)  # (K, D + 1, dim) in powers of t - x_i
    scale = h[:, None] ** np.arange(c.shape[0])[None, :]
    coeffs = low_first * scale[:, :, None]
    return PiecewisePoly(np.concatenate([x[:-1][keep], x[1:][keep][-1:]]), coeffs)


def spline_pp(t, values, degree: int) -> PiecewisePoly:
    """Interpolating spline of ``degree`` through ``(t, values)`` (n, dim) as a PiecewisePoly.

    ``scipy.interpolate.make_interp_spline`` (not-a-knot end conditions),
    converted per column with ``PPoly.from_spline``; C(degree - 1).
    """
    from scipy.interpolate import BSpline, PPoly, make_interp_spline

    t = np.asarray(t, float)
    Y = np.asarray(values, float).reshape(len(t), -1)
    spl = make_interp_spline(t, Y, k=degree, axis=0)
    parts = [PPoly.from_spline(BSpline(spl.t, spl.c[:, i], spl.k)) for i in range(Y.shape[1])]
    return from_scipy(parts[0].x, np.stack([p.c for p in parts], axis=-1))
