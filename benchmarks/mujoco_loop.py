"""The MuJoCo manipulator loop: the split loop against the generic one, metrics side by side.

``manipulator-ellipse`` (13 s, arm moving from 8 s) per controller and control
rate, flown twice in one process: by :func:`psta.sim.runner.rollout`'s split
loop (one compiled call per control period -- reference, measurement,
controller, motor lag, set points, disturbance, log row -- then the period's
MuJoCo steps) and by its generic loop (``plant.step`` and the controller's step
called one by one, :class:`psta.sim.runner.ProtocolOnly`), which is how every
MuJoCo run went before.  Wall times include tracing and compilation; the
benchmark starts with an empty persistent compilation cache of its own, so
``split`` compiles and ``split, warm`` (a second split run of the same flight)
reads the program back from JAX's persistent cache
(:func:`psta._jax.configure_process`), as any later run of that flight would.  The real-time factor
is 13 s of flight over the wall time.  The physics is the same: the metrics
columns must agree (the test suite checks the logs to 1e-9).

Run:  .venv/bin/python benchmarks/mujoco_loop.py [--out FILE] [--smoke]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from psta._jax import configure_process

CONTROLLERS = ("psta", "psta-obs", "geometric", "smc")
GOAL_RTF_1KHZ = 20.0


def _fly(sc, name, generic: bool):
    """``(wall s, window RMSE mm, arm-moving max mm)`` of one flight."""
    from psta.analysis.metrics import tracking_metrics
    from psta.sim.assembly import build_run
    from psta.sim.runner import ProtocolOnly, rollout

    run = build_run(sc, name)
    plant = ProtocolOnly(run.plant) if generic else run.plant
    t0 = time.perf_counter()
    log = rollout(sc, run.guarded, plant, run.initial)
    wall = time.perf_counter() - t0
    window = tracking_metrics(log, sc.vehicle, sc.window_s)
    moving = tracking_metrics(log, sc.vehicle, sc.config["metrics_periods_s"]["arm_moving"])
    return wall, window["pos_rmse_m"] * 1e3, moving["pos_max_m"] * 1e3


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
            gen = _fly(sc, name, generic=True)
            cold = _fly(sc, name, generic=False)
            warm = _fly(sc, name, generic=False)
            out.append((name, rate, flight, gen, cold, warm))
    return out


def table(data) -> str:
    lines = ["| controller | rate | RMSE generic / split [mm] | arm-moving max generic / split "
             "[mm] | wall generic / split / split, warm [s] | real-time factor generic / "
             "split / split, warm |", "|---|---:|---:|---:|---:|---:|"]
    for name, rate, flight, gen, cold, warm in data:
        rtf = [flight / x[0] for x in (gen, cold, warm)]
        lines.append(f"| {name} | {rate} Hz | {gen[1]:.3f} / {cold[1]:.3f} | {gen[2]:.3f} / "
                     f"{cold[2]:.3f} | {gen[0]:.2f} / {cold[0]:.2f} / {warm[0]:.2f} | "
                     f"{rtf[0]:.1f} / {rtf[1]:.1f} / {rtf[2]:.1f} |")
    best = max((flight / warm[0] for _, rate, flight, _, _, warm in data if rate == 1000),
               default=float("nan"))
    lines.append("")
    lines.append(f"Best real-time factor at 1 kHz (split, warm): {best:.1f}; goal >= "
                 f"{GOAL_RTF_1KHZ:g}: {'reached' if best >= GOAL_RTF_1KHZ else 'not reached'}.")
    return "\n".join(lines)


def main(argv=None) -> None:
    os.environ["PSTA_JAX_CACHE"] = tempfile.mkdtemp(prefix="psta-jax-cache-")  # cold start
    configure_process()
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    ap.add_argument("--smoke", action="store_true", help="1 s flights, one controller (CI)")
    args = ap.parse_args(argv)
    text = table(rows(args.smoke))
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
