"""Trade-offs in one figure: force-step peak against real latency, and the noise cost.

Every controller that flies the hummingbird (the C cores and the OSQP ``mpc``
aside), at its defaults (20 ms latency budget), and PSTA, PSMC and PSTA-obs also
with ``latency_compensation`` (``+ LC``: the predictor assumes the 20 ms budget,
:mod:`psta.controllers.predictor`).  Left: the peak of ``|p - p_d|`` after a force
step of 40 % of the weight (``limits-force``'s diagonal direction, with an upward
component) while the real measurement latency (``faults.latency_steps``) goes
from 0 to 40 ms, at 100 Hz and 1 kHz (:func:`latency_compensation.step_response`).
Right: the sensor-noise cost of each estimator, the moment's total variation
while hovering with noise on every sensor (``benchmarks/disturbance.py``'s noise
row) and the budget's 20 ms of real latency.  A cell ``div.`` is a run that left
the abort bound or ended non-finite; ``*`` marks one whose error in the last
second is still above half its peak (not settled).

Run:  .venv/bin/python benchmarks/latency_tradeoff.py [--smoke] [--jobs 2] [--docs]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import time
from pathlib import Path

import numpy as np

import docs_page
from disturbance import NOISE
from latency_compensation import DIRECTIONS, step_response
from psta._jax import configure_process

LC = {"latency_compensation": True}
#: (label, controller, gain overrides)
VARIANTS = [("psta", "psta", None), ("psta + LC", "psta", LC),
            ("psta-obs", "psta-obs", None), ("psta-obs + LC", "psta-obs", LC),
            ("psmc", "psmc", None), ("psmc + LC", "psmc", LC),
            ("psta-indi", "psta-indi", None), ("indi", "indi", None),
            ("pid", "pid", None), ("geometric", "geometric", None)]
LATENCIES_MS = {100: (0, 10, 20, 30, 40), 1000: (0, 5, 10, 20, 30, 40)}
DURATION_S = 5.0  #: run length; the step acts at 1 s
NOISE_LATENCY_MS = 20  #: real latency of the noise-cost runs (the budget)
FIGURE = Path(__file__).resolve().parents[1] / "docs" / "results" / "latency-tradeoff.png"


def _step_cell(args) -> tuple:
    label, rate, ms = args
    _, name, gains = next(v for v in VARIANTS if v[0] == label)
    configure_process()
    return args, step_response(name, rate, ms, DIRECTIONS["diagonal up"], gains, DURATION_S)


def _noise_cell(label: str) -> tuple:
    from psta.analysis.metrics import tracking_metrics
    from psta.experiments.assembly import build_run
    from psta.scenarios.loader import load_scenario
    from psta.sim.runner import rollout

    configure_process()
    _, name, gains = next(v for v in VARIANTS if v[0] == label)
    sc = load_scenario("disturbance-step-down",
                       [*NOISE, f"faults.latency_steps={NOISE_LATENCY_MS // 10}"])
    run = build_run(sc, name, gains)
    log = rollout(run.flight, run.guarded, run.plant)
    if log.t[-1] < sc.window_s[1] - 2.0 * sc.dt:
        return label, float("nan"), float("nan")
    m = tracking_metrics(log, sc.vehicle, sc.window_s)
    return label, m["tv_moment_Nm_per_s"], m["pos_rmse_m"]


def _cell(peak: float, tail: float) -> str:
    if not np.isfinite(peak):
        return "div."
    return f"{peak * 1e3:.0f}" + ("*" if tail > 0.5 * peak else "")


def figure(steps: dict, noise: dict, labels, latencies: dict, path: Path) -> None:
    """Peak against latency per rate (log scale; a run that left the abort bound or ran past
    the top edge is an ``x`` on it) and the noise cost as bars; written atomically.  ``+ LC``
    is dashed and hatched in its controller's colour; each controller has its own marker
    and the later ones are drawn wider and below, so coinciding curves (PSMC and PSTA at
    their defaults) stay visible."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from psta.atomic import atomic_path

    bases = list(dict.fromkeys(lb.split(" + ")[0] for lb in labels))
    colors = {b: plt.get_cmap("tab10").colors[i % 10] for i, b in enumerate(bases)}
    markers = {b: "osD^vP*X<>"[i % 10] for i, b in enumerate(bases)}
    rates = list(latencies)
    fig, axes = plt.subplots(1, len(rates) + 1, figsize=(5.4 * len(rates) + 4.4, 6.2),
                             gridspec_kw={"width_ratios": [1.0] * len(rates) + [0.75]})
    top = 2000.0
    for ax, rate in zip(axes, rates, strict=False):  # the last axis: noise
        for i, lb in enumerate(labels):
            base = lb.split(" + ")[0]
            xs = latencies[rate]
            ys = [steps[(lb, rate, ms)][0] * 1e3 for ms in xs]
            shown = [min(y, top) if np.isfinite(y) else top for y in ys]
            ax.plot(xs, shown, "--" if "+ LC" in lb else "-", marker=markers[base],
                    ms=4 + 0.4 * i, mfc="none" if "+ LC" in lb else colors[base],
                    lw=1.3 + 0.25 * i, color=colors[base], label=lb, zorder=20 - i)
            off = [x for x, y in zip(xs, ys, strict=True) if not np.isfinite(y) or y >= top]
            ax.plot(off, [top] * len(off), "x", ms=11, mew=2, color=colors[base])
        ax.axvline(20, color="grey", lw=1, ls=":")
        ax.text(20.5, 12, "budget / assumed\n20 ms", fontsize=9, color="grey")
        for goal, txt in ((50, "goal psta-obs 5 cm"), (100, "goal psta 10 cm")):
            ax.axhline(goal, color="black", lw=0.8, ls="-.")
            ax.text(0, goal * 1.06, txt, fontsize=9)
        ax.set_yscale("log")
        ax.set_ylim(10, top * 1.4)
        ax.set_xlabel("real measurement latency [ms]", fontsize=10)
        ax.set_ylabel("peak |p - p_d| after a 40 %-weight step [mm]", fontsize=10)
        ax.set_title(f"{rate:g} Hz (x on the top edge: 2 m or more, or diverged)", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=(len(labels) + 1) // 2, fontsize=9,
               frameon=False)
    ax = axes[-1]
    ys = [noise[lb][0] for lb in labels]
    bars = ax.barh(range(len(labels)), ys, color=[colors[lb.split(" + ")[0]] for lb in labels],
                   edgecolor="black")
    for bar, lb in zip(bars, labels, strict=True):
        if "+ LC" in lb:
            bar.set_hatch("//")
            bar.set_facecolor("white")
            bar.set_edgecolor(colors[lb.split(" + ")[0]])
    for i, y in enumerate(ys):
        ax.text(y, i, f" {y:.1f}", va="center", fontsize=9)
    ax.set_yticks(range(len(labels)), labels, fontsize=9)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlim(right=max(ys) * 4)
    ax.set_xlabel("moment total variation [N m/s]", fontsize=10)
    ax.set_title(f"noise cost (hover, sensor noise)\n100 Hz, {NOISE_LATENCY_MS} ms latency",
                 fontsize=10)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def main(argv=None) -> None:
    configure_process()
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="one controller, one latency (CI)")
    ap.add_argument("--jobs", type=int, default=1, help="processes (each compiles its own)")
    ap.add_argument("--figure", type=Path, default=None,
                    help=f"PNG to write (default with --docs: {FIGURE})")
    docs_page.add_argument(ap, "results/latency-tradeoff.md", "latency-tradeoff")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    labels = [v[0] for v in VARIANTS]
    latencies = LATENCIES_MS
    if args.smoke:
        labels, latencies = ["psta + LC"], {100: (30,)}
    t0 = time.perf_counter()
    cells = [(lb, rate, ms) for rate, mss in latencies.items() for lb in labels for ms in mss]
    with concurrent.futures.ProcessPoolExecutor(args.jobs) as pool:
        noise_jobs = [pool.submit(_noise_cell, lb) for lb in labels]
        steps = dict(pool.map(_step_cell, cells))
        noise = {lb: (tv, rmse) for lb, tv, rmse in (j.result() for j in noise_jobs)}
    lines = []
    for rate, mss in latencies.items():
        lines += ["", f"Peak after the step [mm], {rate:g} Hz:", "",
                  "| controller | " + " | ".join(f"{ms} ms" for ms in mss) + " |",
                  "|---|" + "---:|" * len(mss)]
        lines += [f"| {lb} | " + " | ".join(_cell(*steps[(lb, rate, ms)]) for ms in mss) + " |"
                  for lb in labels]
    lines += ["", f"Noise cost, 100 Hz, {NOISE_LATENCY_MS} ms of real latency:", "",
              "| controller | moment TV [N m/s] | RMSE [mm] |", "|---|---:|---:|"]
    lines += [f"| {lb} | {noise[lb][0]:.2f} | {noise[lb][1] * 1e3:.1f} |" for lb in labels]
    text = (f"Measured {docs_page.machine()}; {time.perf_counter() - t0:.0f} s on "
            f"{args.jobs} process(es).\n" + "\n".join(lines))
    print(text, flush=True)
    path = args.figure or (FIGURE if args.docs else None)
    if path is not None:
        figure(steps, noise, labels, latencies, path)
        print(f"wrote {path}")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
