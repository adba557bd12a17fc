"""Events are checked against the run, and sizes against what a run can afford, at load time.

A disturbance or fault after ``duration_s``, a measurement delay that leaves the
controller nothing but the initial state, a ``[manipulator]`` table on the rigid plant, a
metrics window or period with fewer than two log samples, a ``minimum_snap`` path too long
for its dense solve, too many terms, and a run whose log cannot fit in memory (even with
``--force``) are all refused before any work, naming the field and the bound.
"""

from __future__ import annotations

import pytest

from psta.cli import main
from psta.scenarios import loader
from psta.scenarios.loader import LOG_BYTES_PER_STEP, LOG_COPIES, load_scenario
from psta.scenarios.schema import MAX_SNAP_SEGMENTS
from psta.schema import SchemaError

SIX_S = ["duration_s=6", "metrics_window_s=[0, 6]"]  # hummingbird-circle: 100 Hz


def refused(overrides, source="hummingbird-circle", **kw) -> SchemaError:
    with pytest.raises(SchemaError) as exc:
        load_scenario(source, overrides, **kw)
    return exc.value


@pytest.mark.parametrize("override,field", [
    ("disturbance=[{kind = 'step', value = 1.0, time_s = 600.0}]", "disturbance.0.time_s"),
    ("faults.payload.time_s=600", "faults.payload.time_s"),
    ("faults.rotor_loss.time_s=6", "faults.rotor_loss.time_s"),
])
def test_an_event_after_the_run_is_refused(override, field):
    """GIVEN a force step or a fault at or after duration_s = 6 s WHEN loaded THEN refused,
    naming the field and duration_s."""
    err = refused([*SIX_S, override])
    assert err.field == field and "< duration_s = 6 s" in str(err)


def test_an_event_inside_the_run_is_accepted():
    """GIVEN the same events just before the end WHEN loaded THEN accepted."""
    load_scenario("hummingbird-circle", [
        *SIX_S, "disturbance=[{kind = 'step', value = 1.0, time_s = 5.99}]",
        "faults.payload.time_s=5.99", "faults.rotor_loss.time_s=5.99"])


@pytest.mark.parametrize("steps,ok", [(600, False), (1000, False), (599, True)])
def test_a_latency_as_long_as_the_window_is_refused(steps, ok):
    """GIVEN latency_steps = 600 or 1000 at 100 Hz in a 6 s run (window ending at 6 s)
    THEN refused by name (the controller would see only the initial state); 599 steps, one
    measurement before the end, is accepted."""
    over = [*SIX_S, f"faults.latency_steps={steps}"]
    if ok:
        load_scenario("hummingbird-circle", over)
    else:
        err = refused(over)
        assert err.field == "faults.latency_steps" and "fewer than the 600 control steps" in \
            str(err)


def test_a_manipulator_table_on_the_rigid_plant_is_refused():
    """GIVEN [manipulator] values on a rigid-plant scenario THEN refused naming manipulator
    and the fix; an empty table (a rigid variant of a MuJoCo scenario) is accepted."""
    err = refused(["manipulator.joint=3"])
    assert err.field == "manipulator" and "plant = 'manipulator'" in str(err)
    load_scenario("hummingbird-circle", ["manipulator={}"])
    load_scenario("manipulator-ellipse", ['plant="rigid"', "manipulator={}",
                                          "plant_substeps=10"])


@pytest.mark.parametrize("over,field,ok", [
    (["duration_s=0.01", "metrics_window_s=[0, 0.01]"], "metrics_window_s", False),  # 1 step
    (["duration_s=0.02", "metrics_window_s=[0, 0.02]"], "metrics_window_s", True),  # 0, 0.01
    (["metrics_window_s=[0.005, 0.012]"], "metrics_window_s", False),  # holds t = 0.01 only
    (["metrics_periods_s.a=[1.001, 1.009]"], "metrics_periods_s.a", False),  # none
    (["metrics_periods_s.a=[1.0, 1.01]"], "metrics_periods_s.a", True),
])
def test_a_window_needs_two_log_samples(over, field, ok):
    """GIVEN windows holding 0, 1 or 2 of the log's samples (t_k = k / 100 Hz, k < n)
    WHEN loaded THEN fewer than two are refused by name, at load time."""
    if ok:
        load_scenario("hummingbird-circle", over)
    else:
        err = refused(over)
        assert err.field == field and "at least two log samples" in str(err)


def test_a_one_step_run_exits_2_before_any_work(tmp_path, capsys):
    """GIVEN `psta run` of a one-step run THEN exit 2, one line naming the field, no folder."""
    out = tmp_path / "out"
    code = main(["run", "hummingbird-circle", "--set", "duration_s=0.01", "--set",
                 "metrics_window_s=[0, 0.01]", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "metrics_window_s" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_minimum_snap_waypoints_are_bounded():
    """GIVEN a minimum_snap path of a few hundred close waypoints (the dense solve is cubic
    in their number) THEN refused at load naming durations_s and the bound; at the bound
    it builds."""
    def snap(n):
        pts = [[0.01 * i, 0.0, 1.0] for i in range(n + 1)]
        return [f"trajectory={{kind = 'minimum_snap', points_m = {pts}, "
                f"durations_s = {[0.05] * n}}}"]

    err = refused(snap(300))
    assert err.field == "trajectory.durations_s" and f"at most {MAX_SNAP_SEGMENTS}" in str(err)
    load_scenario("hummingbird-circle", snap(MAX_SNAP_SEGMENTS))


def test_too_many_terms_are_refused():
    """GIVEN 65 disturbance terms, or 101 metrics periods THEN refused with the bound."""
    terms = ", ".join(["{kind = 'constant'}"] * 65)
    err = refused([f"disturbance=[{terms}]"])
    assert err.field == "disturbance" and "at most 64" in str(err)
    periods = ", ".join(f"p{i} = [0, 1]" for i in range(101))
    err = refused([f"metrics_periods_s={{{periods}}}"])
    assert err.field == "metrics_periods_s" and "at most 100" in str(err)


def test_a_day_at_100_khz_is_refused_even_with_force(capsys, tmp_path):
    """GIVEN duration_s = 86400 at 100 kHz (8.64e9 steps, 4.8 TB of log)
    WHEN loaded with force, and run with --force
    THEN refused by name with the memory bound, exit 2, no JAX traceback."""
    over = ["duration_s=86400", "control_rate_hz=100000", "metrics_window_s=[0, 86400]"]
    err = refused(over, force=True)
    assert err.field == "duration_s" and "even with --force" in str(err)
    out = tmp_path / "out"
    argv = ["run", "hummingbird-circle", "--force", "--out", str(out)]
    assert main([*argv, *[a for o in over for a in ("--set", o)]]) == 2
    msg = capsys.readouterr().err
    assert msg.startswith("psta: error: ") and "B per step" in msg and "Traceback" not in msg
    assert not out.exists()


def test_the_memory_bound_is_steps_times_the_log(monkeypatch):
    """GIVEN a machine with memory for exactly 1000 steps of log
    THEN a 10 s run at 100 Hz (1000 steps) loads and 10.01 s does not."""
    monkeypatch.setattr(loader, "memory_bytes", lambda: 1000 * LOG_BYTES_PER_STEP * LOG_COPIES)
    load_scenario("hummingbird-circle", ["duration_s=10", "metrics_window_s=[0, 10]"])
    err = refused(["duration_s=10.01", "metrics_window_s=[0, 10]"], force=True)
    assert "at most 1000 control steps" in str(err)


def test_the_log_size_is_the_runners():
    """GIVEN a short run's log WHEN its bytes are counted THEN they are n x
    LOG_BYTES_PER_STEP (the bound's one number follows psta.sim.runner.RunLog)."""
    import numpy as np

    from psta.experiments.assembly import build_run, fly

    sc = load_scenario("hummingbird-circle", ["duration_s=0.05", "metrics_window_s=[0, 0.05]"])
    run = build_run(sc, "pid")
    log = fly(sc, run.guarded, plant=run.plant, initial=run.initial)
    n = len(log.t)
    assert sum(np.asarray(x).size * 8 for x in log) == n * LOG_BYTES_PER_STEP


def test_a_huge_scenario_file_is_refused_before_parsing(tmp_path):
    """GIVEN a scenario file above MAX_FILE_BYTES THEN refused naming the bound."""
    from psta.scenarios.sources import MAX_FILE_BYTES

    path = tmp_path / "big.toml"
    path.write_text("# " + "x" * MAX_FILE_BYTES + "\n")
    err = refused([], source=str(path))
    assert err.field == "<file>" and f"at most {MAX_FILE_BYTES // 2**20} MiB" in str(err)
