r"""Latency compensation: the measured state predicted forward over a known delay.

A measurement that arrives ``n`` control periods late describes the vehicle at
``t_{k-n}``; the commands ``u_{k-n}, ..., u_{k-1}`` the controller has sent since
then have acted on the vehicle but are not in it yet.  The predictor replays
them on the controller's own nominal model, from the delayed measurement:

.. math::

    \hat x_k = \Phi_{u_{k-1}} \circ \cdots \circ \Phi_{u_{k-n}}\,(y_{k-n},\ \hat\Omega_{k-n}),

with :math:`\Phi_u` one control period of the rigid-body model with the
command ``u`` held (paper Eq. (1) through the nominal actuators: allocation,
rotor-speed limits, motor lag and clamps; :func:`psta.vehicles.quadrotor.quad_step`,
the one source of those equations) and :math:`\hat\Omega` the rotor speeds,
which no sensor measures: the predictor runs the motor model on the same
commands (open loop; a stable first-order lag forgets its start).  This is
the output predictor of PX4's EKF2 (the estimate at the fusion time horizon
carried to the present over the buffered inputs) and, in the linear case, the
Smith predictor (Smith 1957: the plant's delayed output plus the model's
response to the inputs still in flight).  When the model and the delay are
exact, :math:`\hat x_k` is the true state :math:`x_k`.

The commands sit in a ring buffer of fixed size ``n = round(L / T_s)`` (the
assumed latency ``L`` in control periods), oldest first; a step shifts it
by one (no index arithmetic, no branch).  ``n = 0`` is the identity.  An
external wrench estimate (PSTA-obs: the observer's ``f_hat``, ``M_hat``) may join
the model over the horizon.

Model error over the horizon.  A force the model does not know (a disturbance, a
wrong mass) makes the replay miss ``d L / m`` of velocity for as long as it acts,
and once an integrator cancels it, the commands that cancel it are replayed
without it: a steady bias of the predicted state.  The predictor therefore
replays the last period too, from the previous measurement, and low-passes the
residual into a wrench that joins the model over the horizon (world force,
body moment; time constant :math:`T_e`):

.. math::

    \hat f \leftarrow \hat f + \frac{m}{T_e}\,\big(v_{k-n} - \Phi_{u_{k-n-1}}
        (y_{k-n-1})_v\big), \qquad
    \hat M \leftarrow \hat M + \frac{J}{T_e}\,\big(\omega_{k-n} - \Phi_{u_{k-n-1}}
        (y_{k-n-1})_\omega\big),

so that :math:`\hat f_{k+1} = \hat f_k + \tfrac{T_s}{T_e}(f - \hat f_k)`: a first-order
filter of the unmodelled force, stable for :math:`T_s / T_e < 2`, zero when the
model is exact.  What remains -- jitter, a real delay other than the assumed one,
the lag of that estimate -- stays in the loop; the design rule counts it
(:func:`psta.controllers.design.uncompensated_latency`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from psta._jax import jax, jnp
from psta.controllers.base import ControllerFns
from psta.controllers.design import delay_steps
from psta.core.arrays import f64
from psta.core.types import Measurement, Wrench
from psta.schema import Field, SchemaError
from psta.vehicles.quadrotor import QuadParams, QuadState, hover_rotor_speed, quad_step

#: the options of a controller with a predictor (psta, psmc, psta-obs)
SCHEMA = {
    "latency_compensation": Field(
        "bool", False,
        doc="predict the measured state forward over assumed_latency_s with the commands "
            "already sent (psta.controllers.predictor); the default gains are then designed "
            "for the latency the predictor leaves (psta.controllers.design."
            "uncompensated_latency)"),
    "assumed_latency_s": Field(
        "float", None, low=0.0, high=0.5,
        doc="measurement latency the predictor removes, s, rounded to whole control periods "
            "(default: the scenario's latency_budget_s)"),
    "model_error_time_s": Field(
        "float", 0.1, low=0.0, strict=True,
        doc="time constant T_e of the predictor's estimate of the model error (> dt / 2)"),
}


class PredictorParams(NamedTuple):
    """The model the predictor replays the commands on."""

    model: QuadParams  #: nominal vehicle (mass, inertia, drag, actuators)
    dt: jnp.ndarray  #: control period, s
    error_rate: jnp.ndarray  #: 1 / T_e, 1/s


class PredictorState(NamedTuple):
    """The commands in flight, the previous measurement and the model-error estimate."""

    cmds: Wrench  #: the last n commands, oldest first: thrust (n,) N, moment (n, 3) N m body
    prev: QuadState  #: the previous (delayed) measurement with the modelled rotor speeds
    last: Wrench  #: the command that acted from ``prev`` to the current measurement
    f_hat: jnp.ndarray  #: (3,) unmodelled force, N, world
    M_hat: jnp.ndarray  #: (3,) unmodelled moment, N m, body
    started: jnp.ndarray  #: 0.0 before the first step, then 1.0


class Compensated(NamedTuple):
    """``params`` or ``state`` of a controller behind a predictor."""

    inner: Any  #: the controller's own params / state
    predictor: Any  #: PredictorParams / PredictorState


def predictor_init(model: QuadParams, dt: float, n: int, error_time_s: float = 0.1) -> tuple:
    """``(params, state)`` for ``n`` periods of delay: the buffer holds hover commands
    (``m g``, no moment) and the rotors spin at hover speed, the start of every flight."""
    if not error_time_s > 0.5 * dt:
        raise SchemaError("controller gains", "model_error_time_s", error_time_s,
                          f"> dt / 2 = {0.5 * dt:g} s (stability of the estimate)")
    hover = Wrench(thrust=f64(model.mass * model.g), moment=f64(np.zeros(3)))
    cmds = Wrench(thrust=f64(np.full((n,), hover.thrust)), moment=f64(np.zeros((n, 3))))
    z = f64(np.zeros(3))
    prev = QuadState(p=z, v=z, R=f64(np.eye(3)), w=z,
                     rotor_speed=f64(hover_rotor_speed(model, np)))
    return (PredictorParams(model=model, dt=f64(dt), error_rate=f64(1.0 / error_time_s)),
            PredictorState(cmds=cmds, prev=prev, last=hover, f_hat=z, M_hat=z,
                           started=f64(0.0)))


def _period(params: PredictorParams, x: QuadState, cmd: Wrench, f_ext, m_ext) -> QuadState:
    """One control period of the nominal model with ``cmd`` and the wrench held."""
    return quad_step(params.model, x, cmd, 0.0, params.dt, 1, lambda t: (f_ext, m_ext))[0]


def predict(params: PredictorParams, state: PredictorState, meas: Measurement,
            wrench_ext: tuple | None = None) -> tuple:
    """``(predicted Measurement, state)``: the model-error estimate updated, then the
    buffered commands replayed from ``meas`` (module docstring).

    ``wrench_ext = (f world N, M body N m)``, a known external wrench (an observer's
    estimate), joins the model over the horizon.  Fields of ``meas`` other than the
    pose and velocities pass through unchanged.
    """
    f_ext, m_ext = (jnp.zeros(3), jnp.zeros(3)) if wrench_ext is None else wrench_ext
    go = state.started
    one = _period(params, state.prev, state.last, f_ext + state.f_hat, m_ext + state.M_hat)
    gain = go * params.error_rate
    f_hat = state.f_hat + gain * params.model.mass * (meas.v - one.v)
    M_hat = state.M_hat + gain * params.model.J @ (meas.w - one.w)
    rotor = jnp.where(go > 0.5, one.rotor_speed, state.prev.rotor_speed)
    x0 = QuadState(p=meas.p, v=meas.v, R=meas.R, w=meas.w, rotor_speed=rotor)

    def period(x, cmd):
        return _period(params, x, cmd, f_ext + f_hat, m_ext + M_hat), None

    x, _ = jax.lax.scan(period, x0, state.cmds)
    new = state._replace(prev=x0, f_hat=f_hat, M_hat=M_hat, started=jnp.ones_like(go))
    return meas._replace(p=x.p, v=x.v, R=x.R, w=x.w), new


def push(state: PredictorState, cmd: Wrench) -> tuple:
    """``(state, dropped)``: ``cmd`` enters the buffer, the oldest command leaves it.

    ``dropped`` acts over the period that ends at the next measurement's time
    (``n = 0``: ``cmd`` itself).
    """
    thrust = jnp.concatenate([state.cmds.thrust, jnp.atleast_1d(cmd.thrust)])
    moment = jnp.concatenate([state.cmds.moment, cmd.moment[None]])
    dropped = Wrench(thrust=thrust[0], moment=moment[0])
    return state._replace(cmds=Wrench(thrust=thrust[1:], moment=moment[1:]),
                          last=dropped), dropped


def compensated_step(inner_step: Callable, params: Compensated, state: Compensated,
                     meas: Measurement, ref) -> tuple:
    """A controller step on the predicted measurement: ``(Compensated state, Wrench)``."""
    now, pred = predict(params.predictor, state.predictor, meas)
    inner, cmd = inner_step(params.inner, state.inner, now, ref)
    pred, _ = push(pred, cmd)
    return Compensated(inner=inner, predictor=pred), cmd


def compensated(ctrl: ControllerFns, model: QuadParams, dt: float) -> ControllerFns:
    """``ctrl`` behind a predictor over its ``assumed_latency_s`` when its gains ask for
    ``latency_compensation`` (:data:`SCHEMA`), else ``ctrl`` itself."""
    g = ctrl.gains
    if not g.get("latency_compensation"):
        return ctrl
    pp, ps = predictor_init(model, dt, delay_steps(g["assumed_latency_s"], dt),
                            g["model_error_time_s"])
    return ctrl._replace(params=Compensated(inner=ctrl.params, predictor=pp),
                         state=Compensated(inner=ctrl.state, predictor=ps),
                         step=functools.partial(compensated_step, ctrl.step))
