"""The plant interface shared by the rigid-body quadrotor and the MuJoCo manipulator.

A plant advances one *control period* with a held command and reports what a
vehicle measures.  Controllers only ever see :class:`Measurement` and the
reference, so every controller runs on every plant unchanged.

A plant declares what else it can do in :attr:`Plant.capabilities`
(:class:`PlantCapabilities`), and :func:`psta.sim.runner.loop_path` chooses
the loop from that declaration: ``jittable`` plants are pure JAX (the runner
compiles them into ``lax.scan``); a plant with a compiled period and host
stepping (MuJoCo) runs one compiled call and one host step per period, or the
whole loop compiled when it also has a native handle; any other plant is
stepped from a Python loop with the same calls.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple, Protocol

from psta._jax import jnp
from psta.core.types import Measurement, Wrench
from psta.vehicles.quadrotor import (
    ExternalWrench,
    QuadParams,
    QuadState,
    measure,
    no_external,
    quad_step,
)


class PlantCapabilities(NamedTuple):
    """What a plant can do beyond :class:`Plant`'s ``step`` and ``measure``.

    Each flag promises the methods it names; :func:`psta.sim.runner.loop_path`
    reads them (never ``hasattr``) to choose the loop.
    """

    #: ``step``, ``measure`` (and ``truth``) are pure JAX: the whole loop is one ``lax.scan``
    jittable: bool = False
    #: the pure part of a period compiles apart from the physics: ``actuation_at(state, cmd,
    #: t, data)``, ``measure_traced``, ``pack``/``unpack`` (state <-> flat vector) and
    #: ``forcing_data`` (the disturbance's arrays, an input of the compiled part)
    compiled_period: bool = False
    #: the physics of a period runs on the host: ``advance(state, actuation, t)``
    host_stepping: bool = False
    #: the host physics may run inside a compiled program: ``compiled_handle(log)`` gives a
    #: handle (or None and why not, at run time), ``mujoco_controls``, ``compiled_advance``
    native_handle: bool = False


class Plant(Protocol):
    """What the closed-loop runner needs from a plant."""

    capabilities: PlantCapabilities  #: what else it can do (:class:`PlantCapabilities`)
    dt: float  #: control period, s
    params: QuadParams  #: nominal rigid-body parameters (mass, inertia, limits)

    def step(self, state: Any, cmd: Wrench, t) -> tuple[Any, Wrench]:
        """State after ``dt`` with ``cmd`` held from time ``t``, and the applied wrench."""

    def measure(self, state: Any) -> Measurement:
        """Pose and velocities of the base."""


class RigidBodyPlant:
    """Eq. (1) plant (:mod:`psta.vehicles.quadrotor`) as a :class:`Plant`.

    Parameters
    ----------
    params : QuadParams
        Vehicle parameters.
    dt : float
        Control period, s.
    substeps : int
        Plant sub-steps per control period.
    external : callable, optional
        ``t -> (f_ext world N, M_ext body N m)``; with ``forcing_data``,
        ``(forcing_data, t) -> (f_ext, M_ext)``.
    forcing_data : pytree, optional
        The arrays ``external`` reads (a disturbance's parameters): a batch
        (:mod:`psta.sim.batch`) can then replace them per run.
    """

    capabilities = PlantCapabilities(jittable=True)

    def __init__(self, params: QuadParams, dt: float, substeps: int = 1,
                 external: ExternalWrench = no_external, forcing_data=None):
        self.params, self.dt, self.substeps = params, float(dt), int(substeps)
        self.external, self.forcing_data = external, forcing_data

    @property
    def forcing(self) -> ExternalWrench:
        """``t -> (f_ext world N, M_ext body N m)`` of this plant."""
        if self.forcing_data is None:
            return self.external
        return functools.partial(self.external, self.forcing_data)

    def step(self, state: QuadState, cmd: Wrench, t):
        return quad_step(self.params, state, cmd, t, self.dt, self.substeps, self.forcing)

    def measure(self, state: QuadState) -> Measurement:
        return measure(state)


def zero_wrench() -> Wrench:
    """A zero command (N, N m)."""
    return Wrench(thrust=jnp.asarray(0.0), moment=jnp.zeros(3))
