"""Figures in the layout of the paper's Figs. 4-6 (numerical) and 8-11 (manipulator).

Every figure overlays the controllers of one scenario; the reference is a
dashed black line.  Every time plot shades the metrics window and marks the
scenario's events (a force step, a fault, the arm starting to move) with a
dotted line, both in the legend.  Fig. 6 draws the commanded input (solid)
and the applied one (thin, dashed) with the vehicle's limits (grey); its
axes show the window's range and the limits, and a start-up transient that
leaves them is stated in the panel rather than squashing the rest.  3-D
plots have equal scales.  Figures are written atomically as PNG.
"""

from __future__ import annotations

from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from psta.atomic import atomic_path
from psta.geometry import so3
from psta.sim.runner import RunLog

COLORS = {"psta": "tab:red", "smc": "tab:blue", "mpc": "tab:green", "geometric": "tab:purple",
          "pid": "tab:orange", "psmc": "tab:brown", "psta-obs": "tab:pink"}


class FigureContext(NamedTuple):
    """What the figures mark: the metrics window, events, the vehicle's limits."""

    window: tuple | None = None  #: (t0, t1) s
    events: tuple = ()  #: ((t, label), ...) s
    thrust_limits: tuple | None = None  #: (T_min, T_max) N of the true vehicle
    moment_limits: tuple | None = None  #: (3,) N m of the true vehicle


NO_CONTEXT = FigureContext()  #: nothing to mark


def context_of(scenario) -> FigureContext:
    """The :class:`FigureContext` of a scenario: its window, steps, faults and arm motion."""
    cfg = scenario.config
    events = []
    for d in cfg["disturbance"]:
        if d["kind"] == "step":
            events.append((d["time_s"], f"{d['target']} step"))
    for name in ("rotor_loss", "payload"):
        t = cfg["faults"][name]["time_s"]
        if t is not None:
            events.append((t, name.replace("_", " ")))
    if cfg["plant"] == "manipulator" and not cfg["manipulator"]["lock_arm"] \
            and cfg["manipulator"]["start_s"] < cfg["duration_s"]:
        events.append((cfg["manipulator"]["start_s"], "arm starts moving"))
    v = scenario.vehicle
    return FigureContext(window=tuple(scenario.window_s), events=tuple(events),
                         thrust_limits=(float(v.thrust_min), float(v.thrust_max)),
                         moment_limits=tuple(float(x) for x in np.asarray(v.moment_max)))


def _color(name: str, i: int) -> str:
    return COLORS.get(name, f"C{i}")


def _save(fig, path) -> None:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)


def _yaw(R):
    return np.asarray(so3.to_euler_zyx(R))[:, 2]


def _mark(ax, ctx: FigureContext) -> None:
    """Shade the window and draw the events on a time axis."""
    if ctx.window is not None:
        ax.axvspan(*ctx.window, color="0.85", alpha=0.5, lw=0, zorder=0)
    for t, _ in ctx.events:
        ax.axvline(t, color="k", lw=0.8, ls=":", zorder=1)


def _context_handles(ctx: FigureContext) -> list:
    out = []
    if ctx.window is not None:
        out.append(Patch(color="0.85", alpha=0.5, label="metrics window"))
    for t, label in ctx.events:
        out.append(Line2D([], [], color="k", lw=0.8, ls=":", label=f"{label} ({t:g} s)"))
    return out


def _legend(ax, ctx: FigureContext, extra=(), **kw) -> None:
    h, _ = ax.get_legend_handles_labels()
    ax.legend(handles=[*h, *extra, *_context_handles(ctx)], fontsize=7, **kw)


def fig_tracking(logs: dict[str, RunLog], path, title: str = "",
                 ctx: FigureContext = NO_CONTEXT) -> None:
    """Fig. 4: x, y, z and yaw against the reference (left), absolute errors (right)."""
    fig, ax = plt.subplots(4, 2, figsize=(10, 8.5), sharex=True)
    ref = next(iter(logs.values()))
    labels = ["x [m]", "y [m]", "z [m]", "yaw [rad]"]
    for i, (name, log) in enumerate(logs.items()):
        c = _color(name, i)
        yaw = _yaw(log.R)
        for k in range(3):
            ax[k, 0].plot(log.t, log.p[:, k], color=c, lw=1.2, label=name)
            ax[k, 1].plot(log.t, np.abs(log.p[:, k] - log.ref_p[:, k]), color=c, lw=1.0)
        ax[3, 0].plot(log.t, yaw, color=c, lw=1.2)
        err = np.arctan2(np.sin(yaw - log.ref_yaw), np.cos(yaw - log.ref_yaw))
        ax[3, 1].plot(log.t, np.abs(err), color=c, lw=1.0)
    for k in range(3):
        ax[k, 0].plot(ref.t, ref.ref_p[:, k], "k--", lw=1.0, label="reference" if k == 0 else None)
    ax[3, 0].plot(ref.t, ref.ref_yaw, "k--", lw=1.0)
    for k in range(4):
        ax[k, 0].set_ylabel(labels[k])
        ax[k, 1].set_ylabel("|error| " + labels[k].split()[0] + " " + labels[k].split()[1])
        ax[k, 1].set_yscale("log")
        ax[k, 1].set_ylim(bottom=1e-6)
        for a in ax[k]:
            a.grid(alpha=0.3)
            _mark(a, ctx)
    _legend(ax[0, 0], ctx, ncol=2)
    ax[3, 0].set_xlabel("t [s]")
    ax[3, 1].set_xlabel("t [s]")
    start = "" if ctx.window is None or ctx.window[0] <= 0 else (
        f" (before {ctx.window[0]:g} s: the start-up transient, outside the metrics)")
    fig.suptitle((title or "Position and yaw responses, and absolute tracking errors") + start,
                 fontsize=10)
    _save(fig, path)


def _equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2.0, max(float(np.max(hi - lo)) / 2.0, 1e-3)
    for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, strict=True):
        setter(m - half, m + half)
    ax.set_box_aspect((1, 1, 1))


def fig_3d(logs: dict[str, RunLog], path, title: str = "",
           ctx: FigureContext = NO_CONTEXT) -> None:
    """Fig. 5 / Fig. 8: 3D trajectory against the reference, equal scales on the axes."""
    fig = plt.figure(figsize=(7, 6.5))
    ax = fig.add_subplot(projection="3d")
    ref = next(iter(logs.values()))
    ax.plot(*ref.ref_p.T, "k--", lw=1.0, label="reference")
    pts = [ref.ref_p]
    for i, (name, log) in enumerate(logs.items()):
        ok = np.all(np.isfinite(log.p), axis=1)
        ax.plot(*log.p[ok].T, color=_color(name, i), lw=1.2, label=name)
        ax.scatter(*log.p[0], color=_color(name, i), s=14)
        pts.append(log.p[ok])
    _equal_3d(ax, np.concatenate(pts))
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    h, _ = ax.get_legend_handles_labels()
    ax.legend(handles=[*h, Line2D([], [], color="0.3", marker="o", ls="", label="start")],
              fontsize=7)
    ax.set_title(title or "3D trajectory (equal scales)", fontsize=10)
    _save(fig, path)


def _robust_limits(ax, t, series, limits, ctx: FigureContext, unit: str) -> None:
    """y-range from the window's data and the limits; say what a transient leaves out."""
    vals = np.concatenate([s[np.isfinite(s)] for s in series]) if series else np.zeros(1)
    if ctx.window is not None:
        win = (t >= ctx.window[0]) & (t <= ctx.window[1])
        inside = np.concatenate([s[win][np.isfinite(s[win])] for s in series])
    else:
        inside = vals
    base = inside if inside.size else vals
    span = max(float(np.ptp(base)), 0.1 * float(np.max(np.abs(base))), 1e-6)
    near = [x for x in limits if np.isfinite(x)
            and np.min(base) - 1.5 * span <= x <= np.max(base) + 1.5 * span]
    core = np.concatenate([base, np.asarray(near, float)])
    lo, hi = float(np.min(core)), float(np.max(core))
    pad = 0.08 * max(hi - lo, 1e-6)
    lo, hi = lo - pad, hi + pad
    ax.set_ylim(lo, hi)
    notes = []
    out = vals[(vals < lo) | (vals > hi)]
    if out.size:
        notes.append(f"off scale before the window: {out.min():.3g} to {out.max():.3g} {unit}")
    far = [x for x in limits if np.isfinite(x) and x not in near]
    if far:
        notes.append("limit off scale: " + ", ".join(f"{x:g} {unit}" for x in far))
    if notes:
        ax.text(0.01, 0.97, "; ".join(notes), transform=ax.transAxes, fontsize=7, va="top",
                bbox=dict(facecolor="white", alpha=0.8, lw=0))


def fig_inputs(logs: dict[str, RunLog], path, title: str = "",
               ctx: FigureContext = NO_CONTEXT) -> None:
    """Fig. 6: thrust f_u and moments M_u per controller, commanded and applied, with limits."""
    fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    names = ["f_u [N]", "M_u,1 [N m]", "M_u,2 [N m]", "M_u,3 [N m]"]
    per_axis: list[list] = [[] for _ in range(4)]
    t = next(iter(logs.values())).t
    for i, (name, log) in enumerate(logs.items()):
        c = _color(name, i)
        ax[0].plot(log.t, log.cmd_thrust, color=c, lw=1.0, label=name)
        ax[0].plot(log.t, log.thrust, color=c, lw=0.7, ls="--")
        per_axis[0] += [log.cmd_thrust, log.thrust]
        for k in range(3):
            ax[k + 1].plot(log.t, log.cmd_moment[:, k], color=c, lw=1.0)
            ax[k + 1].plot(log.t, log.moment[:, k], color=c, lw=0.7, ls="--")
            per_axis[k + 1] += [log.cmd_moment[:, k], log.moment[:, k]]
        t = log.t if len(log.t) > len(t) else t
    limits = [ctx.thrust_limits or ()] + [
        (() if ctx.moment_limits is None else (-ctx.moment_limits[k], ctx.moment_limits[k]))
        for k in range(3)]
    for k, (a, n) in enumerate(zip(ax, names, strict=True)):
        for lim in limits[k]:
            if np.isfinite(lim):
                a.axhline(lim, color="0.4", lw=1.0, ls="-.", zorder=1)
        a.set_ylabel(n)
        a.grid(alpha=0.3)
        _mark(a, ctx)
        n_t = min(len(t), *(len(s) for s in per_axis[k]))
        _robust_limits(a, t[:n_t], [s[:n_t] for s in per_axis[k]], limits[k], ctx,
                       n.split("[")[1].rstrip("]"))
    style = [Line2D([], [], color="0.2", lw=1.0, label="commanded"),
             Line2D([], [], color="0.2", lw=0.7, ls="--", label="applied"),
             Line2D([], [], color="0.4", lw=1.0, ls="-.", label="vehicle limit")]
    _legend(ax[0], ctx, style, ncol=3)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(title or "Control inputs: commanded and applied", fontsize=10)
    _save(fig, path)


def _three_axes(logs: dict[str, RunLog], series, refs, ylabels, lw: float, title: str,
                path, ctx: FigureContext) -> None:
    """Three stacked time plots: ``series(log)`` (n, 3) per controller, ``refs[k]`` (n,) of
    the first log dashed on axis k (``None``: no reference there)."""
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t_ref = next(iter(logs.values())).t
    for i, (name, log) in enumerate(logs.items()):
        y = series(log)
        for k in range(3):
            ax[k].plot(log.t, y[:, k], color=_color(name, i), lw=lw,
                       label=name if k == 0 else None)
    first = True
    for k, (ref, lab) in enumerate(zip(refs, ylabels, strict=True)):
        if ref is not None:
            ax[k].plot(t_ref, ref, "k--", lw=1.0, label="reference" if first else None)
            first = False
        ax[k].set_ylabel(lab)
        ax[k].grid(alpha=0.3)
        _mark(ax[k], ctx)
    _legend(ax[0], ctx)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


def fig_position(logs: dict[str, RunLog], path, title: str = "",
                 ctx: FigureContext = NO_CONTEXT) -> None:
    """Fig. 9: x, y, z tracking."""
    ref = next(iter(logs.values())).ref_p
    _three_axes(logs, lambda log: log.p, [ref[:, k] for k in range(3)],
                [f"{a} [m]" for a in "xyz"], 1.2, title or "Position tracking", path, ctx)


def fig_attitude(logs: dict[str, RunLog], path, title: str = "",
                 ctx: FigureContext = NO_CONTEXT) -> None:
    """Fig. 10: roll, pitch, yaw (the reference yaw dashed)."""
    ref_yaw = next(iter(logs.values())).ref_yaw
    _three_axes(logs, lambda log: np.asarray(so3.to_euler_zyx(log.R)), [None, None, ref_yaw],
                [f"{a} [rad]" for a in ("roll", "pitch", "yaw")], 1.0,
                title or "Attitude tracking", path, ctx)


def fig_error(logs: dict[str, RunLog], path, title: str = "",
              ctx: FigureContext = NO_CONTEXT) -> None:
    """Fig. 11: position error norm ``|p - p_d|`` (m)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (name, log) in enumerate(logs.items()):
        ax.plot(log.t, np.linalg.norm(log.p - log.ref_p, axis=1), color=_color(name, i),
                lw=1.0, label=name)
    _mark(ax, ctx)
    ax.set(xlabel="t [s]", ylabel="|p - p_d| [m]", yscale="log")
    ax.set_ylim(bottom=1e-5)
    ax.grid(alpha=0.3)
    _legend(ax, ctx)
    ax.set_title(title or "Position error", fontsize=10)
    _save(fig, path)
