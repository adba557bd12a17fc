"""The plant a scenario names (``plant = "rigid" | "manipulator"``) and its initial state."""

from __future__ import annotations

from psta._jax import in_x64
from psta.scenarios import disturbances
from psta.scenarios.loader import Scenario
from psta.scenarios.schema import FAULTS
from psta.schema import validate
from psta.sim.faults import FaultyPlant
from psta.vehicles.plant import Plant, RigidBodyPlant

#: the ``[faults]`` table of a scenario without faults (the schema's defaults)
NO_FAULTS = validate(FAULTS, {}, "faults")


@in_x64
def make_plant(scenario: Scenario) -> tuple[Plant, object]:
    """``(plant, initial state)`` for ``scenario``.

    The rigid body integrates Eq. (1) with the scenario's disturbance (a
    wind as the force ``D w(t)``, :mod:`psta.scenarios.disturbances`; the
    disturbance's parameters are the plant's ``forcing_data``, which a batch
    may replace); the manipulator is the MuJoCo hummingbird with its arm, the
    same disturbance applied to its base (a wind through the rotor drag on
    ``v - w(t)``), and rotors starting at hover speed.  A ``[faults]`` table
    other than :data:`NO_FAULTS` wraps the plant in
    :class:`~psta.sim.faults.FaultyPlant`.
    """
    return with_faults(*_bare_plant(scenario), scenario)


def with_faults(plant: Plant, x0, scenario: Scenario) -> tuple[Plant, object]:
    """``(plant, initial state)`` of the bare ``plant`` at its state ``x0`` with
    ``scenario``'s ``[faults]``: a :class:`~psta.sim.faults.FaultyPlant` (the scenario's
    ``seed``) and its start, or ``plant`` and ``x0`` as they are without faults."""
    faults = scenario.config["faults"]
    if faults == NO_FAULTS:
        return plant, x0
    faulty = FaultyPlant(plant, faults, scenario.config["seed"])
    return faulty, faulty.initial_state(x0)


def _bare_plant(scenario: Scenario):
    d = scenario.disturbance
    if scenario.config["plant"] == "rigid":
        plant = RigidBodyPlant(scenario.vehicle, scenario.dt, scenario.substeps,
                               disturbances.evaluate, forcing_data=d)
        return plant, scenario.initial
    from psta.vehicles.arm_motion import ArmMotion
    from psta.vehicles.manipulator import ManipulatorPlant

    kinds = {term["kind"] for term in scenario.config["disturbance"]}
    # the disturbance's arrays are the plant's forcing data: an input of its compiled loop
    # (the wind's share of evaluate is 0 here, loader: drag = 0; the wind acts through
    # RotorS's rotor drag on v - w, loader: rotor_drag = true)
    ext = disturbances.evaluate if kinds - {"wind"} else None
    wind = disturbances.wind_velocity if "wind" in kinds else None
    m = scenario.config["manipulator"]
    arm = ArmMotion(m["joint"], m["amplitude_rad"], m["frequency_hz"], m["start_s"], m["fade_s"],
                    m["lock_arm"])
    plant = ManipulatorPlant(dt=scenario.dt, timestep_s=m["timestep_s"], arm=arm,
                             rotor_drag=m["rotor_drag"], external=ext, wind=wind,
                             forcing_data=d if ext or wind else None)
    return plant, plant.initial_state(scenario.initial)
