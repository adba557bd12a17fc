"""psta's controllers with rotorpy's controller interface (rotorpy 3, ``pip install rotorpy``).

::

    from rotorpy.environments import Environment
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.vehicles.hummingbird_params import quad_params
    from psta.integrations.rotorpy import PstaControl

    env = Environment(vehicle=Multirotor(quad_params), controller=PstaControl(quad_params),
                      trajectory=...)

:class:`PstaControl` reads rotorpy's ``quad_params`` (mass, inertia, rotor
positions, directions, thrust and yaw-moment coefficients, speed limit,
motor time constant) into a :class:`psta.Vehicle` and answers
``update(t, state, flat_output)`` with rotorpy's command dict, motor speeds
included, for the default ``cmd_motor_speeds`` abstraction.  Frames: rotorpy
is world z up and body FLU like psta; its quaternions are scalar last
``(x, y, z, w)``, and its rotor direction +1 makes a positive yaw moment
(psta's +1 is counter-clockwise, the opposite reaction), converted here.
The controller is time-stamped with rotorpy's ``t``, so any ``sim_rate``
works; its gains come from psta's design rule for that vehicle and rate.
"""

from __future__ import annotations

import numpy as np

import psta


def vehicle_from_quad_params(quad_params: dict) -> psta.Vehicle:
    """A :class:`psta.Vehicle` from rotorpy's ``quad_params`` dict."""
    q = quad_params
    J = np.array([[q["Ixx"], q["Ixy"], q["Ixz"]], [q["Ixy"], q["Iyy"], q["Iyz"]],
                  [q["Ixz"], q["Iyz"], q["Izz"]]], float)
    kf = float(q["k_eta"])
    km = float(q["k_m"]) / kf  # rotorpy's yaw moment k_m Omega^2 = (k_m / k_eta) thrust
    rotors = [psta.Rotor(tuple(np.asarray(pos, float)[:2]), -float(d), kf, km)
              for pos, d in zip(q["rotor_pos"].values(), q["rotor_directions"], strict=True)]
    return psta.Vehicle(mass_kg=float(q["mass"]), inertia_kgm2=J, rotors=rotors,
                        rotor_speed_max_rad_s=float(q["rotor_speed_max"]),
                        motor_time_constant_s=float(q["tau_m"]))


class PstaControl:
    """rotorpy controller: ``update(t, state, flat_output) -> control dict`` (module docstring).

    Parameters
    ----------
    quad_params : dict
        rotorpy's vehicle parameters.
    controller : str
        A psta controller (``psta``, ``psta-obs``, ``psmc``, ``geometric``, ...).
    rate_hz : float
        The nominal rate the gains are designed for (rotorpy's default ``sim_rate``
        is 100 Hz); calls at other times are handled by the time stamp.
    latency_s : float
        Latency budget of the design rule (:mod:`psta.controllers.design`; default 20 ms).
        Measured on rotorpy's hummingbird (1 m circle at 0.2 Hz, 100 Hz): 32 mm RMSE at
        20 ms, 10 mm at 10 ms, 125 mm at 0 (the yaw loop rings: rotorpy's integration of
        its motors and aerodynamics adds delay the rule does not count); SE3Control 56 mm.
    **gains
        Overrides of the controller's gains.
    """

    def __init__(self, quad_params: dict, controller: str = "psta", rate_hz: float = 100.0,
                 latency_s: float = 0.02, **gains):
        self.vehicle = vehicle_from_quad_params(quad_params)
        self.controller = psta.make_controller(controller, self.vehicle, rate_hz,
                                               latency_s=latency_s, **gains)
        self.mass = float(quad_params["mass"])
        self._kf = self.vehicle.allocation[0]  # each rotor's thrust coefficient
        self._q_wxyz = np.zeros(4)  # the attitude, reordered in place each call

    def reset(self) -> None:
        self.controller.reset()

    def update(self, t, state, flat_output) -> dict:
        q, q_wxyz = state["q"], self._q_wxyz
        q_wxyz[0], q_wxyz[1:] = q[3], q[:3]  # rotorpy (x, y, z, w) -> psta (w, x, y, z)
        cmd = self.controller.step(
            position=state["x"], velocity=state["v"], attitude=q_wxyz,
            angular_velocity=state["w"], ref_position=flat_output["x"],
            ref_velocity=flat_output["x_dot"], ref_acceleration=flat_output["x_ddot"],
            ref_jerk=flat_output.get("x_dddot", 0.0), ref_yaw=flat_output["yaw"],
            ref_yaw_rate=flat_output.get("yaw_dot", 0.0), t=float(t))
        speeds = cmd.rotor_speeds_rad_s
        return {
            "cmd_motor_speeds": speeds,
            "cmd_motor_thrusts": self._kf * speeds**2,
            "cmd_thrust": cmd.thrust_N,
            "cmd_moment": cmd.moment_Nm,
            "cmd_q": np.array(q, float),
            "cmd_w": np.zeros(3),
            "cmd_v": np.array(flat_output["x_dot"], float),
            "cmd_acc": _body_z(q, cmd.thrust_N / self.mass),
        }


def _body_z(q_xyzw, scale: float) -> np.ndarray:
    """``scale`` times the body z axis in the world frame (the third column of ``R(q)``)
    for a quaternion ``(x, y, z, w)`` of any non-zero norm: ``s = 2 / |q|^2``."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float).tolist()
    s = 2.0 / (x * x + y * y + z * z + w * w)
    return scale * np.array([s * (x * z + w * y), s * (y * z - w * x),
                             1.0 - s * (x * x + y * y)])
