"""A scenario's batch inputs and its batched rollouts (:mod:`psta.sim.batch`).

:func:`fly_batch` and :func:`prepare_batch` are :func:`psta.sim.batch.batch_rollout`
and :func:`psta.sim.batch.prepare` on the scenario's plant
(:func:`~psta.experiments.plants.make_plant`) and flight
(:func:`~psta.experiments.assembly.flight_spec`); the batched arguments keep
their meaning (``disturbance``: the scenario's
:class:`~psta.scenarios.disturbances.DisturbanceParams`, e.g. from
:func:`seeded_disturbances`).
"""

from __future__ import annotations

from psta._jax import in_x64, jnp
from psta.controllers.base import ControllerFns
from psta.experiments.assembly import flight_spec
from psta.experiments.plants import make_plant
from psta.scenarios import disturbances
from psta.scenarios.disturbances import DisturbanceParams
from psta.scenarios.loader import Scenario
from psta.sim import batch
from psta.sim.batch import BatchProgram, BatchResult, stack


def _engine_inputs(scenario: Scenario):
    if scenario.config["plant"] != "rigid":
        raise ValueError("batch_rollout runs the rigid-body plant only (scenario plant = "
                         f"{scenario.config['plant']!r})")
    plant, x0 = make_plant(scenario)
    return flight_spec(scenario, x0), plant


@in_x64
def prepare_batch(scenario: Scenario, controller: ControllerFns, **kwargs) -> BatchProgram:
    """:func:`psta.sim.batch.prepare` on ``scenario`` (same keyword arguments)."""
    flight, plant = _engine_inputs(scenario)
    return batch.prepare(flight, plant, controller, **kwargs)


@in_x64
def fly_batch(scenario: Scenario, controller: ControllerFns, **kwargs) -> BatchResult:
    """:func:`psta.sim.batch.batch_rollout` on ``scenario`` (same keyword arguments).

    ``vehicle``, ``disturbance`` and ``initial`` replace the scenario's
    ``vehicle``, ``disturbance`` and ``initial`` per run (with sensor faults in
    ``[faults]``, ``initial`` holds each run's
    :class:`~psta.sim.faults.FaultyState`: ``make_plant(sample)[1]``); a scenario with a
    rotor loss or payload step, or the manipulator, raises ``ValueError`` (use
    :func:`~psta.experiments.assembly.fly`).
    """
    flight, plant = _engine_inputs(scenario)
    return batch.batch_rollout(flight, plant, controller, **kwargs)


def seeded_disturbances(scenario: Scenario, seeds) -> DisturbanceParams:
    """The scenario's disturbance redrawn for each seed (batch axis: seeds).

    The ``j``-th seeded term (``gusts``, or ``wind`` with Dryden turbulence)
    gets seed ``seed + j``; the gust arrays are padded to a common length with
    zero-amplitude gusts (which add exactly 0), the turbulence tables have the
    scenario's length already.  Raises ``ValueError`` when the scenario has no
    seeded term.
    """
    terms = scenario.config["disturbance"]

    def seeded(t):
        return t["kind"] == "gusts" or (t["kind"] == "wind" and t["turbulence"] == "dryden")

    if not any(seeded(t) for t in terms):
        raise ValueError(f"scenario '{scenario.name}' has no seeded disturbance term (gusts, "
                         "or wind with turbulence = 'dryden')")
    T = scenario.config["duration_s"]
    built = []
    for seed in seeds:
        j, redrawn = 0, []
        for term in terms:
            if seeded(term):
                term = {**term, "seed": int(seed) + j}
                j += 1
            redrawn.append(term)
        built.append(disturbances.build(redrawn, T, drag=scenario.disturbance.wind_drag))
    n = max(d.gust_t0.shape[0] for d in built)

    def pad(d: DisturbanceParams) -> DisturbanceParams:
        extra = n - d.gust_t0.shape[0]
        return d._replace(gust_t0=jnp.concatenate([d.gust_t0, jnp.zeros(extra)]),
                          gust_len=jnp.concatenate([d.gust_len, jnp.ones(extra)]),
                          gust_amp=jnp.concatenate([d.gust_amp, jnp.zeros((extra, 6))]))

    return stack(pad(d) for d in built)
