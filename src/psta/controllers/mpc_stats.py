"""Solve-time statistics of the linear MPC.

Part of the mav_control_rw baseline (:mod:`psta.controllers.mpc`, whose docstring
has the sources, the frames and the deviations from the original code).

Solve statistics: every step records the wall time of the OSQP update and
solve (``MPCStats``); :func:`solve_stats` reports the median, the 99th
percentile and the number of LQR fallbacks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from psta.controllers.base import ControllerFns


@dataclass
class MPCStats:
    """Per-step solve times and LQR fallbacks, accumulated over every call (mutable)."""

    solve_time_s: list = field(default_factory=list)  #: wall time of OSQP update + solve, s
    step_time_s: list = field(default_factory=list)  #: wall time of the whole step, s
    fallbacks: int = 0  #: steps where OSQP failed and the LQR was used
    observer_resets: int = 0  #: steps where the observer state was not finite
    statuses: dict = field(default_factory=dict)  #: OSQP status text -> count

    @property
    def steps(self) -> int:
        return len(self.solve_time_s)

    def reset(self) -> None:
        """Forget everything recorded so far."""
        self.solve_time_s.clear()
        self.step_time_s.clear()
        self.fallbacks = self.observer_resets = 0
        self.statuses.clear()

    def summary(self) -> dict:
        """Median and 99th percentile of the solve and step times (s), and the counters."""
        st, tt = np.asarray(self.solve_time_s), np.asarray(self.step_time_s)
        q = lambda a, p: float(np.percentile(a, p)) if a.size else float("nan")  # noqa: E731
        return {"steps": self.steps, "solve_median_s": q(st, 50), "solve_p99_s": q(st, 99),
                "step_median_s": q(tt, 50), "step_p99_s": q(tt, 99),
                "fallbacks": self.fallbacks, "observer_resets": self.observer_resets,
                "statuses": dict(self.statuses)}


def solve_stats(obj: Any) -> dict:
    """Solve-time statistics of an MPC: the built controller, its params, its state or stats.

    Returns
    -------
    dict
        ``steps``, ``solve_median_s``, ``solve_p99_s`` (wall time of the OSQP
        update and solve per step, s), ``step_median_s``, ``step_p99_s``,
        ``fallbacks`` (LQR steps), ``observer_resets`` and OSQP ``statuses``.
    """
    if isinstance(obj, MPCStats):
        return obj.summary()
    if isinstance(obj, ControllerFns):
        obj = obj.params
    return obj.stats.summary()
