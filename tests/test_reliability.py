"""Safe behaviour: non-finite measurements, divergence, and nothing half-written."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.analysis.runs import run_controllers
from psta.controllers.base import build_controller
from psta.controllers.safety import guarded
from psta.experiments.assembly import controller_context, fly
from psta.experiments.plants import make_plant
from psta.scenarios.loader import load_scenario
from psta.sim.runner import FLAG_ERROR, FLAG_HELD, FLAG_NONFINITE, run_status
from psta.vehicles.plant import PlantCapabilities

BAD_STEPS = (50, 51, 52, 120)


class GlitchyPlant:
    """A plant whose measurement is NaN at some steps (a sensor glitch)."""

    def __init__(self, inner):
        self.inner, self.dt, self.params = inner, inner.dt, inner.params
        self.capabilities = PlantCapabilities(jittable=inner.capabilities.jittable)

    def step(self, state, cmd, t):
        (x, k) = state
        x, applied = self.inner.step(x, cmd, t)
        return (x, k + 1), applied

    def measure(self, state):
        x, k = state
        m = self.inner.measure(x)
        bad = jnp.isin(k, jnp.asarray(BAD_STEPS))
        return m._replace(p=jnp.where(bad, jnp.nan, m.p))

    def truth(self, state):
        return self.inner.measure(state[0])


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_a_nan_measurement_holds_the_last_command_and_is_flagged():
    for name in ("psta", "smc", "geometric", "mpc"):
        sc = load_scenario("hummingbird-circle", ["duration_s=2", "metrics_window_s=[0, 2]"])
        inner, x0 = make_plant(sc)
        plant = GlitchyPlant(inner)
        ctx = controller_context(sc)
        log = fly(sc, guarded(build_controller(name, ctx), ctx), plant=plant,
                      initial=(x0, jnp.asarray(0)))
        assert np.all(np.isfinite(log.cmd_thrust)) and np.all(np.isfinite(log.cmd_moment)), name
        held = np.flatnonzero(log.flags.astype(int) & FLAG_HELD)
        assert list(held) == list(BAD_STEPS), (name, held)
        for k in BAD_STEPS:
            assert log.cmd_thrust[k] == log.cmd_thrust[k - 1 if k - 1 not in BAD_STEPS else 49]
        assert run_status(log) == {"status": "ok", "reason": "", "stopped_at_s": None,
                                   "held_steps": 4}


def test_first_step_without_a_finite_measurement_sends_hover():
    sc = load_scenario("hummingbird-circle")
    ctx = controller_context(sc)
    ctrl = guarded(build_controller("psta", ctx), ctx)
    plant, x = make_plant(sc)
    meas = plant.measure(x)._replace(v=jnp.full(3, jnp.inf))
    state, cmd = jax.jit(ctrl.step)(ctrl.params, ctrl.state, meas, sc.trajectory(0.0))
    assert float(cmd.thrust) == float(sc.model.mass * sc.model.g)
    assert np.all(np.asarray(cmd.moment) == 0.0) and float(state.faults) == 1.0


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_divergence_stops_with_a_reason_and_keeps_the_data():
    # +20 % payload on the 1.07 thrust/weight vehicle cannot be held: it falls
    over = ["faults.payload.time_s=12", "abort_position_error_m=2", "duration_s=20",
            "initial.position_m=[1, 0, 0]"]
    sc = load_scenario("paper-circle", over)
    ctx = controller_context(sc)
    log = fly(sc, build_controller("psta", ctx))
    st = run_status(log)
    assert st["status"] == "diverged" and "abort bound" in st["reason"]
    assert 12.0 < st["stopped_at_s"] < 20.0
    assert len(log.t) == int(round(st["stopped_at_s"] / sc.dt)) + 1
    assert log.flags[-1] == FLAG_ERROR and np.all(log.flags[:-1] == 0)
    _, metrics = run_controllers(sc, ["psta"], show_progress=False)
    assert metrics["psta"]["status"] == "diverged"


def test_non_finite_state_is_a_stop_reason():
    sc = load_scenario("paper-circle", ["duration_s=1", "metrics_window_s=[0, 1]"])
    ctx = controller_context(sc)
    bad = sc.initial._replace(w=jnp.array([jnp.nan, 0.0, 0.0]))
    log = fly(sc, build_controller("psta", ctx), initial=bad)
    assert len(log.t) == 1 and log.flags[0] == FLAG_NONFINITE
    assert run_status(log)["reason"] == "non-finite state"


@pytest.mark.slow
def test_sigkill_never_leaves_a_truncated_file(tmp_path):
    """Kill ``psta run`` with SIGKILL at several moments; every file present is whole."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "psta.cli", "run", "paper-circle", "--controller", "psta",
           "--set", "duration_s=4", "--set", "metrics_window_s=[2, 4]", "--out", str(out)]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    done = subprocess.run(cmd, capture_output=True, timeout=300, env=env)
    assert done.returncode == 0
    reference = json.loads((out / "metrics.json").read_text())
    for delay in (1.0, 3.0, 6.0):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env=env)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        data = json.loads((out / "metrics.json").read_text())  # whole, old or new
        assert data["controllers"]["psta"]["pos_rmse_m"] == reference["controllers"]["psta"][
            "pos_rmse_m"]
        for f in (out / "psta" / "trajectory.csv", out / "psta" / "trajectory.tum"):
            lines = f.read_text().splitlines()
            assert len(lines) >= 400 and all(len(x.split(",")) == len(lines[-1].split(","))
                                             for x in lines[1:])
