"""The paper's numerical experiment: PSTA against the conventional SMC.

Both vehicles (``paper-circle``: J = 0.1 I; ``paper-circle-platform``: the
platform's true J with the controllers' model J = 0.1 I), 100 Hz and 1 kHz,
metrics over the scenario's window [10, 20] s.

Run:  .venv/bin/python benchmarks/paper_numerical.py [--smoke] [--controllers psta,smc]
"""

from __future__ import annotations

import argparse
import json

from psta.analysis.report import run_controllers
from psta.scenarios.loader import load_scenario

RATES = {"100 Hz": [], "1 kHz": ["control_rate_hz=1000", "plant_substeps=1"]}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="2 s runs (CI)")
    ap.add_argument("--controllers", default="psta,smc")
    args = ap.parse_args(argv)
    names = args.controllers.split(",")
    short = ["duration_s=2", "metrics_window_s=[1, 2]"] if args.smoke else []
    print("| scenario | rate | controller | pos RMSE [mm] | pos max [mm] | yaw RMSE [rad] "
          "| TV thrust [N/s] | TV moment [N m/s] | thrust sat. | RMSE / SMC |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    gains = {}
    for scenario in ("paper-circle", "paper-circle-platform"):
        for rate, over in RATES.items():
            sc = load_scenario(scenario, over + short)
            _, metrics = run_controllers(sc, names, show_progress=False)
            ref = metrics.get("smc", {}).get("pos_rmse_m")
            for n, m in metrics.items():
                ratio = f"{m['pos_rmse_m'] / ref:.2f}" if ref else "-"
                print(f"| {scenario} | {rate} | {n} | {m['pos_rmse_m'] * 1e3:.1f} | "
                      f"{m['pos_max_m'] * 1e3:.1f} | {m['yaw_rmse_rad']:.4f} | "
                      f"{m['tv_thrust_N_per_s']:.2f} | {m['tv_moment_Nm_per_s']:.3f} | "
                      f"{m['thrust_saturated_fraction']:.3f} | {ratio} |")
                gains[n] = m["gains"]
    print("\nGains used:\n")
    for n, g in gains.items():
        print(f"- `{n}`: `{json.dumps(g, separators=(',', ':'))}`")


if __name__ == "__main__":
    main()
