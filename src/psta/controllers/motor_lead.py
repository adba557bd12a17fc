r"""Motor-lag inversion: the command led so that the rotors follow it with a shorter lag.

A rotor's speed follows its command through a first-order lag with time constant
``tau_m`` (``tau_up`` speeding up, ``tau_down`` slowing down; RotorS,
:func:`psta.vehicles.rotors.motor_lag`): with the exact discretisation over a
control period ``T_s`` held,

.. math::

    \Omega_{k+1} = \Omega_k + a_m\,(\Omega_{c,k} - \Omega_k),
    \qquad a_m = 1 - e^{-T_s/\tau_m}.

The controller runs the same model on the speeds it sends (open loop, as the
predictor does: the error of a stable lag forgets its start with ``tau_m``) and
sends, per rotor,

.. math::

    \Omega_{c,k} = \mathrm{clip}\Big(\hat\Omega_k + \frac{a_r}{a_m}\,
        (\Omega_{d,k} - \hat\Omega_k),\ 0,\ \Omega_{max}\Big),
    \qquad a_r = 1 - e^{-T_s/\tau_r},

with :math:`\Omega_d = \sqrt{\mathrm{clip}(A^{-1}[f_u; M_u], 0, \Omega_{max}^2)}` the
speeds of the cascade's wrench, so that, unclipped,
:math:`\hat\Omega_{k+1} = \hat\Omega_k + a_r(\Omega_{d,k} - \hat\Omega_k)`: the rotors
follow the demand with the residual time constant ``tau_r`` instead of ``tau_m``
(a lead ``(tau_m s + 1)/(tau_r s + 1)``, exact in discrete time for the nominal
motor).  The sent wrench is :math:`A\,\Omega_c^2`, which the plant's inverse
allocation turns back into :math:`\Omega_c` (exactly with four rotors).  The
clip keeps the model on what the rotors can do, so a saturated lead does not
wind up.

The residual time constant is :func:`psta.controllers.design.residual_motor_lag`,
``tau_r = tau_up / LEAD_RATIO`` (the design rule's "With a motor lead"); the
design rule then counts ``tau_r`` where it counted ``tau_up``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from psta._jax import jnp
from psta.controllers.base import ControllerFns
from psta.controllers.design import has_motor_lag, residual_motor_lag
from psta.core.arrays import f64
from psta.core.types import Wrench
from psta.schema import Field
from psta.vehicles.quadrotor import hover_rotor_speed
from psta.vehicles.rotors import rotor_speed_command

SCHEMA = {
    "motor_lead": Field("bool", None,
                        doc="lead the rotor-speed command over the nominal motor lag "
                            "(psta.controllers.motor_lead; vehicles with rotors and a lag "
                            "only); the default gains then count the residual lag tau_up / "
                            "design.LEAD_RATIO instead of tau_up; default: design.lead_pays "
                            "(a lag longer than the 20 ms default latency budget), off with "
                            "latency_compensation"),
}


class LeadParams(NamedTuple):
    inner: Any  #: the led controller's params
    A: jnp.ndarray  #: (4, n) allocation of the nominal model
    A_inv: jnp.ndarray  #: (n, 4) its inverse
    speed_max: jnp.ndarray  #: rad/s
    tau_up: jnp.ndarray  #: s, motor time constant speeding up
    tau_down: jnp.ndarray  #: s, slowing down
    tau_r: jnp.ndarray  #: s, the residual lag
    dt: jnp.ndarray  #: control period, s


class LeadState(NamedTuple):
    inner: Any  #: the led controller's state
    speed: jnp.ndarray  #: (n,) modelled rotor speeds, rad/s


def alphas(params: LeadParams, xp=jnp) -> tuple:
    """``(a_up, a_down, a_r)``: ``1 - exp(-T_s / tau)`` of each time constant (``xp``: the
    array module, ``numpy`` on the host, :mod:`psta.core.arrays`)."""
    return tuple(-xp.expm1(-params.dt / tau) for tau in (params.tau_up, params.tau_down,
                                                        params.tau_r))


def lead_step(inner_step: Callable, params: LeadParams, state: LeadState, meas, ref):
    """The inner step, then its wrench led over the motor lag (module docstring)."""
    inner, cmd = inner_step(params.inner, state.inner, meas, ref)
    vec = jnp.concatenate([jnp.atleast_1d(cmd.thrust), cmd.moment])
    target = rotor_speed_command(params.A_inv, vec, params.speed_max)
    a_up, a_down, a_r = alphas(params)
    a_m = jnp.where(target > state.speed, a_up, a_down)
    sent = jnp.clip(state.speed + a_r / a_m * (target - state.speed), 0.0, params.speed_max)
    speed = state.speed + a_m * (sent - state.speed)
    out = params.A @ (sent * sent)
    return LeadState(inner=inner, speed=speed), Wrench(thrust=out[0], moment=out[1:])


def led(ctrl: ControllerFns, model, dt: float) -> ControllerFns:
    """``ctrl`` with its command led over ``model``'s motor lag when its gains ask for
    ``motor_lead`` and the model has one (:func:`~psta.controllers.design.has_motor_lag`),
    else ``ctrl`` itself.

    The modelled speeds start at hover (:func:`psta.vehicles.quadrotor.hover_rotor_speed`
    of ``model``).
    """
    if not (ctrl.gains.get("motor_lead") and has_motor_lag(model)):
        return ctrl
    params = LeadParams(inner=ctrl.params, A=f64(model.allocation), A_inv=f64(model.allocation_inv),
                        speed_max=f64(model.rotor_speed_max), tau_up=f64(model.tau_up),
                        tau_down=f64(model.tau_down), tau_r=f64(residual_motor_lag(model)),
                        dt=f64(dt))
    state = LeadState(inner=ctrl.state, speed=f64(hover_rotor_speed(model, np)))
    return ctrl._replace(params=params, state=state, step=functools.partial(lead_step, ctrl.step))
