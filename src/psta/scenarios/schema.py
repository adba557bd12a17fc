"""The scenario file format (TOML), as :mod:`psta.schema` schemas.

Units are in the key names (``_s``, ``_m``, ``_hz``, ``_rad``, ``_N``...).
Frames: world z up; forces in the world frame, torques in the body frame.
See ``src/psta/scenarios/data/paper-circle.toml`` for a commented example.
"""

from __future__ import annotations

from psta.core.constants import GRAVITY_M_S2, LATENCY_BUDGET_S
from psta.schema import Field
from psta.vehicles.physical import MAX_ROTORS
from psta.vehicles.presets import PRESETS

POSITION_LIMIT_M = 1.0e4  #: bound on every position-like number of a scenario, m
MAX_WAYPOINTS = 100_000  #: segments of a ``waypoints`` trajectory
#: segments of a ``minimum_snap`` trajectory: its solve is a dense 8N x 8N system per axis
#: (cubic in N), so longer paths are ``waypoints`` or a ``csv`` file
MAX_SNAP_SEGMENTS = 100


def vec3(default=(0.0, 0.0, 0.0), **kw) -> Field:
    """A 3-vector field (``None`` default: optional); positions within +-10 km unless given."""
    default = None if default is None else list(default)
    kw.setdefault("low", -POSITION_LIMIT_M)
    kw.setdefault("high", POSITION_LIMIT_M)
    return Field("floats", default, size=3, broadcast=kw.pop("broadcast", False), **kw)


TOP = {
    "name": Field("str"),
    "description": Field("str", ""),
    "duration_s": Field("float", low=0.0, strict=True, high=86400.0),
    "control_rate_hz": Field("float", 100.0, low=1.0, high=100000.0),
    "plant_substeps": Field("int", 10, low=1, high=10000),
    "metrics_window_s": Field("floats", None, size=2, low=0.0),
    "seed": Field("int", 0, low=0, high=2**32 - 1),
    "plant": Field("str", "rigid", choices=("rigid", "manipulator")),
    "latency_budget_s": Field("float", LATENCY_BUDGET_S, low=0.0, high=1.0,
                              doc="measurement latency the controllers' default gains are "
                                  "designed to tolerate (psta.controllers.design)"),
    "tracking_bound_m": Field("float", 1.0, low=0.0, strict=True, allow_inf=True,
                              doc="a run whose |p - p_d| exceeds this in the metrics window "
                                  "has status 'lost-track' (psta.sim.health)"),
    "tilt_bound_deg": Field("float", 80.0, low=0.0, high=90.0, strict=True,
                            doc="a run that tilts beyond this has status 'tilt-exceeded'"),
    "abort_position_error_m": Field("float", 100.0, low=0.0, strict=True, allow_inf=True,
                                    doc="a run stops (status 'diverged') beyond this |p - p_d|"),
}

VEHICLE = {
    "preset": Field("str", None, choices=PRESETS,
                    doc="a built-in vehicle; without it, describe the vehicle physically"),
    "mass_kg": Field("float", None, low=1e-4, high=1e4, doc="kg"),
    "inertia_kgm2": Field("any", None, doc="3 principal moments or a 3 x 3 matrix, kg m^2"),
    "drag_Ns_per_m": Field("float", None, low=0.0, high=1e4),
    "thrust_min_N": Field("float", None, low=-1e7, high=1e7),
    "thrust_max_N": Field("float", None, low=0.0, strict=True, high=1e7),
    "moment_max_Nm": Field("floats", None, size=3, broadcast=True, low=0.0, strict=True,
                           high=1e6),
    "gravity_m_s2": Field("float", GRAVITY_M_S2, low=0.0, strict=True, high=100.0),
    "model_mass_kg": Field("float", None, low=1e-4, high=1e4,
                           doc="mass the controllers assume (default: the plant's)"),
    "model_inertia_kgm2": vec3(None, low=1e-12, high=1e6,
                               doc="principal inertia the controllers assume (default: plant's)"),
}
#: a vehicle's physical description without ``preset`` (psta.vehicles.physical; psta.Vehicle)
VEHICLE_PHYSICAL = {
    "rotors": Field("any", None, doc="a layout 'quad+', 'quadx' or 'hexa', or an array of "
                                     "tables {position_m, direction, kf, km}"),
    "arm_m": Field("float", None, low=0.0, strict=True, high=100.0, doc="layout arm length"),
    "kf": Field("float", None, low=0.0, strict=True, doc="thrust coefficient, N/(rad/s)^2"),
    "km": Field("float", None, low=0.0, strict=True, doc="moment-to-thrust ratio, m"),
    "rotor_speed_max_rad_s": Field("float", None, low=0.0, strict=True, high=1e5),
    "motor_time_constant_s": Field("floats", None, size=2, broadcast=True, low=0.0, high=10.0,
                                   doc="one, or (speeding up, slowing down)"),
}
VEHICLE.update(VEHICLE_PHYSICAL)

INITIAL = {
    "position_m": vec3(),
    "velocity_m_s": vec3(),
    "rpy_rad": vec3(),
    "angular_velocity_rad_s": vec3(),
}

START = {  # fields every trajectory kind has: start-up and yaw profile
    "hover_s": Field("float", 0.0, low=0.0),
    "ramp_s": Field("float", 0.0, low=0.0),
    "yaw_mode": Field("str", "constant", choices=("constant", "rate", "velocity"),
                      doc="constant: the kind's yaw (yaw_rad, or a CSV's yaw column); rate: "
                          "yaw_rad + yaw_rate_rad_s t; velocity: face the horizontal velocity"),
    "yaw_rate_rad_s": Field("float", None, low=-100.0, high=100.0,
                            doc="turn rate of yaw_mode = 'rate' (required there, only there)"),
    "yaw_min_speed_m_s": Field("float", 0.05, low=0.0, strict=True, high=100.0,
                               doc="yaw_mode = 'velocity' holds the heading below this "
                                   "horizontal speed"),
}

TRAJECTORY_KINDS = {
    "hover": {"point_m": vec3(), "yaw_rad": Field("float", 0.0)},
    "circle": {
        "center_m": vec3(), "radius_m": Field("float", low=0.0, strict=True, high=POSITION_LIMIT_M),
        "frequency_hz": Field("float", low=0.0, strict=True, high=100.0),
        "yaw_rad": Field("float", 0.0),
    },
    "ellipse": {
        "center_m": vec3(), "cos_axis_m": vec3(), "sin_axis_m": vec3(),
        "frequency_hz": Field("float", low=0.0, strict=True, high=100.0),
        "yaw_rad": Field("float", 0.0),
    },
    "lemniscate": {
        "center_m": vec3(), "size_m": Field("float", low=0.0, strict=True, high=POSITION_LIMIT_M),
        "frequency_hz": Field("float", low=0.0, strict=True, high=100.0),
        "yaw_rad": Field("float", 0.0),
    },
    "waypoints": {
        "points_m": Field("any"),
        "durations_s": Field("floats", min_size=1, max_size=MAX_WAYPOINTS, low=0.0,
                             strict=True),
        "yaw_rad": Field("float", 0.0),
    },
    "helix": {
        "center_m": vec3(), "radius_m": Field("float", low=0.0, strict=True, high=POSITION_LIMIT_M),
        "frequency_hz": Field("float", low=0.0, strict=True, high=100.0),
        "climb_rate_m_s": Field("float", low=-100.0, high=100.0, doc="dz/dt, < 0 descends"),
        "yaw_rad": Field("float", 0.0),
    },
    "minimum_snap": {
        "points_m": Field("any", doc="len(durations_s) + 1 points of 3 finite numbers, m"),
        "durations_s": Field("floats", min_size=1, max_size=MAX_SNAP_SEGMENTS, low=1e-3,
                             high=86400.0, doc="segment durations, s (a dense solve: for "
                                               "longer paths use kind 'waypoints' or 'csv')"),
        "yaw_rad": Field("float", 0.0),
    },
    "csv": {
        "file": Field("str", doc="CSV of t [s], x, y, z [m][, yaw [rad]]; relative to the "
                                 "scenario file"),
        "time_offset_s": Field("float", 0.0, low=-1e9, high=1e9,
                               doc="the reference at time t is the file's at t + time_offset_s"),
        "yaw_rad": Field("float", None, doc="yaw without a yaw column (default 0)"),
    },
}

TARGET = Field("str", "force", choices=("force", "torque"))
WIND_LIMIT_M_S = 300.0  #: bound on every wind-speed number, m/s
DISTURBANCE_KINDS = {
    "sinusoid": {
        "target": TARGET, "amplitude": vec3(broadcast=True),
        "frequency_hz": vec3(broadcast=True, low=0.0), "phase_rad": vec3((0, 0, 0), broadcast=True),
    },
    "constant": {"target": TARGET, "value": vec3(broadcast=True)},
    "step": {"target": TARGET, "value": vec3(broadcast=True), "time_s": Field("float", low=0.0),
             "end_s": Field("float", None, low=0.0, strict=True,
                            doc="switch-off time, s (> time_s; default: stays on)")},
    "gusts": {
        "target": TARGET,
        "amplitude_N": Field("float", None, low=0.0, high=1e6,
                             doc="largest force, N (target = 'force': horizontal, world)"),
        "amplitude_Nm": Field("float", None, low=0.0, high=1e6,
                              doc="largest torque, N m (target = 'torque': 3-D, body)"),
        "mean_interval_s": Field("float", low=0.01, doc="mean time between gusts"),
        "duration_s": Field("floats", [0.5, 2.0], size=2, low=0.0, strict=True),
        "seed": Field("int", 0, low=0),
    },
    "wind": {  # air velocity, world; acts through the drag (psta.scenarios.disturbances)
        "mean_m_s": vec3(low=-WIND_LIMIT_M_S, high=WIND_LIMIT_M_S),
        "amplitude_m_s": vec3(broadcast=True, low=-WIND_LIMIT_M_S, high=WIND_LIMIT_M_S),
        "frequency_hz": vec3(broadcast=True, low=0.0, high=100.0),
        "phase_rad": vec3(broadcast=True),
        "turbulence": Field("str", "none", choices=("none", "dryden"),
                            doc="Dryden: MIL-F-8785C filters (psta.scenarios.turbulence)"),
        "sigma_m_s": vec3((1.0, 1.0, 0.5), low=0.0, high=100.0,
                          doc="turbulence intensities u (along the mean wind), v, w (vertical)"),
        "length_scale_m": vec3((200.0, 200.0, 50.0), low=0.1, high=1e4,
                               doc="Dryden scale lengths L_u, L_v, L_w"),
        "airspeed_m_s": Field("float", None, low=0.1, high=WIND_LIMIT_M_S,
                              doc="speed advecting the frozen turbulence (default: "
                                  "|mean_m_s|, at least 1 m/s)"),
        "seed": Field("int", 0, low=0),
    },
}


MANIPULATOR = {
    "timestep_s": Field("float", 0.001, low=0.0, strict=True, high=0.001,
                        doc="MuJoCo time step (<= 1 ms)"),
    "joint": Field("int", 2, low=1, high=6, doc="arm joint that moves (1 = base yaw)"),
    "amplitude_rad": Field("float", 0.5, low=0.0, high=1.5),
    "frequency_hz": Field("float", 0.5, low=0.0, high=20.0),
    "start_s": Field("float", 5.0, low=0.0, doc="when the joint starts moving"),
    "fade_s": Field("float", 1.0, low=0.0, doc="smooth fade-in of the amplitude"),
    "rotor_drag": Field("bool", False, doc="RotorS rotor drag and rolling moment"),
    "lock_arm": Field("bool", False, doc="hold every joint at its home angle"),
}

FAULTS = {
    "position_noise_m": Field("float", 0.0, low=0.0, high=10.0, doc="std dev per axis"),
    "velocity_noise_m_s": Field("float", 0.0, low=0.0, high=10.0),
    "attitude_noise_rad": Field("float", 0.0, low=0.0, high=1.0, doc="rotation vector std dev"),
    "rate_noise_rad_s": Field("float", 0.0, low=0.0, high=10.0),
    "accel_noise_m_s2": Field("float", 0.0, low=0.0, high=100.0,
                              doc="accelerometer (specific force) std dev per axis, body"),
    "accel_bias_m_s2": Field("floats", [0.0, 0.0, 0.0], size=3, broadcast=True, low=-50.0,
                             high=50.0, doc="constant accelerometer bias, body x, y, z"),
    "latency_steps": Field("int", 0, low=0, high=1000, doc="measurement delay, control steps"),
    "rotor_loss": {
        "time_s": Field("float", None, low=0.0),
        "rotor": Field("int", 0, low=0, high=MAX_ROTORS - 1,
                       doc="index in the vehicle's rotor order (hummingbird: +x, +y, -x, -y)"),
        "effectiveness": Field("float", 0.7, low=0.0, high=1.0),
    },
    "payload": {
        "time_s": Field("float", None, low=0.0),
        "mass_fraction": Field("float", 0.2, low=0.0, high=5.0),
    },
}
