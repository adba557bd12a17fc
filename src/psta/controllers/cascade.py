"""The cascaded proxy-based controller of Section III-C, generic over the 1-D law.

One implementation serves the PSTA cascade (paper) and the PSMC cascade
(its predecessor): the per-axis law is a :class:`Law1D`.

Outer loop (position, world frame), per axis:

.. math::

    \\sigma_{tran} = (p_d - p) + H_p (\\dot p_d - \\dot p), \\qquad
    a_{des} = \\mathrm{LAW}(\\sigma_{tran}) + g e_3 + \\ddot p_d

(erratum 6: gravity and the feed-forward added; the paper prints
``a_des = PSTA(sigma_tran)``), thrust ``f_u = m a_des . R e_3``.

Thrust and tilt limits are handled on purpose, with vertical priority:
the z law's output is bounded so that ``a_des,z`` stays in
``[a_z,min, T_max/m]``; the horizontal part is then limited to the disk
``|a_des,xy| <= min(sqrt((T_max/m)^2 - a_z^2), a_z tan(tilt_max))`` by a
radial projection, and every bound is fed back to the laws as their
run-time saturation, so their conditioned integrators see it (no wind-up).

Desired attitude (Lee et al. 2010): ``b_3d = a_des/|a_des|``,
``b_1d = (cos psi_d, sin psi_d, 0)``, ``b_2d = b_3d x b_1d / |.|``,
``R_d = [b_2d x b_3d, b_2d, b_3d]``; ``omega_d`` from the finite difference
of ``R_d`` between control steps (``omega_d_method = "difference"``), or, for
the reference's attitude, exactly from the reference's jerk and yaw rate
(``"analytic"``, :func:`psta.controllers.control_math.attitude_and_rate`: no
rounding of ``R_d`` divided by the step, what float32 at 1 kHz needs; the
default ``"auto"`` takes it for the reference's attitude and the difference
otherwise), then clipped and low-passed by a critically damped filter whose state is also
its rate ``dw_d/dt`` (``omega_d_filter_s``, :func:`psta.controllers.control_math.rate_filter`;
by default only the difference is filtered, so that float32 rounding does not reach the
moments through two differences at a high control rate).

Inner loop (attitude, body frame), per body axis:

.. math::

    e_R = \\tfrac12 (R_d^T R - R^T R_d)^\\vee, \\quad
    e_\\omega = \\omega - R^T R_d \\omega_d, \\quad
    \\sigma_{rot} = -(e_R + H_a e_\\omega)

(erratum 7: the sign, since ``e_R`` is actual minus desired; erratum 8: this
is the inner loop and its components are body axes 1, 2, 3), and
``M_u = J LAW(sigma_rot) + omega x J omega`` (the gyroscopic feed-forward of
Lee et al.; the paper prints ``J PSTA``).  The moment clamps bound each law.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from psta._jax import jax, jnp
from psta.controllers import control_math as cm
from psta.controllers import design, motor_lead, predictor
from psta.controllers.base import ControllerContext, ControllerFns, motor_lead_of, register
from psta.core.arrays import f64
from psta.core.types import Measurement, Reference, Wrench
from psta.geometry import so3
from psta.laws.psmc import psmc_init, psmc_params, psmc_step
from psta.laws.psta import SCHEMES, psta_init, psta_params, psta_step
from psta.schema import REQUIRED, Field, SchemaError

E3 = np.array([0.0, 0.0, 1.0])  #: world z (NumPy: no JAX backend at import)


class Law1D(NamedTuple):
    """A 1-D law as the cascade uses it: ``step(params, state, sigma, lo, hi)``."""

    step: Callable
    init: Callable


class CascadeParams(NamedTuple):
    """Gains and nominal model of the cascade (arrays; batchable)."""

    pos: Any  #: law params, 3 channels (x, y, z world), output m/s^2
    att: Any  #: law params, 3 channels (body axes), output rad/s^2
    mass: jnp.ndarray  #: nominal total mass, kg
    J: jnp.ndarray  #: (3, 3) nominal inertia, kg m^2
    g: jnp.ndarray  #: m/s^2
    thrust_min: jnp.ndarray  #: N, lowest thrust the cascade commands
    thrust_max: jnp.ndarray  #: N
    moment_max: jnp.ndarray  #: (3,) N m
    rotors: jnp.ndarray  #: 1.0 when the model has rotors (the mixer's headroom bounds moments)
    mixer_inv: jnp.ndarray  #: (4, 4) inverse allocation of the nominal model
    rotor_sq_max: jnp.ndarray  #: (rad/s)^2, largest squared rotor speed
    tan_tilt_max: jnp.ndarray  #: tangent of the largest commanded tilt
    omega_d_max: jnp.ndarray  #: rad/s, clip of the finite-difference omega_d
    omega_d_alpha: jnp.ndarray  #: smoothing factor of omega_d, dt / (tau + dt)
    omega_d_source: jnp.ndarray  #: (2,) [from a feed-forward attitude, include the estimate]
    omega_d_analytic: jnp.ndarray  #: 1.0: omega_d of the feed-forward attitude from its rates
    braking: jnp.ndarray  #: (4,) braking share of the range for x, y, z, attitude
    horizontal_reserve: jnp.ndarray  #: share of the hover tilt budget z may not take from xy
    approach_ratio: jnp.ndarray  #: descent speed-up at most this times the braking capability
    angular_ff: jnp.ndarray  #: 1.0: feed the desired angular acceleration forward (Lee 2010)
    dt: jnp.ndarray  #: control period, s


class CascadeState(NamedTuple):
    pos: Any  #: position law state, 3 channels
    att: Any  #: attitude law state, 3 channels
    R_d: jnp.ndarray  #: (3, 3) previous attitude omega_d is differenced from
    started: jnp.ndarray  #: 0.0 before the first step, then 1.0
    w_d: jnp.ndarray  #: (3,) filtered desired angular velocity, rad/s, desired body frame
    wdot_d: jnp.ndarray  #: (3,) its rate (control_math.rate_filter), rad/s^2


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (3,))[idx], tree)


def _join(xy, z):
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), xy, z)


def position_loop(law: Law1D, params: CascadeParams, state, meas: Measurement, ref: Reference,
                  accel_ff=0.0):
    """Outer loop: law states and the total desired acceleration ``a_des`` (world, m/s^2).

    The limits come from :mod:`psta.controllers.control_math`, in this order:

    1. the error is shaped for braking
       (:func:`~psta.controllers.control_math.shaped_error`);
    2. a dry run of the horizontal law gives its unlimited demand ``d_xy``;
    3. the vertical law runs inside
       :func:`~psta.controllers.control_math.vertical_bounds` of that demand
       (vertical priority with a horizontal reserve; no descent that would
       starve the horizontal demand of thrust);
       raised in a descent by :func:`~psta.controllers.control_math.descent_floor`;
    4. the horizontal law runs again with its output projected onto
       :func:`~psta.controllers.control_math.lateral_ceiling` of the vertical
       command, the projection fed back as the law's run-time bound.

    ``accel_ff`` (world, m/s^2) is added to the feed-forward, e.g. ``-f_ext_hat / m``
    from a disturbance observer.
    """
    p = params
    H = jnp.broadcast_to(p.pos.H, (3,))
    a_top, a_floor = p.thrust_max / p.mass, p.thrust_min / p.mass
    e = ref.p - meas.p
    env = (a_top, a_floor, p.g, p.tan_tilt_max,
           p.horizontal_reserve * cm.lateral_budget(a_top, p.g, p.tan_tilt_max))
    phi, a_brake = cm.shaped_error(e, H, *env, p.braking[:3])
    sigma = phi + H * (ref.v - meas.v)
    ff = ref.a + p.g * E3 + accel_ff
    xy, z = slice(0, 2), slice(2, 3)
    pxy, sxy = _take(p.pos, xy), _take(state, xy)
    _, u_free = law.step(pxy, sxy, sigma[xy], None, None)
    a_xy = ff[xy] + u_free
    lo, hi = cm.vertical_bounds(jnp.linalg.norm(a_xy), *env)
    # descending toward the target: no faster speed-up than the vehicle can brake
    lo = cm.descent_floor(lo, e[2], meas.v[2] - ref.v[2], ff[2], H[2], a_brake[2], *env,
                          p.approach_ratio)
    st_z, u_z = law.step(_take(p.pos, z), _take(state, z), sigma[z], lo - ff[z], hi - ff[z])
    a_z = ff[2] + u_z[0]
    a_lim, limited = cm.limit_norm(a_xy, cm.lateral_ceiling(a_z, a_top, p.tan_tilt_max))
    target = a_lim - ff[xy]
    st_xy, u_xy = law.step(pxy, sxy, sigma[xy], jnp.where(limited, target, -jnp.inf),
                           jnp.where(limited, target, jnp.inf))
    a_des = jnp.concatenate([ff[xy] + u_xy, jnp.atleast_1d(a_z)])
    return _join(st_xy, st_z), a_des


def cascade_step(law: Law1D, params: CascadeParams, state: CascadeState, meas: Measurement,
                 ref: Reference, wrench_ff: tuple | None = None):
    """One control step of the cascade: ``(state, Wrench)`` (module docstring).

    ``wrench_ff = (f world N, M body N m)`` is a wrench to cancel (e.g. an
    observer's estimate of the external wrench): ``-f/m`` joins the
    acceleration feed-forward and ``-M`` the moment.
    """
    p = params
    f_ff, m_ff = (jnp.zeros(3), jnp.zeros(3)) if wrench_ff is None else wrench_ff
    pos, a_des = position_loop(law, p, state.pos, meas, ref, -f_ff / p.mass)
    thrust = jnp.clip(p.mass * a_des @ (meas.R @ E3), p.thrust_min, p.thrust_max)
    R_d = cm.desired_attitude(a_des, ref.yaw)
    # omega_d: finite difference of the commanded R_d ("command"), of the reference's
    # own attitude ("reference": smooth, no sensor noise is differentiated), or of the
    # reference plus a cancelled wrench estimate ("feedforward")
    a_ff = ref.a + p.g * E3 - p.omega_d_source[1] * f_ff / p.mass
    R_ff = jnp.where(p.omega_d_source[0] > 0.5, cm.desired_attitude(a_ff, ref.yaw), R_d)
    # "analytic": the feed-forward attitude's exact rate along (jerk, yaw rate); the
    # estimate's own rate is unknown and left out
    _, w_ff = cm.attitude_and_rate(cm.desired_attitude, (a_ff, jnp.asarray(ref.yaw, a_ff.dtype)),
                                   (ref.j, jnp.asarray(ref.yaw_rate, a_ff.dtype)))
    diff = so3.log(state.R_d.T @ R_ff) / p.dt * state.started
    raw = jnp.where(p.omega_d_analytic > 0.5, w_ff, diff)
    raw = raw * jnp.minimum(1.0, p.omega_d_max / jnp.maximum(jnp.linalg.norm(raw), 1e-12))
    w_d, wdot_d = cm.rate_filter(state.w_d, state.wdot_d, raw, p.omega_d_alpha, p.dt)
    wdot_d = wdot_d * state.started
    e_R = so3.attitude_error(meas.R, R_d)
    e_w = meas.w - meas.R.T @ R_d @ w_d
    H = jnp.broadcast_to(p.att.H, (3,))
    Jd = jnp.diagonal(p.J)
    e0 = p.braking[3] * p.moment_max / Jd * H * H
    sigma_rot = -(cm.braking_shape(e_R, e0) + H * e_w)  # erratum 7 (sign)
    # Lee et al. 2010's feed-forward of the desired angular acceleration (and the transport
    # term of omega_d seen from the body), beyond the paper's J PSTA(sigma_rot)
    RtRd = meas.R.T @ R_d
    ff_att = cm.rotation_feedforward(p.J, meas.w, RtRd, w_d, wdot_d,
                                     p.braking[3] * p.moment_max)
    gyro = jnp.cross(meas.w, p.J @ meas.w) - m_ff + p.angular_ff * ff_att
    # the moment the rotors can still make at this thrust bounds the attitude laws
    rp_prev = (p.J @ state.att.u + gyro)[:2]  # the previous step's roll and pitch moments
    m_max = jnp.minimum(p.moment_max, cm.moment_headroom(thrust, rp_prev, p.mixer_inv,
                                                         p.rotor_sq_max, p.rotors > 0.5))
    att, alpha = law.step(p.att, state.att, sigma_rot, (-m_max - gyro) / Jd,
                          (m_max - gyro) / Jd)
    moment = p.J @ alpha + gyro
    new = CascadeState(pos=pos, att=att, R_d=R_ff, started=jnp.asarray(1.0), w_d=w_d,
                       wdot_d=wdot_d)
    return new, Wrench(thrust=thrust, moment=moment)


# --- gains, registration --------------------------------------------------------------------

def _vec(default, low=0.0, strict=False, doc=""):
    return Field("floats", default, low=low, strict=strict, size=3, broadcast=True, doc=doc)


LOOP_KEYS = ("K", "B", "H", "F")
OMEGA_D_WINDOW_S = 0.01  #: s, default tau + dt of the difference omega_d's filter
#: units of a loop's gains: position loop (per unit mass) and attitude loop (per unit inertia)
LOOP_UNITS = {"K": ("1/s^2", "1/s^2"), "B": ("1/s", "1/s"), "H": ("s", "s"),
              "F": ("m/s^2", "rad/s^2"), "F1": ("m^(1/2)/s^2", "rad^(1/2)/s^2"),
              "F2": ("m/s^3", "rad/s^3")}


#: gains the rule derives from others (:func:`_derive`): absent, they follow the loop's K
#: and B as given (a partial override re-derives them), and are never stale defaults
DERIVED = {"H": "B/K", "F1": "1.5 sqrt(slew B) (psta.controllers.design.sta_gains)"}


def _loop_schema(loop: int, extra: tuple[str, ...]) -> dict:
    """Gains of one loop (0: position, 1: attitude); defaults come from the design rule."""
    strict = {"B": True, "F": True}
    return {k: Field("floats", None if k in DERIVED else REQUIRED, low=0.0,
                     strict=strict.get(k, False), size=3, broadcast=True,
                     doc=LOOP_UNITS[k][loop] + (f"; default {DERIVED[k]}" if k in DERIVED
                                                else ""))
            for k in (*LOOP_KEYS, *extra)}


COMMON_SCHEMA = {
    "tilt_max_deg": Field("float", None, low=0.0, high=89.0, strict=True,
                          doc="largest tilt the position loop may ask for (default: the tilt "
                              "the vehicle can fly while holding altitude with a margin, "
                              "control_math.tilt_limit_deg, under tilt_cap_deg)"),
    "tilt_cap_deg": Field("float", cm.TILT_CAP_DEG, low=0.0, high=89.0, strict=True,
                          doc="cap of the derived tilt limit"),
    "thrust_floor_fraction": Field("float", None, low=0.0, high=1.0, strict=True,
                                   doc="lowest commanded thrust as a fraction of m g (default: "
                                       "0.5 with rotors, 0.2 otherwise; control_math."
                                       "thrust_floor)"),
    "omega_d_max_rad_s": Field("float", 3.0, low=0.0, strict=True),
    "omega_d_source": Field("str", "reference", choices=("command", "reference", "feedforward"),
                            doc="difference the commanded R_d (tracks the disturbance's "
                                "rotation too, amplifies sensor noise), the reference's own "
                                "attitude (noise-free), or the reference plus a cancelled "
                                "wrench estimate (psta-obs; passes the estimate's noise)"),
    "omega_d_method": Field("str", "auto", choices=("auto", "difference", "analytic"),
                            doc="omega_d as the finite difference of the source attitude, or "
                                "(reference and feedforward sources) exactly from the "
                                "reference's jerk and yaw rate: no 1/dt amplification of "
                                "rounding (float32 at 1 kHz); auto: analytic for the "
                                "reference source, the difference for the others (the "
                                "analytic rate leaves out the rotation of a command or an "
                                "estimate)"),
    "omega_d_filter_s": Field("float", None, low=0.0,
                              doc="time constant of the critically damped low-pass on omega_d "
                                  "that also gives its rate (control_math.rate_filter); "
                                  "default: 0 for the analytic omega_d, max(0, "
                                  "OMEGA_D_WINDOW_S - dt) for the difference (its rounding "
                                  "and sensor noise reach dw_d/dt as through a difference "
                                  "over 10 ms at any control rate)"),
    "horizontal_reserve": Field("float", 0.7, low=0.0, high=1.0,
                                doc="share of the horizontal acceleration available at hover "
                                    "that the vertical loop may not take when xy needs it"),
    "angular_acceleration_ff": Field("bool", True,
                                     doc="add J (R^T R_d dw_d/dt - w x R^T R_d w_d), Lee et "
                                         "al. 2010's feed-forward of the desired rotation"),
    "approach_ratio": Field("float", 3.0, low=0.0, allow_inf=True,
                            doc="a descent toward the target speeds up with at most this times "
                                "the deceleration the vehicle can brake it with "
                                "(control_math.approach_limit; inf: no limit)"),
    "braking": {
        "horizontal": Field("float", 0.25, low=0.0, high=1.0, strict=True,
                            doc="share of the hover tilt budget the square-root error shaping "
                                "plans to brake with (the rest rejects disturbances)"),
        "vertical": Field("float", 0.8, low=0.0, high=1.0, strict=True),
        "attitude": Field("float", 0.5, low=0.0, high=1.0, strict=True),
    },
    "mass_kg": Field("float", None, low=0.0, strict=True, doc="nominal mass (default: model)"),
    **predictor.SCHEMA,
    **motor_lead.SCHEMA,
}


def omega_d_method(gains: dict) -> str:
    """The ``omega_d_method`` of validated gains, ``"auto"`` resolved by the source."""
    if gains["omega_d_method"] != "auto":
        return gains["omega_d_method"]
    return "analytic" if gains["omega_d_source"] == "reference" else "difference"


def omega_d_filter_s(gains: dict, dt: float) -> float:
    """The ``omega_d_filter_s`` of validated gains, s, the default resolved (schema doc).

    A difference of attitudes divided by ``dt`` and then differenced again for ``dw_d/dt``
    turns float32 rounding (and sensor noise) into moment chattering that grows as
    ``1/dt^2`` (docs/results/float32); :func:`psta.controllers.control_math.rate_filter`
    with ``tau + dt = OMEGA_D_WINDOW_S`` caps that gain at a difference over the window's
    length, and leaves a control rate of ``1/OMEGA_D_WINDOW_S`` or lower unfiltered.
    """
    if gains["omega_d_filter_s"] is not None:
        return float(gains["omega_d_filter_s"])
    return 0.0 if omega_d_method(gains) == "analytic" else max(0.0, OMEGA_D_WINDOW_S - dt)


def _common_params(ctx: ControllerContext, g: dict, pos, att) -> CascadeParams:
    if g["omega_d_method"] == "analytic" and g["omega_d_source"] == "command":
        raise SchemaError("cascade gains", "omega_d_method",
                          "analytic", "'difference' with omega_d_source = 'command' (the "
                          "commanded attitude's rate has no closed form); 'analytic' with "
                          "'reference' or 'feedforward'")
    m = ctx.model
    mass = g["mass_kg"] if g["mass_kg"] is not None else float(m.mass)
    floor = cm.thrust_floor(mass * float(m.g), float(m.rotors) > 0.5, g["thrust_floor_fraction"])
    tilt = g["tilt_max_deg"]
    if tilt is None:
        tilt = cm.tilt_limit_deg(float(m.thrust_max) / (mass * float(m.g)), g["tilt_cap_deg"])
    return CascadeParams(
        pos=pos, att=att, mass=f64(mass), J=f64(m.J), g=f64(m.g),
        thrust_min=f64(max(float(m.thrust_min), floor)), thrust_max=f64(m.thrust_max),
        moment_max=f64(m.moment_max), rotors=f64(m.rotors), mixer_inv=f64(m.allocation_inv),
        rotor_sq_max=f64(float(m.rotor_speed_max) ** 2), tan_tilt_max=f64(np.tan(np.radians(tilt))),
        omega_d_max=f64(g["omega_d_max_rad_s"]),
        omega_d_alpha=f64(ctx.dt / (omega_d_filter_s(g, ctx.dt) + ctx.dt)),
        omega_d_source=f64({"command": [0.0, 0.0], "reference": [1.0, 0.0],
                          "feedforward": [1.0, 1.0]}[g["omega_d_source"]]),
        omega_d_analytic=f64(1.0 if omega_d_method(g) == "analytic" else 0.0),
        braking=f64([g["braking"]["horizontal"]] * 2
                  + [g["braking"]["vertical"], g["braking"]["attitude"]]),
        horizontal_reserve=f64(g["horizontal_reserve"]),
        approach_ratio=f64(g["approach_ratio"]),
        angular_ff=f64(1.0 if g["angular_acceleration_ff"] else 0.0),
        dt=f64(ctx.dt),
    )


def _build(name: str, law: Law1D, ctx: ControllerContext, gains: dict, pos, att) -> ControllerFns:
    params = _common_params(ctx, gains, pos, att)
    state = CascadeState(pos=law.init(pos, (3,)), att=law.init(att, (3,)), R_d=f64(np.eye(3)),
                         started=f64(0.0), w_d=f64(np.zeros(3)), wdot_d=f64(np.zeros(3)))
    step = functools.partial(cascade_step, law)
    built = ControllerFns(name=name, params=params, state=state, step=step, jittable=True,
                          gains=gains)
    built = motor_lead.led(built, ctx.model, ctx.dt)  # inside the predictor: it replays the led
    return predictor.compensated(built, ctx.model._replace(mass=params.mass), ctx.dt)


PSTA_SCHEMA = {
    "position": {**_loop_schema(0, ("F1", "F2")),
                 "L": _vec(None, doc="integral gain on the proxy (beyond the paper), 1/s^3; "
                                     "default K B / 8, the paper's 0 switches it off")},
    "attitude": {**_loop_schema(1, ("F1", "F2")), "L": _vec(0.0)},
    "scheme": Field("str", "implicit", choices=SCHEMES),
    **COMMON_SCHEMA,
}


def _psta_defaults(ctx: ControllerContext) -> dict:
    r"""Gains from the vehicle's design point (:func:`psta.controllers.design.design_point`).

    Per loop with natural frequency ``omega`` (attitude: per body axis;
    position: ``omega_p``), damping 1: ``K = omega^2``, ``B = 2 omega``;
    saturation ``F`` = the authority (``T_max/m``, ``M_max/J``); ``F2`` from
    :func:`~psta.controllers.design.sta_gains` for a PD demand slewing over
    the loop's range (the hover budget sideways, the moment authority) at the
    loop's frequency.  The gains that follow from these, ``H``, ``F1`` and the
    position ``L``, are derived from the gains as given (:func:`_derive`), so
    an override of ``K`` or ``B`` alone re-derives them.  The paper prints no
    gains, so no vehicle has a published set.
    """
    d = design.design_point(ctx.model, ctx.dt, ctx.latency_s, motor_lead=motor_lead_of(ctx))
    a_top = d.thrust_max / d.mass
    F_pos = a_top if np.isfinite(a_top) else 4.0 * d.g
    slew = _slews(ctx)
    K, B, _ = design.pd(d.omega_pos)
    Ka, Ba, _ = design.pd(d.omega_att)
    f = lambda x: float(x)  # noqa: E731
    v = lambda x: [float(y) for y in np.broadcast_to(x, (3,))]  # noqa: E731
    return {
        "position": dict(K=f(K), B=f(B), F=f(F_pos), F2=f(design.sta_gains(slew[0], B)[1])),
        "attitude": dict(K=v(Ka), B=v(Ba), F=v(_alpha(d)), F2=v(design.sta_gains(slew[1], Ba)[1])),
    }


def _alpha(d: design.DesignPoint) -> np.ndarray:
    """The attitude loop's saturation ``F``: the angular-acceleration authority, rad/s^2."""
    return np.where(np.isfinite(d.alpha_max), d.alpha_max, d.omega_att**2)


def _slews(ctx: ControllerContext) -> tuple:
    """``(position, attitude)`` slew rates of the PD demand the STA gains must follow."""
    d = design.design_point(ctx.model, ctx.dt, ctx.latency_s, motor_lead=motor_lead_of(ctx))
    return d.omega_pos * d.lateral, d.omega_att * _alpha(d)


def _derive(ctx: ControllerContext, gains: dict) -> dict:
    r"""The gains with what the rule derives filled in where not given, from the gains as given.

    Per loop: ``H = B/K`` (so the sliding part reduces to the PD exactly, see
    :func:`psta.controllers.design.sta_gains`), with the super-twisting loops'
    ``F1 = 1.5 sqrt(slew B)``; the position loop's integral gain
    ``L = K B / 8`` (= ``K omega_p / 4``: an integral zero a quarter of the
    loop's frequency below it, an eighth of the Hurwitz limit ``L < K B``; a
    steady force leaves no error, where the paper's ``L = 0`` leaves ``d/K``).
    A given ``H``, ``F1`` or ``L`` is kept as given.
    """
    slews = None
    out = dict(gains)
    for i, loop in enumerate(("position", "attitude")):
        g = dict(gains[loop])
        K, B = np.asarray(g["K"], float), np.asarray(g["B"], float)
        if g["H"] is None:
            if np.any(K <= 0.0):
                raise SchemaError("cascade gains", f"{loop}.K", g["K"],
                                  f"> 0 when {loop}.H is derived (H = B/K); or give {loop}.H")
            g["H"] = (B / K).tolist()
        if "F1" in g and g["F1"] is None:
            slews = slews or _slews(ctx)
            g["F1"] = np.broadcast_to(design.sta_gains(slews[i], B)[0], B.shape).tolist()
        if g.get("L", 0.0) is None:
            g["L"] = (K * B / 8.0).tolist()
        out[loop] = g
    return out


def psta_default_gains(ctx: ControllerContext) -> dict:
    """Every default gain of PSTA's rule, the derived ones included (:func:`_psta_defaults`,
    :func:`_derive`): what ``build_controller("psta", ctx)`` resolves."""
    rule = _psta_defaults(ctx)
    filled = {loop: {**{k: None for k in DERIVED}, **g} for loop, g in rule.items()}
    filled["position"]["L"] = None
    out = _derive(ctx, filled)
    return {loop: {k: out[loop][k] for k in (*LOOP_KEYS, "F1", "F2")} for loop in rule}


def _psmc_defaults(ctx: ControllerContext) -> dict:
    """PSTA's rule without the super-twisting gains."""
    g = _psta_defaults(ctx)
    return {loop: {k: x for k, x in g[loop].items() if k not in ("F1", "F2")} for loop in g}


@register("psta", "PSTA cascade (paper Section III-C, errata 6-8 fixed)", PSTA_SCHEMA,
          _psta_defaults)
def make_psta(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The paper's cascaded PSTA controller."""
    scheme = gains["scheme"]

    def step(params, state, sigma, lo, hi):
        return psta_step(params, state, sigma, lo, hi, scheme=scheme)

    law = Law1D(step=step, init=psta_init)
    gains = _derive(ctx, gains)
    pos, att = (psta_params(h=ctx.dt,
                            **{k: gains[loop][k] for k in (*LOOP_KEYS, "F1", "F2", "L")})
                for loop in ("position", "attitude"))
    return _build("psta", law, ctx, gains, pos, att)


PSMC_SCHEMA = {
    "position": {**_loop_schema(0, ()),
                 "L": _vec(None, doc="integral gain, 1/s^3; default K B / 8")},
    "attitude": {**_loop_schema(1, ()), "L": _vec(0.0)},
    **COMMON_SCHEMA,
}


@register("psmc", "PSMC cascade (Kikuuwe 2010 law in the Section III-C cascade)", PSMC_SCHEMA,
          _psmc_defaults)
def make_psmc(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The paper's predecessor: the same cascade with Kikuuwe's PSMC as the 1-D law."""
    law = Law1D(step=psmc_step, init=psmc_init)
    gains = _derive(ctx, gains)
    pos, att = (psmc_params(h=ctx.dt, **{k: gains[loop][k] for k in (*LOOP_KEYS, "L")})
                for loop in ("position", "attitude"))
    return _build("psmc", law, ctx, gains, pos, att)
