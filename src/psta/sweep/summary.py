"""Summary of a sweep: per-controller statistics, a markdown table and a figure.

Statistics are over the rollouts that finished (every flight status of
:func:`psta.sim.health.classify`) with a finite value of the metric;
``failed`` rollouts have no metrics and are counted.  ``failures`` = every
rollout that is not ``ok``.  Percentiles: numpy's
linear interpolation.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from psta.analysis.html import summary_report
from psta.atomic import atomic_path, write_json, write_text

#: row statuses (psta.sim.health.STATUSES and a run that raised)
STATUSES = ("ok", "lost-track", "tilt-exceeded", "flipped", "diverged", "failed")

#: distinct errors of failed runs the summary lists per controller
MAX_ERRORS = 5

#: (column, label, unit, scale) of the summary
SUMMARY_METRICS = (
    ("pos_rmse_m", "pos RMSE", "mm", 1e3),
    ("pos_max_m", "pos max", "mm", 1e3),
    ("yaw_rmse_rad", "yaw RMSE", "rad", 1.0),
    ("tv_thrust_N_per_s", "TV thrust", "N/s", 1.0),
    ("tv_moment_Nm_per_s", "TV moment", "N m/s", 1.0),
    ("tilt_max_deg", "tilt max", "deg", 1.0),
)


def _columns(table) -> dict:
    return {name: table.column(name).to_pylist() for name in table.column_names}


def statistics(table, controllers: list[str]) -> dict:
    """``{controller: {"runs", "ok", "diverged", "failed", "failures", "errors", metric:
    {...}}}``; ``errors``: each error of the ``failed`` runs and how many ended with it, the
    most frequent first (then by message)."""
    cols = _columns(table)
    out = {}
    for name in controllers:
        idx = [i for i, c in enumerate(cols.get("controller", [])) if c == name]
        status = [cols["status"][i] for i in idx]
        entry = {"runs": len(idx), **{s: status.count(s) for s in STATUSES}}
        entry["failures"] = entry["runs"] - entry["ok"]
        errors = [cols["error"][i] or "" for i in idx if cols["status"][i] == "failed"]
        entry["errors"] = dict(sorted(Counter(errors).items(), key=lambda kv: (-kv[1], kv[0])))
        for metric, *_ in SUMMARY_METRICS:
            vals = np.asarray([cols[metric][i] for i in idx if cols["status"][i] != "failed"],
                              float)
            vals = vals[np.isfinite(vals)]
            entry[metric] = ({"n": int(vals.size), "median": float(np.median(vals)),
                              "p90": float(np.percentile(vals, 90)), "max": float(vals.max())}
                             if vals.size else {"n": 0, "median": None, "p90": None,
                                                "max": None})
        out[name] = entry
    return out


def _fmt(x, scale: float) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    v = x * scale
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"


def markdown(stats: dict, title: str = "") -> str:
    """Two tables: run counts per controller; median, p90 and max of each metric."""
    lines = [f"### {title}", ""] if title else []
    lines += ["| controller | runs | " + " | ".join(STATUSES) + " | failures |",
              "|---|---:|" + "---:|" * (len(STATUSES) + 1)]
    for name, e in stats.items():
        lines.append(f"| {name} | {e['runs']} | " + " | ".join(str(e[s]) for s in STATUSES)
                     + f" | {e['failures']} |")
    failed = []
    for name, e in stats.items():  # at most MAX_ERRORS of each, the most frequent
        ranked = list(e["errors"].items())
        failed += [f"- {name}, {n} failed: {error or '(no message)'}"
                   for error, n in ranked[:MAX_ERRORS]]
        if len(ranked) > MAX_ERRORS:
            rest = sum(n for _, n in ranked[MAX_ERRORS:])
            failed.append(f"- {name}, {rest} failed with {len(ranked) - MAX_ERRORS} other "
                          "errors (results.parquet's error column)")
    if failed:
        lines += ["", "Why runs failed:", "", *failed]
    lines += ["", "| controller | metric | median | p90 | max |", "|---|---|---:|---:|---:|"]
    for name, e in stats.items():
        for metric, label, unit, scale in SUMMARY_METRICS:
            s = e[metric]
            lines.append(f"| {name} | {label} [{unit}] | {_fmt(s['median'], scale)} | "
                         f"{_fmt(s['p90'], scale)} | {_fmt(s['max'], scale)} |")
    return "\n".join(lines) + "\n"


def _log_scale(ok: list[np.ndarray], other: list[np.ndarray]) -> bool:
    """Whether outliers stretch a linear axis: every value positive, and the largest above
    five times the median of the ``ok`` values (of all, without any) or more than 100 times
    the smallest."""
    allv = np.concatenate([*ok, *other])
    if allv.size == 0 or allv.min() <= 0:
        return False
    okv = np.concatenate(ok) if ok else np.zeros(0)
    typical = np.median(okv if okv.size else allv)
    return bool(allv.max() > 5 * typical or allv.max() / allv.min() > 100)


def figure(table, controllers: list[str], path, title: str = "") -> None:
    """Violin plots (box plots below 5 values) of each summary metric per controller.

    The distributions are of the ``ok`` rollouts; rollouts with another flight
    status are drawn apart as red crosses at their values, and the tick label
    counts them and the ``failed`` ones (no metrics).  An axis is logarithmic
    where outliers would stretch a linear one (:func:`_log_scale`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from psta.analysis.figures import COLORS, plain_log_y

    def _color(name, i):
        return COLORS.get(name, f"C{i}")

    cols = _columns(table)
    rows = list(zip(cols["controller"], cols["status"], strict=True))
    fig, axes = plt.subplots(2, 3, figsize=(12, 7.5))
    for ax, (metric, label, unit, scale) in zip(axes.ravel(), SUMMARY_METRICS, strict=True):
        ok, bad, ticks = [], [], []
        for name in controllers:
            vals = np.asarray(cols[metric], float) * scale
            mine = np.array([c == name for c, _ in rows])
            status = np.array([s for _, s in rows])
            finite = np.isfinite(vals)
            ok.append(vals[mine & (status == "ok") & finite])
            bad.append(vals[mine & (status != "ok") & (status != "failed") & finite])
            n_failed = int(np.sum(mine & (status == "failed")))
            extra = [f"{bad[-1].size} not ok"] if bad[-1].size else []
            extra += [f"{n_failed} failed"] if n_failed else []
            ticks.append(name + ("\n(" + ", ".join(extra) + ")" if extra else ""))
        shown = [d for d in ok + bad if d.size]
        if not shown:
            ax.set_title(f"{label} (no finite values)", y=1.0)
            continue
        pos = np.arange(1, len(controllers) + 1)
        filled = [(p, d) for p, d in zip(pos, ok, strict=True) if d.size]
        if filled and min(d.size for _, d in filled) >= 5:
            parts = ax.violinplot([d for _, d in filled], positions=[p for p, _ in filled],
                                  showmedians=True, showextrema=True)
            for body, (p, _) in zip(parts["bodies"], filled, strict=True):
                body.set_facecolor(_color(controllers[p - 1], p - 1))
                body.set_alpha(0.45)
        elif filled:
            ax.boxplot([d for _, d in filled], positions=[p for p, _ in filled])
        for i, (d, b) in enumerate(zip(ok, bad, strict=True)):
            jitter = (np.arange(d.size) % 7 - 3) * 0.02
            ax.plot(pos[i] + jitter, d, ".", ms=2.5, color=_color(controllers[i], i), alpha=0.6)
            ax.plot(pos[i] + 0.25 + (np.arange(b.size) % 5 - 2) * 0.02, b, "x", ms=4,
                    color="tab:red")
        ax.set_xticks(pos, ticks, fontsize=8)
        ax.set_xlim(0.4, len(controllers) + 0.7)
        log = _log_scale(ok, bad)
        if log:
            plain_log_y(ax)
        ax.set_title(f"{label} [{unit}]" + (" (log scale)" if log else ""), fontsize=10, y=1.0)
        ax.grid(alpha=0.3)
    fig.legend(handles=[Line2D([], [], color="0.3", marker=".", ls="", label="ok rollouts"),
                        Line2D([], [], color="tab:red", marker="x", ls="",
                               label="not ok (lost-track, tilt-exceeded, flipped, diverged)")],
               loc="lower center", ncol=2, fontsize=8)
    if title:
        fig.suptitle(title)
    # fixed margins: tight_layout would lay every text out once more before the drawing
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.14, top=0.9 if title else 0.95,
                        wspace=0.28, hspace=0.42)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def paths_line(report: dict) -> str:
    """``Loop (backend auto): native 128 rollouts``: the rollouts of a sweep's or tuning's
    ``report`` per loop path, and why any batch ran XLA's program instead of the native
    loop."""
    paths = ", ".join(f"{p} {n}" for p, n in report["paths"].items()) or "no"
    line = f"Loop (backend {report['backend']}): {paths} rollouts"
    if report.get("fallbacks"):
        line += "; XLA instead of the native loop: " + "; ".join(report["fallbacks"])
    return line


def write_summary(spec, table, out, report: dict) -> dict:
    """``results.parquet``, ``summary.md``, ``summary.png``, ``summary.json`` under ``out``."""
    import pyarrow.parquet as pq

    out = Path(out)
    with atomic_path(out / "results.parquet") as tmp:
        pq.write_table(table, tmp)
    stats = statistics(table, spec.controllers)
    title = f"{spec.name}: {spec.scenario_label}, {spec.samples} samples, seed {spec.seed}"
    md = markdown(stats, title)
    if report.get("paths") is not None:
        md += f"\n{paths_line(report)}\n"
    write_text(out / "summary.md", md)
    figure(table, spec.controllers, out / "summary.png", title)
    write_json(out / "summary.json", {**report, "statistics": stats})
    summary_report(out, f"psta sweep: {spec.name}", md, {"This run (summary.json)": report})
    return stats
