"""The vector code's own math (psta._cgen_prelude): inline sin, cos, acos and atan2, rewrites
by constants.

GIVEN arguments over ranges (near zero, one period, near multiples of pi/2,
up to the reduction's limit) and special values, WHEN ``sin`` and ``cos`` run
as translated vector code (this CPU's lanes, one argument row per lane) THEN
they are within 3 ulp of the C library's (Python's ``math``), with the lanes
beyond the limit, infinities and NaN the C library's own values, bit for bit,
and no lane changed by what its neighbours hold; ``acos`` and ``atan2`` within 3 ulp too,
their special values the C library's.  A division by a constant is
the product by its reciprocal, as XLA computes it; ``max``/``min`` against a constant
and the power 1/2 keep XLA's values.
"""

from __future__ import annotations

import itertools
import math
from decimal import Decimal, localcontext

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cgen_harness import by_rows, native_lanes, native_scalar, xla
from psta import _cgen, _cgen_prelude
from psta._jax import jnp

ROW = 64  #: arguments per lane
LIMIT = _cgen_prelude.SINCOS_LIMIT
ULPS = 3.0  #: the stated bound (measured: 1 for |x| <= pi/4, 2 beyond)

pytestmark = pytest.mark.skipif(_cgen.cpu_lanes() == 1, reason="no vector lanes here")


def _run_fn(fn, *columns: np.ndarray) -> np.ndarray:
    """``fn`` of ``columns`` (each a multiple of :data:`ROW` long) in vector lanes."""
    return by_rows(fn, *columns, row=ROW)


def _run(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sin, cos)`` of ``values`` (a multiple of :data:`ROW` long) in vector lanes
    (:func:`_run_fn`)."""
    out = _run_fn(lambda x: jnp.concatenate([jnp.sin(x), jnp.cos(x)]), values)
    out = out.reshape(-1, 2 * ROW)
    return out[:, :ROW].reshape(-1), out[:, ROW:].reshape(-1)


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """``|got - want|`` in units of the last place of ``want`` (the smallest normal's ulp
    at zero)."""
    unit = np.spacing(np.maximum(np.abs(want), np.finfo(np.float64).tiny))
    return np.abs(got - want) / unit


def _libm(values):
    """The C library's ``sin`` and ``cos`` (NaN at infinities, where ``math`` raises)."""
    return tuple(np.array([f(v) if math.isfinite(v) else math.nan for v in values])
                 for f in (math.sin, math.cos))


def _ranges() -> np.ndarray:
    rng = np.random.default_rng(7)
    k = rng.integers(-60000, 60000, ROW * 4).astype(float)
    near_half_pi = k * (np.pi / 2) + rng.uniform(-1e-6, 1e-6, k.size)
    return np.concatenate([
        rng.uniform(-1e-3, 1e-3, ROW * 2), rng.uniform(-np.pi, np.pi, ROW * 8),
        rng.uniform(-100.0, 100.0, ROW * 4), near_half_pi[np.abs(near_half_pi) <= LIMIT],
        rng.uniform(-LIMIT, LIMIT, ROW * 4), np.arange(-64, 64) * (np.pi / 4)])


def test_sin_cos_within_3_ulp_over_ranges():
    values = _ranges()
    values = values[:values.size // ROW * ROW]
    (s, c), (ws, wc) = _run(values), _libm(values)
    assert _ulps(s, ws).max() <= ULPS, values[np.argmax(_ulps(s, ws))]
    assert _ulps(c, wc).max() <= ULPS, values[np.argmax(_ulps(c, wc))]


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(-LIMIT, LIMIT, allow_nan=False), min_size=ROW, max_size=ROW))
def test_sin_cos_within_3_ulp_property(xs):
    values = np.array(xs)
    (s, c), (ws, wc) = _run(values), _libm(values)
    assert _ulps(s, ws).max() <= ULPS
    assert _ulps(c, wc).max() <= ULPS


def test_special_values_and_beyond_the_limit_are_the_c_library_s():
    """GIVEN signed zeros, values past the reduction's limit, infinities and NaN in some
    lanes WHEN run THEN those lanes are the C library's values (zeros keep their sign), and
    the other lanes are bit for bit what they are next to ordinary neighbours."""
    special = np.array([0.0, -0.0, LIMIT, -LIMIT, np.nextafter(LIMIT, np.inf), 1e6, -3e7,
                        1e300, -1e300, np.inf, -np.inf, np.nan])
    ordinary = np.linspace(-3.0, 3.0, ROW)
    rows = np.tile(ordinary, (2 * _cgen.cpu_lanes(), 1))
    rows[1::2, :special.size] = special  # every other lane holds the special values
    s, c = _run(rows.reshape(-1))
    s, c = s.reshape(rows.shape), c.reshape(rows.shape)
    ws, wc = _libm(special)
    for got, want in ((s[1, :special.size], ws), (c[1, :special.size], wc)):
        assert np.array_equal(got, want, equal_nan=True)
    assert np.array_equal(np.signbit(s[1, :2]), [False, True])  # sin(-0) = -0
    assert np.array_equal(s[0], s[2]) and np.array_equal(c[0], c[2])
    assert np.array_equal(s[1, special.size:], s[0, special.size:])


def test_coefficients_fit_the_series():
    """GIVEN the polynomials' coefficients WHEN compared with the Taylor coefficients THEN
    they agree where the interpolation must (the low orders), and pi/2's three parts sum to
    pi/2 with the first two short enough for exact products ``k P`` (``|k| < 2^20``)."""
    S, C, P = _cgen_prelude.sincos_constants()
    assert S[0] == -1 / 6 and math.isclose(S[1], 1 / 120, rel_tol=1e-12)
    assert C[0] == 1 / 24 and math.isclose(C[1], -1 / 720, rel_tol=1e-12)
    half_pi = Decimal("1.57079632679489661923132169163975144209858469968755291")
    with localcontext() as ctx:
        ctx.prec = 60
        assert abs(sum(Decimal(p) for p in P) - half_pi) < Decimal("1e-36")
    for part in P[:2]:
        mantissa = math.frexp(part)[0] * 2.0 ** 33
        assert mantissa == int(mantissa)


def test_acos_within_3_ulp_and_its_special_values():
    """GIVEN arguments over [-1, 1] (near 0, near +-1/2 where the two formulas meet, near
    +-1) and zeros, +-1, beyond +-1, infinities and NaN WHEN ``acos`` runs in vector lanes
    THEN within 3 ulp of the C library's (measured: 1), exact at +-1, NaN outside [-1, 1]."""
    rng = np.random.default_rng(13)
    x = np.concatenate([rng.uniform(-1, 1, ROW * 16), rng.uniform(-1e-3, 1e-3, ROW),
                        0.5 + rng.uniform(-1e-9, 1e-9, ROW), -0.5 + rng.uniform(-1e-9, 1e-9, ROW),
                        1 - rng.uniform(0, 1e-6, ROW), -1 + rng.uniform(0, 1e-6, ROW),
                        np.resize([0.0, -0.0, 1.0, -1.0, 0.5, -0.5, np.nextafter(1.0, 2.0), -1.5,
                                   np.inf, -np.inf, np.nan], ROW)])
    got = _run_fn(jnp.arccos, x)
    want = np.array([math.acos(v) if abs(v) <= 1 else math.nan for v in x])
    inside = ~np.isnan(want)
    assert _ulps(got[inside], want[inside]).max() <= ULPS
    assert np.array_equal(np.isnan(got), ~inside)
    assert got[np.flatnonzero(x == 1.0)[0]] == 0.0 and got[np.flatnonzero(x == -1.0)[0]] == math.pi


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=False),
                          st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=False)),
                min_size=ROW, max_size=ROW))
def test_atan2_within_3_ulp_property(pairs):
    y, x = (np.array(c) for c in zip(*pairs, strict=True))
    got, want = _run_fn(jnp.arctan2, y, x), np.array([math.atan2(*p) for p in pairs])
    assert _ulps(got, want).max() <= ULPS
    assert np.array_equal(np.signbit(got), np.signbit(want))


def test_atan2_over_octants_and_its_special_values():
    """GIVEN pairs in every octant over magnitudes 1e-5 to 1e5, on the octants' borders
    (``|y| = |x|``, ``|y| = tan(pi/8) |x|``), and signed zeros, infinities and NaN WHEN
    ``atan2(y, x)`` runs in vector lanes THEN within 3 ulp of the C library's (measured: 2)
    with its sign, and the special pairs the C library's own values, bit for bit."""
    rng = np.random.default_rng(17)
    n = ROW * 16
    y = rng.normal(size=n) * 10.0 ** rng.uniform(-5, 5, n)
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-5, 5, n)
    edge = rng.uniform(0.1, 10.0, ROW)
    y = np.concatenate([y, edge, -edge, edge * _cgen_prelude.arc_constants()["tan_pi_8"]])
    x = np.concatenate([x, -edge, edge, edge])
    got = _run_fn(jnp.arctan2, y, x)
    want = np.array([math.atan2(a, b) for a, b in zip(y, x, strict=True)])
    assert _ulps(got, want).max() <= ULPS
    assert np.array_equal(np.signbit(got), np.signbit(want))
    zeros_infs = [0.0, -0.0, np.inf, -np.inf, 1.0, -1.0, np.nan]
    pairs = zip(*itertools.product(zeros_infs, repeat=2), strict=True)
    sy, sx = (np.resize(np.array(v), ROW) for v in pairs)
    got = _run_fn(jnp.arctan2, sy, sx)
    want = np.array([math.atan2(a, b) for a, b in zip(sy, sx, strict=True)])
    assert np.array_equal(got.view(np.int64)[~np.isnan(want)],
                          want.view(np.int64)[~np.isnan(want)])
    assert np.array_equal(np.isnan(got), np.isnan(want))


def test_division_by_a_constant_is_xla_s_product():
    """GIVEN a division by constants (0.1, 3, 1e-3, a power of two) and by one whose
    reciprocal is not a normal number WHEN run in vector lanes THEN it equals XLA's
    results bit for bit (the product by the reciprocal), and the last the quotient."""
    def fn(x):
        return (jnp.concatenate([x / 0.1, x / 3.0, x / 1e-3, x / 0.25, x / 1e-310]),)

    rows = np.random.default_rng(3).normal(size=(_cgen.cpu_lanes(), ROW))
    got = native_lanes(fn, rows)
    want = np.stack([xla(fn, r) for r in rows])
    n = 4 * ROW
    assert np.array_equal(got[:, :n], want[:, :n])
    assert np.array_equal(got[:, :ROW], rows * (1 / 0.1))
    with np.errstate(over="ignore"):  # the quotient overflows to +-inf where |x| > 1.8e-2
        assert np.array_equal(got[:, n:], rows / 1e-310)


#: operands of the rewrites against constants: signed zeros, infinities, NaN, ordinary
EDGES = np.array([0.0, -0.0, 1.5, -1.5, 2.0, -2.0, 0.5, 3.0, 1e-300, -1e-300, 1e300, -1e300,
                  np.inf, -np.inf, np.nan])


def _xla_max(a, b):
    """XLA's ``max``: NaN if either is NaN, ``+0`` above ``-0``."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if a == b:
        return a if not math.copysign(1.0, a) < 0 else b
    return max(a, b)


def _xla_min(a, b):
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if a == b:
        return a if math.copysign(1.0, a) < 0 else b
    return min(a, b)


def test_min_max_against_constants_are_xla_s():
    """GIVEN ``max``/``min``/``clip`` of a run-time value and a constant (zeros of either
    sign, ordinary values, the constant first or second) WHEN run in vector lanes (one
    instruction of the processor against the constant) THEN every value is XLA's: NaN
    propagates and ``-0 < +0``, zeros keep their sign."""
    consts = [0.0, -0.0, 1.5, -2.0]

    def fn(x):
        parts = [f(x, c) for c in consts for f in (jnp.maximum, jnp.minimum)]
        parts += [f(c, x) for c in consts for f in (jnp.maximum, jnp.minimum)]
        return (jnp.concatenate([*parts, jnp.clip(x, -1.0, 1.0), jnp.clip(x, 0.0, 2.0),
                                 jnp.clip(x, -0.0, 0.0)]),)

    lanes = _cgen.cpu_lanes()
    rows = np.stack([np.roll(EDGES, k) for k in range(lanes)])
    got = native_lanes(fn, rows).reshape(lanes, -1, EDGES.size)
    for row, out in zip(rows, got, strict=True):
        want = [[f(x, c) for x in row] for c in consts for f in (_xla_max, _xla_min)] * 2
        want += [[_xla_min(_xla_max(x, lo), hi) for x in row]
                 for lo, hi in ((-1.0, 1.0), (0.0, 2.0), (-0.0, 0.0))]
        want = np.array(want)
        assert np.array_equal(out, want, equal_nan=True)
        signed = ~np.isnan(want)
        assert np.array_equal(np.signbit(out[signed]), np.signbit(want[signed]))


def test_square_root_power_is_the_square_root():
    """GIVEN ``|x|^0.5`` and ``x^0.5`` (``spow``'s power, a literal exponent) WHEN run
    natively, scalar and in vector lanes THEN the first is XLA's (its simplifier's ``sqrt``)
    bit for bit and both are the correctly rounded square root, with ``pow``'s special
    values: ``(-0)^0.5 = +0``, ``(-inf)^0.5 = +inf``, NaN below zero."""
    rng = np.random.default_rng(11)
    x = np.concatenate([EDGES, rng.uniform(0.0, 1e3, 49), 10.0 ** rng.uniform(-300, 300, 64)])

    def fn(v):
        return (jnp.concatenate([jnp.abs(v) ** 0.5, v ** 0.5]),)

    with np.errstate(invalid="ignore"):
        want = np.concatenate([np.sqrt(np.abs(x)),
                               np.where(x == -np.inf, np.inf, np.sqrt(x) + 0.0)])
    lanes = _cgen.cpu_lanes()
    got = native_lanes(fn, np.stack([np.roll(x, k) for k in range(lanes)]))
    for k, out in enumerate([*got, native_scalar(fn, x)]):
        k = k if k < lanes else 0
        w = np.concatenate([np.roll(want[:x.size], k), np.roll(want[x.size:], k)])
        assert np.array_equal(out, w, equal_nan=True)
        assert np.array_equal(np.signbit(out[~np.isnan(w)]), np.signbit(w[~np.isnan(w)]))
    assert np.array_equal(got[0][:x.size], xla(fn, x)[:x.size], equal_nan=True)


def test_the_intrinsics_of_another_compiler_compute_the_same(monkeypatch):
    """GIVEN minima, maxima and sin/cos (fused multiply-adds, lanes beyond the inline range)
    over signed zeros, NaN and infinities WHEN built with the prelude's branch for another
    compiler (``<immintrin.h>``'s intrinsics) and with GCC's builtins THEN bit for bit the
    same."""
    def fn(x):
        y = jnp.roll(x, 1)
        return (jnp.concatenate([jnp.minimum(x, y), jnp.maximum(x, y), jnp.sin(x),
                                 jnp.cos(y)]),)

    special = [0.0, -0.0, np.nan, np.inf, -np.inf, 1.0, -1.0, 2.0 * LIMIT, -3.5, 1e-3]
    rng = np.random.default_rng(5)
    rows = np.stack([np.concatenate([np.roll(special, k), rng.normal(0, 4, ROW - len(special))])
                     for k in range(_cgen.cpu_lanes())])
    builtins = native_lanes(fn, rows)
    gate = "#if defined(__GNUC__) && !defined(__clang__)"
    prelude = _cgen_prelude.vector_prelude
    assert gate in prelude(_cgen.cpu_lanes())
    monkeypatch.setattr(_cgen_prelude, "vector_prelude",
                        lambda *args: prelude(*args).replace(gate, "#if 0"))
    intrinsics = native_lanes(fn, rows)
    assert np.array_equal(builtins.view(np.int64), intrinsics.view(np.int64))
    assert np.isnan(builtins).any() and (builtins == 0.0).any()
