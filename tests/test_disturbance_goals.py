"""Closed-loop goals of disturbance rejection (issue 22, item 3), with margin.

The ``disturbance-*`` scenarios at the defaults (20 ms latency budget); each metrics
window contains its event, so ``pos_max_m`` is the transient's peak.  Measured
(benchmarks/disturbance.py): psta-indi 18 mm after a 40 % step down, 11 mm after
+20 % payload, 18 mm after a rotor drops to 70 %; psta-obs 25 and 42 mm.  The
sideways steps are not here: no controller meets 5 cm there yet
(docs/results/disturbance.md).
"""

import pytest

from psta.analysis.metrics import tracking_metrics
from psta.controllers.base import build_controller
from psta.experiments.assembly import controller_context, fly
from psta.scenarios.loader import load_scenario

pytestmark = pytest.mark.slow  # closed loops of 500 steps each, compiled per controller


def _peak(scenario: str, name: str, overrides: list) -> float:
    sc = load_scenario(scenario, overrides)
    log = fly(sc, build_controller(name, controller_context(sc)))
    return tracking_metrics(log, sc.vehicle, sc.window_s)["pos_max_m"]


def test_psta_indi_holds_a_40_percent_step_down_within_5_cm():
    assert _peak("disturbance-step-down", "psta-indi",
                 ["duration_s=5", "metrics_window_s=[3, 5]"]) < 0.05


@pytest.mark.parametrize("name", ["psta-obs", "psta-indi"])
def test_a_20_percent_payload_stays_within_10_cm(name):
    assert _peak("disturbance-payload", name,
                 ["control_rate_hz=100", "plant_substeps=10", "duration_s=5",
                  "metrics_window_s=[3, 5]"]) < 0.10


@pytest.mark.parametrize("name", ["psta-obs", "psta-indi"])
def test_a_rotor_at_70_percent_stays_within_10_cm(name):
    assert _peak("disturbance-rotor", name,
                 ["control_rate_hz=100", "plant_substeps=10", "duration_s=7",
                  "metrics_window_s=[5, 7]"]) < 0.10
