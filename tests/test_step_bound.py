"""The lower bound of a sideways force step's peak (benchmarks/step_bound.py).

Oracles: the closed form when the tilt jumps to its limit, monotonicity in the latency and the
authority, no bound where the thrust cannot hold the step; and in closed loop no controller
beats it.
"""

import numpy as np
import pytest

import benchmark_scripts

G = 9.81


@pytest.fixture(scope="module")
def sb():
    return benchmark_scripts.load("step_bound")


def test_an_instant_tilt_gives_the_closed_form(sb):
    # alpha -> inf, no motor lag: the tilt is at theta_max right after t_d, so the drift
    # a t_d^2 / 2 is followed by the braking distance (a t_d)^2 / (2 (g tan theta - a))
    a, th, td = 0.4 * G, np.radians(45.0), 0.03
    exact = 0.5 * a * td**2 + (a * td) ** 2 / (2.0 * (G * np.tan(th) - a))
    assert sb.peak_bound(a, 1e9, th, td, 0.0, G) == pytest.approx(exact, rel=2e-3)


def test_the_bound_grows_with_the_latency_the_lag_and_less_authority(sb):
    a, th = 0.4 * G, np.radians(60.0)
    base = sb.peak_bound(a, 100.0, th, 0.02, 0.0125, G)
    assert sb.peak_bound(a, 100.0, th, 0.04, 0.0125, G) > base
    assert sb.peak_bound(a, 100.0, th, 0.02, 0.025, G) > base
    assert sb.peak_bound(a, 50.0, th, 0.02, 0.0125, G) > base
    assert sb.peak_bound(a, 100.0, np.radians(30.0), 0.02, 0.0125, G) > base


def test_a_step_the_tilt_limit_cannot_balance_has_no_bound(sb):
    assert sb.peak_bound(0.4 * G, 100.0, np.arctan(0.39), 0.02, 0.0, G) == float("inf")


def test_the_paper_vehicle_cannot_hold_a_40_percent_sideways_step(sb):
    table = sb.bound_table((100,), (20,), (0.4,), {"paper vehicle": sb.VEHICLES["paper vehicle"]})
    assert "no bound" in table


@pytest.mark.slow  # one closed loop at 1 kHz
def test_psta_obs_with_latency_compensation_does_not_beat_the_bound(sb):
    from psta.scenarios.loader import load_scenario

    r = sb.decompose("psta-obs", 1000, 20, {"latency_compensation": True}, 1.5)
    model = load_scenario("limits-force").model
    alpha, th = sb.limits(model, 60.0)["vehicle"]
    bound = sb.peak_bound(0.4 * G, alpha, th, 0.02 + 1e-3, float(model.tau_up), G)
    assert 0.02 < bound < np.abs(r["e"]).max()
