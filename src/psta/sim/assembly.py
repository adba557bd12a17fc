"""Run assembly in one place: plant, controller context and controller from a scenario.

``psta run``, the sweeps, the tuner and the benchmarks all build a run here,
so every one of them gives a controller the same knowledge of the vehicle:
the scenario's nominal model (for the MuJoCo manipulator, the plant's own
nominal model: total mass with the arm, the base's inertia), its control
period and its stated latency budget (``latency_budget_s``), from which the
default gains follow (:mod:`psta.controllers.design`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from psta._jax import in_x64
from psta.controllers.base import Controller, ControllerContext, make_controller
from psta.controllers.safety import guarded
from psta.scenarios.loader import Scenario
from psta.schema import merge
from psta.sim.plants import make_plant
from psta.vehicles.plant import Plant


class Run(NamedTuple):
    """The pieces of one closed-loop run."""

    plant: Plant
    initial: Any  #: the plant's initial state
    context: ControllerContext
    controller: Controller  #: as built (its ``gains`` are the resolved gains)
    guarded: Controller  #: the same behind :func:`psta.controllers.safety.guarded`


@in_x64
def controller_context(scenario: Scenario, plant: Plant | None = None) -> ControllerContext:
    """What the controllers of ``scenario`` know (module docstring)."""
    model = scenario.model
    if scenario.config["plant"] == "manipulator":
        model = (plant if plant is not None else make_plant(scenario)[0]).params
    return ControllerContext(model=model, dt=scenario.dt, vehicle=scenario.vehicle_name,
                             latency_s=scenario.config["latency_budget_s"])


@in_x64
def build_run(scenario: Scenario, name: str, overrides: dict | None = None) -> Run:
    """Plant, context and controller ``name`` with the scenario's ``[controllers.NAME]``
    gains, then ``overrides`` merged on top."""
    plant, x0 = make_plant(scenario)
    ctx = controller_context(scenario, plant)
    ctrl = make_controller(name, ctx, merge(scenario.gains(name), overrides or {}))
    return Run(plant=plant, initial=x0, context=ctx, controller=ctrl,
               guarded=guarded(ctrl, ctx))
