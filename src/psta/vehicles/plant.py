"""The plant interface shared by the rigid-body quadrotor and the MuJoCo manipulator.

A plant advances one *control period* with a held command and reports what a
vehicle measures.  Controllers only ever see :class:`Measurement` and the
reference, so every controller runs on every plant unchanged.

``jittable`` plants are pure JAX (the runner compiles them into ``lax.scan``);
others (MuJoCo) are stepped from a Python loop with the same calls.
"""

from __future__ import annotations

from typing import Any, Protocol

from psta._jax import jnp
from psta.vehicles.quadrotor import (
    ExternalWrench,
    QuadParams,
    QuadState,
    measure,
    no_external,
    quad_step,
)
from psta.vehicles.types import Measurement, Wrench


class Plant(Protocol):
    """What the closed-loop runner needs from a plant."""

    jittable: bool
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
        ``t -> (f_ext world N, M_ext body N m)``.
    """

    jittable = True

    def __init__(self, params: QuadParams, dt: float, substeps: int = 1,
                 external: ExternalWrench = no_external):
        self.params, self.dt, self.substeps = params, float(dt), int(substeps)
        self.external = external

    def step(self, state: QuadState, cmd: Wrench, t):
        return quad_step(self.params, state, cmd, t, self.dt, self.substeps, self.external)

    def measure(self, state: QuadState) -> Measurement:
        return measure(state)


def zero_wrench() -> Wrench:
    """A zero command (N, N m)."""
    return Wrench(thrust=jnp.asarray(0.0), moment=jnp.zeros(3))
