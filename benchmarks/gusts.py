"""Gusts over realizations: the ``disturbance-gusts`` case with other seeds.

One seeded draw of gusts is one realization: where the gusts fall on the circle, how
strong each is and whether two overlap (overlapping gusts add) decide the peak as much
as the controller does.  Every controller named flies ``disturbance-gusts`` (the
hummingbird's 1 m circle at 0.2 Hz, gusts up to 3 N each, 0.5-2 s long, one every
2 s on average) with each seed, at 100 Hz and 1 kHz, and ``NAME + LC`` the same with
``latency_compensation`` (the predictor assumes the 20 ms budget; this case has no real
latency); the table gives the peak of ``|p - p_d|`` over the metrics window per seed, the
median and the largest, and the header the largest summed gust force in that window
(:func:`largest_force`).

Run:  .venv/bin/python benchmarks/gusts.py [--smoke] [--controllers a,b] [--seeds 1,2,...]
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

import docs_page
from psta._jax import configure_process
from psta.analysis.runs import run_controllers
from psta.scenarios import disturbances
from psta.scenarios.loader import load_scenario

SCENARIO = "disturbance-gusts"
RATES = {100: ["control_rate_hz=100", "plant_substeps=10"],
         1000: ["control_rate_hz=1000", "plant_substeps=1"]}
DEFAULT = "psta,psta + LC,psta-obs,psta-obs + LC,psta-indi,indi,pid"
LC = " + LC"


def _gusts(seed: int) -> str:
    return ("disturbance=[{kind='gusts', amplitude_N=3.0, mean_interval_s=2.0, "
            f"duration_s=[0.5, 2.0], seed={seed}}}]")


#: the external force of a disturbance at each of many times, one compiled program
_forces = jax.jit(jax.vmap(lambda d, t: disturbances.evaluate(d, t)[0], in_axes=(None, 0)))


def largest_force(scenario, step_s: float = 1e-3) -> float:
    """The largest ``|f_ext|`` of the scenario's disturbance over its metrics window, N
    (:func:`psta.scenarios.disturbances.evaluate` on a grid of ``step_s``)."""
    lo, hi = scenario.window_s
    f = _forces(scenario.disturbance, np.arange(lo, hi, step_s))
    return float(np.linalg.norm(np.asarray(f), axis=1).max())


def _mm(x: float) -> str:
    return "diverged" if np.isinf(x) else f"{x:.0f}"


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="short runs (CI)")
    ap.add_argument("--controllers", default=None, help=f"default: {DEFAULT}")
    ap.add_argument("--seeds", default="1,2,3,4,5,6,7,8",
                    help="gust seeds (the scenario file's and benchmarks/faults.py's is 1)")
    docs_page.add_argument(ap, "results/disturbance.md", "gusts")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    names = (args.controllers or ("psta" if args.smoke else DEFAULT)).split(",")
    seeds = [int(s) for s in args.seeds.split(",")][: 1 if args.smoke else None]
    rates = [100] if args.smoke else list(RATES)
    short = ["duration_s=6", "metrics_window_s=[5, 6]"] if args.smoke else []
    peaks: dict[tuple[str, int], list[float]] = {}
    forces = []
    for seed in seeds:
        for rate in rates:
            case = [_gusts(seed), *RATES[rate], *short]
            sc = load_scenario(SCENARIO, case)
            if rate == rates[0]:
                forces.append(largest_force(sc))
            for n in names:
                base = n.removesuffix(LC)
                run = sc if base == n else load_scenario(
                    SCENARIO, [*case, f"controllers.{base}.latency_compensation=true"])
                m = run_controllers(run, [base], show_progress=False)[1][base]
                ok = m["status"] == "ok"
                peaks.setdefault((n, rate), []).append(m["pos_max_m"] * 1e3 if ok else np.inf)
            print(f"seed {seed}, {rate} Hz: "
                  + ", ".join(f"{n} {peaks[(n, rate)][-1]:.0f} mm" for n in names), flush=True)
    head = " | ".join(f"seed {s} ({f:.1f} N)" for s, f in zip(seeds, forces, strict=True))
    lines = [f"Peak of |p - p_d| [mm] under gusts up to 3 N, per seed (in brackets: the largest "
             f"summed gust force in the metrics window); `{SCENARIO}` with the seed replaced. "
             f"Measured {docs_page.machine()}.", "",
             f"| controller | rate | {head} | median | largest |",
             "|---|---:|" + "---:|" * (len(seeds) + 2)]
    for (n, rate), p in peaks.items():
        cells = " | ".join(_mm(x) for x in p)
        lines.append(f"| {n} | {rate} Hz | {cells} | {_mm(np.median(p))} | {_mm(max(p))} |")
    print("\n".join(lines), flush=True)
    docs_page.publish(args.docs, "\n".join(lines))


if __name__ == "__main__":
    main()
