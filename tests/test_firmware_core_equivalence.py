"""The C core against psta's JAX controllers, open and closed loop.

Open loop: a closed-loop flight of the Python controller (float64) is recorded -- its
measurements and references -- and replayed step by step through the C core (float32),
the JAX controller in float64 and the JAX controller in float32 (gains as program
arguments, in a process of its own: :mod:`psta.firmware.replay`).  The C core is a float32
implementation, so the bound is float32's own: it differs from float64 by at most twice
what JAX's float32 controller does, plus 64 float32 ulps of the output's range.  (Measured,
C against float64, 3 s flights: hummingbird-circle with the analytic omega_d 3e-6 N and
2e-7 N m, JAX float32 alike; paper-circle, whose scenario differences the commanded attitude
twice (omega_d and its rate, J eps / dt^2 = 0.1 x 6e-8 / 1e-4 = 6e-5 N m per rounding) from
a saturated 10 m start, 3.5e-3 N m, JAX float32 3.5e-3 N m too.)

Closed loop: ``psta-c``, ``psmc-c`` and ``psta-obs-c`` fly psta's own plants (rigid body,
MuJoCo manipulator, 20 ms of measurement latency) through the runner: same status, position
RMSE within 2 % or 0.5 mm of the float64 flight.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.analysis.metrics import tracking_metrics
from psta.experiments.assembly import build_run, fly
from psta.firmware.replay import replay_c, replay_jax
from psta.scenarios.loader import load_scenario
from psta.sim.runner import run_status

EPS32 = float(np.finfo(np.float32).eps)
MANIP = ["metrics_periods_s.arm_still=[1, 2]", "metrics_periods_s.arm_moving=[2, 3]"]
#: short flights of each scenario: (scenario, --set overrides)
FLIGHTS = {
    "paper-circle": ["duration_s=3", "metrics_window_s=[1, 3]"],
    "hummingbird-circle": ["duration_s=3", "metrics_window_s=[1, 3]"],
    "limits-force": ["duration_s=4.5", "metrics_window_s=[3.5, 4.5]"],  # the step at 3 s
    "limits-latency": ["duration_s=3", "metrics_window_s=[1, 3]"],
    "manipulator-ellipse": ["duration_s=3", "metrics_window_s=[1, 3]", *MANIP],
}
NAMES = ("psta", "psmc", "psta-obs")
#: one controller per flight, varied (psmc differs from psta only where a law saturates)
PAIRS = (("paper-circle", "psta"), ("hummingbird-circle", "psmc"), ("limits-force", "psta-obs"),
         ("limits-latency", "psta"), ("manipulator-ellipse", "psta-obs"))


def _record(scenario: str, name: str, tmp_path) -> tuple:
    """The float64 flight of ``name``: ``(scenario, its inputs as a recording, path)``."""
    sc = load_scenario(scenario, FLIGHTS[scenario])
    run = build_run(sc, name)
    log = fly(sc, run.guarded, run.plant, run.initial)
    refs = jax.jit(jax.vmap(sc.trajectory))(jnp.asarray(log.t))
    rec = {"p": log.p, "v": log.v, "R": log.R, "w": log.w}
    rec |= {f"ref_{k}": np.asarray(getattr(refs, k)) for k in ("p", "v", "a", "j", "yaw",
                                                                "yaw_rate")}
    path = tmp_path / f"{scenario}-{name}.npz"
    np.savez(path, **rec)
    return sc, run, rec, str(path)


def _open_loop(cases, tmp_path) -> dict:
    """``{(scenario, name): (C, JAX64, JAX32)}`` command arrays over each recorded flight."""
    spec, out = [], {}
    for scenario, name in cases:
        sc, run, rec, path = _record(scenario, name, tmp_path)
        c = replay_c(build_run(sc, name + "-c").controller, rec).astype(np.float64)
        out[(scenario, name)] = [c, replay_jax(run.controller, rec)]
        spec.append({"scenario": scenario, "sets": FLIGHTS[scenario], "controller": name,
                     "inputs": path})
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    subprocess.run([sys.executable, "-m", "psta.firmware.replay", str(tmp_path / "spec.json"),
                    str(tmp_path / "f32.npz")], check=True, timeout=900,
                   env={**os.environ, "JAX_PLATFORMS": "cpu"})
    f32 = np.load(tmp_path / "f32.npz")
    for i, key in enumerate(cases):
        out[key].append(f32[f"case{i}"].astype(np.float64))
    return out


def _check(results: dict) -> None:
    for key, (c, j64, j32) in results.items():
        assert c.shape == j64.shape == j32.shape and np.all(np.isfinite(c)), key
        scale = np.abs(j64).max(axis=0)
        d_c, d_32 = np.abs(c - j64).max(axis=0), np.abs(j32 - j64).max(axis=0)
        assert np.all(d_c <= 2.0 * d_32 + 64 * EPS32 * scale), (key, d_c, d_32, scale)
        assert np.all(np.abs(c - j32).max(axis=0) <= 2.0 * d_32 + 64 * EPS32 * scale), key


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_open_loop_equals_jax_on_hummingbird_circle(tmp_path):
    """GIVEN a recorded hummingbird-circle flight of PSTA-obs (3 s, 100 Hz)
    WHEN the C core, JAX float64 and JAX float32 replay their inputs step by step
    THEN every output of the C core is within float32's own distance from float64 (module
    docstring), and within it of JAX's float32 controller."""
    _check(_open_loop([("hummingbird-circle", "psta-obs")], tmp_path))


@pytest.mark.slow
def test_open_loop_equals_jax_on_every_recorded_flight(tmp_path):
    """GIVEN recorded flights on paper-circle (PSTA, the 10 m start, saturated),
    hummingbird-circle (PSMC), the limits force step (PSTA-obs), 20 ms of latency (PSTA) and
    manipulator-ellipse (PSTA-obs, MuJoCo)
    WHEN the C core, JAX float64 and JAX float32 replay them
    THEN the bound of the module docstring holds for every output of every case."""
    _check(_open_loop(list(PAIRS), tmp_path))


def _closed_loop(scenario: str, name: str) -> None:
    sc = load_scenario(scenario, FLIGHTS[scenario])
    logs, rmse = [], []
    for n in (name, name + "-c"):
        run = build_run(sc, n)
        log = fly(sc, run.guarded, run.plant, run.initial)
        logs.append(log)
        rmse.append(tracking_metrics(log, sc.vehicle, sc.window_s)["pos_rmse_m"])
    assert run_status(logs[1]) == run_status(logs[0])
    assert abs(rmse[1] - rmse[0]) <= max(0.02 * rmse[0], 5e-4), (scenario, name, rmse)
    assert np.isfinite(logs[1].cmd_moment).all()


@pytest.mark.parametrize("name", ["psta", "psta-obs"])
def test_c_core_flies_hummingbird_circle_like_python(name):
    """GIVEN hummingbird-circle (3 s) WHEN the Python controller (float64) and its C core
    (float32, software in the loop) fly it THEN both end ok and the RMSE differs by at most
    2 % or 0.5 mm."""
    _closed_loop("hummingbird-circle", name)


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "name"), PAIRS)
def test_c_core_flies_every_scenario_like_python(scenario, name):
    """GIVEN each short flight of FLIGHTS (rigid body, manipulator, latency, a force step)
    with its controller of PAIRS WHEN the Python controller and its C core fly it THEN same
    status, RMSE within 2 % or 0.5 mm."""
    _closed_loop(scenario, name)


@pytest.mark.slow
def test_open_loop_equals_jax_with_the_rate_filter(tmp_path, monkeypatch):
    """GIVEN a recorded paper-circle flight of PSTA at 1 kHz (its scenario differences the
    commanded attitude, so omega_d and dw_d/dt come out of the rate filter, tau = 9 ms)
    WHEN the C core, JAX float64 and JAX float32 replay it
    THEN the bound of the module docstring holds (psta_rate_filter is rate_filter)."""
    monkeypatch.setitem(FLIGHTS, "paper-circle", ["duration_s=1.5", "metrics_window_s=[0.5, 1.5]",
                                                  "control_rate_hz=1000"])
    sc = load_scenario("paper-circle", FLIGHTS["paper-circle"])
    assert float(build_run(sc, "psta").controller.params.omega_d_alpha) < 0.2
    _check(_open_loop([("paper-circle", "psta")], tmp_path))
