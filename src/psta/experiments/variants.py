"""A sweep sample's scenario: the sweep's scenario with the sample's values, through the loader.

A sample is ``{parameter path: value}`` with the paths of :mod:`psta.sweep.spec`.
:func:`scenario_values` states it in the scenario's own fields (what a
``--set`` would write: ``vehicle.mass_kg``, ``disturbance.0.amplitude``,
``initial.position_m``, ``faults.position_noise_m``, ``seed``), and
:func:`make_variant` builds the scenario again from them
(:func:`psta.scenarios.loader.rebuilt`: the same validation as a scenario file
and ``--set``, so a sample the loader would refuse fails with its message).
A sample changes the true plant only: the controllers keep the sweep scenario's
nominal model (:attr:`~psta.scenarios.loader.Scenario.model`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from psta.scenarios.disturbances import DisturbanceParams
from psta.scenarios.loader import Scenario, rebuilt
from psta.vehicles.quadrotor import QuadParams, QuadState

#: what ``disturbance.N.amplitude_scale`` scales in each kind (a wind: its whole velocity;
#: other kinds: ``value``)
AMPLITUDES = {"sinusoid": ("amplitude",), "gusts": ("amplitude_N", "amplitude_Nm"),
              "wind": ("mean_m_s", "amplitude_m_s", "sigma_m_s")}
#: ``initial.OFFSET.AXIS``: the ``[initial]`` field each offset adds to
OFFSETS = {"position_offset_m": "position_m", "velocity_offset_m_s": "velocity_m_s",
           "rpy_offset_rad": "rpy_rad", "angular_velocity_offset_rad_s": "angular_velocity_rad_s"}
AXES = {"x": 0, "y": 1, "z": 2, "roll": 0, "pitch": 1, "yaw": 2}


class Variant(NamedTuple):
    """The scenario as one sample changes it (its true plant, disturbance, start, faults)."""

    scenario: Scenario  #: the sweep's scenario rebuilt with the sample's values

    @property
    def vehicle(self) -> QuadParams:
        """The true plant's parameters."""
        return self.scenario.vehicle

    @property
    def disturbance(self) -> DisturbanceParams:
        return self.scenario.disturbance

    @property
    def initial(self) -> QuadState:
        """The initial state (rotors at the true plant's hover speed, as the loader starts
        them)."""
        return self.scenario.initial

    @property
    def faults(self) -> dict:
        """The validated ``[faults]`` table."""
        return self.scenario.config["faults"]

    @property
    def seed(self) -> int:
        """The scenario seed (the noise stream)."""
        return int(self.scenario.config["seed"])


def scenario_values(sc: Scenario, values: dict) -> dict:
    """A sample's ``values`` as ``{scenario field: value}`` (module docstring).

    Scales multiply the true mass (kg) and inertia (kg m^2) and a term's
    amplitude (N, N m or m/s, :data:`AMPLITUDES`); ``frequency_hz`` (Hz) and
    ``time_s`` (s) replace, ``phase_offset_rad`` (rad) and the
    ``initial.*_offset_*`` (m, m/s, rad, rad/s) add; noise values (m, m/s,
    rad, rad/s) and ``latency_steps`` replace the ``[faults]`` ones;
    ``faults.noise_seed`` is the scenario ``seed``.
    """
    cfg, out = sc.config, {}
    initial = {}
    for path, val in values.items():
        parts = path.split(".")
        if path == "vehicle.mass_scale":
            out["vehicle.mass_kg"] = float(val) * float(sc.vehicle.mass)
        elif path == "vehicle.inertia_scale":
            out["vehicle.inertia_kgm2"] = (float(val) * np.asarray(sc.vehicle.J)).tolist()
        elif parts[0] == "disturbance":
            i, what = int(parts[1]), parts[2]
            term, key = cfg["disturbance"][i], f"disturbance.{i}."
            if what == "amplitude_scale":
                for name in AMPLITUDES.get(term["kind"], ("value",)):
                    a = term.get(name)
                    if a is not None:
                        out[key + name] = ([x * val for x in a] if isinstance(a, list)
                                           else a * val)
            elif what == "frequency_hz":
                out[key + "frequency_hz"] = [float(val)] * 3
            elif what == "phase_offset_rad":
                out[key + "phase_rad"] = [p + val for p in term["phase_rad"]]
            elif what == "time_s":
                out[key + "time_s"] = float(val)
            elif what == "seed":
                out[key + "seed"] = int(val)
        elif path == "faults.noise_seed":
            out["seed"] = int(val)
        elif path == "faults.latency_steps":
            out[path] = int(val)
        elif parts[0] == "faults":
            out[path] = float(val)
        elif parts[0] == "initial":
            field = OFFSETS[parts[1]]
            start = initial.setdefault(field, list(cfg["initial"][field]))
            start[AXES[parts[2]]] += float(val)
    out.update({f"initial.{k}": v for k, v in initial.items()})
    return out


def make_variant(sc: Scenario, values: dict) -> Variant:
    """``sc`` with a sample's ``values`` (:func:`scenario_values`), validated and built by
    the loader; the controllers' nominal model stays ``sc.model``."""
    built = rebuilt(sc, scenario_values(sc, values), f"scenario {sc.name} (sweep sample)")
    return Variant(dataclasses.replace(built, model=sc.model))
