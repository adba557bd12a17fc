"""Every rule of the C++ translator (psta._cgen), one table of cases, against XLA's results.

GIVEN each primitive the translator has a rule for, on inputs of every dtype
its rule takes (float64 with signed zeros, subnormals, infinities and NaN;
int32, uint32 and int64 at their extremes, shifts past the width, division by
zero and MIN / -1; booleans), WHEN the case runs as translated native code
(scalar, and vector with one row of inputs per lane) and as XLA's program,
THEN the results are equal bit for bit, except the transcendental functions
(the C library's and XLA's may round differently in the last places).  No
subnormal numbers: XLA:CPU flushes them to zero, the native code keeps them
(gradual underflow, IEEE's default), a documented difference.  All
cases run in one library per mode (one build each, a translated function per case) and
in one XLA program.
"""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

from cgen_harness import native_many, pack, unpack, xla
from psta import _cgen
from psta._jax import jax, jnp, x64

lax = jax.lax
inf, nan = np.inf, np.nan
F64, S32, U32, S64, B = (np.dtype(d) for d in ("float64", "int32", "uint32", "int64", "bool"))

VALUES = {
    F64: [0.0, -0.0, 1.0, -2.5, 1e-300, 1e300, inf, -inf, nan],
    S32: [0, 1, -7, 31, 32, -2 ** 31, 2 ** 31 - 1],
    U32: [0, 7, 32, 2 ** 31, 2 ** 32 - 1],
    S64: [0, 1, -7, 63, 64, -2 ** 63, 2 ** 62],
    B: [False, True],
}
#: arguments of the transcendental functions: no huge ones (argument reduction differs)
SMOOTH = [0.0, -0.0, 0.5, -0.75, 1.0, -1.0, 2.5, 10.0, inf, nan]
#: float64 values a conversion to each integer dtype meets: its bounds and beyond
TO_INT = [2.7, -2.7, 2147483647.5, -2147483648.5, 4294967295.5, 4294967296.0, 9.3e18,
          -9.3e18, 2.0 ** 63, -(2.0 ** 63)]
TRANSCENDENTAL = {"rsqrt", "cbrt", "exp", "exp2", "log", "log1p", "expm1", "sin", "cos", "tan",
                  "asin", "acos", "atan", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh",
                  "logistic", "erf", "erfc", "pow", "atan2"}
KIND_DTYPES = {"d": [F64], "i": [S32, U32, S64], "b": [B]}

#: primitive name -> the public JAX function that binds it
LAX = {"not": lax.bitwise_not, "and": lax.bitwise_and, "or": lax.bitwise_or,
       "xor": lax.bitwise_xor, "copy": lambda x: jnp.array(x, copy=True)}


def _arr(values, dtype):
    return np.asarray(values, dtype=dtype)


def _elementwise_cases():
    cases = []
    for name, rules in _cgen._ELEMENTWISE.items():
        fn = LAX.get(name) or getattr(lax, name, None)
        if name == "add_any":
            continue  # made by differentiation: a case of its own below
        n_args = 2 if "{1}" in next(iter(rules.values())) else 1
        for kind in rules:
            for dt in KIND_DTYPES[kind]:
                vals = SMOOTH if (name in TRANSCENDENTAL and dt == F64) else VALUES[dt]
                if n_args == 1:
                    args = [_arr(vals, dt)]
                else:
                    a, b = zip(*itertools.product(vals, vals), strict=True)
                    args = [_arr(a, dt), _arr(b, dt)]
                if _accepted(fn, args):
                    cases.append((f"{name}-{dt}", name, fn, args))
    return cases


def _accepted(fn, args) -> bool:
    """Whether JAX itself takes these operand dtypes (``abs`` refuses unsigned ones)."""
    try:
        with x64():
            jax.eval_shape(fn, *args)
    except TypeError:
        return False
    return True


def _conversion_cases():
    cases = []
    for src, dst in itertools.product(VALUES, VALUES):
        if src == dst:
            continue  # no equation: JAX drops the conversion
        vals = VALUES[src] + (TO_INT if src == F64 else [])
        cases.append((f"convert_element_type-{src}-{dst}", "convert_element_type",
                      lambda x, dst=dst: lax.convert_element_type(x, dst), [_arr(vals, src)]))
    return cases


IDENTITY = {"reduce_sum": (0, lax.add), "reduce_prod": (1, lax.mul),
            "reduce_max": ("lo", lax.max), "reduce_min": ("hi", lax.min),
            "reduce_and": (-1, lax.bitwise_and), "reduce_or": (0, lax.bitwise_or),
            "reduce_xor": (0, lax.bitwise_xor)}


def _init(value, dt):
    if value in ("lo", "hi"):
        if dt == F64:
            return np.float64(-inf if value == "lo" else inf)
        if dt == B:
            return np.bool_(value == "hi")
        info = np.iinfo(dt)
        return dt.type(info.min if value == "lo" else info.max)
    if dt == B:
        return np.bool_(value != 0)
    return dt.type(np.iinfo(dt).max) if value == -1 and dt.kind == "u" else dt.type(value)


def _reduction_cases():
    grid = {F64: [[1.0, 2.5, -3.0, 0.5], [4.0, -0.0, nan, 1.0], [inf, 2.0, -1.0, 8.0]],
            S32: [[2 ** 31 - 1, 5, -7, 3], [-2 ** 31, -1, 0, 9], [6, 2 ** 30, 2 ** 30, 1]],
            U32: [[2 ** 32 - 1, 5, 7, 3], [2 ** 31, 1, 0, 9], [6, 2 ** 30, 2 ** 30, 1]],
            S64: [[2 ** 62, 5, -7, 3], [-2 ** 62, -1, 0, 9], [6, 2 ** 62, 2 ** 61, 1]],
            B: [[True, False, True, True], [False, False, True, False],
                [True, True, True, True]]}
    cases = []
    for name, fmt_name in _cgen._REDUCE.items():
        init, op = IDENTITY[name]
        for kind in _cgen._ELEMENTWISE[fmt_name]:
            for dt in KIND_DTYPES[kind]:
                for axes in ((0,), (1,), (0, 1)):
                    def fn(x, dt=dt, axes=axes, init=init, op=op):
                        return lax.reduce(x, _init(init, dt), op, axes)

                    cases.append((f"{name}-{dt}-{axes}", name, fn, [_arr(grid[dt], dt)]))
    return cases


def _custom_vjp():
    @jax.custom_vjp
    def f(x):
        return x * x * 2.0

    f.defvjp(lambda x: (f(x), x), lambda x, g: (g * 4.0 * x,))
    return f


def _rule_cases():
    x6 = _arr([0.5, -2.0, 3.0, nan, -0.0, 7.0], F64)
    m23 = _arr([[1.0, -2.0, 3.0], [0.5, inf, -0.25]], F64)
    i23 = _arr([[1, -2, 3], [2 ** 31 - 1, 5, -2 ** 31]], S32)
    starts = _arr([-1, 0, 2, 5, 100], S32)
    ties = _arr([[1.0, 3.0, 3.0, -1.0], [nan, 2.0, nan, 0.0], [-inf, -inf, -5.0, -inf]], F64)
    table = np.array([3.0, 1.0, 4.0, 1.0, 5.0, 9.0])
    pow_x = _arr([0.0, -0.0, 1.5, -2.0, 1e-200, 1e200, inf, -inf, nan], F64)

    def each_start(f):
        return lambda x, s: jnp.stack([f(x, s[k]) for k in range(s.shape[0])])

    c = [
        ("integer_pow-f64", "integer_pow",
         lambda x: jnp.stack([lax.integer_pow(x, y) for y in (0, 1, 2, 3, 5, -1, -2)]),
         [pow_x]),
        ("integer_pow-s32", "integer_pow",
         lambda x: jnp.stack([lax.integer_pow(x, y) for y in (0, 1, 3, 7)]),
         [_arr([0, -1, 3, -7, 46341, 2 ** 31 - 1], S32)]),
        ("select_n-bool", "select_n", lambda p, a, b: lax.select_n(p, a, b),
         [_arr([True, False, True], B), _arr([1.0, 2.0, nan], F64), _arr([-1.0, -0.0, 3], F64)]),
        ("select_n-index", "select_n", lambda i, a, b, c: lax.select_n(i, a, b, c),
         [_arr([0, 1, 2, 1], S32), *(_arr(v, S64) for v in ([1, 2, 3, 4], [5, 6, 7, 8],
                                                              [9, 10, 11, 12]))]),
        ("clamp-f64", "clamp", lambda x: lax.clamp(-1.0, x, 2.0), [x6]),
        ("clamp-s32", "clamp", lambda x: lax.clamp(np.int32(-3), x, np.int32(5)),
         [_arr(VALUES[S32], S32)]),
        ("round-away", "round", lambda x: lax.round(x, lax.RoundingMethod.AWAY_FROM_ZERO),
         [_arr([0.5, 1.5, 2.5, -0.5, -2.5, 2.4, -0.0, nan, inf], F64)]),
        ("round-even", "round", lambda x: lax.round(x, lax.RoundingMethod.TO_NEAREST_EVEN),
         [_arr([0.5, 1.5, 2.5, -0.5, -2.5, 2.4, -0.0, nan, inf], F64)]),
        ("reshape", "reshape", lambda m: lax.reshape(m, (3, 2)), [m23]),
        ("broadcast_in_dim", "broadcast_in_dim",
         lambda v: lax.broadcast_in_dim(v, (2, 3, 2), (1,)), [_arr([1, -2, 3], S32)]),
        ("squeeze", "squeeze", lambda m: lax.squeeze(m[None], (0,)), [i23]),
        ("transpose", "transpose", lambda m: lax.transpose(m, (1, 0)), [m23]),
        ("rev", "rev", lambda m: lax.rev(m, (0, 1)), [i23]),
        ("slice", "slice", lambda x: lax.slice(x, (1,), (6,), (2,)), [x6]),
        ("concatenate", "concatenate", lambda m, n: lax.concatenate([m, n, m], 1), [i23, i23]),
        ("stack", "stack", lambda m: jnp.stack([m, -m], axis=1), [m23]),
        ("split", "split", lambda x: tuple(jnp.split(x, [1, 4])), [x6]),
        ("reduce_precision", "reduce_precision", lambda x: lax.reduce_precision(x, 11, 52),
         [x6]),
        ("dynamic_slice-computed", "dynamic_slice",
         each_start(lambda x, s: lax.dynamic_slice(x * 2.0, (s,), (3,))), [x6, starts]),
        ("dynamic_slice-table", "dynamic_slice",
         each_start(lambda x, s: lax.dynamic_slice(jnp.asarray(table), (s,), (2,))),
         [x6, starts]),
        ("dynamic_slice-2d", "dynamic_slice",
         each_start(lambda m, s: lax.dynamic_slice(m, (s, s - 1), (1, 2))), [i23, starts]),
        ("gather-clip", "gather", each_start(lambda x, s: jnp.take(x, s, mode="clip")),
         [x6, starts]),
        ("gather-fill-f64", "gather", each_start(lambda x, s: jnp.take(x, s, mode="fill")),
         [x6, starts]),
        ("gather-fill-s32", "gather",
         each_start(lambda m, s: jnp.take(m.reshape(-1), s, mode="fill")), [i23, starts]),
        ("gather-fill-u32", "gather",
         each_start(lambda m, s: jnp.take(m.reshape(-1).astype(jnp.uint32), s, mode="fill")),
         [i23, starts]),
        ("gather-fill-bool", "gather",
         each_start(lambda x, s: jnp.take(x > 0.0, s, mode="fill")), [x6, starts]),
        ("gather-index", "gather", each_start(lambda x, s: x[jnp.stack([s, -s])]),
         [x6, starts]),
        ("gather-rows", "gather",
         each_start(lambda m, s: m[jnp.stack([s % 2, (s + 1) % 2]), :]), [m23, starts]),
        ("gather-known", "gather", lambda x: x[jnp.array([2, 0, 5])], [x6]),
        ("scatter", "scatter",
         lambda x, v: (x.at[1].set(v[0]), x.at[jnp.array([0, 2])].set(v[1:3]),
                       x.at[7].set(v[0], mode="drop")), [x6, _arr([9.0, -8.0, 7.0], F64)]),
        ("argmax-f64", "argmax", lambda m: (jnp.argmax(m, axis=1), jnp.argmax(m, axis=0)),
         [ties]),
        ("argmin-f64", "argmin", lambda m: (jnp.argmin(m, axis=1), jnp.argmin(m, axis=0)),
         [ties]),
        ("argmax-s32", "argmax", lambda m: jnp.argmax(m, axis=1), [i23]),
        ("dot_general-f64", "dot_general", lambda m, v: m @ v, [m23, _arr([2.0, -1.0, 0.5],
                                                                          F64)]),
        ("dot_general-s32", "dot_general", lambda m, n: jnp.matmul(m, n.T), [i23, i23]),
        ("dot_general-batch", "dot_general", lambda m: jnp.einsum("bij,bj->bi", m, m[:, 0]),
         [_arr(np.arange(12.0).reshape(2, 2, 3) - 5.0, F64)]),
        ("add_any", "add_any", jax.grad(lambda x: x * jnp.sin(x)), [np.float64(0.7)]),
        ("cond-bool", "cond", lambda x: lax.cond(x[0] > 0.0, lambda v: v * 2.0,
                                                 lambda v: v - 1.0, x), [x6]),
        ("cond-index", "cond",
         lambda i, x: jnp.stack([lax.switch(i[k], [lambda v: v + 1.0, lambda v: v * v,
                                                   lambda v: -v], x) for k in range(4)]),
         [_arr([-1, 0, 2, 7], S32), x6]),
        ("scan", "scan",
         lambda x, w: lax.scan(lambda c, t: (c * w[0] + t, c - t), 0.5, x), [x6,
                                                                            _arr([0.9], F64)]),
        ("scan-reverse", "scan",
         lambda x: lax.scan(lambda c, t: (c + t, c * t), 1.0, x, reverse=True), [x6]),
        ("scan-fori", "scan",
         lambda x: lax.fori_loop(0, 4, lambda i, v: v + jnp.asarray(table)[i] * v[i], x),
         [x6]),
        ("jit", "jit", jax.jit(lambda x: x * 3.0 + 1.0), [x6]),
        ("custom_jvp_call", "custom_jvp_call", jax.nn.relu, [x6]),
        ("custom_vjp_call", "custom_vjp_call", _custom_vjp(), [x6]),
        ("platform_index", "platform_index",
         lambda x: lax.platform_dependent(x, cpu=lambda v: v + 1.0, default=lambda v: v - 1.0),
         [x6]),
        ("optimization_barrier", "optimization_barrier",
         lambda x: lax.optimization_barrier(x) * 2.0, [x6]),
        ("iota", "iota", lambda x: jnp.arange(6.0) * x, [x6]),
    ]
    return c


CASES = _elementwise_cases() + _conversion_cases() + _reduction_cases() + _rule_cases()
IDS = [c[0] for c in CASES]


def _primitives(jaxpr) -> set:
    names = set()
    for eqn in jaxpr.eqns:
        names.add(eqn.primitive.name)
        for sub in _cgen._sub_jaxprs(eqn.params):
            names |= _primitives(_cgen._parts(sub)[0])
    return names


@pytest.fixture(scope="module")
def packed():
    """``(each, table)``: each case packed into a function of one float64 input, and the
    whole table packed into one (:func:`pack`), traced when a native test first needs them,
    not at collection.  The native code runs ``each`` (one translated function per case, all
    in one library: :func:`native_many`), XLA runs ``table`` (one program)."""
    return ([pack([(fn, args)]) for _, _, fn, args in CASES],
            pack([(fn, args) for _, _, fn, args in CASES]))


@pytest.fixture(scope="module")
def scalar_run(packed):
    """Every case's results as scalar native code, and the table's as XLA's program."""
    each, (whole, x, _) = packed
    return native_many([(w, xc) for w, xc, _ in each]), xla(whole, x)


@pytest.fixture(scope="module")
def lanes_run(packed):
    """The same, with every case's row of inputs rolled by the lane number within each
    argument (so the lanes differ), as vector code and row by row as XLA's program."""
    lanes = _cgen.cpu_lanes()
    if lanes == 1:
        pytest.skip("this CPU has no float64 vectors for the native batch loop")
    each, (whole, _, _) = packed
    rows = []
    for (_, _, _, args), (_, x, _) in zip(CASES, each, strict=True):
        pieces = np.split(x, np.cumsum([np.asarray(a).size for a in args])[:-1])
        rows.append(np.stack([np.concatenate([np.roll(p, k) for p in pieces])
                              for k in range(lanes)]))
    got = native_many([(w, r) for (w, _, _), r in zip(each, rows, strict=True)], lanes)
    return got, np.stack([xla(whole, row) for row in np.concatenate(rows, axis=1)])


def _compare(case_id, got, want):
    if case_id.split("-")[0] in TRANSCENDENTAL:
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=0.0, err_msg=case_id)
    else:
        np.testing.assert_array_equal(got, want, err_msg=case_id)
    signed = ~np.isnan(want)  # bit for bit: the sign of a zero too (a NaN's sign is free)
    np.testing.assert_array_equal(np.signbit(got[signed]), np.signbit(want[signed]),
                                  err_msg=f"{case_id}: signs")


@pytest.mark.parametrize("index", range(len(CASES)), ids=IDS)
def test_case_binds_its_primitive(index):
    """GIVEN a case of the table WHEN traced THEN its jaxpr holds the primitive it is for
    (the table cannot drift onto another primitive)."""
    case_id, name, fn, args = CASES[index]
    with x64():
        assert name in _primitives(jax.make_jaxpr(fn)(*args)), case_id


@pytest.mark.slow  # one native build of every case
@pytest.mark.xdist_group("cgen-scalar")  # one worker builds them (make test: --dist loadgroup)
@pytest.mark.parametrize("index", range(len(CASES)), ids=IDS)
def test_scalar_native_equals_xla(index, packed, scalar_run):
    """GIVEN a case WHEN run as scalar native code and by XLA THEN the results agree."""
    got, want = scalar_run[0][index], scalar_run[1]
    (mine,), table = packed[0][index][2], packed[1][2][index]
    for g, w in zip(unpack(got, mine), unpack(want, table), strict=True):
        _compare(IDS[index], g, w)


@pytest.mark.slow  # one native build of every case
@pytest.mark.xdist_group("cgen-lanes")  # one worker builds them (make test: --dist loadgroup)
@pytest.mark.parametrize("index", range(len(CASES)), ids=IDS)
def test_vector_native_equals_xla(index, packed, lanes_run):
    """GIVEN a case with different inputs in each lane WHEN run as vector native code and by
    XLA row by row THEN every lane agrees."""
    got, want = lanes_run[0][index], lanes_run[1]
    (mine,), table = packed[0][index][2], packed[1][2][index]
    for lane in range(got.shape[0]):
        for g, w in zip(unpack(got[lane], mine), unpack(want[lane], table), strict=True):
            _compare(f"{IDS[index]} lane {lane}", g, w)


def test_every_rule_has_cases():
    """GIVEN the translator's rule tables and rule methods WHEN listed THEN each has a case
    here, for every operand kind its table rule takes."""
    covered = {c[1] for c in CASES}
    rules = {m[2:] for m in dir(_cgen._Translator) if m.startswith("p_")}
    structural = {"cond", "scan", "optimization_barrier", "platform_index", "jit",
                  "custom_jvp_call", "custom_vjp_call"}
    missing = (set(_cgen._ELEMENTWISE) | set(_cgen._REDUCE) | rules | structural) - covered
    assert not missing, sorted(missing)
    kinds = {(c[1], np.asarray(c[3][0]).dtype) for c in CASES}
    for name, table in _cgen._ELEMENTWISE.items():
        fn = LAX.get(name) or getattr(lax, name, None)
        for kind in table:
            for dt in KIND_DTYPES[kind]:
                arg = _arr(VALUES[dt][:1], dt)
                if name != "add_any" and _accepted(fn, [arg] * (2 if "{1}" in table[kind]
                                                                else 1)):
                    assert (name, dt) in kinds, (name, dt)


def test_refusals_name_what_they_refuse():
    """GIVEN a float32 step, a primitive without a rule (a sort) and an equation carrying a
    parameter the translator does not know WHEN translated THEN each raises
    TranslationError naming the cause."""
    with x64():
        x = np.zeros(3)
        with pytest.raises(_cgen.TranslationError, match="float32"):
            _cgen.translate(lambda v: (jnp.sin(v.astype(jnp.float32)).astype(float),), [x],
                            "f")
        with pytest.raises(_cgen.TranslationError, match="sort"):
            _cgen.translate(lambda v: (jnp.sort(v),), [x], "f")
        closed = jax.make_jaxpr(lambda v: (v + 1.0,))(x)
        inner, _ = _cgen._parts(closed)
        (eqn,) = inner.eqns
        odd = closed.replace(jaxpr=inner.replace(eqns=[eqn.replace(
            params={**eqn.params, "rounding": "toward_zero"})])) if inner is not closed else \
            closed.replace(eqns=[eqn.replace(params={**eqn.params, "rounding": "toward_zero"})])
        with pytest.raises(_cgen.TranslationError, match=re.escape("parameter rounding=")):
            _cgen.translate(None, [x], "f", closed=odd)


@pytest.mark.parametrize("lanes", [1, 4])
@pytest.mark.slow  # two builds
def test_scan_over_the_bound_is_a_loop_equal_to_xla(lanes):
    """GIVEN scans too long to unroll (a 100 000-step fori_loop; a reversed 1000-step scan
    of a body of some 30 statements with xs and stacked ys of two shapes, its carry
    swapped) WHEN translated, scalar and in 4-lane vectors THEN each is one C++ loop and
    the native results equal XLA's (1e-12: the C library's sin against XLA's)."""
    if lanes > _cgen.cpu_lanes():
        pytest.skip(f"this CPU has no {lanes}-lane float64 vectors")

    def fn(c, k, p):
        long = lax.fori_loop(0, 100_000, lambda i, y: jnp.sin(y) * p + 1.0, c)

        def body(carry, x):
            a, b = carry
            w = x * p[0]
            for _ in range(8):  # a long body: the scan is over the statement bound at 1000
                w = jnp.sin(w) * 0.5 + x
            return (b * 0.5 + w, a), (a * x, jnp.stack([b, x]))

        xs = jnp.linspace(0.0, 1.0, 1000) * p[1]
        (a, b), (ys, zs) = lax.scan(body, (c[0], c[1]), xs, reverse=True)
        return (long + jnp.stack([a, b, ys[3] + zs[7, 0] + zs[11, 1]]),)

    with x64():
        src = _cgen.translate(fn, [np.zeros(3), np.zeros(1), np.zeros(3)], "f")
        assert src.count("for (int ") == 2
        rng = np.random.default_rng(4)
        C, P = rng.normal(size=(4, 3)), rng.uniform(-0.9, 0.9, size=(4, 3))
        want = np.stack([np.asarray(jax.jit(fn)(C[i], np.zeros(1), P[i])[0])
                         for i in range(4)])
        native = _cgen.NativeBatch(fn, np.zeros(3), np.zeros(3), stem="test", lanes=lanes)
        native.run(C, P, 1)
    np.testing.assert_allclose(C, want, rtol=1e-12, atol=1e-12)


def test_scan_under_the_bound_is_unrolled():
    """GIVEN a scan just under the unrolling bound's share WHEN translated THEN the source
    holds one statement block per iteration (no refusal below the bound)."""
    with x64():
        src = _cgen.translate(lambda v: (lax.fori_loop(0, 50, lambda i, c: c * v + 1.0, v),),
                              [np.zeros(2)], "f")
    assert len(re.findall(r"const double t\d+ =", src)) >= 50 * 2 * 2  # mul, add; 2 each
