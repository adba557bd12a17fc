"""Minimum-snap piecewise polynomials through waypoints (Mellinger & Kumar 2011).

The ``minimum_snap`` trajectory kind (:func:`psta.scenarios.trajectories.minimum_snap`)
evaluates them with the shared evaluator of :mod:`psta.scenarios.piecewise`.
"""

from __future__ import annotations

import numpy as np

from psta.scenarios.piecewise import PiecewisePoly


def _basis_row(n: int, u: float, degree: int = 7) -> np.ndarray:
    """``d^n/du^n`` of ``(1, u, ..., u^degree)`` at ``u``."""
    k = np.arange(degree + 1)
    fall = np.ones(degree + 1)
    for m in range(n):
        fall = fall * (k - m)
    pw = np.where(k >= n, float(u) ** np.maximum(k - n, 0), 0.0)
    return fall * pw


def minimum_snap_pp(points, durations) -> PiecewisePoly:
    r"""Minimum-snap piecewise degree-7 polynomials through ``points`` (Mellinger & Kumar 2011).

    Minimises :math:`\int_0^{T_N} \lVert p^{(4)}(t) \rVert^2 dt` over
    trajectories through the ``N + 1`` points at the fixed times
    ``T_i = d_0 + ... + d_{i-1}``, at rest at both ends
    (``v = a = j = 0``).  Its Euler-Lagrange equation :math:`p^{(8)} = 0`
    makes every segment a polynomial of degree 7, and the natural conditions
    at a waypoint whose position alone is fixed make the optimum continuous
    through the 6th derivative there.  Per axis, the ``8N`` coefficients
    solve the ``8N`` linear conditions

    .. math::

        p_i(T_i) = P_i,\; p_i(T_{i+1}) = P_{i+1} \;(2N), \qquad
        p_0^{(k)}(0) = p_{N-1}^{(k)}(T_N) = 0,\; k = 1, 2, 3 \;(6),

        p_{i-1}^{(k)}(T_i) = p_i^{(k)}(T_i),\; k = 1 \dots 6,\;
        i = 1 \dots N - 1 \;(6 (N - 1)),

    written in each segment's normalized time ``u = (t - T_i) / d_i``, the
    continuity rows scaled by the geometric mean of the two durations and
    every row by its largest entry.  The result is C6 at interior waypoints
    (snap, crackle and pop continuous), C-infinity inside a segment.

    D. Mellinger and V. Kumar, "Minimum snap trajectory generation and
    control for quadrotors", ICRA 2011.

    Raises ``ValueError`` when the system is too ill-conditioned to give the
    waypoints back to 1e-6 of their spread and the continuity to 1e-6 of each
    derivative's size (wildly different durations: ratios up to 1000 work).
    """
    P = np.asarray(points, float)
    d = np.asarray(durations, float)
    N = len(d)
    if P.shape != (N + 1, 3) or N < 1 or not np.all(d > 0) or not np.all(np.isfinite(P)):
        raise ValueError("minimum snap needs N >= 1 positive durations and N + 1 finite 3-D points")
    n = 8 * N
    A = np.zeros((n, n))
    b = np.zeros((n, 3))
    r = 0
    for i in range(N):
        for u, q in ((0.0, P[i]), (1.0, P[i + 1])):
            A[r, 8 * i:8 * i + 8], b[r] = _basis_row(0, u), q
            r += 1
    for k in (1, 2, 3):
        A[r, 0:8] = _basis_row(k, 0.0)
        A[r + 1, n - 8:n] = _basis_row(k, 1.0)
        r += 2
    for i in range(N - 1):
        g = np.sqrt(d[i] * d[i + 1])
        for k in range(1, 7):
            A[r, 8 * i:8 * i + 8] = _basis_row(k, 1.0) * (g / d[i]) ** k
            A[r, 8 * i + 8:8 * i + 16] = -_basis_row(k, 0.0) * (g / d[i + 1]) ** k
            r += 1
    s = np.abs(A).max(axis=1)
    with np.errstate(all="ignore"):
        try:
            c = np.linalg.solve(A / s[:, None], b / s[:, None])
        except np.linalg.LinAlgError as exc:
            raise ValueError("the minimum-snap system is singular") from exc
    pp = PiecewisePoly(np.concatenate([[0.0], np.cumsum(d)]), c.reshape(N, 8, 3))
    if not np.all(np.isfinite(c)):
        raise ValueError("the minimum-snap system is too ill-conditioned for these durations")
    spread = max(float(np.ptp(P, axis=0).max()), 1.0)
    ends = np.concatenate([pp.coeffs[:, 0], pp.coeffs.sum(axis=1)])  # u = 0 and u = 1
    worst = np.abs(ends - np.concatenate([P[:-1], P[1:]])).max() / spread
    for k in range(1, 7):  # continuity, relative to the size of the k-th derivative
        dc = pp.derivative_coeffs(k)
        size = np.abs(dc).sum(axis=1).max()
        if N > 1 and size > 0.0:
            worst = max(worst, np.abs(dc[:-1].sum(axis=1) - dc[1:, 0]).max() / size)
    if not worst <= 1e-6:
        raise ValueError("the minimum-snap system is too ill-conditioned for these durations "
                         f"(relative error {worst:.1e}; adjacent ratios up to 1000 work)")
    return pp

