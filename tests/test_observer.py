"""The momentum-based wrench observer of ``psta-obs``: convergence and its benefit."""

import numpy as np
import pytest

from psta._jax import jax
from psta.analysis.metrics import tracking_metrics
from psta.controllers.base import build_controller
from psta.experiments.assembly import controller_context, fly
from psta.experiments.plants import make_plant
from psta.scenarios.loader import load_scenario

F_EXT, M_EXT = [2.0, -1.0, 0.5], [0.05, -0.03, 0.02]
HOVER = ["trajectory={kind='hover', point_m=[0, 0, 0]}", "initial.position_m=[0, 0, 0]",
         "vehicle.drag_Ns_per_m=0", "duration_s=2", "metrics_window_s=[0, 2]",
         f"disturbance=[{{kind='constant', target='force', value={F_EXT}}}, "
         f"{{kind='constant', target='torque', value={M_EXT}}}]"]


@pytest.mark.parametrize("gain", [10.0, 20.0])
def test_estimate_converges_to_a_constant_wrench(gain):
    """``f_hat_k = (1 - K h) f_hat_{k-1} + K h f_ext``: after n steps the error is
    ``(1 - K h)^n`` of the step, 1.8 % after 4/K (K = 20, h = 0.01: 0.8^20) -- the
    settling time to 2 % is 4/K = 0.2 s for K = 20, 0.4 s for K = 10 (at 100 Hz)."""
    sc = load_scenario("paper-circle", HOVER)
    plant, x = make_plant(sc)
    ctx = controller_context(sc)
    ctrl = build_controller("psta-obs", ctx, {"observer": {"force_gain_per_s": gain,
                                                          "moment_gain_per_s": gain}})
    step, pstep = jax.jit(ctrl.step), jax.jit(plant.step)
    cs, n_settle = ctrl.state, int(np.ceil(4.0 / gain / sc.dt)) + 1
    for k in range(n_settle + 50):
        meas = plant.measure(x)
        cs, cmd = step(ctrl.params, cs, meas, sc.trajectory(k * sc.dt))
        x, _ = pstep(x, cmd, k * sc.dt)
        if k == n_settle:
            f_settled = np.asarray(cs.f_hat)
    assert np.allclose(f_settled, F_EXT, atol=0.025 * np.linalg.norm(F_EXT))
    assert np.allclose(cs.f_hat, F_EXT, atol=1e-3 * np.linalg.norm(F_EXT))
    # the moment estimate is in the body frame; the vehicle stays near level
    R = np.asarray(x.R)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.allclose(cs.M_hat, M_EXT, atol=2e-3)


def test_observer_removes_the_constant_disturbance_error():
    """With the paper's L = 0 the PSTA leaves d/(m K); the observer's feed-forward removes it."""
    sc = load_scenario("paper-circle", [*HOVER[:-3], "duration_s=6", "metrics_window_s=[4, 6]",
                                        HOVER[-1]])
    ctx = controller_context(sc)
    err, K = {}, None
    for name in ("psta", "psta-obs"):
        ctrl = build_controller(name, ctx, {"position": {"L": 0.0}})
        K = ctrl.gains["position"]["K"][0] if name == "psta" else K
        m = tracking_metrics(fly(sc, ctrl), sc.vehicle, sc.window_s)
        err[name] = m["pos_max_m"]
    predicted = np.linalg.norm(F_EXT) / 3.81 / K  # |f| / (m K)
    assert err["psta"] == pytest.approx(predicted, rel=0.05)
    assert err["psta-obs"] < 0.02 * predicted


def test_unstable_observer_gain_is_rejected():
    sc = load_scenario("paper-circle")
    ctx = controller_context(sc)
    with pytest.raises(ValueError, match=r"observer\.force_gain_per_s"):
        build_controller("psta-obs", ctx, {"observer": {"force_gain_per_s": 500.0}})
