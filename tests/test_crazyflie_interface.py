"""psta's records <-> the firmware's structs, and the firmware's power distribution."""

import math

import numpy as np
import pytest

from crazyflie_support import firmware_bindings
from psta.core.types import Measurement, Reference
from psta.crazyflie import interface
from psta.crazyflie import params as cf
from psta.geometry.so3 import from_euler_zyx


def test_quaternion_of_a_yaw_is_half_the_angle_about_z():
    # GIVEN a 90 deg yaw  WHEN converted  THEN q = (0, 0, sin 45, cos 45) in (x, y, z, w)
    R = np.asarray(from_euler_zyx(np.array([0.0, 0.0, math.pi / 2])))
    assert np.allclose(interface.quaternion_xyzw(R), (0, 0, math.sqrt(0.5), math.sqrt(0.5)))


def test_legacy_euler_angles_invert_pitch_and_are_degrees():
    # GIVEN roll 10, pitch 20, yaw 30 deg (ZYX)  THEN state.attitude = (10, -20, 30)
    R = np.asarray(from_euler_zyx(np.radians([10.0, 20.0, 30.0])))
    assert np.allclose(interface.euler_deg_legacy(R), (10.0, -20.0, 30.0))


def test_flat_body_rates_of_a_yaw_turn_in_hover_is_the_yaw_rate():
    w = interface.flat_body_rates(np.zeros(3), np.zeros(3), 0.3, 0.5)
    assert np.allclose(w, (0.0, 0.0, 0.5))


def test_flat_body_rates_of_a_forward_jerk_pitch_the_nose_down():
    # GIVEN hover and a jerk of 1 m/s^3 along +x  THEN omega_y = j / g > 0 (nose down, FLU)
    w = interface.flat_body_rates(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0, 0.0)
    assert np.allclose(w, (0.0, 1.0 / interface.GRAVITY_M_S2, 0.0))


def test_state_and_setpoint_fields_get_the_firmware_units():
    fw = firmware_bindings()
    state, sensors, sp = fw.state_t(), fw.sensorData_t(), fw.setpoint_t()
    R = np.asarray(from_euler_zyx(np.radians([5.0, -8.0, 40.0])))
    meas = Measurement(p=np.array([1.0, 2.0, 3.0]), v=np.array([0.1, 0.2, 0.3]), R=R,
                       w=np.array([1.0, -0.5, 0.25]))
    interface.fill_state(fw, state, sensors, meas)
    assert (state.position.x, state.position.y, state.position.z) == (1.0, 2.0, 3.0)
    assert state.attitude.pitch == pytest.approx(8.0, abs=1e-4)  # inverted, degrees
    assert state.attitude.yaw == pytest.approx(40.0, abs=1e-4)
    assert sensors.gyro.x == pytest.approx(math.degrees(1.0), rel=1e-6)
    assert sensors.gyro.y == pytest.approx(math.degrees(-0.5), rel=1e-6)
    ref = Reference(p=np.array([0.5, 0.0, 1.0]), v=np.zeros(3), a=np.array([0.0, 1.0, 0.0]),
                    j=np.zeros(3), yaw=np.asarray(math.pi / 4), yaw_rate=np.asarray(0.1))
    interface.fill_setpoint(fw, sp, ref)
    assert sp.mode.x == sp.mode.z == sp.mode.yaw == fw.modeAbs
    assert sp.attitude.yaw == pytest.approx(45.0, abs=1e-4)
    assert sp.acceleration.y == 1.0


@pytest.mark.parametrize("cmd", [(0.30, 0.0, 0.0, 0.0), (0.30, 1e-3, 0.0, 0.0),
                                 (0.25, 0.0, -8e-4, 0.0), (0.35, 2e-4, 3e-4, 1e-4)])
def test_force_torque_command_comes_back_as_the_same_wrench(cmd):
    # the firmware's force-torque distribution, the motor model and the geometry are inverse
    fw = firmware_bindings()
    c = fw.control_t()
    c.controlMode = fw.controlModeForceTorque
    c.thrustSi, c.torqueX, c.torqueY, c.torqueZ = cmd
    f = interface.motor_thrusts(fw, c, fw.motors_thrust_uncapped_t(), fw.motors_thrust_pwm_t())
    thrust, moment = interface.wrench_of_thrusts(f)
    # within one command count (0.12 N / 65535 per motor)
    assert thrust == pytest.approx(cmd[0], abs=4 * cf.THRUST_MAX_N / cf.PWM_MAX)
    assert np.allclose(moment, cmd[1:], atol=2 * cf.ARM_XY_M * cf.THRUST_MAX_N / cf.PWM_MAX)


def test_legacy_roll_command_rolls_right_side_up_positive():
    # legacy roll +r: M1, M2 (right, y < 0) get -r/2, M3, M4 +r/2: a positive moment about x
    fw = firmware_bindings()
    c = fw.control_t()
    c.controlMode = fw.controlModeLegacy
    c.thrust, c.roll, c.pitch, c.yaw = 30000.0, 2000, 0, 0
    f = interface.motor_thrusts(fw, c, fw.motors_thrust_uncapped_t(), fw.motors_thrust_pwm_t())
    _, moment = interface.wrench_of_thrusts(f)
    per = cf.THRUST_MAX_N * 1000 / cf.PWM_MAX
    assert moment[0] == pytest.approx(4 * cf.ARM_XY_M * per, rel=1e-3)
    assert abs(moment[1]) < 1e-12 and abs(moment[2]) < 1e-12


def test_a_motor_below_thrust_min_stops():
    fw = firmware_bindings()
    c = fw.control_t()
    c.controlMode = fw.controlModeLegacy
    c.thrust, c.roll, c.pitch, c.yaw = 0.5 * cf.THRUST_MIN_N / cf.THRUST_MAX_N * cf.PWM_MAX, 0, 0, 0
    f = interface.motor_thrusts(fw, c, fw.motors_thrust_uncapped_t(), fw.motors_thrust_pwm_t())
    assert np.all(f == 0.0)


def test_crazyflie_preset_allocation_is_the_firmware_geometry():
    from psta.vehicles.presets import preset

    p = preset("crazyflie")
    assert np.allclose(np.asarray(p.allocation) / cf.KF, interface.MOTORS_TO_WRENCH)
    assert float(p.thrust_max) == pytest.approx(4 * cf.THRUST_MAX_N)
