"""Where float32 is safe: the PSTA law and the cascade in single precision against float64.

Flight-controller FPUs are single precision.  Two studies, each run twice,
float64 and float32, same inputs:

* **The law** (:mod:`psta.laws.psta`, each scheme) on the double integrator
  of the law study (:mod:`psta.analysis.law_study`: a constant disturbance
  d = 2, target 1, 20 s), law and plant in float32 (parameters rounded,
  traced with JAX's 64-bit mode off): the steady output's peak-to-peak
  (chattering), the largest output and position differences.
* **The cascade** (:func:`psta.sim.runner.rollout_float32`: the whole compiled
  loop, controller, reference and rigid-body plant, in float32): tracking
  RMSE, the largest position difference and the moment total variation
  (chattering) over each scenario's window.

* **The C core** (``firmware/core``, :mod:`psta.firmware.sil`: ``psta-c`` and
  ``psta-obs-c``, the float32 controller a flight computer runs, software in the loop on
  psta's float64 plants, the MuJoCo manipulator included) against the float64 Python
  controller at 100 Hz, 500 Hz and 1 kHz on hummingbird-circle, paper-circle and
  manipulator-ellipse at their defaults: the goal is moment TV at most 1.5x float64 and
  tracking within 1 mm (``--sil`` runs this study alone).

* **Speed**: the same compiled loop (``paper-circle``, PSTA, 1 kHz, 1 s,
  no metrics: the summed tracking error is the only output) vmapped over
  4096 start offsets, vehicle-steps per second in float64 and in float32,
  best of three, one thread.

Every float32 run happens in a second process that runs nothing in float64
(``rollout_float32``'s docstring says why); the speed runs each have a
process of their own.

Run:  .venv/bin/python benchmarks/float32.py [--out FILE] [--smoke] [--sil]
"""

from __future__ import annotations

import argparse
import functools
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import docs_page
from psta._jax import configure_process

CASES = (("psta", {}), ("psta", {"angular_acceleration_ff": False}),
         ("psta", {"omega_d_source": "reference", "omega_d_method": "analytic"}),
         ("psta", {"omega_d_source": "reference", "omega_d_method": "difference"}),
         ("psta", {"omega_d_filter_s": 0.0}), ("psta-obs", {}),
         ("psta-obs", {"omega_d_filter_s": 0.0}), ("psta-obs", {"omega_d_method": "analytic"}),
         ("geometric", {}),
         ("geometric", {"desired_rates": "analytic"}))
SIL_SCENARIOS = ("hummingbird-circle", "paper-circle", "manipulator-ellipse")
SIL_RATES = (100, 500, 1000)
SIL_NAMES = ("psta", "psta-obs")


def _law_log(scheme: str, h: float, single: bool, T: float):
    """The law study's closed loop, float64 or (64-bit mode off) float32, as float64 arrays."""
    from psta._jax import jax, jnp
    from psta.analysis.law_study import GAINS
    from psta.laws.psta import psta_init, psta_params, psta_step
    from psta.sim.channel import simulate_channel
    from psta.vehicles.double_integrator import Disturbance1D

    p = psta_params(h=h, **GAINS)
    step = functools.partial(psta_step, scheme=scheme)
    dtype = np.float32 if single else np.float64
    with jax.enable_x64(not single), warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Explicitly requested dtype", UserWarning)
        pc = jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a, dtype)), p)
        log = jax.jit(lambda q: simulate_channel(
            step, q, psta_init(q), h=h, n_steps=int(round(T / h)), target=1.0, H=GAINS["H"],
            dist=Disturbance1D(2.0)))(pc)
        assert log.u.dtype == dtype
        return {k: np.asarray(v, np.float64) for k, v in log._asdict().items()}


def _scenarios(smoke: bool):
    from psta.scenarios.loader import load_scenario

    for scen in ("hummingbird-circle", "paper-circle"):
        for rate in (100, 1000):
            over = [f"control_rate_hz={rate}"]
            if smoke:
                over += ["duration_s=3", "metrics_window_s=[2, 3]"]
            yield scen, rate, load_scenario(scen, over)


def _cascade_log(sc, name, gains, single: bool):
    from psta.experiments.assembly import build_run
    from psta.sim.runner import rollout, rollout_float32

    run = build_run(sc, name, gains)
    loop = rollout_float32 if single else rollout
    log = loop(run.flight, run.guarded, run.plant)
    return {k: np.asarray(v) for k, v in log._asdict().items()}


def _all_logs(smoke: bool, single: bool) -> dict:
    """Every log of the study in one precision: ``{key: {field: array}}``."""
    from psta.analysis.law_study import SCHEMES

    T = 2.0 if smoke else 20.0
    logs = {}
    for scheme in SCHEMES:
        for h in (1e-3, 1e-2):
            logs[f"law/{scheme}/{h}"] = _law_log(scheme, h, single, T)
    for scen, rate, sc in _scenarios(smoke):
        for i, (name, gains) in enumerate(CASES[:1] if smoke else CASES):
            logs[f"cascade/{scen}/{rate}/{i}"] = _cascade_log(sc, name, gains, single)
    return logs


def _float32_logs(smoke: bool) -> dict:
    """:func:`_all_logs` in float32, from a process of its own (``rollout_float32``)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "f32.npz"
        subprocess.run([sys.executable, __file__, "--float32-logs", str(out)]
                       + (["--smoke"] if smoke else []), check=True)
        data = np.load(out)
        logs: dict = {}
        for key in data.files:
            case, field = key.rsplit("|", 1)
            logs.setdefault(case, {})[field] = data[key]
    return logs


def _batch_speed(single: bool, smoke: bool) -> float:
    """Vehicle-steps per second of the bare batched loop (module docstring, "Speed")."""
    import jax
    import jax.numpy as jnp

    from psta.experiments.assembly import build_run
    from psta.experiments.speed import _scenario
    from psta.sim import runner

    B, n = (64, 100) if smoke else (4096, 1000)
    sc = _scenario(n)[0]
    run = build_run(sc, "psta")
    ctrl, x0 = run.guarded, run.initial
    real = np.float32 if single else np.float64
    cast = functools.partial(jax.tree_util.tree_map, lambda a: np.asarray(a, real)
                             if np.issubdtype(np.asarray(a).dtype, np.floating) else a)
    with jax.enable_x64(not single), warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Explicitly requested dtype", UserWarning)
        ctrl = ctrl._replace(params=cast(ctrl.params), state=cast(ctrl.state))
        x0 = cast(x0)
        body = runner._with_stop(runner._body(run.plant, ctrl, sc.trajectory, sc.dt), 100.0)

        def error_only(carry, k):
            carry, s = body(carry, k)
            return carry, jnp.sum(jnp.abs(s.p - s.ref_p))

        def fly(offset):
            start = ((x0._replace(p=x0.p + offset), ctrl.state), jnp.asarray(False))
            return jnp.sum(jax.lax.scan(error_only, start, jnp.arange(n))[1])

        offsets = np.random.default_rng(0).uniform(-0.5, 0.5, (B, 3)).astype(real)
        program = jax.jit(jax.vmap(fly))
        program(offsets).block_until_ready()
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            program(offsets).block_until_ready()
            best = min(best, time.perf_counter() - t0)
    return B * n / best


def _speed_in_process(single: bool, smoke: bool) -> float:
    res = subprocess.run([sys.executable, __file__, "--batch-speed",
                          "float32" if single else "float64"] + (["--smoke"] if smoke else []),
                         check=True, capture_output=True, text=True)
    return float(res.stdout.split()[-1])


def sil_table(smoke: bool) -> str:
    """The C core (float32) against the Python controller (float64), software in the loop."""
    from psta.analysis.metrics import tracking_metrics
    from psta.experiments.assembly import build_run, fly
    from psta.scenarios.loader import load_scenario
    from psta.sim.health import flight_status
    from psta.sim.runner import run_status

    out = ["| scenario | rate | controller | omega_d | pos RMSE float64 / C [mm] | max Δp [mm] "
           "| TV moment float64 / C [N m/s] | TV ratio | C status |",
           "|---|---:|---|---|---:|---:|---:|---:|---|"]
    for scen in SIL_SCENARIOS[:1] if smoke else SIL_SCENARIOS:
        for rate in SIL_RATES[::2] if smoke else SIL_RATES:
            over = [f"control_rate_hz={rate}"]
            if smoke:
                over += ["duration_s=3", "metrics_window_s=[2, 3]"]
            sc = load_scenario(scen, over)
            for name in SIL_NAMES:
                logs, metrics = [], []
                for n in (name, name + "-c"):
                    run = build_run(sc, n)
                    logs.append(fly(sc, run.guarded, run.plant, run.initial))
                    metrics.append(tracking_metrics(logs[-1], sc.vehicle, sc.window_s))
                c = run.controller.params.c
                how = ("analytic" if c.omega_d_analytic else "difference") + " of the " + (
                    ("reference + estimate" if c.omega_d_include_estimate else "reference")
                    if c.omega_d_from_reference else "command")
                if c.omega_d_alpha < 1.0:  # the rate filter's tau = dt (1/alpha - 1)
                    how += f", filtered {c.dt * (1.0 / c.omega_d_alpha - 1.0) * 1e3:.0f} ms"
                w = (logs[0].t >= sc.window_s[0]) & (logs[0].t <= sc.window_s[1])
                n_ = min(len(logs[0].t), len(logs[1].t))
                dp = float(np.linalg.norm(logs[0].p[:n_] - logs[1].p[:n_], axis=1)[w[:n_]].max())
                status = flight_status(run_status(logs[1]), logs[1], sc.window_s,
                                       sc.config["tracking_bound_m"],
                                       sc.config["tilt_bound_deg"])["status"]
                tv = [m["tv_moment_Nm_per_s"] for m in metrics]
                out.append(f"| {scen} | {rate} Hz | {name} | {how} | "
                           f"{metrics[0]['pos_rmse_m'] * 1e3:.3f} / "
                           f"{metrics[1]['pos_rmse_m'] * 1e3:.3f} | {dp * 1e3:.3f} | "
                           f"{tv[0]:.4g} / {tv[1]:.4g} | {tv[1] / tv[0]:.2f}x | {status} |")
                print(out[-1], flush=True)
    return "\n".join(out)


def tables(smoke: bool) -> str:
    from psta.analysis.law_study import GAINS
    from psta.analysis.metrics import tracking_metrics
    from psta.sim.health import flight_status
    from psta.sim.runner import RunLog, run_status

    f64, f32 = _all_logs(smoke, single=False), _float32_logs(smoke)
    out = ["The law (double integrator, d = 2, F = 20; `Δu` and `Δp`: the largest absolute "
           "float32 - float64 differences):", "",
           "| scheme | h | steady peak-to-peak float64 / float32 | max Δu / F | max Δp [m] |",
           "|---|---:|---:|---:|---:|"]
    for key in [k for k in f64 if k.startswith("law/")]:
        _, scheme, h = key.split("/")
        a, b = f64[key], f32[key]
        pp = [float(np.ptp(x["u"][int(0.75 * len(x["u"])):])) for x in (a, b)]
        out.append(f"| {scheme} | {float(h) * 1e3:g} ms | {pp[0]:.1e} / {pp[1]:.1e} | "
                   f"{np.abs(a['u'] - b['u']).max() / GAINS['F']:.1e} | "
                   f"{np.abs(a['p'] - b['p']).max():.1e} |")
    out += ["", "The cascade (the whole loop in float32, in a process of its own):", "",
            "| scenario | rate | controller | pos RMSE float64 / float32 [mm] | max Δp [mm] | "
            "TV moment float64 / float32 [N m/s] | float32 status |",
            "|---|---:|---|---:|---:|---:|---|"]
    for scen, rate, sc in _scenarios(smoke):
        for i, (name, gains) in enumerate(CASES[:1] if smoke else CASES):
            key = f"cascade/{scen}/{rate}/{i}"
            logs = [RunLog(**x[key]) for x in (f64, f32)]
            m = [tracking_metrics(log, sc.vehicle, sc.window_s) for log in logs]
            w = (logs[0].t >= sc.window_s[0]) & (logs[0].t <= sc.window_s[1])
            n = min(len(logs[0].t), len(logs[1].t))
            dp = float(np.abs(logs[0].p[:n] - logs[1].p[:n])[w[:n]].max())
            status = flight_status(run_status(logs[1]), logs[1], sc.window_s,
                                   sc.config["tracking_bound_m"],
                                   sc.config["tilt_bound_deg"])["status"]
            label = name + "".join(f", {k} = {str(v).lower()}" for k, v in gains.items())
            out.append(f"| {scen} | {rate} Hz | {label} | {m[0]['pos_rmse_m'] * 1e3:.3f} / "
                       f"{m[1]['pos_rmse_m'] * 1e3:.3f} | {dp * 1e3:.3f} | "
                       f"{m[0]['tv_moment_Nm_per_s']:.4g} / {m[1]['tv_moment_Nm_per_s']:.4g} | "
                       f"{status} |")
    out += ["", "The C core (`firmware/core`, float32, software in the loop on the float64 "
            "plants; defaults of each scenario):", "", sil_table(smoke)]
    speed = [_speed_in_process(single, smoke) for single in (False, True)]
    out += ["", "Speed (the bare batched loop, `paper-circle`, PSTA, 1 kHz, "
            f"{64 if smoke else 4096} vehicles, one thread, a process each):", "",
            "| precision | vehicle-steps/s |", "|---|---:|",
            f"| float64 | {speed[0]:.3g} |", f"| float32 | {speed[1]:.3g} "
            f"({speed[1] / speed[0]:.2f}x) |"]
    return "\n".join(out)


def main(argv=None) -> None:
    configure_process()
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, help="also write the tables to this file")
    ap.add_argument("--smoke", action="store_true", help="short runs, one controller (CI)")
    ap.add_argument("--sil", action="store_true", help="only the C core's study (printed)")
    ap.add_argument("--float32-logs", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--batch-speed", choices=("float32", "float64"), help=argparse.SUPPRESS)
    docs_page.add_argument(ap, "results/float32.md", "float32")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    if args.batch_speed:  # a speed process: one number
        print(_batch_speed(args.batch_speed == "float32", args.smoke))
        return
    if args.float32_logs:  # the float32 process: every log to an .npz
        logs = _all_logs(args.smoke, single=True)
        np.savez(args.float32_logs, **{f"{case}|{field}": arr for case, fields in logs.items()
                                       for field, arr in fields.items()})
        return
    if args.sil:  # the C core's study alone, not published
        sil_table(args.smoke)
        return
    text = tables(args.smoke)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
