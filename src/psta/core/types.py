"""Typed records exchanged between plants, controllers, trajectories and the engine.

Frames: world z up (ENU-like: x, y horizontal, z up); body FLU (x forward,
y left, z up); ``R`` maps body to world.
"""

from __future__ import annotations

from typing import NamedTuple

from psta._jax import jnp


class Wrench(NamedTuple):
    """Collective thrust along body z and moment in the body frame."""

    thrust: jnp.ndarray  #: N, along +z body
    moment: jnp.ndarray  #: (3,) N m, body frame


class Measurement(NamedTuple):
    """What a real vehicle measures: pose and velocities of the base, and its accelerometer.

    ``f_sp`` is the specific force an accelerometer at the base reads,
    ``R^T (dv/dt + g e3)`` (body, m/s^2: ``+g e3`` in hover).  It is ``None``
    where the source has none (a log, the :mod:`psta.api` input vector, the
    firmware's replay); the controllers that need it say so when built on such a
    source (:func:`psta.controllers.indi.specific_force`).
    """

    p: jnp.ndarray  #: (3,) position of the centre of mass, m, world
    v: jnp.ndarray  #: (3,) velocity, m/s, world
    R: jnp.ndarray  #: (3, 3) attitude, body -> world
    w: jnp.ndarray  #: (3,) angular velocity, rad/s, body
    f_sp: jnp.ndarray | None = None  #: (3,) specific force, m/s^2, body (accelerometer)


class Reference(NamedTuple):
    """Desired flat outputs and their derivatives at one instant (world frame)."""

    p: jnp.ndarray  #: (3,) m
    v: jnp.ndarray  #: (3,) m/s
    a: jnp.ndarray  #: (3,) m/s^2
    j: jnp.ndarray  #: (3,) m/s^3
    yaw: jnp.ndarray  #: rad
    yaw_rate: jnp.ndarray  #: rad/s
