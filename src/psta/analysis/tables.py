"""Markdown tables of run metrics (benchmarks and README)."""

from __future__ import annotations

import json

from psta.analysis.report import run_controllers
from psta.scenarios.loader import load_scenario

RATES = {"100 Hz": [], "1 kHz": ["control_rate_hz=1000", "plant_substeps=1"]}

#: (header, function of one controller's metrics) -- the columns of :func:`comparison_table`
COLUMNS = {
    "pos RMSE [mm]": lambda m: f"{m['pos_rmse_m'] * 1e3:.1f}",
    "pos max [mm]": lambda m: f"{m['pos_max_m'] * 1e3:.1f}",
    "yaw RMSE [rad]": lambda m: f"{m['yaw_rmse_rad']:.4f}",
    "TV thrust [N/s]": lambda m: f"{m['tv_thrust_N_per_s']:.2f}",
    "TV moment [N m/s]": lambda m: f"{m['tv_moment_Nm_per_s']:.3f}",
    "thrust sat.": lambda m: f"{m['thrust_saturated_fraction']:.3f}",
}


def period_columns(period: str) -> dict:
    """Columns of the statistics of one named period (``metrics_periods_s``)."""
    return {
        f"max, {period} [mm]": lambda m: f"{m['periods'][period]['pos_max_m'] * 1e3:.1f}",
        f"RMSE, {period} [mm]": lambda m: f"{m['periods'][period]['pos_rmse_m'] * 1e3:.1f}",
        f"RPE RMSE, {period} [mm]":
            lambda m: f"{m['periods'][period]['rpe_trans_rmse_m'] * 1e3:.1f}",
    }


def comparison_table(scenarios, controllers, columns=None, extra=(), rates=RATES,
                     reference="smc") -> tuple[str, dict]:
    """Run every controller on every scenario and rate; ``(markdown, gains per controller)``.

    The last column is each controller's position RMSE divided by
    ``reference``'s on the same row group (when ``reference`` ran).
    """
    columns = columns or COLUMNS
    head = "| scenario | rate | controller | " + " | ".join(columns) + f" | RMSE / {reference} |"
    lines = [head, "|---|---|---|" + "---:|" * (len(columns) + 1)]
    gains = {}
    for scenario in scenarios:
        for rate, over in rates.items():
            sc = load_scenario(scenario, [*over, *extra])
            _, metrics = run_controllers(sc, list(controllers), show_progress=False)
            ref = metrics.get(reference, {}).get("pos_rmse_m")
            for n, m in metrics.items():
                ratio = f"{m['pos_rmse_m'] / ref:.2f}" if ref else "-"
                cells = " | ".join(f(m) for f in columns.values())
                lines.append(f"| {scenario} | {rate} | {n} | {cells} | {ratio} |")
                gains[n] = m["gains"]
    return "\n".join(lines), gains


def gains_markdown(gains: dict) -> str:
    """The gains used, one bullet per controller."""
    return "\n".join(f"- `{n}`: `{json.dumps(g, separators=(',', ':'))}`"
                     for n, g in gains.items())
