"""MuJoCo plant: the RotorS hummingbird with a 6-DOF arm (paper Section V).

The model is ``models/hummingbird_arm.xml`` (its header documents masses,
inertias, geometry, servos and numerics).  :class:`ManipulatorPlant` has the
:class:`~psta.vehicles.plant.Plant` interface of the rigid-body plant, so every
controller runs on both unchanged: the collective thrust and body moment go
in (:class:`~psta.core.types.Wrench`), the base's pose and velocities come
out (:class:`~psta.core.types.Measurement`).  The arm's motion reaches the
base only through MuJoCo's multibody dynamics (reaction forces and moments,
moving centre of mass); controllers know the total mass and the base's
nominal inertia (:attr:`ManipulatorPlant.params`), not the arm.

One control period ``dt`` with the command held (the rigid plant's Eq. (2)
pipeline, RotorS's motor model):

1. inverse allocation with the speed limit,
   ``Omega_cmd = sqrt(clip(A^{-1} [f_u, M_u], 0, Omega_max^2))``
   (:func:`psta.vehicles.rotors.rotor_speed_command`, "+" layout
   :func:`~psta.vehicles.rotors.plus_layout`, RotorS order and spin
   directions, ``Omega_max = 838 rad/s``);
2. every MuJoCo step ``h``: the asymmetric first-order motor lag
   ``Omega += (1 - exp(-h/tau)) (Omega_cmd - Omega)``, ``tau = 0.0125 s`` up,
   ``0.025 s`` down (:func:`~psta.vehicles.rotors.motor_lag`), then rotor
   thrusts ``kf Omega_i^2`` (N) to the rotor actuators (thrust along the
   rotor's z axis and the yaw reaction ``-d_i km kf Omega_i^2``), the arm
   servo set points (the schedule the plant is given,
   :mod:`psta.vehicles.arm_motion`), the optional rotor drag and external
   wrench, then ``mj_step``; ``n = round(dt / h)`` steps.

   Because ``Omega_cmd`` is held over the period, the lag never changes
   direction inside it, so the speed after ``i`` steps is exactly
   ``motor_lag(Omega_0, Omega_cmd, i h)``; the plant evaluates all ``n``
   steps' speeds in one vectorised call (same values as iterating, to
   round-off).

Reported point.  ``p`` and ``v`` are the position and world-frame velocity
of the *base body origin*, which is the centre of mass of the 0.68 kg base
link (RotorS's ``base_link``, the point its odometry reports).  The rotors
sit 0.01 m above it and the arm hangs below, so the centre of mass of the
whole vehicle is about 0.031 m below this point at the home pose and moves
with the arm; the controllers' model ("position of the centre of mass") is
therefore approximate here, as on the real system.  ``R`` is base body ->
world, ``w`` the base's angular velocity in the body frame (MuJoCo's free
joint: ``qvel[0:3]`` is the world-frame velocity of the body origin,
``qvel[3:6]`` the body-frame angular velocity).  The accelerometer ``f_sp``
reads the base's mean specific force over the control period, as an IMU's
delta-velocity output does: ``R^T ((v_k - v_{k-1}) / dt + g e3)`` (body,
m/s^2; ``R`` at the period's end).

Rotor drag (optional, RotorS's ``gazebo_motor_model``): per rotor ``i`` with
speed ``Omega_i`` and velocity ``v_i`` of the rotor centre (world),
``v_perp = v_i - (v_i . z_b) z_b`` and the force ``-|Omega_i| c_d v_perp``
(``c_d = 8.06428e-5 N s/m per rad/s``) acts at the rotor centre, and the
rolling moment ``-|Omega_i| c_r v_perp`` (``c_r = 1e-6 N m s/m per rad/s``,
world frame, RotorS's form) on the base.  Both are sampled at the start of
each MuJoCo step and held over it.  With a wind ``wind(t) -> w`` (m/s,
world, uniform in space) ``v_i`` is the air-relative velocity
``v_i - w(t)``: the rotor drag is the only path by which wind reaches this
plant (the model has no body drag), so a wind needs ``rotor_drag``.

External wrench (optional): ``external(t) -> (f_ext, M_ext)``, ``f_ext`` in N
(world) at the base origin, ``M_ext`` in N m (body frame, as in Eq. (1));
like ``wind``, a JAX-traceable function of ``t`` (it is evaluated inside the
compiled :meth:`ManipulatorPlant.actuation`);
MuJoCo's ``xfrc_applied`` takes the torque in the world frame, so it is
rotated by ``R``.  Sampled at the start of each MuJoCo step.

State.  :class:`ManipulatorState` holds everything a step depends on (time,
``qpos``, ``qvel``, ``act``, rotor speeds); the model disables the solver
warm start, so :meth:`ManipulatorPlant.step` is a function of
``(state, cmd, t)`` and reruns are bit-identical.  A non-finite command or
state, or a MuJoCo instability warning, yields an all-NaN state (never a
silently reset one).

Where the MuJoCo steps run.  :meth:`ManipulatorPlant.advance` steps them from
Python; :meth:`ManipulatorPlant.compiled_advance` is the same period as an XLA
custom call (:mod:`psta.vehicles.mujoco_ffi`, C++ built once with the host's
compiler), so that a closed loop on this plant compiles end to end
(:class:`psta.sim.runner.NativeLoop`; not with rotor drag, which is sampled on
the host).  Both write the same controls and forces and give the same states
to round-off.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from psta._jax import in_x64, jax, jnp
from psta.core.errors import ValidationError
from psta.core.types import Measurement, Wrench
from psta.geometry import so3
from psta.vehicles.arm_motion import HOLD, ArmMotion
from psta.vehicles.presets import HUMMINGBIRD_ROTORS, RotorSpec, quad_params
from psta.vehicles.quadrotor import QuadState, hover_rotor_speed
from psta.vehicles.render import select_gl_backend
from psta.vehicles.rotors import allocation_matrix, motor_lag, plus_layout, rotor_speed_command

select_gl_backend()

from psta._extras import require  # noqa: E402

mujoco = require("mujoco", "the MuJoCo manipulator")  # after the GL back-end choice

from psta.vehicles import mujoco_ffi  # noqa: E402  (imports mujoco)
from psta.vehicles.plant import PlantCapabilities  # noqa: E402

MODEL_PATH = Path(__file__).with_name("models") / "hummingbird_arm.xml"
#: the base's nominal inertia about its CoM, body frame, kg m^2 (RotorS, section B)
NOMINAL_INERTIA = (0.007, 0.007, 0.012)
ROTOR_DRAG_COEFFICIENT = 8.06428e-05  #: N s/m per rad/s (RotorS rotor_drag_coefficient)
ROLLING_MOMENT_COEFFICIENT = 1e-6  #: N m s/m per rad/s (RotorS rolling_moment_coefficient)
BASE_BODY = "base"
ROTOR_NAMES = ("rotor0", "rotor1", "rotor2", "rotor3")  #: RotorS order: +x, +y, -x, -y
ARM_JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6")
SERVO_NAMES = ("servo1", "servo2", "servo3", "servo4", "servo5", "servo6")

ExternalWrench = Callable[[float], tuple]
WindVelocity = Callable[[float], np.ndarray]  #: t (s) -> air velocity (3,) m/s, world
#: MuJoCo warnings after which the step's result is not trusted (see ``_failed``)
_BAD_WARNINGS = np.array([int(getattr(mujoco.mjtWarning, name)) for name in
                          ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC",
                           "mjWARN_BADCTRL")])


class ManipulatorState(NamedTuple):
    """Complete, restorable state of the MuJoCo plant (numpy arrays)."""

    t: np.ndarray  #: () time, s
    qpos: np.ndarray  #: (13,) base position m (world), quaternion (w,x,y,z) body->world, arm rad
    qvel: np.ndarray  #: (12,) base velocity m/s (world), angular velocity rad/s (body), arm rad/s
    act: np.ndarray  #: (na,) actuator activations (empty for this model)
    rotor_speed: np.ndarray  #: (4,) rad/s, RotorS order (+x, +y, -x, -y)
    f_sp: np.ndarray  #: (3,) mean specific force of the last period, m/s^2, body


class Actuation(NamedTuple):
    """What one control period feeds MuJoCo, from the held command (pure JAX, module docstring).

    ``n`` = MuJoCo steps per period; row ``i`` is held over step ``i``.
    """

    speeds: jnp.ndarray  #: (n, 4) rad/s, rotor speeds after each step's motor lag
    setpoints: jnp.ndarray  #: (n, 6) rad, arm servo set points
    f_ext: jnp.ndarray  #: (n, 3) N, world, external force at the base origin
    m_ext: jnp.ndarray  #: (n, 3) N m, body, external moment
    wind: jnp.ndarray  #: (n, 3) m/s, world, air velocity (0 without wind)
    applied: Wrench  #: mean rotor wrench over the period, ``A mean(Omega^2)``


def rotor_limits(spec: RotorSpec) -> tuple[float, np.ndarray]:
    """Largest collective thrust (N) and per-axis moments (N m) the rotors can produce.

    ``T_max = 4 kf Omega_max^2``; ``M_x,max = M_y,max = l kf Omega_max^2`` (one
    rotor at full speed, its opposite stopped); ``M_z,max = 2 km kf Omega_max^2``
    (both rotors of one spin direction at full speed).
    """
    f_max = spec.kf * spec.speed_max**2
    return 4.0 * f_max, np.array([spec.arm_m * f_max, spec.arm_m * f_max, 2.0 * spec.km * f_max])


class ManipulatorPlant:
    """The hummingbird-with-arm MuJoCo model as a :class:`~psta.vehicles.plant.Plant`.

    Parameters
    ----------
    dt : float
        Control period, s (a multiple of ``timestep_s``).
    timestep_s : float
        MuJoCo time step, s (``<= 0.001``; the model's default is 0.001).
    arm : ArmMotion
        The servo set-point schedule (:mod:`psta.vehicles.arm_motion`; any
        object with a pure-JAX ``setpoints(home, t)``); default: every joint
        holds ``home``.
    rotor_drag : bool
        Apply RotorS's rotor drag and rolling moment (module docstring).
    external : callable, optional
        ``t -> (f_ext N world, M_ext N m body)`` applied to the base.
    wind : callable, optional
        ``t -> (3,)`` air velocity, m/s, world; enters the rotor drag (module
        docstring), so it requires ``rotor_drag``.
    forcing_data : pytree, optional
        Arrays ``external`` and ``wind`` read: when given they are called as
        ``external(forcing_data, t)`` and ``wind(forcing_data, t)``, and a
        compiled loop takes the data as an input instead of baking it in as
        constants (samples that differ only in their disturbance share one
        program).
    home : (6,) array_like, optional
        Home joint angles, rad (default 0: arm hanging straight down).
    rotors : RotorSpec
        Rotor geometry and motor model (default: the hummingbird's).
    nominal_inertia : (3,) array_like
        The base's nominal inertia the controllers know, kg m^2.
    model_path : path
        MJCF file.
    native_loop : bool
        Let compiled loops step MuJoCo from inside the program
        (:meth:`compiled_advance`, when its library builds); False keeps the
        Python loop around :meth:`advance` (same physics, slower).

    Attributes
    ----------
    params : QuadParams
        Nominal model for the controllers: total mass of base, rotors, IMU
        and arm (kg, read from the model), ``nominal_inertia``, ``g`` from the
        model, thrust in ``[0, 4 kf Omega_max^2]`` and moment limits from
        :func:`rotor_limits`, the rotor allocation and motor constants.
    model : mujoco.MjModel
    n_substeps : int
        MuJoCo steps per control period.
    """

    capabilities = PlantCapabilities(compiled_period=True, host_stepping=True,
                                      native_handle=True)

    def __init__(self, dt: float = 0.01, timestep_s: float = 0.001, arm: ArmMotion = HOLD,
                 rotor_drag: bool = False, external: ExternalWrench | None = None,
                 wind: WindVelocity | None = None, forcing_data=None, home=None,
                 rotors: RotorSpec = HUMMINGBIRD_ROTORS, nominal_inertia=NOMINAL_INERTIA,
                 model_path=MODEL_PATH, native_loop: bool = True):
        self.dt, self.native_loop = float(dt), bool(native_loop)
        h = float(timestep_s)
        if not 0.0 < h <= 0.001:
            raise ValidationError("manipulator", "timestep_s", h, "in (0, 0.001] s")
        n = int(round(self.dt / h))
        if n < 1 or abs(n * h - self.dt) > 1e-9 * self.dt:
            raise ValidationError("manipulator", "timestep_s", h,
                                  f"a divisor of the control period dt = {self.dt} s")
        self.n_substeps, self.timestep = n, h
        self.model = mujoco.MjModel.from_xml_path(str(model_path))
        self.model.opt.timestep = h
        self._data = mujoco.MjData(self.model)
        self._warnings = self._data.warning.number
        m = self.model
        self.arm = arm
        self.home = np.zeros(6) if home is None else np.asarray(home, dtype=float).reshape(6)
        self.rotor_drag, self.external, self.spec = bool(rotor_drag), external, rotors
        if wind is not None and not self.rotor_drag:
            raise ValueError("manipulator: a wind acts only through the rotor drag; "
                             "pass rotor_drag=True with wind")
        self.wind, self.forcing_data = wind, forcing_data

        self._base = m.body(BASE_BODY).id
        self._base_quat = int(m.jnt_qposadr[m.body_jntadr[self._base]]) + 3  # free joint
        self._rotor_act = np.array([m.actuator(a).id for a in ROTOR_NAMES])
        self._servo_act = np.array([m.actuator(a).id for a in SERVO_NAMES])
        #: qpos addresses of the arm joints j1..j6 (also read by ``render.replay_qpos``)
        self.arm_qpos_adr = np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS])
        self._arm_dof = np.array([m.jnt_dofadr[m.joint(j).id] for j in ARM_JOINTS])
        # rotor centres in the base frame, m (children of the base: body_pos is body-frame)
        self.rotor_positions = np.array([m.body_pos[m.body(r).id] for r in ROTOR_NAMES])
        for i, name in enumerate(ROTOR_NAMES):
            gear = m.actuator_gear[m.actuator(name).id]
            expect = -rotors.directions[i] * rotors.km
            if not (np.allclose(gear[:5], [0, 0, 1, 0, 0]) and np.isclose(gear[5], expect)):
                raise ValueError(f"model actuator {name!r} gear {gear.tolist()} does not match "
                                 f"the rotor spec (0 0 1 0 0 {expect})")

        self.total_mass = float(np.sum(m.body_mass))
        t_max, m_max = rotor_limits(rotors)
        self.params = quad_params(mass=self.total_mass, J=nominal_inertia,
                                  g=float(-m.opt.gravity[2]), thrust_min=0.0, thrust_max=t_max,
                                  moment_max=m_max, actuator="rotors", rotors=rotors)
        A = allocation_matrix(plus_layout(rotors.arm_m), rotors.directions, rotors.kf, rotors.km)
        self._A, self._A_inv = A, np.linalg.inv(A)
        # one compiled call per control period (eager JAX would cost ~3 ms per period)
        self._actuation = jax.jit(self.actuation)

    # --- states -----------------------------------------------------------------------------

    def initial_state(self, initial: QuadState | None = None, *, p=(0.0, 0.0, 0.0),
                      v=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0),
                      rotor_speed=None, t: float = 0.0) -> ManipulatorState:
        """State with the base at a pose and velocity, the arm at home and at rest.

        Parameters
        ----------
        initial : QuadState, optional
            Base position (m, world), velocity (m/s, world), attitude (body ->
            world) and angular velocity (rad/s, body); its ``rotor_speed`` is
            ignored.  Overrides ``p, v, rpy, w``.
        p, v : (3,) array_like
            Base origin position, m, and velocity, m/s, world.
        rpy : (3,) array_like
            ZYX Euler angles (roll, pitch, yaw), rad.
        w : (3,) array_like
            Angular velocity, rad/s, body.
        rotor_speed : (4,) array_like, optional
            Rad/s; default :func:`psta.vehicles.quadrotor.hover_rotor_speed` of
            :attr:`params` (the exact hover of the model at the home pose, the arm's
            centre of mass on the body z axis; no motor transient).
        t : float
            Time, s.
        """
        if initial is not None:
            p, v, R, w = (np.asarray(x, dtype=float) for x in
                          (initial.p, initial.v, initial.R, initial.w))
        else:
            R = np.asarray(so3.from_euler_zyx(jnp.asarray(rpy, dtype=jnp.float64)))
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).reshape(9))
        qpos = np.array(self.model.qpos0, dtype=float)
        qpos[0:3], qpos[3:7] = np.asarray(p, dtype=float), quat
        qpos[self.arm_qpos_adr] = self.home
        qvel = np.zeros(self.model.nv)
        qvel[0:3], qvel[3:6] = np.asarray(v, dtype=float), np.asarray(w, dtype=float)
        speed = (hover_rotor_speed(self.params, np) if rotor_speed is None
                 else np.asarray(rotor_speed, dtype=float).reshape(4))
        return ManipulatorState(t=np.asarray(float(t)), qpos=qpos, qvel=qvel,
                                act=np.zeros(self.model.na), rotor_speed=speed,
                                f_sp=R.T @ (float(self.params.g) * np.array([0.0, 0.0, 1.0])))

    @in_x64
    def arm_setpoint(self, t):
        """Servo set points at ``t`` (s): (6,) or (n, 6) rad, from the schedule :attr:`arm`."""
        return self.arm.setpoints(self.home, t)

    def arm_angles(self, state: ManipulatorState) -> np.ndarray:
        """Arm joint angles j1..j6, rad."""
        return np.asarray(state.qpos)[self.arm_qpos_adr]

    # --- Plant interface --------------------------------------------------------------------

    def measure(self, state: ManipulatorState) -> Measurement:
        """The base's pose and velocities (module docstring, "Reported point"), NumPy.

        Returns ``p`` m world (base origin), ``v`` m/s world, ``R`` body ->
        world, ``w`` rad/s body.  :meth:`measure_traced` is the same inside
        compiled programs (``R`` there from :func:`psta.geometry.so3.from_quaternion`).
        """
        qpos, qvel = np.asarray(state.qpos), np.asarray(state.qvel)
        return Measurement(p=qpos[0:3].copy(), v=qvel[0:3].copy(), R=_quat_to_R(qpos[3:7]),
                           w=qvel[3:6].copy(), f_sp=np.asarray(state.f_sp).copy())

    def measure_traced(self, state: ManipulatorState) -> Measurement:
        """:meth:`measure` in pure JAX."""
        qpos, qvel = jnp.asarray(state.qpos), jnp.asarray(state.qvel)
        return Measurement(p=qpos[0:3], v=qvel[0:3], R=so3.from_quaternion(qpos[3:7]),
                           w=qvel[3:6], f_sp=jnp.asarray(state.f_sp))

    def actuation(self, rotor_speed, cmd: Wrench, t, forcing_data=None) -> Actuation:
        """The period's :class:`Actuation` for ``cmd`` held from ``t`` (s); pure JAX.

        Steps 1-2 of the module docstring up to ``mj_step``: the rotor speeds
        (rad/s) after each MuJoCo step from ``rotor_speed`` at ``t``, the arm's
        set points and the external wrench and wind sampled at each step's start
        (with ``forcing_data``, default :attr:`forcing_data`, when the plant has it).
        """
        data = self.forcing_data if forcing_data is None else forcing_data

        def call(fn, s):
            return fn(s) if data is None else fn(data, s)

        n, h, spec = self.n_substeps, self.timestep, self.spec
        vec = jnp.concatenate([jnp.atleast_1d(jnp.asarray(cmd.thrust, dtype=float)),
                               jnp.reshape(jnp.asarray(cmd.moment, dtype=float), 3)])
        target = rotor_speed_command(jnp.asarray(self._A_inv), vec, spec.speed_max)
        lag_dt = h * jnp.arange(1.0, n + 1.0)
        speeds = motor_lag(jnp.asarray(rotor_speed)[None, :], target[None, :], lag_dt[:, None],
                           spec.tau_up, spec.tau_down)
        times = t + h * jnp.arange(n)
        zeros = jnp.zeros((n, 3))
        f_ext, m_ext = zeros, zeros
        if self.external is not None:
            f_ext, m_ext = jax.vmap(lambda s: tuple(
                jnp.reshape(jnp.asarray(x, dtype=float), 3) for x in call(self.external, s)))(
                    times)
        wind = zeros if self.wind is None else jax.vmap(
            lambda s: jnp.reshape(jnp.asarray(call(self.wind, s), dtype=float), 3))(times)
        out = jnp.asarray(self._A) @ jnp.mean(speeds * speeds, axis=0)
        return Actuation(speeds=speeds, setpoints=self.arm_setpoint(times), f_ext=f_ext,
                         m_ext=m_ext, wind=wind, applied=Wrench(thrust=out[0], moment=out[1:]))

    @in_x64
    def step(self, state: ManipulatorState, cmd: Wrench, t) -> tuple[ManipulatorState, Wrench]:
        """Advance one control period ``dt`` with ``cmd`` held from time ``t`` (s).

        :meth:`actuation` (compiled) then :meth:`advance`.

        Returns
        -------
        state : ManipulatorState
            State at ``t + dt``.
        applied : Wrench
            Mean rotor wrench over the period, ``A mean(Omega^2)``: thrust N
            along body z, moment N m body (about the base origin).
        """
        act = jax.tree_util.tree_map(np.asarray, self._actuation(
            np.asarray(state.rotor_speed, dtype=float), cmd, float(t), self.forcing_data))
        return self.advance(state, act, t), act.applied

    def compiled_handle(self, log: np.ndarray | None = None) -> tuple[np.ndarray | None, str]:
        """``(handle, "")`` for :meth:`compiled_advance`, or ``(None, why not)``.

        The period runs inside compiled programs through
        :func:`psta.vehicles.mujoco_ffi.period` when its library builds and the
        plant has no rotor drag (the drag is sampled at each MuJoCo step's state
        by :func:`rotor_drag_wrench` on the host; it has no compiled twin).
        ``log``: the array the periods' log rows go to (:func:`~psta.vehicles.mujoco_ffi.handles`).
        """
        if not self.native_loop:
            return None, "native_loop is off"
        if self.rotor_drag:
            return None, "rotor drag is computed on the host"
        ok, why = mujoco_ffi.available()
        return (mujoco_ffi.handles(self.model, self._data, log), "") if ok else (None, why)

    def actuation_at(self, state: ManipulatorState, cmd: Wrench, t,
                     forcing_data) -> Actuation:
        """:meth:`actuation` from ``state``'s rotor speeds (the compiled loops' plant step)."""
        return self.actuation(state.rotor_speed, cmd, t, forcing_data)

    def mujoco_controls(self, act: Actuation) -> tuple:
        """``(thrust (n, 4) N, set points (n, 6) rad, wrench (n, 6))`` of ``act``; pure JAX.

        What :meth:`advance` writes at each MuJoCo step: the rotor thrusts
        ``kf Omega^2``, the servo set points and the base's external force
        (N, world) and moment (N m, body); for :meth:`compiled_advance`.
        """
        return (self.rotor_thrusts(act.speeds), act.setpoints,
                jnp.concatenate([act.f_ext, act.m_ext], axis=1))

    def rotor_thrusts(self, speeds):
        """Rotor thrusts ``kf Omega^2`` (N) at rotor speeds ``speeds`` (rad/s; NumPy or JAX)."""
        return self.spec.kf * speeds * speeds

    def compiled_advance(self, state: ManipulatorState, rotor_speed, controls, t, handle,
                         row=None, k=0) -> ManipulatorState:
        """:meth:`advance` in pure JAX, MuJoCo as a custom call (:mod:`~psta.vehicles.mujoco_ffi`).

        ``rotor_speed`` (rad/s) at the period's end and ``controls`` from
        :meth:`mujoco_controls`; ``handle`` from :meth:`compiled_handle`, whose
        log gets ``row`` at index ``k``.  A failed period is all NaN, as in
        :meth:`advance`.
        """
        thrust, setpoint, wrench = controls
        row = jnp.zeros(0) if row is None else row
        qpos, qvel = mujoco_ffi.period(handle, t, state.qpos, state.qvel, thrust, setpoint,
                                       wrench, row, k, thrust_act=self._rotor_act,
                                       setpoint_act=self._servo_act, body=self._base,
                                       quat_adr=self._base_quat, bad_warnings=_BAD_WARNINGS)
        f_sp = self._specific_force(so3.from_quaternion(qpos[3:7]), state.qvel, qvel)
        return ManipulatorState(t=t + self.n_substeps * self.timestep, qpos=qpos, qvel=qvel,
                                act=state.act, rotor_speed=rotor_speed, f_sp=f_sp)

    def advance(self, state: ManipulatorState, act: Actuation, t) -> ManipulatorState:
        """MuJoCo over one control period from ``state`` at ``t`` (s) with ``act`` (NumPy)."""
        m, d, n, h = self.model, self._data, self.n_substeps, self.timestep
        t = float(t)
        if not (np.isfinite(act.speeds).all() and np.isfinite(state.qpos).all()
                and np.isfinite(state.qvel).all()):
            return self._failed(state, t)
        warnings = self._warnings  # a view of MuJoCo's warning counters
        warnings[_BAD_WARNINGS] = 0
        d.time = t
        d.qpos[:], d.qvel[:] = state.qpos, state.qvel
        if m.na:
            d.act[:] = state.act
        d.ctrl[:] = 0.0
        d.qfrc_applied[:] = 0.0
        d.xfrc_applied[:] = 0.0
        thrusts = self.rotor_thrusts(act.speeds)  # (n, 4) N
        forcing = self.external is not None or self.rotor_drag
        for i in range(n):
            d.ctrl[self._rotor_act] = thrusts[i]
            d.ctrl[self._servo_act] = act.setpoints[i]
            if forcing:
                d.xfrc_applied[self._base] = self._base_forcing(act, i)
            mujoco.mj_step(m, d)
        f_sp = np.asarray(self._specific_force(_quat_to_R(d.qpos[3:7]), state.qvel, d.qvel))
        new = ManipulatorState(t=np.asarray(t + n * h), qpos=d.qpos.copy(), qvel=d.qvel.copy(),
                               act=d.act.copy(), rotor_speed=act.speeds[-1].copy(), f_sp=f_sp)
        if warnings[_BAD_WARNINGS].any():
            new = self._failed(state, t)  # MuJoCo reset or ignored something: do not hide it
        return new

    def _specific_force(self, R, v_start, v_end):
        """The period's mean specific force (module docstring), m/s^2, body; NumPy or JAX."""
        g = float(self.params.g) * np.array([0.0, 0.0, 1.0])
        return R.T @ ((v_end[0:3] - v_start[0:3]) / self.dt + g)

    def pack(self, state: ManipulatorState) -> np.ndarray:
        """``[qpos, qvel, rotor_speed, f_sp]`` of ``state`` as one vector (for compiled loops)."""
        return np.concatenate([state.qpos, state.qvel, state.rotor_speed, state.f_sp])

    def unpack(self, vec) -> ManipulatorState:
        """The inverse of :meth:`pack` (time and activations not included); pure JAX."""
        nq, nv = self.model.nq, self.model.nv
        return ManipulatorState(t=jnp.zeros(()), qpos=vec[:nq], qvel=vec[nq:nq + nv],
                                act=jnp.zeros(self.model.na), rotor_speed=vec[nq + nv:nq + nv + 4],
                                f_sp=vec[nq + nv + 4:])

    def _failed(self, state: ManipulatorState, t: float) -> ManipulatorState:
        """The state after a non-finite command or a MuJoCo instability: all NaN.

        MuJoCo would otherwise zero a bad ``ctrl`` or reset the data to the
        model's reference pose, and the run would continue from a plausible
        but wrong state; NaN propagates like a diverged rigid-body run.
        """
        return ManipulatorState(t=np.asarray(t + self.dt), qpos=np.full_like(state.qpos, np.nan),
                                qvel=np.full_like(state.qvel, np.nan),
                                act=np.full_like(state.act, np.nan),
                                rotor_speed=np.full(4, np.nan), f_sp=np.full(3, np.nan))

    # --- forcing ----------------------------------------------------------------------------

    def _base_forcing(self, act: Actuation, i: int) -> np.ndarray:
        """``xfrc_applied`` row of the base at the current MuJoCo state for step ``i``.

        Force N and torque N m about the base's centre of mass (its origin),
        both in world axes, as MuJoCo expects.
        """
        d = self._data
        R = _quat_to_R(d.qpos[3:7])
        force, torque = act.f_ext[i].copy(), R @ act.m_ext[i]
        if self.rotor_drag:
            f_drag, m_drag = rotor_drag_wrench(R, d.qvel[0:3] - act.wind[i], d.qvel[3:6],
                                               act.speeds[i], self.rotor_positions)
            force += f_drag
            torque += m_drag
        return np.concatenate([force, torque])


def rotor_drag_wrench(R, v, w, speed, rotor_positions) -> tuple[np.ndarray, np.ndarray]:
    """RotorS's rotor drag and rolling moment summed over the rotors (module docstring).

    Parameters
    ----------
    R : (3, 3) array_like
        Base attitude, body -> world.
    v : (3,) array_like
        Velocity of the base origin relative to the air (``v - w_wind``), m/s, world.
    w : (3,) array_like
        Angular velocity, rad/s, body.
    speed : (4,) array_like
        Rotor speeds, rad/s.
    rotor_positions : (4, 3) array_like
        Rotor centres relative to the base origin, m, body.

    Returns
    -------
    force : (3,) ndarray
        Sum of ``-|Omega_i| c_d v_perp,i``, N, world.
    torque : (3,) ndarray
        About the base origin: the drag forces' moments plus the rolling
        moments ``-|Omega_i| c_r v_perp,i``, N m, world.

    Notes
    -----
    Computed in the body frame, where the rotor axis is ``e_3`` and
    ``v_perp`` is the (x, y) part of ``R^T v + w x r_i``; then rotated to
    the world frame.
    """
    R = np.asarray(R, dtype=float)
    vb = R.T @ np.asarray(v, dtype=float)
    wx, wy, wz = np.asarray(w, dtype=float)
    r = np.asarray(rotor_positions, dtype=float)
    rx, ry, rz = r[:, 0], r[:, 1], r[:, 2]
    mag = np.abs(np.asarray(speed, dtype=float))
    px = vb[0] + wy * rz - wz * ry  # (4,) m/s, body x of each rotor centre's velocity
    py = vb[1] + wz * rx - wx * rz
    fx, fy = -ROTOR_DRAG_COEFFICIENT * mag * px, -ROTOR_DRAG_COEFFICIENT * mag * py  # N
    cx, cy = -ROLLING_MOMENT_COEFFICIENT * mag * px, -ROLLING_MOMENT_COEFFICIENT * mag * py
    force_b = np.array([fx.sum(), fy.sum(), 0.0])
    torque_b = np.array([(-rz * fy).sum() + cx.sum(), (rz * fx).sum() + cy.sum(),
                         (rx * fy - ry * fx).sum()])
    return R @ force_b, R @ torque_b


def _quat_to_R(quat) -> np.ndarray:
    """Rotation matrix (body -> world) of a MuJoCo quaternion ``(w, x, y, z)``."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    return R.reshape(3, 3)

