"""The arm's choreography: the servo set-point schedule of the MuJoCo manipulator.

One joint moves sinusoidally with a smooth amplitude fade-in, the others hold
their home angles (the paper's Section V experiment).
:class:`~psta.vehicles.manipulator.ManipulatorPlant` only evaluates the
schedule it is given (any object with a pure-JAX ``setpoints(home, t)``) and
steps the physics; ``[manipulator]`` in a scenario names the schedule's fields.
"""

from __future__ import annotations

from dataclasses import dataclass

from psta._jax import jnp
from psta.core.errors import ValidationError


def smooth_fade(x):
    """Quintic smooth step ``10 x^3 - 15 x^4 + 6 x^5`` on ``[0, 1]`` (0 below, 1 above).

    Continuous up to the second derivative, so the faded-in set point has a
    continuous acceleration.
    """
    x = jnp.clip(jnp.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


@dataclass(frozen=True)
class ArmMotion:
    """Set-point schedule of the arm (one joint moves sinusoidally, the others hold home)."""

    joint: int  #: 1..6, the joint that moves (2 = shoulder pitch)
    amplitude_rad: float  #: rad
    frequency_hz: float  #: Hz
    start_s: float  #: s, when the motion starts
    fade_s: float  #: s, duration of the smooth amplitude fade-in (0 = none)
    lock_arm: bool = False  #: True: every joint holds home, whatever the above

    def __post_init__(self):
        if not 1 <= int(self.joint) <= 6:
            raise ValidationError("manipulator", "joint", self.joint, "an integer 1..6")

    def setpoints(self, home, t):
        """Joint set points at times ``t`` (pure JAX).

        ``q_j(t) = home_j + a s(t) sin(2 pi f (t - t_0))`` for ``t >= t_0`` with
        ``s`` the fade-in :func:`smooth_fade` over ``fade_s``; every other joint
        (all of them with ``lock_arm``) holds ``home``.

        Parameters
        ----------
        home : (6,) array_like
            Home angles, rad.
        t : float or (n,) array_like
            Times, s.

        Returns
        -------
        (6,) or (n, 6) array
            Set points, rad.
        """
        t = jnp.asarray(t, dtype=float)
        tau = t - self.start_s
        fade = max(self.fade_s, 1e-12)  # fade_s = 0: a step at start_s (sin(0) = 0, continuous)
        scale = smooth_fade(tau / fade)
        offset = self.amplitude_rad * scale * jnp.sin(2.0 * jnp.pi * self.frequency_hz * tau)
        offset = jnp.where(tau >= 0.0, offset, 0.0) * (0.0 if self.lock_arm else 1.0)
        q = jnp.broadcast_to(jnp.asarray(home, dtype=float), (*t.shape, 6))
        return q.at[..., int(self.joint) - 1].add(offset)


#: the schedule that holds every joint at home
HOLD = ArmMotion(joint=1, amplitude_rad=0.0, frequency_hz=0.0, start_s=0.0, fade_s=0.0,
                 lock_arm=True)
