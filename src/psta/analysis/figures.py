"""Figures in the layout of the paper's Figs. 4-6 (numerical) and 8-11 (manipulator).

Every figure overlays the controllers of one scenario; the reference is a
dashed black line.  Figures are written atomically as PNG.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from psta.atomic import atomic_path
from psta.geometry import so3
from psta.sim.runner import RunLog

COLORS = {"psta": "tab:red", "smc": "tab:blue", "mpc": "tab:green", "geometric": "tab:purple",
          "pid": "tab:orange", "psmc": "tab:brown", "psta-obs": "tab:pink"}


def _color(name: str, i: int) -> str:
    return COLORS.get(name, f"C{i}")


def _save(fig, path) -> None:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)


def _yaw(R):
    return np.asarray(so3.to_euler_zyx(R))[:, 2]


def fig_tracking(logs: dict[str, RunLog], path, title: str = "") -> None:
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
        for a in ax[k]:
            a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=8, ncol=2)
    ax[3, 0].set_xlabel("t [s]")
    ax[3, 1].set_xlabel("t [s]")
    fig.suptitle(title or "Position and yaw responses, and absolute tracking errors")
    _save(fig, path)


def fig_3d(logs: dict[str, RunLog], path, title: str = "") -> None:
    """Fig. 5 / Fig. 8: 3D trajectory against the reference."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ref = next(iter(logs.values()))
    ax.plot(*ref.ref_p.T, "k--", lw=1.0, label="reference")
    for i, (name, log) in enumerate(logs.items()):
        ax.plot(*log.p.T, color=_color(name, i), lw=1.2, label=name)
        ax.scatter(*log.p[0], color=_color(name, i), s=12)
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax.legend(fontsize=8)
    ax.set_title(title or "3D trajectory")
    _save(fig, path)


def fig_inputs(logs: dict[str, RunLog], path, title: str = "") -> None:
    """Fig. 6: commanded thrust f_u and moments M_u per controller."""
    fig, ax = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    names = ["f_u [N]", "M_u,1 [N m]", "M_u,2 [N m]", "M_u,3 [N m]"]
    for i, (name, log) in enumerate(logs.items()):
        c = _color(name, i)
        ax[0].plot(log.t, log.cmd_thrust, color=c, lw=1.0, label=name)
        for k in range(3):
            ax[k + 1].plot(log.t, log.cmd_moment[:, k], color=c, lw=1.0)
    for a, n in zip(ax, names, strict=True):
        a.set_ylabel(n)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(title or "Control inputs")
    _save(fig, path)


def _three_axes(logs: dict[str, RunLog], series, refs, ylabels, lw: float, title: str,
                path) -> None:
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
    ax[0].legend(fontsize=8)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    _save(fig, path)


def fig_position(logs: dict[str, RunLog], path, title: str = "") -> None:
    """Fig. 9: x, y, z tracking."""
    ref = next(iter(logs.values())).ref_p
    _three_axes(logs, lambda log: log.p, [ref[:, k] for k in range(3)],
                [f"{a} [m]" for a in "xyz"], 1.2, title or "Position tracking", path)


def fig_attitude(logs: dict[str, RunLog], path, title: str = "") -> None:
    """Fig. 10: roll, pitch, yaw (the reference yaw dashed)."""
    ref_yaw = next(iter(logs.values())).ref_yaw
    _three_axes(logs, lambda log: np.asarray(so3.to_euler_zyx(log.R)), [None, None, ref_yaw],
                [f"{a} [rad]" for a in ("roll", "pitch", "yaw")], 1.0,
                title or "Attitude tracking", path)


def fig_error(logs: dict[str, RunLog], path, title: str = "", marks=()) -> None:
    """Fig. 11: position error norm ``|p - p_d|`` (m); ``marks`` draws vertical lines."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (name, log) in enumerate(logs.items()):
        ax.plot(log.t, np.linalg.norm(log.p - log.ref_p, axis=1), color=_color(name, i),
                lw=1.0, label=name)
    for m in marks:
        ax.axvline(m, color="k", lw=0.7, ls=":")
    ax.set(xlabel="t [s]", ylabel="|p - p_d| [m]", yscale="log")
    ax.set_ylim(bottom=1e-5)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "Position error")
    _save(fig, path)
