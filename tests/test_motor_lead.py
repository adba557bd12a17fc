"""The motor lead (psta.controllers.motor_lead): an exact inversion of the nominal motor lag.

Oracles: the plant's own motor model, fed the led command, makes the modelled speeds; those
follow a demand step with the residual lag; a saturated lead stays on what the rotors do.
The design rule counts the residual lag only where a lead runs.  Closed loop: the Crazyflie
(70 ms of motor lag) holds force steps of other directions and sizes than crazyflie-step's.
"""

import numpy as np
import pytest

from psta._jax import jnp
from psta.analysis.runs import run_controllers
from psta.controllers import design
from psta.controllers.base import ControllerFns, build_controller
from psta.controllers.motor_lead import led
from psta.core.types import Wrench
from psta.experiments.assembly import controller_context
from psta.scenarios.loader import load_scenario
from psta.vehicles.presets import preset
from psta.vehicles.quadrotor import actuate, hover_rotor_speed


def _constant(wrench: Wrench, model, dt: float) -> ControllerFns:
    """A controller that always asks for ``wrench``, led over ``model``'s motor lag."""
    inner = ControllerFns(name="constant", params=None, state=None,
                          step=lambda p, s, m, r: (s, wrench), jittable=True,
                          gains={"motor_lead": True})
    return led(inner, model, dt)


@pytest.mark.parametrize("vehicle", ["crazyflie", "hummingbird"])
@pytest.mark.parametrize("scale", [1.05, 0.9, 3.0])
def test_the_plant_makes_the_modelled_speeds_and_they_follow_the_residual_lag(vehicle, scale):
    """GIVEN a demand step from hover (thrust up 5 %, down 10 %, or far beyond the rotors'
    range) and a led controller WHEN the plant's own motor model is fed the led command
    THEN its rotor speeds are the lead's modelled speeds at every step; unsaturated, those
    approach the demand's as (1 - a_r)^k, and a saturated lead never leaves what the
    rotors do (no wind-up)."""
    m = preset(vehicle)
    dt = 0.002
    mg = float(m.mass * m.g)
    demand = Wrench(thrust=jnp.asarray(scale * mg), moment=jnp.asarray([0.0, 1e-4 * mg, 0.0]))
    ctrl = _constant(demand, m, dt)
    target = np.sqrt(np.clip(np.asarray(m.allocation_inv) @ np.r_[scale * mg, 0, 1e-4 * mg, 0],
                             0.0, float(m.rotor_speed_max) ** 2))
    a_r = -np.expm1(-dt / design.residual_motor_lag(m))
    state, speed = ctrl.state, hover_rotor_speed(m)
    gap0 = target - np.asarray(speed)
    for k in range(1, 40):
        state, cmd = ctrl.step(ctrl.params, state, None, None)
        speed, _ = actuate(m, speed, cmd, dt)
        assert np.allclose(speed, state.speed, rtol=1e-9, atol=1e-9)
        if scale < 2.0:  # inside the rotors' range
            assert np.allclose(target - np.asarray(state.speed), gap0 * (1.0 - a_r) ** k,
                               rtol=1e-6, atol=1e-6)
        else:
            assert np.all(np.asarray(state.speed) <= float(m.rotor_speed_max) * (1 + 1e-12))
    # 39 steps (78 ms: 4.5 residual lags tau_r = tau_up / 4 on the Crazyflie): under 2 % left
    if scale < 2.0:
        assert np.all(np.abs(target - np.asarray(state.speed)) < 0.02 * np.abs(gap0) + 1e-9)


def test_the_design_rule_counts_the_residual_lag_only_behind_a_lead():
    """GIVEN the Crazyflie (70 ms lag) and the paper's vehicle (no rotors) WHEN the design
    point is taken with and without a lead THEN the Crazyflie's delay counts tau_up / 4 with
    it, the paper's vehicle is unchanged, and psta's defaults follow motor_lead."""
    cf = preset("crazyflie")
    with_lead = design.design_point(cf, 0.001, 0.002, motor_lead=True)
    without = design.design_point(cf, 0.001, 0.002)
    assert with_lead.delay == pytest.approx(0.002 + 0.0005 + 0.07 / design.LEAD_RATIO)
    assert without.delay == pytest.approx(0.002 + 0.0005 + 0.07)
    assert np.all(with_lead.omega_att > 3.0 * without.omega_att)
    paper = preset("paper")
    assert np.array_equal(design.design_point(paper, 0.01, 0.02, motor_lead=True).omega_att,
                          design.design_point(paper, 0.01, 0.02).omega_att)
    ctx = controller_context(load_scenario("crazyflie-hover"))
    for lead, d in ((True, with_lead), (False, without)):
        g = build_controller("psta", ctx, {"motor_lead": lead}).gains
        assert g["attitude"]["K"][0] == pytest.approx(float(d.omega_att[0]) ** 2)
        assert g["motor_lead"] is lead


@pytest.mark.parametrize(("scenario", "expected"), [
    ("crazyflie-hover", True),  # 70 ms lag > the 20 ms budget
    ("hummingbird-circle", False),  # 12.5 ms < 20 ms
    ("manipulator-ellipse", False),  # the same rotors, a 0 ms budget: the rule reads the lag
    ("paper-circle", False),  # a wrench actuator: nothing to lead
])
def test_the_default_leads_only_a_lag_longer_than_the_latency_budget(scenario, expected):
    """GIVEN a scenario's vehicle WHEN psta, psmc and psta-obs are built at their defaults,
    with latency compensation, and with the lead asked for THEN the default follows
    design.lead_pays (tau_up > LATENCY_BUDGET_S), latency compensation turns it off, and
    ``motor_lead = true`` is kept as asked."""
    sc = load_scenario(scenario)
    ctx = controller_context(sc)
    assert design.lead_pays(ctx.model) is expected
    for name in ("psta", "psmc", "psta-obs"):
        assert build_controller(name, ctx).gains["motor_lead"] is expected
        lc = build_controller(name, ctx, {"latency_compensation": True}).gains
        assert lc["motor_lead"] is False
        assert build_controller(name, ctx, {"motor_lead": True}).gains["motor_lead"] is True


STEPS = {  # N on the 31.8 g Crazyflie (weight 0.312 N): directions and sizes crazyflie-step lacks
    "x 30 %": [0.0936, 0.0, 0.0],
    "up and -y 30 %": [0.0, -0.0662, 0.0662],
    "diagonal 45 %": [0.081, -0.081, -0.081],
}


@pytest.mark.slow
@pytest.mark.parametrize(("name", "step"), [("psta", "x 30 %"), ("psta-obs", "up and -y 30 %"),
                                            ("psta-obs", "diagonal 45 %")])
def test_the_crazyflie_holds_force_steps_behind_the_lead(name, step):
    """GIVEN the Crazyflie hovering under state-estimate noise, hit at 1 s by a force step
    WHEN PSTA or PSTA-obs (the lead on, the default) holds it THEN the error peaks under
    15 cm (the firmware's Mellinger: 18 cm on crazyflie-step) and is under 5 cm 1.5 s later
    (measured 2.0 cm: PSTA-obs's estimate, 1 / 0.7 s, is the slow part)."""
    v = STEPS[step]
    sc = load_scenario("crazyflie-step", ["duration_s=3.0", "metrics_window_s=[2.5, 3.0]",
                                          "disturbance.0.time_s=1.0",
                                          f"disturbance.0.value=[{v[0]}, {v[1]}, {v[2]}]"])
    logs, metrics = run_controllers(sc, [name], show_progress=False)
    log = logs[name]
    err = np.linalg.norm(log.p - log.ref_p, axis=1)
    assert metrics[name]["status"] == "ok"
    assert err.max() < 0.15
    assert err[log.t >= 2.5].max() < 0.05
