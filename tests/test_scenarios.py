"""Scenario files: validation messages, overrides, trajectories, disturbances."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from psta.scenarios import disturbances, trajectories
from psta.scenarios.loader import load_scenario
from psta.scenarios.sources import apply_overrides, builtin_names, read_source
from psta.schema import SchemaError


def test_builtins_load():
    for name in builtin_names():
        sc = load_scenario(name)
        assert sc.n_steps > 0 and sc.window_s[1] <= sc.config["duration_s"]


@pytest.mark.parametrize("override,field", [
    ("trajectory.radius_m=-1", "trajectory.radius_m"),
    ("vehicle.preset='blimp'", "vehicle.preset"),
    ("control_rate_hz=nan", "control_rate_hz"),
    ("duration_s=20.005", "duration_s"),
    ("metrics_window_s=[5, 1]", "metrics_window_s"),
    ("disturbance.0.amplitude=[1, 2]", "disturbance.0.amplitude"),
    ("disturbance.0.kind='tornado'", "disturbance.0.kind"),
    ("trajectory.kind='spiral'", "trajectory.kind"),
    ("plant_substeps=0", "plant_substeps"),
    ("seed=-3", "seed"),
    ("unknown_key=1", "unknown_key"),
    ("vehicle.mass_kg='heavy'", "vehicle.mass_kg"),
    ("faults.latency_steps=-1", "faults.latency_steps"),
    ("faults.rotor_loss.effectiveness=1.5", "faults.rotor_loss.effectiveness"),
    ("abort_position_error_m=0", "abort_position_error_m"),
])
def test_bad_fields_are_named(override, field):
    with pytest.raises(SchemaError) as info:
        load_scenario("paper-circle", [override])
    assert info.value.field == field
    assert f"'{field}'" in str(info.value) and "allowed" in str(info.value)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_cli_exit_code_2_names_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "paper-circle"\n[trajectory]\nkind = "circle"\nradius_m = "one"\n'
                   "frequency_hz = 0.1\n")
    res = subprocess.run([sys.executable, "-m", "psta.cli", "run", str(bad), "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert "trajectory.radius_m" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()


def test_overrides_parse_toml_values():
    d = apply_overrides({"a": {"b": 1}, "c": [{"x": 1}]},
                        ["a.b=2.5", "a.d=[1, 2]", "c.0.x=true", "e='s'", "f=bare"])
    assert d == {"a": {"b": 2.5, "d": [1, 2]}, "c": [{"x": True}], "e": "s", "f": "bare"}
    with pytest.raises(SchemaError):
        apply_overrides({"c": []}, ["c.3.x=1"])
    with pytest.raises(SchemaError):
        apply_overrides({}, ["novalue"])


def test_extends_merges_tables():
    data, _ = read_source("paper-circle-platform")
    assert data["vehicle"]["preset"] == "platform"
    assert data["trajectory"]["kind"] == "circle" and len(data["disturbance"]) == 2


def test_waypoints_validation_and_rest_to_rest():
    over = ["trajectory={kind='waypoints', points_m=[[0,0,0],[1,0,1],[1,2,1]], "
            "durations_s=[2, 3]}"]
    sc = load_scenario("paper-circle", over)
    for t, p in ((0.0, [0, 0, 0]), (2.0, [1, 0, 1]), (5.0, [1, 2, 1]), (9.0, [1, 2, 1])):
        r = sc.trajectory(t)
        assert np.allclose(r.p, p) and np.allclose(r.v, 0.0, atol=1e-12)
    with pytest.raises(SchemaError, match="points_m"):
        load_scenario("paper-circle", ["trajectory={kind='waypoints', points_m=[[0,0]], "
                                       "durations_s=[1]}"])


TRAJS = {
    "circle": trajectories.circle([0, 0, 1], 1.0, 0.1),
    "ellipse": trajectories.harmonic([0, 1, 1.6], [-1.5, 0, 0], [0, -1.5, -0.6], 0.2),
    "lemniscate": trajectories.lemniscate([0, 0, 1], 2.0, 0.1),
    "waypoints": trajectories.waypoints([[0, 0, 0], [1, 0, 1], [1, 2, 1]], [2.0, 3.0]),
    "warped": trajectories.time_warp(
        trajectories.harmonic([0, 1, 1.6], [-1.5, 0, 0], [0, -1.5, -0.6], 0.2), 1.0, 2.0),
}


KNOTS = {"waypoints": (2.0, 5.0), "warped": (1.0, 3.0)}  # jerk is discontinuous there


@given(kind=st.sampled_from(sorted(TRAJS)), t=st.floats(0.05, 9.0))
def test_trajectory_derivatives_are_analytic(kind, t):
    assume(all(abs(t - k) > 1e-4 for k in KNOTS.get(kind, ())))
    tr, e = TRAJS[kind], 1e-6
    r, rp, rm = tr(t), tr(t + e), tr(t - e)
    assert np.allclose((rp.p - rm.p) / (2 * e), r.v, atol=1e-7)
    assert np.allclose((rp.v - rm.v) / (2 * e), r.a, atol=1e-6)
    assert np.allclose((rp.a - rm.a) / (2 * e), r.j, atol=1e-5)


def test_time_warp_starts_at_rest_then_matches():
    base = TRAJS["ellipse"]
    warped = TRAJS["warped"]
    assert np.allclose(warped(0.5).p, base(0.0).p) and np.allclose(warped(0.5).v, 0.0)
    assert np.allclose(warped(10.0).p, base(10.0 - 1.0 - 1.0).p)


def test_paper_disturbance_values():
    sc = load_scenario("paper-circle")
    for t in (0.0, 0.7, 3.1):
        f, m = disturbances.evaluate(sc.disturbance, t)
        w = 2 * np.pi * 0.25 * t
        assert np.allclose(f, [10 * np.sin(w), 10 * np.cos(w), 0.1 * np.cos(w)])
        assert np.allclose(m, [0.1 * np.sin(w), 0.1 * np.cos(w), 0.1 * np.cos(w)])


def test_gusts_are_seeded_and_bounded():
    terms = [{"kind": "gusts", "amplitude_N": 3.0, "mean_interval_s": 1.0,
              "duration_s": [0.5, 1.0], "seed": 7}]
    a, b = disturbances.build(terms, 20.0), disturbances.build(terms, 20.0)
    c = disturbances.build([{**terms[0], "seed": 8}], 20.0)
    assert np.array_equal(a.gust_t0, b.gust_t0) and not np.array_equal(a.gust_t0, c.gust_t0)
    ts = np.linspace(0, 20, 2001)
    f = np.array([np.asarray(disturbances.evaluate(a, t)[0]) for t in ts[::10]])
    assert np.abs(f).max() <= 3.0 * 3 + 1e-9 and np.abs(f).max() > 0.1


def test_mujoco_step_must_divide_the_control_period():
    with pytest.raises(SchemaError) as info:
        load_scenario("manipulator-ellipse", ["manipulator.timestep_s=0.0003"])
    assert info.value.field == "manipulator.timestep_s"


@settings(max_examples=30)  # each example runs JAX's eager hover_start twice
@given(rpy=st.lists(st.floats(-3.2, 3.2), min_size=3, max_size=3),
       p=st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3))
def test_the_loader_s_initial_state_is_jax_s_hover_start_to_rounding(rpy, p):
    """GIVEN a start position and attitude, WHEN the loader builds the first state in NumPy
    (``_hover_initial``), THEN it is JAX's ``hover_start(quad_state(...))`` to a few ulp (NumPy's
    sin/cos against XLA's; XLA flushes subnormals to zero), float64 JAX arrays,
    on a preset with rotors and on a wrench actuator."""
    import jax

    from psta._jax import x64
    from psta.scenarios import loader
    from psta.vehicles.presets import preset
    from psta.vehicles.quadrotor import hover_start, quad_state

    v, w = np.array([0.5, -1.0, 0.25]), np.array([0.1, 0.0, -0.3])
    with x64():
        for vehicle in (preset("hummingbird"), preset("paper")):
            one = loader._hover_initial(vehicle, np.asarray(p, float), v, np.asarray(rpy, float), w)
            eager = hover_start(vehicle, quad_state(p=p, v=v, rpy=rpy, w=w))
            for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(eager),
                            strict=True):
                assert isinstance(a, jax.Array) and a.dtype == np.float64
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-15,
                                           atol=1e-300)
