"""Soak: one hour of simulated flight at 1 kHz, batched, with streaming metrics only.

A batch of hummingbirds (mass and inertia scaled 0.9-1.1) flies the
``hummingbird-circle`` reference for ``--hours`` hours at 1 kHz in one
compiled ``batch_rollout`` without a log (the metrics stream in the scan
carry, so memory does not depend on the duration).  Checks: no state ever
non-finite, ``R`` orthonormal to 1e-9 over the whole run, and the resident
memory sampled during the run stays flat (max - min reported).

Run:  .venv/bin/python benchmarks/soak.py [--hours 1] [--batch 16] [--smoke]
"""

from __future__ import annotations

import argparse
import resource
import threading
import time

import numpy as np

from psta._jax import configure_process
from psta.controllers.base import build_controller
from psta.experiments.assembly import controller_context
from psta.experiments.batches import fly_batch
from psta.scenarios.loader import load_scenario
from psta.sim.batch import vehicle_variants


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2**20


def soak(seconds: float, batch: int) -> dict:
    """Run the soak for ``seconds`` of simulated time; return its checks."""
    sc = load_scenario("hummingbird-circle", ["control_rate_hz=1000", "plant_substeps=1",
                                              f"duration_s={seconds:g}",
                                              f"metrics_window_s=[5, {seconds:g}]"])
    ctx = controller_context(sc)
    ctrl = build_controller("psta", ctx)
    scale = np.linspace(0.9, 1.1, batch)
    vehicles = vehicle_variants(sc.vehicle, mass_scale=scale, inertia_scale=scale[::-1])
    samples, stop = [], threading.Event()

    def sample():
        while not stop.is_set():
            samples.append(_rss_mb())
            time.sleep(0.5)

    thread = threading.Thread(target=sample, daemon=True)
    t0 = time.perf_counter()
    thread.start()
    res = fly_batch(sc, ctrl, vehicle=vehicles, log_every=None, backend="xla")  # the scan's memory
    stop.set()
    thread.join()
    wall = time.perf_counter() - t0
    m = res.metrics
    after_compile = samples[len(samples) // 4 :] or samples
    return {
        "simulated_s": seconds, "batch": batch, "steps": sc.n_steps, "wall_s": wall,
        "vehicle_steps_per_s": batch * sc.n_steps / wall,
        "all_finite": bool(np.all(m["finite"] == 1.0)),
        "orthonormality_error_max": float(np.max(m["orthonormality_error_max"])),
        "pos_rmse_m_max": float(np.max(m["pos_rmse_m"])),
        "rss_mb_min": min(after_compile), "rss_mb_max": max(after_compile),
    }


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--smoke", action="store_true", help="20 s of flight, batch 4 (CI)")
    args = ap.parse_args(argv)
    seconds, batch = (20.0, 4) if args.smoke else (3600.0 * args.hours, args.batch)
    r = soak(seconds, batch)
    print("| simulated | batch | steps | wall | vehicle-steps/s | all finite | max |R^T R - I| "
          "| max pos RMSE | RSS during run |")
    print("|---:|---:|---:|---:|---:|:---:|---:|---:|---:|")
    print(f"| {r['simulated_s']:g} s | {r['batch']} | {r['steps']} | {r['wall_s']:.1f} s | "
          f"{r['vehicle_steps_per_s']:.3g} | {'yes' if r['all_finite'] else 'NO'} | "
          f"{r['orthonormality_error_max']:.1e} | {r['pos_rmse_m_max'] * 1e3:.2f} mm | "
          f"{r['rss_mb_min']:.0f}-{r['rss_mb_max']:.0f} MB |")
    ok = r["all_finite"] and r["orthonormality_error_max"] < 1e-9
    print("\nsoak:", "PASS" if ok else "FAIL")


if __name__ == "__main__":
    main()
