"""Cascaded PID in the PX4 style, with anti-windup; PX4-like and platform presets.

World z up, body FLU, ``R`` body -> world (PX4 works in NED / FRD; every sign
change is listed below).  One control step runs five loops:

1. **Position P** (world): ``v_sp = K_p (p_d - p) + v_d``; the horizontal
   part is limited to ``|v_sp,xy| <= v_xy,max`` keeping the P part first
   (PX4's ``constrainXY``), the vertical part to ``[-v_down, v_up]``.
2. **Velocity PID** (world), D on the measurement (no derivative kick):

   .. math::

       a_{sp} = K_{vp} (v_{sp} - v) + I_v - K_{vd} \\dot v + c_{ff} \\ddot p_d,
       \\qquad \\dot v \\approx (v_k - v_{k-1}) / \\Delta t

3. **Acceleration -> thrust and tilt**: thrust direction
   ``b_3 ∝ (a_x, a_y, g)`` (PX4's decoupled tilt; ``g + a_z`` when
   ``decouple_tilt`` is off), limited to ``tilt_max`` from the vertical;
   vertical thrust ``m (a_z + g)``, collective thrust
   ``T = m (a_z + g) / b_3z`` (``/ b_3z`` only with ``tilt_compensation``),
   ``T >= T_min``; then PX4's saturation with vertical priority: with
   ``F = T b_3``, ``F_z <= sqrt(T_max^2 - min(|F_xy|, F_margin)^2)`` and
   ``|F_xy| <= sqrt(T_max^2 - F_z^2)``.  ``R_d`` from ``F`` and ``psi_d``
   (:func:`psta.controllers.control_math.desired_attitude`; PX4's
   ``bodyzToAttitude`` builds the same frame), thrust ``|F|``.
4. **Attitude P on the rotation error** (Brescianini, Hehn, D'Andrea 2013,
   as PX4): the reduced attitude ``R_r = exp((angle(b_3, b_3d) n)^) R``
   turns the thrust axis onto ``b_3d`` by the shortest arc; the yaw still
   missing, ``alpha = yaw(R_r^T R_d)``, is weighted:
   ``R_w = R_r R_z(w_yaw alpha)``.  With ``q_e = quat(R^T R_w)`` (``q_w >= 0``):

   .. math::

       \\omega_{sp} = K_a \\odot 2 \\vec q_e + R^T e_3 \\dot\\psi_d,
       \\qquad K_{a,3} = K_{yaw} / w_{yaw}

   clipped per axis to ``omega_max`` (body frame).
5. **Body-rate PID**, D on the measurement, in angular-acceleration units:

   .. math::

       \\alpha = K_{rp} (\\omega_{sp} - \\omega) + I_\\omega - K_{rd} \\dot\\omega,
       \\qquad M = \\mathrm{clip}(J \\alpha, \\pm M_{max})

Anti-windup (``anti_windup = true``; PX4's three mechanisms):

* vertical velocity integrator: conditional integration, frozen while the
  unsaturated vertical thrust is at ``T_min`` and the error asks for less,
  or at ``T_max`` and it asks for more; then clamped to ``|I_v,z| <= g``;
* horizontal velocity integrator: tracking anti-reset windup (Rundqwist
  1990), the integrated error is ``e_v,xy - (2/K_vp) (a_sp,xy - a_lim,xy)``
  with ``a_lim`` the horizontal acceleration the saturated thrust produces
  (``F_xy / m``) whenever it is smaller than the demand;
* rate integrators: frozen on an axis whose moment is clipped in the
  direction the error pushes, attenuated by ``max(0, 1 - (e/400 deg/s)^2)``
  (PX4), and clamped to ``|I_omega| <= I_max``.

With ``anti_windup = false`` none of these act (a plain integrator, for the
wind-up test).

As in PX4 the velocity D term acts on the measured acceleration, so it
also cancels the share ``K_vd`` of the acceleration feed-forward (20 % with
the PX4 default): on the 1 m / 0.1 Hz circle that alone leaves a 4.6 cm
error on a drag-free vehicle.  PX4 low-pass filters both D paths
(``MPC_VELD_LP``, ``IMU_DGYRO_CUTOFF``); the plant here is noise-free and
they are left out.  PX4 has no gyroscopic feed-forward; neither has this.

Sign changes from PX4 (NED, FRD, thrust along ``-z_b``) to z up / FLU:

* vertical velocity limit: NED ``v_z in [-v_up, v_down]`` becomes
  ``v_z in [-v_down, v_up]``;
* thrust direction: NED ``z_b ∝ (-a_x, -a_y, g)`` (the thrust points along
  ``-z_b``) becomes ``b_3 ∝ (a_x, a_y, g)`` (thrust along ``+b_3``);
* vertical thrust: NED ``a_z (T_h/g) - T_h`` (negative = up) becomes
  ``+m (a_z + g)`` with the hover thrust ``T_h = m g``;
* vertical anti-windup: NED "thrust at minimum and ``e_v,z >= 0``" (error
  pointing down) becomes ``e_v,z <= 0``, and at the maximum ``e_v,z >= 0``;
* body rates: FRD ``(p, q, r)`` = FLU ``(p, -q, -r)``; gains are per axis
  and symmetric, so only the yaw-rate feed-forward ``R^T e_3 psi_d'`` is
  written in the new frame (``psi`` is measured about world z up here).

Presets (``preset``; every gain may be overridden, ``None`` = preset value)
-------------------------------------------------------------------------
``"px4"``: PX4 defaults (PX4-Autopilot ``mc_pos_control`` /
``mc_att_control`` / ``mc_rate_control`` parameter files): ``MPC_XY_P 0.95``,
``MPC_Z_P 1.0``; ``MPC_XY_VEL_P/I/D_ACC 1.8 / 0.4 / 0.2``,
``MPC_Z_VEL_P/I/D_ACC 4.0 / 2.0 / 0``; ``MPC_XY_VEL_MAX 12``,
``MPC_Z_VEL_MAX_UP 3``, ``_DN 1.5`` m/s; ``MPC_TILTMAX_AIR 45 deg``;
``MPC_THR_MIN 0.12``, ``MPC_THR_XY_MARG 0.3`` (fractions of ``T_max``);
``MC_ROLL_P = MC_PITCH_P 4.0`` (PX4 main; 6.5 in older releases),
``MC_YAW_P 2.8``, ``MC_YAW_WEIGHT 0.4``; rate limits 220 / 220 / 200 deg/s;
``MC_*RATE_P/I/D`` = 0.15 / 0.2 / 0.003 (roll, pitch), 0.2 / 0.1 / 0 (yaw),
integrator limits 0.3.  PX4's rate gains act on a torque normalised to
``[-1, 1]``; they are converted to angular-acceleration gains with the
hummingbird's authority per unit inertia (``l k_f Omega_max^2 / J_xx =
146 rad/s^2`` roll/pitch, ``2 k_m k_f Omega_max^2 / J_zz = 16 rad/s^2`` yaw)
for *every* vehicle, so ``K_rp = (21.9, 21.9, 3.2) 1/s``,
``K_ri = (29.2, 29.2, 1.6) 1/s^2``, ``K_rd = (0.44, 0.44, 0)``.  That keeps
the rate-loop bandwidth a PX4 default gives a small airframe; with the
3.81 kg vehicle's own authority (``2 N m / 0.1 = 20 rad/s^2``) the rate
loop would be 3 1/s, slower than the attitude loop it serves.  The
integrator limits and the output limit stay fractions of the vehicle's own
authority (``0.3 M_max / J`` and ``M_max``).

``"platform"``: nonlinearquad's cascaded PID (reference-systems.md A,
``pid.ipynb``): x -> theta_c ``kp 0.028, kd 0.076`` and y -> phi_c
``kp 0.058, kd 0.11`` rad per m (and per m/s), ``|out| <= pi/12``;
z ``kp 50 N/m, kd 23 N s/m``; roll / pitch ``kp 7.63 N m/rad``,
``kd 0.95 / 1.55 N m s/rad``, ``|out| <= pi/6 N m``; yaw
``psi_dot_c = 1 (psi_d - psi)``, ``|.| <= pi/8`` rad/s, then
``tau_psi = 2.86 (psi_dot_c - r)``, ``|.| <= pi N m``; no integrators, no
acceleration feed-forward.  Rewritten in this cascade, a PD ``kp e + kd e'``
is a P position loop feeding a P velocity loop:
``K_p = kp/kd``, ``K_vp = g kd`` for x, y (small angles, ``a = g tan(theta)
~ g theta``) and ``K_vp = kd/m`` for z; ``K_a = kp/kd``, ``K_rp = kd/J``
for the attitude.  So ``K_p = (0.368, 0.527, 2.174) 1/s``,
``K_vp = (0.746, 1.079, 6.04) 1/s``, ``K_a = (8.03, 4.92, 1.0) 1/s``,
``K_rp = (0.95, 1.55, 2.86)/J``.  ``J`` is the model's on ``paper`` and
``platform`` (so the torque gains are the printed N m values) and the
platform's true inertia on other vehicles (same closed loop per unit
inertia; the moment limits scale with it).  Sign changes from the NED
original: ``theta_c = -PID_x`` there because a nose-up pitch accelerates
towards -x in NED; here the thrust direction is built from the world
acceleration, so x and y have no sign flip; the z PID's output is negated
there (``thrust = -(PID_z - m g)`` with ``e_z = z_d - z`` down) and is
``m g + 50 e_z + 23 e_z'`` here with ``e_z`` up.  Approximations: the
platform's error derivative is a dirty derivative (``tau = 0.05 s``) of the
whole error (here ``v_d - v``, no filter, and ``-omega`` in the rate loop
instead of ``d(angle_c - angle)/dt``); its tilt limits are per Euler angle
(a square), here a cone of 15 deg; its angle errors are Euler-angle
differences, here the rotation error (equal to first order); its
``|z error| <= 4 m`` clip is the vertical speed limit ``4 K_p,z = 8.7 m/s``.
"""

from __future__ import annotations

import copy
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
from psta.vehicles.presets import PLATFORM_J

E3 = np.array([0.0, 0.0, 1.0])  #: world z (NumPy: no JAX backend at import)
G_REF = 9.81  #: m/s^2, g of the platform's small-angle conversion
RATE_I_FADE = np.radians(400.0)  #: rad/s, PX4's rate-error scale of the I attenuation


class PIDParams(NamedTuple):
    """Gains, limits and nominal model of the cascaded PID (arrays; batchable)."""

    pos_p: jnp.ndarray  #: (3,) 1/s, position error -> velocity setpoint, world axes
    vel_max: jnp.ndarray  #: (3,) m/s, [horizontal norm, up, down]
    vel_p: jnp.ndarray  #: (3,) 1/s, velocity error -> acceleration, world axes
    vel_i: jnp.ndarray  #: (3,) 1/s^2, velocity-error integral gain
    vel_d: jnp.ndarray  #: (3,) dimensionless, measured acceleration gain
    vel_int_max: jnp.ndarray  #: (3,) m/s^2, clamp of the velocity integrator (inf: none)
    acc_ff: jnp.ndarray  #: 1.0: reference acceleration fed forward; 0.0: not
    tan_tilt_max: jnp.ndarray  #: tangent of the largest commanded tilt
    decouple: jnp.ndarray  #: 1.0: tilt from (a_x, a_y, g); 0.0: from (a_x, a_y, g + a_z)
    tilt_comp: jnp.ndarray  #: 1.0: collective thrust divided by b_3z
    mass: jnp.ndarray  #: nominal mass, kg
    g: jnp.ndarray  #: gravity, m/s^2
    thrust_min: jnp.ndarray  #: N, lowest collective thrust
    thrust_max: jnp.ndarray  #: N, thrust the saturation logic allocates
    xy_margin: jnp.ndarray  #: N, horizontal thrust kept when vertical saturates
    att_p: jnp.ndarray  #: (3,) 1/s, rotation error -> rate setpoint (yaw not yet / w_yaw)
    yaw_weight: jnp.ndarray  #: dimensionless in [0, 1], yaw share of the reduced attitude
    rate_max: jnp.ndarray  #: (3,) rad/s, body-rate setpoint limits (inf: none)
    rate_p: jnp.ndarray  #: (3,) 1/s, rate error -> angular acceleration, body axes
    rate_i: jnp.ndarray  #: (3,) 1/s^2
    rate_d: jnp.ndarray  #: (3,) dimensionless, measured angular-acceleration gain
    rate_int_max: jnp.ndarray  #: (3,) rad/s^2, clamp of the rate integrator
    J: jnp.ndarray  #: (3, 3) nominal inertia, kg m^2, body frame
    moment_max: jnp.ndarray  #: (3,) N m, output limit
    anti_windup: jnp.ndarray  #: 1.0: anti-windup on; 0.0: plain integrators
    dt: jnp.ndarray  #: control period, s


class PIDState(NamedTuple):
    """Integrators and the previous measurements of the D terms."""

    vel_int: jnp.ndarray  #: (3,) m/s^2, velocity integrator (world)
    rate_int: jnp.ndarray  #: (3,) rad/s^2, body-rate integrator (body)
    v_prev: jnp.ndarray  #: (3,) m/s, previous measured velocity (world)
    w_prev: jnp.ndarray  #: (3,) rad/s, previous measured body rate
    started: jnp.ndarray  #: 0.0 before the first step, then 1.0


def _safe_div(a, b):
    return a / jnp.where(b > 0.0, b, 1.0)


def constrain_xy(v0, v1, vmax):
    """``v0 + v1`` limited to norm ``vmax``, keeping ``v0`` first (PX4's ``constrainXY``).

    If ``|v0 + v1| <= vmax`` the sum; else if ``|v0| >= vmax``, ``v0``
    scaled to ``vmax``; else ``v0 + s u1`` (``u1 = v1/|v1|``) with ``s >= 0``
    solving ``|v0 + s u1| = vmax``.
    """
    total = v0 + v1
    n_tot = jnp.linalg.norm(total)
    n0 = jnp.linalg.norm(v0)
    n1 = jnp.linalg.norm(v1)
    u1 = v1 * _safe_div(1.0, n1)
    b = v0 @ u1
    s = -b + jnp.sqrt(jnp.maximum(b * b - n0 * n0 + vmax * vmax, 0.0))
    fits = n_tot <= vmax
    scaled0 = v0 * _safe_div(vmax, n0)
    return jnp.where(fits, total, jnp.where(n0 >= vmax, scaled0, v0 + s * u1))


def _rot_z(a):
    c, s = jnp.cos(a), jnp.sin(a)
    o, i = jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.stack([jnp.stack([c, -s, o]), jnp.stack([s, c, o]), jnp.stack([o, o, i])])


def attitude_rate_setpoint(p: PIDParams, R, R_d, yaw_rate):
    """Step 4 of the module docstring: body-rate setpoint (rad/s) from ``R``, ``R_d``."""
    ez, ezd = R @ E3, R_d @ E3
    axis = jnp.cross(ez, ezd)
    s = jnp.linalg.norm(axis)
    angle = jnp.arctan2(s, ez @ ezd)
    R_r = so3.exp(axis * _safe_div(angle, s)) @ R
    # thrust axes exactly opposite: no reduced rotation is defined, take the full attitude
    R_r = jnp.where((s < 1e-9) & (ez @ ezd < 0.0), R_d, R_r)
    R_mix = R_r.T @ R_d
    alpha = jnp.arctan2(R_mix[1, 0], R_mix[0, 0])
    R_w = R_r @ _rot_z(p.yaw_weight * alpha)
    q = so3.to_quaternion(R.T @ R_w)
    w = p.yaw_weight
    gain = jnp.asarray(p.att_p).at[2].set(  # a NumPy gain outside jit (psta.core.arrays)
        jnp.where(w > 1e-4, p.att_p[2] / jnp.where(w > 1e-4, w, 1.0), p.att_p[2]))
    w_sp = gain * 2.0 * q[1:] + R.T @ E3 * yaw_rate
    return jnp.clip(w_sp, -p.rate_max, p.rate_max)


def pid_step(params: PIDParams, state: PIDState, meas: Measurement, ref: Reference):
    """One control step of the cascaded PID: ``(state, Wrench)`` (module docstring)."""
    p = params
    aw = p.anti_windup > 0.5
    # 1. position P
    v_pos = p.pos_p * (ref.p - meas.p)
    v_xy = constrain_xy(v_pos[:2], ref.v[:2], p.vel_max[0])
    v_z = jnp.clip(v_pos[2] + ref.v[2], -p.vel_max[2], p.vel_max[1])
    v_sp = jnp.concatenate([v_xy, jnp.atleast_1d(v_z)])
    # 2. velocity PID (D on the measured acceleration)
    e_v = v_sp - meas.v
    acc = jnp.where(state.started > 0.5, (meas.v - state.v_prev) / p.dt, jnp.zeros(3))
    a_sp = p.vel_p * e_v + state.vel_int - p.vel_d * acc + p.acc_ff * ref.a
    # 3. acceleration -> thrust vector, vertical priority
    up = jnp.maximum(p.g + jnp.where(p.decouple > 0.5, 0.0, a_sp[2]), 0.1 * p.g)
    b3 = jnp.concatenate([a_sp[:2], jnp.atleast_1d(up)])
    b3 = cm.limit_tilt(b3 / jnp.linalg.norm(b3), p.tan_tilt_max)
    T = p.mass * (a_sp[2] + p.g) / jnp.where(p.tilt_comp > 0.5, b3[2], 1.0)
    F = jnp.maximum(T, p.thrust_min) * b3
    F_z_free = F[2]
    n_xy = jnp.linalg.norm(F[:2])
    F_z = jnp.minimum(F_z_free, cm.vertical_ceiling(n_xy, p.thrust_max, p.xy_margin))
    xy_max = cm.thrust_ceiling_xy(F_z, p.thrust_max)
    F_xy = F[:2] * jnp.minimum(1.0, _safe_div(xy_max, n_xy))
    F = jnp.concatenate([F_xy, jnp.atleast_1d(F_z)])
    thrust = jnp.clip(jnp.linalg.norm(F), p.thrust_min, p.thrust_max)
    R_d = desired_attitude(F, ref.yaw)
    # velocity anti-windup
    frozen_z = ((F_z_free <= p.thrust_min * b3[2] + 1e-12) & (e_v[2] <= 0.0)) | (
        (F_z_free >= p.thrust_max) & (e_v[2] >= 0.0))
    e_z = jnp.where(aw & frozen_z, 0.0, e_v[2])
    a_prod = F_xy / p.mass
    a_lim = jnp.where(a_sp[:2] @ a_sp[:2] > a_prod @ a_prod, a_prod, a_sp[:2])
    arw = _safe_div(2.0, p.vel_p[0]) * (a_sp[:2] - a_lim)
    e_xy = jnp.where(aw, e_v[:2] - arw, e_v[:2])
    vel_int = state.vel_int + p.vel_i * jnp.concatenate([e_xy, jnp.atleast_1d(e_z)]) * p.dt
    vel_int = jnp.where(aw, jnp.clip(vel_int, -p.vel_int_max, p.vel_int_max), vel_int)
    # 4. attitude P -> rate setpoint
    w_sp = attitude_rate_setpoint(p, meas.R, R_d, ref.yaw_rate)
    # 5. rate PID (D on the measured angular acceleration) -> moment
    e_w = w_sp - meas.w
    w_dot = jnp.where(state.started > 0.5, (meas.w - state.w_prev) / p.dt, jnp.zeros(3))
    alpha = p.rate_p * e_w + state.rate_int - p.rate_d * w_dot
    M_free = p.J @ alpha
    moment = jnp.clip(M_free, -p.moment_max, p.moment_max)
    pushing = ((M_free >= p.moment_max) & (e_w > 0.0)) | ((M_free <= -p.moment_max) & (e_w < 0.0))
    fade = jnp.maximum(0.0, 1.0 - (e_w / RATE_I_FADE) ** 2)
    e_int = jnp.where(aw, jnp.where(pushing, 0.0, e_w * fade), e_w)
    rate_int = state.rate_int + p.rate_i * e_int * p.dt
    rate_int = jnp.where(aw, jnp.clip(rate_int, -p.rate_int_max, p.rate_int_max), rate_int)
    new = PIDState(vel_int=vel_int, rate_int=rate_int, v_prev=meas.v, w_prev=meas.w,
                   started=jnp.asarray(1.0))
    return new, Wrench(thrust=thrust, moment=moment)


# --- presets, gains, registration ----------------------------------------------------------

PRESETS = ("derived", "px4", "platform")

#: PX4 parameter defaults (see the module docstring), SI units
PX4 = dict(
    position_p_per_s=[0.95, 0.95, 1.0],
    velocity_max_m_s=[12.0, 3.0, 1.5],
    velocity_p_per_s=[1.8, 1.8, 4.0],
    velocity_i_per_s2=[0.4, 0.4, 2.0],
    velocity_d=[0.2, 0.2, 0.0],
    velocity_integral_max_m_s2=[np.inf, np.inf, 9.81],
    acceleration_feedforward=True,
    tilt_max_deg=45.0,
    decouple_tilt=True,
    tilt_compensation=True,
    thrust_min_fraction=0.12,
    horizontal_margin_fraction=0.3,
    attitude_p_per_s=[4.0, 4.0, 2.8],
    yaw_weight=0.4,
    rate_max_deg_s=[220.0, 220.0, 200.0],
)
PX4_RATE_NORMALISED = dict(p=(0.15, 0.15, 0.2), i=(0.2, 0.2, 0.1), d=(0.003, 0.003, 0.0),
                           int_lim=(0.3, 0.3, 0.3))

#: nonlinearquad's PID (reference-systems.md A), printed units
PLATFORM_RAW = dict(x=(0.028, 0.076), y=(0.058, 0.11), z=(50.0, 23.0), tilt=np.pi / 12,
                    roll=(7.63, 0.95), pitch=(7.63, 1.55), yaw=1.0, yaw_rate_max=np.pi / 8,
                    yaw_rate_kp=2.86, moment_max=(np.pi / 6, np.pi / 6, np.pi), z_error_max=4.0,
                    mass=3.81)


def hummingbird_authority() -> np.ndarray:
    """RotorS hummingbird: largest moment per unit inertia, rad/s^2 (roll, pitch, yaw)."""
    from psta.vehicles.presets import preset

    return design.moment_authority(preset("hummingbird")) / np.array([0.007, 0.007, 0.012])


def _derived_preset(ctx: ControllerContext) -> dict:
    """The rule of :mod:`psta.controllers.design` in the PX4 structure (module docstring).

    Position P -> velocity PI as a PD with damping 1 at ``omega_p``:
    ``K_vp = 2 omega_p``, ``K_p = omega_p / 2`` (``K_vp K_p = omega_p^2``), the
    integral zero a quarter below (``K_vi = K_vp omega_p / 4``); attitude P ->
    rate PI the same at ``omega_a`` per body axis (``K_rp = 2 omega_a``,
    ``K_a = omega_a / 2``, ``K_ri = K_rp omega_a / 4``, no D terms).  The tilt
    limit is the derived one (:func:`psta.controllers.control_math.tilt_limit_deg`),
    the thrust floor that of :func:`~psta.controllers.control_math.thrust_floor`;
    velocity and rate limits, the horizontal margin and the yaw weight are
    PX4's defaults.
    """
    d = design.design_point(ctx.model, ctx.dt, ctx.latency_s)
    wp, wa = d.omega_pos, d.omega_att
    floor = cm.thrust_floor(d.mass * d.g, d.rotors) / d.thrust_max
    alpha = np.where(np.isfinite(d.alpha_max), d.alpha_max, wa * wa)
    return {**PX4,
            "position_p_per_s": [wp / 2.0] * 3,
            "velocity_p_per_s": [2.0 * wp] * 3,
            "velocity_i_per_s2": [wp * wp / 2.0] * 3,
            "velocity_d": [0.0, 0.0, 0.0],
            "tilt_max_deg": d.tilt_deg,
            "thrust_min_fraction": float(floor) if np.isfinite(floor) else 0.0,
            "attitude_p_per_s": (wa / 2.0).tolist(),
            "rate_p_per_s": (2.0 * wa).tolist(),
            "rate_i_per_s2": (wa * wa / 2.0).tolist(),
            "rate_d": [0.0, 0.0, 0.0],
            "rate_integral_max_rad_s2": (0.3 * alpha).tolist(),
            "moment_max_Nm": d.moment_max.tolist()}


def _px4_preset(ctx: ControllerContext) -> dict:
    ref = hummingbird_authority()
    own = design.moment_authority(ctx.model) / np.diagonal(np.asarray(ctx.model.J))
    n = PX4_RATE_NORMALISED
    return {**PX4,
            "rate_p_per_s": (np.asarray(n["p"]) * ref).tolist(),
            "rate_i_per_s2": (np.asarray(n["i"]) * ref).tolist(),
            "rate_d": (np.asarray(n["d"]) * ref).tolist(),
            "rate_integral_max_rad_s2": (np.asarray(n["int_lim"]) * own).tolist(),
            "moment_max_Nm": design.moment_authority(ctx.model).tolist()}


def _platform_preset(ctx: ControllerContext) -> dict:
    r = PLATFORM_RAW
    Jm = np.diagonal(np.asarray(ctx.model.J))
    J_ref = Jm if _on_platform(ctx) else np.asarray(PLATFORM_J)
    kp_z, kd_z = r["z"]
    K_pz = kp_z / kd_z
    kd_att = np.array([r["roll"][1], r["pitch"][1], r["yaw_rate_kp"]])
    return {
        "position_p_per_s": [r["x"][0] / r["x"][1], r["y"][0] / r["y"][1], K_pz],
        "velocity_max_m_s": [np.inf, r["z_error_max"] * K_pz, r["z_error_max"] * K_pz],
        "velocity_p_per_s": [G_REF * r["x"][1], G_REF * r["y"][1], kd_z / r["mass"]],
        "velocity_i_per_s2": [0.0, 0.0, 0.0],
        "velocity_d": [0.0, 0.0, 0.0],
        "velocity_integral_max_m_s2": [0.0, 0.0, 0.0],
        "acceleration_feedforward": False,
        "tilt_max_deg": float(np.degrees(r["tilt"])),
        "decouple_tilt": True,
        "tilt_compensation": False,
        "thrust_min_fraction": 0.0,
        "horizontal_margin_fraction": 0.0,
        "attitude_p_per_s": [r["roll"][0] / r["roll"][1], r["pitch"][0] / r["pitch"][1],
                             r["yaw"]],
        "yaw_weight": 1.0,
        "rate_max_deg_s": [np.inf, np.inf, float(np.degrees(r["yaw_rate_max"]))],
        "rate_p_per_s": (kd_att / J_ref).tolist(),
        "rate_i_per_s2": [0.0, 0.0, 0.0],
        "rate_d": [0.0, 0.0, 0.0],
        "rate_integral_max_rad_s2": [0.0, 0.0, 0.0],
        "moment_max_Nm": (np.asarray(r["moment_max"]) * Jm / J_ref).tolist(),
    }


def _v(doc, allow_inf=False):
    return Field("floats", None, low=0.0, size=3, broadcast=True, allow_inf=allow_inf, doc=doc)


def _f(doc, high=None, strict=False):
    return Field("float", None, low=0.0, high=high, strict=strict, doc=doc)


PID_SCHEMA = {
    "preset": Field("str", None, choices=PRESETS,
                    doc="gain set the other fields default to (default: 'platform' on the "
                        "paper's vehicle, whose published PID it is, else 'derived')"),
    "position_p_per_s": _v("K_p, world x, y, z"),
    "velocity_max_m_s": _v("[horizontal, up, down] velocity setpoint limits", allow_inf=True),
    "velocity_p_per_s": _v("K_vp, world x, y, z"),
    "velocity_i_per_s2": _v("K_vi"),
    "velocity_d": _v("K_vd, on the measured acceleration"),
    "velocity_integral_max_m_s2": _v("clamp of the velocity integrator", allow_inf=True),
    "acceleration_feedforward": Field("bool", None, doc="add the reference acceleration"),
    "tilt_max_deg": _f("largest commanded tilt", high=89.0, strict=True),
    "decouple_tilt": Field("bool", None, doc="tilt from (a_x, a_y, g) as PX4"),
    "tilt_compensation": Field("bool", None, doc="divide the vertical thrust by cos(tilt)"),
    "thrust_min_fraction": _f("lowest thrust, fraction of T_max", high=1.0),
    "horizontal_margin_fraction": _f("horizontal thrust kept at vertical saturation", high=1.0),
    "attitude_p_per_s": _v("K_a, body roll, pitch, yaw"),
    "yaw_weight": _f("yaw share of the reduced-attitude error", high=1.0),
    "rate_max_deg_s": _v("body-rate setpoint limits", allow_inf=True),
    "rate_p_per_s": _v("K_rp, angular acceleration per rate error"),
    "rate_i_per_s2": _v("K_ri"),
    "rate_d": _v("K_rd, on the measured angular acceleration"),
    "rate_integral_max_rad_s2": _v("clamp of the rate integrator", allow_inf=True),
    "moment_max_Nm": _v("moment output limit (default: the vehicle's authority)",
                        allow_inf=True),
    "anti_windup": Field("bool", True, doc="integrator clamps and conditional integration"),
    "mass_kg": Field("float", None, low=0.0, strict=True, doc="nominal mass (default: model)"),
}

_PRESET_FNS = {"derived": _derived_preset, "px4": _px4_preset, "platform": _platform_preset}
_NOT_PRESET = ("preset", "anti_windup", "mass_kg")


def resolve_preset(ctx: ControllerContext, gains: dict) -> dict:
    """The gains with every ``None`` replaced by the chosen preset's value."""
    table = copy.deepcopy(_PRESET_FNS[gains["preset"]](ctx))
    out = {k: (table[k] if v is None and k not in _NOT_PRESET else v) for k, v in gains.items()}
    for k in ("velocity_max_m_s", "rate_max_deg_s", "velocity_integral_max_m_s2",
              "rate_integral_max_rad_s2", "moment_max_Nm"):
        out[k] = [float(x) for x in out[k]]
    return out


def _on_platform(ctx: ControllerContext) -> bool:
    """Whether the model is nonlinearquad's vehicle (``paper`` or ``platform``), unmodified."""
    from psta.vehicles.presets import preset

    return any(design.is_vehicle(ctx.model, preset(n)) for n in ("paper", "platform"))


def _pid_defaults(ctx: ControllerContext) -> dict:
    """The platform's published PID on its own vehicle, the design rule elsewhere."""
    return {"preset": "platform" if _on_platform(ctx) else "derived"}


@register("pid", "cascaded PID, PX4 style, anti-windup (presets: px4, platform)", PID_SCHEMA,
          _pid_defaults)
def make_pid(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The cascaded PID of the module docstring."""
    g = resolve_preset(ctx, gains)
    m = ctx.model
    b = lambda x: f64(1.0 if x else 0.0)  # noqa: E731
    mass = g["mass_kg"] if g["mass_kg"] is not None else float(m.mass)
    tmax = design.thrust_authority(m)
    tmin = max(float(m.thrust_min), max(g["thrust_min_fraction"], 1e-3) * tmax)
    params = PIDParams(
        pos_p=f64(g["position_p_per_s"]), vel_max=f64(g["velocity_max_m_s"]),
        vel_p=f64(g["velocity_p_per_s"]), vel_i=f64(g["velocity_i_per_s2"]),
        vel_d=f64(g["velocity_d"]), vel_int_max=f64(g["velocity_integral_max_m_s2"]),
        acc_ff=b(g["acceleration_feedforward"]),
        tan_tilt_max=f64(np.tan(np.radians(g["tilt_max_deg"]))),
        decouple=b(g["decouple_tilt"]), tilt_comp=b(g["tilt_compensation"]),
        mass=f64(mass), g=f64(m.g), thrust_min=f64(tmin), thrust_max=f64(tmax),
        xy_margin=f64(g["horizontal_margin_fraction"] * tmax),
        att_p=f64(g["attitude_p_per_s"]), yaw_weight=f64(g["yaw_weight"]),
        rate_max=f64(np.radians(g["rate_max_deg_s"])), rate_p=f64(g["rate_p_per_s"]),
        rate_i=f64(g["rate_i_per_s2"]), rate_d=f64(g["rate_d"]),
        rate_int_max=f64(g["rate_integral_max_rad_s2"]), J=f64(m.J),
        moment_max=f64(g["moment_max_Nm"]), anti_windup=b(g["anti_windup"]), dt=f64(ctx.dt),
    )
    z = f64(np.zeros(3))
    state = PIDState(vel_int=z, rate_int=z, v_prev=z, w_prev=z, started=f64(0.0))
    return ControllerFns(name="pid", params=params, state=state, step=pid_step, jittable=True,
                      gains=g)
