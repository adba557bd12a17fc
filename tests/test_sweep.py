"""Monte Carlo sweeps (psta.sweep): spec, samples, Dask clusters of real processes, resume.

Oracles: the draw is a function of (seed, i) only; a sweep interrupted and
resumed, or run on another cluster, or with a worker SIGKILLed mid-sweep,
gives every (sample, controller) row exactly once and bit-for-bit the
metrics of an undisturbed run; a resumed sweep recomputes no finished chunk
(same files, same inodes and mtimes; the computed-chunk counter).
"""

import math
import os
import signal
import socket
import threading
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dask_procs import dask_processes, jax_cache
from psta import cli
from psta.cli import main
from psta.schema import SchemaError
from psta.sim import batch
from psta.sweep import samples
from psta.sweep.engine import chunk_path, dask_client, run_sweep
from psta.sweep.spec import load_sweep_spec, parse_sweep_spec
from spec_checks import accepted_or_schema_error, assert_names_field, scalars, values

pytestmark = pytest.mark.slow  # outside `make test-fast`

SPEC = """
name = "test-sweep"
scenario = "paper-circle"
overrides = ["duration_s=2", "metrics_window_s=[1, 2]", "initial.position_m=[1, 0, 0.3]"]
controllers = ["psta", "smc"]
samples = {samples}
seed = {seed}
chunk_size = {chunk}

[[disturbance]]
kind = "gusts"
amplitude_N = 2.0
mean_interval_s = 0.5

[parameters]
"vehicle.mass_scale" = {{ dist = "uniform", low = 0.95, high = 1.02 }}
"vehicle.inertia_scale" = {{ dist = "normal", mean = 1.0, std = 0.1, low = 0.8, high = 1.2 }}
"disturbance.0.amplitude_scale" = {{ dist = "uniform", low = 0.5, high = 1.2 }}
"disturbance.0.phase_offset_rad" = {{ dist = "uniform", low = 0.0, high = 6.28 }}
"disturbance.2.seed" = {{ dist = "index", start = 7 }}
"initial.position_offset_m.x" = {{ dist = "normal", mean = 0.0, std = 0.2, low = -0.5, high = 0.5 }}
"controllers.psta.position.K" = {{ dist = "choice", values = [20.0, 25.0, 30.0] }}
{extra}
"""


def write_spec(tmp_path, samples=12, seed=7, chunk=3, extra="", name="spec.toml"):
    path = tmp_path / name
    path.write_text(SPEC.format(samples=samples, seed=seed, chunk=chunk, extra=extra))
    return path


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return jax_cache(tmp_path_factory)


def rows(out):
    return pq.read_table(out / "results.parquet").to_pylist()


def comparable(table_rows):
    """Rows keyed by (sample, controller), without the timing column."""
    out = {}
    for r in table_rows:
        key = (r["sample"], r["controller"])
        assert key not in out, f"duplicate row {key}"
        out[key] = {k: v for k, v in r.items() if k != "wall_s"}
    return out


def assert_same(a, b):
    assert a.keys() == b.keys()
    for key in a:
        for col, va in a[key].items():
            vb = b[key][col]
            same = va == vb or (isinstance(va, float) and math.isnan(va) and math.isnan(vb))
            assert same, (key, col, va, vb)


def assert_complete(table_rows, spec):
    keys = sorted((r["sample"], r["controller"]) for r in table_rows)
    expected = sorted((i, c) for i in range(spec.samples) for c in spec.controllers)
    assert keys == expected  # every sample exactly once per controller


# --- samples and spec (no cluster) ---------------------------------------------------------

def test_sample_i_is_a_function_of_seed_and_i_only(tmp_path):
    spec = load_sweep_spec(write_spec(tmp_path))
    p = spec.parameters
    forward = [samples.draw_sample(p, 7, i) for i in range(12)]
    backward = [samples.draw_sample(p, 7, i) for i in reversed(range(12))][::-1]
    assert forward == backward
    assert forward != [samples.draw_sample(p, 8, i) for i in range(12)]
    # adding a parameter leaves the others' draws unchanged
    more = {**p, "vehicle.zzz": {"dist": "uniform", "low": 0.0, "high": 1.0, "log": False}}
    for i, s in enumerate(forward):
        assert {k: v for k, v in samples.draw_sample(more, 7, i).items() if k in p} == s
    for s in forward:
        assert 0.95 <= s["vehicle.mass_scale"] <= 1.02
        assert 0.8 <= s["vehicle.inertia_scale"] <= 1.2
        assert s["controllers.psta.position.K"] in (20.0, 25.0, 30.0)
    assert [s["disturbance.2.seed"] for s in forward] == list(range(7, 19))


@settings(max_examples=300)
@given(x=st.floats(-37.0, 8.0), p=st.floats(1e-300, 1.0, exclude_max=True))
def test_normal_cdf_and_quantile_are_scipy_s_to_rounding(x, p):
    """GIVEN a point x and a probability p, WHEN the sweep's normal CDF and quantile (the
    standard library's erfc and AS 241) are evaluated, THEN they are SciPy's ndtr and ndtri
    to the conditioning of the tail (x^2 eps relative) and one inverts the other."""
    from scipy.special import ndtr, ndtri

    assert math.isclose(samples.normal_cdf(x), ndtr(x), rel_tol=1e-15 * (4.0 + x * x))
    z = samples.normal_quantile(p)
    assert math.isclose(z, ndtri(p), rel_tol=1e-14, abs_tol=1e-15)
    assert math.isclose(samples.normal_cdf(z), p, rel_tol=1e-12 * (4.0 + z * z))


def test_normal_quantile_is_infinite_at_and_beyond_0_and_1():
    assert samples.normal_quantile(0.0) == -math.inf == samples.normal_quantile(-1e-9)
    assert samples.normal_quantile(1.0) == math.inf == samples.normal_quantile(1.5)
    assert samples.normal_quantile(0.5) == 0.0 and samples.normal_cdf(0.0) == 0.5


def test_distributions_respect_bounds_and_weights():
    n = 4000
    tn = {"dist": "normal", "mean": 0.0, "std": 1.0, "low": 0.5, "high": 3.0}
    x = np.array([samples.draw_one(tn, 1, i, "a") for i in range(n)])
    assert x.min() >= 0.5 and x.max() <= 3.0
    # truncated standard normal on [0.5, 3]: mean (phi(a) - phi(b)) / (Phi(b) - Phi(a)) = 1.1317
    assert abs(x.mean() - 1.1317) < 0.03
    lu = {"dist": "uniform", "low": 1.0, "high": 100.0, "log": True}
    y = np.log10([samples.draw_one(lu, 2, i, "b") for i in range(n)])
    assert abs(np.mean(y) - 1.0) < 0.03 and y.min() >= 0.0 and y.max() <= 2.0
    ch = {"dist": "choice", "values": ["a", "b"], "weights": [3.0, 1.0]}
    z = [samples.draw_one(ch, 3, i, "c") for i in range(n)]
    assert abs(z.count("a") / n - 0.75) < 0.03
    it = {"dist": "integers", "low": -2, "high": 2}
    assert {samples.draw_one(it, 4, i, "d") for i in range(200)} == {-2, -1, 0, 1, 2}


@pytest.mark.parametrize(("extra", "field"), [
    ('"vehicle.mass_scale" = { dist = "normal", mean = 1.0, std = 0.1 }',
     "parameters.vehicle.mass_scale.low"),
    ('"disturbance.5.amplitude_scale" = { dist = "uniform", low = 0.0, high = 1.0 }',
     "parameters.disturbance.5.amplitude_scale"),
    ('"disturbance.2.frequency_hz" = { dist = "uniform", low = 0.1, high = 1.0 }',
     "parameters.disturbance.2.frequency_hz"),
    ('"disturbance.0.seed" = { dist = "index" }', "parameters.disturbance.0.seed"),
    ('"faults.position_noise_m" = { dist = "uniform", low = 0.0, high = 11.0 }',
     "parameters.faults.position_noise_m.high"),
    ('"faults.latency_steps" = { dist = "uniform", low = 0.0, high = 2.0 }',
     "parameters.faults.latency_steps.dist"),
    ('"controllers.psta.position.B" = { dist = "uniform", low = -1.0, high = 2.0 }',
     "parameters.controllers.psta.position.B.low"),
    ('"controllers.pid.position_p_per_s" = { dist = "uniform", low = 1.0, high = 2.0 }',
     "parameters.controllers.pid.position_p_per_s"),
    ('"vehicle.mass" = { dist = "uniform", low = 1.0, high = 2.0 }',
     "parameters.vehicle.mass"),
    ('"vehicle.mass_scale" = { dist = "gamma", low = 1.0 }', "parameters.vehicle.mass_scale.dist"),
])
def test_bad_specs_name_the_field(tmp_path, capsys, extra, field):
    text = SPEC.format(samples=4, seed=0, chunk=2, extra="")
    text = text.replace('"vehicle.mass_scale" = { dist = "uniform", low = 0.95, high = 1.02 }\n',
                        "")
    path = tmp_path / "bad.toml"
    path.write_text(text + extra + "\n")
    assert_names_field(load_sweep_spec, "sweep", path, field, tmp_path / "o", capsys)


def test_top_level_errors_name_the_field(tmp_path):
    base = write_spec(tmp_path).read_text()
    for old, new, field in [
        ("samples = 12", "samples = 0", "samples"),
        ('controllers = ["psta", "smc"]', 'controllers = ["psta", "nope"]', "controllers"),
        ('scenario = "paper-circle"', 'scenario = "no-such"', "scenario"),
        ('"duration_s=2"', '"duration_s=-2"', "duration_s"),
        ("chunk_size = 3", "chunk_size = 3\nsurprise = 1", "surprise"),
    ]:
        path = tmp_path / "t.toml"
        path.write_text(base.replace(old, new))
        with pytest.raises(SchemaError) as err:
            load_sweep_spec(path)
        assert f"field '{field}'" in str(err.value), (field, str(err.value))


KEYS = ["name", "scenario", "overrides", "controllers", "samples", "seed", "chunk_size",
        "diverged_error_m", "disturbance", "parameters", "description"]
DIST = st.fixed_dictionaries({"dist": st.sampled_from(["uniform", "normal", "choice", "integers",
                                                       "index", "fixed", "x"])},
                             optional={"low": scalars, "high": scalars, "mean": scalars,
                                       "std": scalars, "values": values, "weights": values,
                                       "value": values, "start": scalars, "log": scalars})
PATHS = st.sampled_from(["vehicle.mass_scale", "vehicle.inertia_scale",
                         "disturbance.0.amplitude_scale", "disturbance.1.frequency_hz",
                         "disturbance.0.phase_offset_rad", "disturbance.0.seed",
                         "faults.position_noise_m", "faults.latency_steps", "faults.noise_seed",
                         "initial.position_offset_m.x", "initial.rpy_offset_rad.yaw",
                         "controllers.psta.position.K", "controllers.psta.scheme",
                         "controllers.smc.x", "bogus"])


@settings(max_examples=120)
@given(data=st.dictionaries(st.sampled_from(KEYS), values, max_size=8))
def test_fuzz_any_structure_is_a_spec_or_a_schema_error(data):
    good = {"name": "f", "scenario": "paper-circle", "controllers": ["psta"], "samples": 2}
    accepted_or_schema_error(lambda: parse_sweep_spec({**good, **data}))
    accepted_or_schema_error(lambda: parse_sweep_spec(data))


@settings(max_examples=120)
@given(params=st.dictionaries(PATHS, DIST, max_size=3))
def test_fuzz_any_parameters_are_a_spec_or_a_schema_error(params):
    good = {"name": "f", "scenario": "paper-circle", "controllers": ["psta", "smc"],
            "samples": 3, "overrides": ["duration_s=1"]}
    accepted_or_schema_error(lambda: parse_sweep_spec({**good, "parameters": params}))


@settings(max_examples=100)
@given(text=st.text(max_size=300))
def test_fuzz_any_file_text_is_a_spec_or_a_schema_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "s.toml"
    path.write_text(text)
    accepted_or_schema_error(lambda: load_sweep_spec(path))


def test_noisy_and_delayed_samples_are_batched_as_their_rollouts_fly():
    """One call, one list of rows: samples without faults batched, those with sensor noise,
    an accelerometer bias and a delay in batches of their own (one per delay: the delay
    line's length), on the FaultyPlant each rollout flies.

    The per-sample path (rollout) gives every sample the same metrics: a batched program
    is one rounding apart from the runner (psta.sim.batch; the native loop's inline sin/cos
    a few ulp), amplified by the closed loop, relative 1e-8 over 1 s; the noise is drawn
    from each sample's own seed in both.
    Sensor noise is measured on the true state: a 3 mm noise moves the RMSE by little.
    """
    from psta.controllers.base import build_controller
    from psta.sweep import worker

    spec = parse_sweep_spec({
        "name": "eq", "scenario": "paper-circle", "controllers": ["geometric"], "samples": 3,
        "overrides": ["duration_s=1", "metrics_window_s=[0.2, 1]",
                      "initial.position_m=[1, 0, 0.3]"],
        "disturbance": [{"kind": "gusts", "amplitude_N": 3.0, "mean_interval_s": 0.2}],
        "parameters": {
            "vehicle.mass_scale": {"dist": "uniform", "low": 0.9, "high": 1.0},
            "vehicle.inertia_scale": {"dist": "uniform", "low": 0.8, "high": 1.2},
            "disturbance.0.amplitude_scale": {"dist": "uniform", "low": 0.5, "high": 1.5},
            "disturbance.0.phase_offset_rad": {"dist": "uniform", "low": 0.0, "high": 3.0},
            "disturbance.1.frequency_hz": {"dist": "choice", "values": [0.2, 0.5]},
            "disturbance.2.seed": {"dist": "index"},
            "initial.rpy_offset_rad.yaw": {"dist": "uniform", "low": -0.2, "high": 0.2},
            "initial.position_offset_m.z": {"dist": "uniform", "low": -0.2, "high": 0.2},
            "faults.position_noise_m": {"dist": "fixed", "value": 0.0}}})
    vals = [samples.draw_sample(spec.parameters, spec.seed, i) for i in range(3)]
    noisy = {**vals[1], "faults.position_noise_m": 0.003}
    others = [{**vals[0], "faults.position_noise_m": 0.002, "faults.noise_seed": 5,
               "faults.accel_noise_m_s2": 0.1},
              {**vals[2], "faults.attitude_noise_rad": 0.004, "faults.latency_steps": 2},
              {**vals[2], "faults.rate_noise_rad_s": 0.01, "faults.latency_steps": 2,
               "faults.noise_seed": 9}]
    with pytest.warns(RuntimeWarning, match="sensor faults"):
        got = worker.run_samples(spec.plan["scenario"], ["geometric"], list(range(7)),
                                 [*vals, noisy, *others], 3, 5.0, backend="auto")
    assert [r["path"] for r in got[3:]] == ["xla"] * 4
    assert [r["sample"] for r in got] == list(range(7))
    assert {r["status"] for r in got} == {"ok"}
    _, sc, ctx = worker.scenario_of(spec.plan["scenario"])
    for v, row in zip([*vals, noisy, *others], got, strict=True):
        ctrl = build_controller("geometric", ctx, sc.gains("geometric"))
        m = worker.rollout_metrics(sc, ctrl, worker.make_variant(sc, v))
        for k in ("pos_rmse_m", "pos_max_m", "yaw_rmse_rad", "tv_thrust_N_per_s",
                  "tv_moment_Nm_per_s", "tilt_max_deg", "window_samples"):
            assert m[k] == pytest.approx(row[k], rel=1e-8, abs=1e-12), k
    assert np.ptp([r["pos_rmse_m"] for r in got[:3]]) > 1e-3  # the samples really differ
    clean, noise = got[1]["pos_rmse_m"], got[3]["pos_rmse_m"]
    assert noise != clean and abs(noise - clean) < clean  # noisy, but the same flight
    assert got[5]["pos_rmse_m"] != got[6]["pos_rmse_m"] != got[2]["pos_rmse_m"]
    # backend "native" runs them on XLA's batch too (the native loop cannot), the same rows
    notes: set = set()
    again = worker.run_samples(spec.plan["scenario"], ["geometric"], [3], [noisy], 3, 5.0,
                               backend="native", notes=notes)
    assert again[0]["path"] == "xla" and again[0]["pos_rmse_m"] == got[3]["pos_rmse_m"]
    assert any("random numbers" in n for n in notes)


def test_samples_the_batch_cannot_express_fall_back_to_rollout_transparently():
    """GIVEN a scenario whose [faults] drop a payload (the plant itself changes mid-flight)
    WHEN a worker call runs its samples with a jittable controller and the MPC (a host
    controller) THEN every row says rollout and is the sample's own rollout."""
    from psta.sweep import worker

    spec = parse_sweep_spec({
        "name": "fb", "scenario": "paper-circle", "controllers": ["geometric"], "samples": 2,
        "overrides": ["duration_s=1", "metrics_window_s=[0.2, 1]",
                      "initial.position_m=[1, 0, 0.3]", "faults.payload.time_s=0.5",
                      "faults.payload.mass_fraction=0.02"],
        "parameters": {"vehicle.mass_scale": {"dist": "uniform", "low": 0.9, "high": 1.0}}})
    vals = [samples.draw_sample(spec.parameters, spec.seed, i) for i in range(2)]
    assert worker.compiled_per_sample(spec.plan["scenario"], ["geometric"], spec.parameters)
    got = worker.run_samples(spec.plan["scenario"], ["geometric"], [0, 1], vals, 2, 5.0)
    assert [r["path"] for r in got] == ["rollout", "rollout"]
    key, sc, ctx = worker.scenario_of(spec.plan["scenario"])
    for v, row in zip(vals, got, strict=True):
        ctrl = worker.controller_of(key, sc, ctx, "geometric")
        m = worker.rollout_metrics(sc, ctrl, worker.make_variant(sc, v))
        assert m["pos_rmse_m"] == row["pos_rmse_m"] and row["status"] == "ok"


def test_samples_compiled_one_by_one_are_told_apart_from_batched_ones(tmp_path):
    """A sweep runs in the driver process unless its samples compile a program each
    (psta.sweep.engine.in_driver): a rotor loss or payload step in the scenario or a
    controller that is not jittable make them; gains, vehicles, disturbances, starts and
    the sensors' faults (batched) do not."""
    from psta.sweep import worker
    from psta.sweep.engine import in_driver

    spec = load_sweep_spec(write_spec(tmp_path))
    plan = spec.plan
    assert not worker.compiled_per_sample(plan["scenario"], plan["controllers"],
                                          plan["parameters"])
    noisy = load_sweep_spec(write_spec(tmp_path, name="noisy.toml", extra=(
        '"faults.position_noise_m" = { dist = "uniform", low = 0.0, high = 0.01 }')))
    assert not worker.compiled_per_sample(noisy.plan["scenario"], plan["controllers"],
                                          noisy.plan["parameters"])
    assert worker.compiled_per_sample(plan["scenario"], ["psta", "mpc"], plan["parameters"])
    noisy_scenario = {**plan["scenario"], "faults": {"position_noise_m": 0.01}}
    assert not worker.compiled_per_sample(noisy_scenario, ["psta"], {})
    faulty = {**plan["scenario"], "faults": {"payload": {"time_s": 1.0, "mass_fraction": 0.1}}}
    assert worker.compiled_per_sample(faulty, ["psta"], {})
    assert in_driver(None, None, None) and not in_driver(None, None, None, True)
    assert not in_driver(None, 2, None) and not in_driver("tcp://127.0.0.1:1", None, None)


def _small_sweep(controllers: list[str]):
    """Four samples of paper-circle at 100 Hz with 10 plant sub-steps (rolled into a C++
    loop by the translator) over the true mass and inertia, the disturbance, a gust seed
    (gust arrays padded per batch), the start and two gains of psta: ``(spec, values)``;
    skips without a C++ compiler."""
    import shutil

    if shutil.which(os.environ.get("CXX", "g++")) is None:
        pytest.skip("no C++ compiler: the native loop cannot be built")
    spec = parse_sweep_spec({
        "name": "paths", "scenario": "paper-circle", "controllers": controllers, "samples": 4,
        "overrides": ["duration_s=1", "metrics_window_s=[0.3, 1]",
                      "initial.position_m=[1, 0, 0.3]"],
        "disturbance": [{"kind": "gusts", "amplitude_N": 3.0, "mean_interval_s": 0.2}],
        "parameters": {
            "vehicle.mass_scale": {"dist": "uniform", "low": 0.9, "high": 1.02},
            "vehicle.inertia_scale": {"dist": "uniform", "low": 0.8, "high": 1.2},
            "disturbance.0.amplitude_scale": {"dist": "uniform", "low": 0.5, "high": 1.5},
            "disturbance.2.seed": {"dist": "index", "start": 11},
            "initial.position_offset_m.y": {"dist": "uniform", "low": -0.3, "high": 0.3},
            "controllers.psta.position.K": {"dist": "uniform", "low": 15.0, "high": 30.0},
            "controllers.psta.attitude.K": {"dist": "choice", "values": [400.0, 600.0]}}})
    return spec, [samples.draw_sample(spec.parameters, spec.seed, i) for i in range(4)]


def test_native_and_xla_rows_of_a_small_sweep_agree():
    """GIVEN the small sweep (:func:`_small_sweep`)
    WHEN one worker call runs it on the native batch loop and on XLA's batch program
    THEN the rows state their paths, the statuses are identical and every metric agrees to
    1e-8 relative (the native loop's inline sin/cos are within 3 ulp of the C library's,
    and the closed loop amplifies any rounding difference)."""
    from psta.sweep import worker

    spec, vals = _small_sweep(["psta"])
    rows = {}
    for backend in ("native", "xla"):
        notes: set = set()
        rows[backend] = worker.run_samples(spec.plan["scenario"], spec.plan["controllers"],
                                           [0, 1, 2, 3], vals, 4, 5.0, backend=backend,
                                           notes=notes)
        assert not notes
        assert [r["path"] for r in rows[backend]] == [backend] * 4
    for nat, xla in zip(rows["native"], rows["xla"], strict=True):
        assert nat["status"] == xla["status"] and nat["error"] == xla["error"] == ""
        for key in worker.METRICS:
            assert nat[key] == pytest.approx(xla[key], rel=1e-8, abs=1e-12), key
    assert np.ptp([r["pos_rmse_m"] for r in rows["native"]]) > 1e-3  # the samples differ
    assert cli.BACKEND_CHOICES == batch.BACKENDS  # the CLI's choices, without importing JAX


def test_controllers_in_threads_of_their_own_give_the_rows_of_one_thread():
    """GIVEN the small sweep with two controllers on the native batch loop
    WHEN a worker call runs it on two threads (each controller's batches in a thread of its
    own: one library builds while the other is translated) and on one
    THEN every row is the same but for its wall time, the metrics bit for bit."""
    from psta.sweep import worker

    spec, vals = _small_sweep(["psta", "geometric"])
    rows = {t: worker.run_samples(spec.plan["scenario"], spec.plan["controllers"], [0, 1, 2, 3],
                                  vals, 4, 5.0, backend="native", threads=t) for t in (2, 1)}
    assert [(r["sample"], r["controller"], r["path"]) for r in rows[2]] == [
        (i, c, "native") for i in range(4) for c in ("psta", "geometric")]
    for two, one in zip(rows[2], rows[1], strict=True):
        assert {k: v for k, v in two.items() if k != "wall_s"} == \
            {k: v for k, v in one.items() if k != "wall_s"}
    assert rows[2][0]["pos_rmse_m"] != rows[2][1]["pos_rmse_m"]  # two controllers flew


def test_manipulator_samples_share_one_native_loop_and_equal_their_own_rollouts():
    """GIVEN a sweep on the MuJoCo manipulator over a force step's size and time, the start
    and a gain of the controller, and two more samples with sensor noise and a delay
    WHEN one worker call runs the five samples (those without faults share one compiled
    NativeLoop in the worker, the gains an input; the noisy ones another, with their
    FaultyPlant's noise levels and seeds in the state)
    THEN each row equals the metrics of that sample flown on its own plant through rollout
    (gains as constants: one rounding apart, amplified by the loop), and two loops were
    built."""
    from psta.controllers.base import build_controller
    from psta.sweep import worker

    spec = parse_sweep_spec({
        "name": "mj", "scenario": "manipulator-ellipse", "controllers": ["psta"],
        "samples": 3, "overrides": ["duration_s=1.5", "metrics_window_s=[0.5, 1.5]",
                                    "metrics_periods_s.arm_still=[0.5, 1]",
                                    "metrics_periods_s.arm_moving=[1, 1.5]",
                                    "manipulator.start_s=0.5"],
        "disturbance": [{"kind": "step", "time_s": 0.5, "value": [1.0, -0.5, 0.8]}],
        "parameters": {
            "disturbance.0.amplitude_scale": {"dist": "uniform", "low": 0.0, "high": 1.5},
            "disturbance.0.time_s": {"dist": "uniform", "low": 0.3, "high": 1.0},
            "initial.position_offset_m.x": {"dist": "uniform", "low": -0.1, "high": 0.1},
            "controllers.psta.horizontal_reserve": {"dist": "uniform", "low": 0.5,
                                                    "high": 0.9}}})
    vals = [samples.draw_sample(spec.parameters, spec.seed, i) for i in range(3)]
    vals += [{**vals[0], "faults.position_noise_m": 0.004, "faults.latency_steps": 1},
             {**vals[0], "faults.attitude_noise_rad": 0.003, "faults.latency_steps": 1,
              "faults.noise_seed": 4}]
    worker._LOOPS.clear()
    got = worker.run_samples(spec.plan["scenario"], ["psta"], list(range(5)), vals, 3, 5.0)
    assert len(worker._LOOPS) == 2
    assert {r["status"] for r in got} == {"ok"}
    _, sc, ctx = worker.scenario_of(spec.plan["scenario"])
    for v, row in zip(vals, got, strict=True):
        gains = {**sc.gains("psta"),
                 "horizontal_reserve": v["controllers.psta.horizontal_reserve"]}
        ctrl = build_controller("psta", ctx, gains)
        m = worker.rollout_metrics(sc, ctrl, worker.make_variant(sc, v))
        for k in ("pos_rmse_m", "pos_max_m", "tv_moment_Nm_per_s", "tilt_max_deg"):
            assert m[k] == pytest.approx(row[k], rel=1e-9, abs=1e-12), k
    assert np.ptp([r["pos_rmse_m"] for r in got]) > 1e-4  # the samples really differ
    # the noise moves each noisy sample's flight off its clean twin's, each its own way
    assert len({got[0]["pos_rmse_m"], got[3]["pos_rmse_m"], got[4]["pos_rmse_m"]}) == 3


# --- real clusters -------------------------------------------------------------------------

def test_embedded_cluster_sweep_interrupted_and_resumed_without_recomputation(tmp_path, cache):
    spec = load_sweep_spec(write_spec(tmp_path))
    total = 4
    a, b = tmp_path / "a", tmp_path / "b"
    with dask_client(workers=2) as client:
        t0 = time.perf_counter()
        full = run_sweep(spec, a, client=client, progress=False, jax_cache=cache)
        first_wall = time.perf_counter() - t0
        assert full["chunks_computed"] == total and full["chunks_skipped"] == 0

        written = []

        def interrupt(chunk, path):
            written.append(path)
            if len(written) == 2:  # a real SIGHUP at a chunk boundary (a closed terminal)
                os.kill(os.getpid(), signal.SIGHUP)

        saved = signal.getsignal(signal.SIGHUP)
        cli._install_stop_handlers("sweep")
        try:
            with pytest.raises(cli.Stopped):
                run_sweep(spec, b, client=client, progress=False, jax_cache=cache,
                          on_chunk=interrupt)
        finally:
            signal.signal(signal.SIGHUP, saved)
        files = sorted((b / "chunks").glob("chunk-*.parquet"))
        assert files == sorted(written)
        before = {p: (p.stat().st_ino, p.stat().st_mtime_ns) for p in files}
        with pytest.raises(ValueError, match="--resume"):
            run_sweep(spec, b, client=client, progress=False, jax_cache=cache)
        resumed = run_sweep(spec, b, client=client, progress=False, jax_cache=cache,
                            resume=True)
        assert resumed["chunks_skipped"] == 2 and resumed["chunks_computed"] == total - 2
        again = run_sweep(spec, b, client=client, progress=False, jax_cache=cache, resume=True)
        assert again["chunks_computed"] == 0 and again["chunks_skipped"] == total
    for p, st_ in before.items():
        assert (p.stat().st_ino, p.stat().st_mtime_ns) == st_  # finished chunks untouched
    ra, rb = rows(a), rows(b)
    assert_complete(ra, spec)
    assert_same(comparable(ra), comparable(rb))  # same seed: same samples, same metrics
    assert len({r["path"] for r in ra}) == 1 and ra[0]["path"] in ("native", "xla")
    ok = [r for r in ra if r["status"] == "ok"]
    assert len(ok) == len(ra), [(r["sample"], r["controller"], r["status"]) for r in ra]
    assert all(r["pos_rmse_m"] < 2.0 and r["finite"] == 1.0 for r in ok)
    for name in ("summary.md", "summary.png", "summary.json", "sweep.json"):
        assert (a / name).stat().st_size > 0
    md = (a / "summary.md").read_text()
    assert "| psta | pos RMSE [mm] |" in md and "| smc | 12 | 12 | 0 | 0 | 0 |" in md
    # the driver process (no scheduler, workers or client) gives the same rows bit for bit
    here = run_sweep(spec, tmp_path / "c", progress=False, jax_cache=cache)
    assert list(here["workers"].values()) == [total]  # one process: this one
    assert here["workers"].keys() == {f"{socket.gethostname()}:{os.getpid()}"}
    assert_same(comparable(ra), comparable(rows(tmp_path / "c")))
    # a changed spec does not resume another's directory
    other = load_sweep_spec(write_spec(tmp_path, seed=8, name="other.toml"))
    with pytest.raises(ValueError, match="seed"):
        run_sweep(other, b, resume=True, workers=1, progress=False, jax_cache=cache)
    print(f"embedded sweep: {spec.samples} samples x 2 controllers in {first_wall:.1f} s "
          "(cluster warm-up included)")


def test_sweep_in_the_driver_process_is_stopped_and_resumed_without_recomputation(tmp_path,
                                                                                 cache):
    """GIVEN a sweep of 3 chunks run in the driver process (no cluster)
    WHEN a SIGINT arrives after its first chunk file, and the sweep is resumed
    THEN the stop keeps exactly the written chunk, the resumed run computes only the other
    two, and the rows are those of an uninterrupted run in the driver, bit for bit."""
    spec = load_sweep_spec(write_spec(tmp_path, samples=6, chunk=2, seed=5))
    full = run_sweep(spec, tmp_path / "a", progress=False, jax_cache=cache)
    assert full["chunks_computed"] == 3
    written = []

    def interrupt(chunk, path):
        written.append(path)
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C, at the first chunk boundary

    b = tmp_path / "b"
    saved = signal.getsignal(signal.SIGINT)
    cli._install_stop_handlers("sweep")
    try:
        with pytest.raises(cli.Stopped):
            run_sweep(spec, b, progress=False, jax_cache=cache, on_chunk=interrupt)
    finally:
        signal.signal(signal.SIGINT, saved)
    assert sorted((b / "chunks").glob("chunk-*.parquet")) == written and len(written) == 1
    kept = written[0].stat().st_ino, written[0].stat().st_mtime_ns
    resumed = run_sweep(spec, b, progress=False, jax_cache=cache, resume=True)
    assert resumed["chunks_skipped"] == 1 and resumed["chunks_computed"] == 2
    assert (written[0].stat().st_ino, written[0].stat().st_mtime_ns) == kept
    got = rows(b)
    assert_complete(got, spec)
    assert_same(comparable(rows(tmp_path / "a")), comparable(got))


def test_a_stop_signal_whose_exception_a_callback_swallowed_still_stops_the_command(capsys):
    """GIVEN the stop handlers of psta sweep
    WHEN a SIGTERM's exception is raised inside a weak reference's callback (Python ignores
    an exception there, as in the garbage collector's callback JAX runs)
    THEN nothing is reported, and the command still stops at its next boundary: exit 143."""
    import sys
    import weakref

    saved = {s: signal.getsignal(s) for s in cli.STOP_SIGNALS}
    hook = sys.unraisablehook
    try:
        cli._install_stop_handlers("sweep")
        assert cli._engine_run("sweep", lambda: {"ok": 1}, lambda: "kept") == ({"ok": 1}, None)

        class Held:
            pass

        held = Held()
        ref = weakref.ref(held, lambda _: cli._raise_stop(signal.SIGTERM, None))
        del held  # the callback runs now; its Stopped goes to sys.unraisablehook
        assert ref() is None
        assert cli._engine_run("sweep", lambda: {"ok": 1}, lambda: "kept") == (None, 143)
    finally:
        for sig, h in saved.items():
            signal.signal(sig, h)
        sys.unraisablehook = hook
        cli._raise_stop.pending = None
    err = capsys.readouterr().err
    assert err.strip() == "psta: sweep terminated (SIGTERM); kept", err


@pytest.fixture(scope="module")
def real_cluster(tmp_path_factory):
    with dask_processes(tmp_path_factory.mktemp("dask-logs"), workers=2) as procs:
        yield procs


def test_sweep_on_a_real_scheduler_and_a_worker_killed_mid_sweep(tmp_path, real_cluster, cache,
                                                                 monkeypatch):
    from distributed import Client

    monkeypatch.setenv("PSTA_JAX_CACHE", cache)
    spec_path = write_spec(tmp_path, samples=16, seed=3, chunk=2)
    spec = load_sweep_spec(spec_path)
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["sweep", str(spec_path), "--out", str(a), "--scheduler",
                 real_cluster.address, "--quiet"]) == 0
    ref = rows(a)
    assert_complete(ref, spec)
    assert all(chunk_path(a, c).is_file() for c in range(8))

    victim = real_cluster.start_worker("victim", nanny=False)
    real_cluster.wait_for_workers(3)
    result: dict = {}

    def sweep():
        try:
            result["report"] = run_sweep(spec, b, scheduler=real_cluster.address,
                                         progress=False, jax_cache=cache)
        except BaseException as exc:
            result["error"] = exc

    thread = threading.Thread(target=sweep)
    with Client(real_cluster.address, timeout="30s") as client:
        addr = next(w for w, info in client.scheduler_info(n_workers=-1)["workers"].items()
                    if info["name"] == "victim")
        thread.start()
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and not client.processing().get(addr):
            time.sleep(0.05)
        assert client.processing().get(addr), "the victim never ran a chunk"
        os.kill(victim.pid, signal.SIGKILL)  # mid-task: its chunk must be rerun elsewhere
        victim.wait(timeout=30)
        thread.join(timeout=300)
        assert not thread.is_alive()
        assert "error" not in result, result
        assert addr not in client.scheduler_info(n_workers=-1)["workers"]
    assert result["report"]["chunks_computed"] == 8
    # the victim's chunk was rerun elsewhere: it finished none
    assert not any(w.endswith(f":{victim.pid}") for w in result["report"]["workers"])
    got = rows(b)
    assert_complete(got, spec)
    assert_same(comparable(ref), comparable(got))


def test_the_summary_says_why_runs_failed():
    """GIVEN a sweep's rows: two ok, three failed with one error and one with another, for
    two controllers WHEN summarised THEN the counts hold and each error is listed once per
    controller with how many runs ended with it; a sweep without failures lists none."""
    import pyarrow as pa

    from psta.sweep.summary import SUMMARY_METRICS, markdown, statistics

    rows = [("psta", "ok", None), ("psta", "failed", "ValueError: a"),
            ("psta", "failed", "ValueError: a"), ("smc", "ok", None),
            ("smc", "failed", "ValueError: a"), ("smc", "failed", "OSError: b")]
    cols = {"controller": [r[0] for r in rows], "status": [r[1] for r in rows],
            "error": [r[2] or "" for r in rows]}
    cols.update({m: [0.1 if r[1] == "ok" else None for r in rows] for m, *_ in SUMMARY_METRICS})
    stats = statistics(pa.table(cols), ["psta", "smc"])
    assert stats["psta"]["failed"] == 2 and stats["psta"]["errors"] == {"ValueError: a": 2}
    assert stats["smc"]["errors"] == {"OSError: b": 1, "ValueError: a": 1}
    md = markdown(stats)
    assert ("Why runs failed:\n\n- psta, 2 failed: ValueError: a\n- smc, 1 failed: OSError: b\n"
            "- smc, 1 failed: ValueError: a\n") in md
    ok_only = pa.table({k: v[:1] for k, v in cols.items()})
    assert "Why runs failed" not in markdown(statistics(ok_only, ["psta"]))
    many = {"controller": ["psta"] * 8, "status": ["failed"] * 8,
            "error": [f"E{i}" for i in range(7)] + ["E0"], **{m: [None] * 8 for m, *_ in
                                                           SUMMARY_METRICS}}
    lines = [x for x in markdown(statistics(pa.table(many), ["psta"])).splitlines()
             if x.startswith("- psta")]
    assert lines[0] == "- psta, 2 failed: E0" and len(lines) == 6
    assert lines[-1].startswith("- psta, 2 failed with 2 other errors")


def test_the_loop_line_counts_failed_runs_apart():
    """GIVEN rows flown natively, by XLA and failed WHEN their paths are counted THEN the
    failed ones count as failed, not under the loop they were meant for."""
    import pyarrow as pa

    from psta.sweep.engine import path_counts
    from psta.sweep.summary import paths_line

    table = pa.table({"path": ["native", "native", "xla", "native"],
                      "status": ["ok", "failed", "diverged", "failed"]})
    paths = path_counts(table)
    assert paths == {"native": 1, "xla": 1, "failed": 2}
    assert paths_line({"backend": "auto", "paths": paths}) == (
        "Loop (backend auto): native 1, xla 1, failed 2 rollouts")
    assert path_counts(pa.table({"path": ["native"] * 3, "status": ["failed"] * 3})) == {
        "failed": 3}
