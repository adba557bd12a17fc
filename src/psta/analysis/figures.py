"""Figures in the layout of the paper's Figs. 4-6 (numerical) and 8-11 (manipulator).

Every figure overlays the controllers of one scenario; the reference is a
dashed black line.  Every time plot shades the metrics window and marks the
scenario's events (a force step, a fault, the arm starting to move) with a
dotted line, both in the legend.  Fig. 6 draws the commanded input (solid)
and the applied one (thin, dashed) with the vehicle's limits (grey); its
axes show the window's range and the limits, and what leaves them (a
start-up transient, a limit) is stated above the panel, naming the
controller and which limit.  3-D plots have equal scales, the whole flight
beside a zoom on the largest error in the window.  Fig. 11 draws the paper's
9 mm goal.  Figures are written atomically as PNG.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta._extras import extra_imports
from psta.atomic import atomic_path
from psta.geometry import so3
from psta.sim.runner import RunLog

with extra_imports("psta's figures"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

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


def plain_log_y(ax) -> None:
    """A log-scaled y axis with plain tick labels (100, 0.01): the default's 10^k are
    mathtext, whose parser takes longer to set up than a small figure takes to draw."""
    from matplotlib.ticker import LogFormatter

    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(LogFormatter())
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False))


def _save(fig, path) -> None:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)


def _yaw(R):
    return so3.to_euler_zyx(np.asarray(R), xp=np)[:, 2]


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
        err = so3.wrap_angle(yaw - log.ref_yaw, xp=np)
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
    _cube(ax, (lo + hi) / 2.0, max(float(np.max(hi - lo)) / 2.0, 1e-3))


def _cube(ax, mid, half: float) -> None:
    for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, strict=True):
        setter(m - half, m + half)
    ax.set_box_aspect((1, 1, 1))


def _window_errors(log: RunLog, window) -> np.ndarray:
    """``|p - p_d|`` (m) in the window, NaN outside it."""
    e = np.linalg.norm(log.p - log.ref_p, axis=1)
    return np.where((log.t >= window[0]) & (log.t <= window[1]), e, np.nan)


def _paths_3d(ax, logs: dict[str, RunLog], keep) -> np.ndarray:
    """Draw the reference and each run at the samples where ``keep(log, points)`` is true
    (broken lines elsewhere); the points drawn."""
    ref = next(iter(logs.values()))

    def draw(points, mask, *args, **kw):
        mask = mask & np.all(np.isfinite(points), axis=1)
        ax.plot(*np.where(mask[:, None], points, np.nan).T, *args, **kw)
        return points[mask]

    pts = [draw(ref.ref_p, keep(ref, ref.ref_p), "k--", lw=1.0, label="reference")]
    for i, (name, log) in enumerate(logs.items()):
        pts.append(draw(log.p, keep(log, log.p), color=_color(name, i), lw=1.2, label=name))
    return np.concatenate(pts)


def fig_3d(logs: dict[str, RunLog], path, title: str = "",
           ctx: FigureContext = NO_CONTEXT) -> None:
    """Fig. 5 / Fig. 8: 3D trajectory against the reference, equal scales on the axes.

    Left, the whole flight with each start marked.  Right (when the scenario has
    a metrics window), a zoom, at equal scales, on the largest error in the
    window: a cube centred on the reference at the sample where some controller's
    ``|p - p_d|`` is largest, of half-width 1.5 times that error (at least 1 cm,
    at most the window's whole path), drawing only what lies inside it, with
    every position at that instant marked (the reference's by a cross); the
    legend gives each controller's largest error in the window.
    """
    zoom = ctx.window is not None
    fig = plt.figure(figsize=(12.5 if zoom else 7, 6.2))
    ax = fig.add_subplot(1, 2 if zoom else 1, 1, projection="3d")
    pts = _paths_3d(ax, logs, lambda log, p: np.ones(len(p), bool))
    for i, (name, log) in enumerate(logs.items()):
        ax.scatter(*log.p[0], color=_color(name, i), s=14)
    _equal_3d(ax, pts)
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    h, _ = ax.get_legend_handles_labels()
    ax.legend(handles=[*h, Line2D([], [], color="0.3", marker="o", ls="", label="start")],
              fontsize=7)
    ax.set_title("whole flight (equal scales)", fontsize=9)
    if zoom:
        _zoom_3d(fig.add_subplot(1, 2, 2, projection="3d"), logs, ctx.window)
    fig.suptitle(title or "3D trajectory", fontsize=10)
    _save(fig, path)


def _zoom_3d(ax, logs: dict[str, RunLog], window) -> None:
    """The right panel of :func:`fig_3d`."""
    w0, w1 = window
    errors = {n: _window_errors(log, window) for n, log in logs.items()}
    worst = {n: float(np.nanmax(e)) if np.isfinite(e).any() else np.nan
             for n, e in errors.items()}
    finite = {n: v for n, v in worst.items() if np.isfinite(v)}
    ref = next(iter(logs.values()))
    pts = np.concatenate([ref.ref_p[(ref.t >= w0) & (ref.t <= w1)],
                          *(log.p[(log.t >= w0) & (log.t <= w1)] for log in logs.values())])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.size == 0:
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, whole = (lo + hi) / 2.0, max(float(np.max(hi - lo)) / 2.0, 1e-3)
    name = max(finite, key=finite.get) if finite else None
    half = whole if name is None else min(max(1.5 * finite[name], 0.01), whole)
    where = f"metrics window {w0:g} to {w1:g} s"
    if half < whole:
        k = int(np.nanargmax(errors[name]))
        mid = logs[name].ref_p[k]
        where = f"zoom on the largest error in the window: {name} at t = {logs[name].t[k]:.3g} s"

    def keep(log, p):
        return (log.t >= w0) & (log.t <= w1) & np.all(np.abs(p - mid) <= half, axis=1)

    _paths_3d(ax, logs, keep)
    if half < whole:  # where each controller is at that instant
        t_k = logs[name].t[k]
        ax.scatter(*mid, color="k", marker="x", s=30)
        for i, (n, log) in enumerate(logs.items()):
            j = int(np.argmin(np.abs(log.t - t_k)))
            if np.all(np.abs(log.p[j] - mid) <= half):
                ax.scatter(*log.p[j], color=_color(n, i), s=18)
    _cube(ax, mid, half)
    handles, labels = ax.get_legend_handles_labels()
    labels = [lab if lab not in worst else f"{lab}: max |p - p_d| {worst[lab] * 1e3:.4g} mm"
              for lab in labels]
    ax.legend(handles, labels, fontsize=7)
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax.set_title(where + " (equal scales)", fontsize=9)


def _robust_limits(ax, t, series, limits, ctx: FigureContext, unit: str,
                   limit_names=("lower limit", "upper limit")) -> None:
    """y-range from the window's data and the limits; say what a transient leaves out.

    ``series`` is ``[(controller, values), ...]``: a note names each controller
    whose values leave the range, and ``limit_names`` say which limit is off scale.
    """
    arrays = [s for _, s in series]
    vals = np.concatenate([s[np.isfinite(s)] for s in arrays]) if arrays else np.zeros(1)
    win = (np.ones(len(t), bool) if ctx.window is None else
           (t >= ctx.window[0]) & (t <= ctx.window[1]))
    inside = np.concatenate([s[win][np.isfinite(s[win])] for s in arrays]) if arrays else vals
    base = inside if inside.size else vals
    span = max(float(np.ptp(base)), 0.1 * float(np.max(np.abs(base))), 1e-6)
    near = [x for x in limits if np.isfinite(x)
            and np.min(base) - 1.5 * span <= x <= np.max(base) + 1.5 * span]
    core = np.concatenate([base, np.asarray(near, float)])
    lo, hi = float(np.min(core)), float(np.max(core))
    pad = 0.08 * max(hi - lo, 1e-6)
    lo, hi = lo - pad, hi + pad
    ax.set_ylim(lo, hi)
    ranges: dict[str, tuple[float, float]] = {}
    for name, s in series:
        v = s[np.isfinite(s)]
        v = v[(v < lo) | (v > hi)]
        if v.size:
            a, b = ranges.get(name, (np.inf, -np.inf))
            ranges[name] = (min(a, float(v.min())), max(b, float(v.max())))
    notes = [f"{name} off scale " + " and ".join(
        [f"down to {a:.3g}"] * (a < lo) + [f"up to {b:.3g}"] * (b > hi)) + f" {unit}"
        for name, (a, b) in ranges.items()]
    far = [(label, x) for label, x in zip(limit_names, limits, strict=False)
           if np.isfinite(x) and x not in near]
    if far:
        notes.append(", ".join(f"{label} {x:g} {unit}" for label, x in far) + " off scale")
    if notes:
        ax.set_title("; ".join(notes), fontsize=7, loc="left", color="0.25")


def fig_inputs(logs: dict[str, RunLog], path, title: str = "",
               ctx: FigureContext = NO_CONTEXT) -> None:
    """Fig. 6: thrust f_u and moments M_u per controller, commanded and applied, with limits.

    A thrust limit below zero (a wrench actuator's symmetric saturation, e.g. the
    paper's model) is named as such when it is off scale.
    """
    fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    names = ["f_u [N]", "M_u,1 [N m]", "M_u,2 [N m]", "M_u,3 [N m]"]
    per_axis: list[list] = [[] for _ in range(4)]
    t = next(iter(logs.values())).t
    for i, (name, log) in enumerate(logs.items()):
        c = _color(name, i)
        ax[0].plot(log.t, log.cmd_thrust, color=c, lw=1.0, label=name)
        ax[0].plot(log.t, log.thrust, color=c, lw=0.7, ls="--")
        per_axis[0] += [(name, log.cmd_thrust), (name, log.thrust)]
        for k in range(3):
            ax[k + 1].plot(log.t, log.cmd_moment[:, k], color=c, lw=1.0)
            ax[k + 1].plot(log.t, log.moment[:, k], color=c, lw=0.7, ls="--")
            per_axis[k + 1] += [(name, log.cmd_moment[:, k]), (name, log.moment[:, k])]
        t = log.t if len(log.t) > len(t) else t
    limits = [ctx.thrust_limits or ()] + [
        (() if ctx.moment_limits is None else (-ctx.moment_limits[k], ctx.moment_limits[k]))
        for k in range(3)]
    lower = ("lower limit (the wrench model's symmetric saturation)"
             if ctx.thrust_limits and ctx.thrust_limits[0] < 0 else "lower limit")
    limit_names = [(lower, "upper limit")] + [("lower limit", "upper limit")] * 3
    for k, (a, n) in enumerate(zip(ax, names, strict=True)):
        for lim in limits[k]:
            if np.isfinite(lim):
                a.axhline(lim, color="0.4", lw=1.0, ls="-.", zorder=1)
        a.set_ylabel(n)
        a.grid(alpha=0.3)
        _mark(a, ctx)
        n_t = min(len(t), *(len(s) for _, s in per_axis[k]))
        _robust_limits(a, t[:n_t], [(c, s[:n_t]) for c, s in per_axis[k]], limits[k], ctx,
                       n.split("[")[1].rstrip("]"), limit_names[k])
    style = [Line2D([], [], color="0.2", lw=1.0, label="commanded"),
             Line2D([], [], color="0.2", lw=0.7, ls="--", label="applied"),
             Line2D([], [], color="0.4", lw=1.0, ls="-.", label="vehicle limit")]
    _legend(ax[0], ctx, style, loc="upper left", bbox_to_anchor=(1.01, 1.0))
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
    _three_axes(logs, lambda log: so3.to_euler_zyx(log.R, xp=np), [None, None, ref_yaw],
                [f"{a} [rad]" for a in ("roll", "pitch", "yaw")], 1.0,
                title or "Attitude tracking", path, ctx)


#: the paper's goal for the aerial manipulator: a relative position error below 9 mm
#: (Sec. V, the Gazebo ellipse with the arm moving), m
PAPER_ERROR_GOAL_M = 0.009


def fig_error(logs: dict[str, RunLog], path, title: str = "",
              ctx: FigureContext = NO_CONTEXT, goal_m: float | None = PAPER_ERROR_GOAL_M) -> None:
    """Fig. 11: position error norm ``|p - p_d|`` (m), with the goal ``goal_m`` (dashed)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (name, log) in enumerate(logs.items()):
        ax.plot(log.t, np.linalg.norm(log.p - log.ref_p, axis=1), color=_color(name, i),
                lw=1.0, label=name)
    if goal_m is not None:
        ax.axhline(goal_m, color="k", ls="--", lw=1.0,
                   label=f"paper's goal: below {goal_m * 1e3:g} mm")
    _mark(ax, ctx)
    ax.set(xlabel="t [s]", ylabel="|p - p_d| [m]", yscale="log")
    ax.set_ylim(bottom=1e-5)
    ax.grid(alpha=0.3)
    _legend(ax, ctx)
    ax.set_title(title or "Position error", fontsize=10)
    _save(fig, path)
