"""The translator's float32 mode (psta._cgen_prelude.SINGLE): the native batch at crazyflow's
precision, twice the vehicles per vector.

GIVEN float32 and 32-bit integer operations at their edges (signed zeros,
infinities, NaN, the bounds of int32 and uint32, shifts past the width,
division by zero and MIN / -1) WHEN run as float32 vector code, one row per
lane, and by XLA without x64 THEN bit for bit the same; the inline ``sin``,
``cos`` and ``acos`` within 2 float32 ulp of the correctly rounded values,
``atan2`` within 3; a closed loop in float32 within 1e-3 of the tracking metrics of XLA's
program and of the float64 native loop, each vehicle's lane the same bit for bit alone or in
a batch.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from cgen_harness import by_rows, native_lanes, native_many
from psta import _cgen, _cgen_prelude
from psta._jax import jax, jnp, x64

lax = jax.lax
S32, U32 = np.dtype("int32"), np.dtype("uint32")
LANES = 2 * _cgen.cpu_lanes()  #: float32 lanes of this CPU's vectors
ULPS = 2.0  #: the stated bound of the inline sin, cos and acos in float32 (measured: 1.3)
ATAN2_ULPS = 3.0  #: and of atan2 (measured: 2.4)

pytestmark = pytest.mark.skipif(_cgen.cpu_lanes() == 1, reason="no vector lanes here")


def _single_lanes(fn, rows: np.ndarray) -> np.ndarray:
    """``fn(row) -> vector`` on each row of ``rows`` (float32 values) as float32 vector code,
    one row per lane."""
    return native_lanes(lambda x: (fn(x),), rows, "float32")


def _xla(fn, rows: np.ndarray) -> np.ndarray:
    with jax.enable_x64(False):
        run = jax.jit(fn)
        return np.stack([np.asarray(run(jnp.asarray(r, jnp.float32)), np.float64)
                         for r in rows])


def _rows(columns: np.ndarray) -> np.ndarray:
    """``columns`` (one row of arguments) rolled by each lane's number, so the lanes differ."""
    return np.stack([np.roll(columns, k) for k in range(LANES)])


# -- integers in 32-bit lanes: carried as 16-bit halves, exact in float32 ------------------
S32_VALUES = [0, 1, -7, 32, 33, -1, -2 ** 31, 2 ** 31 - 1]
U32_VALUES = [0, 7, 32, 2 ** 31, 2 ** 31 + 5, 2 ** 32 - 1]


def _halves(values, dtype) -> np.ndarray:
    bits = np.asarray(values, dtype).view(np.uint32)
    return np.concatenate([bits >> 16, bits & 0xFFFF]).astype(np.float64)


def _joined(x, n: int, dtype):
    """The ``n`` integers of ``dtype`` carried in ``x``'s first ``2 n`` values (their halves)."""
    hi, lo = x[:n].astype(jnp.uint32), x[n:2 * n].astype(jnp.uint32)
    return ((hi << 16) | lo).astype(dtype)  # uint32 -> int32: the same bits


def _split(v) -> jnp.ndarray:
    """An integer vector's 16-bit halves, as float32."""
    bits = v.astype(jnp.uint32)
    return jnp.concatenate([(bits >> 16).astype(jnp.float32),
                            (bits & 0xFFFF).astype(jnp.float32)])


BINARY = {"add": lax.add, "sub": lax.sub, "mul": lax.mul, "div": lax.div, "rem": lax.rem,
          "max": lax.max, "min": lax.min, "and": lax.bitwise_and, "or": lax.bitwise_or,
          "xor": lax.bitwise_xor, "shift_left": lax.shift_left,
          "shift_right_logical": lax.shift_right_logical,
          "shift_right_arithmetic": lax.shift_right_arithmetic,
          "lt": lax.lt, "le": lax.le, "gt": lax.gt, "ge": lax.ge, "eq": lax.eq, "ne": lax.ne}
UNARY = {"neg": lax.neg, "sign": lax.sign, "not": lax.bitwise_not,
         "to_float": lambda a: a.astype(jnp.float32)}


@pytest.mark.slow  # vector integer divisions to compile
@pytest.mark.parametrize("dtype", [S32, U32], ids=["int32", "uint32"])
def test_integer_operations_are_xla_s_bit_for_bit(dtype):
    """Wrap-around, division by zero and MIN / -1, shifts by -1, 0, 32 and 33, uint32's
    order above 2^31, conversions to the other integer and to float32."""
    values = S32_VALUES if dtype == S32 else U32_VALUES
    a, b = (np.asarray(v) for v in zip(*itertools.product(values, values), strict=True))
    n = a.size
    other = U32 if dtype == S32 else S32
    ops = {**BINARY, **UNARY, **({"abs": lax.abs} if dtype == S32 else {}),
           "to_other": lambda v: v.astype(other)}

    def case(name, op):
        def fn(x):
            xa, xb = _joined(x, n, dtype), _joined(x[2 * n:], n, dtype)
            r = op(xa, xb) if name in BINARY else op(xa)
            return (r.astype(jnp.float32) if r.dtype in (jnp.bool_, jnp.float32)
                    else _split(r)),
        return fn

    rows = _rows(np.concatenate([_halves(a, dtype), _halves(b, dtype)]))
    cases = {name: case(name, op) for name, op in ops.items()}
    got = native_many([(fn, rows) for fn in cases.values()], LANES, "float32")
    for (name, fn), g in zip(cases.items(), got, strict=True):
        np.testing.assert_array_equal(g, _xla(lambda x, fn=fn: fn(x)[0], rows), err_msg=name)


#: no subnormal results: XLA:CPU flushes them to zero, the native code keeps them
FLOATS = [0.0, -0.0, 1.0, -2.5, 0.1, 1e-3, 3e30, -3e30, np.inf, -np.inf, np.nan]
TO_INT = [2.7, -2.7, 2.0 ** 31, -(2.0 ** 31), 2.0 ** 31 - 128, 2.0 ** 32, 2.0 ** 32 - 256, -1.0,
          1e10, -1e10]


def test_float_operations_and_conversions_are_xla_s_bit_for_bit():
    """Arithmetic, NaN-propagating max/min with signed zeros, rounding, finiteness, the
    division by a constant (the product by its float32 reciprocal), and the saturating
    conversions to int32 and uint32 (NaN 0)."""
    a, b = (np.asarray(v) for v in zip(*itertools.product(FLOATS, FLOATS), strict=True))
    n = a.size
    conv = np.asarray(FLOATS + TO_INT)
    ops = {"add": lambda xa, xb: xa + xb, "sub": lambda xa, xb: xa - xb,
           "mul": lambda xa, xb: xa * xb, "div": lambda xa, xb: xa / xb,
           "max": lax.max, "min": lax.min, "max0": lambda xa, _: lax.max(xa, 0.0),
           "min1": lambda xa, _: lax.min(xa, 1.0), "neg": lambda xa, _: -xa,
           "abs": lambda xa, _: jnp.abs(xa), "sqrt": lambda xa, _: jnp.sqrt(xa),
           "floor": lambda xa, _: jnp.floor(xa), "ceil": lambda xa, _: jnp.ceil(xa),
           "round": lambda xa, _: jnp.round(xa), "sign": lambda xa, _: lax.sign(xa),
           "isfinite": lambda xa, _: jnp.isfinite(xa).astype(jnp.float32),
           "div3": lambda xa, _: xa / 3.0, "div10": lambda xa, _: xa / 10.0,
           "where": lambda xa, xb: jnp.where(xa > xb, xa, xb)}

    def case(op):
        return lambda x: (op(x[:n], x[n:2 * n]),)

    def conversions(x):
        xc = x[2 * n:]
        return (jnp.concatenate([_split(xc.astype(jnp.int32)), _split(xc.astype(jnp.uint32))]),)

    rows = _rows(np.concatenate([a, b, conv]))
    cases = {**{name: case(op) for name, op in ops.items()}, "conversions": conversions}
    got = native_many([(fn, rows) for fn in cases.values()], LANES, "float32")
    for (name, fn), g in zip(cases.items(), got, strict=True):
        want = _xla(lambda x, fn=fn: fn(x)[0], rows)
        np.testing.assert_array_equal(g, want, err_msg=name)
        same = ~np.isnan(want)
        np.testing.assert_array_equal(np.signbit(g[same]), np.signbit(want[same]), err_msg=name)


# -- the inline functions --------------------------------------------------------------------
def _ulps32(got: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """``|got - exact|`` in float32 units of the last place of the rounded exact value."""
    want = exact.astype(np.float32)
    unit = np.spacing(np.maximum(np.abs(want), np.finfo(np.float32).tiny)).astype(np.float64)
    return np.abs(got - exact) / unit


def _inline(fn, *columns) -> np.ndarray:
    """``fn`` over ``columns`` rounded to float32, cut into rows of 64, one row per lane."""
    return by_rows(fn, *(c.astype(np.float32).astype(np.float64) for c in columns), row=64,
                   precision="float32")


def test_sin_and_cos_within_2_ulp_to_the_reduction_s_limit():
    rng = np.random.default_rng(3)
    lim = _cgen_prelude.SINCOS_LIMIT
    k = rng.integers(-60000, 60000, 64 * LANES).astype(float)
    x = np.concatenate([rng.uniform(-1e-3, 1e-3, 64 * LANES), rng.uniform(-4, 4, 64 * LANES),
                        rng.uniform(-lim, lim, 64 * LANES),
                        k * (np.pi / 2) + rng.uniform(-1e-3, 1e-3, k.size)])
    x = np.clip(x, -lim, lim).astype(np.float32).astype(np.float64)
    got = _inline(lambda v: jnp.concatenate([jnp.sin(v), jnp.cos(v)]), x).reshape(-1, 2, 64)
    s, c = got[:, 0].reshape(-1), got[:, 1].reshape(-1)
    assert _ulps32(s, np.sin(x)).max() <= ULPS
    assert _ulps32(c, np.cos(x)).max() <= ULPS
    assert np.signbit(s[x == 0.0]).tolist() == np.signbit(x[x == 0.0]).tolist()


def test_sin_and_cos_beyond_the_limit_and_at_special_values():
    special = np.array([np.inf, -np.inf, np.nan, 3e5, -1e7, 3e38, -2e5, 1.5e5] * 8)
    got = _inline(lambda v: jnp.concatenate([jnp.sin(v), jnp.cos(v)]),
                  np.tile(special, LANES)).reshape(-1, 2, 64)
    x = np.tile(special, LANES).astype(np.float32).astype(np.float64).reshape(-1, 64)
    finite = np.isfinite(x)
    for got_f, f in ((got[:, 0], np.sin), (got[:, 1], np.cos)):
        assert np.isnan(got_f[~finite]).all()
        assert _ulps32(got_f[finite], f(x[finite])).max() <= 1.0  # the C library's float32


def test_acos_within_2_ulp_and_nan_outside():
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.uniform(-1, 1, 64 * LANES), np.linspace(-1, 1, 64 * LANES),
                        1 - rng.uniform(0, 1e-3, 64 * LANES), rng.uniform(0.49, 0.51, 64)])
    x = x[: x.size // 64 * 64].astype(np.float32).astype(np.float64)
    got = _inline(jnp.arccos, x)
    assert _ulps32(got, np.arccos(x)).max() <= ULPS
    out = _inline(jnp.arccos, np.array([1.5, -1.0000001, np.nan, np.inf] * 16))
    assert np.isnan(out).all()


def test_atan2_within_3_ulp_over_octants_and_the_c_library_s_special_values():
    rng = np.random.default_rng(5)
    r, t = rng.uniform(1e-3, 1e3, 64 * 4 * LANES), rng.uniform(-np.pi, np.pi, 64 * 4 * LANES)
    y, x = (v.astype(np.float32).astype(np.float64) for v in (r * np.sin(t), r * np.cos(t)))
    got = _inline(jnp.arctan2, y, x)
    assert _ulps32(got, np.arctan2(y, x)).max() <= ATAN2_ULPS
    special = [0.0, -0.0, np.inf, -np.inf, np.nan, 1.0, -1.0]
    ys, xs = (np.array(v * 2)[:64] for v in zip(*itertools.product(special, special),
                                                strict=True))
    got = _inline(jnp.arctan2, ys, xs)
    want = np.array([math.atan2(a, b) for a, b in zip(ys, xs, strict=True)], np.float32)
    np.testing.assert_array_equal(got.astype(np.float32).view(np.uint32)[~np.isnan(want)],
                                  want.view(np.uint32)[~np.isnan(want)])
    assert np.isnan(got[np.isnan(want)]).all()


# -- a closed loop ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def flights():
    from psta.experiments import speed
    from psta.experiments.batches import prepare_batch
    from psta.sim import batch

    with x64():
        sc, ctrl = speed._scenario(400)
        prog = prepare_batch(sc, ctrl, **speed.batch_inputs(sc, 2 * LANES + 3))
        return prog, {"xla": prog.result(prog.run()),
                      **{p: prog.result(batch.run_native(prog, 1, precision=p))
                         for p in ("float64", "float32")}}


@pytest.mark.parametrize("reference", ["xla", "float64"])
def test_a_float32_flight_keeps_float64_s_metrics_within_1e_3(flights, reference):
    """GIVEN 19 vehicles of the speed benchmark's batch over 400 steps WHEN flown natively in
    float32 THEN their tracking metrics are XLA's program's and the float64 native loop's to 1e-3
    (measured: 1e-4), the total variations to 2e-2 (measured on 256 vehicles: 6e-3)."""
    _, res = flights
    for name, v64 in res[reference].metrics.items():
        v32 = np.asarray(res["float32"].metrics[name], np.float64)
        v64 = np.asarray(v64, np.float64)
        if "saturated" in name:  # a sample at a threshold may count apart
            np.testing.assert_allclose(v32, v64, atol=2.0 / 200, err_msg=name)
        elif name.startswith("tv_"):  # and change a total variation by its step
            np.testing.assert_allclose(v32, v64, rtol=2e-2, err_msg=name)
        elif name == "orthonormality_error_max":  # float32's rounding, not float64's
            assert (v32 < 1e-4).all() and (v64 < 1e-12).all()
        else:
            np.testing.assert_allclose(v32, v64, rtol=1e-3, atol=1e-6, err_msg=name)
    assert np.asarray(res["float32"].metrics["pos_rmse_m"]).min() > 1.0  # a real flight


def test_each_vehicle_s_lane_is_the_same_alone_as_in_the_batch(flights):
    from psta.sim import batch

    prog, res = flights
    with x64():
        one = jax.tree_util.tree_map(lambda x: np.asarray(x)[5:6], prog.args)
        alone = prog.result(batch.run_native(prog._replace(args=one, batch_size=1), 1,
                                             precision="float32"))
    for name, v in alone.metrics.items():
        np.testing.assert_array_equal(np.asarray(v),
                                      np.asarray(res["float32"].metrics[name])[5:6], err_msg=name)


def test_the_intrinsics_of_another_compiler_compute_the_same(monkeypatch):
    """GIVEN float32 minima, maxima and sin/cos (fused multiply-adds) over signed zeros, NaN
    and infinities WHEN built with the prelude's branch for another compiler
    (``<immintrin.h>``'s ``_ps`` intrinsics) and with GCC's builtins THEN bit for bit the
    same."""
    def fn(x):
        y = jnp.roll(x, 1)
        return jnp.concatenate([jnp.minimum(x, y), jnp.maximum(x, y), jnp.sin(x), jnp.cos(y)])

    special = [0.0, -0.0, np.nan, np.inf, -np.inf, 1.0, -1.0, 3e5, -3.5, 1e-3]
    rng = np.random.default_rng(6)
    rows = np.stack([np.concatenate([np.roll(special, k), rng.normal(0, 4, 22)])
                     for k in range(LANES)]).astype(np.float32).astype(np.float64)
    builtins = _single_lanes(fn, rows)
    gate = "#if defined(__GNUC__) && !defined(__clang__)"
    prelude = _cgen_prelude.vector_prelude
    assert gate in prelude(LANES, "float32")
    monkeypatch.setattr(_cgen_prelude, "vector_prelude",
                        lambda *args: prelude(*args).replace(gate, "#if 0"))
    intrinsics = _single_lanes(fn, rows)
    assert np.array_equal(builtins.view(np.int64), intrinsics.view(np.int64))
    assert np.isnan(builtins).any() and (builtins == 0.0).any()


def test_float32_is_refused_where_it_cannot_run(monkeypatch):
    """GIVEN float32 asked of the XLA loop, an unknown precision, or a CPU without vectors WHEN
    flown THEN an error that says so (no silent float64)."""
    from psta.core.errors import ValidationError
    from psta.experiments import speed
    from psta.experiments.batches import fly_batch

    with x64():
        sc, ctrl = speed._scenario(20)
        inputs = speed.batch_inputs(sc, 3)
    with pytest.raises(ValueError, match="native loop only"):
        fly_batch(sc, ctrl, backend="xla", precision="float32", **inputs)
    with pytest.raises(ValidationError, match="float16"):
        fly_batch(sc, ctrl, precision="float16", **inputs)
    monkeypatch.setenv("PSTA_NATIVE_LANES", "1")
    with pytest.raises(ValueError, match="vector lanes only"):
        fly_batch(sc, ctrl, precision="float32", **inputs)


@pytest.mark.slow  # two native builds per case
@pytest.mark.parametrize(("scenario", "controller"),
                         [("disturbance-gusts", "psta-obs"), ("limits-agile", "smc")])
def test_other_scenarios_and_controllers_fly_alike_in_float32(scenario, controller):
    """GIVEN gusts with the wrench observer, and a 1 g circle with a chattering SMC WHEN five
    vehicles fly 4 s in float32 and in float64 THEN the position RMSE agree to 1e-2 (measured:
    2.4e-3 at most)."""
    from psta.experiments.assembly import build_run
    from psta.experiments.batches import fly_batch
    from psta.scenarios.loader import load_scenario
    from psta.sim import batch

    with x64():
        sc = load_scenario(scenario, ["duration_s=4.0", "metrics_window_s=[2.0, 4.0]"])
        ctrl = build_run(sc, controller).controller
        vehicle = batch.vehicle_variants(sc.vehicle, mass_scale=np.linspace(0.9, 1.05, 5))
    rmse = {p: np.asarray(fly_batch(sc, ctrl, vehicle=vehicle, precision=p, backend="native")
                          .metrics["pos_rmse_m"]) for p in ("float64", "float32")}
    np.testing.assert_allclose(rmse["float32"], rmse["float64"], rtol=1e-2)
    assert (rmse["float64"] > 1e-3).all()


_XLA_FLOAT32 = """
import json, sys
import numpy as np
from psta._jax import configure_process, x64
configure_process()
from psta.analysis.metrics import tracking_metrics
from psta.experiments.assembly import build_run
from psta.experiments.batches import _engine_inputs
from psta.scenarios.loader import load_scenario
from psta.sim import runner
out = []
for mass in json.loads(sys.argv[1]):
    with x64():
        sc = load_scenario("paper-circle", [f"vehicle.mass_kg={mass}",
                                            "vehicle.model_mass_kg=3.81"])
        flight, plant = _engine_inputs(sc)
        ctrl = build_run(sc, "psta").controller
    log = runner.rollout_float32(flight, ctrl, plant, whole_loop=True)
    out.append(float(np.asarray(tracking_metrics(log, sc.vehicle, flight.window_s)["pos_rmse_m"])))
print(json.dumps(out))
"""


@pytest.mark.slow  # a process of its own for XLA's float32 loop, and a native build
def test_native_float32_is_xla_s_float32_loop_where_float64_differs():
    """GIVEN paper-circle at its 100 Hz (the plant's sub-steps a C++ loop), nominal and 1.0 and
    1.3 % heavier than the controller assumes (thrust at its limit) WHEN flown by XLA's whole
    loop in float32 (``runner.rollout_float32``, in a process that traces nothing in float64)
    and by the native float32 batch THEN their position RMSE agree to 1e-2 (measured: 2e-6,
    1.2e-3, 2.8e-3), where float64's differs from XLA's float32 by 2.8 % and 18 % on the heavy
    vehicles: the loop's own sensitivity to rounding, not the translation."""
    import json
    import subprocess
    import sys

    from psta.experiments.assembly import build_run
    from psta.experiments.batches import fly_batch
    from psta.scenarios.loader import load_scenario
    from psta.sim import batch

    masses = [3.81, 3.85, 3.859]
    proc = subprocess.run([sys.executable, "-c", _XLA_FLOAT32, json.dumps(masses)],
                          capture_output=True, text=True, timeout=600, check=True)
    xla32 = np.array(json.loads(proc.stdout.strip().splitlines()[-1]))
    with x64():
        scenarios = [load_scenario("paper-circle", [f"vehicle.mass_kg={m}",
                                                    "vehicle.model_mass_kg=3.81"])
                     for m in masses]
        ctrl = build_run(scenarios[0], "psta").controller
        vehicle = batch.stack([sc.vehicle for sc in scenarios])
    rmse = {p: np.asarray(fly_batch(scenarios[0], ctrl, vehicle=vehicle, precision=p,
                                    backend="native").metrics["pos_rmse_m"])
            for p in ("float32", "float64")}
    np.testing.assert_allclose(rmse["float32"], xla32, rtol=1e-2)
    assert (abs(rmse["float64"][1:] - xla32[1:]) > 2e-2 * xla32[1:]).all()  # float32's own
