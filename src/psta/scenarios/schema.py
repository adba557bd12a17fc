"""The scenario file format (TOML), as :mod:`psta.schema` schemas.

Units are in the key names (``_s``, ``_m``, ``_hz``, ``_rad``, ``_N``...).
Frames: world z up; forces in the world frame, torques in the body frame.
See ``src/psta/scenarios/data/paper-circle.toml`` for a commented example.
"""

from __future__ import annotations

from psta.controllers.design import LATENCY_BUDGET_S
from psta.schema import Field
from psta.vehicles.presets import PRESETS

POSITION_LIMIT_M = 1.0e4  #: bound on every position-like number of a scenario, m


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
    "preset": Field("str", choices=PRESETS),
    "mass_kg": Field("float", None, low=1e-4, high=1e4, doc="kg"),
    "inertia_kgm2": vec3(None, low=1e-12, high=1e6),
    "drag_Ns_per_m": Field("float", None, low=0.0, high=1e4),
    "thrust_min_N": Field("float", None, low=-1e7, high=1e7),
    "thrust_max_N": Field("float", None, low=0.0, strict=True, high=1e7),
    "moment_max_Nm": Field("float", None, low=0.0, strict=True, high=1e6),
    "gravity_m_s2": Field("float", 9.81, low=0.0, strict=True, high=100.0),
    "model_mass_kg": Field("float", None, low=1e-4, high=1e4,
                           doc="mass the controllers assume (default: the plant's)"),
    "model_inertia_kgm2": vec3(None, low=1e-12, high=1e6,
                               doc="principal inertia the controllers assume (default: plant's)"),
}

INITIAL = {
    "position_m": vec3(),
    "velocity_m_s": vec3(),
    "rpy_rad": vec3(),
    "angular_velocity_rad_s": vec3(),
}

START = {
    "hover_s": Field("float", 0.0, low=0.0),
    "ramp_s": Field("float", 0.0, low=0.0),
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
        "durations_s": Field("floats", min_size=1, low=0.0, strict=True),
        "yaw_rad": Field("float", 0.0),
    },
}

TARGET = Field("str", "force", choices=("force", "torque"))
DISTURBANCE_KINDS = {
    "sinusoid": {
        "target": TARGET, "amplitude": vec3(broadcast=True),
        "frequency_hz": vec3(broadcast=True, low=0.0), "phase_rad": vec3((0, 0, 0), broadcast=True),
    },
    "constant": {"target": TARGET, "value": vec3(broadcast=True)},
    "step": {"target": TARGET, "value": vec3(broadcast=True), "time_s": Field("float", low=0.0)},
    "gusts": {
        "amplitude_N": Field("float", low=0.0, high=1e6),
        "mean_interval_s": Field("float", low=0.01, doc="mean time between gusts"),
        "duration_s": Field("floats", [0.5, 2.0], size=2, low=0.0, strict=True),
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
    "latency_steps": Field("int", 0, low=0, high=1000, doc="measurement delay, control steps"),
    "rotor_loss": {
        "time_s": Field("float", None, low=0.0),
        "rotor": Field("int", 0, low=0, high=3, doc="RotorS order: +x, +y, -x, -y"),
        "effectiveness": Field("float", 0.7, low=0.0, high=1.0),
    },
    "payload": {
        "time_s": Field("float", None, low=0.0),
        "mass_fraction": Field("float", 0.2, low=0.0, high=5.0),
    },
}
