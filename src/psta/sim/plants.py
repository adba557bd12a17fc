"""Build the plant a scenario names (``plant = "rigid" | "manipulator"``) and its initial state."""

from __future__ import annotations

import numpy as np

from psta._jax import jax
from psta.scenarios import disturbances
from psta.scenarios.loader import Scenario
from psta.vehicles.plant import Plant, RigidBodyPlant


def make_plant(scenario: Scenario) -> tuple[Plant, object]:
    """``(plant, initial state)`` for ``scenario``.

    The rigid body integrates Eq. (1) with the scenario's disturbance; the
    manipulator is the MuJoCo hummingbird with its arm, the same disturbance
    applied to its base, and rotors starting at hover speed.
    """
    d = scenario.disturbance
    if scenario.config["plant"] == "rigid":
        plant = RigidBodyPlant(scenario.vehicle, scenario.dt, scenario.substeps,
                               lambda t: disturbances.evaluate(d, t))
        return plant, scenario.initial
    from psta.vehicles.manipulator import ManipulatorPlant

    ext = None
    if len(scenario.config["disturbance"]):
        fn = jax.jit(lambda t: disturbances.evaluate(d, t))

        def ext(t):
            f, m = fn(t)
            return np.asarray(f), np.asarray(m)

    plant = ManipulatorPlant(dt=scenario.dt, external=ext, **scenario.config["manipulator"])
    return plant, plant.initial_state(scenario.initial)
