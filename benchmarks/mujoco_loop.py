"""The MuJoCo manipulator loop: native, split and generic loops, metrics side by side.

``manipulator-ellipse`` (13 s, arm moving from 8 s) per controller and control
rate, flown by the three loops of :func:`psta.sim.runner.rollout` in one process:

* ``native``: the whole flight one compiled ``lax.scan``, MuJoCo's steps a
  custom call inside it (:mod:`psta.vehicles.mujoco_ffi`), the default when its
  library builds;
* ``split``: one compiled call per control period (reference, measurement,
  controller, motor lag, set points, disturbance, log row), then the period's
  MuJoCo steps from Python (``native_loop = False``, and any plant with rotor drag);
* ``generic``: ``plant.step`` and the controller's step called one by one
  (:class:`psta.sim.runner.ProtocolOnly`), how every MuJoCo run went before.

Wall times include tracing and compilation.  The benchmark starts with empty
compilation and native-library caches of its own: the library build is timed
on its own line, each compiled loop's first run (``cold``) compiles, its
second (``warm``) reads the program back from JAX's persistent cache
(:func:`psta._jax.configure_process`), as any later run of that flight would.
The real-time factor is 13 s of flight over the wall time.  The physics is the
same: the metrics columns must agree (the test suite checks the logs to 1e-9).

Run:  .venv/bin/python benchmarks/mujoco_loop.py [--out FILE] [--smoke]
"""

from __future__ import annotations

import argparse
import atexit
import os
import shutil
import tempfile
import time
from pathlib import Path

import docs_page
from psta._jax import configure_process

CONTROLLERS = ("psta", "psta-obs", "geometric", "smc")
GOAL_RTF_1KHZ = 20.0


def _fly(sc, name, loop: str):
    """``(wall s, window RMSE mm, arm-moving max mm)`` of one flight by ``loop``."""
    from psta.analysis.metrics import tracking_metrics
    from psta.experiments.assembly import build_run, fly
    from psta.sim.runner import ProtocolOnly

    run = build_run(sc, name)
    run.plant.native_loop = loop == "native"
    plant = ProtocolOnly(run.plant) if loop == "generic" else run.plant
    t0 = time.perf_counter()
    log = fly(sc, run.guarded, plant, run.initial)
    wall = time.perf_counter() - t0
    window = tracking_metrics(log, sc.vehicle, sc.window_s)
    moving = tracking_metrics(log, sc.vehicle, sc.config["metrics_periods_s"]["arm_moving"])
    return wall, window["pos_rmse_m"] * 1e3, moving["pos_max_m"] * 1e3


LOOPS = ("generic", "split", "split", "native", "native")  # the second of each: warm


def rows(smoke: bool):
    from psta.scenarios.loader import load_scenario

    out = []
    for rate in (100, 1000):
        over = [f"control_rate_hz={rate}"]
        if smoke:
            over += ["duration_s=1", "metrics_window_s=[0.5, 1]",
                     "metrics_periods_s.arm_still=[0.5, 0.7]",
                     "metrics_periods_s.arm_moving=[0.7, 1]", "manipulator.start_s=0.5"]
        sc = load_scenario("manipulator-ellipse", over)
        flight = sc.config["duration_s"]
        for name in CONTROLLERS[:1] if smoke else CONTROLLERS:
            out.append((name, rate, flight, [_fly(sc, name, loop) for loop in LOOPS]))
    return out


def table(data, build_s: float) -> str:
    lines = ["| controller | rate | RMSE generic / split / native [mm] | arm-moving max "
             "generic / split / native [mm] | wall generic / split warm / native cold / "
             "native warm [s] | real-time factor generic / split warm / native cold / native "
             "warm |", "|---|---:|---:|---:|---:|---:|"]
    for name, rate, flight, (gen, _, split, cold, warm) in data:
        timed = (gen, split, cold, warm)
        lines.append(
            f"| {name} | {rate} Hz | {gen[1]:.3f} / {split[1]:.3f} / {warm[1]:.3f} | "
            f"{gen[2]:.3f} / {split[2]:.3f} / {warm[2]:.3f} | "
            + " / ".join(f"{x[0]:.2f}" for x in timed) + " | "
            + " / ".join(f"{flight / x[0]:.1f}" for x in timed) + " |")
    at_1k = [flight / runs[4][0] for _, rate, flight, runs in data if rate == 1000]
    worst = min(at_1k, default=float("nan"))
    lines += ["", f"Native library build (once per source and library versions): {build_s:.1f} "
              f"s.  Real-time factor at 1 kHz (native, warm): {min(at_1k):.1f} to "
              f"{max(at_1k):.1f} over the controllers; goal >= {GOAL_RTF_1KHZ:g}: "
              f"{'reached' if worst >= GOAL_RTF_1KHZ else 'not reached'} for "
              f"{sum(x >= GOAL_RTF_1KHZ for x in at_1k)} of {len(at_1k)}."]
    return "\n".join(lines)


def main(argv=None) -> None:
    for var, prefix in (("PSTA_JAX_CACHE", "psta-jax-cache-"),  # a cold start, removed at exit
                        ("PSTA_NATIVE_CACHE", "psta-native-")):
        os.environ[var] = tempfile.mkdtemp(prefix=prefix)
        atexit.register(shutil.rmtree, os.environ[var], True)
    configure_process()
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    ap.add_argument("--smoke", action="store_true", help="1 s flights, one controller (CI)")
    docs_page.add_argument(ap, "results/mujoco-loop.md", "mujoco-loop")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    from psta.vehicles import mujoco_ffi

    t0 = time.perf_counter()
    ok, why = mujoco_ffi.available()
    if not ok:
        raise SystemExit(f"mujoco_loop: the native loop is unavailable: {why}")
    build_s = time.perf_counter() - t0
    text = table(rows(args.smoke), build_s)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
