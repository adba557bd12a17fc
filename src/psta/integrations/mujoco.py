"""Fly any MuJoCo model of a multirotor with a psta controller (``pip install 'psta[sim3d]'``).

MuJoCo is where aerial-manipulation researchers already keep their robots, so
this is the drop-in a user of this field reaches for next to rotorpy.  The
model needs a body with a free joint and one actuator per rotor that pushes
along a site's z axis with a yaw reaction, the usual MJCF quadrotor::

    <motor site="rotor1" gear="0 0 1 0 0 -0.016" ctrlrange="0 6"/>

(ctrl = the rotor's thrust in N, ``gear[5]`` the moment-to-thrust ratio with
the sign of the reaction).  :func:`vehicle_from_model` reads mass (the body's
subtree), inertia about the centre of mass, the rotor positions relative to
it, directions, moment ratios and thrust limits into a :class:`psta.Vehicle`
(a rotor's "speed squared" is then its thrust: ``kf = 1``).
:class:`MujocoController` reads the free joint's state (``qvel[3:6]`` is the
body-frame angular velocity), steps the controller and writes ``data.ctrl``.
Frames: MuJoCo's world is taken as psta's ENU (z up), the body as FLU (MJCF
x forward, z up).
"""

from __future__ import annotations

import numpy as np

import psta
from psta._extras import require

mujoco = require("mujoco", "psta.integrations.mujoco")


def _quat_rows(w: float, x: float, y: float, z: float) -> tuple:
    """Rows of ``R`` (body -> world) of a quaternion ``(w, x, y, z)`` of any non-zero norm
    (``s = 2 / |q|^2``), Python floats: a call in a control loop is about a µs."""
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return ((1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
            (s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)),
            (s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)))


class MujocoVehicle:
    """The multirotor of a MuJoCo model: its body, free joint, rotor actuators and Vehicle."""

    def __init__(self, model, body: str, actuators: list[str]):
        self.model = model
        self.body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if self.body < 0:
            raise psta.ValidationError("MujocoVehicle", "body", body, "a body of the model")
        jnt = model.body_jntadr[self.body]
        if jnt < 0 or model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise psta.ValidationError("MujocoVehicle", "body", body, "a body with a free joint")
        self.qpos, self.qvel = model.jnt_qposadr[jnt], model.jnt_dofadr[jnt]
        self.actuators = []
        for name in actuators:
            a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            if a < 0:
                raise psta.ValidationError("MujocoVehicle", "actuators", name,
                                           "actuators of the model")
            self.actuators.append(a)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        self.ipos = np.array(model.body_ipos[self.body])  # CoM in the body frame
        self._ipos = tuple(self.ipos.tolist())
        mass = float(model.body_subtreemass[self.body])
        # inertia of the subtree about its CoM, body frame (mj_forward's composite inertia)
        J = self._subtree_inertia(model, data)
        rotors, tmax = [], []
        for k, a in enumerate(self.actuators):
            site = model.actuator_trnid[a, 0]
            if model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_SITE or \
                    model.site_bodyid[site] != self.body:
                raise psta.ValidationError("MujocoVehicle", "actuators", actuators[k],
                                           f"actuators at a site of body {body!r}")
            pos = np.array(model.site_pos[site]) - self.ipos  # relative to the CoM, body frame
            gear = np.array(model.actuator_gear[a])
            hi = model.actuator_ctrlrange[a][1]
            if not model.actuator_ctrllimited[a] or hi <= 0 or abs(gear[2]) == 0:
                raise psta.ValidationError("MujocoVehicle", "actuators", actuators[k],
                                           "actuators with gear[2] != 0 and a positive "
                                           "ctrlrange (thrust, N)")
            km = gear[5] / gear[2]
            rotors.append(psta.Rotor((pos[0], pos[1]), -1.0 if km > 0 else 1.0, 1.0,
                                     max(abs(km), 1e-9)))
            tmax.append(hi * gear[2])
        self.gear = np.array([model.actuator_gear[a][2] for a in self.actuators])
        self._ctrl_index = np.array(self.actuators)
        self.vehicle = psta.Vehicle(mass_kg=mass, inertia_kgm2=J, rotors=rotors,
                                    rotor_speed_max_rad_s=float(np.sqrt(min(tmax))),
                                    gravity_m_s2=float(-model.opt.gravity[2]))

    def _subtree_inertia(self, model, data) -> np.ndarray:
        J = np.zeros((3, 3))
        com = data.subtree_com[self.body]
        Rb = data.xmat[self.body].reshape(3, 3)
        for b in range(model.nbody):
            k, root = b, False
            while k > 0:
                if k == self.body:
                    root = True
                    break
                k = model.body_parentid[k]
            if not root:
                continue
            Rk = data.ximat[b].reshape(3, 3)
            Ib = Rk @ np.diag(model.body_inertia[b]) @ Rk.T  # world, about the body's CoM
            d = data.xipos[b] - com
            J += Ib + model.body_mass[b] * (d @ d * np.eye(3) - np.outer(d, d))
        return Rb.T @ J @ Rb

    def state(self, data) -> dict:
        """CoM position and velocity (world), attitude (body -> world), body rates."""
        p, v, w, q = self._motion(data)
        return {"position": np.array(p), "velocity": np.array(v),
                "attitude": np.array(_quat_rows(*q)), "angular_velocity": np.array(w)}

    def _motion(self, data) -> tuple:
        """``(p_c, v_c, omega, q)`` from the free joint (:meth:`state`; ``q`` its quaternion
        ``(w, x, y, z)``), with ``r`` the CoM in the body frame (a rotation keeps cross
        products):

        .. math:: p_c = p + R r, \\quad v_c = v + (R \\omega) \\times (R r)
                  = v + R (\\omega \\times r)

        In Python floats, which the controller's step takes as they are: a call in
        a control loop costs a few µs, NumPy's small-array calls several times that.
        """
        px, py, pz, *q = data.qpos[self.qpos:self.qpos + 7].tolist()
        vx, vy, vz, *w = data.qvel[self.qvel:self.qvel + 6].tolist()  # w: body frame
        (a, b, c), (d, e, f), (g, h, i) = _quat_rows(*q)
        rx, ry, rz = self._ipos
        cx, cy, cz = w[1] * rz - w[2] * ry, w[2] * rx - w[0] * rz, w[0] * ry - w[1] * rx
        return ((px + a * rx + b * ry + c * rz, py + d * rx + e * ry + f * rz,
                 pz + g * rx + h * ry + i * rz),
                (vx + a * cx + b * cy + c * cz, vy + d * cx + e * cy + f * cz,
                 vz + g * cx + h * cy + i * cz), w, q)


class MujocoController:
    """A psta controller flying a MuJoCo multirotor (module docstring).

    ``step(data, ref_position, ...)`` reads the state from ``data``, writes the
    rotors' commands to ``data.ctrl`` and returns the :class:`psta.api.Command`;
    call it every ``1/rate_hz`` s of simulated time (it is time-stamped with
    ``data.time``).
    """

    def __init__(self, model, body: str, actuators: list[str], controller: str = "psta",
                 rate_hz: float = 100.0, latency_s: float = 0.02, **gains):
        self.craft = MujocoVehicle(model, body, actuators)
        self.controller = psta.make_controller(controller, self.craft.vehicle, rate_hz,
                                               latency_s=latency_s, **gains)

    def reset(self) -> None:
        self.controller.reset()

    def step(self, data, ref_position, ref_velocity=0.0, ref_acceleration=0.0, ref_yaw=0.0,
             ref_yaw_rate=0.0):
        craft = self.craft
        p, v, w, q = craft._motion(data)  # q: (w, x, y, z), as psta takes it
        cmd = self.controller.step(p, v, q, w, ref_position, ref_velocity, ref_acceleration,
                                   ref_yaw, ref_yaw_rate, t=float(data.time))
        thrusts = cmd.rotor_speeds_rad_s ** 2  # kf = 1: a rotor's "speed squared" is its thrust
        data.ctrl[craft._ctrl_index] = thrusts / craft.gear
        return cmd
