r"""Control math shared by the multicopter controllers (in the spirit of PX4's ControlMath).

Pure, branch-free JAX functions of accelerations per unit mass (m/s^2, world
frame, z up) and of body -> world rotations.  The PSTA/PSMC cascade, the PID
and the geometric controller take their thrust budget, tilt limit, desired
attitude and error shaping from here; the limits they compute are the
run-time bounds fed back to the laws' conditioned integrators
(:func:`psta.controllers.cascade.position_loop`) or to the PID's anti-windup.

The thrust envelope of a vehicle, per unit mass: ``a_top = T_max / m``,
``a_floor = T_floor / m``, gravity ``g`` and the tilt limit ``tan_tilt``.
The pieces, in the order a position loop uses them:

``lateral_budget``
    the horizontal acceleration available while holding altitude,
    :math:`a_{side} = \min(\sqrt{a_{top}^2 - g^2},\ g \tan\theta_{max})`.
``vertical_bounds``
    vertical priority with a horizontal reserve (PX4's ``MPC_THR_XY_MARG``
    idea): the vertical command may use the thrust up to
    :math:`\sqrt{a_{top}^2 - r^2}` with :math:`r = \min(d_{xy}, \rho\, a_{side})`
    kept for the horizontal demand :math:`d_{xy}`, and may not drop below
    :math:`\min(d_{xy}, a_{side}) / \tan\theta_{max}`: a tilted vehicle can only
    push sideways with the thrust it keeps, so the horizontal demand (up to
    the hover budget) has priority over descending.
``lateral_ceiling``
    what is left for the horizontal command at a vertical command
    :math:`a_z`: :math:`\min(\sqrt{a_{top}^2 - a_z^2},\ a_z \tan\theta_{max})`.
``approach_limit``
    no faster speed-up toward the target than the vehicle can brake.
``limit_norm``
    the radial projection of the horizontal command onto that disk.
``desired_attitude``
    Lee et al. 2010: ``R_d = [b_2d x b_3d, b_2d, b_3d]`` from the desired force.
``attitude_and_rate``
    an attitude map and its exact body-frame angular velocity along given
    input rates (forward-mode differentiation).
``rate_filter``
    a critically damped second-order low-pass of a rate that also gives its
    derivative (the desired angular velocity and acceleration).
``braking_shape``
    square-root shaping of large errors so that the sliding surface never
    asks for more deceleration than the vehicle can brake with.

Construction-time rules (NumPy, from the vehicle's parameters):
:func:`tilt_limit_deg` (the tilt it can fly while holding altitude, with a
margin, between a floor and a cap) and :func:`thrust_floor` (the lowest collective thrust
that keeps the rotors' moment authority).
"""

from __future__ import annotations

import numpy as np

from psta._jax import jax, jnp
from psta.geometry import so3

E3 = np.array([0.0, 0.0, 1.0])  #: world z (NumPy: no JAX backend at import)

TILT_CAP_DEG = 60.0  #: default cap of the derived tilt limit, deg
TILT_MARGIN = 0.2  #: share of the excess thrust (T/W - 1) kept for altitude at the tilt limit
TILT_FLOOR_DEG = 40.0  #: smallest derived tilt limit, deg


def tilt_limit_deg(thrust_to_weight: float, cap_deg: float = TILT_CAP_DEG,
                   margin: float = TILT_MARGIN, floor_deg: float = TILT_FLOOR_DEG) -> float:
    r"""The tilt a vehicle can fly while holding altitude with a margin, within [floor, cap].

    .. math::

        \theta_{max} = \min\Big(\theta_{cap},\ \max\big(\theta_{floor},\
            \arccos \frac{1}{1 + (1 - \mu)(r - 1)}\big)\Big)

    with ``r = T_max / (m g)``: at the arccos term the thrust that holds
    altitude, ``m g / cos(theta)``, leaves the share ``mu`` of the excess thrust
    ``(r - 1) m g`` for vertical control.  A vehicle that can only hold
    altitude at small tilts is bounded sideways by its thrust budget
    (:func:`vertical_bounds`, :func:`lateral_ceiling`), not by its tilt limit,
    which then stays at ``floor_deg`` so the vehicle can still push sideways
    with less thrust while it descends.  Examples: the paper's vehicle
    (r = 1.07) 40 deg (its hover budget of 3.7 m/s^2 is thrust-limited at
    20.8 deg), thrust/weight 2: 56.3 deg, the RotorS hummingbird (r = 3.35)
    69.7 deg, capped at 60 deg.
    """
    r = float(thrust_to_weight)
    if not np.isfinite(r):
        return float(cap_deg)
    usable = 1.0 + (1.0 - margin) * max(r - 1.0, 0.0)
    hold = float(np.degrees(np.arccos(1.0 / usable)))
    return float(min(cap_deg, max(floor_deg, hold)))


def thrust_floor(hover_N: float, rotors: bool, floor_fraction: float | None = None) -> float:
    """Lowest collective thrust a controller commands, N.

    ``floor_fraction`` of the hover thrust when given; otherwise 0.5 with
    rotors (a multirotor's moment authority shrinks in proportion to the
    collective thrust once a rotor reaches zero speed, so half the hover
    thrust keeps half its hover authority) and 0.2 for a wrench actuator.
    """
    share = floor_fraction if floor_fraction is not None else (0.5 if rotors else 0.2)
    return float(share * hover_N)


def lateral_budget(a_top, g, tan_tilt, xp=jnp):
    r"""Horizontal acceleration available while holding altitude, m/s^2 (module docstring;
    ``xp``: the array module, ``numpy`` at design time, :mod:`psta.core.arrays`)."""
    return xp.minimum(xp.sqrt(xp.maximum(a_top**2 - g**2, 0.0)), g * tan_tilt)


def vertical_ceiling(demand_xy, a_top, reserve):
    r"""Vertical priority with a horizontal reserve: :math:`\sqrt{a_{top}^2 - \min(d_{xy}, r)^2}`.

    The vertical command may take all the thrust but the part of the
    horizontal demand ``demand_xy`` up to ``reserve`` (m/s^2; PX4's
    ``MPC_THR_XY_MARG`` is the same reserve as a share of the thrust).
    """
    r = jnp.minimum(demand_xy, reserve)
    return jnp.sqrt(jnp.maximum(a_top**2 - r**2, 0.0))


def vertical_bounds(demand_xy, a_top, a_floor, g, tan_tilt, reserve):
    r"""``(lo, hi)`` of the vertical acceleration command, m/s^2, for a horizontal demand.

    .. math::

        hi = \sqrt{a_{top}^2 - \min(d_{xy}, r)^2}, \qquad
        lo = \min\big(hi,\ \max(a_{floor},\ \min(d_{xy}, a_{side}) / \tan\theta_{max})\big)

    ``demand_xy`` is the norm of the horizontal acceleration the position loop
    would command without limits, ``reserve`` the horizontal reserve ``r``
    (m/s^2).
    """
    side = lateral_budget(a_top, g, tan_tilt)
    hi = vertical_ceiling(demand_xy, a_top, reserve)
    lo = jnp.maximum(a_floor, jnp.minimum(demand_xy, side) * (1.0 / jnp.maximum(tan_tilt, 1e-12)))
    return jnp.minimum(lo, hi), hi


def thrust_ceiling_xy(a_z, a_top):
    """Horizontal acceleration the thrust leaves at a vertical command ``a_z``, m/s^2."""
    return jnp.sqrt(jnp.maximum(a_top**2 - a_z**2, 0.0))


def lateral_ceiling(a_z, a_top, tan_tilt):
    r"""Largest horizontal acceleration at a vertical command ``a_z``, m/s^2.

    .. math::

        \min\big(\sqrt{a_{top}^2 - a_z^2},\ a_z \tan\theta_{max}\big)

    the thrust left after the vertical command and the tilt limit.
    """
    return jnp.minimum(thrust_ceiling_xy(a_z, a_top), jnp.maximum(a_z, 0.0) * tan_tilt)


def limit_acceleration(a, lo, hi, a_top, tan_tilt):
    """A desired acceleration (world, m/s^2, gravity included) inside the thrust envelope.

    The vertical part is clipped to ``[lo, hi]`` (:func:`vertical_bounds`,
    :func:`descent_floor`), then the horizontal part projected onto
    :func:`lateral_ceiling`: vertical priority, horizontal reserve and tilt
    limit for a controller without run-time bounds of its own (the geometric
    one).
    """
    a_z = jnp.clip(a[2], lo, hi)
    a_xy, _ = limit_norm(a[:2], lateral_ceiling(a_z, a_top, tan_tilt))
    return jnp.concatenate([a_xy, jnp.atleast_1d(a_z)])


def limit_tilt(b3, tan_tilt):
    """Unit ``b3`` turned towards ``e_3`` until its tilt is at most ``atan(tan_tilt)``.

    A direction pointing down (``b3_z <= 0``) is turned up to the limit too.
    """
    h = jnp.linalg.norm(b3[:2])
    over = h > tan_tilt * b3[2]
    cos_t = 1.0 / jnp.sqrt(1.0 + tan_tilt**2)
    scale = tan_tilt * cos_t / jnp.where(h > 0.0, h, 1.0)
    lim = jnp.concatenate([b3[:2] * scale, jnp.atleast_1d(cos_t)])
    return jnp.where(over | (b3[2] <= 0.0), lim, b3)


def approach_limit(e, v_rel, full, brake, ratio, v_eps):
    r"""Largest acceleration toward the target along one axis while closing in, m/s^2.

    .. math::

        w = \mathrm{clip}\Big(rac{\dot e_{toward}}{v_\epsilon}, 0, 1\Big), \qquad
        a_{go} = (1 - w)\, a_{full} + w \min(a_{full},\ \kappa\, a_{brake})

    with :math:`\dot e_{toward} = \mathrm{sgn}(e)\, v_{rel}` the speed at which
    the vehicle closes the error ``e = p_d - p`` (``v_rel = v - v_d``),
    ``full`` the acceleration the actuator allows toward the target, ``brake``
    what it can brake with in the opposite direction and ``ratio`` =
    :math:`\kappa`.  A vehicle that can accelerate toward its target much
    harder than it can stop (a heavy multicopter descending: thrust/weight
    1.07 brakes a descent with 0.36 m/s^2 but falls with up to 8 m/s^2)
    reaches the braking surface of :func:`braking_shape` with more speed than
    it can take off, and spends the rest of the approach on its thrust clamp
    with nothing left for the horizontal.  At rest (``w = 0``), e.g. held off
    its target by a steady disturbance, the whole range stays available.
    """
    w = jnp.clip(jnp.sign(e) * v_rel / jnp.maximum(v_eps, 1e-9), 0.0, 1.0)
    return (1.0 - w) * full + w * jnp.minimum(full, ratio * brake)


def limit_norm(v, v_max):
    """``v`` scaled onto the ball ``|v| <= v_max`` (radial projection); ``(v, limited)``."""
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    limited = n > v_max
    scale = jnp.where(limited, v_max / jnp.where(limited, n, 1.0), 1.0)
    return v * scale, limited[..., 0]


def desired_attitude(force, yaw):
    r"""Lee et al. 2010: ``R_d = [b_2d x b_3d, b_2d, b_3d]`` (body_d -> world).

    .. math::

        b_{3d} = \frac{f}{\lVert f \rVert}, \quad
        b_{1d} = (\cos\psi_d, \sin\psi_d, 0), \quad
        b_{2d} = \frac{b_{3d} \times b_{1d}}{\lVert b_{3d} \times b_{1d} \rVert}

    ``force`` is any vector along the desired thrust axis (N or m/s^2).
    """
    b3 = force / jnp.linalg.norm(force)
    b1 = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), 0.0 * yaw])
    b2 = jnp.cross(b3, b1)
    b2 = b2 / jnp.linalg.norm(b2)
    return jnp.stack([jnp.cross(b2, b3), b2, b3], axis=-1)


def attitude_and_rate(fn, primals, tangents):
    r"""``(R, omega)``: the attitude ``R = fn(*primals)`` and its body-frame angular velocity.

    .. math::

        \omega = \left(R^T \dot R\right)^\vee, \qquad
        \dot R = \sum_i \frac{\partial\, fn}{\partial x_i} \dot x_i

    with ``tangents`` the rates ``\dot x_i`` of ``primals`` (each in its own
    unit per second), the directional derivative computed exactly by
    ``jax.jvp``: no finite difference of ``R`` between control steps, whose
    rounding a division by the step amplifies (float32 at 1 kHz).
    """
    R, R_dot = jax.jvp(fn, primals, tangents)
    return R, so3.vee(R.T @ R_dot)


def rate_filter(w0, wdot0, raw, alpha, dt):
    r"""Critically damped second-order low-pass of a rate: ``(w, w')``, its own derivative too.

    Backward Euler of :math:`\tau^2 \ddot w + 2\tau \dot w + w = w_{raw}` over one step
    ``dt``, with ``alpha = dt / (tau + dt)``:

    .. math::

        \dot w_k = (1 - \alpha)^2 \dot w_{k-1} + \frac{\alpha^2}{dt} (w_{raw} - w_{k-1}),
        \qquad w_k = w_{k-1} + dt\, \dot w_k

    (``w_k`` evaluated as :math:`\alpha^2 w_{raw} + (1 - \alpha^2) w_{k-1} + dt (1 -
    \alpha)^2 \dot w_{k-1}`, exactly ``w_raw`` at ``alpha = 1``).  ``alpha = 1`` (no filter)
    gives ``w = w_raw`` and its backward difference; with ``tau > 0`` the derivative is the
    filter's state, not a difference of rates: a rate that is itself a difference of
    attitudes reaches ``w'`` with the gain :math:`1/(\tau + dt)^2` instead of
    :math:`1/dt^2` (float32 rounding and sensor noise at a high control rate).
    """
    wdot = (1.0 - alpha) ** 2 * wdot0 + alpha * alpha / dt * (raw - w0)
    w = alpha * alpha * raw + (1.0 - alpha * alpha) * w0 + dt * (1.0 - alpha) ** 2 * wdot0
    return w, wdot


def braking_shape(e, e0):
    r"""Square-root shaping of a tracking error, linear for ``|e| <= e0``.

    .. math::

        \phi(e) = \begin{cases} e & |e| \le e_0 \\
            \mathrm{sgn}(e) \sqrt{2 e_0 |e| - e_0^2} & |e| > e_0 \end{cases},
        \qquad e_0 = a_{brake} H^2

    On the surface ``phi(e) + H e' = 0`` the deceleration ``phi phi' / H^2``
    never exceeds ``a_brake``, so a large error is closed at the speed the
    actuator can still brake from (the "square-root controller" of
    ArduPilot's position loop).  ``phi`` is C^1, odd, non-decreasing, and
    equals ``e`` near the reference, where the paper's linear surface is
    kept unchanged.
    """
    big = jnp.abs(e) > e0
    # the square root only where it is taken: its derivative stays finite everywhere
    root = jnp.sqrt(jnp.where(big, 2.0 * e0 * jnp.abs(e) - e0 * e0, 1.0))
    return jnp.where(big, jnp.sign(e) * root, e)


def braking_accelerations(a_top, a_floor, g, tan_tilt, reserve):
    r"""``(sideways, upwards, downwards)`` decelerations the vehicle can brake with, m/s^2.

    Sideways the hover budget :math:`a_{side}`; upwards (to stop a descent)
    the thrust above gravity left after the horizontal reserve ``r``,
    :math:`\sqrt{a_{top}^2 - r^2} - g`; downwards (to stop a climb) gravity
    above the floor, :math:`g - a_{floor}`.
    """
    side = lateral_budget(a_top, g, tan_tilt)
    up = vertical_ceiling(reserve, a_top, reserve) - g
    return side, jnp.maximum(up, 0.0), jnp.maximum(g - a_floor, 0.0)


def shaped_error(e, H, a_top, a_floor, g, tan_tilt, reserve, braking):
    r"""The position error ``e = p_d - p`` (world, m) shaped for braking, per axis.

    :func:`braking_shape` with :math:`e_0 = b\, a_{brake} H^2`: ``a_brake``
    from :func:`braking_accelerations` (sideways for x and y; for z the
    upward capability when the target is below, so a descent is braked by
    thrust, the downward one when it is above), ``b`` the braking share
    ``braking`` (3,) and ``H`` (3,) the surface's time constant, s (for a PD
    ``k_x e + k_v e'`` it is ``k_v / k_x``).
    """
    side, up, down = braking_accelerations(a_top, a_floor, g, tan_tilt, reserve)
    a_brake = braking * jnp.stack([side, side, jnp.where(e[2] < 0.0, up, down)])
    return braking_shape(e, a_brake * H * H), a_brake


def descent_floor(lo, e_z, v_rel_z, ff_z, H_z, a_brake_z, a_top, a_floor, g, tan_tilt, reserve,
                  ratio):
    """The vertical command's lower bound ``lo`` raised by :func:`approach_limit` in a descent.

    Only while the target is below (``e_z < 0``) and the vehicle closes in
    (``v_rel_z = v_z - v_d,z < 0``): the downward acceleration beyond the
    feed-forward ``ff_z`` (m/s^2, gravity and reference) is at most ``ratio``
    times the upward braking capability, blended in over the closing speed
    ``a_brake_z H_z`` (m/s).
    """
    _, up, _ = braking_accelerations(a_top, a_floor, g, tan_tilt, reserve)
    go = approach_limit(-e_z, -v_rel_z, ff_z - lo, up, ratio, a_brake_z * H_z)
    return jnp.where(e_z < 0.0, jnp.maximum(lo, ff_z - go), lo)


def moment_headroom(thrust, roll_pitch, allocation_inv, speed_sq_max, rotors):
    r"""Largest moment about each body axis the rotors can add, N m, yaw after roll and pitch.

    With the rotors at the squared speeds of the pure thrust,
    :math:`x_0 = A^{-1} [T, 0, 0, 0]`, a moment ``m`` about axis ``i`` alone
    moves them along the column :math:`c_i = A^{-1} e_{i+1}`; it stays
    producible while :math:`0 \le x + m c_i \le \Omega_{max}^2`, so

    .. math::

        |m| \le \min_r \frac{\min(x_r,\ \Omega_{max}^2 - x_r)}{|c_{i,r}|}

    with ``x = x_0`` for roll and pitch and, for yaw (the weakest axis of a
    multirotor, and the one PX4's mixer serves last), ``x`` the speeds that
    already carry the roll and pitch moments ``roll_pitch`` (2,) N m.  Near the
    thrust limit (or near zero thrust) the moment authority shrinks; the
    attitude loop's run-time bounds take it from here.  Without rotors
    (``rotors`` false) the result is ``inf``.
    """
    x0 = allocation_inv[:, 0] * thrust
    x1 = x0 + allocation_inv[:, 1:3] @ roll_pitch
    cols = jnp.abs(allocation_inv[:, 1:])  # (rotors, 3)

    def limit(x, c):
        room = jnp.maximum(jnp.minimum(x, speed_sq_max - x), 0.0)
        return jnp.min(jnp.where(c > 1e-30, room / jnp.where(c > 1e-30, c, 1.0), jnp.inf))

    out = jnp.stack([limit(x0, cols[:, 0]), limit(x0, cols[:, 1]), limit(x1, cols[:, 2])])
    return jnp.where(rotors, out, jnp.inf)


def rotation_feedforward(J, w, RtRd, w_d, wdot_d, limit):
    r"""Lee et al. 2010's feed-forward of the desired rotation, clipped per body axis, N m.

    .. math::

        M_{ff} = \mathrm{clip}\big(J (R^T R_d \dot\omega_d - \omega \times R^T R_d \omega_d),
        \ -M_{lim},\ M_{lim}\big)

    (the last two terms of Lee et al.'s Eq. (16)).  ``\dot omega_d`` comes from
    differences of the desired attitude between control steps, which at a high
    rate on a vibrating plant turns sensor noise into moment noise; the clip
    at ``limit`` (a share of the moment range) keeps that out of the actuators
    while the feedback terms keep their full range.
    """
    ff = J @ (RtRd @ wdot_d - jnp.cross(w, RtRd @ w_d))
    return jnp.clip(ff, -limit, limit)
