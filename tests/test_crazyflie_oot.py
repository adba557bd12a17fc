"""psta's out-of-tree Crazyflie app (firmware/crazyflie): generated parameters, its mapping of
the firmware's structs, and its build into cf2.bin with the firmware's own flags."""

import ctypes
import math

import numpy as np
import pytest

from crazyflie_support import firmware_bindings
from psta.crazyflie import oot
from psta.crazyflie.firmware import FirmwareUnavailableError, require_tools
from psta.firmware.core import Measurement, Reference


def test_generated_parameters_are_current():
    for path, text in oot.generated_files().items():
        assert path.read_text() == text, f"{path.name} is stale: run python -m psta.crazyflie.oot"


@pytest.fixture(scope="module")
def host():
    fw = firmware_bindings()
    lib = ctypes.CDLL(str(oot.host_library()))
    ptr = ctypes.c_void_p
    lib.psta_cf_reference.argtypes = [ptr, ptr, ctypes.c_float, ptr, ptr]
    lib.psta_cf_reference.restype = ctypes.c_int32
    lib.psta_cf_measurement.argtypes = [ptr, ptr, ptr]
    lib.psta_cf_control.argtypes = [ptr, ctypes.c_float, ptr]
    return fw, lib


class Memory(ctypes.Structure):  # psta_cf_memory_t
    _fields_ = [("p", ctypes.c_float * 3), ("p_on", ctypes.c_int32 * 3),
                ("yaw", ctypes.c_float), ("yaw_on", ctypes.c_int32)]


def _reference(host, setpoint, state, dt=0.002, mem=None):
    _, lib = host
    mem = mem or Memory()
    r = Reference()
    active = lib.psta_cf_reference(int(setpoint.this), int(state.this), dt,
                                   ctypes.addressof(mem), ctypes.addressof(r))
    return active, r, mem


def _hovering_state(fw, yaw=0.0, p=(0.0, 0.0, 1.0)):
    s = fw.state_t()
    s.position.x, s.position.y, s.position.z = p
    q = s.attitudeQuaternion
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)
    return s


def test_position_setpoint_is_taken_as_the_high_level_commander_sends_it(host):
    fw, _ = host
    sp = fw.setpoint_t()
    sp.mode.x = sp.mode.y = sp.mode.z = sp.mode.yaw = fw.modeAbs
    sp.position.x, sp.position.y, sp.position.z = 0.5, -0.25, 1.5
    sp.velocity.x, sp.acceleration.y, sp.jerk.z = 0.1, 0.2, 0.3
    sp.attitude.yaw, sp.attitudeRate.yaw = 90.0, 30.0  # deg, deg/s
    active, r, _ = _reference(host, sp, _hovering_state(fw))
    assert active == 1
    assert np.allclose(r.p, (0.5, -0.25, 1.5)) and np.allclose(r.v, (0.1, 0, 0))
    assert np.allclose(r.a, (0, 0.2, 0)) and np.allclose(r.j, (0, 0, 0.3))
    assert r.yaw == pytest.approx(math.pi / 2, rel=1e-6)
    assert r.yaw_rate == pytest.approx(math.radians(30.0), rel=1e-6)


def test_full_state_setpoint_takes_the_yaw_of_its_quaternion(host):
    fw, _ = host
    sp = fw.setpoint_t()
    sp.mode.x = sp.mode.y = sp.mode.z = sp.mode.quat = fw.modeAbs
    q = sp.attitudeQuaternion
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(-0.3), math.cos(-0.3)  # yaw -0.6 rad
    _, r, _ = _reference(host, sp, _hovering_state(fw))
    assert r.yaw == pytest.approx(-0.6, abs=1e-6)


def test_body_velocity_setpoint_is_rotated_and_integrated_from_the_position(host):
    # GIVEN yaw 90 deg and 1 m/s forward in the body frame  THEN +y in the world
    fw, _ = host
    sp = fw.setpoint_t()
    sp.mode.x = sp.mode.y = fw.modeVelocity
    sp.mode.z = fw.modeAbs
    sp.position.z = 1.0
    sp.velocity.x, sp.velocity_body = 1.0, True
    state = _hovering_state(fw, yaw=math.pi / 2, p=(2.0, 3.0, 1.0))
    _, r, mem = _reference(host, sp, state, dt=0.01)
    assert np.allclose(r.v, (0.0, 1.0, 0.0), atol=1e-6)
    assert np.allclose(r.p, (2.0, 3.01, 1.0), atol=1e-6)  # one step of 10 ms
    for _ in range(100):  # the carrot stays within 0.2 m of the vehicle
        _, r, mem = _reference(host, sp, state, dt=0.01, mem=mem)
    assert r.p[1] == pytest.approx(3.2, abs=1e-5)


def test_idle_setpoint_commands_nothing(host):
    fw, _ = host
    active, _, _ = _reference(host, fw.setpoint_t(), _hovering_state(fw))
    assert active == 0


def test_measurement_takes_the_quaternion_and_gyro_in_radians(host):
    fw, lib = host
    state, sensors = _hovering_state(fw, yaw=0.4), fw.sensorData_t()
    sensors.gyro.x, sensors.gyro.y, sensors.gyro.z = 180.0, -90.0, 45.0
    m = Measurement()
    lib.psta_cf_measurement(int(state.this), int(sensors.this), ctypes.addressof(m))
    R = np.array(m.R).reshape(3, 3)
    assert np.allclose(R[:2, 0], (math.cos(0.4), math.sin(0.4)), atol=1e-6)
    assert np.allclose(m.w, (math.pi, -math.pi / 2, math.pi / 4), rtol=1e-6)


def test_output_is_force_torque_mode_with_the_thrust_capped(host):
    fw, lib = host
    from psta.firmware.core import Output

    out = Output()
    out.thrust, out.moment[0], out.moment[2] = 0.9, 1e-3, -2e-4
    control = fw.control_t()
    lib.psta_cf_control(ctypes.addressof(out), 0.48, int(control.this))
    assert control.controlMode == fw.controlModeForceTorque
    assert control.thrustSi == pytest.approx(0.48)
    assert control.torqueX == pytest.approx(1e-3) and control.torqueZ == pytest.approx(-2e-4)


@pytest.mark.slow
def test_app_builds_into_cf2_bin_with_the_firmware_flags(tmp_path):
    # ~70 s on an idle 2-core machine (the whole firmware is compiled, -Os -Werror)
    try:
        require_tools("make", "arm-none-eabi-gcc")
        build = oot.build_cf2(work=tmp_path)
    except FirmwareUnavailableError as exc:
        pytest.skip(str(exc))
    image = build / "cf2.bin"
    assert image.stat().st_size > 100_000
    size = oot.size_report(build)
    # the stock example's numbers beside these: benchmarks/crazyflie.py --sizes builds both
    print(f"psta out-of-tree app: flash {size['flash']} B, RAM {size['ram']} B, "
          f"CCM {size['ccm']} B")
    assert size["flash"] < 1008 * 1024 and size["ram"] < 128 * 1024
