"""Wind (mean, sinusoids, Dryden turbulence), pulses and torque gusts (psta.scenarios).

Oracles: the rigid plant's linear drag makes a wind the force ``D w(t)``
exactly; the Dryden filters' stationary covariance (closed form) and the
statistics of long series (variance sigma^2, first-order autocorrelation
``exp(-lag V / L)``); the pulse's switching times; RotorS's rotor drag at
hover (``4 Omega c_d w`` on a level vehicle at rest).
"""

import math

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.core.types import Wrench
from psta.experiments.assembly import build_run, fly
from psta.experiments.batches import seeded_disturbances
from psta.experiments.plants import make_plant
from psta.scenarios import disturbances, turbulence
from psta.scenarios.loader import load_scenario
from psta.scenarios.schema import DISTURBANCE_KINDS
from psta.scenarios.sources import builtin_names
from psta.schema import Field, SchemaError, validate
from psta.sim import batch

SHORT = ["duration_s=2", "metrics_window_s=[1, 2]"]
DRAG = 0.4  # N s/m


def _term(kind: str, **fields) -> dict:
    """A validated ``[[disturbance]]`` table (defaults filled in)."""
    schema = {"kind": Field("str", choices=tuple(DISTURBANCE_KINDS)), **DISTURBANCE_KINDS[kind]}
    return validate(schema, {"kind": kind, **fields}, "test")


def _toml(table: dict) -> str:
    return "{" + ", ".join(f"{k}={v!r}".replace("'", '"') for k, v in table.items()) + "}"


def _rigid(*terms, drag=DRAG, extra=()):
    over = [*SHORT, f"vehicle.drag_Ns_per_m={drag}",
            "disturbance=[" + ", ".join(_toml(t) for t in terms) + "]", *extra]
    return load_scenario("hummingbird-circle", over)


@pytest.mark.slow
def test_constant_wind_is_the_constant_force_d_w_in_a_rollout():
    """GIVEN a rigid hummingbird with drag D = 0.4 N s/m
    WHEN it flies once in a constant wind w and once with the constant force D w
    THEN the two closed-loop logs agree to 1e-12 (the drag -D (v - w) is -D v + D w)."""
    w = [3.0, -1.5, 0.5]
    windy = _rigid({"kind": "wind", "mean_m_s": w})
    forced = _rigid({"kind": "constant", "value": [DRAG * x for x in w]})
    assert np.array_equal(np.asarray(disturbances.evaluate(windy.disturbance, 0.7)[0]),
                          DRAG * np.asarray(w))
    logs = [fly(sc, build_run(sc, "psta").controller) for sc in (windy, forced)]
    for f, a, b in zip(logs[0]._fields, *logs, strict=True):
        assert np.max(np.abs(np.asarray(a) - np.asarray(b)), initial=0.0) <= 1e-12, f
    calm = fly(_rigid(), build_run(_rigid(), "psta").controller)
    assert np.max(np.abs(calm.p - logs[0].p)) > 1e-3  # and the wind mattered


def test_sinusoidal_wind_force_is_exact():
    """GIVEN a wind mean + A sin(2 pi f t + phi) per axis
    WHEN evaluated at arbitrary times (jit-compiled)
    THEN the force is D w(t) to 1e-12 and the torque is zero."""
    mean, amp, freq, phase = [1.0, 0.0, -0.5], [2.0, 0.5, 0.1], [0.3, 1.1, 2.0], [0.0, 1.0, 2.0]
    sc = _rigid({"kind": "wind", "mean_m_s": mean, "amplitude_m_s": amp, "frequency_hz": freq,
                 "phase_rad": phase})
    ev = jax.jit(disturbances.evaluate)
    for t in (0.0, 0.123, 1.7, 1.999):
        f, m = ev(sc.disturbance, t)
        w = np.asarray(mean) + np.asarray(amp) * np.sin(2 * np.pi * np.asarray(freq) * t
                                                          + np.asarray(phase))
        assert np.allclose(f, DRAG * w, rtol=0, atol=1e-12) and np.all(np.asarray(m) == 0)
        assert np.allclose(disturbances.wind_velocity(sc.disturbance, t), w, rtol=0, atol=1e-12)


@pytest.mark.parametrize("tau,h", [(2.0, 0.01), (0.2, 0.01), (5000.0, 0.01), (0.05, 0.0025)])
def test_dryden_filter_covariance_is_sigma_squared_and_stationary(tau, h):
    """GIVEN the second-order Dryden filter (MIL-F-8785C, input intensity pi)
    WHEN its stationary state covariance P and one-step (Phi, Q_d) are formed
    THEN the output variance C P C^T is sigma^2 and P = Phi P Phi^T + Q_d (exact discretisation)."""
    P = turbulence.stationary_covariance(tau)
    phi, q_d = turbulence.second_order_step(tau, h)
    sigma = 0.7
    c = sigma * math.sqrt(tau / math.pi) * np.array([math.sqrt(3.0), 1.0 - math.sqrt(3.0)])
    assert c @ P @ c == pytest.approx(sigma**2, rel=1e-12)
    assert np.max(np.abs(phi @ P @ phi.T + q_d - P)) <= 1e-12 * np.max(np.abs(P))
    assert np.all(np.linalg.eigvalsh(q_d) > 0)


DRYDEN = {"kind": "wind", "mean_m_s": [6.0, 8.0, 0.0], "turbulence": "dryden",
          "sigma_m_s": [1.5, 1.0, 0.5], "length_scale_m": [20.0, 20.0, 10.0], "seed": 11}


@pytest.mark.slow
def test_dryden_statistics_of_a_long_series():
    """GIVEN a Dryden wind, mean (6, 8, 0) m/s (V = 10 m/s), sigma (1.5, 1, 0.5), L (20, 20, 10)
    WHEN 10,000 s of it are generated (u along the mean wind, v horizontal, w vertical)
    THEN each component's sample std is sigma within 10 %, the mean is the mean wind, u's
    autocorrelation at lag L_u / V is exp(-1) and v's is exp(-1) / 2 (Dryden lateral)."""
    term = _term(**DRYDEN)
    d = disturbances.build([term], 10_000.0, drag=DRAG)
    h = float(d.turb_step_s)
    assert h == turbulence.GRID_STEP_S
    table = np.asarray(d.turb_table_m_s)
    assert table.shape == (1_000_001, 3)
    uvw = table @ turbulence.axes(term["mean_m_s"])
    assert np.allclose(turbulence.axes(term["mean_m_s"])[:, 0], [0.6, 0.8, 0.0])
    assert np.allclose(uvw.std(0), term["sigma_m_s"], rtol=0.10)
    grid = h * np.arange(0, len(table), 97)
    w = np.asarray(jax.vmap(lambda t: disturbances.wind_velocity(d, t))(grid))
    assert np.allclose(w.mean(0), term["mean_m_s"], atol=0.15)
    for c, expect in ((0, math.exp(-1.0)), (1, 0.5 * math.exp(-1.0))):
        x = uvw[:, c] - uvw[:, c].mean()
        k = int(round(term["length_scale_m"][c] / 10.0 / h))
        assert np.mean(x[:-k] * x[k:]) / np.var(x) == pytest.approx(expect, abs=0.05)


def test_dryden_is_seeded_interpolated_and_batchable():
    """GIVEN Dryden winds of seeds 11, 11, 12 over 20 s, and one over 10 s
    WHEN built, evaluated between grid points and vmapped over a stacked batch
    THEN one seed gives one series (a shorter run its prefix), another seed another, the
    wind between grid points is np.interp of the table, and the batch equals one by one."""
    term = _term(**DRYDEN)
    a, b = (disturbances.build([term], 20.0, drag=DRAG) for _ in range(2))
    c = disturbances.build([{**term, "seed": 12}], 20.0, drag=DRAG)
    short = disturbances.build([term], 10.0, drag=DRAG)
    assert np.array_equal(a.turb_table_m_s, b.turb_table_m_s)
    assert not np.allclose(a.turb_table_m_s, c.turb_table_m_s)
    n = short.turb_table_m_s.shape[0]
    assert np.array_equal(a.turb_table_m_s[:n], short.turb_table_m_s)
    h, table = float(a.turb_step_s), np.asarray(a.turb_table_m_s)
    ts = np.array([0.0, 0.004, 0.01, 3.3333, 19.995, 20.0, 25.0])
    got = np.asarray(jax.vmap(lambda t: disturbances.wind_velocity(a, t))(ts))
    grid = h * np.arange(len(table))
    want = np.stack([np.interp(ts, grid, table[:, i]) for i in range(3)], 1) + term["mean_m_s"]
    assert np.allclose(got, want, rtol=0, atol=1e-12)
    both = batch.stack([a, c])
    f = jax.vmap(disturbances.evaluate, in_axes=(0, None))(both, 4.56)[0]
    assert np.array_equal(f[0], disturbances.evaluate(a, 4.56)[0])
    assert np.array_equal(f[1], disturbances.evaluate(c, 4.56)[0])


def test_dryden_default_airspeed_and_grid():
    """GIVEN Dryden winds with a calm mean, a 3 m/s mean and short scale lengths
    WHEN their airspeed and grid step are derived
    THEN V = max(|mean|, 1 m/s) unless given, h = min(0.01 s, min(L) / V / 20), and a
    calm mean puts u along world x."""
    calm = _term("wind", turbulence="dryden")
    assert turbulence.airspeed(calm) == 1.0 and turbulence.grid_step(calm) == 0.01
    assert np.allclose(turbulence.axes(calm["mean_m_s"]), np.eye(3))
    assert turbulence.airspeed(_term("wind", mean_m_s=[0, 3, 4], turbulence="dryden")) == 5.0
    fast = _term("wind", turbulence="dryden", length_scale_m=[2.0, 2.0, 1.0], airspeed_m_s=10.0)
    assert turbulence.grid_step(fast) == pytest.approx(0.1 / 20)


def test_step_pulse_switches_exactly_at_time_s_and_end_s():
    """GIVEN a step of (1, 2, 3) N on [1 s, 2.5 s) and a torque step from 1 s without end_s
    WHEN evaluated just before, at and just after each switch
    THEN the force is on exactly on [time_s, end_s) and the open step stays on."""
    d = disturbances.build([_term("step", value=[1.0, 2.0, 3.0], time_s=1.0, end_s=2.5),
                            _term("step", target="torque", value=0.1, time_s=1.0)], 5.0)
    eps = 1e-9
    for t, on in ((1.0 - eps, 0), (1.0, 1), (2.5 - eps, 1), (2.5, 0), (4.0, 0)):
        f, m = disturbances.evaluate(d, t)
        assert np.array_equal(np.asarray(f), on * np.array([1.0, 2.0, 3.0])), t
        assert np.array_equal(np.asarray(m), np.full(3, 0.1 if t >= 1.0 else 0.0)), t


def test_torque_gusts_are_bounded_and_in_the_torque_slots():
    """GIVEN torque gusts up to 0.2 N m (mean interval 0.5 s) over 60 s
    WHEN drawn and evaluated every 10 ms and at each gust's middle
    THEN the force is exactly zero, every gust's peak |M| <= 0.2 N m and points in 3-D,
    |M(t)| <= 0.2 N m wherever at most one gust blows (overlapping gusts add), |M| is the
    peak at an isolated gust's middle, and the default target is still horizontal force."""
    term = _term("gusts", target="torque", amplitude_Nm=0.2, mean_interval_s=0.5, seed=4)
    d = disturbances.build([term], 60.0)
    peaks, t0, length = (np.asarray(x) for x in (d.gust_amp, d.gust_t0, d.gust_len))
    assert len(peaks) > 50 and np.all(peaks[:, :3] == 0.0)
    assert np.all(np.linalg.norm(peaks[:, 3:], axis=1) <= 0.2)
    assert np.mean(np.abs(peaks[:, 5])) > 0.02  # not horizontal only
    ts = np.arange(0.0, 60.0, 0.01)
    f, m = (np.asarray(x) for x in jax.vmap(lambda t: disturbances.evaluate(d, t))(ts))
    active = ((ts[:, None] >= t0) & (ts[:, None] <= t0 + length)).sum(1)
    assert np.all(f == 0.0) and np.any(active > 1)
    assert np.max(np.linalg.norm(m[active <= 1], axis=1)) <= 0.2 + 1e-12
    alone = 0
    for i in range(len(t0)):
        mid = t0[i] + 0.5 * length[i]
        if np.sum((mid >= t0) & (mid <= t0 + length)) == 1:
            alone += 1
            m_mid = np.asarray(disturbances.evaluate(d, mid)[1])
            assert np.allclose(m_mid, peaks[i, 3:], rtol=0, atol=1e-12)
    assert alone > 5
    force = disturbances.build([_term("gusts", amplitude_N=3.0, mean_interval_s=0.5)], 60.0)
    assert np.all(np.asarray(force.gust_amp)[:, 2:] == 0.0)


@pytest.mark.parametrize("name,over,field", [
    ("hummingbird-circle", ["disturbance=[{kind='wind', mean_m_s=[1, 0, 0]}]"],
     "vehicle.drag_Ns_per_m"),
    ("manipulator-ellipse", ["disturbance=[{kind='wind', mean_m_s=[1, 0, 0]}]"],
     "manipulator.rotor_drag"),
    ("paper-circle", ["disturbance=[{kind='step', value=1, time_s=2, end_s=2}]"],
     "disturbance.0.end_s"),
    ("paper-circle", ["disturbance=[{kind='gusts', target='torque', amplitude_N=1, "
                      "mean_interval_s=1}]"], "disturbance.0.amplitude_N"),
    ("paper-circle", ["disturbance=[{kind='gusts', amplitude_Nm=1, mean_interval_s=1}]"],
     "disturbance.0.amplitude_Nm"),
    ("paper-circle", ["disturbance=[{kind='gusts', target='torque', mean_interval_s=1}]"],
     "disturbance.0.amplitude_Nm"),
    ("paper-circle", ["disturbance.0.kind='wind'"], "disturbance.0.kind"),
    ("paper-circle", ["disturbance=[{kind='wind', turbulence='karman'}]"],
     "disturbance.0.turbulence"),
    ("paper-circle", ["disturbance=[{kind='wind', sigma_m_s=[1, 1]}]"],
     "disturbance.0.sigma_m_s"),
])
def test_schema_errors_name_the_field(name, over, field):
    """GIVEN a wind with nothing to act on, an empty pulse, a gust's wrong amplitude field
    or a bad wind field
    WHEN the scenario is loaded
    THEN a SchemaError names the field and says what is allowed."""
    with pytest.raises(SchemaError) as info:
        load_scenario(name, over)
    assert info.value.field == field
    assert f"'{field}'" in str(info.value) and "allowed" in str(info.value)


def test_wind_needs_the_drag_when_built_directly():
    """GIVEN a wind term WHEN built without a drag THEN ValueError (never a silent zero)."""
    with pytest.raises(ValueError, match="drag"):
        disturbances.build([_term("wind", mean_m_s=[1.0, 0.0, 0.0])], 1.0)


def test_builtin_scenarios_still_load():
    """GIVEN the shipped scenarios WHEN loaded THEN they validate (amplitude_N gusts too)."""
    for name in builtin_names():
        assert load_scenario(name).n_steps > 0


def test_wind_reaches_the_manipulator_through_the_rotor_drag():
    """GIVEN the MuJoCo manipulator at rest at hover with rotor_drag = true
    WHEN one control period passes in a 5 m/s wind along x, and without wind
    THEN the whole vehicle's momentum along x grows by 4 Omega c_d w dt (RotorS's drag on
    the air-relative velocity v - w of the four rotors, level vehicle) within 1 %, not along y.
    """
    mujoco = pytest.importorskip("mujoco")
    from psta.vehicles.manipulator import ROTOR_DRAG_COEFFICIENT

    base = ["duration_s=1", "metrics_window_s=[0, 1]", "metrics_periods_s={}",
            "manipulator.rotor_drag=true", "manipulator.start_s=10"]
    momentum = {}
    for wind in (0.0, 5.0):
        sc = load_scenario("manipulator-ellipse",
                           [*base, f"disturbance=[{{kind='wind', mean_m_s=[{wind}, 0, 0]}}]"])
        plant, x0 = make_plant(sc)
        cmd = Wrench(thrust=jnp.asarray(plant.params.mass * plant.params.g), moment=jnp.zeros(3))
        x1, _ = plant.step(x0, cmd, 0.0)
        data = mujoco.MjData(plant.model)
        data.qpos[:], data.qvel[:] = x1.qpos, x1.qvel
        mujoco.mj_forward(plant.model, data)
        mujoco.mj_subtreeVel(plant.model, data)
        momentum[wind] = plant.total_mass * np.array(data.subtree_linvel[0])
    omega = float(np.mean(x0.rotor_speed))
    expect = 4 * omega * ROTOR_DRAG_COEFFICIENT * 5.0 * sc.dt  # N s
    dp = momentum[5.0] - momentum[0.0]
    assert dp[0] == pytest.approx(expect, rel=0.01) and abs(dp[1]) < 0.01 * expect


def test_sweep_variant_scales_the_whole_wind():
    """GIVEN a sinusoidal wind over a mean and a sweep sample scaling its amplitude 2x
    WHEN the sweep worker builds the variant
    THEN the wind force is the drag times twice the wind velocity (mean and oscillation)."""
    from psta.sweep.worker import make_variant

    sc = _rigid({"kind": "wind", "mean_m_s": [1.0, 0.0, 0.0], "amplitude_m_s": [0.0, 0.5, 0.0],
                 "frequency_hz": 0.5})
    var = make_variant(sc, {"disturbance.0.amplitude_scale": 2.0})
    for t in (0.0, 0.3, 1.1):
        f_base = np.asarray(disturbances.evaluate(sc.disturbance, t)[0])
        f_var = np.asarray(disturbances.evaluate(var.disturbance, t)[0])
        np.testing.assert_allclose(f_var, 2.0 * f_base, rtol=1e-12, atol=1e-15)


def test_seeded_batches_redraw_the_dryden_wind_too():
    """GIVEN a rigid scenario with a Dryden wind and gusts
    WHEN batch.seeded_disturbances draws seeds 5 and 9
    THEN element i is the scenario built with wind seed s_i and gust seed s_i + 1."""
    gust = {"kind": "gusts", "amplitude_N": 1.0, "mean_interval_s": 0.5, "seed": 0}
    sc = _rigid(DRYDEN, gust)
    both = seeded_disturbances(sc, [5, 9])
    for i, s in enumerate((5, 9)):
        one = disturbances.build([_term(**{**DRYDEN, "seed": s}),
                                  _term(**{**gust, "seed": s + 1})], 2.0, drag=DRAG)
        np.testing.assert_array_equal(both.turb_table_m_s[i], one.turb_table_m_s)
        n = one.gust_t0.shape[0]
        np.testing.assert_array_equal(both.gust_t0[i][:n], one.gust_t0)
    assert not np.array_equal(both.turb_table_m_s[0], both.turb_table_m_s[1])
