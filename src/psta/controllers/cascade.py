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
of ``R_d`` between control steps, clipped and low-passed (``omega_d_filter_s``).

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
from psta.controllers.base import Controller, ControllerContext, register
from psta.geometry import so3
from psta.laws.psmc import psmc_init, psmc_params, psmc_step
from psta.laws.psta import SCHEMES, psta_init, psta_params, psta_step
from psta.schema import Field
from psta.vehicles.types import Measurement, Reference, Wrench

E3 = jnp.array([0.0, 0.0, 1.0])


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
    tan_tilt_max: jnp.ndarray  #: tangent of the largest commanded tilt
    omega_d_max: jnp.ndarray  #: rad/s, clip of the finite-difference omega_d
    omega_d_alpha: jnp.ndarray  #: smoothing factor of omega_d, dt / (tau + dt)
    omega_d_source: jnp.ndarray  #: (2,) [from a feed-forward attitude, include the estimate]
    braking: jnp.ndarray  #: (4,) braking share of the range for x, y, z, attitude
    horizontal_reserve: jnp.ndarray  #: share of the hover tilt budget z may not take from xy
    dt: jnp.ndarray  #: control period, s


class CascadeState(NamedTuple):
    pos: Any  #: position law state, 3 channels
    att: Any  #: attitude law state, 3 channels
    R_d: jnp.ndarray  #: (3, 3) previous attitude omega_d is differenced from
    started: jnp.ndarray  #: 0.0 before the first step, then 1.0
    w_d: jnp.ndarray  #: (3,) filtered desired angular velocity, rad/s, desired body frame


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (3,))[idx], tree)


def _join(xy, z):
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), xy, z)


def braking_shape(e, e0):
    r"""Square-root shaping of a tracking error, linear for ``|e| <= e0``.

    .. math::

        \phi(e) = \begin{cases} e & |e| \le e_0 \\
            \mathrm{sgn}(e) \sqrt{2 e_0 |e| - e_0^2} & |e| > e_0 \end{cases},
        \qquad e_0 = a_{brake} H^2

    On the surface ``phi(e) + H e' = 0`` the deceleration ``phi phi' / H^2``
    never exceeds ``a_brake``, so a large error is closed at the speed the
    actuator can still brake from (the "square-root controller" of
    ArduPilot's position loop).  ``phi`` is C^1 and equals ``e`` near the
    reference, where the paper's linear surface is kept unchanged.
    """
    big = jnp.abs(e) > e0
    root = jnp.sqrt(jnp.maximum(2.0 * e0 * jnp.abs(e) - e0 * e0, 0.0))
    return jnp.where(big, jnp.sign(e) * root, e)


def position_loop(law: Law1D, params: CascadeParams, state, meas: Measurement, ref: Reference,
                  accel_ff=0.0):
    """Outer loop: law states and the total desired acceleration ``a_des`` (world, m/s^2).

    ``accel_ff`` (world, m/s^2) is added to the feed-forward, e.g. ``-f_ext_hat / m``
    from a disturbance observer.
    """
    p = params
    H = jnp.broadcast_to(p.pos.H, (3,))
    a_top = p.thrust_max / p.mass
    e = ref.p - meas.p
    # braking capability per axis: up/down from the thrust range, sideways from the tilt budget
    a_side = jnp.minimum(jnp.sqrt(jnp.maximum(a_top**2 - p.g**2, 0.0)), p.g * p.tan_tilt_max)
    a_up = jnp.sqrt(jnp.maximum(a_top**2 - (p.horizontal_reserve * a_side) ** 2, 0.0)) - p.g
    a_brake_z = jnp.where(e[2] < 0.0, jnp.maximum(a_up, 0.0), p.g - p.thrust_min / p.mass)
    a_brake = p.braking[:3] * jnp.stack([a_side, a_side, a_brake_z])
    sigma = braking_shape(e, a_brake * H * H) + H * (ref.v - meas.v)
    ff = ref.a + p.g * E3 + accel_ff
    xy, z = slice(0, 2), slice(2, 3)
    pxy, sxy = _take(p.pos, xy), _take(state, xy)
    # dry run of the horizontal law: its demand decides how much thrust z may take
    _, u_free = law.step(pxy, sxy, sigma[xy], None, None)
    a_xy = ff[xy] + u_free
    demand = jnp.linalg.norm(a_xy)
    reserve = jnp.minimum(demand, p.horizontal_reserve * a_side)
    a_z_top = jnp.sqrt(jnp.maximum(a_top**2 - reserve**2, 0.0))
    st_z, u_z = law.step(_take(p.pos, z), _take(state, z), sigma[z],
                         p.thrust_min / p.mass - ff[z], a_z_top - ff[z])
    a_z = ff[2] + u_z[0]
    a_h_max = jnp.minimum(jnp.sqrt(jnp.maximum(a_top**2 - a_z**2, 0.0)), a_z * p.tan_tilt_max)
    limited = demand > a_h_max
    target = a_xy * jnp.where(limited, a_h_max / jnp.where(limited, demand, 1.0), 1.0) - ff[xy]
    st_xy, u_xy = law.step(pxy, sxy, sigma[xy], jnp.where(limited, target, -jnp.inf),
                           jnp.where(limited, target, jnp.inf))
    a_des = jnp.concatenate([ff[xy] + u_xy, jnp.atleast_1d(a_z)])
    return _join(st_xy, st_z), a_des


def desired_attitude(a_des, yaw):
    """Lee et al. 2010: ``R_d = [b_2d x b_3d, b_2d, b_3d]`` from ``a_des`` and ``psi_d``."""
    b3 = a_des / jnp.linalg.norm(a_des)
    b1 = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), 0.0 * yaw])
    b2 = jnp.cross(b3, b1)
    b2 = b2 / jnp.linalg.norm(b2)
    return jnp.stack([jnp.cross(b2, b3), b2, b3], axis=-1)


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
    R_d = desired_attitude(a_des, ref.yaw)
    # omega_d: finite difference of the commanded R_d ("command"), of the reference's
    # own attitude ("reference": smooth, no sensor noise is differentiated), or of the
    # reference plus a cancelled wrench estimate ("feedforward")
    a_ff = ref.a + p.g * E3 - p.omega_d_source[1] * f_ff / p.mass
    R_ff = jnp.where(p.omega_d_source[0] > 0.5, desired_attitude(a_ff, ref.yaw), R_d)
    raw = so3.log(state.R_d.T @ R_ff) / p.dt * state.started
    raw = raw * jnp.minimum(1.0, p.omega_d_max / jnp.maximum(jnp.linalg.norm(raw), 1e-12))
    w_d = state.w_d + p.omega_d_alpha * (raw - state.w_d)  # first-order low-pass
    e_R = so3.attitude_error(meas.R, R_d)
    e_w = meas.w - meas.R.T @ R_d @ w_d
    H = jnp.broadcast_to(p.att.H, (3,))
    Jd = jnp.diagonal(p.J)
    e0 = p.braking[3] * p.moment_max / Jd * H * H
    sigma_rot = -(braking_shape(e_R, e0) + H * e_w)  # erratum 7 (sign)
    gyro = jnp.cross(meas.w, p.J @ meas.w) - m_ff
    att, alpha = law.step(p.att, state.att, sigma_rot, (-p.moment_max - gyro) / Jd,
                          (p.moment_max - gyro) / Jd)
    moment = p.J @ alpha + gyro
    new = CascadeState(pos=pos, att=att, R_d=R_ff, started=jnp.asarray(1.0), w_d=w_d)
    return new, Wrench(thrust=thrust, moment=moment)


# --- gains, registration --------------------------------------------------------------------

def _vec(default, low=0.0, strict=False, doc=""):
    return Field("floats", default, low=low, strict=strict, size=3, broadcast=True, doc=doc)


LOOP_KEYS = ("K", "B", "H", "F")


def _loop_schema(defaults: dict, extra: tuple[str, ...]) -> dict:
    strict = {"B": True, "F": True}
    return {k: _vec(defaults[k], strict=strict.get(k, False)) for k in (*LOOP_KEYS, *extra)}


COMMON_SCHEMA = {
    "tilt_max_deg": Field("float", 40.0, low=0.0, high=89.0, strict=True,
                          doc="largest tilt the position loop may ask for"),
    "thrust_floor_fraction": Field("float", 0.2, low=0.0, high=1.0, strict=True,
                                   doc="lowest commanded thrust as a fraction of m g"),
    "omega_d_max_rad_s": Field("float", 3.0, low=0.0, strict=True),
    "omega_d_source": Field("str", "reference", choices=("command", "reference", "feedforward"),
                            doc="difference the commanded R_d (tracks the disturbance's "
                                "rotation too, amplifies sensor noise), the reference's own "
                                "attitude (noise-free), or the reference plus a cancelled "
                                "wrench estimate (psta-obs; passes the estimate's noise)"),
    "omega_d_filter_s": Field("float", 0.0, low=0.0,
                              doc="time constant of the low-pass on the finite-difference "
                                  "omega_d (sensor noise on p would otherwise reach the "
                                  "moments through a 1/dt derivative)"),
    "horizontal_reserve": Field("float", 0.7, low=0.0, high=1.0,
                                doc="share of the horizontal acceleration available at hover "
                                    "that the vertical loop may not take when xy needs it"),
    "braking": {
        "horizontal": Field("float", 0.25, low=0.0, high=1.0, strict=True,
                            doc="share of the hover tilt budget the square-root error shaping "
                                "plans to brake with (the rest rejects disturbances)"),
        "vertical": Field("float", 0.5, low=0.0, high=1.0, strict=True),
        "attitude": Field("float", 0.5, low=0.0, high=1.0, strict=True),
    },
    "mass_kg": Field("float", None, low=0.0, strict=True, doc="nominal mass (default: model)"),
}

PSTA_POS = dict(K=25.0, B=10.0, H=0.4, F1=200.0, F2=200.0, F=20.0)
PSTA_ATT = dict(K=400.0, B=40.0, H=0.1, F1=1000.0, F2=1000.0, F=400.0)


def _common_params(ctx: ControllerContext, g: dict, pos, att) -> CascadeParams:
    m = ctx.model
    mass = g["mass_kg"] if g["mass_kg"] is not None else float(m.mass)
    floor = g["thrust_floor_fraction"] * mass * float(m.g)
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    return CascadeParams(
        pos=pos, att=att, mass=f(mass), J=m.J, g=m.g,
        thrust_min=f(max(float(m.thrust_min), floor)), thrust_max=m.thrust_max,
        moment_max=m.moment_max, tan_tilt_max=f(np.tan(np.radians(g["tilt_max_deg"]))),
        omega_d_max=f(g["omega_d_max_rad_s"]),
        omega_d_alpha=f(ctx.dt / (g["omega_d_filter_s"] + ctx.dt)),
        omega_d_source=f({"command": [0.0, 0.0], "reference": [1.0, 0.0],
                          "feedforward": [1.0, 1.0]}[g["omega_d_source"]]),
        braking=f([g["braking"]["horizontal"]] * 2
                  + [g["braking"]["vertical"], g["braking"]["attitude"]]),
        horizontal_reserve=f(g["horizontal_reserve"]),
        dt=f(ctx.dt),
    )


def _build(name: str, law: Law1D, ctx: ControllerContext, gains: dict, pos, att) -> Controller:
    params = _common_params(ctx, gains, pos, att)
    state = CascadeState(pos=law.init(pos, (3,)), att=law.init(att, (3,)), R_d=jnp.eye(3),
                         started=jnp.asarray(0.0), w_d=jnp.zeros(3))
    step = functools.partial(cascade_step, law)
    return Controller(name=name, params=params, state=state, step=step, jittable=True,
                      gains=gains)


PSTA_SCHEMA = {
    "position": {**_loop_schema(PSTA_POS, ("F1", "F2")),
                 "L": _vec(0.0, doc="integral gain on the proxy (beyond the paper), 1/s^3")},
    "attitude": {**_loop_schema(PSTA_ATT, ("F1", "F2")), "L": _vec(0.0)},
    "scheme": Field("str", "implicit", choices=SCHEMES),
    **COMMON_SCHEMA,
}


HUMMINGBIRD_GAINS = {
    "position": dict(K=49.0, B=14.0, H=14.0 / 49.0),
    "attitude": dict(K=625.0, B=50.0, H=0.08),
}


def _psta_defaults(ctx: ControllerContext) -> dict:
    """Per-vehicle defaults (continuous-time, so the same at 100 Hz and 1 kHz).

    ``paper``/``platform`` (thrust/weight 1.07, 20 rad/s^2 of roll authority):
    position K = 25, B = 10, H = B/K; attitude K = 400, B = 40, H = 0.1 -- the
    stiffest pair that converged from the paper's 10 m offset on both
    inertias, with and without the paper's disturbance, at 100 Hz and 1 kHz
    (a grid over K in 16..400, attitude K in 400..2500; K = 36 diverged on the
    platform's true inertia).  ``hummingbird`` (thrust/weight 2.6, rotor lag
    12.5 ms): position K = 49, B = 14; attitude K = 625, B = 50, H = 0.08 --
    the middle of the region where the manipulator ellipse tracks without
    attitude chattering (attitude K = 1600 with position K >= 49 chatters).
    """
    return HUMMINGBIRD_GAINS if ctx.vehicle == "hummingbird" else {}


@register("psta", "PSTA cascade (paper Section III-C, errata 6-8 fixed)", PSTA_SCHEMA,
          _psta_defaults)
def make_psta(ctx: ControllerContext, gains: dict) -> Controller:
    """The paper's cascaded PSTA controller."""
    scheme = gains["scheme"]

    def step(params, state, sigma, lo, hi):
        return psta_step(params, state, sigma, lo, hi, scheme=scheme)

    law = Law1D(step=step, init=psta_init)
    pos, att = (psta_params(h=ctx.dt,
                            **{k: gains[loop][k] for k in (*LOOP_KEYS, "F1", "F2", "L")})
                for loop in ("position", "attitude"))
    return _build("psta", law, ctx, gains, pos, att)


PSMC_SCHEMA = {
    "position": {**_loop_schema(PSTA_POS, ()), "L": _vec(0.0, doc="integral gain, 1/s^3")},
    "attitude": {**_loop_schema(PSTA_ATT, ()), "L": _vec(0.0)},
    **COMMON_SCHEMA,
}


@register("psmc", "PSMC cascade (Kikuuwe 2010 law in the Section III-C cascade)", PSMC_SCHEMA,
          _psta_defaults)
def make_psmc(ctx: ControllerContext, gains: dict) -> Controller:
    """The paper's predecessor: the same cascade with Kikuuwe's PSMC as the 1-D law."""
    law = Law1D(step=psmc_step, init=psmc_init)
    pos, att = (psmc_params(h=ctx.dt, **{k: gains[loop][k] for k in (*LOOP_KEYS, "L")})
                for loop in ("position", "attitude"))
    return _build("psmc", law, ctx, gains, pos, att)
