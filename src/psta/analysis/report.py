"""Run a scenario for several controllers and write every output of a run.

Layout of ``OUT``::

    metrics.json                 {"scenario", "window_s", "controllers": {NAME: {...}}}
    reference.tum                the reference poses (yaw-only attitude)
    NAME/trajectory.csv          every logged signal (see psta.analysis.export)
    NAME/trajectory.tum          the base's poses for evo
    fig4_tracking.png, fig5_3d.png, fig6_inputs.png          (rigid-body scenarios)
    fig8_3d.png, fig9_position.png, fig10_attitude.png, fig11_error.png   (manipulator)
    report.html                  everything above in one self-contained page (psta.analysis.html)

Every file is written atomically; ``metrics.json`` last, so its presence
means the run completed.  Each controller runs behind
:func:`psta.controllers.safety.guarded`; a run that diverges stops there
(:func:`psta.sim.runner.run_status`): its metrics say ``"status":
"diverged"`` and why (every other run has the flight status of
:func:`psta.sim.health.flight_status`: ``ok``, ``lost-track``,
``tilt-exceeded`` or ``flipped``), its NaN metrics are written as ``null``, and its data
up to that point is kept in the CSV and TUM files.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from psta._extras import extra_imports
from psta._jax import in_x64
from psta.analysis import export, figures, html
from psta.analysis.metrics import run_tilt_metrics, tracking_metrics
from psta.analysis.rpe import translation_rpe
from psta.atomic import write_json
from psta.scenarios.loader import Scenario
from psta.sim.assembly import build_run
from psta.sim.health import flight_status
from psta.sim.runner import RunLog, rollout, run_status

with extra_imports("psta's runs (psta run, run_controllers)"):
    import evo  # noqa: F401  (the RPE of every run, psta.analysis.rpe)
    from tqdm import tqdm


@in_x64
def run_controllers(scenario: Scenario, names: list[str], show_progress: bool = True,
                    out=None) -> tuple[dict[str, RunLog], dict[str, dict]]:
    """Roll out each named controller on ``scenario``: ``(logs, metrics)``.

    The TUM files are exported to ``out`` (a temporary directory when None)
    and evo's RPE is computed on them.
    """
    with tempfile.TemporaryDirectory() as tmp:
        return _run_controllers(scenario, names, show_progress, Path(out or tmp))


def _run_controllers(scenario, names, show_progress, out: Path):
    logs, metrics = {}, {}
    runs = {name: build_run(scenario, name) for name in names}  # bad gains fail before the bar
    bar = tqdm(total=scenario.n_steps * len(names), unit="step", disable=not show_progress,
               desc=scenario.name, leave=False)
    for name in names:
        run = runs[name]
        gains = run.controller.gains
        t0 = time.perf_counter()
        log = rollout(scenario, run.guarded, plant=run.plant, initial=run.initial,
                      progress=bar.update)
        wall = time.perf_counter() - t0
        status = run_status(log)
        health = flight_status(status, log, scenario.window_s,
                               scenario.config["tracking_bound_m"],
                               scenario.config["tilt_bound_deg"])
        status = {**status, **health}
        if health["status"] == "diverged" or log.t[-1] < scenario.window_s[0]:
            m = {"pos_rmse_m": float("nan"), "pos_max_m": float("nan"),
                 **run_tilt_metrics(log), **status}
            m["wall_s"], m["gains"] = wall, gains
            logs[name], metrics[name] = log, m
            continue
        m = {**tracking_metrics(log, scenario.vehicle, scenario.window_s),
             **run_tilt_metrics(log), **status}
        periods = scenario.config["metrics_periods_s"]
        if periods:
            m["periods"] = {k: tracking_metrics(log, scenario.vehicle, w)
                            for k, w in periods.items()}
        m["wall_s"] = wall
        m["gains"] = gains
        _add_rpe(scenario, log, m, out, name)
        logs[name], metrics[name] = log, m
    bar.close()
    return logs, metrics


def _add_rpe(scenario: Scenario, log: RunLog, m: dict, out: Path, name: str) -> None:
    """Export the TUM files of one run and add evo's position RPE (whole window, periods)."""
    ref_tum, est_tum = _write_tums(out, name, log)
    m.update(translation_rpe(ref_tum, est_tum, window=scenario.window_s))
    for period, w in scenario.config["metrics_periods_s"].items():
        m["periods"][period].update(translation_rpe(ref_tum, est_tum, window=w))


def _write_tums(out: Path, name: str, log: RunLog) -> tuple[Path, Path]:
    """``reference.tum`` and ``NAME/trajectory.tum`` of one run."""
    ref_tum, est_tum = out / "reference.tum", out / name / "trajectory.tum"
    export.write_tum(ref_tum, log.t, log.ref_p, export.reference_rotations(log.ref_yaw))
    export.write_tum(est_tum, log.t, log.p, log.R)
    return ref_tum, est_tum


@in_x64
def write_outputs(scenario: Scenario, logs: dict[str, RunLog], metrics: dict, out) -> Path:
    """Write trajectories, figures and ``metrics.json`` under ``out``."""
    out = Path(out)
    for name, log in logs.items():
        export.write_csv(out / name / "trajectory.csv", log)
        _write_tums(out, name, log)
    title = f"{scenario.name}: {', '.join(logs)}"
    ctx = figures.context_of(scenario)
    if scenario.config["plant"] == "manipulator":
        figures.fig_3d(logs, out / "fig8_3d.png", title, ctx)
        figures.fig_position(logs, out / "fig9_position.png", title, ctx)
        figures.fig_attitude(logs, out / "fig10_attitude.png", title, ctx)
        figures.fig_error(logs, out / "fig11_error.png", title, ctx)
    else:
        figures.fig_tracking(logs, out / "fig4_tracking.png", title, ctx)
        figures.fig_3d(logs, out / "fig5_3d.png", title, ctx)
        figures.fig_inputs(logs, out / "fig6_inputs.png", title, ctx)
    data = {
        "scenario": scenario.name,
        "window_s": list(scenario.window_s),
        "control_rate_hz": scenario.config["control_rate_hz"],
        "controllers": metrics,
    }
    write_json(out / "metrics.json", data)
    html.run_report(out, scenario.config, data)
    return out
