"""Disturbance rejection: force steps, gusts, payload and rotor loss, and the noise cost.

Every controller at its defaults on the ``disturbance-*`` scenarios (force
steps of 40 % of the hummingbird's weight down, sideways and diagonal, at 100 Hz
and 1 kHz; a 30 % step on a 1.2 kg variant; +20 % payload; a rotor at 70 %;
gusts up to 3 N).  Each metrics window contains its event, so ``max |p - p_d|``
is the transient's peak.  The noise rows fly ``disturbance-step-down`` without the
step, with sensor noise on every sensor, the accelerometer's included, and report
the moment's total variation: what each estimator pays for its speed.

Run:  .venv/bin/python benchmarks/disturbance.py [--smoke] [--controllers a,b]
"""

from __future__ import annotations

import argparse

import docs_page
from psta._jax import configure_process
from psta.analysis.runs import run_controllers
from psta.controllers.base import controller_names
from psta.scenarios.loader import load_scenario

W_HB = 0.4 * 0.731 * 9.81  #: N, 40 % of the hummingbird's weight
NOISE = ["disturbance=[]", "faults.position_noise_m=0.005", "faults.velocity_noise_m_s=0.02",
         "faults.attitude_noise_rad=0.005", "faults.rate_noise_rad_s=0.02",
         "faults.accel_noise_m_s2=0.2", "faults.accel_bias_m_s2=[0.05, -0.05, 0.1]"]

#: (case, scenario, overrides)
CASES = [
    ("40 % step down, 100 Hz", "disturbance-step-down", []),
    ("40 % step down, 1 kHz", "disturbance-step-down", ["control_rate_hz=1000",
                                                       "plant_substeps=1"]),
    ("40 % step sideways, 1 kHz", "disturbance-step-side-1khz", []),
    ("40 % step sideways, 100 Hz", "disturbance-step-side-1khz", ["control_rate_hz=100",
                                                                 "plant_substeps=10"]),
    ("40 % step diagonal (up), 100 Hz", "disturbance-step-down", [
        "disturbance=[{kind='step', target='force', time_s=3.0, "
        f"value=[{-W_HB / 3 ** 0.5:.4f}, {W_HB / 3 ** 0.5:.4f}, {W_HB / 3 ** 0.5:.4f}]}}]"]),
    ("30 % step diagonal (down), 1.2 kg, 100 Hz", "disturbance-step-diagonal-heavy", []),
    ("+20 % payload, 1 kHz", "disturbance-payload", []),
    ("+20 % payload, 100 Hz", "disturbance-payload", ["control_rate_hz=100",
                                                      "plant_substeps=10"]),
    ("rotor at 70 %, 1 kHz", "disturbance-rotor", []),
    ("rotor at 70 %, 100 Hz", "disturbance-rotor", ["control_rate_hz=100", "plant_substeps=10"]),
    ("gusts up to 3 N, 100 Hz", "disturbance-gusts", []),
    ("gusts up to 3 N, 1 kHz", "disturbance-gusts", ["control_rate_hz=1000",
                                                     "plant_substeps=1"]),
    ("sensor noise (noise cost), 100 Hz", "disturbance-step-down", NOISE),
]


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="short runs (CI)")
    ap.add_argument("--controllers", default=None, help="default: all that fly the hummingbird")
    ap.add_argument("--cases", default=None, help="substring filter on the case names")
    docs_page.add_argument(ap, "results/disturbance.md", "disturbance")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    default = "psta,indi" if args.smoke else ",".join(controller_names("hummingbird"))
    names = (args.controllers or default).split(",")
    lines = ["| case | controller | max [mm] | RMSE [mm] | TV moment [N m/s] | status |",
             "|---|---|---:|---:|---:|---|"]
    print("\n".join(lines), flush=True)
    for case, scenario, over in CASES:
        if args.cases and args.cases not in case:
            continue
        short = ["duration_s=4", "metrics_window_s=[3, 4]"] if args.smoke else []
        sc = load_scenario(scenario, [*over, *short])
        _, metrics = run_controllers(sc, names, show_progress=False)
        for n, m in metrics.items():
            if m["status"] != "ok":
                lines.append(f"| {case} | {n} | - | - | - | {m['status']} ({m['reason']}) |")
            else:
                lines.append(f"| {case} | {n} | {m['pos_max_m'] * 1e3:.1f} | "
                             f"{m['pos_rmse_m'] * 1e3:.1f} | {m['tv_moment_Nm_per_s']:.2f} | ok |")
            print(lines[-1], flush=True)
        if args.smoke:
            break
    docs_page.publish(args.docs, "\n".join(lines))


if __name__ == "__main__":
    main()
