"""Flying at the limits: large-error recovery, latency, force steps and agile flight.

Every registered controller at its defaults (the scenario files' own settings
included) on the ``limits-*`` scenarios and on ``paper-circle``, with the
variants below: directions and magnitudes of the force, vehicles (the RotorS
hummingbird, a 1.2 kg variant of it with thrust/weight 2.0, the paper's
vehicle), rates (100 Hz and 1 kHz) and plants (rigid body, MuJoCo).

A run *passes* (``yes`` in the table) when its flight status
(:func:`psta.sim.health.flight_status`, with a tracking bound of 10 cm over
the metrics window) is ``ok`` and its moment command is saturated
(:func:`psta.sim.health.saturation`) in less than 5 % of the window.  Besides
the window's maximum of ``|p - p_d|`` the table shows, for the force steps,
the transient's peak after the step, and for the recoveries the overshoot:
how far the vehicle goes past its target along the initial error, and the
growth of the horizontal error beyond its initial value.

Run:  .venv/bin/python benchmarks/limits.py [--smoke] [--controllers a,b] [--details FILE]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import docs_page
from psta._jax import configure_process
from psta.analysis.runs import run_controllers
from psta.atomic import write_text
from psta.controllers.base import controller_names
from psta.scenarios.loader import load_scenario

BOUND_M = 0.10  #: tracking bound of the table, m
SAT_MAX = 0.05  #: largest share of the window with a saturated moment command
RATE_1K = ["control_rate_hz=1000", "plant_substeps=1"]
HEAVY = ["vehicle.mass_kg=1.2"]  #: thrust/weight 24 N / (1.2 kg g) = 2.0
W_HB = 0.4 * 0.731 * 9.81  #: N, 40 % of the hummingbird's weight
W_HEAVY = 0.4 * 1.2 * 9.81


def _force(direction, magnitude_N, time_s=3.0) -> str:
    d = np.asarray(direction, float)
    f = magnitude_N * d / np.linalg.norm(d)
    vals = ", ".join(f"{x:.4f}" for x in f)
    return (f"disturbance=[{{kind='step', target='force', time_s={time_s}, "
            f"value=[{vals}]}}]")


#: (class, case, scenario, overrides, the time a force step starts or None)
CASES = [
    ("recovery", "paper vehicle, 10 m above (paper-circle)", "paper-circle", [], None),
    ("recovery", "platform inertia, 10 m above", "paper-circle-platform", [], None),
    ("recovery", "hummingbird, 6 m offset", "limits-recovery", [], None),
    ("recovery", "hummingbird, 6 m offset, 1 kHz", "limits-recovery", RATE_1K, None),
    ("recovery", "1.2 kg hummingbird, 6 m offset", "limits-recovery", HEAVY, None),
    ("latency", "hummingbird, 20 ms", "limits-latency", [], None),
    ("latency", "hummingbird, 20 ms, 1 kHz", "limits-latency",
     [*RATE_1K, "faults.latency_steps=20"], None),
    ("latency", "hummingbird, 10 ms", "limits-latency", ["faults.latency_steps=1"], None),
    ("latency", "1.2 kg hummingbird, 20 ms", "limits-latency", HEAVY, None),
    ("latency", "MuJoCo hummingbird, 20 ms", "limits-mujoco", ["faults.latency_steps=2"], None),
    ("force", "40 % weight, diagonal up", "limits-force", [], 3.0),
    ("force", "40 % weight, straight up", "limits-force", [_force((0, 0, 1), W_HB)], 3.0),
    ("force", "40 % weight, straight down", "limits-force", [_force((0, 0, -1), W_HB)], 3.0),
    ("force", "40 % weight, along x", "limits-force", [_force((1, 0, 0), W_HB)], 3.0),
    ("force", "40 % weight, diagonal down", "limits-force", [_force((1, -1, -1), W_HB)], 3.0),
    ("force", "20 % weight, diagonal up", "limits-force", [_force((-1, 1, 1), W_HB / 2)], 3.0),
    ("force", "40 % weight, diagonal up, 1 kHz", "limits-force", RATE_1K, 3.0),
    ("force", "1.2 kg hummingbird, 40 % weight", "limits-force",
     [*HEAVY, _force((-1, 1, 1), W_HEAVY)], 3.0),
    ("force", "MuJoCo hummingbird, 40 % weight, up", "limits-mujoco",
     [_force((1, -1, 1), 0.4 * 0.931 * 9.81, 6.0), "metrics_window_s=[9, 15]"], 6.0),
    ("agile", "1 g circle (1 m, 0.5 Hz)", "limits-agile", [], None),
    ("agile", "1 g circle, 1 kHz", "limits-agile", RATE_1K, None),
    ("agile", "0.5 g circle (1 m, 0.35 Hz)", "limits-agile", ["trajectory.frequency_hz=0.354"],
     None),
    ("agile", "1.2 kg hummingbird, 1 g circle", "limits-agile", HEAVY, None),
    ("agile", "MuJoCo hummingbird, 1 g circle", "limits-mujoco",
     ["trajectory.frequency_hz=0.5"], None),
]

SMOKE = [("recovery", "hummingbird, 6 m offset", "limits-recovery",
          ["duration_s=2", "metrics_window_s=[1, 2]"], None),
         ("force", "40 % weight, diagonal up", "limits-force",
          ["duration_s=2", "metrics_window_s=[1.5, 2]", _force((-1, 1, 1), W_HB, 1.0)], 1.0)]


def transient(log, cls, step_s) -> dict:
    """Peak of ``|p - p_d|`` after a force step; overshoot and horizontal growth of a
    recovery, m; nothing for the other classes."""
    err = np.asarray(log.p) - np.asarray(log.ref_p)
    if step_s is not None:
        after = np.asarray(log.t) >= step_s
        return {"peak_m": float(np.linalg.norm(err[after], axis=1).max())}
    if cls != "recovery":
        return {}
    e0 = -err[0]
    n = np.linalg.norm(e0)
    past = float(max(0.0, (err @ (e0 / n)).max())) if n > 1e-9 else 0.0
    h = np.linalg.norm(err[:, :2], axis=1)
    return {"overshoot_m": past, "xy_growth_m": float(max(0.0, h.max() - h[0]))}


def run_cases(cases, names):
    rows = []
    for cls, case, source, over, step_s in cases:
        sc = load_scenario(source, [*over, f"tracking_bound_m={BOUND_M}"])
        t0 = time.perf_counter()
        logs, metrics = run_controllers(sc, names, show_progress=False)
        for n in names:
            m = metrics[n]
            extra = transient(logs[n], cls, step_s)
            sat = m.get("moment_saturated_fraction", float("nan"))
            ok = m["status"] == "ok" and sat < SAT_MAX
            rows.append(dict(cls=cls, case=case, controller=n, status=m["status"],
                             rmse=m["pos_rmse_m"], emax=m["pos_max_m"],
                             tilt=m.get("tilt_max_deg", float("nan")), sat=sat,
                             passes=ok, **extra))
        print(f"  {cls}: {case} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return rows


def _mm(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x * 1e3:.0f}"


def matrix(rows, names) -> str:
    """Cases x controllers: window max [mm] (and peak or overshoot), pass mark."""
    head = "| class | case | " + " | ".join(names) + " |"
    lines = [head, "|---|---|" + "---:|" * len(names)]
    by = {(r["case"], r["controller"]): r for r in rows}
    seen = []
    for r in rows:
        if (r["cls"], r["case"]) in seen:
            continue
        seen.append((r["cls"], r["case"]))
        cells = []
        for n in names:
            x = by[(r["case"], n)]
            note = ""
            if "peak_m" in x:
                note = f" / {_mm(x['peak_m'])}"
            elif x.get("overshoot_m", 0.0) > 0.005 or x.get("xy_growth_m", 0.0) > 0.005:
                note = f" / {_mm(max(x['overshoot_m'], x['xy_growth_m']))}"
            mark = "yes" if x["passes"] else f"no ({x['status']})" if x["status"] != "ok" \
                else "no (sat.)" if x["sat"] >= SAT_MAX else "no"
            cells.append(f"{_mm(x['emax'])}{note} {mark}")
        lines.append(f"| {r['cls']} | {r['case']} | " + " | ".join(cells) + " |")
    totals = [sum(by[(c, n)]["passes"] for _, c in seen) for n in names]
    lines.append("| | **passes** | " + " | ".join(f"**{t}/{len(seen)}**" for t in totals) + " |")
    return "\n".join(lines)


def details(rows) -> str:
    cols = ("class | case | controller | status | pos RMSE [mm] | pos max [mm] | peak after "
            "step [mm] | overshoot [mm] | xy growth [mm] | tilt max [deg] | moment sat. | passes")
    lines = [f"| {cols} |", "|" + "---|" * len(cols.split("|"))]
    for r in rows:
        lines.append(f"| {r['cls']} | {r['case']} | {r['controller']} | {r['status']} | "
                     f"{_mm(r['rmse'])} | {_mm(r['emax'])} | {_mm(r.get('peak_m'))} | "
                     f"{_mm(r.get('overshoot_m'))} | {_mm(r.get('xy_growth_m'))} | "
                     f"{r['tilt']:.0f} | {r['sat']:.3f} | {'yes' if r['passes'] else 'no'} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="two short cases (CI)")
    ap.add_argument("--controllers", default=None, help="default: all (smoke: psta, geometric)")
    ap.add_argument("--details", default=None, help="also write the per-run table here")
    docs_page.add_argument(ap, "results/limits.md", "limits-table")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    default = "psta,geometric" if args.smoke else ",".join(controller_names("hummingbird"))
    names = (args.controllers or default).split(",")
    order = [n for n in ("psta", "psta-obs", "psmc", "smc", "geometric", "pid", "mpc")
             if n in names] + [n for n in names if n not in
                               ("psta", "psta-obs", "psmc", "smc", "geometric", "pid", "mpc")]
    t0 = time.perf_counter()
    rows = run_cases(SMOKE if args.smoke else CASES, order)
    head = (f"Cell: max |p - p_d| over the window [mm] / force steps: peak after the step, "
          f"recoveries: overshoot or horizontal growth when above 5 mm; then passes "
          f"(status ok with a {BOUND_M * 100:.0f} cm bound, moment saturated < "
          f"{SAT_MAX * 100:.0f} % of the window).  {time.perf_counter() - t0:.0f} s.")
    text = f"{head}\n\n{matrix(rows, order)}"
    print(f"\n{text}")
    docs_page.publish(args.docs, text)
    if args.details:
        write_text(args.details, details(rows) + "\n")


if __name__ == "__main__":
    main()
