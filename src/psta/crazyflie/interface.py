"""psta's records <-> the Crazyflie firmware's structs (``stabilizer_types.h``).

The firmware's world frame is z up like psta's, its body frame is FLU, and
its ``control_t`` in force-torque mode is SI; it differs in units (degrees,
g) and in its legacy Euler angles, whose pitch is inverted.  Every
conversion (``docs/firmware/crazyflie.md`` has the table):

=====================================  ============================================
firmware field                         from psta
=====================================  ============================================
``state.position``, m, world           ``Measurement.p``
``state.velocity``, m/s, world         ``Measurement.v``
``state.attitudeQuaternion`` (x,y,z,w) ``R`` (body -> world) as a unit quaternion
``state.attitude`` deg, ZYX            ``(roll, -pitch, yaw)`` of ``R`` in degrees
``state.acc``, g, world, minus 1 g     not measured: 0 (none of the four reads it)
``sensors.gyro``, deg/s, body          ``degrees(Measurement.w)``
``setpoint.position/velocity/...``     ``Reference.p, v, a, j`` (``mode.x/y/z = modeAbs``)
``setpoint.attitude.yaw``, deg         ``degrees(Reference.yaw)`` (``mode.yaw = modeAbs``)
``setpoint.attitudeRate``, deg/s, body the reference's body rates by flatness (below)
=====================================  ============================================

Output: the firmware turns ``control_t`` (legacy int16 roll/pitch/yaw and
thrust, or thrust N and torques N m) into motor commands with its own
``powerDistribution`` and ``powerDistributionCap`` (called here through the
bindings); a command ``u_i`` in ``[0, 65535]`` is the thrust
``f_i = THRUST_MAX u_i / 65535`` (the firmware's battery compensation makes
thrust linear in the command, ``motorsCompensateBatteryVoltage``), ``0``
below ``THRUST_MIN``.  The wrench follows from the motor geometry
(:mod:`psta.crazyflie.params`).  The cap is applied in command units, before
the battery compensation rather than after it (a linear stand-in for the
compensation's cubic).

The body rates of the setpoint are those the firmware's high-level commander
sends (``crtp_commander_high_level.c``: the trajectory's ``omega``), from
differential flatness (Mellinger & Kumar 2011, Eq. (7)-(8)):
``z_b = (a + g e_3)/|a + g e_3|``, ``h = (j - (z_b . j) z_b)/|a + g e_3|``,
``omega = (-h . y_b, h . x_b, psi' z_b . e_3)``.
"""

from __future__ import annotations

import math

import numpy as np

from psta.crazyflie import params as cf
from psta.geometry import so3

GRAVITY_M_S2 = 9.81  #: firmware ``GRAVITY_MAGNITUDE`` (physicalConstants.h), m/s^2


def quaternion_xyzw(R: np.ndarray) -> tuple:
    """Unit quaternion ``(x, y, z, w)`` of the rotation matrix ``R`` (``w >= 0``)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cand = (tr, R[0, 0], R[1, 1], R[2, 2])
    i = int(np.argmax(cand))
    if i == 0:
        q = (R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1], 1.0 + tr)
    elif i == 1:
        q = (1.0 + 2 * R[0, 0] - tr, R[0, 1] + R[1, 0], R[0, 2] + R[2, 0], R[2, 1] - R[1, 2])
    elif i == 2:
        q = (R[0, 1] + R[1, 0], 1.0 + 2 * R[1, 1] - tr, R[1, 2] + R[2, 1], R[0, 2] - R[2, 0])
    else:
        q = (R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1.0 + 2 * R[2, 2] - tr, R[1, 0] - R[0, 1])
    q = np.asarray(q) / np.linalg.norm(q)
    return tuple(float(x) for x in (-q if q[3] < 0 else q))


def euler_deg_legacy(R: np.ndarray) -> tuple:
    """The firmware's ``state.attitude``: ZYX roll, *minus* pitch, yaw, in degrees."""
    roll, pitch, yaw = (math.degrees(float(x)) for x in so3.to_euler_zyx(R, xp=np))
    return roll, -pitch, yaw


def flat_body_rates(a, j, yaw, yaw_rate, g: float = GRAVITY_M_S2) -> np.ndarray:
    """Body rates (rad/s, FLU) of a reference by flatness (module docstring)."""
    t = np.asarray(a, float) + np.array([0.0, 0.0, g])
    c = float(np.linalg.norm(t))
    z_b = t / c
    x_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b)
    x_b = np.cross(y_b, z_b)
    j = np.asarray(j, float)
    h = (j - (z_b @ j) * z_b) / c
    return np.array([-(h @ y_b), h @ x_b, yaw_rate * z_b[2]])


def fill_state(fw, state, sensors, meas) -> None:
    """Write a psta ``Measurement`` into the firmware's ``state_t`` and ``sensorData_t``."""
    p, v, R, w = (np.asarray(x, float) for x in (meas.p, meas.v, meas.R, meas.w))
    state.position.x, state.position.y, state.position.z = (float(x) for x in p)
    state.velocity.x, state.velocity.y, state.velocity.z = (float(x) for x in v)
    q = state.attitudeQuaternion
    q.x, q.y, q.z, q.w = quaternion_xyzw(R)
    state.attitude.roll, state.attitude.pitch, state.attitude.yaw = euler_deg_legacy(R)
    state.acc.x = state.acc.y = state.acc.z = 0.0
    sensors.gyro.x, sensors.gyro.y, sensors.gyro.z = (math.degrees(float(x)) for x in w)


def fill_setpoint(fw, setpoint, ref) -> None:
    """Write a psta ``Reference`` into ``setpoint_t`` as the high-level commander does."""
    p, v, a, j = (np.asarray(x, float) for x in (ref.p, ref.v, ref.a, ref.j))
    yaw, yaw_rate = float(ref.yaw), float(ref.yaw_rate)
    for name, vec in (("position", p), ("velocity", v), ("acceleration", a), ("jerk", j)):
        s = getattr(setpoint, name)
        s.x, s.y, s.z = (float(x) for x in vec)
    setpoint.attitude.roll = setpoint.attitude.pitch = 0.0
    setpoint.attitude.yaw = math.degrees(yaw)
    rates = np.degrees(flat_body_rates(a, j, yaw, yaw_rate))
    setpoint.attitudeRate.roll, setpoint.attitudeRate.pitch, setpoint.attitudeRate.yaw = (
        float(x) for x in rates)
    m = setpoint.mode
    m.x = m.y = m.z = fw.modeAbs
    m.yaw = fw.modeAbs
    m.roll = m.pitch = m.quat = fw.modeDisable
    setpoint.velocity_body = False


#: (4, 4) map from motor thrusts (N, M1..M4) to (T [N], M_x, M_y, M_z [N m]), body FLU
MOTORS_TO_WRENCH = np.array([
    [1.0, 1.0, 1.0, 1.0],
    [xy[1] for xy in cf.MOTOR_XY_M],
    [-xy[0] for xy in cf.MOTOR_XY_M],
    [s * cf.THRUST2TORQUE_M for s in cf.YAW_SIGN],
])


def motor_thrusts(fw, control, uncapped, pwm) -> np.ndarray:
    """Motor thrusts (N, M1..M4) of a ``control_t`` through the firmware's distribution."""
    fw.powerDistribution(control, uncapped)
    fw.powerDistributionCap(uncapped, pwm)
    u = np.array([pwm.motors.m1, pwm.motors.m2, pwm.motors.m3, pwm.motors.m4], float)
    f = cf.THRUST_MAX_N * u / cf.PWM_MAX
    return np.where(f < cf.THRUST_MIN_N, 0.0, f)


def wrench_of_thrusts(f: np.ndarray) -> tuple:
    """``(thrust N, moment (3,) N m)`` of motor thrusts ``f`` (N, M1..M4)."""
    out = MOTORS_TO_WRENCH @ f
    return float(out[0]), out[1:].copy()
