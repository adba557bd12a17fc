"""The Crazyflie 2.1: the firmware's own controllers against PSTA and PSTA-obs, the plant's fit.

Every controller on every ``crazyflie-*`` scenario (1 kHz, state-estimate noise; the
vehicle: :mod:`psta.crazyflie.params`):

* ``cf-pid``, ``cf-mellinger``, ``cf-lee``, ``cf-brescianini``: the firmware's C code
  through its Python bindings, at its rates, its default gains
  (:mod:`psta.crazyflie.controllers`);
* ``psta-c``, ``psta-obs-c``: psta's float32 C core (``firmware/core``) at 1 kHz,
  software in the loop (:mod:`psta.firmware.sil`);
* ``cf-oot-psta``, ``cf-oot-psta-obs``: the same core inside psta's out-of-tree app
  (``firmware/crazyflie``), built for the host and called as the stabilizer calls it: every
  1 kHz tick, with the firmware's structs and power distribution.

Cell: position RMSE over the scenario's metrics window [mm] and the flight status.  The
goal line compares PSTA-obs with half the best firmware controller's RMSE and PSTA with the
best.  ``--fit`` adds the plant's fit to the firmware's flight log
(:mod:`psta.crazyflie.flight_data`); ``--sizes`` builds psta's app and the firmware's stock
out-of-tree example into ``cf2.bin`` and compares flash and RAM (two firmware builds, about
70 s each on an idle 2-core machine).

Run:  .venv/bin/python benchmarks/crazyflie.py [--smoke] [--fit] [--sizes] [--docs]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import docs_page
from psta._jax import configure_process

SCENARIOS = ("crazyflie-hover", "crazyflie-figure8", "crazyflie-step", "crazyflie-wind")
FIRMWARE = ("cf-pid", "cf-mellinger", "cf-lee", "cf-brescianini")
PSTA = ("psta-c", "psta-obs-c", "cf-oot-psta", "cf-oot-psta-obs")
SMOKE = ["duration_s=0.5", "metrics_window_s=[0.25, 0.5]"]
SMOKE_STEP = ["disturbance.0.time_s=0.25"]  #: the step inside a smoke run


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    return (f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; {cpu}, "
            f"{os.cpu_count()} cores; `uptime`: {re.sub(r'^.*load', 'load', load)}")


def run_all(names, smoke: bool) -> dict:
    """``{(scenario, controller): metrics}``."""
    from psta.analysis.runs import run_controllers
    from psta.scenarios.loader import load_scenario

    out = {}
    for sc_name in SCENARIOS:
        extra = SMOKE_STEP if sc_name == "crazyflie-step" else []
        sc = load_scenario(sc_name, [*SMOKE, *extra] if smoke else [])
        for name in names:  # one at a time: cf-pid and cf-brescianini are firmware statics
            _, m = run_controllers(sc, [name], show_progress=False)
            out[sc_name, name] = m[name]
            print(f"{sc_name:18s} {name:16s} {m[name]['status']:12s} "
                  f"{1000 * m[name]['pos_rmse_m']:8.2f} mm", flush=True)
    return out


def results_table(res: dict, names) -> str:
    head = "| controller | " + " | ".join(SCENARIOS) + " |"
    rows = [head, "|" + "---|" * (len(SCENARIOS) + 1)]
    for name in names:
        cells = [f"{1000 * res[s, name]['pos_rmse_m']:.1f} ({res[s, name]['status']})"
                 for s in SCENARIOS]
        rows.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def goals(res: dict) -> str:
    lines = []
    for s in SCENARIOS:
        best = min((res[s, n]["pos_rmse_m"], n) for n in FIRMWARE
                   if np.isfinite(res[s, n]["pos_rmse_m"]))
        for obs, plain in (("psta-obs-c", "psta-c"), ("cf-oot-psta-obs", "cf-oot-psta")):
            o, p = res[s, obs]["pos_rmse_m"], res[s, plain]["pos_rmse_m"]
            ok = [res[s, n]["status"] == "ok" for n in (obs, plain)]
            lines.append(
                f"| {s} | `{best[1]}` {1000 * best[0]:.1f} | `{obs}` {1000 * o:.1f}: "
                f"{'yes' if o <= 0.5 * best[0] else 'no'} | `{plain}` {1000 * p:.1f}: "
                f"{'yes' if p <= best[0] else 'no'} | {'yes' if all(ok) else 'no'} |")
    head = ("| scenario | best firmware [mm] | PSTA-obs <= half of it | PSTA <= it | "
            "both ok |\n|---|---|---|---|---|")
    return head + "\n" + "\n".join(lines)


def fit_table() -> str:
    from psta.crazyflie import flight_data as fd
    from psta.crazyflie import params as cf

    log = fd.load()
    fitted = fd.fit_lag(log)
    rows = ["| motor time constant | axis | R^2 | RMS residual | gain measured / model |",
            "|---|---|---|---|---|"]
    for label, tau in ((f"preset {cf.MOTOR_TIME_CONSTANT_S * 1000:.0f} ms (fitted here: "
                        f"{fitted * 1000:.0f} ms)", cf.MOTOR_TIME_CONSTANT_S),
                       (f"drone_models 1/thrust_dyn_coef {1000 / cf.THRUST_DYN_COEF_1_S:.0f} "
                        "ms", 1.0 / cf.THRUST_DYN_COEF_1_S)):
        for axis, a, unit in zip(("roll", "pitch", "yaw", "vertical"), fd.check(log, tau),
                                 ("rad/s^2",) * 3 + ("m/s^2",), strict=True):
            rows.append(f"| {label} | {axis} | {a.r2:.2f} | {a.rms:.2f} {unit} | "
                        f"{a.gain:.2f} |")
    n = int(np.count_nonzero((log.commands[:, 0] > fd.AIRBORNE_THRUST) & log.valid))
    return (f"`tools/param_est/data_1901.csv`, {n} airborne samples at 500 Hz away from the "
            f"log's gaps, band {1:.0f}-{20:.0f} Hz.\n\n" + "\n".join(rows))


def sizes_table() -> str:
    from psta.crazyflie import oot
    from psta.crazyflie.firmware import writable_copy

    out = {}
    for label, app in (("psta out-of-tree app", None), ("firmware's stock out-of-tree example",
                        writable_copy() / "examples" / "app_out_of_tree_controller")):
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            out[label] = oot.size_report(oot.build_cf2(app=app, work=Path(tmp)))
        out[label]["s"] = time.perf_counter() - t0
    ours, stock = out.values()
    rows = ["| cf2.elf | flash [B] | RAM [B] | CCM [B] | build [s] |", "|---|---|---|---|---|"]
    for label, s in out.items():
        rows.append(f"| {label} | {s['flash']} | {s['ram']} | {s['ccm']} | {s['s']:.0f} |")
    rows.append(f"| difference | {ours['flash'] - stock['flash']:+d} | "
                f"{ours['ram'] - stock['ram']:+d} | {ours['ccm'] - stock['ccm']:+d} | |")
    return "\n".join(rows)


def main(argv=None) -> None:
    configure_process()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="0.5 s flights (CI)")
    ap.add_argument("--fit", action="store_true", help="also the plant's fit to the flight log")
    ap.add_argument("--sizes", action="store_true", help="also build both apps into cf2.bin")
    docs_page.add_argument(ap, "firmware/results.md", "crazyflie-results")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    names = FIRMWARE + PSTA
    t0 = time.perf_counter()
    res = run_all(names, args.smoke)
    parts = [f"Measured {machine()}; {time.perf_counter() - t0:.0f} s.",
             "Position RMSE over each scenario's metrics window [mm] (flight status):",
             results_table(res, names), "Goals:", goals(res)]
    if args.fit:
        parts += ["Plant against the firmware's flight log:", fit_table()]
    if args.sizes:
        parts += ["Flash and RAM (the firmware's `tools/make/size.py`):", sizes_table()]
    text = "\n\n".join(parts)
    print(f"\n{text}")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
