"""Where float32 is safe: the PSTA law and the cascade in single precision against float64.

Flight-controller FPUs are single precision.  Two studies, each run twice,
float64 and float32, same inputs:

* **The law** (:mod:`psta.laws.psta`, each scheme) on the double integrator
  of the law study (:mod:`psta.analysis.law_study`: a constant disturbance
  d = 2, target 1, 20 s), law and plant in float32 (parameters rounded,
  traced with JAX's 64-bit mode off): the steady output's peak-to-peak
  (chattering), the largest output and position differences.
* **The cascade** (:func:`psta.sim.runner.rollout_float32`: the JAX controller
  in float32 on the float64 plant, measurement and reference rounded on the way in, as a
  flight computer receives them), each formulation: tracking RMSE, the largest position
  difference and the moment total variation (chattering) over each scenario's window.

* **The goal** at the defaults, 100 Hz, 500 Hz and 1 kHz on hummingbird-circle,
  paper-circle and manipulator-ellipse, PSTA and PSTA-obs: moment TV at most 1.5x float64
  and tracking within 1 mm, for the two float32 controllers, the C core (``firmware/core``,
  :mod:`psta.firmware.sil`: ``psta-c`` and ``psta-obs-c``, software in the loop) and the
  JAX controller (``rollout_float32``), both on psta's float64 plants, the MuJoCo
  manipulator included; beside them the whole loop in float32 (``rollout_float32(...,
  whole_loop=True)``: plant and reference single precision too, rigid body only)
  (``--sil`` runs this study alone).

* **Speed**: the same compiled loop (``paper-circle``, PSTA, 1 kHz, 1 s,
  no metrics: the summed tracking error is the only output) vmapped over
  4096 start offsets, vehicle-steps per second in float64 and in float32,
  best of three, one thread.

Every float32 run happens in a process that traces no float64 controller
(``rollout_float32``'s docstring says why), the whole-loop runs in another one (no float64
plant either); the speed runs each have a process of their own.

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
RIGID = ("hummingbird-circle", "paper-circle")  #: the scenarios the whole loop can fly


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

    for scen in ("hummingbird-circle",) if smoke else ("hummingbird-circle", "paper-circle"):
        for rate in (100,) if smoke else (100, 1000):
            over = [f"control_rate_hz={rate}"]
            if smoke:
                over += ["duration_s=3", "metrics_window_s=[2, 3]"]
            yield scen, rate, load_scenario(scen, over)


def _cascade_log(sc, name, gains, single: bool, whole_loop: bool = False):
    from psta.experiments.assembly import build_run
    from psta.sim.runner import rollout, rollout_float32

    run = build_run(sc, name, gains)
    if single:
        log = rollout_float32(run.flight, run.guarded, run.plant, whole_loop=whole_loop)
    else:
        log = rollout(run.flight, run.guarded, run.plant)
    return {k: np.asarray(v) for k, v in log._asdict().items()}


def _goal_scenarios(smoke: bool, scenarios=SIL_SCENARIOS):
    """``(scenario name, rate, Scenario)`` of the goal study."""
    from psta.scenarios.loader import load_scenario

    for scen in scenarios[:1] if smoke else scenarios:
        for rate in SIL_RATES[:1] if smoke else SIL_RATES:
            over = [f"control_rate_hz={rate}"]
            if smoke:
                over += ["duration_s=3", "metrics_window_s=[2, 3]"]
            yield scen, rate, load_scenario(scen, over)


def _all_logs(smoke: bool, single: bool) -> dict:
    """Every log of the study in one precision: ``{key: {field: array}}`` (float32: the
    goal study's JAX controller too; the float64 side of that study is :func:`sil_table`'s)."""
    from psta.analysis.law_study import SCHEMES

    T = 2.0 if smoke else 20.0
    logs = {}
    for scheme in SCHEMES:
        for h in (1e-3, 1e-2):
            logs[f"law/{scheme}/{h}"] = _law_log(scheme, h, single, T)
    for scen, rate, sc in _scenarios(smoke):
        for i, (name, gains) in enumerate(CASES[:1] if smoke else CASES):
            logs[f"cascade/{scen}/{rate}/{i}"] = _cascade_log(sc, name, gains, single)
    if single:
        logs.update(_goal_logs(smoke))
    return logs


def _goal_logs(smoke: bool, whole_loop: bool = False) -> dict:
    """The goal study's float32 JAX logs (``whole_loop``: the rigid-body scenarios' whole
    loop in float32), ``{"goal/scenario/rate/name": {field: array}}``."""
    return {f"goal/{scen}/{rate}/{name}": _cascade_log(sc, name, {}, True, whole_loop)
            for scen, rate, sc in _goal_scenarios(smoke, RIGID if whole_loop else SIL_SCENARIOS)
            for name in SIL_NAMES}


PARTS = ("all", "goal", "whole")  #: what a float32 process logs (:func:`_float32_logs`)


def _float32_logs(smoke: bool, part: str = "all") -> dict:
    """Float32 logs from a process of their own (``rollout_float32``): ``part`` "all"
    (:func:`_all_logs`), "goal" (:func:`_goal_logs`) or "whole" (its whole loop)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "f32.npz"
        subprocess.run([sys.executable, __file__, "--float32-logs", str(out), "--part", part]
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


def _window_diff(a, b, window) -> float:
    """The largest ``|p_a - p_b|`` over the window, m (the shorter log's samples)."""
    w = (a.t >= window[0]) & (a.t <= window[1])
    n = min(len(a.t), len(b.t))
    return float(np.linalg.norm(a.p[:n] - b.p[:n], axis=1)[w[:n]].max())


def sil_table(smoke: bool, jax32: dict | None = None, whole: dict | None = None) -> str:
    """The goal study (module docstring): the float64 Python controller against the C core
    and the JAX controller in float32 (``jax32``, ``whole``: :func:`_goal_logs`' logs, by
    default from processes of their own)."""
    from psta.analysis.metrics import tracking_metrics
    from psta.experiments.assembly import build_run, fly
    from psta.sim.health import flight_status
    from psta.sim.runner import RunLog, run_status

    jax32 = _float32_logs(smoke, "goal") if jax32 is None else jax32
    whole = _float32_logs(smoke, "whole") if whole is None else whole
    out = ["| scenario | rate | controller | omega_d | pos RMSE float64 / C / JAX [mm] "
           "| max Δp C / JAX [mm] | TV moment float64 [N m/s] | TV ratio C / JAX "
           "| TV ratio, whole loop | status C / JAX |",
           "|---|---:|---|---|---:|---:|---:|---:|---:|---|"]
    for scen, rate, sc in _goal_scenarios(smoke):
        for name in SIL_NAMES:
            key = f"goal/{scen}/{rate}/{name}"
            ref, run = build_run(sc, name), build_run(sc, name + "-c")
            logs = [fly(sc, ref.guarded, ref.plant, ref.initial),
                    fly(sc, run.guarded, run.plant, run.initial), RunLog(**jax32[key])]
            m = [tracking_metrics(log, sc.vehicle, sc.window_s) for log in logs]
            tv = [x["tv_moment_Nm_per_s"] for x in m]
            c = run.controller.params.c
            how = ("analytic" if c.omega_d_analytic else "difference") + " of the " + (
                ("reference + estimate" if c.omega_d_include_estimate else "reference")
                if c.omega_d_from_reference else "command")
            if c.omega_d_alpha < 1.0:  # the rate filter's tau = dt (1/alpha - 1)
                how += f", filtered {c.dt * (1.0 / c.omega_d_alpha - 1.0) * 1e3:.0f} ms"
            dp = [_window_diff(logs[0], x, sc.window_s) * 1e3 for x in logs[1:]]
            status = [flight_status(run_status(x), x, sc.window_s, sc.config["tracking_bound_m"],
                                    sc.config["tilt_bound_deg"])["status"] for x in logs[1:]]
            if key in whole:
                w = tracking_metrics(RunLog(**whole[key]), sc.vehicle, sc.window_s)
                whole_tv = f"{w['tv_moment_Nm_per_s'] / tv[0]:.2f}x"
            else:
                whole_tv = "-"
            out.append(f"| {scen} | {rate} Hz | {name} | {how} | "
                       + " / ".join(f"{x['pos_rmse_m'] * 1e3:.3f}" for x in m)
                       + f" | {dp[0]:.3f} / {dp[1]:.3f} | {tv[0]:.4g} | "
                       f"{tv[1] / tv[0]:.2f}x / {tv[2] / tv[0]:.2f}x | {whole_tv} | "
                       f"{status[0]} / {status[1]} |")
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
    out += ["", "The cascade (the JAX controller in float32 on the float64 plant, in a process "
            "of its own):", "",
            "| scenario | rate | controller | pos RMSE float64 / float32 [mm] | max Δp [mm] | "
            "TV moment float64 / float32 [N m/s] | float32 status |",
            "|---|---:|---|---:|---:|---:|---|"]
    for scen, rate, sc in _scenarios(smoke):
        for i, (name, gains) in enumerate(CASES[:1] if smoke else CASES):
            key = f"cascade/{scen}/{rate}/{i}"
            logs = [RunLog(**x[key]) for x in (f64, f32)]
            m = [tracking_metrics(log, sc.vehicle, sc.window_s) for log in logs]
            dp = _window_diff(logs[0], logs[1], sc.window_s)
            status = flight_status(run_status(logs[1]), logs[1], sc.window_s,
                                   sc.config["tracking_bound_m"],
                                   sc.config["tilt_bound_deg"])["status"]
            label = name + "".join(f", {k} = {str(v).lower()}" for k, v in gains.items())
            out.append(f"| {scen} | {rate} Hz | {label} | {m[0]['pos_rmse_m'] * 1e3:.3f} / "
                       f"{m[1]['pos_rmse_m'] * 1e3:.3f} | {dp * 1e3:.3f} | "
                       f"{m[0]['tv_moment_Nm_per_s']:.4g} / {m[1]['tv_moment_Nm_per_s']:.4g} | "
                       f"{status} |")
    out += ["", "The goal at the defaults of each scenario: the float32 controllers, the C "
            "core (`firmware/core`, software in the loop) and the JAX controller, on the "
            "float64 plants; the whole loop in float32 (plant and reference too) beside them:",
            "", sil_table(smoke, f32, _float32_logs(smoke, "whole"))]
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
    ap.add_argument("--sil", action="store_true", help="only the goal study (printed)")
    ap.add_argument("--float32-logs", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--part", choices=PARTS, default="all", help=argparse.SUPPRESS)
    ap.add_argument("--batch-speed", choices=("float32", "float64"), help=argparse.SUPPRESS)
    docs_page.add_argument(ap, "results/float32.md", "float32")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    if args.batch_speed:  # a speed process: one number
        print(_batch_speed(args.batch_speed == "float32", args.smoke))
        return
    if args.float32_logs:  # a float32 process: its part's logs to an .npz
        logs = {"all": lambda: _all_logs(args.smoke, single=True),
                "goal": lambda: _goal_logs(args.smoke),
                "whole": lambda: _goal_logs(args.smoke, whole_loop=True)}[args.part]()
        np.savez(args.float32_logs, **{f"{case}|{field}": arr for case, fields in logs.items()
                                       for field, arr in fields.items()})
        return
    if args.sil:  # the goal study alone, not published
        sil_table(args.smoke)
        return
    text = tables(args.smoke)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
