"""Closed-loop bounds of the PSTA cascade on the paper's numerical experiment."""

import numpy as np
import pytest

from linear_loop import disturbance_error
from psta.analysis.metrics import tracking_metrics
from psta.controllers.base import build_controller
from psta.experiments.assembly import controller_context, fly
from psta.scenarios.loader import load_scenario

ON_CIRCLE = ["initial.position_m=[1, 0, 0]", "initial.velocity_m_s=[0, 0.6283185307179586, 0]"]


def run(name, overrides, controller="psta", gains=None):
    sc = load_scenario(name, overrides)
    ctx = controller_context(sc)
    ctrl = build_controller(controller, ctx, gains)
    log = fly(sc, ctrl)
    return sc, log, tracking_metrics(log, sc.vehicle, sc.window_s), ctrl



@pytest.mark.parametrize("scenario", ["paper-circle", "paper-circle-platform"])
def test_undisturbed_circle_within_1cm_after_convergence(scenario):
    """From the paper's 10 m offset, without disturbance, |p - p_d| < 1 cm over [12, 20] s.

    What remains is the drag's error: the drag ``D v / m`` (0.85 N s/m x 0.63 m/s / 3.81 kg)
    rotates with the velocity at the circle's ``w = 2 pi 0.1``, which leaves
    :func:`linear_loop.disturbance_error` (a few mm with the rule's gains).

    The descent of 10 m with the platform's 40 N thrust limit (0.69 m/s^2 of upward
    authority) is planned by the braking shaping to take about 11 s.
    """
    sc, _, m, ctrl = run(scenario, ["disturbance=[]", "metrics_window_s=[12, 20]"])
    w = 2 * np.pi * 0.1
    speed = 1.0 * w  # radius 1 m
    drag = disturbance_error(ctrl, w, float(sc.vehicle.drag[0]) * speed / float(sc.vehicle.mass))
    assert drag < 0.005  # the oracle leaves room for the attitude loop's share
    assert m["pos_max_m"] < 0.01, (m["pos_max_m"], drag)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_disturbed_circle_within_the_linear_bound():
    """Paper f_ext, M_ext; the error from the loop's linearisation, both ways.

    The rotating 10 N lateral force (``d = 10/3.81 m/s^2`` at ``w = 2 pi 0.25``) leaves an
    error of constant norm :func:`linear_loop.disturbance_error` (about 0.1 m with the design
    rule's gains for this vehicle at 100 Hz; measured within 1 %); the bounds allow 15 % either
    way for the attitude loop, the drag and the thrust limit.
    """
    for scenario in ("paper-circle", "paper-circle-platform"):
        sc, _, m, ctrl = run(scenario, [])
        predicted = disturbance_error(ctrl, 2 * np.pi * 0.25, 10.0 / float(sc.vehicle.mass))
        assert 0.85 * predicted < m["pos_rmse_m"] < 1.15 * predicted, (scenario, m, predicted)
        assert m["pos_max_m"] < 1.2 * predicted


def test_1khz_variant_tracks_as_well():
    """At 1 kHz the rule designs other gains (the zero-order hold costs less phase); the
    linear bound holds for them as for the 100 Hz ones."""
    sc, _, m, ctrl = run("paper-circle", ["control_rate_hz=1000", "plant_substeps=1"])
    predicted = disturbance_error(ctrl, 2 * np.pi * 0.25, 10.0 / float(sc.vehicle.mass))
    assert 0.85 * predicted < m["pos_rmse_m"] < 1.15 * predicted, (m["pos_rmse_m"], predicted)


def test_on_circle_start_undisturbed_tracks_within_1cm_everywhere():
    _, _, m, _ = run("paper-circle", ["disturbance=[]", "metrics_window_s=[2, 20]", *ON_CIRCLE])
    assert m["pos_max_m"] < 0.01


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_two_runs_are_identical():
    _, a, _, _ = run("paper-circle", ["duration_s=3", "metrics_window_s=[0, 3]"])
    _, b, _, _ = run("paper-circle", ["duration_s=3", "metrics_window_s=[0, 3]"])
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


def test_commands_respect_the_vehicle_limits():
    sc, log, _, _ = run("paper-circle", [])
    assert np.all(log.cmd_thrust <= float(sc.vehicle.thrust_max) + 1e-9)
    assert np.all(log.cmd_thrust >= 0.0)
    assert np.all(np.abs(log.cmd_moment) <= np.asarray(sc.vehicle.moment_max) + 1e-9)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_psmc_cascade_shares_the_cascade():
    """PSMC and PSTA run through one cascade implementation (no copy)."""
    from psta.controllers import cascade

    sc = load_scenario("paper-circle")
    ctx = controller_context(sc)
    for name in ("psta", "psmc"):
        ctrl = build_controller(name, ctx)
        assert ctrl.step.func is cascade.cascade_step
    _, _, m, _ = run("paper-circle", ["disturbance=[]", "metrics_window_s=[12, 20]"],
                     controller="psmc")
    assert m["pos_max_m"] < 0.01
