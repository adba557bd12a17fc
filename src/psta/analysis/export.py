"""Trajectory files: CSV (every logged signal) and TUM (what ``evo`` reads).

TUM format: one line per pose, ``timestamp tx ty tz qx qy qz qw`` (seconds,
metres, unit quaternion body -> world), space separated.
"""

from __future__ import annotations

import numpy as np

from psta.atomic import atomic_path
from psta.geometry import so3
from psta.sim.runner import RunLog

CSV_COLUMNS = (
    "t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "qw", "qx", "qy", "qz",
    "roll_rad", "pitch_rad", "yaw_rad", "wx_rad_s", "wy_rad_s", "wz_rad_s",
    "x_ref_m", "y_ref_m", "z_ref_m", "yaw_ref_rad", "thrust_cmd_N", "mx_cmd_Nm", "my_cmd_Nm",
    "mz_cmd_Nm", "thrust_N", "mx_Nm", "my_Nm", "mz_Nm", "flags",
)


def log_table(log: RunLog) -> np.ndarray:
    """The CSV columns of :data:`CSV_COLUMNS` as one ``(n, 30)`` array.

    ``flags`` is :data:`psta.sim.runner.FLAG_HELD` (1: the controller repeated
    its last command), ``FLAG_NONFINITE`` (2) or ``FLAG_ERROR`` (4: the run
    stopped here), summed.
    """
    q = so3.to_quaternion(np.asarray(log.R), xp=np)
    rpy = so3.to_euler_zyx(np.asarray(log.R), xp=np)
    return np.column_stack([
        log.t, log.p, log.v, q, rpy, log.w, log.ref_p, log.ref_yaw, log.cmd_thrust,
        log.cmd_moment, log.thrust, log.moment, log.flags,
    ])


def write_csv(path, log: RunLog) -> None:
    """Atomically write the run as CSV with a header of named, unit-suffixed columns."""
    with atomic_path(path) as tmp:
        np.savetxt(tmp, log_table(log), delimiter=",", header=",".join(CSV_COLUMNS),
                   comments="", fmt="%.10g")


def write_tum(path, t, p, R) -> None:
    """Atomically write poses in the TUM format."""
    q = so3.to_quaternion(np.asarray(R), xp=np)  # w, x, y, z
    rows = np.column_stack([t, p, q[:, 1:], q[:, :1]])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, rows, fmt="%.9f")


def reference_rotations(yaw) -> np.ndarray:
    """Yaw-only rotations for the reference poses (the reference has no roll/pitch)."""
    yaw = np.asarray(yaw)
    return so3.from_euler_zyx(np.stack([0 * yaw, 0 * yaw, yaw], -1), xp=np)
