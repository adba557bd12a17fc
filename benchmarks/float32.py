"""Where float32 is safe: the PSTA law and the cascade in single precision against float64.

Flight-controller FPUs are single precision.  Two studies, each run twice,
float64 and float32, same inputs:

* **The law** (:mod:`psta.laws.psta`, each scheme) on the double integrator
  of the law study (:mod:`psta.analysis.law_study`: a constant disturbance
  d = 2, target 1, 20 s), law and plant in float32 (parameters rounded,
  traced with JAX's 64-bit mode off): the steady output's peak-to-peak
  (chattering), the largest output and position differences.
* **The cascade** (``rollout(..., dtype="float32")``: the whole compiled loop,
  controller, reference and rigid-body plant, in float32): tracking RMSE, the
  largest position difference and the moment total variation (chattering)
  over each scenario's window.

Run:  .venv/bin/python benchmarks/float32.py [--out FILE] [--smoke]
"""

from __future__ import annotations

import argparse
import functools
import warnings
from pathlib import Path

import numpy as np

from psta._jax import configure_process

CASES = (("psta", {}), ("psta", {"angular_acceleration_ff": False}), ("psta-obs", {}),
         ("geometric", {}))


def law_rows(smoke: bool):
    from psta._jax import jax, jnp
    from psta.analysis.law_study import GAINS, steady_peak_to_peak
    from psta.laws.psta import SCHEMES, psta_init, psta_params, psta_step
    from psta.sim.channel import simulate_channel
    from psta.vehicles.double_integrator import Disturbance1D

    T = 2.0 if smoke else 20.0

    def run(scheme, h, single):
        p = psta_params(h=h, **GAINS)
        step = functools.partial(psta_step, scheme=scheme)
        dtype = np.float32 if single else np.float64
        with jax.enable_x64(not single), warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Explicitly requested dtype", UserWarning)
            pc = jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a, dtype)), p)
            sim = jax.jit(lambda q: simulate_channel(
                step, q, psta_init(q), h=h, n_steps=int(round(T / h)), target=1.0,
                H=GAINS["H"], dist=Disturbance1D(2.0)))
            log = sim(pc)
            assert log.u.dtype == dtype
            return jax.tree_util.tree_map(lambda a: np.asarray(a, np.float64), log)

    rows = []
    for scheme in SCHEMES:
        for h in (1e-3, 1e-2):
            a, b = run(scheme, h, False), run(scheme, h, True)
            rows.append((scheme, h, steady_peak_to_peak(a), steady_peak_to_peak(b),
                         float(np.abs(a.u - b.u).max()) / GAINS["F"],
                         float(np.abs(a.p - b.p).max())))
    return rows


def cascade_rows(smoke: bool):
    from psta.analysis.metrics import tracking_metrics
    from psta.scenarios.loader import load_scenario
    from psta.sim.assembly import build_run
    from psta.sim.health import flight_status
    from psta.sim.runner import rollout, run_status

    rows = []
    for scen in ("hummingbird-circle", "paper-circle"):
        for rate in (100, 1000):
            over = [f"control_rate_hz={rate}"]
            if smoke:
                over += ["duration_s=3", "metrics_window_s=[2, 3]"]
            sc = load_scenario(scen, over)
            for name, gains in CASES[:1] if smoke else CASES:
                run = build_run(sc, name, gains)
                logs = [rollout(sc, run.guarded, run.plant, run.initial, dtype=d)
                        for d in ("float64", "float32")]
                m = [tracking_metrics(log, sc.vehicle, sc.window_s) for log in logs]
                w = (logs[0].t >= sc.window_s[0]) & (logs[0].t <= sc.window_s[1])
                n = min(len(logs[0].t), len(logs[1].t))
                dp = float(np.abs(logs[0].p[:n] - logs[1].p[:n])[w[:n]].max())
                status = flight_status(run_status(logs[1]), logs[1], sc.window_s,
                                       sc.config["tracking_bound_m"],
                                       sc.config["tilt_bound_deg"])["status"]
                label = name + "".join(f", {k} = {str(v).lower()}" for k, v in gains.items())
                rows.append((scen, rate, label, m[0]["pos_rmse_m"], m[1]["pos_rmse_m"], dp,
                             m[0]["tv_moment_Nm_per_s"], m[1]["tv_moment_Nm_per_s"], status))
    return rows


def tables(smoke: bool) -> str:
    out = ["The law (double integrator, d = 2, F = 20; `Δu` and `Δp`: the largest absolute "
           "float32 - float64 differences):", "",
           "| scheme | h | steady peak-to-peak float64 / float32 | max Δu / F | max Δp [m] |",
           "|---|---:|---:|---:|---:|"]
    for scheme, h, pp64, pp32, du, dp in law_rows(smoke):
        out.append(f"| {scheme} | {h * 1e3:g} ms | {pp64:.1e} / {pp32:.1e} | {du:.1e} | "
                   f"{dp:.1e} |")
    out += ["", "The cascade (the whole loop in float32):", "",
            "| scenario | rate | controller | pos RMSE float64 / float32 [mm] | max Δp [mm] | "
            "TV moment float64 / float32 [N m/s] | float32 status |",
            "|---|---:|---|---:|---:|---:|---|"]
    for scen, rate, name, r64, r32, dp, tv64, tv32, status in cascade_rows(smoke):
        out.append(f"| {scen} | {rate} Hz | {name} | {r64 * 1e3:.3f} / {r32 * 1e3:.3f} | "
                   f"{dp * 1e3:.3f} | {tv64:.4g} / {tv32:.4g} | {status} |")
    return "\n".join(out)


def main(argv=None) -> None:
    configure_process()
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, help="also write the tables to this file")
    ap.add_argument("--smoke", action="store_true", help="short runs, one controller (CI)")
    args = ap.parse_args(argv)
    text = tables(args.smoke)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
