"""The firmware's own controllers (cf-*) and psta's out-of-tree app (cf-oot-*) fly the Crazyflie.

Closed loop on psta's plant, at the firmware's rates, through the firmware's C code (its
bindings) or the app's adapter built for the host. Bounds with margin, short flights.
"""

import numpy as np
import pytest

from crazyflie_support import firmware_bindings
from psta.analysis.runs import run_controllers
from psta.controllers.base import build_controller, controller_names
from psta.experiments.assembly import controller_context
from psta.scenarios.loader import load_scenario

FIRMWARE = ["cf-pid", "cf-mellinger", "cf-lee", "cf-brescianini"]
OOT = ["cf-oot-psta", "cf-oot-psta-obs"]


@pytest.fixture(autouse=True)
def _firmware():
    firmware_bindings()


def _fly(scenario: str, name: str, overrides: list[str]):
    sc = load_scenario(scenario, overrides)
    logs, metrics = run_controllers(sc, [name], show_progress=False)
    log = logs[name]
    assert len(log.t) == sc.n_steps, metrics[name]["status"]  # not stopped
    return log, np.linalg.norm(log.p - log.ref_p, axis=1)


@pytest.mark.parametrize("name", FIRMWARE + OOT)
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_holds_a_hover_from_a_5_cm_offset(name):
    # GIVEN 5.9 cm off the set point, with state-estimate noise
    log, err = _fly("crazyflie-hover", name, ["duration_s=2.0", "metrics_window_s=[1.5, 2]"])
    # THEN it stays near and ends within 15 cm (cf-brescianini: 8.6 cm steady offset, its
    # compile-time 29 g mass on the 31.8 g vehicle), upright
    assert err.max() < 0.2
    assert err[log.t >= 1.5].max() < 0.15
    assert np.all(log.R[:, 2, 2] > np.cos(np.radians(20.0)))


@pytest.mark.slow
@pytest.mark.parametrize("name", FIRMWARE + OOT)
def test_flies_the_figure_eight(name):
    # GIVEN the figure-eight's start-up and its first second at full speed
    log, err = _fly("crazyflie-figure8", name, ["duration_s=4.0", "metrics_window_s=[3, 4]"])
    moving = log.t >= 3.0
    # THEN it follows within 40 cm and moves with the reference (the firmware's PID, which
    # takes no acceleration feed-forward, lags the most)
    assert err.max() < 0.4
    sweep = lambda p: np.ptp(p[moving, :2], axis=0).sum()  # noqa: E731
    assert sweep(log.p) > 0.25 * sweep(log.ref_p)


def test_the_firmware_controllers_fly_only_the_crazyflie():
    assert set(FIRMWARE + OOT) <= set(controller_names("crazyflie"))
    assert not set(FIRMWARE + OOT) & set(controller_names("hummingbird"))
    ctx = controller_context(load_scenario("hummingbird-circle"))
    with pytest.raises(ValueError, match="flies only vehicle preset"):
        build_controller("cf-lee", ctx)


def test_a_rate_other_than_the_firmware_main_loop_is_refused():
    ctx = controller_context(load_scenario("crazyflie-hover", ["control_rate_hz=500"]))
    with pytest.raises(ValueError, match="RATE_MAIN_LOOP"):
        build_controller("cf-mellinger", ctx)
