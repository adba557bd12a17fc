"""Latency compensation: peak after a 40 %-weight force step against the real latency.

PSTA and PSTA-obs on the rigid hummingbird (``limits-force``), at their defaults
without and with ``latency_compensation`` (the predictor assumes the default
20 ms budget, :mod:`psta.controllers.predictor`; with it the default gains follow
the latency it leaves, :func:`psta.controllers.design.uncompensated_latency`),
while the real measurement latency goes from 0 to 40 ms (0 to 2x the assumed
one), at 100 Hz and 1 kHz, for several step directions.  A cell is the peak of
``|p - p_d|`` after the step, in mm, ``without / with``; ``div.`` marks a run
that left the abort bound or ended non-finite.

Run:  .venv/bin/python benchmarks/latency_compensation.py [--smoke] [--docs]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import docs_page
from psta._jax import configure_process
from psta.experiments.assembly import build_run
from psta.scenarios.loader import load_scenario
from psta.sim.runner import rollout

W_HB = 0.4 * 0.731 * 9.81  #: N, 40 % of the hummingbird's weight
STEP_S = 1.0  #: time of the force step, s
LATENCIES_MS = (0, 10, 20, 30, 40)
DIRECTIONS = {"diagonal up": (-1, 1, 1), "down, sideways": (0, 1, -1), "along x": (1, 0, 0)}
RATES = {100: ("diagonal up", "down, sideways"), 1000: ("diagonal up",)}


def peak_after_step(name: str, rate_hz: int, latency_ms: int, direction, compensate: bool,
                    duration_s: float = 5.0) -> float:
    """Peak ``|p - p_d|`` after the step, m (``inf`` for a run that stopped early)."""
    return step_response(name, rate_hz, latency_ms, direction,
                         {"latency_compensation": compensate}, duration_s)[0]


def step_response(name: str, rate_hz: int, latency_ms: int, direction, gains: dict | None,
                  duration_s: float = 5.0) -> tuple[float, float]:
    """``(peak, tail)`` of ``|p - p_d|`` after the step and over the run's last second, m
    (both ``inf`` for a run that stopped early); ``gains`` override the defaults."""
    f = W_HB * np.asarray(direction, float) / np.linalg.norm(direction)
    over = [f"faults.latency_steps={round(latency_ms * rate_hz / 1000)}",
            f"duration_s={duration_s}", f"metrics_window_s=[{STEP_S}, {duration_s}]",
            f"disturbance=[{{kind='step', target='force', time_s={STEP_S}, "
            f"value=[{f[0]:.5f}, {f[1]:.5f}, {f[2]:.5f}]}}]"]
    if rate_hz != 100:
        over += [f"control_rate_hz={rate_hz}", "plant_substeps=1"]
    sc = load_scenario("limits-force", over)
    run = build_run(sc, name, gains)
    log = rollout(run.flight, run.guarded, run.plant)
    t = np.asarray(log.t)
    err = np.linalg.norm(np.asarray(log.p) - np.asarray(log.ref_p), axis=1)
    if t[-1] < duration_s - 2.0 * sc.dt or not np.all(np.isfinite(err)):
        return float("inf"), float("inf")
    return float(err[t >= STEP_S].max()), float(err[t >= t[-1] - 1.0].max())


def _mm(x: float) -> str:
    return "div." if not np.isfinite(x) else f"{x * 1e3:.0f}"


def table(names, rates, latencies, duration_s) -> str:
    head = ("| controller | rate | step direction | "
            + " | ".join(f"{ms} ms" for ms in latencies) + " |")
    lines = [head, "|---|---:|---|" + "---:|" * len(latencies)]
    for name in names:
        for rate, directions in rates.items():
            for d in directions:
                cells = []
                for ms in latencies:
                    pair = [peak_after_step(name, rate, ms, DIRECTIONS[d], c, duration_s)
                            for c in (False, True)]
                    cells.append(" / ".join(_mm(x) for x in pair))
                lines.append(f"| {name} | {rate} Hz | {d} | " + " | ".join(cells) + " |")
                print(lines[-1], flush=True)
    return "\n".join(lines)


def main(argv=None) -> None:
    configure_process()
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="one short row (CI)")
    ap.add_argument("--controllers", default="psta,psta-obs")
    docs_page.add_argument(ap, "results/latency-compensation.md", "latency-compensation")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    t0 = time.perf_counter()
    if args.smoke:
        body = table(["psta"], {100: ("diagonal up",)}, (0, 40), 2.0)
    else:
        body = table(args.controllers.split(","), RATES, LATENCIES_MS, 5.0)
    text = (f"Peak of |p - p_d| after a 40 %-weight force step [mm], without / with "
            f"latency compensation (assumed latency 20 ms), against the real latency; "
            f"rigid hummingbird (limits-force), defaults otherwise.  Measured "
            f"{docs_page.machine()}, {time.perf_counter() - t0:.0f} s.\n\n{body}")
    print(f"\n{text}")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
