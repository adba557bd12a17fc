"""Geometric tracking control on SE(3) (Lee, Leok, McClamroch, CDC 2010).

World z up, body FLU, ``R`` body -> world (:mod:`psta.core.types`).  The
paper writes the law for world z *down* (``f = -(-k_x e_x - k_v e_v - m g e_3
+ m \\ddot x_d) . R e_3``); with z up the gravity term changes sign and the
leading minus goes away.  Position loop (paper Eqs. (15)-(16), (11)-(12),
z up):

.. math::

    e_x = p - p_d, \\qquad e_v = v - \\dot p_d, \\qquad
    A = -k_x e_x - k_v e_v + m g e_3 + m \\ddot p_d, \\qquad
    f = A \\cdot R e_3, \\qquad b_{3d} = A / \\lVert A \\rVert

and ``R_d = [b_2d x b_3d, b_2d, b_3d]`` with ``b_2d = b_3d x b_1d / |.|`` and
``b_1d = (cos psi_d, sin psi_d, 0)``
(:func:`psta.controllers.control_math.desired_attitude`, shared, not copied).
Attitude loop (paper Eqs. (10), (13), (17)):

.. math::

    e_R = \\tfrac12 (R_d^T R - R^T R_d)^\\vee, \\qquad
    e_\\omega = \\omega - R^T R_d \\omega_d,

    M = -k_R e_R - k_\\omega e_\\omega + \\omega \\times J \\omega
        - J \\big(\\hat\\omega R^T R_d \\omega_d - R^T R_d \\dot\\omega_d\\big).

The gains are diagonal matrices (a 3-vector each, world axes for ``k_x``,
``k_v``; body axes for ``k_R``, ``k_omega``); Lee et al. use scalars, RotorS
per-axis values.

Desired angular velocity and acceleration (``desired_rates``):

``"difference"`` (default)
    ``omega_d = log(R_{d,k-1}^T R_{d,k}) / dt`` (desired body frame) and
    ``\\dot omega_d`` its backward difference, as the cascade does.
``"analytic"``
    ``omega_d = (R_d^T \\dot R_d)^vee`` with ``\\dot R_d`` the exact
    directional derivative of :func:`desired_attitude` (``jax.jvp``) along
    ``(\\dot A, \\dot psi_d)``,
    ``\\dot A = -k_x e_v - k_v \\dot e_v + m \\dddot p_d``, where the
    reference jerk comes from :class:`~psta.core.types.Reference` and the
    vehicle acceleration from the model, ``\\dot e_v = (f/m) R e_3 - g e_3 -
    \\ddot p_d`` (no accelerometer; drag and disturbances are unknown to the
    law).  ``\\dot omega_d`` is the backward difference of ``omega_d``
    between control steps (the reference has no snap, so the second
    derivative of ``R_d`` is not available in closed form).
``"difference"``
    ``omega_d = log(R_{d,k-1}^T R_{d,k}) / dt`` and ``\\dot omega_d`` its
    backward difference (the cascade's choice).

Both start from ``omega_d = 0`` / ``\\dot omega_d = 0`` on the first step(s)
(no history yet).  The feed-forward of the desired rotation is clipped at
``braking.attitude`` (0.5) of the moment range per axis, as in the cascade
(:func:`psta.controllers.control_math.rotation_feedforward`).  Neither mode
suits every case, measured: at 1 kHz on the MuJoCo manipulator, whose arm
shakes the measured velocity, ``"difference"`` differentiates that into
``omega_d`` and chatters (883 N m/s of moment TV with the clip, 1350 without;
``"analytic"``: 0.09 N m/s, 1.7 mm RMSE), while on ``paper-circle`` at 100 Hz
``"analytic"`` chatters (60 N m/s) and ``"difference"`` does not (0.36).  The
default stays ``"difference"``; the cascade avoids both by differentiating the
reference's attitude and low-passing ``omega_d``.  The commanded thrust is clipped to the model's
``[T_min, T_max]`` and the moment to ``|M_i| <= M_max,i`` (the plant applies
the same clamps; clipping here only keeps the log honest).
``position_error_max_m`` (default: none) optionally limits ``|e_x|``
radially before it enters ``A``, a common safeguard outside the paper: far
from the reference (the ``paper-circle`` start 10 m above the circle, with
thrust/weight 1.07) the unlimited law asks for ``A_z < 0`` and turns the
vehicle over.  Without clamps
and with the exact model, Lee et al. prove exponential stability of the
tracking errors (Proposition 3) for attitude errors below 90 deg.

Default gains
-------------
``hummingbird``: RotorS's Lee position controller for the hummingbird
(``lee_controller_hummingbird.yaml``: position gain 4, velocity gain 2.2,
attitude gain (0.7, 0.7, 0.035), angular-rate gain (0.1, 0.1, 0.025)).
RotorS divides the position and velocity terms by the mass to form an
acceleration and multiplies the projected acceleration by the same mass for
the thrust, so its gains *are* Lee's force gains: ``k_x = 4 N/m``,
``k_v = 2.2 N s/m``.  It divides the attitude and rate gains by ``J``
("normalised" gains, ``gain^T J^{-1}``) and multiplies the resulting angular
acceleration by ``J`` in the allocation, so for the diagonal inertia they
cancel and ``k_R = (0.7, 0.7, 0.035) N m/rad``,
``k_omega = (0.1, 0.1, 0.025) N m s/rad`` exactly.  (RotorS itself keeps
only ``omega_d = (0, 0, psi_d')``, writes ``R_d^T R`` where Lee has
``R^T R_d`` in ``e_omega``, and its gyroscopic term is ``omega x omega = 0``;
this module is the full Lee law with RotorS's gains.)

Any other vehicle (a preset with overridden parameters included) gets the
design rule of :mod:`psta.controllers.design` (:func:`geometric_defaults`).

Limits (:mod:`psta.controllers.control_math`, shared with the PSTA cascade and
the PID): ``A / m`` is kept inside the thrust envelope with vertical
priority and a horizontal reserve, the derived tilt limit and the thrust
floor (:func:`~psta.controllers.control_math.limit_acceleration`) before it
sets ``b_3d`` and the thrust; Lee et al.'s law has no limits, and without
them it turns the 1.07 thrust/weight vehicle over from a 10 m offset.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta._jax import jnp
from psta.controllers import control_math as cm
from psta.controllers import design
from psta.controllers.base import ControllerContext, ControllerFns, register
from psta.controllers.control_math import desired_attitude
from psta.core.arrays import f64
from psta.core.types import Measurement, Reference, Wrench
from psta.geometry import so3
from psta.schema import Field

E3 = np.array([0.0, 0.0, 1.0])  #: world z (NumPy: no JAX backend at import)

#: RotorS hummingbird Lee gains (lee_controller_hummingbird.yaml) and the model they were tuned on
ROTORS_GAINS = dict(position=(4.0, 4.0, 4.0), velocity=(2.2, 2.2, 2.2),
                    attitude=(0.7, 0.7, 0.035), rate=(0.1, 0.1, 0.025))

RATES = ("difference", "analytic")


class GeometricParams(NamedTuple):
    """Gains and nominal model of the geometric controller (arrays; batchable)."""

    k_x: jnp.ndarray  #: (3,) position gain, N/m, world axes
    k_v: jnp.ndarray  #: (3,) velocity gain, N s/m, world axes
    k_att: jnp.ndarray  #: (3,) attitude gain k_R, N m/rad, body axes
    k_rate: jnp.ndarray  #: (3,) angular-rate gain k_omega, N m s/rad, body axes
    mass: jnp.ndarray  #: nominal total mass, kg
    J: jnp.ndarray  #: (3, 3) nominal inertia, kg m^2, body frame
    g: jnp.ndarray  #: gravity, m/s^2
    thrust_min: jnp.ndarray  #: N, command clip
    thrust_max: jnp.ndarray  #: N, command clip
    moment_max: jnp.ndarray  #: (3,) N m, command clip
    analytic: jnp.ndarray  #: 1.0: analytic omega_d; 0.0: finite difference of R_d
    e_max: jnp.ndarray  #: m, radial limit of the position error (inf: none)
    tan_tilt_max: jnp.ndarray  #: tangent of the largest commanded tilt
    reserve: jnp.ndarray  #: m/s^2, horizontal reserve of the vertical priority
    braking: jnp.ndarray  #: (3,) braking share of the error shaping, world x, y, z
    approach_ratio: jnp.ndarray  #: descent speed-up at most this times the braking capability
    ff_limit: jnp.ndarray  #: (3,) N m, clip of the rotation feed-forward, body axes
    dt: jnp.ndarray  #: control period, s


class GeometricState(NamedTuple):
    """Memory of the finite differences."""

    R_d: jnp.ndarray  #: (3, 3) previous desired attitude, body_d -> world
    w_d: jnp.ndarray  #: (3,) previous desired angular velocity, rad/s, desired body frame
    steps: jnp.ndarray  #: control steps taken, saturating at 2.0


def thrust_vector(p: GeometricParams, e_x, e_v, a_d):
    """``A`` (N, world) of the position loop, Eq. (16) for z up, inside the thrust envelope.

    ``e_x`` is first limited to ``|e_x| <= e_max`` (radially; ``e_max = inf``
    is the paper's law), then shaped for braking
    (:func:`psta.controllers.control_math.shaped_error`, with the surface
    time constant ``k_v / k_x``); ``A / m`` is kept in the envelope
    (:func:`~psta.controllers.control_math.vertical_bounds`,
    :func:`~psta.controllers.control_math.descent_floor`,
    :func:`~psta.controllers.control_math.limit_acceleration`); a vanishing
    ``A`` falls back to ``m g e_3``.
    """
    n2 = jnp.sum(e_x * e_x)
    n = jnp.sqrt(jnp.where(n2 > 0.0, n2, 1.0))  # no NaN tangent at e_x = 0
    over = (n2 > 0.0) & (n > p.e_max)
    e_x = e_x * jnp.where(over, p.e_max / jnp.where(over, n, 1.0), 1.0)
    a_top = p.thrust_max / p.mass
    env = (a_top, p.thrust_min / p.mass, p.g, p.tan_tilt_max, p.reserve)
    H = p.k_v / jnp.where(p.k_x > 0.0, p.k_x, 1.0)
    phi, a_brake = cm.shaped_error(-e_x, H, *env, p.braking)
    A = p.k_x * phi - p.k_v * e_v + p.mass * (p.g * E3 + a_d)
    a = A / p.mass
    lo, hi = cm.vertical_bounds(jnp.linalg.norm(a[:2]), *env)
    lo = cm.descent_floor(lo, -e_x[2], e_v[2], p.g + a_d[2], H[2], a_brake[2], *env,
                          p.approach_ratio)
    A = p.mass * cm.limit_acceleration(a, lo, hi, a_top, p.tan_tilt_max)
    small = jnp.linalg.norm(A) < 1e-6 * p.mass * p.g
    return jnp.where(small, p.mass * p.g * E3, A)


def geometric_step(params: GeometricParams, state: GeometricState, meas: Measurement,
                   ref: Reference):
    """One control step: ``(state, Wrench)`` (module docstring)."""
    p = params
    e_x = meas.p - ref.p
    e_v = meas.v - ref.v
    b3 = meas.R @ E3
    # model acceleration error from the thrust of this step (needs A first)
    A = thrust_vector(p, e_x, e_v, ref.a)
    thrust = jnp.clip(A @ b3, p.thrust_min, p.thrust_max)
    e_a = thrust / p.mass * b3 - p.g * E3 - ref.a
    # desired attitude and its exact time derivative along (e_x', e_v', a_d', psi_d')
    yaw = jnp.asarray(ref.yaw, A.dtype)
    R_d, w_an = cm.attitude_and_rate(
        lambda ex, ev, ad, y: desired_attitude(thrust_vector(p, ex, ev, ad), y),
        (e_x, e_v, ref.a, yaw),
        (e_v, e_a, ref.j, jnp.asarray(ref.yaw_rate, A.dtype)))
    have_prev = state.steps >= 1.0
    w_fd = jnp.where(have_prev, so3.log(state.R_d.T @ R_d) / p.dt, jnp.zeros(3))
    analytic = p.analytic > 0.5
    w_d = jnp.where(analytic, w_an, w_fd)
    have_w_prev = jnp.where(analytic, have_prev, state.steps >= 2.0)
    wdot_d = jnp.where(have_w_prev, (w_d - state.w_d) / p.dt, jnp.zeros(3))
    # attitude loop
    RtRd = meas.R.T @ R_d
    e_R = so3.attitude_error(meas.R, R_d)
    e_w = meas.w - RtRd @ w_d
    moment = (-p.k_att * e_R - p.k_rate * e_w + jnp.cross(meas.w, p.J @ meas.w)
              + cm.rotation_feedforward(p.J, meas.w, RtRd, w_d, wdot_d, p.ff_limit))
    moment = jnp.clip(moment, -p.moment_max, p.moment_max)
    new = GeometricState(R_d=R_d, w_d=w_d, steps=jnp.minimum(state.steps + 1.0, 2.0))
    return new, Wrench(thrust=thrust, moment=moment)


# --- gains, registration --------------------------------------------------------------------

def _vec(default, doc):
    return Field("floats", list(default), low=0.0, size=3, broadcast=True, doc=doc)


GEOMETRIC_SCHEMA = {
    "position_gain_N_per_m": _vec(ROTORS_GAINS["position"], "k_x, world axes"),
    "velocity_gain_Ns_per_m": _vec(ROTORS_GAINS["velocity"], "k_v, world axes"),
    "attitude_gain_Nm_per_rad": _vec(ROTORS_GAINS["attitude"], "k_R, body axes"),
    "rate_gain_Nms_per_rad": _vec(ROTORS_GAINS["rate"], "k_omega, body axes"),
    "desired_rates": Field("str", "difference", choices=RATES,
                           doc="omega_d from the reference's derivatives or finite differences"),
    "tilt_max_deg": Field("float", None, low=0.0, high=89.0, strict=True,
                          doc="largest commanded tilt (default: control_math.tilt_limit_deg)"),
    "horizontal_reserve": Field("float", 0.7, low=0.0, high=1.0,
                                doc="share of the hover horizontal budget the vertical priority "
                                    "keeps for the horizontal demand"),
    "thrust_floor_fraction": Field("float", None, low=0.0, high=1.0,
                                   doc="lowest commanded thrust / m g (default: "
                                       "control_math.thrust_floor)"),
    "braking": {
        "horizontal": Field("float", 0.25, low=0.0, high=1.0, strict=True,
                            doc="share of the hover budget the error shaping brakes with"),
        "vertical": Field("float", 0.8, low=0.0, high=1.0, strict=True),
        "attitude": Field("float", 0.5, low=0.0, high=1.0, strict=True,
                          doc="share of the moment range the rotation feed-forward may use "
                              "(control_math.rotation_feedforward)"),
    },
    "approach_ratio": Field("float", 3.0, low=0.0, allow_inf=True,
                            doc="control_math.approach_limit (inf: none)"),
    "position_error_max_m": Field("float", None, low=0.0, strict=True,
                                  doc="radial limit of e_x (default: none, the paper's law)"),
    "mass_kg": Field("float", None, low=0.0, strict=True, doc="nominal mass (default: model)"),
}


def geometric_defaults(ctx: ControllerContext) -> dict:
    """RotorS's published gains on the RotorS hummingbird; the design rule on any other vehicle.

    The rule (:func:`psta.controllers.design.design_point`): Lee's force and
    moment gains for damping 1 at the design frequencies, ``k_x = m
    omega_p^2``, ``k_v = 2 m omega_p``, ``k_R,i = J_i omega_a,i^2``,
    ``k_omega,i = 2 J_i omega_a,i``.  RotorS's hummingbird gains apply only
    while the model is that vehicle (:func:`psta.controllers.design.is_vehicle`):
    the same preset with another mass is another vehicle.
    """
    from psta.vehicles.presets import preset

    if design.is_vehicle(ctx.model, preset("hummingbird")):
        return {}
    d = design.design_point(ctx.model, ctx.dt, ctx.latency_s)
    wp, wa = d.omega_pos, d.omega_att
    return {
        "position_gain_N_per_m": [d.mass * wp * wp] * 3,
        "velocity_gain_Ns_per_m": [2.0 * d.mass * wp] * 3,
        "attitude_gain_Nm_per_rad": (d.J * wa * wa).tolist(),
        "rate_gain_Nms_per_rad": (2.0 * d.J * wa).tolist(),
    }


@register("geometric", "Lee-Leok-McClamroch 2010 SE(3) tracking control (RotorS gains)",
          GEOMETRIC_SCHEMA, geometric_defaults)
def make_geometric(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The geometric tracking controller of Lee et al. 2010."""
    m = ctx.model
    mass = gains["mass_kg"] if gains["mass_kg"] is not None else float(m.mass)
    tmax = design.thrust_authority(m)
    tilt = gains["tilt_max_deg"]
    if tilt is None:
        tilt = cm.tilt_limit_deg(tmax / (mass * float(m.g)))
    tan_tilt = float(np.tan(np.radians(tilt)))
    floor = cm.thrust_floor(mass * float(m.g), float(m.rotors) > 0.5,
                            gains["thrust_floor_fraction"])
    side = float(cm.lateral_budget(tmax / mass, float(m.g), tan_tilt, np))
    params = GeometricParams(
        k_x=f64(gains["position_gain_N_per_m"]), k_v=f64(gains["velocity_gain_Ns_per_m"]),
        k_att=f64(gains["attitude_gain_Nm_per_rad"]), k_rate=f64(gains["rate_gain_Nms_per_rad"]),
        mass=f64(mass), J=f64(m.J), g=f64(m.g), thrust_min=f64(max(float(m.thrust_min), floor)),
        thrust_max=f64(tmax), moment_max=f64(m.moment_max),
        analytic=f64(1.0 if gains["desired_rates"] == "analytic" else 0.0),
        e_max=f64(np.inf if gains["position_error_max_m"] is None
                  else gains["position_error_max_m"]),
        tan_tilt_max=f64(tan_tilt), reserve=f64(gains["horizontal_reserve"] * side),
        braking=f64([gains["braking"]["horizontal"]] * 2 + [gains["braking"]["vertical"]]),
        approach_ratio=f64(gains["approach_ratio"]),
        ff_limit=f64(gains["braking"]["attitude"] * np.asarray(m.moment_max, float)),
        dt=f64(ctx.dt),
    )
    state = GeometricState(R_d=f64(np.eye(3)), w_d=f64(np.zeros(3)), steps=f64(0.0))
    return ControllerFns(name="geometric", params=params, state=state, step=geometric_step,
                      jittable=True, gains=gains)
