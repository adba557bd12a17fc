"""MuJoCo hummingbird-with-arm plant: model facts, hover, arm reaction, determinism, rendering.

Oracles: the model's masses and inertias against reference-systems.md (B);
the rotor actuators against the allocation matrix; the vectorised motor lag
against the per-step recursion; the arm's reaction torque against the static
estimate ``m_arm g x_com`` (welded base and free flight); bit-identical reruns
and restored states; a rendered frame with non-uniform pixels.
"""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest

from psta._jax import jnp
from psta.core.types import Wrench
from psta.vehicles.arm_motion import ArmMotion, smooth_fade
from psta.vehicles.manipulator import (
    ARM_JOINTS,
    MODEL_PATH,
    ROTOR_NAMES,
    ManipulatorPlant,
    rotor_drag_wrench,
)
from psta.vehicles.presets import HUMMINGBIRD_ROTORS
from psta.vehicles.quadrotor import hover_rotor_speed
from psta.vehicles.rotors import motor_lag

E3 = np.array([0.0, 0.0, 1.0])
G = 9.81
BASE_BODIES = ("base", "rotor0", "rotor1", "rotor2", "rotor3", "imu")


def _vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def pd_hover(params, meas, p_d, kp=4.0, kd=3.0, kR=100.0, kw=20.0) -> Wrench:
    """A plain geometric PD hover controller (nominal mass and inertia only).

    ``a = g e3 + kp (p_d - p) - kd v`` (1/s^2, 1/s), thrust ``m a . R e3``,
    ``R_d`` from ``a`` with zero yaw, ``M = J (-kR e_R - kw w) + w x J w``
    (``kR`` 1/s^2, ``kw`` 1/s).
    """
    m, J = float(params.mass), np.asarray(params.J)
    a = float(params.g) * E3 + kp * (p_d - meas.p) - kd * meas.v
    thrust = m * a @ (meas.R @ E3)
    b3 = a / np.linalg.norm(a)
    b2 = np.cross(b3, [1.0, 0.0, 0.0])
    b2 /= np.linalg.norm(b2)
    Rd = np.column_stack([np.cross(b2, b3), b2, b3])
    e_R = 0.5 * _vee(Rd.T @ meas.R - meas.R.T @ Rd)
    moment = J @ (-kR * e_R - kw * meas.w) + np.cross(meas.w, J @ meas.w)
    return Wrench(thrust=np.asarray(thrust), moment=moment)


def _base_composite_inertia(model) -> np.ndarray:
    """Inertia of base + rotors + IMU about the base origin, body frame, kg m^2 (at qpos0)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    base = model.body("base").id
    o, Rb = data.xpos[base], data.xmat[base].reshape(3, 3)
    J = np.zeros((3, 3))
    for name in BASE_BODIES:
        i = model.body(name).id
        r = Rb.T @ (data.xipos[i] - o)
        Ri = Rb.T @ data.ximat[i].reshape(3, 3)
        J += Ri @ np.diag(model.body_inertia[i]) @ Ri.T + model.body_mass[i] * (
            r @ r * np.eye(3) - np.outer(r, r))
    return J


@pytest.fixture(scope="module")
def plant():
    return ManipulatorPlant(dt=0.01)


# --- model facts -----------------------------------------------------------------------------

def test_model_mass_and_inertia_match_spec(plant):
    m = plant.model
    mass = {m.body(i).name: float(m.body_mass[i]) for i in range(m.nbody)}
    assert mass["base"] == pytest.approx(0.68, abs=1e-12)
    np.testing.assert_allclose(m.body_inertia[m.body("base").id], [0.007, 0.007, 0.012],
                               atol=1e-12)
    np.testing.assert_allclose(m.body_ipos[m.body("base").id], 0.0, atol=1e-12)  # CoM = origin
    for name, xy in zip(ROTOR_NAMES, [(0.17, 0), (0, 0.17), (-0.17, 0), (0, -0.17)],
                        strict=True):
        assert mass[name] == pytest.approx(0.009, abs=1e-12)
        np.testing.assert_allclose(m.site_pos[m.site(name).id] + m.body_pos[m.body(name).id],
                                   [*xy, 0.01], atol=1e-12)
    assert mass["imu"] == pytest.approx(0.015, abs=1e-12)
    arm = float(m.body_subtreemass[m.body("arm1").id])
    assert arm == pytest.approx(0.2, abs=1e-9)
    total = float(np.sum(m.body_mass))
    assert total == pytest.approx(0.68 + 4 * 0.009 + 0.015 + arm, abs=1e-9)  # 0.931 kg
    assert float(plant.params.mass) == pytest.approx(total, abs=1e-12)
    np.testing.assert_allclose(np.asarray(plant.params.J), np.diag([0.007, 0.007, 0.012]))
    # base + rotors + IMU about the base origin: 0.007 + rotor parallel-axis terms
    J = _base_composite_inertia(m)
    np.testing.assert_allclose(np.diag(J), [0.007549, 0.007549, 0.013081], atol=2e-6)
    np.testing.assert_allclose(J - np.diag(np.diag(J)), 0.0, atol=1e-12)


def test_arm_geometry_limits_and_servos(plant):
    m = plant.model
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    reach = np.linalg.norm(data.site_xpos[m.site("end_effector").id]
                           - data.site_xpos[m.site("arm_mount").id])
    assert reach == pytest.approx(0.2, abs=1e-9)
    assert len(ARM_JOINTS) == 6
    for j in ARM_JOINTS:
        jid = m.joint(j).id
        assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE and m.jnt_limited[jid]
    np.testing.assert_allclose(m.jnt_axis[m.joint("j2").id], [0.0, 1.0, 0.0])  # shoulder pitch
    for i in range(1, 7):
        a = m.actuator(f"servo{i}")
        assert a.trnid[0] == m.joint(f"j{i}").id and a.gainprm[0] > 0 and a.biasprm[2] < 0
    assert m.opt.timestep == pytest.approx(0.001)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


def test_rotor_actuators_reproduce_allocation(plant):
    """MuJoCo's generalised rotor forces equal ``A Omega^2`` (thrust, moment about the origin)."""
    m = plant.model
    data = mujoco.MjData(m)
    speed = np.array([430.0, 510.0, 470.0, 560.0])
    data.qpos[:] = plant.initial_state(p=(0.0, 0.0, 1.5), rpy=(0.2, -0.1, 0.4)).qpos
    data.ctrl[[m.actuator(r).id for r in ROTOR_NAMES]] = HUMMINGBIRD_ROTORS.kf * speed**2
    mujoco.mj_forward(m, data)
    R = data.xmat[m.body("base").id].reshape(3, 3)
    out = np.asarray(plant.params.allocation) @ speed**2
    # free joint: qfrc[0:3] world force, qfrc[3:6] body torque about the body origin
    np.testing.assert_allclose(data.qfrc_actuator[0:3], out[0] * R @ E3, atol=1e-12)
    np.testing.assert_allclose(data.qfrc_actuator[3:6], out[1:], atol=1e-12)
    np.testing.assert_allclose(data.qfrc_actuator[6:], 0.0, atol=1e-12)


def test_hover_rotor_speed_is_the_equilibrium(plant):
    w = hover_rotor_speed(plant.params)
    np.testing.assert_allclose(w, np.sqrt(plant.total_mass * G / 4 / HUMMINGBIRD_ROTORS.kf))
    assert 500.0 < w[0] < 838.0


def test_motor_lag_matches_per_step_recursion():
    """One control period equals the per-MuJoCo-step RotorS recursion (speeds up and down)."""
    pl = ManipulatorPlant(dt=0.01)
    s0 = pl.initial_state(p=(0.0, 0.0, 1.5), rotor_speed=(300.0, 700.0, 500.0, 838.0))
    cmd = Wrench(thrust=np.asarray(9.0), moment=np.array([0.05, -0.08, 0.02]))
    s1, applied = pl.step(s0, cmd, 0.0)
    A_inv = np.linalg.inv(np.asarray(pl.params.allocation))
    target = np.sqrt(np.clip(A_inv @ np.r_[9.0, 0.05, -0.08, 0.02], 0.0, 838.0**2))
    x, sq = np.asarray(s0.rotor_speed, dtype=float), []
    for _ in range(pl.n_substeps):
        x = np.asarray(motor_lag(x, target, pl.timestep, 0.0125, 0.025))
        sq.append(x * x)
    np.testing.assert_allclose(s1.rotor_speed, x, rtol=1e-12)
    np.testing.assert_allclose(np.r_[applied.thrust, applied.moment],
                               np.asarray(pl.params.allocation) @ np.mean(sq, axis=0), rtol=1e-11)


def test_measure_frames_match_finite_differences():
    """``v`` is the world velocity of the reported point and ``w`` the body rate."""
    pl = ManipulatorPlant(dt=0.001)
    s0 = pl.initial_state(p=(0.0, 0.0, 1.5), v=(0.3, -0.2, 0.1), rpy=(0.3, 0.2, 0.5),
                          w=(0.5, -0.4, 0.3))
    cmd = Wrench(thrust=np.asarray(pl.total_mass * G), moment=np.zeros(3))
    s1, _ = pl.step(s0, cmd, 0.0)
    s2, _ = pl.step(s1, cmd, 0.001)
    m0, m1, m2 = pl.measure(s0), pl.measure(s1), pl.measure(s2)
    np.testing.assert_allclose((m2.p - m0.p) / 0.002, m1.v, atol=1e-5)
    W = m1.R.T @ (m2.R - m0.R) / 0.002
    np.testing.assert_allclose(_vee(W), m1.w, atol=1e-5)
    np.testing.assert_allclose(m1.R.T @ m1.R, np.eye(3), atol=1e-12)


def test_rotor_drag_matches_rotors_world_frame_formula(plant):
    """Oracle: RotorS's per-rotor formula in the world frame (rotor link velocity, axis R e3)."""
    rng = np.random.default_rng(3)
    s = plant.initial_state(p=(0.0, 0.0, 1.5), rpy=(0.3, -0.2, 1.1))
    R = plant.measure(s).R
    v, w, speed = rng.normal(size=3), rng.normal(size=3), rng.uniform(300.0, 800.0, 4)
    r = plant.rotor_positions
    force, torque = np.zeros(3), np.zeros(3)
    for i in range(4):
        v_i = v + R @ np.cross(w, r[i])
        z = R @ E3
        v_perp = v_i - (v_i @ z) * z
        f_i = -speed[i] * 8.06428e-05 * v_perp
        force += f_i
        torque += np.cross(R @ r[i], f_i) - speed[i] * 1e-6 * v_perp
    f, m = rotor_drag_wrench(R, v, w, speed, r)
    np.testing.assert_allclose(f, force, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m, torque, rtol=1e-12, atol=1e-15)


def test_external_wrench_frames():
    """``f_ext`` (world) and ``M_ext`` (body) reach the base with their frames.

    One 10 us step, so the velocity change is the instantaneous acceleration.
    """
    f_ext, m_ext = np.array([0.5, -0.2, 0.3]), np.array([0.001, -0.002, 0.0005])
    h = 1e-5
    pl = ManipulatorPlant(dt=h, timestep_s=h, external=lambda t: (f_ext, m_ext))
    ref = ManipulatorPlant(dt=h, timestep_s=h)
    s0 = pl.initial_state(p=(0.0, 0.0, 1.5), rpy=(0.4, -0.3, 0.8))
    cmd = Wrench(thrust=np.asarray(pl.total_mass * G), moment=np.zeros(3))
    s1, _ = pl.step(s0, cmd, 0.0)
    r1, _ = ref.step(s0, cmd, 0.0)
    # oracle: MuJoCo's own map of a world force and world torque at the base CoM (its
    # origin) to generalised forces, then qacc = M^-1 qfrc
    m = pl.model
    data = mujoco.MjData(m)
    data.qpos[:], data.qvel[:] = s0.qpos, s0.qvel
    mujoco.mj_forward(m, data)
    base = m.body("base").id
    R = data.xmat[base].reshape(3, 3)
    qfrc = np.zeros(m.nv)
    mujoco.mj_applyFT(m, data, f_ext, R @ m_ext, data.xipos[base].copy(), base, qfrc)
    Mfull = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, data, Mfull)
    expected = np.linalg.solve(Mfull, qfrc)
    dqvel = (s1.qvel - r1.qvel) / h
    np.testing.assert_allclose(dqvel, expected, rtol=1e-2, atol=1e-4)  # servo damping acts too


# --- closed loop -----------------------------------------------------------------------------

def test_hover_holds_within_1mm_with_arm_locked(plant):
    """100 Hz PD hover, 3 s, started with a small rate perturbation, rotor drag on."""
    pl = ManipulatorPlant(dt=0.01, rotor_drag=True)
    p_d = np.array([0.5, -0.3, 1.5])
    s = pl.initial_state(p=p_d, w=(0.01, -0.01, 0.005))
    err = []
    for k in range(300):
        s, _ = pl.step(s, pd_hover(pl.params, pl.measure(s), p_d), k * pl.dt)
        err.append(np.linalg.norm(pl.measure(s).p - p_d))
    assert max(err) < 1e-3
    assert err[-1] < 1e-4
    np.testing.assert_allclose(pl.arm_angles(s), 0.0, atol=1e-6)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_arm_reaction_torque_welded_base_matches_static_estimate():
    """Base welded, joint 2 swinging 0.5 rad at 0.5 Hz: torque the arm puts on the base.

    Quasi-static estimate ``m_arm (r_com x g)``; the servo also accelerates the
    arm, which lowers the reaction by about ``I omega^2 / (m g r)`` (~15 %).
    """
    pl = ManipulatorPlant(dt=0.01, arm=ArmMotion(2, 0.5, 0.5, 0.0, 0.5))
    spec = mujoco.MjSpec.from_file(str(MODEL_PATH))
    spec.delete(spec.joint("base_free"))
    m = spec.compile()
    data = mujoco.MjData(m)
    servo = [m.actuator(f"servo{i}").id for i in range(1, 7)]
    adr = m.sensor("mount_torque").adr[0]
    arm, base = m.body("arm1").id, m.body("base").id
    m_arm = float(m.body_subtreemass[arm])
    tau, static = [], []
    for k in range(4000):
        data.ctrl[servo] = pl.arm_setpoint(data.time)
        mujoco.mj_forward(m, data)
        if k >= 2000:  # the site frame is the base frame (j1 at home)
            tau.append(-data.sensordata[adr:adr + 3].copy())  # sensor: base on arm
            static.append(m_arm * np.cross(data.subtree_com[arm] - data.xpos[base],
                                           [0.0, 0.0, -G]))
        mujoco.mj_step(m, data)
    tau, static = np.array(tau), np.array(static)
    ratio = np.sqrt(np.mean(tau[:, 1] ** 2) / np.mean(static[:, 1] ** 2))
    assert 0.05 < np.abs(static[:, 1]).max() < 0.12  # ~0.2 kg x 9.81 x 0.045 m
    assert 0.7 < ratio < 1.02
    assert np.corrcoef(tau[:, 1], static[:, 1])[0, 1] > 0.98
    assert np.abs(tau[:, [0, 2]]).max() < 1e-3 * np.abs(tau[:, 1]).max()


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_arm_reaction_torque_in_flight_matches_static_estimate():
    """Free flight at 1 kHz: ``tau = J_b alpha + w x J_b w - M_rotors`` vs ``m_arm r_com x g``."""
    h = 0.001
    pl = ManipulatorPlant(dt=h, arm=ArmMotion(2, 0.5, 0.5, 0.5, 0.5))
    m = pl.model
    data = mujoco.MjData(m)
    arm = m.body("arm1").id
    m_arm = float(m.body_subtreemass[arm])
    Jb = _base_composite_inertia(m)
    p_d = np.array([0.0, 0.0, 1.5])
    s = pl.initial_state(p=p_d)
    w, M, static = [], [], []
    for k in range(3000):
        meas = pl.measure(s)
        data.qpos[:] = s.qpos
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        w.append(meas.w)
        static.append(m_arm * np.cross(meas.R.T @ (data.subtree_com[arm] - meas.p),
                                       meas.R.T @ [0.0, 0.0, -G]))
        s, applied = pl.step(s, pd_hover(pl.params, meas, p_d, kR=400.0, kw=40.0), k * h)
        M.append(applied.moment)
    w, M, static = np.array(w), np.array(M), np.array(static)
    alpha = (w[1:] - w[:-1]) / h
    tau = alpha @ Jb.T + np.cross(w[:-1], w[:-1] @ Jb.T) - M[:-1]
    sel = slice(1500, None)  # the second half: joint 2 moving at full amplitude
    ty, sy = tau[sel, 1], static[:-1][sel, 1]
    ratio = np.sqrt(np.mean(ty**2) / np.mean(sy**2))
    assert 0.05 < np.abs(sy).max() < 0.12
    assert 0.7 < ratio < 1.2
    assert np.corrcoef(ty, sy)[0, 1] > 0.95


# --- determinism, state restore, failure ------------------------------------------------------

def _run(pl, s, n, k0=0):
    p_d = np.array([0.0, 0.0, 1.5])
    states = []
    for k in range(k0, k0 + n):
        s, _ = pl.step(s, pd_hover(pl.params, pl.measure(s), p_d), k * pl.dt)
        states.append(s)
    return states


def _wind(t):
    return jnp.array([0.3 * jnp.sin(3.0 * t), 0.1, 0.0]), jnp.array([0.0, 0.002, 0.001])


def test_two_runs_are_identical_and_states_restore():
    kw = dict(dt=0.01, arm=ArmMotion(2, 0.5, 0.5, 0.1, 0.2),
              rotor_drag=True, external=_wind)
    pa, pb = ManipulatorPlant(**kw), ManipulatorPlant(**kw)
    s0 = pa.initial_state(p=(0.0, 0.0, 1.5), v=(0.2, 0.0, 0.0))
    ra, rb = _run(pa, s0, 80), _run(pb, s0, 80)
    again = _run(pa, s0, 80)  # same plant object, after other runs
    for x, y, z in zip(ra, rb, again, strict=True):
        for f in x._fields:
            assert np.array_equal(getattr(x, f), getattr(y, f))
            assert np.array_equal(getattr(x, f), getattr(z, f))
    resumed = _run(pb, ra[39], 40, k0=40)  # t_k = k dt, as the runner
    for f in ra[-1]._fields:
        assert np.array_equal(getattr(ra[-1], f), getattr(resumed[-1], f))
    assert np.abs(pa.arm_angles(ra[-1])[1]) > 0.05  # the arm did move


def test_non_finite_command_gives_nan_state_not_a_reset(plant):
    s = plant.initial_state(p=(0.0, 0.0, 1.5))
    s1, applied = plant.step(s, Wrench(thrust=np.asarray(np.nan), moment=np.zeros(3)), 0.0)
    assert np.all(np.isnan(s1.qpos)) and np.isnan(applied.thrust)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_arm_schedule_fades_in_smoothly(plant):
    pl = ManipulatorPlant(dt=0.01, arm=ArmMotion(2, 0.5, 0.5, 1.0, 2.0))
    t = np.linspace(0.0, 6.0, 6001)
    q = pl.arm_setpoint(t)
    np.testing.assert_array_equal(q[:, [0, 2, 3, 4, 5]], 0.0)
    np.testing.assert_array_equal(q[t < 1.0, 1], 0.0)
    assert np.abs(q[:, 1]).max() == pytest.approx(0.5, abs=1e-3)
    assert np.abs(np.diff(q[:, 1])).max() < 2 * np.pi * 0.5 * 0.5 * 1e-3 * 1.01
    assert smooth_fade(0.5) == pytest.approx(0.5) and smooth_fade(-1.0) == 0.0
    np.testing.assert_array_equal(plant.arm_setpoint(t), 0.0)  # the default: hold home
    home = np.array([0.1, -0.2, 0.3, 0.0, 0.2, -0.1])
    locked = ArmMotion(2, 0.5, 0.5, 0.0, 0.5, lock_arm=True)
    np.testing.assert_array_equal(locked.setpoints(home, t), np.broadcast_to(home, (len(t), 6)))
    with pytest.raises(ValueError, match=r"'joint': 7; allowed: an integer 1\.\.6"):
        ArmMotion(7, 0.5, 0.5, 0.0, 0.5)


# --- rendering -------------------------------------------------------------------------------

def _renderer_or_skip(model):
    try:
        return mujoco.Renderer(model, height=48, width=64)
    except Exception as exc:  # no usable GL back end on this machine
        pytest.skip(f"no MuJoCo OpenGL back end works here (MUJOCO_GL): {exc}")


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_rendered_frame_is_not_blank(plant, tmp_path):
    from psta.vehicles import render

    _renderer_or_skip(plant.model).close()
    s = plant.initial_state(p=(0.2, 0.1, 1.5), rpy=(0.1, -0.1, 0.3))
    meas = plant.measure(s)
    qpos = render.replay_qpos(plant, [meas.p], [meas.R], [[0.0, 0.5, -0.3, 0.0, 0.2, 0.0]])
    frame = render.render_frames(plant.model, qpos, width=64, height=48)[0]
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20

    t = np.arange(5) * 0.1
    p = np.tile(meas.p, (5, 1)) + np.outer(t, [0.5, 0.0, 0.0])
    R = np.tile(meas.R, (5, 1, 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # os.fork() under JAX (ffmpeg)
        out = render.render_run(plant, t, p, R, video_path=tmp_path / "run.mp4",
                                still_path=tmp_path / "run.png", fps=10.0, width=64,
                                height=48)
    assert out["frames"] == 5
    assert (tmp_path / "run.mp4").stat().st_size > 100
    import imageio.v3 as iio

    still = iio.imread(tmp_path / "run.png")
    assert still.shape == (48, 64, 3) and still.std() > 5.0


def _short_ellipse(rate, extra=()):
    from psta.scenarios.loader import load_scenario

    return load_scenario("manipulator-ellipse", [
        f"control_rate_hz={rate}", "duration_s=1.5", "metrics_window_s=[0.5, 1.5]",
        "metrics_periods_s.arm_still=[0.5, 1]", "metrics_periods_s.arm_moving=[1, 1.5]",
        "manipulator.start_s=0.5", "manipulator.fade_s=0.2", *extra])


def _assert_logs_equal(a, b, atol):
    assert len(a.t) == len(b.t)
    for f in a._fields:
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=atol, err_msg=f)


@pytest.mark.parametrize("rate", [100.0, 1000.0])
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_compiled_loops_equal_the_generic_loop(rate):
    """GIVEN manipulator-ellipse with the arm moving and a gust
    WHEN it is flown by the native loop (one compiled scan, MuJoCo as a custom call), by
    the split loop (one compiled call per period, then MuJoCo from Python) and by the
    generic loop (plant.step and controller.step one by one)
    THEN the three logs agree to round-off."""
    from psta.experiments.assembly import build_run, fly
    from psta.sim.runner import ProtocolOnly

    sc = _short_ellipse(rate, ['disturbance=[{kind = "step", time_s = 0.3, '
                               'value = [0.5, -0.3, 0.8]}]'])
    run = build_run(sc, "psta")
    assert run.plant.compiled_handle()[0] is not None, run.plant.compiled_handle()[1]
    native = fly(sc, run.guarded, run.plant, run.initial)
    run.plant.native_loop = False
    split = fly(sc, run.guarded, run.plant, run.initial)
    slow = fly(sc, run.guarded, ProtocolOnly(run.plant), run.initial)
    assert len(native.t) == sc.n_steps
    _assert_logs_equal(native, split, 1e-9)
    _assert_logs_equal(split, slow, 1e-9)
    assert np.abs(native.p - native.ref_p).max() > 1e-3  # the run did something


@pytest.mark.slow  # two MuJoCo flights; the edit loop keeps the one below
def test_native_loop_with_latency_and_noise_equals_the_python_loop():
    """GIVEN the MuJoCo hummingbird with 20 ms of measurement latency and position noise
    (a FaultyPlant around the manipulator)
    WHEN it is flown by the native loop and by the Python loop (native_loop off)
    THEN the logs (true state, commands) agree to round-off."""
    from psta.experiments.assembly import build_run, fly
    from psta.scenarios.loader import load_scenario

    sc = load_scenario("limits-mujoco", ["faults.latency_steps=2",
                                         "faults.position_noise_m=0.002", "duration_s=2",
                                         "metrics_window_s=[1, 2]"])
    run = build_run(sc, "psta")
    assert run.plant.compiled_handle()[0] is not None
    native = fly(sc, run.guarded, run.plant, run.initial)
    run.plant.inner.native_loop = False
    slow = fly(sc, run.guarded, run.plant, run.initial)
    _assert_logs_equal(native, slow, 1e-9)
    assert len(native.t) == sc.n_steps


def test_native_loop_stops_where_the_split_loop_stops():
    """GIVEN a force step far beyond the thrust (the vehicle is blown away)
    WHEN the native and the split loop fly it with a 0.3 m abort bound
    THEN both logs end at the same sample, flagged the same way."""
    from psta.experiments.assembly import build_run, fly
    from psta.sim.runner import run_status

    sc = _short_ellipse(100.0, ["abort_position_error_m=0.3",
                                'disturbance=[{kind = "step", time_s = 0.2, '
                                'value = [40.0, 0.0, 0.0]}]'])
    run = build_run(sc, "psta")
    native = fly(sc, run.guarded, run.plant, run.initial)
    run.plant.native_loop = False
    split = fly(sc, run.guarded, run.plant, run.initial)
    assert len(native.t) < sc.n_steps
    _assert_logs_equal(native, split, 1e-9)
    assert run_status(native) == run_status(split)
    assert run_status(native)["status"] == "diverged"


def test_custom_call_period_equals_advance():
    """GIVEN a tilted, moving state, an actuation with a body moment and a world force
    WHEN one period is stepped by the custom call inside a jitted function and by advance
    THEN the states agree to round-off, and the log row lands in its row of the host array;
    AND a non-finite thrust gives an all-NaN state, as advance does."""
    from psta._jax import jax
    from psta.vehicles import mujoco_ffi

    ext = lambda t: (jnp.array([0.4, -0.2, 0.3]), jnp.array([0.002, -0.001, 0.003]))  # noqa: E731
    pl = ManipulatorPlant(dt=0.005, arm=ArmMotion(2, 0.5, 0.5, 0.0, 0.01), external=ext)
    s0 = pl.initial_state(p=(0.1, 0.0, 1.5), v=(0.3, -0.1, 0.2), rpy=(0.2, -0.1, 0.5),
                          w=(0.5, -0.3, 0.2))
    cmd = Wrench(thrust=np.asarray(pl.total_mass * G * 1.1), moment=np.array([0.01, 0, 0]))
    act = jax.tree_util.tree_map(np.asarray, pl.actuation(s0.rotor_speed, cmd, 0.02))
    ref = pl.advance(s0, act, 0.02)
    log = np.zeros((3, 2))
    handle = pl.compiled_handle(log)[0]
    step = jax.jit(lambda xs, act, row: pl.compiled_advance(
        xs, act.speeds[-1], pl.mujoco_controls(act), 0.02, handle, row, 1))
    out = step(jax.tree_util.tree_map(jnp.asarray, s0), act, jnp.array([7.0, 8.0]))
    np.testing.assert_allclose(np.asarray(out.qpos), ref.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(out.qvel), ref.qvel, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(log, [[0, 0], [7, 8], [0, 0]])
    bad = act._replace(speeds=np.full_like(act.speeds, np.nan))
    out = step(jax.tree_util.tree_map(jnp.asarray, s0), bad, jnp.zeros(2))
    assert np.all(np.isnan(np.asarray(out.qpos))) and np.all(np.isnan(np.asarray(out.qvel)))
    assert mujoco_ffi.available() == (True, "")


def test_native_loop_needs_no_rotor_drag():
    """GIVEN a plant with rotor drag (computed on the host at each MuJoCo step)
    WHEN asked for its compiled handle THEN it declines and says why (the runner falls
    back to the split loop)."""
    handle, why = ManipulatorPlant(dt=0.01, rotor_drag=True).compiled_handle()
    assert handle is None and "rotor drag" in why




def test_without_a_compiler_the_native_loop_says_why_and_steps_back(tmp_path, monkeypatch):
    """GIVEN no C++ compiler (CXX names a missing program) and an empty native cache
    WHEN the custom call is built THEN it is unavailable with the reason, a RuntimeWarning
    says so once, and the plant declines its compiled handle (the runner's Python loop)."""
    from psta.vehicles import mujoco_ffi

    monkeypatch.setenv("CXX", "no-such-compiler-psta")
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(tmp_path))
    mujoco_ffi._register.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="compiled MuJoCo loop is unavailable"):
            ok, why = mujoco_ffi.available()
        assert not ok and "no-such-compiler-psta" in why
        handle, reason = ManipulatorPlant(dt=0.01).compiled_handle()
        assert handle is None and "no-such-compiler-psta" in reason
    finally:
        mujoco_ffi._register.cache_clear()
    monkeypatch.undo()
    assert mujoco_ffi.available() == (True, "")
