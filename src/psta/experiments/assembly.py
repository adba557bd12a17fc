"""A run assembled in one place: plant, controller context, controller and flight spec.

``psta run``, the API's scenario runs, the sweeps, the tuner and the
benchmarks all build a run here, so every one of them gives a controller the
same knowledge of the vehicle: the scenario's nominal model (for the MuJoCo
manipulator, the plant's own nominal model: total mass with the arm, the
base's inertia), its control period and its stated latency budget
(``latency_budget_s``), from which the default gains follow
(:mod:`psta.controllers.design`); and the same gains: the scenario's
``[controllers.NAME]`` with the caller's overrides merged on top, in order.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from psta._jax import in_x64
from psta.controllers.base import ControllerContext, ControllerFns, build_controller
from psta.controllers.safety import guarded
from psta.experiments.plants import make_plant
from psta.scenarios.loader import Scenario
from psta.schema import merge
from psta.sim.runner import Flight, RunLog, rollout
from psta.vehicles.plant import Plant


class Run(NamedTuple):
    """The pieces of one closed-loop run."""

    plant: Plant
    initial: Any  #: the plant's initial state (``flight.initial``)
    context: ControllerContext
    controller: ControllerFns  #: as built (its ``gains`` are the resolved gains)
    guarded: ControllerFns  #: the same behind :func:`psta.controllers.safety.guarded`
    flight: Flight  #: reference, period, steps, initial state, abort bound, metrics window


def flight_spec(scenario: Scenario, initial=None) -> Flight:
    """The :class:`~psta.sim.runner.Flight` of ``scenario`` from the plant state ``initial``
    (default: the scenario's ``[initial]`` as a rigid-body state)."""
    return Flight(trajectory=scenario.trajectory, dt=scenario.dt, n_steps=scenario.n_steps,
                  initial=scenario.initial if initial is None else initial,
                  abort_m=scenario.config["abort_position_error_m"],
                  window_s=tuple(scenario.window_s))


@in_x64
def controller_context(scenario: Scenario, plant: Plant | None = None) -> ControllerContext:
    """What the controllers of ``scenario`` know (module docstring)."""
    model = scenario.model
    if scenario.config["plant"] == "manipulator":
        model = (plant if plant is not None else make_plant(scenario)[0]).params
    return ControllerContext(model=model, dt=scenario.dt, vehicle=scenario.vehicle_name,
                             latency_s=scenario.config["latency_budget_s"])


@in_x64
def scenario_controller(scenario: Scenario, context: ControllerContext, name: str,
                        *overrides: dict | None) -> ControllerFns:
    """Controller ``name`` with the scenario's ``[controllers.NAME]`` gains and each of
    ``overrides`` merged on top in order (``None`` skipped)."""
    gains = scenario.gains(name)
    for layer in overrides:
        gains = merge(gains, layer or {})
    return build_controller(name, context, gains)


@in_x64
def build_run(scenario: Scenario, name: str, *overrides: dict | None) -> Run:
    """Plant, context, controller ``name`` (:func:`scenario_controller` with ``overrides``)
    and flight spec of ``scenario``."""
    plant, x0 = make_plant(scenario)
    ctx = controller_context(scenario, plant)
    ctrl = scenario_controller(scenario, ctx, name, *overrides)
    return Run(plant=plant, initial=x0, context=ctx, controller=ctrl,
               guarded=guarded(ctrl, ctx), flight=flight_spec(scenario, x0))


def program_key(scenario: Scenario, name: str, controller: ControllerFns) -> str | None:
    """The key under which :func:`psta.sim.runner.rollout` keeps the compiled loop of
    controller ``name`` (as built: its resolved ``gains``) behind
    :func:`~psta.controllers.safety.guarded` on ``scenario`` (:mod:`psta.sim.programs`).

    Everything the traced loop is made of, known before tracing: the validated scenario
    (``scenario.config``: vehicle, trajectory, disturbance, faults, plant, rates, with
    the bytes of a ``csv`` trajectory's file), the controller's name and resolved gains,
    and :func:`psta._native.source_key` (psta's own files, the versions of Python, NumPy,
    JAX and jaxlib) with the versions of SciPy and MuJoCo when the run loaded them (the
    Dryden tables, the MuJoCo plant).  None (trace, keep nothing)
    for a controller registered from outside psta, whose source the key cannot see, or
    for values that are not plain data.
    """
    import hashlib
    import json
    import sys

    from psta._native import json_plain, source_key
    from psta.controllers.base import REGISTRY

    entry = REGISTRY.get(name)
    if entry is None or not entry.factory.__module__.startswith("psta."):
        return None
    h = hashlib.sha256()
    try:
        for part in (scenario.config, name, controller.gains):
            h.update(json.dumps(part, sort_keys=True, allow_nan=True, default=json_plain).encode())
            h.update(b"\0")
    except (TypeError, ValueError):
        return None
    trajectory = scenario.config["trajectory"]
    if trajectory.get("kind") == "csv":
        from pathlib import Path

        h.update(Path(trajectory["file"]).read_bytes())
    for lib in ("scipy", "mujoco"):  # a program that used one imported it before this
        module = sys.modules.get(lib)
        h.update(f"\0{lib} {getattr(module, '__version__', None)}".encode())
    h.update(source_key().encode())
    return h.hexdigest()


def fly(scenario: Scenario, controller: ControllerFns, plant: Plant | None = None,
        initial=None, progress=None) -> RunLog:
    """:func:`psta.sim.runner.rollout` of ``controller`` on ``scenario``.

    ``plant`` and ``initial`` default to :func:`~psta.experiments.plants.make_plant`'s
    (a given ``plant`` starts from ``initial``, default the scenario's ``[initial]``).
    """
    if plant is None:
        plant, x0 = make_plant(scenario)
        initial = x0 if initial is None else initial
    return rollout(flight_spec(scenario, initial), controller, plant, progress=progress)
