"""Random expressions through the C++ translator (psta._cgen), against XLA's results.

Hypothesis draws expression trees over a few float64 inputs: float
arithmetic, comparisons and selects, float-to-int32 conversions (saturating),
int32 arithmetic with wrap-around, division and remainder by anything, shifts
by any amount, and back.  Many expressions go into one translated function per
example (one build), run as scalar code and in vector lanes (one input row per
lane); exact expressions must equal XLA's (a zero's sign aside), smooth ones
(transcendental functions) to rounding.  No subnormal numbers arise (XLA:CPU
flushes them to zero; the native code keeps them).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cgen_harness import native_lanes, native_scalar, xla
from psta import _cgen
from psta._jax import jax, jnp

pytestmark = pytest.mark.slow  # native builds of every example: outside `make test-fast`

lax = jax.lax
N_IN = 4  #: float64 inputs per row

#: float division is left out: XLA's simplifier rewrites quotients (``a / (b / c)`` as
#: ``(a c) / b``, a division by a constant as a product), which rounds differently; one
#: division is compared bit for bit in tests/test_cgen_primitives.py
EXACT_F = ("add", "sub", "mul", "max", "min")
EXACT_I = ("add", "sub", "mul", "div", "rem", "max", "min", "xor", "shift_left",
           "shift_right_arithmetic", "shift_right_logical")
SMOOTH_OPS = ("sin", "cos", "tanh", "atan")

f_leaf = st.one_of(st.tuples(st.just("x"), st.integers(0, N_IN - 1)),
                   st.tuples(st.just("c"), st.sampled_from([0.0, -0.0, 0.5, -3.0, 1e3])))


def _extend(children):
    floats, ints = children
    return st.one_of(
        st.tuples(st.sampled_from(EXACT_F), floats, floats),
        st.tuples(st.sampled_from(("neg", "abs", "floor")), floats),
        st.tuples(st.just("where"), floats, floats, floats, floats),
        st.tuples(st.just("float"), ints),
    ), st.one_of(
        st.tuples(st.sampled_from(EXACT_I), ints, ints),
        st.tuples(st.just("int"), floats),
        st.tuples(st.just("k"), st.sampled_from([0, 1, -1, 31, 32, -2 ** 31, 2 ** 31 - 1])),
    )


def _exact(depth: int):
    """Pairs of strategies (float expression, int32 expression) at most ``depth`` deep."""
    floats, ints = f_leaf, st.tuples(st.just("int"), f_leaf)
    for _ in range(depth):
        floats, ints = _extend((floats, ints))
    return floats


def _smooth(depth: int):
    expr = f_leaf
    for _ in range(depth):
        expr = st.one_of(st.tuples(st.sampled_from(SMOOTH_OPS), expr),
                         st.tuples(st.sampled_from(("add", "mul")), expr, expr),
                         st.tuples(st.just("atan2"), expr, expr))
    return expr


def _run_time_zero(x):
    """An int32 zero XLA cannot fold: its constant folder traps (SIGFPE) on a division of
    constants MIN / -1 or by zero, so no integer subexpression is constant."""
    return lax.convert_element_type(x[0] * 0.0, jnp.int32)


def _eval(e, x):
    op, *args = e
    if op == "x":
        return x[args[0]]
    if op == "c":
        return jnp.float64(args[0])
    if op == "k":
        return jnp.int32(args[0]) + _run_time_zero(x)
    if op == "int":
        return lax.convert_element_type(_eval(args[0], x), jnp.int32) + _run_time_zero(x)
    if op == "float":
        return lax.convert_element_type(_eval(args[0], x), jnp.float64)
    if op == "where":
        a, b, c, d = (_eval(v, x) for v in args)
        return jnp.where(a < b, c, d)
    if op == "floor":
        return jnp.floor(_eval(args[0], x))
    vals = [_eval(v, x) for v in args]
    return (lax.bitwise_xor if op == "xor" else getattr(lax, op))(*vals)


def _run(exprs, rows):
    """Native scalar (row 0), native lanes (every row) and XLA (every row) results."""
    def whole(x):
        return (jnp.stack([jnp.asarray(_eval(e, x), jnp.float64) for e in exprs]),)

    scalar = native_scalar(whole, rows[0])
    lanes = native_lanes(whole, rows) if _cgen.cpu_lanes() > 1 else None
    want = np.stack([xla(whole, r) for r in rows])
    return scalar, lanes, want


finite = st.one_of(st.just(0.0), st.floats(1e-3, 1e6), st.floats(-1e6, -1e-3))
special = st.sampled_from([0.0, -0.0, np.inf, -np.inf, np.nan, 2.0 ** 31, -(2.0 ** 31) - 1])
rows_st = st.lists(st.lists(st.one_of(finite, special), min_size=N_IN, max_size=N_IN),
                   min_size=8, max_size=8)


@settings(max_examples=3, derandomize=True)  # the same examples on every run (CI)
@given(exprs=st.lists(_exact(3), min_size=12, max_size=12), rows=rows_st)
def test_exact_expressions_equal_xla_bit_for_bit(exprs, rows):
    """GIVEN twelve random exact expressions (float and int32 paths) and eight input rows with
    zeros, infinities, NaN and values beyond int32 WHEN translated and run natively (scalar;
    vector lanes) THEN every result equals XLA's (bit for bit but a zero's sign)."""
    rows = np.asarray(rows, dtype=np.float64)
    lanes = _cgen.cpu_lanes()
    rows = rows[:max(lanes, 1)]
    scalar, vec, want = _run(exprs, rows)
    # values bit for bit, but not the sign of a zero: XLA's simplifier does not keep it
    # (JAX 0.12: +0 for -(-x) + -(-x) at x = -0, where IEEE arithmetic gives -0)
    np.testing.assert_array_equal(scalar, want[0])
    if vec is not None:
        np.testing.assert_array_equal(vec, want)


@settings(max_examples=2, derandomize=True)
@given(exprs=st.lists(_smooth(3), min_size=12, max_size=12),
       rows=st.lists(st.lists(st.floats(-3.0, 3.0), min_size=N_IN, max_size=N_IN),
                     min_size=8, max_size=8))
def test_smooth_expressions_equal_xla_to_rounding(exprs, rows):
    """GIVEN twelve random compositions of sin, cos, tanh, atan, atan2, sums and products on
    inputs in [-3, 3] WHEN run natively THEN they agree with XLA to 1e-9 (the math library
    rounds differently in the last places; these operations do not amplify that)."""
    rows = np.asarray(rows, dtype=np.float64)[:max(_cgen.cpu_lanes(), 1)]
    scalar, vec, want = _run(exprs, rows)
    np.testing.assert_allclose(scalar, want[0], rtol=1e-9, atol=1e-9)
    if vec is not None:
        np.testing.assert_allclose(vec, want, rtol=1e-9, atol=1e-9)
