"""Reference trajectories with analytic derivatives (world frame, z up).

Each trajectory is a pure function ``t -> Reference`` (position, velocity,
acceleration, jerk, yaw, yaw rate), built from validated parameters by
:func:`make_trajectory`.  A start-up :func:`time_warp` (hover, then a smooth
ramp of the trajectory's clock) composes with any of them by the chain rule.

Kinds:

``hover``       ``p = point``.
``circle``      ``p = c + r (cos wt, sin wt, 0)``, ``w = 2 pi f`` (paper Section IV).
``ellipse``     ``p = c + A cos(wt) + B sin(wt)`` with vectors ``A``, ``B``
                (the paper's Section V ellipse is ``c = (0, 1, 1.6)``,
                ``A = (-1.5, 0, 0)``, ``B = (0, -1.5, -0.6)``).
``lemniscate``  Gerono: ``p = c + (a sin wt, a sin wt cos wt, 0)``.
``waypoints``   minimum-jerk quintic segments through the points, at rest at
                each point, for the given segment durations; holds the last.
``helix``       the circle climbing at a constant rate (:func:`helix`).
``minimum_snap`` degree-7 segments through the points, at rest at the ends,
                C6 at interior points (:func:`minimum_snap_pp`); holds the last.
``csv``         an interpolating spline through a file's samples (:func:`sampled`,
                :func:`read_samples`); C4 from 6 samples on.

``minimum_snap`` and ``csv`` share one evaluator of piecewise polynomials
(:class:`PiecewisePoly`, :func:`piecewise_evaluator`).  Yaw profiles for any
kind: the kind's own yaw, :func:`with_yaw_rate` (constant turn rate) and
:func:`facing_velocity` (face the horizontal velocity).  All ``t -> Reference``
functions are branch-free JAX (jit-able, vmap-able over ``t``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from psta._jax import jnp
from psta.vehicles.types import Reference

Trajectory = Callable[[jnp.ndarray], Reference]


def _ref(p, v, a, j, yaw, yaw_rate=0.0) -> Reference:
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    return Reference(p=f(p), v=f(v), a=f(a), j=f(j), yaw=f(yaw), yaw_rate=f(yaw_rate))


def hover(point, yaw=0.0) -> Trajectory:
    """Constant position and yaw."""
    pt = jnp.asarray(point, dtype=jnp.float64)
    z = jnp.zeros(3)
    return lambda t: _ref(pt + 0.0 * t, z, z, z, yaw + 0.0 * t)


def harmonic(center, A, B, frequency_hz, yaw=0.0) -> Trajectory:
    """``p = c + A cos(w t) + B sin(w t)``: the circle and the ellipse."""
    c, A, B = (jnp.asarray(x, dtype=jnp.float64) for x in (center, A, B))
    w = 2.0 * np.pi * frequency_hz

    def ref(t):
        cs, sn = jnp.cos(w * t), jnp.sin(w * t)
        return _ref(c + A * cs + B * sn, w * (-A * sn + B * cs), -w**2 * (A * cs + B * sn),
                    w**3 * (A * sn - B * cs), yaw + 0.0 * t)

    return ref


def circle(center, radius, frequency_hz, yaw=0.0) -> Trajectory:
    """Horizontal circle, counter-clockwise seen from above, starting at ``c + (r, 0, 0)``."""
    return harmonic(center, (radius, 0.0, 0.0), (0.0, radius, 0.0), frequency_hz, yaw)


def lemniscate(center, a, frequency_hz, yaw=0.0) -> Trajectory:
    """Lemniscate of Gerono ``(a sin wt, a sin wt cos wt) = (a sin wt, a/2 sin 2wt)``."""
    c = jnp.asarray(center, dtype=jnp.float64)
    w = 2.0 * np.pi * frequency_hz

    def ref(t):
        s1, c1, s2, c2 = jnp.sin(w * t), jnp.cos(w * t), jnp.sin(2 * w * t), jnp.cos(2 * w * t)
        h = 0.5 * a
        z = 0.0 * t
        return _ref(
            c + jnp.stack([a * s1, h * s2, z]),
            jnp.stack([a * w * c1, 2 * h * w * c2, z]),
            jnp.stack([-a * w**2 * s1, -4 * h * w**2 * s2, z]),
            jnp.stack([-a * w**3 * c1, -8 * h * w**3 * c2, z]),
            yaw + z,
        )

    return ref


def waypoints(points, durations, yaw=0.0) -> Trajectory:
    """Rest-to-rest minimum-jerk segments ``s(u) = 10u^3 - 15u^4 + 6u^5``."""
    P = jnp.asarray(points, dtype=jnp.float64)
    D = jnp.asarray(durations, dtype=jnp.float64)
    T = jnp.concatenate([jnp.zeros(1), jnp.cumsum(D)])

    def ref(t):
        i = jnp.clip(jnp.searchsorted(T, t, side="right") - 1, 0, len(D) - 1)
        d = D[i]
        u = jnp.clip((t - T[i]) / d, 0.0, 1.0)
        moving = (t < T[-1]).astype(jnp.float64)
        s = u**3 * (10 - 15 * u + 6 * u**2)
        s1 = 30 * u**2 * (1 - u) ** 2 / d * moving
        s2 = 60 * u * (1 - 3 * u + 2 * u**2) / d**2 * moving
        s3 = 60 * (1 - 6 * u + 6 * u**2) / d**3 * moving
        dp = P[i + 1] - P[i]
        return _ref(P[i] + s * dp, s1 * dp, s2 * dp, s3 * dp, yaw + 0.0 * t)

    return ref


def helix(center, radius, frequency_hz, climb_rate_m_s, yaw=0.0) -> Trajectory:
    r"""Horizontal circle climbing at a constant rate, starting at ``c + (r, 0, 0)``.

    .. math::

        p(t) = c + \left(r \cos\omega t,\; r \sin\omega t,\; \dot z\, t\right),
        \qquad \omega = 2 \pi f,

    counter-clockwise seen from above, with ``v = (-r w sin wt, r w cos wt, zdot)``,
    ``a = -r w^2 (cos wt, sin wt, 0)``, ``j = r w^3 (sin wt, -cos wt, 0)``;
    ``zdot < 0`` descends.  Analytic, C-infinity.
    """
    c = jnp.asarray(center, dtype=jnp.float64)
    w = 2.0 * np.pi * frequency_hz

    def ref(t):
        cs, sn = jnp.cos(w * t), jnp.sin(w * t)
        z = 0.0 * t
        return _ref(
            c + jnp.stack([radius * cs, radius * sn, climb_rate_m_s * t]),
            jnp.stack([-radius * w * sn, radius * w * cs, climb_rate_m_s + z]),
            jnp.stack([-radius * w**2 * cs, -radius * w**2 * sn, z]),
            jnp.stack([radius * w**3 * sn, -radius * w**3 * cs, z]),
            yaw + z,
        )

    return ref


# --- piecewise polynomials --------------------------------------------------------------------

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


def piecewise(pp: PiecewisePoly, yaw=0.0, yaw_pp: PiecewisePoly | None = None) -> Trajectory:
    """A trajectory from a 3-D :class:`PiecewisePoly` of positions (at rest outside its span).

    ``yaw_pp`` (optional, 1-D) gives yaw and yaw rate; otherwise yaw is the
    constant ``yaw``.
    """
    pos = piecewise_evaluator(pp, 3)
    yaw_eval = None if yaw_pp is None else piecewise_evaluator(yaw_pp, 1)

    def ref(t):
        y = pos(t)
        if yaw_eval is None:
            psi, rate = yaw + 0.0 * t, 0.0 * t
        else:
            yy = yaw_eval(t)
            psi, rate = yy[0, 0], yy[1, 0]
        return _ref(y[0], y[1], y[2], y[3], psi, rate)

    return ref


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


# --- minimum snap -----------------------------------------------------------------------------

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


def minimum_snap(points, durations, yaw=0.0) -> Trajectory:
    """Minimum-snap trajectory (:func:`minimum_snap_pp`), holding the last point after the end.

    Continuity: C6 at interior waypoints (snap continuous), C-infinity inside
    the segments; at rest (``v = a = j = 0``) at both ends.
    """
    return piecewise(minimum_snap_pp(points, durations), yaw)


# --- sampled trajectories (CSV files) ---------------------------------------------------------

CSV_COLUMNS = {"t": "t", "t_s": "t", "x": "x", "x_m": "x", "y": "y", "y_m": "y", "z": "z",
               "z_m": "z", "yaw": "yaw", "yaw_rad": "yaw"}
MAX_CSV_ROWS = 1_000_000  #: data rows a trajectory file may have
CSV_ALLOWED = ("comma-separated rows t [s], x, y, z [m][, yaw [rad]] (4 or 5 finite numbers, "
               "t strictly increasing, at least 2 rows), an optional first header line naming "
               "the columns (t, x, y, z[, yaw]; t_s, x_m, ... also), '#' comments")


class Samples(NamedTuple):
    """Rows of a trajectory file."""

    t: np.ndarray  #: (n,) s, strictly increasing
    p: np.ndarray  #: (n, 3) m
    yaw: np.ndarray | None  #: (n,) rad, or None without a yaw column


def read_samples(path, where: str, field: str = "trajectory.file",
                 position_limit_m: float = 1.0e4) -> Samples:
    """Read and check a trajectory CSV file (:data:`CSV_ALLOWED`).

    Raises :class:`~psta.schema.SchemaError` on ``field`` naming the file,
    the row (data rows counted from 1, with the file's line number) and the
    column of the first problem, and what is allowed.
    """
    from pathlib import Path

    from psta.schema import SchemaError, Verbatim, shown

    def fail(what: str, allowed: str = CSV_ALLOWED):
        raise SchemaError(where, field, Verbatim(f"{path}: {what}"), allowed)

    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise SchemaError(where, field, Verbatim(f"{path}: cannot be read "
                                                 f"({exc.__class__.__name__})"),
                          "an existing, readable UTF-8 CSV file") from None
    names, rows, lines = None, [], []
    for lineno, line in enumerate(text.splitlines(), 1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        cells = [c.strip() for c in body.split(",")]
        at = f"row {len(rows) + 1} (line {lineno})"
        if names is None and not rows and not all(_is_float(c) for c in cells):
            names = [CSV_COLUMNS.get(c.lower(), c) for c in cells]
            if len(cells) not in (4, 5) or sorted(names) not in (
                    sorted("txyz"), sorted([*"txyz", "yaw"])):
                fail(f"header (line {lineno}) names the columns {shown(cells)}",
                     "a header naming t, x, y, z and optionally yaw once each")
            continue
        if len(cells) not in (4, 5):
            fail(f"{at} has {len(cells)} columns", "4 or 5 columns: t, x, y, z[, yaw]")
        want = len(names) if names else len(rows[0]) if rows else len(cells)
        if len(cells) != want:
            fail(f"{at} has {len(cells)} columns, the {'header' if names else 'first row'} "
                 f"{want}", f"every row with {want} columns")
        cols = names or ["t", "x", "y", "z", "yaw"][: len(cells)]
        vals = []
        for name, cell in zip(cols, cells, strict=True):
            if not _is_float(cell):
                fail(f"{at} column '{name}': {shown(cell)} is not a number")
            x = float(cell)
            if not np.isfinite(x):
                fail(f"{at} column '{name}': {shown(cell)} is not finite")
            if name in ("x", "y", "z") and abs(x) > position_limit_m:
                fail(f"{at} column '{name}': {x:g} m", f"positions within +-{position_limit_m:g} m")
            vals.append(x)
        rows.append(vals)
        lines.append(lineno)
        if len(rows) > MAX_CSV_ROWS:
            fail(f"more than {MAX_CSV_ROWS} rows", f"at most {MAX_CSV_ROWS} rows")
    if len(rows) < 2:
        fail(f"{len(rows)} data row{'s' if len(rows) != 1 else ''}", "at least 2 rows")
    cols = names or ["t", "x", "y", "z", "yaw"][: len(rows[0])]
    arr = np.asarray(rows, float)
    col = {name: arr[:, i] for i, name in enumerate(cols)}
    t = col["t"]
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        k = int(bad[0]) + 1
        fail(f"row {k + 1} (line {lines[k]}) column 't': {float(t[k])!r} s is not after the "
             f"previous row's {float(t[k - 1])!r} s",
             "strictly increasing times (" + CSV_ALLOWED + ")")
    return Samples(t, np.stack([col["x"], col["y"], col["z"]], axis=1), col.get("yaw"))


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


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


def position_degree(n: int) -> int:
    """Spline degree for ``n`` samples: 5 from 6 samples, else the highest odd degree < n."""
    return 5 if n >= 6 else (3 if n >= 4 else 1)


def sampled(samples: Samples, yaw=0.0, time_offset_s: float = 0.0) -> Trajectory:
    r"""Trajectory through sampled positions (and yaw): :func:`read_samples`'s rows.

    Positions: an interpolating spline of degree :func:`position_degree`
    (5 from 6 samples: C4, so v, a, j and snap are continuous; 3 for 4-5
    samples: C2; 1 for 2-3 samples: C0, piecewise-constant velocity).  A yaw
    column is unwrapped (``np.unwrap``) and interpolated by a spline of
    degree ``min(3, n - 1)`` that gives yaw and yaw rate; without one yaw is
    the constant ``yaw``.  The reference at time ``t`` is the file's at
    ``t + time_offset_s``; before the first sample it holds the first at
    rest, after the last the last at rest (v = a = j = yaw rate = 0).
    """
    t = np.asarray(samples.t, float) - time_offset_s
    pp = spline_pp(t, samples.p, position_degree(len(t)))
    yaw_pp = None
    if samples.yaw is not None:
        yaw_pp = spline_pp(t, np.unwrap(np.asarray(samples.yaw, float)), min(3, len(t) - 1))
    return piecewise(pp, yaw, yaw_pp)


# --- yaw profiles -----------------------------------------------------------------------------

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


def time_warp(traj: Trajectory, hover_s: float, ramp_s: float) -> Trajectory:
    """Start-up: hold the trajectory's start for ``hover_s``, then ramp its clock.

    The warped clock ``tau(t)`` has ``tau' = 0`` before ``hover_s``, rises to
    1 over ``ramp_s`` along the smooth step ``S(u) = 10u^3 - 15u^4 + 6u^5``
    (so ``tau'``, ``tau''`` are continuous), then runs at rate 1.  The
    reference is ``traj(tau(t))`` with chain-rule derivatives
    ``v = p' tau'``, ``a = p'' tau'^2 + p' tau''``,
    ``j = p''' tau'^3 + 3 p'' tau' tau'' + p' tau'''``.  With ``ramp_s = 0``
    there is no warp.
    """
    if ramp_s <= 0.0 and hover_s <= 0.0:
        return traj
    R = max(ramp_s, 1e-9)
    # integral of S over [0, 1] is 1/2: tau = R * int_0^u S = R (u^4 (5/2 - 3u + u^2))
    def ref(t):
        u = jnp.clip((t - hover_s) / R, 0.0, 1.0)
        after = t >= hover_s + R
        S = u**3 * (10 - 15 * u + 6 * u**2)
        S1 = 30 * u**2 * (1 - u) ** 2 / R
        S2 = 60 * u * (1 - 3 * u + 2 * u**2) / R**2
        tau_ramp = R * u**4 * (2.5 - 3 * u + u**2)
        tau = jnp.where(after, 0.5 * R + (t - hover_s - R), tau_ramp)
        r = traj(tau)
        d1 = jnp.where(after, 1.0, S)
        d2 = jnp.where(after, 0.0, S1)
        d3 = jnp.where(after, 0.0, S2)
        # derivatives of traj with respect to its own clock
        pv, pa, pj = r.v, r.a, r.j
        return Reference(
            p=r.p, v=pv * d1, a=pa * d1**2 + pv * d2,
            j=pj * d1**3 + 3 * pa * d1 * d2 + pv * d3,
            yaw=r.yaw, yaw_rate=r.yaw_rate * d1,
        )

    return ref
