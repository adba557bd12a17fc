"""Latency compensation (psta.controllers.predictor): oracles, mismatch, closed loop, options."""

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.controllers import design, predictor
from psta.controllers.base import ControllerContext, build_controller
from psta.core.types import Measurement, Wrench
from psta.experiments.assembly import build_run, controller_context
from psta.experiments.plants import make_plant
from psta.scenarios.loader import load_scenario
from psta.schema import SchemaError
from psta.sim.runner import rollout
from psta.vehicles.presets import preset

W_HB = 0.4 * 0.731 * 9.81  #: N, 40 % of the hummingbird's weight


def _hover(latency_steps, extra=()):
    return load_scenario("limits-force", [
        "plant_substeps=1", f"faults.latency_steps={latency_steps}", "duration_s=1.5",
        "metrics_window_s=[0, 1.5]",
        "disturbance=[{kind='step', target='force', time_s=0.5, value=[1.0, -0.5, 0.8]}]",
        *extra])


def _fly_predicting(sc, gains, steps):
    """The closed loop by hand: at every step the controller's prediction and the truth."""
    plant, x = make_plant(sc)
    ctrl = build_controller("psta", controller_context(sc, plant), gains)
    step, pstep = jax.jit(ctrl.step), jax.jit(plant.step)
    pred = jax.jit(predictor.predict)
    cs, out = ctrl.state, []
    for k in range(steps):
        meas = plant.measure(x)
        now, _ = pred(ctrl.params.predictor, cs.predictor, meas)
        truth = plant.truth(x)
        out.append((np.asarray(now.p - truth.p), np.asarray(now.v - truth.v),
                    np.asarray(now.w - truth.w), np.asarray(now.R - truth.R)))
        cs, cmd = step(ctrl.params, cs, meas, sc.trajectory(k * sc.dt))
        x, _ = pstep(x, cmd, k * sc.dt)
    return [np.array(a) for a in zip(*out, strict=True)]


@pytest.mark.parametrize("latency_steps", [1, 3])
def test_prediction_is_the_true_state_when_model_and_delay_are_exact(latency_steps):
    """GIVEN the rigid hummingbird (rotors, motor lag) with one plant sub-step, no noise, a
    measurement ``n`` periods late and the predictor's model the plant's own, WHEN the
    closed loop flies (a force step at 0.5 s: the model-error estimate takes it in),
    THEN before the step the predicted state is the true current state to round-off;
    the replay of the known commands covers the motor lag and the rotation."""
    sc = _hover(latency_steps)
    dp, dv, dw, dR = _fly_predicting(sc, {"latency_compensation": True,
                                          "assumed_latency_s": latency_steps * sc.dt}, 60)
    before = slice(latency_steps, 50)  # the buffer holds real commands; step at 0.5 s
    for err in (dp, dv, dw, dR):
        assert np.abs(err[before]).max() < 1e-9


def test_prediction_error_is_bounded_and_its_bias_vanishes_under_an_unknown_force():
    """GIVEN an unknown force step f (1.37 N, 1.88 m/s^2 on the 0.731 kg vehicle) and a
    2-period delay L = 20 ms, WHEN the predictor replays the commands without it, THEN its
    velocity error is at most a L = 37.5 mm/s (plus 50 %: the loop's own reaction), and the
    model-error estimate removes it: after 1 s (10 T_e) it is below 1 % of a L."""
    sc = _hover(2, ["duration_s=2.0"])
    _, dv, _, _ = _fly_predicting(sc, {"latency_compensation": True}, 150)
    aL = np.linalg.norm([1.0, -0.5, 0.8]) / 0.731 * 0.02
    speed = np.linalg.norm(dv, axis=1)
    assert speed.max() < 1.5 * aL
    assert speed.max() > 0.2 * aL  # the force did reach the prediction
    assert speed[-1] < 0.01 * aL


def test_no_delay_is_the_identity():
    """GIVEN n = 0, WHEN predicting, THEN the measurement comes back unchanged and the
    command pushed is the one dropped."""
    model = preset("hummingbird")
    pp, ps = predictor.predictor_init(model, 0.01, 0)
    meas = Measurement(p=jnp.array([1.0, 2.0, 3.0]), v=jnp.array([0.1, 0.0, -0.2]),
                       R=jnp.eye(3), w=jnp.array([0.0, 0.3, 0.0]))
    now, st = predictor.predict(pp, ps, meas)
    for a, b in zip(now, meas, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    cmd = Wrench(thrust=jnp.asarray(7.0), moment=jnp.array([0.1, 0.0, 0.0]))
    _, dropped = predictor.push(st, cmd)
    assert float(dropped.thrust) == 7.0


def test_batch_of_measurements_predicts_as_one_by_one():
    """GIVEN a batch of measurements, WHEN vmapped, THEN each row is its own prediction."""
    model = preset("hummingbird")
    pp, ps = predictor.predictor_init(model, 0.01, 3)
    ps = ps._replace(cmds=Wrench(thrust=jnp.array([6.0, 7.5, 8.0]),
                                 moment=jnp.array([[0.01, 0, 0], [0, -0.02, 0], [0, 0, 0.01]])))
    ps = ps._replace(started=jnp.asarray(1.0))
    meas = Measurement(p=jnp.array([[0.0, 0, 1], [1.0, -1, 2]]),
                       v=jnp.array([[0.0, 0, 0], [0.5, 0, -0.3]]),
                       R=jnp.stack([jnp.eye(3)] * 2), w=jnp.array([[0.0, 0, 0], [0.2, 0, 0]]))
    batch, _ = jax.vmap(predictor.predict, in_axes=(None, None, 0))(pp, ps, meas)
    for i in range(2):
        one, _ = predictor.predict(pp, ps, jax.tree_util.tree_map(lambda a, i=i: a[i], meas))
        assert np.allclose(batch.p[i], one.p, rtol=0, atol=1e-14)
        assert np.allclose(batch.R[i], one.R, rtol=0, atol=1e-14)


def test_the_design_rule_counts_what_the_predictor_leaves():
    """GIVEN a 20 ms budget at 100 Hz, WHEN a predictor removes 20 ms, THEN the gains are
    designed for RESIDUAL_SHARE of it (hand: 0.2 x 20 ms = 4 ms);
    a 15 ms assumption rounds to 2 periods; an assumption beyond the budget leaves only
    the share; the attitude frequency rises accordingly."""
    rho = design.RESIDUAL_SHARE
    assert design.uncompensated_latency(0.02, 0.02, 0.01) == pytest.approx(rho * 0.02)
    assert design.uncompensated_latency(0.02, 0.015, 0.01) == pytest.approx(rho * 0.02)
    assert design.uncompensated_latency(0.02, 0.01, 0.01) == pytest.approx(0.01 + rho * 0.01)
    assert design.uncompensated_latency(0.02, 0.04, 0.01) == pytest.approx(rho * 0.04)
    m = preset("hummingbird")
    ctx = ControllerContext(model=m, dt=0.01, vehicle="hummingbird")
    plain = build_controller("psta", ctx)
    comp = build_controller("psta", ctx, {"latency_compensation": True})
    d = design.design_point(m, 0.01, rho * 0.02)  # a predictor: the motor's own lag counts
    assert comp.gains["assumed_latency_s"] == 0.02
    assert comp.gains["position"]["K"][0] == pytest.approx(d.omega_pos ** 2)
    assert comp.gains["position"]["K"][0] > plain.gains["position"]["K"][0]


@pytest.mark.parametrize("name", ["psta", "psmc", "psta-obs"])
def test_every_cascade_takes_the_option(name):
    ctx = ControllerContext(model=preset("hummingbird"), dt=0.01, vehicle="hummingbird")
    ctrl = build_controller(name, ctx, {"latency_compensation": True, "assumed_latency_s": 0.03})
    assert ctrl.gains["latency_compensation"] is True
    assert ctrl.gains["assumed_latency_s"] == 0.03


@pytest.mark.parametrize("over, field", [
    ({"latency_compensation": "yes"}, "latency_compensation"),
    ({"latency_compensation": True, "assumed_latency_s": -0.01}, "assumed_latency_s"),
    ({"latency_compensation": True, "assumed_latency_s": 2.0}, "assumed_latency_s"),
    ({"latency_compensation": True, "model_error_time_s": 0.004}, "model_error_time_s"),
])
def test_bad_options_name_the_field_the_value_and_what_is_allowed(over, field):
    ctx = ControllerContext(model=preset("hummingbird"), dt=0.01, vehicle="hummingbird")
    with pytest.raises(SchemaError) as err:
        build_controller("psta", ctx, over)
    text = str(err.value)
    assert field in text and "allowed" in text and str(over[field]) in text


def test_the_c_core_refuses_the_option():
    ctx = ControllerContext(model=preset("hummingbird"), dt=0.01, vehicle="hummingbird")
    with pytest.raises(SchemaError, match=r"latency_compensation.*C core has no predictor"):
        build_controller("psta-c", ctx, {"latency_compensation": True})


def _peak_after_step(name, latency_steps, direction, rate_hz=100.0):
    f = W_HB * np.asarray(direction, float) / np.linalg.norm(direction)
    over = [f"faults.latency_steps={latency_steps}", "duration_s=5", "metrics_window_s=[1, 5]",
            "disturbance=[{kind='step', target='force', time_s=1.0, "
            f"value=[{f[0]:.5f}, {f[1]:.5f}, {f[2]:.5f}]}}]"]
    if rate_hz != 100.0:
        over += [f"control_rate_hz={rate_hz}", "plant_substeps=1"]
    sc = load_scenario("limits-force", over)
    run = build_run(sc, name, {"latency_compensation": True})
    log = rollout(run.flight, run.guarded, run.plant)
    err = np.linalg.norm(np.asarray(log.p) - np.asarray(log.ref_p), axis=1)
    return log.t[-1], err[np.asarray(log.t) >= 1.0].max(), err[-50:].max()


@pytest.mark.slow
@pytest.mark.parametrize("latency_steps, direction", [(1, (1, 0, 0)), (2, (-1, 1, 1)),
                                                      (4, (0, 1, -1))])
def test_latency_mismatch_half_to_twice_the_assumed_one_does_not_diverge(latency_steps,
                                                                       direction):
    """GIVEN PSTA compensating 20 ms, WHEN the real latency is 10, 20 or 40 ms (0.5x-2x)
    and a 40 %-weight force steps in, THEN the flight completes, the step's peak stays
    within 25 cm (2.5 x the 10 cm goal) and the vehicle settles back within 2 cm."""
    t_end, peak, last = _peak_after_step("psta", latency_steps, direction)
    assert t_end > 4.9
    assert peak < 0.25
    assert last < 0.02
