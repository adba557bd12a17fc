r"""PSTA with a momentum-based external wrench observer (``psta-obs``), beyond the paper.

The paper's future work names disturbance estimation.  This is the
generalised-momentum observer of Ruggiero et al. (ICRA 2014), in discrete
time, feeding its estimate forward into the PSTA cascade:

.. math::

    \hat f_k &= K_f \Big( m v_k - m v_0 - \sum_{j<k} h\,
        (f_{u,j} \tfrac{1}{2}(R_j + R_{j+1}) e_3 - m g e_3 + \hat f_j) \Big)
        \quad\text{(world, N)} \\
    \hat M_k &= K_M \Big( J\omega_k - J\omega_0 - \sum_{j<k} h\,
        (M_{u,j} - \tfrac{1}{2}(\omega_j \times J\omega_j
        + \omega_{j+1} \times J\omega_{j+1}) + \hat M_j) \Big) \quad\text{(body, N m)}

(the held command's thrust axis and the gyroscopic term by the trapezoidal rule
over the step: the rectangle rule with ``R_j`` alone leaves an error
proportional to the rotation within the step, measured as a 0.7 % ripple of the
estimate while the vehicle still turns), so that ``f_hat_k = (1 - K_f h)
f_hat_{k-1} + K_f h f_ext``: a first-order filter of the true external wrench
with time constant ``1/K_f`` (and ``1/K_M``), stable for ``K h < 2``. The
"known" wrench is the controller's own previous command as the nominal actuators
can produce it (:func:`achievable`: rotor-speed limits, then the clamps), so
anything the model does not know -- drag, a wrong mass, rotor lag, an arm's
reaction -- is estimated with the disturbance. The cascade cancels the estimate:
``a_des += -f_hat/m`` and ``M_u += -M_hat`` (:func:`cascade_step`'s
``wrench_ff``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from psta._jax import jnp
from psta.controllers import design, motor_lead, predictor
from psta.controllers.base import ControllerContext, ControllerFns, motor_lead_of, register
from psta.controllers.cascade import PSTA_SCHEMA, _psta_defaults, make_psta
from psta.core.arrays import f64
from psta.core.errors import ValidationError
from psta.core.types import Measurement, Reference, Wrench
from psta.schema import Field
from psta.vehicles.quadrotor import clamp_wrench

E3 = np.array([0.0, 0.0, 1.0])  #: world z (NumPy: no JAX backend at import)


class ObserverParams(NamedTuple):
    cascade: Any  #: CascadeParams of the inner PSTA cascade
    K_f: jnp.ndarray  #: force observer gain, 1/s
    K_M: jnp.ndarray  #: moment observer gain, 1/s
    model: Any  #: the nominal QuadParams (rotor allocation and limits)
    predictor: Any = None  #: PredictorParams with latency_compensation, else None


class ObserverState(NamedTuple):
    cascade: Any  #: CascadeState
    f_hat: jnp.ndarray  #: (3,) estimated external force, N, world
    M_hat: jnp.ndarray  #: (3,) estimated external moment, N m, body
    sum_f: jnp.ndarray  #: (3,) running integral of the known force + f_hat, N s
    sum_m: jnp.ndarray  #: (3,) running integral of the known moment + M_hat, N m s
    p0: jnp.ndarray  #: (3,) initial linear momentum, kg m/s
    q0: jnp.ndarray  #: (3,) initial angular momentum, body, kg m^2/s
    prev: Wrench  #: previous command as applied by the model (clipped)
    R_prev: jnp.ndarray  #: (3, 3) previous attitude
    w_prev: jnp.ndarray  #: (3,) previous body rate, rad/s
    started: jnp.ndarray  #: 0.0 before the first step
    predictor: Any = None  #: PredictorState with latency_compensation, else None


def observer_update(params: ObserverParams, state: ObserverState, meas: Measurement):
    """The wrench estimate at this step (module docstring)."""
    c = params.cascade
    h, m, J = c.dt, c.mass, c.J
    go = state.started
    # trapezoidal over the held step: the thrust axis turns from R_prev e3 to R e3
    axis = 0.5 * (state.R_prev + meas.R) @ E3
    gyro = 0.5 * (jnp.cross(state.w_prev, J @ state.w_prev) + jnp.cross(meas.w, J @ meas.w))
    known_f = state.prev.thrust * axis - m * c.g * E3
    known_M = state.prev.moment - gyro
    sum_f = go * (state.sum_f + h * (known_f + state.f_hat))
    sum_m = go * (state.sum_m + h * (known_M + state.M_hat))
    p_now, q_now = m * meas.v, J @ meas.w
    p0 = jnp.where(go > 0.5, state.p0, p_now)
    q0 = jnp.where(go > 0.5, state.q0, q_now)
    f_hat = params.K_f * (p_now - p0 - sum_f)
    M_hat = params.K_M * (q_now - q0 - sum_m)
    return state._replace(f_hat=f_hat, M_hat=M_hat, sum_f=sum_f, sum_m=sum_m, p0=p0, q0=q0)


def achievable(model, cmd: Wrench) -> Wrench:
    """The wrench the nominal actuators can produce for ``cmd`` (no lag).

    With rotors: ``A clip(A^{-1} [f; M], 0, Omega_max^2)``; then the clamps.
    Feeding the observer the *commanded* wrench instead would make it read
    every rotor saturation as an external wrench and wind up (measured: the
    hummingbird under sensor noise diverged, 2.5 m).
    """
    vec = jnp.concatenate([jnp.atleast_1d(cmd.thrust), cmd.moment])
    sq = jnp.clip(model.allocation_inv @ vec, 0.0, model.rotor_speed_max**2)
    out = model.allocation @ sq
    rotors = model.rotors > 0.5
    w = Wrench(thrust=jnp.where(rotors, out[0], cmd.thrust),
               moment=jnp.where(rotors, out[1:], cmd.moment))
    return clamp_wrench(model, w)


def psta_obs_step(cascade_step, params: ObserverParams, state: ObserverState,
                  meas: Measurement, ref: Reference):
    """Observer update, then the PSTA cascade with the estimate cancelled.

    With ``latency_compensation`` (:mod:`psta.controllers.predictor`) the observer runs
    on the delayed measurement with the command that acted over its period (the one
    leaving the predictor's buffer), and the cascade on the predicted state, the
    estimate joining the model over the horizon.
    """
    st = observer_update(params, state, meas)
    wrench = (st.f_hat, st.M_hat)
    pred, sent = st.predictor, None
    if params.predictor is not None:  # structure, fixed when built (not a data branch)
        meas_now, pred = predictor.predict(params.predictor, pred, meas, wrench)
    else:
        meas_now = meas
    inner, cmd = cascade_step(params.cascade, st.cascade, meas_now, ref, wrench)
    if params.predictor is not None:
        pred, sent = predictor.push(pred, cmd)
    applied = achievable(params.model, cmd if sent is None else sent)
    st = st._replace(cascade=inner, prev=applied, R_prev=meas.R, w_prev=meas.w,
                     started=jnp.asarray(1.0), predictor=pred)
    return st, cmd


OBS_SCHEMA = {
    **PSTA_SCHEMA,
    "observer": {
        "force_gain_per_s": Field("float", 20.0, low=0.0, strict=True,
                                  doc="K_f: the force estimate's time constant is 1/K_f"),
        "moment_gain_per_s": Field("float", 20.0, low=0.0, strict=True,
                                   doc="K_M: the moment estimate's time constant is 1/K_M"),
    },
}


def _obs_defaults(ctx: ControllerContext) -> dict:
    r"""PSTA's defaults with the estimate in charge of the steady error; observer gains.

    .. math::

        K_f = K_M = \min\big(2\,\omega_a,\ 0.1 / \tau_{motor},\ 0.5 / T_s\big)

    with ``tau_motor`` the motor's own ``tau_up`` (also behind a motor lead: a faster
    estimate flips ``manipulator-ellipse`` at 32/s with the lead and without it) and
    ``omega_a`` the slower roll/pitch design frequency
    (:func:`psta.controllers.design.design_point`): an estimate twice as fast
    as the attitude loop, but no faster than a tenth of the motor's bandwidth
    and with the discrete filter pole ``1 - K T_s`` at 0.5 or above.  The
    position loop's integral gain is 0 (the estimate removes a steady force;
    both together overshoot: 9.9 against 8.5 mm RMSE on ``paper-circle``).
    ``omega_d`` keeps PSTA's default source, the reference's own attitude:
    ``"feedforward"`` (the reference plus the cancelled estimate) follows the
    rotation of the thrust axis under a rotating disturbance (``paper-circle``:
    3.9 against 26.7 mm RMSE, noise-free, which is why that scenario file sets
    it) but differentiates the estimate's noise twice with the angular
    acceleration feed-forward (``hummingbird-circle`` under sensor noise:
    308 mm against 3.3 mm).  The
    observer is fed the *commanded* wrench as the actuators can produce it,
    not the lagged one, so with a 12.5 ms motor lag a faster estimate chases
    the difference and the moments chatter (measured on manipulator-ellipse
    with the earlier fixed gains: 48 N m/s of moment total variation at 20/s
    against 0.09 at 5/s).
    """
    d = design.design_point(ctx.model, ctx.dt, ctx.latency_s, motor_lead=motor_lead_of(ctx))
    k = min(2.0 * float(min(d.omega_att[0], d.omega_att[1])), 0.5 / float(ctx.dt))
    if d.rotors and float(ctx.model.tau_up) > 0.0:
        k = min(k, 0.1 / float(ctx.model.tau_up))
    g = _psta_defaults(ctx)  # H and F1 follow the gains as given (psta.controllers.cascade._derive)
    return {**g, "position": {**g["position"], "L": 0.0},
            "observer": {"force_gain_per_s": k, "moment_gain_per_s": k}}


@register("psta-obs", "PSTA cascade + momentum-based external wrench observer (Ruggiero 2014)",
          OBS_SCHEMA, _obs_defaults)
def make_psta_obs(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The PSTA cascade with the observer's estimate fed forward."""
    import functools

    obs = gains["observer"]
    for name, k in (("force_gain_per_s", obs["force_gain_per_s"]),
                    ("moment_gain_per_s", obs["moment_gain_per_s"])):
        if k * ctx.dt >= 2.0:
            raise ValidationError("controller 'psta-obs' gains", f"observer.{name}", k,
                                  f"< 2 / dt = {2.0 / ctx.dt:g} (stability of the filter)")
    inner = make_psta(ctx, {**{k: v for k, v in gains.items() if k != "observer"},
                            "latency_compensation": False, "motor_lead": False})
    c = inner.params
    z = f64(np.zeros(3))
    state = ObserverState(cascade=inner.state, f_hat=z, M_hat=z, sum_f=z, sum_m=z, p0=z, q0=z,
                          prev=Wrench(thrust=f64(c.mass * c.g), moment=z),
                          R_prev=f64(np.eye(3)), w_prev=z, started=f64(0.0))
    params = ObserverParams(cascade=c, K_f=f64(obs["force_gain_per_s"]),
                            K_M=f64(obs["moment_gain_per_s"]), model=ctx.model)
    if gains["latency_compensation"]:
        pp, ps = predictor.predictor_init(
            ctx.model._replace(mass=c.mass), ctx.dt,
            design.delay_steps(gains["assumed_latency_s"], ctx.dt), gains["model_error_time_s"])
        params, state = params._replace(predictor=pp), state._replace(predictor=ps)
    built = ControllerFns(name="psta-obs", params=params, state=state,
                          step=functools.partial(psta_obs_step, inner.step), jittable=True,
                          gains={**inner.gains, **{k: gains[k] for k in predictor.SCHEMA},
                                 "motor_lead": gains["motor_lead"], "observer": obs})
    return motor_lead.led(built, ctx.model, ctx.dt)
