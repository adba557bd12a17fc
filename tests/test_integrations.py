"""Drop-in integrations against the real packages: rotorpy's hummingbird, a MuJoCo model."""

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # outside `make test-fast`

rotorpy = pytest.importorskip("rotorpy", reason="rotorpy is in psta's 'all' extra")


def _fly_rotorpy(controller, quad_params, T=10.0):
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.multirotor import Multirotor

    x0 = {"x": np.array([1.0, 0, 0]), "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]),
          "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, 1000.0)}
    traj = ThreeDCircularTraj(center=np.zeros(3), radius=np.array([1.0, 1.0, 0.0]),
                              freq=np.array([0.2, 0.2, 0.0]))
    env = Environment(vehicle=Multirotor(quad_params, initial_state=x0),
                      controller=controller, trajectory=traj)
    out = env.run(t_final=T, plot=False, animate_bool=False, verbose=False)
    err = np.linalg.norm(out["state"]["x"] - out["flat"]["x"], axis=1)
    m = out["time"] >= 5.0
    return float(np.sqrt(np.mean(err[m] ** 2))), out


def test_rotorpy_hummingbird_with_its_aerodynamics_tracks_the_circle():
    """rotorpy's own hummingbird (its drag, rotor drag, motor lag), 1 m circle at 0.2 Hz,
    100 Hz: PSTA at its defaults (20 ms latency budget) measured 32 mm RMSE over [5, 10] s,
    rotorpy's SE3Control 56 mm on the same run; bound 60 mm and below SE3's."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.hummingbird_params import quad_params

    from psta.integrations.rotorpy import PstaControl

    ctrl = PstaControl(quad_params)
    rmse, out = _fly_rotorpy(ctrl, quad_params)
    se3, _ = _fly_rotorpy(SE3Control(quad_params), quad_params)
    assert rmse < 0.06 and rmse < se3, (rmse, se3)
    u = ctrl.update(0.0, {k: v[-1] for k, v in out["state"].items()},
                    {k: v[-1] for k, v in out["flat"].items()})
    assert set(u) >= {"cmd_motor_speeds", "cmd_motor_thrusts", "cmd_thrust", "cmd_moment",
                      "cmd_q", "cmd_w", "cmd_v", "cmd_acc"}
    assert u["cmd_motor_speeds"].shape == (4,)


def test_rotorpy_params_become_the_same_vehicle():
    """rotorpy's allocation (f_to_TM) equals psta's of the converted vehicle."""
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    from psta.integrations.rotorpy import vehicle_from_quad_params

    v = vehicle_from_quad_params(quad_params)
    np.testing.assert_allclose(v.allocation / quad_params["k_eta"],
                               Multirotor(quad_params).f_to_TM, rtol=1e-9, atol=1e-12)


QUAD_XML = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <body name="quad" pos="0.5 -0.3 1.0">
      <freejoint/>
      <geom type="box" size="0.08 0.08 0.02" mass="0.8"/>
      <geom type="sphere" size="0.03" pos="0 0 -0.05" mass="0.2"/>
      <site name="r1" pos="0.12 0.12 0.02"/><site name="r2" pos="-0.12 0.12 0.02"/>
      <site name="r3" pos="-0.12 -0.12 0.02"/><site name="r4" pos="0.12 -0.12 0.02"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" site="r1" gear="0 0 1 0 0 -0.02" ctrlrange="0 8"/>
    <motor name="m2" site="r2" gear="0 0 1 0 0 0.02" ctrlrange="0 8"/>
    <motor name="m3" site="r3" gear="0 0 1 0 0 -0.02" ctrlrange="0 8"/>
    <motor name="m4" site="r4" gear="0 0 1 0 0 0.02" ctrlrange="0 8"/>
  </actuator>
</mujoco>
"""


def test_mujoco_model_flies_to_its_set_points():
    """A 1 kg MJCF quadrotor (a box and a low ballast: the CoM is off the body origin); the
    controller built from the model alone holds a hover point, then a 1 m circle at 0.2 Hz.
    Measured: 1.1 mm at hover, 12.9 mm on the circle after 10 s; bounds 10 and 50 mm."""
    mujoco = pytest.importorskip("mujoco")
    from psta.integrations.mujoco import MujocoController

    model = mujoco.MjModel.from_xml_string(QUAD_XML)
    data = mujoco.MjData(model)
    mc = MujocoController(model, "quad", ["m1", "m2", "m3", "m4"], rate_hz=100.0)
    assert float(mc.craft.vehicle.params.mass) == pytest.approx(1.0)
    sub = int(round(0.01 / model.opt.timestep))
    errs = []
    for k in range(1500):  # 15 s: hover at (0, 0, 1.5) for 5 s, then the circle
        t = 0.01 * k
        if t < 5.0:
            ref = dict(ref_position=[0.0, 0.0, 1.5])
        else:
            w = 2 * np.pi * 0.2
            c, s = np.cos(w * (t - 5.0)), np.sin(w * (t - 5.0))
            ref = dict(ref_position=[c - 1.0, s, 1.5], ref_velocity=[-w * s, w * c, 0.0],
                       ref_acceleration=[-w * w * c, -w * w * s, 0.0])
        mc.step(data, **ref)
        for _ in range(sub):
            mujoco.mj_step(model, data)
        p = mc.craft.state(data)["position"]
        errs.append((t, np.linalg.norm(p - np.asarray(ref["ref_position"]))))
    e = np.array(errs)
    hover, circle = e[(e[:, 0] > 3.5) & (e[:, 0] < 5.0), 1].max(), e[e[:, 0] > 10.0, 1].max()
    print(f"hover max {hover * 1e3:.1f} mm, circle max {circle * 1e3:.1f} mm")
    assert hover < 0.01 and circle < 0.05


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mujoco_state_is_the_centre_of_mass_that_mujoco_computes(seed):
    """GIVEN the model above with its ballast moved (the CoM off the body origin along every
    axis) at a random pose and twist, the quaternion not normalised; WHEN the integration
    reads the state; THEN position, velocity and attitude are MuJoCo's own CoM position
    (``xipos``), CoM velocity (``mj_objectVelocity``, world frame) and ``xmat``, and the
    rates the body-frame ``qvel[3:6]``."""
    mujoco = pytest.importorskip("mujoco")
    from psta.integrations.mujoco import MujocoVehicle

    model = mujoco.MjModel.from_xml_string(QUAD_XML.replace('pos="0 0 -0.05"',
                                                             'pos="0.04 -0.03 -0.05"'))
    data = mujoco.MjData(model)
    craft = MujocoVehicle(model, "quad", ["m1", "m2", "m3", "m4"])
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    data.qpos[:] = np.r_[rng.normal(size=3), 1.7 * q / np.linalg.norm(q)]
    data.qvel[:] = rng.normal(size=6) * np.r_[1.0, 1.0, 1.0, 3.0, 3.0, 3.0]
    s = craft.state(data)
    data.qpos[3:7] /= np.linalg.norm(data.qpos[3:7])  # MuJoCo's kinematics want a unit one
    mujoco.mj_forward(model, data)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, craft.body, vel, 0)
    np.testing.assert_allclose(s["position"], data.xipos[craft.body], atol=1e-12)
    np.testing.assert_allclose(s["velocity"], vel[3:], atol=1e-12)
    np.testing.assert_allclose(s["attitude"], data.xmat[craft.body].reshape(3, 3), atol=1e-12)
    np.testing.assert_allclose(s["angular_velocity"], data.qvel[3:6], atol=0)
