"""The law study: chattering against step size, and the figure of the law demo.

Closed loops of each PSTA scheme on ``p'' = u + d`` (constant ``d``) with the
gains of docs/psta-discretization (K=20, B=8, H=0.4, F1=10, F2=5, F=20), a
1 m target and 20 s of flight.  The chattering of a scheme at step ``h`` is
the peak-to-peak of ``u`` over the last quarter of the run.
"""

from __future__ import annotations

import functools

import numpy as np

from psta._jax import jax
from psta.laws.psta import SCHEMES, psta_init, psta_params, psta_step
from psta.sim.channel import ChannelLog, simulate_channel
from psta.vehicles.double_integrator import Disturbance1D

GAINS = dict(K=20.0, B=8.0, H=0.4, F1=10.0, F2=5.0, F=20.0)
STEPS_S = (1e-3, 5e-3, 1e-2, 2e-2)


def run_scheme(scheme: str, h: float, T: float = 20.0, d: float = 2.0) -> ChannelLog:
    """Closed loop of one PSTA scheme on the double integrator, as numpy arrays."""
    p = psta_params(h=h, **GAINS)
    step = functools.partial(psta_step, scheme=scheme)
    n = int(round(T / h))
    sim = jax.jit(lambda p: simulate_channel(step, p, psta_init(p), h=h, n_steps=n, target=1.0,
                                             H=GAINS["H"], dist=Disturbance1D(d)))
    return jax.tree_util.tree_map(np.asarray, sim(p))


def steady_peak_to_peak(log: ChannelLog) -> float:
    """Peak-to-peak of ``u`` over the last quarter of a run."""
    tail = log.u[int(0.75 * len(log.u)) :]
    return float(tail.max() - tail.min())


def chattering_table(steps_s=STEPS_S) -> dict[str, dict[float, float]]:
    """``{scheme: {h: steady-state peak-to-peak of u}}`` for the three schemes."""
    return {s: {h: steady_peak_to_peak(run_scheme(s, h)) for h in steps_s} for s in SCHEMES}


def chattering_markdown(table: dict[str, dict[float, float]]) -> str:
    """The chattering table as markdown, step sizes in ms as columns."""
    hs = list(next(iter(table.values())))
    head = "| scheme | " + " | ".join(f"h = {h * 1e3:g} ms" for h in hs) + " |"
    rule = "|---|" + "---:|" * len(hs)
    rows = [f"| {s} | " + " | ".join(f"{table[s][h]:.1e}" for h in hs) + " |" for s in table]
    return "\n".join([head, rule, *rows])


def law_demo_figure(path, h: float = 1e-2) -> None:
    """The three schemes at step ``h``: position, and the output's deviation from ``-d``.

    The lower panel plots ``|u + d|`` (the steady output is ``-d``) on a log
    scale, with the peak-to-peak of each scheme in its legend entry: the
    implicit and printed traces sit at round-off (1e-14, drawn as a wide line
    and as markers so neither hides the other), the explicit one chatters at
    1e-3.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = 2.0
    style = {"implicit": dict(lw=2.4, alpha=0.6), "printed": dict(lw=0.0, marker=".", ms=3),
             "explicit": dict(lw=0.9)}
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(7, 6))
    for s in SCHEMES:
        log = run_scheme(s, h, d=d)
        ax0.plot(log.t, log.p, label=s, **style.get(s, {}))
        tail = log.t > 15.0
        ptp = steady_peak_to_peak(log)
        ax1.plot(log.t[tail], np.abs(log.u[tail] + d) + 1e-17,
                 label=f"{s} (peak-to-peak {ptp:.1e})", **style.get(s, {}))
    ax0.axhline(1.0 + d / GAINS["K"], color="k", lw=0.6, ls=":", label="target + d/K")
    ax0.set(ylabel="p [m]", title=f"PSTA on p'' = u + {d:g}, h = {h * 1e3:g} ms")
    ax1.set_yscale("log")
    ax1.set_ylim(1e-17, 1e-1)
    ax1.set(xlabel="t [s]", ylabel="|u + d| [m/s$^2$] (steady state; 1e-17 = exact)")
    for ax in (ax0, ax1):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax0.ticklabel_format(useOffset=False, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
