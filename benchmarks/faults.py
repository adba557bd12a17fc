"""Faults in flight: which controllers keep tracking, one fault at a time.

Base: ``hummingbird-circle`` (rigid hummingbird with rotors, 1 m circle at
0.2 Hz), metrics over [5, 15] s; each fault starts at or before 5 s.  A
controller "keeps tracking" when the run did not diverge and its maximum
``|p - p_d|`` over the window stays below BOUND_M.

Run:  .venv/bin/python benchmarks/faults.py [--smoke] [--controllers a,b]
"""

from __future__ import annotations

import argparse

import docs_page
from psta._jax import configure_process
from psta.analysis.runs import run_controllers
from psta.controllers.base import controller_names
from psta.scenarios.loader import load_scenario

BOUND_M = 0.10
FAULTS = {
    "none": [],
    "sensor noise (5 mm, 2 cm/s, 0.3 deg, 0.02 rad/s)": [
        "faults.position_noise_m=0.005", "faults.velocity_noise_m_s=0.02",
        "faults.attitude_noise_rad=0.005", "faults.rate_noise_rad_s=0.02"],
    "latency 2 steps (20 ms)": ["faults.latency_steps=2"],
    "rotor 0 at 70 % from 5 s": ["faults.rotor_loss.time_s=5", "faults.rotor_loss.rotor=0",
                                 "faults.rotor_loss.effectiveness=0.7"],
    "payload +20 % mass at 5 s": ["faults.payload.time_s=5", "faults.payload.mass_fraction=0.2"],
    "gusts up to 3 N": ["disturbance=[{kind='gusts', amplitude_N=3.0, mean_interval_s=2.0, "
                        "duration_s=[0.5, 2.0], seed=1}]"],
}


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="short runs (CI)")
    ap.add_argument("--controllers", default=None, help="default: all (smoke: psta, smc)")
    docs_page.add_argument(ap, "results/faults.md", "faults")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    default = "psta,smc" if args.smoke else ",".join(controller_names("hummingbird"))
    names = (args.controllers or default).split(",")
    short = ["duration_s=6", "metrics_window_s=[5, 6]"] if args.smoke else []
    lines = [f"Keeps tracking = no divergence and max |p - p_d| < {BOUND_M * 100:.0f} cm over "
             "the window.\n",
             "| fault | controller | pos RMSE [mm] | pos max [mm] | TV moment [N m/s] | "
             "keeps tracking |",
             "|---|---|---:|---:|---:|:---:|"]
    print("\n".join(lines), flush=True)
    for fault, over in FAULTS.items():
        sc = load_scenario("hummingbird-circle", [*over, *short])
        _, metrics = run_controllers(sc, names, show_progress=False)
        for n, m in metrics.items():
            if m["status"] != "ok":
                lines.append(f"| {fault} | {n} | - | - | - | no ({m['reason']}) |")
                print(lines[-1], flush=True)
                continue
            ok = "yes" if m["pos_max_m"] < BOUND_M else "no"
            lines.append(f"| {fault} | {n} | {m['pos_rmse_m'] * 1e3:.1f} | "
                         f"{m['pos_max_m'] * 1e3:.1f} | {m['tv_moment_Nm_per_s']:.2f} | {ok} |")
            print(lines[-1], flush=True)
    docs_page.publish(args.docs, "\n".join(lines))


if __name__ == "__main__":
    main()
