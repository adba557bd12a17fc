"""The whole run's tilt maximum and its time sit beside the window's in the metrics.

A run that starts upside down is ``flipped`` (the status covers the whole run) while the
window's ``tilt_max_deg`` may be small; ``run_tilt_max_deg`` / ``run_tilt_max_t_s`` say
what the status is about.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from psta.analysis.metrics import run_tilt_metrics, tracking_metrics
from psta.sim.runner import RunLog
from psta.vehicles.presets import preset


def _log(tilts_deg, dt=0.1) -> RunLog:
    """A hovering log whose attitude is a roll by each given angle (tilt = |roll|)."""
    n = len(tilts_deg)
    a = np.radians(np.asarray(tilts_deg, float))
    R = np.zeros((n, 3, 3))
    R[:, 0, 0] = 1.0
    R[:, 1, 1], R[:, 1, 2] = np.cos(a), -np.sin(a)
    R[:, 2, 1], R[:, 2, 2] = np.sin(a), np.cos(a)
    z3, z1 = np.zeros((n, 3)), np.zeros(n)
    return RunLog(t=np.arange(n) * dt, p=z3, v=z3, R=R, w=z3, ref_p=z3, ref_v=z3, ref_yaw=z1,
                  cmd_thrust=np.full(n, 10.0), cmd_moment=z3, thrust=np.full(n, 10.0),
                  moment=z3, flags=np.zeros(n, int))


def test_the_run_maximum_is_reported_beside_the_windows():
    """GIVEN a log tilted 172 deg at t = 0, then 60, 10, 5, 3 deg every 0.1 s
    WHEN the metrics of the window [0.2, 0.4] s and of the run are taken
    THEN the window's maximum is 10 deg and the run's 172 deg at t = 0 s."""
    log = _log([172.0, 60.0, 10.0, 5.0, 3.0])
    window = tracking_metrics(log, preset("paper"), (0.2, 0.4))
    run = run_tilt_metrics(log)
    assert window["tilt_max_deg"] == pytest.approx(10.0, abs=1e-9)
    assert run["run_tilt_max_deg"] == pytest.approx(172.0, abs=1e-9)
    assert run["run_tilt_max_t_s"] == 0.0


def test_a_late_maximum_has_its_time_and_a_non_finite_log_gives_nan():
    """GIVEN the largest tilt at the 4th sample (and a NaN sample before it) THEN its time
    is 0.3 s; GIVEN no finite sample THEN both are NaN (no made-up number)."""
    run = run_tilt_metrics(_log([1.0, float("nan"), 2.0, 45.0, 3.0]))
    assert run["run_tilt_max_deg"] == pytest.approx(45.0) and run["run_tilt_max_t_s"] == \
        pytest.approx(0.3)
    nan = run_tilt_metrics(_log([float("nan")] * 3))
    assert math.isnan(nan["run_tilt_max_deg"]) and math.isnan(nan["run_tilt_max_t_s"])


@pytest.mark.slow
def test_an_upside_down_start_records_what_the_status_is_about(tmp_path, capsys):
    """GIVEN the hummingbird starting upside down (roll 3 rad = 172 deg)
    WHEN ``psta run`` flies it THEN the status is flipped, run_tilt_max_deg is that 172 deg at
    t = 0, the window [1, 2] s keeps its own tilt_max_deg, and the summary line shows the
    whole run's tilt (the one the status is about)."""
    import json

    from psta.cli import main

    assert main(["run", "hummingbird-circle", "--controller", "psta", "--set", "duration_s=2",
                 "--set", "metrics_window_s=[1, 2]", "--set", "initial.rpy_rad=[3.0, 0, 0]",
                 "--out", str(tmp_path / "out")]) == 0
    psta = json.loads((tmp_path / "out" / "metrics.json").read_text())["controllers"]["psta"]
    assert psta["status"] == "flipped"
    assert psta["run_tilt_max_deg"] == pytest.approx(np.degrees(3.0), abs=1e-6)
    assert psta["run_tilt_max_t_s"] == 0.0
    line = next(x for x in capsys.readouterr().out.splitlines() if " psta " in x)
    assert "flipped" in line and "tilt_max 172 deg (whole run)" in line
