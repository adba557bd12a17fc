"""The accelerometer of the plants, the ``indi`` baseline and ``psta-indi``'s estimate."""

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.analysis.metrics import tracking_metrics
from psta.controllers.base import build_controller
from psta.controllers.indi import lowpass
from psta.core.types import Measurement, Reference, Wrench
from psta.experiments.assembly import controller_context, fly
from psta.experiments.plants import make_plant
from psta.geometry import so3
from psta.scenarios.loader import load_scenario
from psta.schema import SchemaError
from psta.vehicles.presets import preset
from psta.vehicles.quadrotor import hover_start, measure, quad_state, quad_step

F_EXT, M_EXT = [0.9, -0.6, 0.4], [0.01, -0.008, 0.005]
HOVER = ["trajectory={kind='hover', point_m=[0, 0, 1]}", "initial.position_m=[0, 0, 1]",
         "vehicle.drag_Ns_per_m=0", "duration_s=3", "metrics_window_s=[2, 3]"]
CONSTANT = (f"disturbance=[{{kind='constant', target='force', value={F_EXT}}}, "
            f"{{kind='constant', target='torque', value={M_EXT}}}]")


def test_accelerometer_reads_plus_g_along_body_z_in_hover():
    """GIVEN the hummingbird in hover (rotors at hover speed, command m g)
    WHEN the plant steps one control period
    THEN the specific force is +g e3 in the body frame (gravity is not sensed)."""
    p = preset("hummingbird")
    x = hover_start(p, quad_state(p=(0.0, 0.0, 1.0)))
    g = float(p.g)
    np.testing.assert_allclose(measure(x).f_sp, [0.0, 0.0, g], atol=1e-12)
    x, _ = quad_step(p, x, Wrench(thrust=p.mass * p.g, moment=jnp.zeros(3)), 0.0, 0.01, 10)
    np.testing.assert_allclose(measure(x).f_sp, [0.0, 0.0, g], atol=1e-9)


def test_accelerometer_is_the_thrust_and_the_external_force_in_body_axes():
    """GIVEN a tilted, yawed vehicle with a wrench actuator, a thrust T and a world force f
    WHEN it steps
    THEN f_sp = T/m e3 + R^T f / m (Eq. (1) per unit mass, in body axes), at the step's end."""
    p = preset("paper")._replace(drag=jnp.zeros(3))
    x = quad_state(rpy=(0.3, -0.2, 1.1))
    f = jnp.asarray([1.5, -2.0, 0.7])
    x, _ = quad_step(p, x, Wrench(thrust=jnp.asarray(30.0), moment=jnp.zeros(3)), 0.0, 0.01, 4,
                     lambda t: (f, jnp.zeros(3)))
    want = 30.0 / float(p.mass) * np.array([0.0, 0.0, 1.0]) + np.asarray(x.R).T @ f / p.mass
    np.testing.assert_allclose(measure(x).f_sp, want, rtol=1e-12)


def test_accelerometer_bias_and_noise_come_from_the_scenario():
    """GIVEN a hover scenario with an accelerometer bias b (no noise), then with noise sigma
    WHEN the faulty plant measures
    THEN the reading is the truth plus b exactly, then scatters with standard deviation sigma."""
    bias = [0.1, -0.2, 0.3]
    sc = load_scenario("disturbance-step-down", [f"faults.accel_bias_m_s2={bias}"])
    plant, x = make_plant(sc)
    np.testing.assert_allclose(plant.measure(x).f_sp - plant.truth(x).f_sp, bias, atol=1e-12)
    sc = load_scenario("disturbance-step-down", ["faults.accel_noise_m_s2=0.5"])
    plant, x = make_plant(sc)
    cmd = Wrench(thrust=sc.vehicle.mass * sc.vehicle.g, moment=jnp.zeros(3))
    step = jax.jit(plant.step)
    err = []
    for k in range(300):
        x, _ = step(x, cmd, k * sc.dt)
        err.append(np.asarray(plant.measure(x).f_sp - plant.truth(x).f_sp))
    # 900 samples: the sample std is within 10 % of sigma with overwhelming probability
    assert np.std(err) == pytest.approx(0.5, rel=0.1)
    assert abs(np.mean(err)) < 0.1


def test_accelerometer_noise_is_validated_on_load():
    with pytest.raises(SchemaError, match=r"faults\.accel_noise_m_s2"):
        load_scenario("disturbance-step-down", ["faults.accel_noise_m_s2=-1"])
    with pytest.raises(SchemaError, match=r"faults\.accel_bias_m_s2"):
        load_scenario("disturbance-step-down", ["faults.accel_bias_m_s2=[1, 2]"])


def test_lowpass_has_unit_gain_and_the_continuous_step_response():
    """GIVEN H(s) = w^2 / (s^2 + 2 zeta w s + w^2) held exactly over each period
    WHEN a unit step is filtered
    THEN it settles at 1 and matches the continuous step response at the samples."""
    w, z, h = 30.0, 0.55, 0.01
    Ad, Bd = lowpass(w, z, h)
    x, ys = np.zeros(2), []
    for _ in range(100):
        x = Ad @ x + Bd
        ys.append(x[0])
    t = h * np.arange(1, 101)
    wd = w * np.sqrt(1 - z * z)
    exact = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t))
    np.testing.assert_allclose(ys, exact, atol=1e-12)


def _estimates(sc, times):
    """psta-indi's wrench estimate on ``sc`` at each of ``times`` (s), one compiled loop."""
    from psta.controllers.psta_indi import estimate

    plant, x = make_plant(sc)
    ctrl = build_controller("psta-indi", controller_context(sc))

    def period(carry, k):
        x, cs = carry
        cs, cmd = ctrl.step(ctrl.params, cs, plant.measure(x), sc.trajectory(k * sc.dt))
        x, _ = plant.step(x, cmd, k * sc.dt)
        _, f_hat, M_hat = estimate(ctrl.params, cs, plant.measure(x))
        return (x, cs), (f_hat, M_hat)

    run = jax.jit(lambda c: jax.lax.scan(period, c, jnp.arange(sc.n_steps, dtype=float))[1])
    f_hat, M_hat = run((x, ctrl.state))
    idx = [int(round(t / sc.dt)) - 1 for t in times]
    return np.asarray(f_hat)[idx], np.asarray(M_hat)[idx]


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_acceleration_level_estimate_has_no_steady_bias(rate):
    """GIVEN psta-indi in hover under a constant external force and torque
    WHEN the vehicle settles
    THEN the estimate's error keeps shrinking towards zero (Eq. (1) solved for the wrench,
    H(0) = 1): what is left at 4 s is the settling motion, not a bias."""
    sc = load_scenario("disturbance-step-down", [*HOVER, CONSTANT, "duration_s=8",
                                                 f"control_rate_hz={rate}",
                                                 f"plant_substeps={int(1000 / rate)}"])
    f_hat, M_hat = _estimates(sc, [4.0, 8.0])
    ef, eM = np.abs(f_hat - F_EXT).max(axis=1), np.abs(M_hat - M_EXT).max(axis=1)
    assert ef[1] < 1e-4 and eM[1] < 1e-5
    assert ef[1] < 0.2 * ef[0] and eM[1] < 0.2 * eM[0]


def test_indi_holds_hover_under_a_constant_wrench():
    """GIVEN indi in hover under a constant force and torque (no integral anywhere)
    WHEN it has settled
    THEN the position error is gone: the increments reject the steady wrench."""
    sc = load_scenario("disturbance-step-down", [*HOVER, CONSTANT, "duration_s=6",
                                                 "metrics_window_s=[5, 6]"])
    m = tracking_metrics(fly(sc, build_controller("indi", controller_context(sc))),
                         sc.vehicle, sc.window_s)
    assert m["pos_max_m"] < 1e-3


def test_indi_tracks_the_circle():
    sc = load_scenario("hummingbird-circle", ["duration_s=8", "metrics_window_s=[4, 8]"])
    m = tracking_metrics(fly(sc, build_controller("indi", controller_context(sc))),
                         sc.vehicle, sc.window_s)
    assert m["pos_rmse_m"] < 0.02


def test_indi_refuses_a_measurement_without_accelerometer():
    sc = load_scenario("disturbance-step-down")
    ctrl = build_controller("indi", controller_context(sc))
    meas = Measurement(p=jnp.zeros(3), v=jnp.zeros(3), R=so3.exp(jnp.zeros(3)), w=jnp.zeros(3))
    z = jnp.zeros(3)
    ref = Reference(p=z, v=z, a=z, j=z, yaw=jnp.asarray(0.0), yaw_rate=jnp.asarray(0.0))
    with pytest.raises(ValueError, match="f_sp"):
        ctrl.step(ctrl.params, ctrl.state, meas, ref)
