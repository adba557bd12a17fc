"""The float32 controller (``psta.sim.runner.rollout_float32``): single precision, within a
stated bound of float64 where the float32 study (``benchmarks/float32.py``) says it is safe.

The float32 runs happen in a fresh interpreter, as the function's docstring asks (JAX's
tracing caches do not tell a 32-bit trace of a function from a 64-bit one): one process
flies every case of the module (:func:`float32_logs`)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from psta.analysis.metrics import tracking_metrics
from psta.experiments.assembly import build_run, fly
from psta.scenarios.loader import load_scenario
from psta.sim.runner import RunLog, rollout_float32

SC = ["control_rate_hz=100", "duration_s=6", "metrics_window_s=[4, 6]"]
#: paper-circle at 1 kHz from a point of the circle: its defaults difference the command's
#: attitude (psta) and the reference plus the estimate's (psta-obs), filtered
KHZ = ["control_rate_hz=1000", "initial.position_m=[1, 0, 0]", "duration_s=10",
       "metrics_window_s=[6, 10]"]
MAN = ["duration_s=1", "metrics_window_s=[0.5, 1]", "metrics_periods_s.arm_still=[0.5, 0.7]",
       "metrics_periods_s.arm_moving=[0.7, 1]"]
NAMES = ("psta", "psta-obs", "geometric")
#: (scenario, sets, controller): at 100 Hz, at 1 kHz, on the MuJoCo plant
CASES = ([("hummingbird-circle", SC, name) for name in NAMES]
         + [("paper-circle", KHZ, name) for name in ("psta", "psta-obs")]
         + [("manipulator-ellipse", MAN, "psta")])
AT_100_HZ, AT_1_KHZ, MUJOCO = range(3), range(3, 5), 5
FLOAT32_RUNS = """
import json, sys, numpy as np
from psta._jax import configure_process
configure_process()
from psta.scenarios.loader import load_scenario
from psta.experiments.assembly import build_run
from psta.sim.runner import rollout_float32
out = {}
for i, (scen, sets, name) in enumerate(json.loads(sys.argv[2])):
    run = build_run(load_scenario(scen, sets), name)
    log = rollout_float32(run.flight, run.guarded, run.plant)
    out.update({f"{i}|{k}": v for k, v in log._asdict().items()})
np.savez(sys.argv[1], **out)
"""


@pytest.fixture(scope="module")
def float32_logs(tmp_path_factory):
    """The RunLogs of :data:`CASES` with the controller in float32, from a process of its own."""
    out = tmp_path_factory.mktemp("float32") / "f32.npz"
    subprocess.run([sys.executable, "-c", FLOAT32_RUNS, str(out), json.dumps(CASES)],
                   check=True, timeout=900, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    data = np.load(out)
    return [RunLog(**{k: data[f"{i}|{k}"] for k in RunLog._fields}) for i in range(len(CASES))]


def _float64(i):
    scen, sets, name = CASES[i]
    sc = load_scenario(scen, sets)
    run = build_run(sc, name)
    return sc, fly(sc, run.guarded, run.plant, run.initial)


@pytest.mark.slow  # among the longest: outside `make test-fast`
@pytest.mark.xdist_group("float32")
def test_float32_tracks_like_float64_at_100_hz(float32_logs):
    """GIVEN hummingbird-circle at 100 Hz
    WHEN PSTA, PSTA-obs and the geometric controller fly it in float64 and with the controller
    in float32
    THEN each float32 flight differs, being single precision, but by less than 0.5 mm, and
    tracks within 2 mm after 4 s."""
    for i in AT_100_HZ:
        _, a = _float64(i)
        b = float32_logs[i]
        assert b.p.shape == a.p.shape
        assert 0.0 < np.abs(a.p - b.p).max() < 5e-4, CASES[i]
        w = a.t >= 4.0
        assert np.linalg.norm(b.p - b.ref_p, axis=1)[w].max() < 2e-3, CASES[i]


@pytest.mark.slow
@pytest.mark.xdist_group("float32")
def test_float32_defaults_do_not_chatter_at_1_khz(float32_logs):
    """GIVEN paper-circle at 1 kHz, whose defaults difference an attitude for omega_d (the
    command's for PSTA, the reference plus the estimate's for PSTA-obs)
    WHEN PSTA and PSTA-obs fly it in float64 and with the controller in float32
    THEN the float32 moment's total variation stays within 1.5x float64's (issue 21's goal;
    without the omega_d filter it is over 100x) and the RMSE within 1 mm of float64's."""
    for i in AT_1_KHZ:
        sc, a = _float64(i)
        m = [tracking_metrics(x, sc.vehicle, sc.window_s) for x in (a, float32_logs[i])]
        tv = [x["tv_moment_Nm_per_s"] for x in m]
        assert tv[1] < 1.5 * tv[0], (CASES[i], tv)
        assert abs(m[1]["pos_rmse_m"] - m[0]["pos_rmse_m"]) < 1e-3, CASES[i]


@pytest.mark.slow
@pytest.mark.xdist_group("float32")
def test_float32_controller_flies_the_mujoco_plant(float32_logs):
    """GIVEN manipulator-ellipse (the MuJoCo plant, its compiled native loop)
    WHEN PSTA flies it for 1 s in float64 and with the controller in float32
    THEN the two flights differ, but by less than 0.5 mm."""
    _, a = _float64(MUJOCO)
    b = float32_logs[MUJOCO]
    assert b.p.shape == a.p.shape
    assert 0.0 < np.abs(a.p - b.p).max() < 5e-4


def test_float32_whole_loop_needs_the_compiled_loop():
    man = load_scenario("manipulator-ellipse", MAN)
    run = build_run(man, "psta")
    with pytest.raises(ValueError, match="rigid body"):
        rollout_float32(run.flight, run.guarded, run.plant, whole_loop=True)


def test_float32_needs_a_jax_controller():
    sc = load_scenario("hummingbird-circle", ["duration_s=1", "metrics_window_s=[0.5, 1]"])
    run = build_run(sc, "psta-c")
    with pytest.raises(ValueError, match="JAX controller"):
        rollout_float32(run.flight, run.guarded, run.plant)
