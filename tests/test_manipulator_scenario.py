"""The manipulator-ellipse scenario end to end: every controller, metrics, determinism."""

import json

import numpy as np
import pytest

from psta.analysis.report import write_outputs
from psta.analysis.runs import run_controllers
from psta.controllers.base import controller_names
from psta.scenarios.loader import load_scenario

pytestmark = pytest.mark.slow  # outside `make test-fast`

SHORT = ["duration_s=3", "metrics_window_s=[2, 3]", "metrics_periods_s={still=[2, 2.5], "
         "moving=[2.5, 3]}", "manipulator.start_s=2.5", "manipulator.fade_s=0.2"]


@pytest.mark.parametrize("name", controller_names("hummingbird"))
def test_every_registered_controller_runs_on_the_manipulator(name):
    sc = load_scenario("manipulator-ellipse", SHORT)
    logs, metrics = run_controllers(sc, [name], show_progress=False)
    log = logs[name]
    assert np.all(np.isfinite(log.p)) and len(log.t) == sc.n_steps
    assert metrics[name]["pos_max_m"] < 0.5  # flying, not crashed, during the ramp


def test_outputs_and_period_metrics(tmp_path):
    sc = load_scenario("manipulator-ellipse", SHORT)
    logs, metrics = run_controllers(sc, ["psta"], show_progress=False)
    write_outputs(sc, logs, metrics, tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())
    c = m["controllers"]["psta"]
    assert set(c["periods"]) == {"still", "moving"}
    for key in ("pos_rmse_m", "pos_max_m", "rpe_trans_rmse_m", "rpe_delta_s"):
        assert key in c and key in c["periods"]["moving"]
    for f in ("fig8_3d.png", "fig9_position.png", "fig10_attitude.png", "fig11_error.png",
              "reference.tum", "psta/trajectory.tum", "psta/trajectory.csv"):
        assert (tmp_path / f).stat().st_size > 0
    # the plain error bound also bounds evo's position RPE: |e(t+d) - e(t)| <= 2 max|e|
    assert c["rpe_trans_max_m"] <= 2 * c["pos_max_m"] + 1e-9


def test_same_seed_same_run():
    sc = load_scenario("manipulator-ellipse", SHORT)
    a, _ = run_controllers(sc, ["psta"], show_progress=False)
    b, _ = run_controllers(sc, ["psta"], show_progress=False)
    for x, y in zip(a["psta"], b["psta"], strict=True):
        assert np.array_equal(x, y)
