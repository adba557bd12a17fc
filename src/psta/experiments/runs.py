"""Several controllers flown on one scenario (``psta run``, the tables, the benchmarks).

Each controller is built by :func:`~psta.experiments.assembly.build_run` (all
of them before the first flight, so bad gains fail early) and flies behind
:func:`psta.controllers.safety.guarded`; a run that diverges stops there
(:func:`psta.sim.runner.run_status`), every other run gets the flight status
of :func:`psta.sim.health.flight_status` (``ok``, ``lost-track``,
``tilt-exceeded`` or ``flipped``).  The metrics of the logs are
:mod:`psta.analysis`'s (:func:`psta.analysis.runs.run_controllers`).
"""

from __future__ import annotations

import time
from typing import NamedTuple

from psta._jax import in_x64
from psta.experiments.assembly import build_run, program_key
from psta.scenarios.loader import Scenario
from psta.sim.health import flight_status
from psta.sim.runner import RunLog, rollout, run_status


class Flown(NamedTuple):
    """One controller's flight."""

    log: RunLog
    status: dict  #: :func:`~psta.sim.runner.run_status` with :func:`~psta.sim.health.flight_status`
    wall_s: float  #: wall time of the flight, s
    gains: dict  #: the controller's resolved gains
    loop: dict  #: the loop's ``path`` and ``program`` (:func:`~psta.sim.runner.rollout`'s info)


@in_x64
def fly_controllers(scenario: Scenario, names: list[str], progress=None) -> dict[str, Flown]:
    """``{name: Flown}`` of each named controller on ``scenario`` (module docstring).

    ``progress`` (optional) is called with the number of control steps done
    since its last call, over all the flights.
    """
    runs = {name: build_run(scenario, name) for name in names}  # bad gains fail before any
    flown = {}
    for name, run in runs.items():
        t0, loop = time.perf_counter(), {}
        log = rollout(run.flight, run.guarded, run.plant, progress=progress,
                      program_key=program_key(scenario, name, run.controller), info=loop)
        wall = time.perf_counter() - t0
        status = run_status(log)
        health = flight_status(status, log, scenario.window_s,
                               scenario.config["tracking_bound_m"],
                               scenario.config["tilt_bound_deg"])
        flown[name] = Flown(log=log, status={**status, **health}, wall_s=wall,
                            gains=run.controller.gains, loop=loop)
    return flown
