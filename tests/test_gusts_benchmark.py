"""The gust benchmark's largest summed force (benchmarks/gusts.py), against hand values."""

import pytest

import benchmark_scripts
from psta.scenarios.loader import load_scenario


@pytest.fixture(scope="module")
def gusts():
    return benchmark_scripts.load("gusts")


def test_largest_force_of_a_step_is_its_magnitude(gusts):
    """GIVEN a force step (3, 4, 0) N at 2 s and the window [1, 3] s WHEN the largest force
    is taken THEN it is |(3, 4, 0)| = 5 N (and 0 N with the window before the step)."""
    step = "disturbance=[{kind='step', target='force', time_s=2.0, value=[3.0, 4.0, 0.0]}]"
    sc = load_scenario("disturbance-gusts", [step, "metrics_window_s=[1, 3]"])
    assert gusts.largest_force(sc) == pytest.approx(5.0, rel=1e-12)
    sc = load_scenario("disturbance-gusts", [step, "metrics_window_s=[0.5, 1.5]"])
    assert gusts.largest_force(sc) == 0.0


def test_overlapping_steps_add(gusts):
    """GIVEN two force steps of 1 N along x, at 2 and 3 s, WHEN the largest force over
    [1, 4] s is taken THEN it is their sum, 2 N (forces of overlapping terms add)."""
    steps = ("disturbance=[{kind='step', target='force', time_s=2.0, value=[1.0, 0.0, 0.0]}, "
             "{kind='step', target='force', time_s=3.0, value=[1.0, 0.0, 0.0]}]")
    sc = load_scenario("disturbance-gusts", [steps, "metrics_window_s=[1, 4]"])
    assert gusts.largest_force(sc) == pytest.approx(2.0, rel=1e-12)


def test_gust_forces_stay_under_the_sum_of_their_bounds(gusts):
    """GIVEN the scenario's gusts (each at most 3 N) WHEN the largest force over the window is
    taken THEN it is positive and at most 3 N times the number of gusts drawn."""
    sc = load_scenario("disturbance-gusts")
    n = int(sc.disturbance.gust_t0.shape[0])
    assert 0.0 < gusts.largest_force(sc) <= 3.0 * n
