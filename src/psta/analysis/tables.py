"""Markdown tables of run metrics (benchmarks and the documentation's results pages)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable

from psta.analysis.runs import run_controllers
from psta.analysis.toml_out import toml_value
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


def gain_overrides(controller: str, gains: dict) -> list[str]:
    """``--set`` strings ``controllers.NAME.a.b=value`` for a nested dict of gain overrides.

    ``None`` values are left out (they mean "the default" in every schema).
    """
    out = []

    def walk(prefix, node):
        for k, v in node.items():
            if isinstance(v, dict):
                walk(f"{prefix}.{k}", v)
            elif v is not None:
                out.append(f"{prefix}.{k}={toml_value(v)}")

    walk(f"controllers.{controller}", gains)
    return out


GainSets = Callable[[str, str], Iterable[tuple[str, list[str]]]]


def comparison_table(scenarios, controllers, columns=None, extra=(), rates=RATES,
                     reference="smc", gain_sets: GainSets | None = None,
                     augment=None) -> tuple[str, dict]:
    """Run every controller on every scenario and rate; ``(markdown, gains per controller)``.

    The last column is each controller's position RMSE divided by
    ``reference``'s on the same row group (when ``reference`` ran; no such
    column when ``reference`` is None).

    ``gain_sets(scenario, controller)`` (optional) yields ``(label, overrides)``
    pairs, ``overrides`` being ``--set`` strings (e.g. :func:`gain_overrides`)
    applied after the rate's and ``extra``; each pair is one row, and a
    "gain set" column follows "controller".  The ratio then uses
    ``reference``'s first gain set, and the gains are keyed
    ``"NAME [label] on SCENARIO"``.  ``augment(scenario, name, log, metrics)``
    (optional) is called for every run before its row is written, e.g. to
    add entries that ``columns`` read.
    """
    columns = columns or COLUMNS
    label_head = "gain set | " if gain_sets else ""
    ratio_head = f" RMSE / {reference} |" if reference else ""
    head = f"| scenario | rate | controller | {label_head}" + " | ".join(columns) + \
        f" |{ratio_head}"
    n_left = 4 if gain_sets else 3
    lines = [head, "|" + "---|" * n_left + "---:|" * (len(columns) + bool(reference))]
    gains = {}
    for scenario in scenarios:
        for rate, over in rates.items():
            rows = []  # (controller, label, metrics)
            if gain_sets is None:
                sc = load_scenario(scenario, [*over, *extra])
                logs, metrics = run_controllers(sc, list(controllers), show_progress=False)
                for n, m in metrics.items():
                    if augment:
                        augment(sc, n, logs[n], m)
                    rows.append((n, None, m))
                    gains[n] = m["gains"]
            else:
                for n in controllers:
                    for label, sets in gain_sets(scenario, n):
                        sc = load_scenario(scenario, [*over, *extra, *sets])
                        logs, metrics = run_controllers(sc, [n], show_progress=False)
                        if augment:
                            augment(sc, n, logs[n], metrics[n])
                        rows.append((n, label, metrics[n]))
                        gains[f"{n} [{label}] on {scenario}"] = metrics[n]["gains"]
            ref = next((m["pos_rmse_m"] for n, _, m in rows if n == reference), None)
            for n, label, m in rows:
                cells = " | ".join(f(m) for f in columns.values())
                lab = f" {label} |" if gain_sets else ""
                ratio = ""
                if reference:
                    ratio = f" {m['pos_rmse_m'] / ref:.2f} |" if ref else " - |"
                lines.append(f"| {scenario} | {rate} | {n} |{lab} {cells} |{ratio}")
    return "\n".join(lines), gains


def gains_markdown(gains: dict) -> str:
    """The gains used, one bullet per controller."""
    return "\n".join(f"- `{n}`: `{json.dumps(g, separators=(',', ':'))}`"
                     for n, g in gains.items())
