r"""PSTA with an acceleration-level external wrench estimate (``psta-indi``), beyond the paper.

The momentum observer of ``psta-obs`` (:mod:`psta.controllers.observer`)
integrates the momentum balance and is a first-order filter of the external
wrench.  This estimate reads the balance at the acceleration level instead, as
INDI does (Smeur, de Croon, Chu, Control Eng. Practice 73, 2018; Tal & Karaman,
IEEE TCST 2021; :mod:`psta.controllers.indi`): the accelerometer's specific
force ``f_sp`` and the rate derivative against the actuators' modelled wrench,
every signal through the same second-order filter ``H``
(:func:`psta.controllers.indi.lowpass`), so the increments are synchronous:

.. math::

    \hat f &= H[m R f_{sp}] - H[T_{act} R e_3] \quad\text{(world, N)} \\
    \hat M &= J H[\dot\omega] + H[\omega \times J\omega] - H[M_{act}]
        \quad\text{(body, N m)}

(Eq. (1) solved for ``f_ext`` and ``M_ext``; ``T_act, M_act`` the previous
command as the nominal rotors produce it, :func:`psta.controllers.observer.achievable`,
through the first-order motor model).  On a constant external wrench the
estimate is exact in the steady state (``H(0) = 1``).  The PSTA cascade cancels
it as ``psta-obs`` does (``a_des += -f_hat/m``, ``M_u += -M_hat``).  Without a
predictor: ``latency_compensation`` is off.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numpy as np

from psta._jax import jnp
from psta.controllers.base import ControllerContext, ControllerFns, register
from psta.controllers.cascade import _psta_defaults, make_psta
from psta.controllers.indi import (
    FILTER_DAMPING,
    actuators,
    filter_bandwidth,
    filter_step,
    lowpass,
    specific_force,
)
from psta.controllers.observer import OBS_SCHEMA, achievable
from psta.core.arrays import f64
from psta.core.errors import ValidationError
from psta.core.types import Measurement, Reference, Wrench
from psta.schema import Field

E3 = np.array([0.0, 0.0, 1.0])  #: world z (NumPy: no JAX backend at import)


class AccelEstimatorParams(NamedTuple):
    cascade: Any  #: CascadeParams of the inner PSTA cascade
    Ad: jnp.ndarray  #: (2, 2) filter transition over one period
    Bd: jnp.ndarray  #: (2,) filter input over one period
    motor: jnp.ndarray  #: 1 - exp(-T_s / tau_motor) of the actuator model
    model: Any  #: nominal QuadParams (rotor allocation and limits)


class AccelEstimatorState(NamedTuple):
    cascade: Any  #: CascadeState
    force: jnp.ndarray  #: (2, 3) H of m R f_sp - T_act R e3, N (and N/s), world
    rate: jnp.ndarray  #: (2, 3) H of the body rate, rad/s (and rad/s^2)
    moment: jnp.ndarray  #: (2, 3) H of omega x J omega - M_act, N m, body
    act: Wrench  #: modelled actuator output
    prev: Wrench  #: previous command as the nominal actuators can produce it
    started: jnp.ndarray  #: 0.0 before the first step


def estimate(params: AccelEstimatorParams, state: AccelEstimatorState, meas: Measurement):
    """``(state, f_hat N world, M_hat N m body)`` at this step (module docstring).

    The filter is linear, so ``H[a] - H[b] = H[a - b]``: one filter per difference.
    """
    c, go = params.cascade, state.started
    act = actuators(state.act, state.prev, params.motor)
    f = meas.R @ (c.mass * specific_force(meas) - act.thrust * E3)
    force = filter_step(params, state.force, f, go)
    rate = filter_step(params, state.rate, meas.w, go)
    moment = filter_step(params, state.moment, jnp.cross(meas.w, c.J @ meas.w) - act.moment, go)
    st = state._replace(force=force, rate=rate, moment=moment, act=act)
    return st, force[0], c.J @ rate[1] + moment[0]


def psta_indi_step(cascade_step, params: AccelEstimatorParams, state: AccelEstimatorState,
                   meas: Measurement, ref: Reference):
    """The estimate, then the PSTA cascade with it cancelled."""
    st, f_hat, M_hat = estimate(params, state, meas)
    inner, cmd = cascade_step(params.cascade, st.cascade, meas, ref, (f_hat, M_hat))
    st = st._replace(cascade=inner, prev=achievable(params.model, cmd), started=jnp.asarray(1.0))
    return st, cmd


PSTA_INDI_SCHEMA = {
    # no motor lead (psta.controllers.motor_lead): the estimate models the lag of its command
    **{k: v for k, v in OBS_SCHEMA.items() if k not in ("observer", "motor_lead")},
    "estimator": {
        "filter_rad_s": Field("float", None, low=0.0, strict=True,
                              doc="omega_f of the second-order filter H(s)"),
        "filter_damping": Field("float", FILTER_DAMPING, low=0.0, strict=True, doc="zeta_f"),
    },
}


def _defaults(ctx: ControllerContext) -> dict:
    """PSTA's defaults, its position integral included, and INDI's filter
    (:func:`psta.controllers.indi.filter_bandwidth`).

    Unlike ``psta-obs`` (whose momentum estimate is unbiased and which switches the
    integral off), the accelerometer's bias ``b`` enters the estimate as a force
    ``m R b`` that is not there; cancelling it would leave ``|b| / omega_p^2`` of
    position error without the integral (measured with a bias of 0.12 m/s^2 and sensor
    noise on the hummingbird in hover: 15.5 mm peak without, 5.9 mm with it; the 40 %
    sideways step 164 and 162 mm).
    """
    return {**_psta_defaults(ctx._replace(motor_lead=False)),
            "estimator": {"filter_rad_s": filter_bandwidth(ctx.dt, ctx.latency_s)}}


@register("psta-indi", "PSTA cascade + acceleration-level wrench estimate (accelerometer, INDI)",
          PSTA_INDI_SCHEMA, _defaults)
def make_psta_indi(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The PSTA cascade with the acceleration-level estimate fed forward."""
    est = gains["estimator"]
    dt = float(ctx.dt)
    if est["filter_rad_s"] * dt >= np.pi:
        raise ValidationError("controller 'psta-indi' gains", "estimator.filter_rad_s",
                              est["filter_rad_s"], f"< pi / dt = {np.pi / dt:g}")
    inner = make_psta(ctx, {**{k: v for k, v in gains.items() if k != "estimator"},
                            "latency_compensation": False, "motor_lead": False})
    c, m = inner.params, ctx.model
    Ad, Bd = lowpass(est["filter_rad_s"], est["filter_damping"], dt)
    tau_m = float(m.tau_up) if float(m.rotors) > 0.5 else 0.0
    params = AccelEstimatorParams(cascade=c, Ad=f64(Ad), Bd=f64(Bd),
                                  motor=f64(1.0 - np.exp(-dt / tau_m) if tau_m > 0.0 else 1.0),
                                  model=m)
    z23 = f64(np.zeros((2, 3)))
    hover = Wrench(thrust=f64(c.mass * c.g), moment=f64(np.zeros(3)))
    state = AccelEstimatorState(cascade=inner.state, force=z23, rate=z23, moment=z23, act=hover,
                                prev=hover, started=f64(0.0))
    return ControllerFns(name="psta-indi", params=params, state=state,
                         step=functools.partial(psta_indi_step, inner.step), jittable=True,
                         gains={**inner.gains, "estimator": est})
