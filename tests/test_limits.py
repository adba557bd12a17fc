"""Closed loops at the limits, PSTA at its defaults (benchmarks/limits.py has every controller).

Each class of the limits benchmark, asserted with margin against the 10 cm
tracking bound the class is defined with (measured values in the docstrings,
this machine): no sustained oscillation (moment saturation under 5 % of the
window, tilt below the derived 60 deg limit of the hummingbird) and tracking
inside the bound.
"""

import numpy as np
import pytest

from linear_loop import disturbance_error
from psta.analysis.metrics import tracking_metrics
from psta.experiments.assembly import build_run
from psta.scenarios.loader import load_scenario
from psta.sim.runner import rollout, run_status

pytestmark = pytest.mark.slow  # outside `make test-fast`


def fly(source, overrides=(), controller="psta"):
    sc = load_scenario(source, list(overrides))
    run = build_run(sc, controller)
    log = rollout(run.flight, run.guarded, run.plant)
    assert run_status(log)["status"] == "ok"
    return sc, log, tracking_metrics(log, sc.vehicle, sc.window_s)


def assert_steady(m, bound_m):
    assert m["pos_max_m"] < bound_m
    assert m["moment_saturated_fraction"] < 0.05
    assert m["tilt_max_deg"] < 60.0


def test_latency_20ms_keeps_tracking():
    """20 ms of measurement latency at 100 Hz (the default latency budget): measured max
    25 mm, which is the reference's own 20 ms of travel on the circle; bound 6 cm."""
    _, _, m = fly("limits-latency")
    assert_steady(m, 0.06)


@pytest.mark.parametrize("direction", [(-1, 1, 1), (0, 0, 1), (0, 0, -1), (1, 0, 0)])
def test_force_step_of_40_percent_weight_is_rejected(direction):
    """A 2.87 N (40 % of weight) step at 3 s in four directions, window from 6 s: measured
    window max 10 mm (the integral gain removes the steady error; the paper's L = 0 would
    leave d/K = 0.33 m); bound 5 cm.  The transient's peak is physics of the 3.5 rad/s
    position loop the 20 ms budget allows (d / omega_p^2 = 0.33 m), bounded at 0.45 m."""
    d = np.asarray(direction, float) / np.linalg.norm(direction) * 0.4 * 0.731 * 9.81
    force = ("disturbance=[{kind='step', target='force', time_s=3.0, value=["
             + ", ".join(f"{x:.5f}" for x in d) + "]}]")
    _, log, m = fly("limits-force", [force])
    assert_steady(m, 0.05)
    peak = np.linalg.norm(log.p - log.ref_p, axis=1).max()
    assert peak < 0.45


def test_one_g_circle():
    """1 m circle at 0.5 Hz (9.87 m/s^2, 45 deg): measured max 25 mm (geometric 27 mm);
    bound 6 cm."""
    _, _, m = fly("limits-agile")
    assert_steady(m, 0.06)
    assert m["tilt_max_deg"] > 44.0  # it really flies the 45 deg the circle needs


@pytest.mark.parametrize("source", ["paper-circle", "paper-circle-platform"])
def test_recovery_from_10m_without_horizontal_excursion(source):
    """From 10 m above the circle (thrust/weight 1.07, the paper's 10 N disturbance): the
    horizontal error never grows beyond its initial 1 m by more than 0.45 m (measured 0 and
    0.35 m; 2.7 and 3.8 m before the descent was limited), and once down the window's error is
    the linear loop's under the rotating 10 N (:mod:`linear_loop`, with the scenario's gains:
    its L = 0), within 15 %."""
    sc, log, m = fly(source)
    h = np.linalg.norm((log.p - log.ref_p)[:, :2], axis=1)
    assert h.max() - h[0] < 0.45
    predicted = disturbance_error(build_run(sc, "psta").controller, 2 * np.pi * 0.25,
                                  10.0 / float(sc.vehicle.mass))
    assert 0.85 * predicted < m["pos_rmse_m"] < 1.15 * predicted, (m["pos_rmse_m"], predicted)


def test_recovery_from_6m_does_not_overshoot():
    """The hummingbird 6 m from its hover point: it arrives without passing the target
    along the approach by more than 5 cm (measured 0) and settles (window max 2.4 mm)."""
    _, log, m = fly("limits-recovery")
    err = log.p - log.ref_p
    e0 = -err[0] / np.linalg.norm(err[0])
    assert max(0.0, float((err @ e0).max())) < 0.05
    assert m["pos_max_m"] < 0.02


def test_latency_20ms_in_mujoco():
    """The MuJoCo hummingbird (arm locked) with 20 ms of latency: measured max 26 mm over
    [5, 15] s; here [5, 8] s, bound 6 cm."""
    _, _, m = fly("limits-mujoco", ["faults.latency_steps=2", "duration_s=8",
                                    "metrics_window_s=[5, 8]"])
    assert_steady(m, 0.06)
