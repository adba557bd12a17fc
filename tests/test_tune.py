"""Gain tuning (psta.sweep.tune) on a real Dask scheduler and workers, resumed from its study.

Oracles: the study's COMPLETE-trial count reaches the target across an
interrupted and a resumed driver, trial numbers continue and earlier trials
keep their values; the trial in flight at the interruption is queued again
and evaluated; failed or diverged rollouts cost exactly the penalty; the
exported best gains load as a scenario fragment and as ``--set`` options.
"""

import os
import re
import signal
import socket

import optuna
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from optuna.trial import TrialState

from dask_procs import dask_processes, jax_cache
from psta import cli
from psta.cli import main
from psta.controllers.base import build_controller
from psta.experiments.assembly import controller_context
from psta.scenarios.loader import load_scenario
from psta.schema import merge
from psta.sweep.spec import load_tune_spec, parse_tune_spec
from psta.sweep.tune import run_tune
from psta.sweep.worker import evaluate_trial, rollout_cost
from spec_checks import accepted_or_schema_error, assert_names_field, scalars, values

pytestmark = pytest.mark.slow  # outside `make test-fast`

TUNE = """
name = "test-tune"
controller = "psta"
trials = 3
parallel = 2
samples = 2
seed = 1
startup_trials = 2

[gains]
scheme = "implicit"

[[scenarios]]
source = "paper-circle"
# two plant sub-steps, not the scenario's ten: the same tuning with a far shorter step to
# compile (natively and by XLA)
overrides = ["duration_s=2", "metrics_window_s=[1, 2]", "initial.position_m={start}",
             "plant_substeps=2"]

[scenarios.parameters]
"disturbance.0.amplitude_scale" = {{ dist = "uniform", low = 0.5, high = 1.5 }}

[search]
"position.K" = {{ low = 15.0, high = 40.0, log = true }}
"position.B" = {{ low = 6.0, high = 14.0 }}
"attitude.H" = {{ choices = [0.08, 0.1] }}
"""


def write_spec(tmp_path, start="[1, 0, 0.3]", name="tune.toml"):
    path = tmp_path / name
    path.write_text(TUNE.format(start=start))
    return path


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return jax_cache(tmp_path_factory)


@pytest.fixture(scope="module")
def real_cluster(tmp_path_factory):
    with dask_processes(tmp_path_factory.mktemp("dask-logs"), workers=2) as procs:
        yield procs


def _study(out):
    return optuna.load_study(study_name="test-tune", storage=f"sqlite:///{out / 'study.db'}")


def test_tuning_on_a_real_cluster_is_interrupted_and_resumed(tmp_path, real_cluster, cache,
                                                             monkeypatch):
    monkeypatch.setenv("PSTA_JAX_CACHE", cache)
    path = write_spec(tmp_path)
    spec = load_tune_spec(path)
    out = tmp_path / "out"
    assert main(["tune", str(path), "--out", str(out), "--scheduler", real_cluster.address,
                 "--trials", "2", "--quiet"]) == 0
    first = {t.number: t.value for t in _study(out).get_trials(states=(TrialState.COMPLETE,))}
    assert sorted(first) == [0, 1]

    def stop(trial):  # SIGTERM, as timeout, docker stop or a scheduler sends it
        os.kill(os.getpid(), signal.SIGTERM)  # the driver stops with a trial still in flight

    saved = signal.getsignal(signal.SIGTERM)
    cli._install_stop_handlers("tune")
    try:
        with pytest.raises(cli.Stopped):
            run_tune(spec, out, scheduler=real_cluster.address, trials=6, progress=False,
                     jax_cache=cache, on_trial=stop)
    finally:
        signal.signal(signal.SIGTERM, saved)
    study = _study(out)
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 3
    waiting = study.get_trials(states=(TrialState.WAITING,))
    assert len(waiting) == 1  # the other trial in flight, queued again

    report = run_tune(spec, out, scheduler=real_cluster.address, trials=5, progress=False,
                      jax_cache=cache)
    study = _study(out)
    done = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(done) == 5 and report["trials"]["complete"] == 5
    assert report["told_this_run"] == 2
    numbers = [t.number for t in study.trials]
    assert numbers == list(range(len(numbers)))  # the count continues across drivers
    assert {t.number: t.value for t in done if t.number in first} == first
    requeued = [t for t in done if "requeued_from" in t.user_attrs]
    assert len(requeued) == 1
    origin = study.trials[requeued[0].user_attrs["requeued_from"]]
    assert origin.state == TrialState.FAIL and origin.params == requeued[0].params
    assert all(t.value < 10.0 for t in done)  # none of these gains diverges here
    assert report["best"]["value"] == study.best_value
    _check_best_gains(out / "best_gains.toml", study.best_params)


def test_tuning_in_the_driver_process_batches_its_trials_and_resumes(tmp_path, cache):
    """GIVEN a tuning run in the driver process (no cluster), 2 trials per generation
    WHEN it is stopped by SIGTERM as its first trial is told, and run again
    THEN the other trial of that generation is queued again and evaluated by the second
    run, the study reaches its target, and each trial's objective is that of the trial
    evaluated alone (the batch of a generation is the trials' rollouts side by side:
    metrics to 1e-9 relative, as batched programs of other sizes are one rounding apart)."""
    spec = load_tune_spec(write_spec(tmp_path))
    out = tmp_path / "out"

    def stop(trial):
        os.kill(os.getpid(), signal.SIGTERM)

    saved = signal.getsignal(signal.SIGTERM)
    cli._install_stop_handlers("tune")
    try:
        with pytest.raises(cli.Stopped):
            run_tune(spec, out, trials=3, progress=False, jax_cache=cache, on_trial=stop)
    finally:
        signal.signal(signal.SIGTERM, saved)
    study = _study(out)
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 1
    assert len(study.get_trials(states=(TrialState.WAITING,))) == 1
    report = run_tune(spec, out, trials=3, progress=False, jax_cache=cache)
    assert report["trials"]["complete"] == 3 and report["told_this_run"] == 2
    assert report["paths"] and sum(report["paths"].values()) == 2 * spec.samples
    done = _study(out).get_trials(states=(TrialState.COMPLETE,))
    assert sum("requeued_from" in t.user_attrs for t in done) == 1
    assert {t.user_attrs["worker"] for t in done} == {f"{socket.gethostname()}:{os.getpid()}"}
    for t in done:
        alone = evaluate_trial(spec.plan, t.params, cache)
        assert t.value == pytest.approx(alone["value"], rel=1e-9)
    distinct = {tuple(sorted(t.params.items())) for t in done}
    assert len({t.value for t in done}) == len(distinct) >= 2  # other gains, other values
    _check_best_gains(out / "best_gains.toml", _study(out).best_params)


def _check_best_gains(path, params):
    text = path.read_text()
    tuned = {"scheme": "implicit",
             "position": {"K": params["position.K"], "B": params["position.B"]},
             "attitude": {"H": params["attitude.H"]}}
    # on top of the scenario file's own [controllers.psta] table
    expected = merge(load_scenario("paper-circle").gains("psta"), tuned)
    scenario = path.parent / "with-best.toml"
    scenario.write_text('extends = "paper-circle"\n' + text)
    sc = load_scenario(str(scenario))
    assert sc.gains("psta") == expected
    sets = re.findall(r"--set (\S+)", text)
    assert load_scenario("paper-circle", sets).gains("psta") == expected
    ctx = controller_context(sc)
    ctrl = build_controller("psta", ctx, sc.gains("psta"))
    assert ctrl.gains["position"]["K"] == [params["position.K"]] * 3


def test_failed_and_diverged_rollouts_cost_the_penalty(tmp_path, real_cluster, cache):
    from distributed import Client

    obj = {"position_rmse_weight": 1.0, "moment_tv_weight": 0.1, "penalty": 1000.0}
    ok = {"status": "ok", "pos_rmse_m": 0.2, "tv_moment_Nm_per_s": 3.0}
    assert rollout_cost(ok, obj) == pytest.approx(0.5)
    for status in ("diverged", "failed"):
        assert rollout_cost({**ok, "status": status}, obj) == 1000.0
    # starting 10 m above the circle, nobody is within 5 m during [1, 2] s: all diverged
    spec = load_tune_spec(write_spec(tmp_path, start="[0, 0, 10]"))
    with Client(real_cluster.address, timeout="30s") as client:
        res = client.submit(evaluate_trial, spec.plan,
                            {"position.K": 20.0, "position.B": 8.0, "attitude.H": 0.1},
                            cache, pure=False).result(timeout=300)
    assert res["value"] == 1000.0
    assert res["scenarios"][0]["diverged"] == 2 and res["scenarios"][0]["failed"] == 0


@pytest.mark.parametrize(("old", "new", "field"), [
    ('controller = "psta"', 'controller = "nope"', "controller"),
    ('"position.K" = { low = 15.0, high = 40.0, log = true }',
     '"position.K" = { low = -1.0, high = 40.0, log = true }', "search.position.K.log"),
    ('"position.B" = { low = 6.0, high = 14.0 }', '"position.B" = { low = -6.0, high = 14.0 }',
     "search.position.B"),
    ('"position.B" = { low = 6.0, high = 14.0 }', '"position.Q" = { low = 6.0, high = 14.0 }',
     "search.position.Q"),
    ('scheme = "implicit"', 'scheme = "nope"', "gains"),
    ("samples = 2", "samples = 0", "samples"),
    ('source = "paper-circle"', 'source = "nope.toml"', "scenarios.0.source"),
    ('"disturbance.0.amplitude_scale"', '"controllers.psta.position.K"',
     "scenarios.0.parameters.controllers.psta.position.K"),
])
def test_bad_tune_specs_name_the_field(tmp_path, capsys, old, new, field):
    text = write_spec(tmp_path).read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new))
    assert_names_field(load_tune_spec, "tune", path, field, tmp_path / "o", capsys)


KEYS = ["name", "controller", "trials", "parallel", "samples", "seed", "sampler",
        "startup_trials", "gains", "scenarios", "parameters", "search", "objective"]
RANGE = st.dictionaries(st.sampled_from(["low", "high", "log", "step", "int", "choices"]),
                        scalars | st.lists(scalars, max_size=3), max_size=4)


@settings(max_examples=120)
@given(data=st.dictionaries(st.sampled_from(KEYS), values, max_size=6),
       search=st.dictionaries(st.sampled_from(["position.K", "attitude.H", "scheme", "x.y"]),
                              RANGE, max_size=3))
def test_fuzz_any_tune_spec_is_a_spec_or_a_schema_error(data, search):
    good = {"name": "f", "controller": "psta", "scenarios": [{"source": "paper-circle"}],
            "search": search}
    for d in ({**good, **data}, data, good):
        accepted_or_schema_error(lambda d=d: parse_tune_spec(d))


def test_trials_left_running_by_a_dead_driver_are_queued_again(tmp_path):
    import socket
    import subprocess

    from psta.sweep.tune import _open_study, distributions, recover_stale

    spec = load_tune_spec(write_spec(tmp_path))
    storage = f"sqlite:///{tmp_path / 's.db'}"
    study = _open_study(spec, storage)
    dead = subprocess.Popen(["true"])
    dead.wait()
    host = socket.gethostname()
    lost = study.ask(distributions(spec))
    lost.set_user_attr("driver", f"{host}:{dead.pid}")
    live = study.ask(distributions(spec))
    live.set_user_attr("driver", f"{host}:{os.getpid()}")
    assert recover_stale(study) == 1
    trials = study.get_trials()
    assert trials[lost.number].state == TrialState.FAIL
    assert trials[live.number].state == TrialState.RUNNING  # its driver is alive
    (queued,) = study.get_trials(states=(TrialState.WAITING,))
    assert queued.system_attrs["fixed_params"] == lost.params
    assert queued.user_attrs["requeued_from"] == lost.number
    # a study is bound to its spec
    other = load_tune_spec(write_spec(tmp_path, start="[0, 0, 1]", name="other.toml"))
    with pytest.raises(ValueError, match="another spec"):
        _open_study(other, storage)
