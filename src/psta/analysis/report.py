"""Write every output of a run (the flights: :mod:`psta.experiments.runs`, their
metrics: :mod:`psta.analysis.runs`).

Layout of ``OUT``::

    metrics.json                 {"scenario", "window_s", "controllers": {NAME: {...}}}
    reference.tum                the reference poses (yaw-only attitude)
    NAME/trajectory.csv          every logged signal (see psta.analysis.export)
    NAME/trajectory.tum          the base's poses for evo
    fig4_tracking.png, fig5_3d.png, fig6_inputs.png          (rigid-body scenarios)
    fig8_3d.png, fig9_position.png, fig10_attitude.png, fig11_error.png   (manipulator)
    report.html                  everything above in one self-contained page (psta.analysis.html)

Every file is written atomically; ``metrics.json`` last, so its presence
means the run completed.  A run that diverged (its metrics say ``"status":
"diverged"`` and why) has its NaN metrics written as ``null``, and its data
up to the stop is kept in the CSV and TUM files.
"""

from __future__ import annotations

from pathlib import Path

from psta._jax import in_x64
from psta.analysis import export, figures, html
from psta.atomic import write_json
from psta.scenarios.loader import Scenario
from psta.sim.runner import RunLog


def write_tums(out: Path, name: str, log: RunLog) -> tuple[Path, Path]:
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
        write_tums(out, name, log)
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
