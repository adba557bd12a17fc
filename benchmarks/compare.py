"""Every registered controller on the paper's three scenarios, 100 Hz and 1 kHz: one table.

Scenarios ``paper-circle``, ``paper-circle-platform`` (Section IV) and
``manipulator-ellipse`` (Section V, MuJoCo), each at 100 Hz and at 1 kHz
(:data:`psta.analysis.tables.RATES`); metrics over each scenario's window
(:mod:`psta.analysis.metrics`), run by
:func:`psta.analysis.tables.comparison_table` (which calls
:func:`psta.analysis.runs.run_controllers`).

Gain sets (column "gain set"):

``default``
    the controller's own defaults for the vehicle (the design rule of
    ``psta.controllers.design``, or a published set on its own vehicle) with the
    scenario file's ``[controllers.NAME]`` table.
``published``
    the MPC's published mav_control_rw / Hentzen et al. 2019 gains (its defaults).
``tuned``
    ``benchmarks/tuned_gains.toml``, table ``[SCENARIO.CONTROLLER]``, applied as
    ``controllers.NAME`` overrides: chosen by ``benchmarks/tune_baselines.py``
    (one coordinate search over each controller's four main knobs -- PSTA's
    included, for a fair comparison -- minimising the
    100 Hz position RMSE on ``paper-circle`` -- also used on
    ``paper-circle-platform`` -- and on ``manipulator-ellipse``, rejecting gain
    sets with more than 3x the default's moment total variation, or that
    diverge or exceed 3x the default's moment total variation on the other
    vehicle variant at 100 Hz or 1 kHz).  The 1 kHz rows use the same gains.
``L=...``
    PSTA with the design rule's integral gain ``position.L = K B / 8``
    (``psta.controllers.cascade.psta_default_gains``) on the paper scenarios, whose
    files set the paper's ``L = 0``.

Columns: "status" is ``diverged`` when ``|p - p_d|`` exceeds 5 m in the
window or is not finite (:func:`psta.sim.health.diverged`), else ``ok``;
"max, arm_moving" is the error maximum while the arm moves (manipulator only).

Compute time per control step (2-core CPU, float64):

``step med / p99``
    the controller's own step alone (without the runner's safety guard,
    :func:`psta.controllers.safety.guarded`, which the closed-loop runs use).
    Jittable controllers: ``jax.jit(step)`` called from a Python loop, after
    warm-up, on the logged measurements and
    references of the run (on device), ``block_until_ready`` on every output,
    each call timed with ``perf_counter``; the first 5,000 steps (the step is
    branch-free, so its cost does not depend on the inputs).  This is
    dominated by JAX's per-call dispatch.  MPC: the whole ``mpc_step`` (its own
    ``solve_stats`` step timer) replayed on every logged step, since OSQP's
    work depends on the inputs.
``QP med / p99``
    MPC only: OSQP update + solve per step (``psta.controllers.mpc_stats.solve_stats``).
``loop / step``
    ``wall_s / n_steps`` of the closed-loop rollout (reference, controller,
    plant, logging).  With the rigid-body plant and a jittable controller it is
    one fused ``lax.scan`` and this *includes* its tracing and XLA compilation;
    otherwise (MPC, MuJoCo) it is the runner's Python loop.
``scan / step``
    rigid-body plant + jittable controller: the same fused loop
    (:func:`psta.sim.runner.loop_step` in ``lax.scan``) compiled ahead of time,
    best of 3 executions / ``n_steps`` (compilation excluded).

Run:  .venv/bin/python benchmarks/compare.py [--smoke] [--out FILE] [--gains]
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

import docs_page
from psta._jax import configure_process, jax, jnp
from psta.analysis.tables import COLUMNS, RATES, comparison_table, gain_overrides
from psta.atomic import write_text
from psta.controllers.base import ControllerContext, build_controller, controller_names
from psta.controllers.cascade import psta_default_gains
from psta.controllers.mpc_stats import solve_stats
from psta.core.types import Measurement, Reference
from psta.experiments.assembly import controller_context
from psta.experiments.plants import make_plant
from psta.sim.health import diverged
from psta.sim.runner import loop_step

HERE = Path(__file__).resolve().parent
TUNED = HERE / "tuned_gains.toml"
SCENARIOS = ("paper-circle", "paper-circle-platform", "manipulator-ellipse")
TUNED_BASELINES = ("psta", "smc", "geometric", "pid", "mpc")  #: with a "tuned" row
ORDER = ("psta", "psta-obs", "psmc", "smc", "geometric", "pid", "mpc")  #: row order
TIMED_STEPS = 5000  #: jittable controllers: steps timed from Python
SCAN_REPEATS = 3

SMOKE = {
    "scenarios": ("paper-circle", "manipulator-ellipse"),
    "rates": {"100 Hz": []},
    "controllers": ("psta", "smc", "mpc", "indi", "psta-c"),  # indi reads the accelerometer
    "extra": {
        "paper-circle": ["duration_s=1", "metrics_window_s=[0.5, 1]",
                         "initial.position_m=[1, 0, 0]"],
        "manipulator-ellipse": ["duration_s=1", "metrics_window_s=[0.5, 1]",
                                "metrics_periods_s={arm_moving=[0.75, 1]}",
                                "manipulator.start_s=0.75"],
    },
}


def load_tuned(path: Path = TUNED) -> dict:
    """``{scenario: {controller: overrides}}`` from ``tuned_gains.toml`` (empty if absent)."""
    return tomllib.loads(path.read_text()) if path.exists() else {}


def psta_L(scenario: str) -> float:
    """The design rule's position ``L = K B / 8`` on the scenario (its file may set the
    paper's 0)."""
    from psta.scenarios.loader import load_scenario

    pos = psta_default_gains(controller_context(load_scenario(scenario)))["position"]
    return float(pos["K"] * pos["B"] / 8.0)


def make_gain_sets(tuned: dict, smoke: bool = False):
    """``gain_sets(scenario, controller)`` for :func:`comparison_table` (module docstring)."""

    def gain_sets(scenario, name):
        first = "published" if name == "mpc" else "default"
        sets = [(first, [])]
        if name == "psta" and not smoke:
            L = psta_L(scenario)
            sets.append((f"L={L:g}", gain_overrides(name, {"position": {"L": L}})))
        if name in TUNED_BASELINES:
            over = tuned.get(scenario, {}).get(name)
            if over is not None:
                sets.append(("tuned", gain_overrides(name, over)))
        return sets

    return gain_sets


# --- compute time -------------------------------------------------------------------------

def _context(sc, plant) -> ControllerContext:
    return controller_context(sc, plant)


def _specific_force(sc, log) -> np.ndarray:
    """The accelerometer's reading at each logged step (the log has none), m/s^2, body:
    ``R^T (dv/dt + g e_z)`` with ``dv/dt`` the logged velocity's forward difference."""
    v, R, t = (np.asarray(x, float) for x in (log.v, log.R, log.t))
    acc = np.diff(v, axis=0) / np.diff(t)[:, None]
    acc = np.vstack([acc, acc[-1:]])  # the last step repeats the one before
    return np.einsum("kji,kj->ki", R, acc + np.array([0.0, 0.0, float(sc.model.g)]))


def _inputs(sc, log, n: int, on_device: bool):
    """The logged measurements (with :func:`_specific_force`, for the controllers that read
    the accelerometer) and the references of the first ``n`` steps."""
    t = jnp.asarray(log.t[:n])
    refs = jax.jit(jax.vmap(sc.trajectory))(t)
    refs = jax.tree_util.tree_map(np.asarray, refs)
    put = jax.device_put if on_device else (lambda x: x)
    f_sp = _specific_force(sc, log)
    meas = [Measurement(*(put(np.asarray(getattr(log, f)[k])) for f in ("p", "v", "R", "w")),
                        f_sp=put(f_sp[k])) for k in range(n)]
    ref = [Reference(*(put(np.asarray(getattr(refs, f)[k])) for f in Reference._fields))
           for k in range(n)]
    return meas, ref


def _time_jitted(ctrl, meas, ref) -> np.ndarray:
    return _time_calls(ctrl, meas, ref, jax.jit(ctrl.step))


def _time_calls(ctrl, meas, ref, step=None) -> np.ndarray:
    """Wall time of each of ``ctrl``'s steps over the logged inputs, s (``step``: the
    function called, default ``ctrl.step``), after 20 warm-up steps."""
    step = ctrl.step if step is None else step
    state = ctrl.state
    for k in range(min(20, len(meas))):  # warm-up (compilation, caches)
        state, cmd = step(ctrl.params, state, meas[k], ref[k])
        jax.block_until_ready((state, cmd))
    state, out = ctrl.state, np.empty(len(meas))
    clock = time.perf_counter
    for k in range(len(meas)):
        t0 = clock()
        state, cmd = step(ctrl.params, state, meas[k], ref[k])
        jax.block_until_ready((state, cmd))
        out[k] = clock() - t0
    return out


def _scan_seconds(sc, plant, x0, ctrl) -> float:
    body = functools.partial(loop_step, sc.trajectory, plant.measure, ctrl.step, ctrl.params,
                             plant.step, sc.dt)
    steps = jnp.arange(sc.n_steps)
    run = jax.jit(lambda carry: jax.lax.scan(body, carry, steps)[1])
    exe = run.lower((x0, ctrl.state)).compile()
    best = np.inf
    for _ in range(SCAN_REPEATS):
        t0 = time.perf_counter()
        jax.block_until_ready(exe((x0, ctrl.state)))
        best = min(best, time.perf_counter() - t0)
    return best


def add_timing(sc, name, log, m) -> None:
    """``augment`` hook: status and compute-time entries of one run (module docstring)."""
    m["status"] = "diverged" if diverged(m) else "ok"
    n = len(log.t)  # the runner stops a run that diverges beyond abort_position_error_m
    m["loop_us"] = m["wall_s"] / n * 1e6
    plant, x0 = make_plant(sc)
    ctrl = build_controller(name, _context(sc, plant), sc.gains(name))
    if ctrl.jittable:
        k = min(n, TIMED_STEPS)
        dts = _time_jitted(ctrl, *_inputs(sc, log, k, on_device=True))
        m["step_us"] = (float(np.median(dts)) * 1e6, float(np.percentile(dts, 99)) * 1e6)
        m["step_timed"] = k
        if plant.capabilities.jittable:
            m["scan_us"] = _scan_seconds(sc, plant, x0, ctrl) / sc.n_steps * 1e6
    elif not hasattr(ctrl.params, "stats"):  # a C core: its calls timed from Python
        k = min(n, TIMED_STEPS)
        dts = _time_calls(ctrl, *_inputs(sc, log, k, on_device=False))
        m["step_us"] = (float(np.median(dts)) * 1e6, float(np.percentile(dts, 99)) * 1e6)
        m["step_timed"] = k
    else:  # the MPC: replay every step through a fresh controller, read its own timers
        meas, ref = _inputs(sc, log, n, on_device=False)
        state = ctrl.state
        for k in range(n):
            state, _ = ctrl.step(ctrl.params, state, meas[k], ref[k])
        s = solve_stats(ctrl)
        m["step_us"] = (s["step_median_s"] * 1e6, s["step_p99_s"] * 1e6)
        m["qp_us"] = (s["solve_median_s"] * 1e6, s["solve_p99_s"] * 1e6)
        m["step_timed"] = s["steps"]
        m["mpc_fallbacks"] = s["fallbacks"]


def _pair(key):
    return lambda m: f"{m[key][0]:.0f} / {m[key][1]:.0f}" if key in m else "-"


def _one(key, fmt="{:.1f}"):
    return lambda m: fmt.format(m[key]) if key in m else "-"


def _arm_moving(m):
    p = m.get("periods", {}).get("arm_moving")
    return f"{p['pos_max_m'] * 1e3:.1f}" if p else "-"


def _safe(f):
    """A metric column that reads "-" when the run has no such metric (stopped early)."""

    def cell(m):
        try:
            return f(m)
        except KeyError:
            return "-"

    return cell


COLUMNS_COMPARE = {
    "status": lambda m: m["status"],
    **{k: _safe(COLUMNS[k]) for k in ("pos RMSE [mm]", "pos max [mm]")},
    "max, arm_moving [mm]": _safe(_arm_moving),
    **{k: _safe(COLUMNS[k]) for k in ("yaw RMSE [rad]", "TV thrust [N/s]",
                                      "TV moment [N m/s]", "thrust sat.")},
    "step med / p99 [µs]": _pair("step_us"),
    "QP med / p99 [µs]": _pair("qp_us"),
    "loop / step [µs]": _one("loop_us"),
    "scan / step [µs]": _one("scan_us", "{:.2f}"),
}


def compare(smoke: bool = False, controllers=None, tuned: dict | None = None):
    """``(markdown table, resolved gains of every row)``."""
    tuned = load_tuned() if tuned is None else tuned
    names = controllers or [n for n in ORDER if n in controller_names()]
    names += [n for n in controller_names("hummingbird") if n not in names and controllers is None]
    scenarios = SMOKE["scenarios"] if smoke else SCENARIOS
    rates = SMOKE["rates"] if smoke else RATES
    gain_sets = make_gain_sets(tuned, smoke)
    lines, gains = [], {}
    for scen in scenarios:
        extra = SMOKE["extra"][scen] if smoke else []
        table, g = comparison_table((scen,), names, columns=COLUMNS_COMPARE, extra=extra,
                                    rates=rates, reference=None, gain_sets=gain_sets,
                                    augment=add_timing)
        rows = table.splitlines()
        lines += rows if not lines else rows[2:]
        gains.update(g)
    return "\n".join(lines), gains


def tuned_markdown(tuned: dict, scenarios) -> str:
    """The tuned overrides, one bullet per scenario and controller."""
    return "\n".join(f"- `{s}` / `{c}`: `{json.dumps(o, separators=(',', ':'))}`"
                     for s in scenarios for c, o in tuned.get(s, {}).items())


def main(argv=None) -> int:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--smoke", action="store_true",
                    help="1 s runs, 100 Hz, psta/smc/mpc on two scenarios (CI)")
    ap.add_argument("--controllers", default=None, help="comma-separated (default: all)")
    ap.add_argument("--out", type=Path, default=None, help="also write the markdown here")
    ap.add_argument("--gains", action="store_true", help="also print every row's full gains")
    docs_page.add_argument(ap, "results/baselines.md", "compare")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    t0 = time.perf_counter()
    names = args.controllers.split(",") if args.controllers else (
        list(SMOKE["controllers"]) if args.smoke else None)
    tuned = load_tuned()
    table, gains = compare(args.smoke, names, tuned)
    scenarios = SMOKE["scenarios"] if args.smoke else SCENARIOS
    text = (f"{table}\n\nTuned gains (`benchmarks/tuned_gains.toml`, overrides of each "
            f"controller's defaults):\n\n{tuned_markdown(tuned, scenarios)}\n\n"
            f"Wall time of this comparison: {time.perf_counter() - t0:.0f} s.\n")
    if args.gains:
        from psta.analysis.tables import gains_markdown

        text += "\nGains of every row:\n\n" + gains_markdown(gains) + "\n"
    print(text, end="")
    if args.out:
        write_text(args.out, text)
    docs_page.publish(args.docs, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
