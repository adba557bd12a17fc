"""Compiled, batched rollouts (psta.sim.batch) against the one-by-one runner.

Oracles: the runner (``rollout``) and ``tracking_metrics`` on the same runs.
An unbatched program is bit-for-bit the runner's; metrics and threads never
change a bit, decimation (a nested scan, in which XLA may fold a constant
expression the flat program computes) at most one rounding.  A batched
program is another XLA program, in
which run-time parameters replace the runner's constants (XLA rewrites
``x / constant`` as ``x * (1 / constant)``) and constant folding differs, so
it is one rounding apart, and the closed loop amplifies that by about 1e5
(1 ulp of the initial altitude moves the commanded moment by ~1e-10 N m
over 20 s): those equalities are to 1e-12 over a 1 s horizon.

These are the oracles of XLA's batch program, so every batch here runs
``backend="xla"``; the native loop (the default where a compiler builds it) is
checked against it in ``tests/test_native_step.py`` and ``tests/test_sweep.py``.
"""

import functools

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.analysis.metrics import tracking_metrics
from psta.controllers.base import build_controller
from psta.experiments import batches
from psta.experiments.assembly import controller_context, fly
from psta.experiments.batches import seeded_disturbances
from psta.experiments.plants import make_plant
from psta.geometry import so3
from psta.scenarios import disturbances
from psta.scenarios.loader import load_scenario
from psta.sim import batch
from psta.vehicles.plant import RigidBodyPlant

pytestmark = pytest.mark.slow  # outside `make test-fast`

fly_batch = functools.partial(batches.fly_batch, backend="xla")

SHORT = ["duration_s=1", "metrics_window_s=[0.2, 1]"]
GAINS = [None, {"position": {"K": 16.0, "B": 8.0}}, {"attitude": {"K": 600.0, "B": 50.0}}]


def _setup(overrides=SHORT, name="paper-circle", controller="psta", gains=None):
    sc = load_scenario(name, overrides)
    ctx = controller_context(sc)
    return sc, ctx, build_controller(controller, ctx, gains)


def _plant(sc, vehicle, dist=None):
    d = sc.disturbance if dist is None else dist
    return RigidBodyPlant(vehicle, sc.dt, sc.substeps, lambda t: disturbances.evaluate(d, t))


def _row(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def _max_diff(log_a, log_b):
    return {f: float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
            for f, a, b in zip(log_a._fields, log_a, log_b, strict=True)}


@pytest.mark.parametrize("controller", ["psta", "geometric"])
def test_unbatched_program_is_bitwise_the_runner(controller):
    sc, _, ctrl = _setup(controller=controller)
    res = fly_batch(sc, ctrl, log_every=1)
    log = fly(sc, ctrl)
    assert res.batch_size is None
    for f, a, b in zip(log._fields, res.log, log, strict=True):
        assert np.array_equal(a, b), f


def test_gain_sets_times_vehicles_equal_one_by_one():
    """3 gain sets x 2 vehicles (mass +15 %, inertia -20 %) batched, vs 6 runner calls."""
    sc, ctx, ctrl = _setup()
    ctrls = [build_controller("psta", ctx, g) for g in GAINS]
    vehicles = batch.vehicle_variants(sc.vehicle, mass_scale=[1.0, 1.15],
                                      inertia_scale=[1.0, 0.8])
    pairs = [(c, _row(vehicles, j)) for c in ctrls for j in range(2)]
    res = fly_batch(sc, ctrl, controller_params=batch.stack(c.params for c, _ in pairs),
                              vehicle=batch.stack(v for _, v in pairs), log_every=1)
    assert res.batch_size == 6
    for i, (c, v) in enumerate(pairs):
        log = fly(sc, c, plant=_plant(sc, v))
        diff = _max_diff(_row(res.log, i), log)
        assert max(diff.values()) <= 1e-12, (i, diff)
    # the runs really differ from each other (the batch is not one run repeated)
    spread = np.ptp(res.log.cmd_moment[:, -1], axis=0)
    assert np.all(spread > 1e-6), spread


def test_initial_states_and_gust_seeds_equal_one_by_one():
    """Batched initial states and redrawn gusts (padded to one length) vs the runner.

    The gusts (8 N) excite the attitude loop more than the paper's disturbance:
    the rounding difference reaches 1e-12 N m after about 0.9 s, so 0.5 s here.
    """
    half = ["duration_s=0.5", "metrics_window_s=[0.2, 0.5]"]
    gusts = ['disturbance=[{kind="gusts", amplitude_N=8.0, mean_interval_s=0.1, '
             'duration_s=[0.05, 0.2], seed=0}]']
    sc, _, ctrl = _setup(half + gusts)
    seeds = [3, 11, 12]
    offsets = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [-1.0, 0.4, -2.0]])
    x0 = batch.broadcast(sc.initial, 3)._replace(p=sc.initial.p + jnp.asarray(offsets))
    res = fly_batch(sc, ctrl, disturbance=seeded_disturbances(sc, seeds),
                              initial=x0, log_every=1)
    counts = set()
    for i, seed in enumerate(seeds):
        sc_i = load_scenario("paper-circle", [*half, *gusts, f"disturbance.0.seed={seed}"])
        counts.add(sc_i.disturbance.gust_t0.shape[0])
        diff = _max_diff(_row(res.log, i), fly(sc_i, ctrl, initial=_row(x0, i)))
        assert max(diff.values()) <= 1e-12, (seed, diff)
    assert len(counts) > 1  # the padding of the gust arrays was exercised


FAULTS = ["faults.position_noise_m=0.01", "faults.velocity_noise_m_s=0.02",
          "faults.attitude_noise_rad=0.005", "faults.rate_noise_rad_s=0.01",
          "faults.accel_noise_m_s2=0.1", "faults.accel_bias_m_s2=[0.05, -0.02, 0.1]",
          "faults.latency_steps=2"]


def test_sensor_faults_alone_are_the_runner_bitwise_and_batched_one_by_one():
    """GIVEN noise on every sensor, an accelerometer bias and a 2-step delay (the
    FaultyPlant of a scenario's [faults]) WHEN the batch flies the scenario alone, and
    three samples of it (other noise levels and seeds: their FaultyPlant starts) batched
    THEN alone it is the runner's log bit for bit, and each batched sample its own
    runner's log to rounding (1e-12)."""
    sc, _, ctrl = _setup(SHORT + FAULTS)
    res = fly_batch(sc, ctrl, log_every=1)
    log = fly(sc, ctrl)
    for f, a, b in zip(log._fields, res.log, log, strict=True):
        assert np.array_equal(a, b), f
    scs = [load_scenario("paper-circle", [*SHORT, *FAULTS, f"seed={seed}",
                                          f"faults.position_noise_m={noise}"])
           for seed, noise in ((1, 0.0), (2, 0.01), (3, 0.03))]
    res = fly_batch(sc, ctrl, initial=batch.stack(make_plant(s)[1] for s in scs), log_every=1)
    for i, s in enumerate(scs):
        diff = _max_diff(_row(res.log, i), fly(s, ctrl))
        assert max(diff.values()) <= 1e-12, (i, diff)
    spread = np.ptp(res.log.cmd_moment[:, -1], axis=0)  # the noise differs per sample
    assert np.all(spread > 1e-6), spread


def test_faults_the_batch_cannot_model_are_refused_by_name():
    sc, _, ctrl = _setup([*SHORT, "faults.payload.time_s=0.5",
                          "faults.payload.mass_fraction=0.1"])
    with pytest.raises(ValueError, match="payload step changes the plant: use rollout"):
        fly_batch(sc, ctrl)
    sc, _, ctrl = _setup(SHORT + FAULTS)
    with pytest.raises(ValueError, match="FaultyState"):
        fly_batch(sc, ctrl, initial=batch.broadcast(sc.initial, 2))
    with pytest.raises(ValueError, match="no rule for JAX's random numbers"):
        batches.fly_batch(sc, ctrl, backend="native",
                          initial=batch.stack([make_plant(sc)[1]] * 2))


def test_decimated_log_keeps_every_kth_sample_exactly():
    sc, ctx, ctrl = _setup()  # n = 100 steps: 7 does not divide it, 150 > n
    full = fly_batch(sc, ctrl, log_every=1)
    for k in (7, 100, 150):
        dec = fly_batch(sc, ctrl, log_every=k)
        assert len(dec.log.t) == len(range(0, sc.n_steps, k))
        for f, a, b in zip(full.log._fields, dec.log, full.log, strict=True):
            np.testing.assert_allclose(a, b[::k], rtol=0, atol=1e-12, err_msg=f"{k} {f}")
    # batched too, and the final state does not depend on the decimation
    c2 = build_controller("psta", ctx, GAINS[1])
    cp = batch.stack([ctrl.params, c2.params])
    fb = fly_batch(sc, ctrl, controller_params=cp, log_every=1)
    db = fly_batch(sc, ctrl, controller_params=cp, log_every=7)
    for f, a, b in zip(fb.log._fields, db.log, fb.log, strict=True):
        np.testing.assert_allclose(a, b[:, ::7], rtol=0, atol=1e-12, err_msg=f)
    for a, b in zip(jax.tree_util.tree_leaves(db.final), jax.tree_util.tree_leaves(fb.final),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def _assert_metrics_equal(streamed: dict, reference: dict):
    for key, ref in reference.items():
        np.testing.assert_allclose(streamed[key], ref, rtol=1e-12, atol=1e-15, err_msg=key)


def test_streaming_metrics_equal_tracking_metrics():
    sc, _, ctrl = _setup(["duration_s=3", "metrics_window_s=[0.5, 2.5]"])
    res = fly_batch(sc, ctrl, log_every=1)
    _assert_metrics_equal(batch.metrics_row(res), tracking_metrics(res.log, sc.vehicle,
                                                                   sc.window_s))
    # batched, with weaker true vehicles than the model (commanded thrust saturates the
    # true clamps) and another window
    vehicles = batch.vehicle_variants(sc.vehicle, mass_scale=[1.0, 1.3, 0.7])
    vehicles = vehicles._replace(thrust_max=jnp.asarray([40.0, 36.0, 20.0]))
    res = fly_batch(sc, ctrl, vehicle=vehicles, log_every=1, window=(0.0, 3.0))
    fractions = []
    for i in range(3):
        ref = tracking_metrics(_row(res.log, i), _row(vehicles, i), (0.0, 3.0))
        row = batch.metrics_row(res, i)
        _assert_metrics_equal(row, ref)
        fractions.append(ref["thrust_saturated_fraction"])
        assert row["finite"] == 1.0
        R = _row(res.log, i).R
        np.testing.assert_allclose(row["orthonormality_error_max"],
                                   np.max(np.asarray(so3.orthonormality_error(R))), atol=1e-15)
    assert max(fractions) > 0.0
    # without a log the metrics are the same
    bare = fly_batch(sc, ctrl, vehicle=vehicles, window=(0.0, 3.0))
    assert bare.log is None
    for key, val in res.metrics.items():
        assert np.array_equal(bare.metrics[key], val), key


def test_finite_flag_catches_a_non_finite_run():
    sc, _, ctrl = _setup()
    x0 = batch.broadcast(sc.initial, 2)
    x0 = x0._replace(w=x0.w.at[1, 0].set(jnp.nan))
    res = fly_batch(sc, ctrl, initial=x0)
    assert res.metrics["finite"].tolist() == [1.0, 0.0]


def test_bad_arguments_name_the_problem():
    sc, _, ctrl = _setup()
    with pytest.raises(ValueError, match="leading batch axis"):
        fly_batch(sc, ctrl, initial=sc.initial)
    with pytest.raises(ValueError, match="disagree"):
        fly_batch(sc, ctrl, initial=batch.broadcast(sc.initial, 2),
                            vehicle=batch.broadcast(sc.vehicle, 3))
    with pytest.raises(ValueError, match="log_every"):
        fly_batch(sc, ctrl, log_every=0)
    with pytest.raises(ValueError, match="fewer than two"):
        fly_batch(sc, ctrl, window=(0.999, 1.0))
    with pytest.raises(ValueError, match="no seeded"):
        seeded_disturbances(sc, [1, 2])


def test_threads_split_the_batch_without_changing_results():
    sc, _, ctrl = _setup()
    x0 = batch.broadcast(sc.initial, 5)._replace(
        p=sc.initial.p + jnp.linspace(0.0, 1.0, 5)[:, None])
    one = fly_batch(sc, ctrl, initial=x0, log_every=10)
    two = fly_batch(sc, ctrl, initial=x0, log_every=10, threads=2)
    for a, b in zip(one.log, two.log, strict=True):
        assert np.array_equal(a, b)
    for key, val in one.metrics.items():
        assert np.array_equal(two.metrics[key], val), key


def test_a_batch_of_4096_short_rollouts_runs():
    """Smoke: 4096 vehicles (mass x 0.8..1.2, offsets up to 1 m), 0.2 s at 1 kHz, metrics only."""
    sc, _, ctrl = _setup(["control_rate_hz=1000", "plant_substeps=1", "duration_s=0.2",
                          "metrics_window_s=[0, 0.2]"])
    B = 4096
    rng = np.random.default_rng(0)
    vehicles = batch.vehicle_variants(sc.vehicle, mass_scale=rng.uniform(0.8, 1.2, B))
    x0 = batch.broadcast(sc.initial, B)._replace(
        p=sc.initial.p + jnp.asarray(rng.uniform(-1.0, 1.0, (B, 3))))
    res = fly_batch(sc, ctrl, vehicle=vehicles, initial=x0)
    assert res.batch_size == B and res.log is None
    assert res.metrics["pos_rmse_m"].shape == (B,)
    assert np.all(res.metrics["finite"] == 1.0)
    assert np.all(res.metrics["orthonormality_error_max"] < 1e-12)
    assert np.ptp(res.metrics["pos_rmse_m"]) > 0.01


@pytest.mark.parametrize("backend", ["xla", "native"])
def test_bench_speed_smoke_writes_the_documented_keys(backend, tmp_path, capsys):
    """``psta bench speed --smoke --threads 2 --backend B --json F``: progress, a table,
    the JSON file, for XLA's programs and the native loop."""
    import json

    from psta.cli import main

    assert main(["bench", "speed", "--smoke", "--threads", "2", "--backend", backend,
                 "--json", str(tmp_path / "s.json")]) == 0
    out = json.loads((tmp_path / "s.json").read_text())
    printed = capsys.readouterr()
    assert "| batch of 4096, vehicle-steps/s |" in printed.out  # the table
    assert "psta bench speed: compiling" in printed.err  # progress while it runs
    assert list(out) == ["compile_s", "single_steps_per_s", "batch_vehicle_steps_per_s",
                         "peak_rss_mb"]
    assert list(out["batch_vehicle_steps_per_s"]) == ["1", "64", "1024", "4096"]
    values = [out["compile_s"], out["single_steps_per_s"], out["peak_rss_mb"],
              *out["batch_vehicle_steps_per_s"].values()]
    assert all(isinstance(v, float) and v > 0 for v in values), out


@pytest.mark.parametrize("threads", ["0", "-1", "two"])
def test_bench_speed_rejects_a_bad_thread_count(threads, capsys):
    from psta.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["bench", "speed", "--threads", threads])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--threads" in err and "allowed: an integer >= 1" in err
