"""The metrics of several controllers flown on one scenario (``psta run``, the tables).

The flights are :func:`psta.experiments.runs.fly_controllers`'; here each
log gets the window metrics of :func:`psta.analysis.metrics.tracking_metrics`
(and per ``metrics_periods_s`` period), the whole run's tilt, its status, and
evo's RPE on its TUM files.  A diverged run (or one stopped before the
window) keeps NaN tracking metrics, written as ``null``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from psta._extras import extra_imports
from psta._jax import in_x64
from psta.analysis.metrics import run_tilt_metrics, tracking_metrics
from psta.analysis.report import write_tums
from psta.analysis.rpe import translation_rpes
from psta.experiments.runs import Flown, fly_controllers
from psta.scenarios.loader import Scenario
from psta.sim.runner import RunLog

with extra_imports("psta's runs (psta run, run_controllers)"):
    import evo  # noqa: F401  (the RPE of every run, psta.analysis.rpe)
    from tqdm import tqdm


@in_x64
def run_controllers(scenario: Scenario, names: list[str], show_progress: bool = True,
                    out=None) -> tuple[dict[str, RunLog], dict[str, dict]]:
    """Fly each named controller on ``scenario`` and measure it: ``(logs, metrics)``.

    The TUM files are exported to ``out`` (a temporary directory when None)
    and evo's RPE is computed on them.
    """
    bar = tqdm(total=scenario.n_steps * len(names), unit="step", disable=not show_progress,
               desc=scenario.name, leave=False)
    try:
        flown = fly_controllers(scenario, names, progress=bar.update)
    finally:
        bar.close()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(out or tmp)
        metrics = {name: run_metrics(scenario, f, folder, name) for name, f in flown.items()}
    return {name: f.log for name, f in flown.items()}, metrics


def run_metrics(scenario: Scenario, flown: Flown, out: Path, name: str) -> dict:
    """The metrics of one flight (module docstring); its TUM files go to ``out``."""
    log, status = flown.log, flown.status
    if status["status"] == "diverged" or log.t[-1] < scenario.window_s[0]:
        m = {"pos_rmse_m": float("nan"), "pos_max_m": float("nan"),
             **run_tilt_metrics(log), **status}
        m["wall_s"], m["loop"], m["gains"] = flown.wall_s, flown.loop, flown.gains
        return m
    m = {**tracking_metrics(log, scenario.vehicle, scenario.window_s),
         **run_tilt_metrics(log), **status}
    periods = scenario.config["metrics_periods_s"]
    if periods:
        m["periods"] = {k: tracking_metrics(log, scenario.vehicle, w)
                        for k, w in periods.items()}
    m["wall_s"], m["loop"], m["gains"] = flown.wall_s, flown.loop, flown.gains
    ref_tum, est_tum = write_tums(out, name, log)
    window, *each = translation_rpes(ref_tum, est_tum, [scenario.window_s, *periods.values()])
    m.update(window)
    for period, rpe in zip(periods, each, strict=True):
        m["periods"][period].update(rpe)
    return m
