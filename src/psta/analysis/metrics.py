"""Tracking and control-effort metrics over a time window.

Definitions (window ``[t0, t1]``, samples ``t_k`` inside it, ``T = t1 - t0``):

``pos_rmse_m``, ``pos_max_m``
    RMS and maximum of ``|p - p_d|`` (the paper's Fig. 11 quantity).
``pos_rmse_xyz_m``
    RMS error per world axis.
``yaw_rmse_rad``
    RMS of the wrapped yaw error.
``tv_thrust_N_per_s``
    total variation of the commanded thrust, ``sum |f_k - f_{k-1}| / T``.
``tv_moment_Nm_per_s``
    total variation of the commanded moment, ``sum ||M_k - M_{k-1}||_1 / T``.
``thrust_saturated_fraction``
    fraction of steps whose commanded thrust is saturated: within 0.5 % of
    the vehicle's thrust limits or beyond, or (rotors) not producible by the
    mixer (:func:`psta.sim.health.saturation`).
``moment_saturated_fraction``, ``moment_saturated_fraction_xyz``
    fraction of steps with any body axis' commanded moment saturated in the
    same sense, and per body axis.
``tilt_max_deg``
    largest tilt of body z from world z in the window.

Over the whole run (:func:`run_tilt_metrics`; what the run's status is about,
:func:`psta.sim.health.flight_status`):

``run_tilt_max_deg``, ``run_tilt_max_t_s``
    largest tilt of the run, and when it occurred (NaN when no sample is finite).
"""

from __future__ import annotations

import numpy as np

from psta.geometry.so3 import to_euler_zyx, wrap_angle
from psta.sim.health import saturation, tilt_deg
from psta.sim.runner import RunLog
from psta.vehicles.quadrotor import QuadParams


def as_numpy_params(vehicle: QuadParams) -> QuadParams:
    """The vehicle's parameters as NumPy arrays (for :func:`psta.sim.health.saturation`)."""
    return QuadParams(*(np.asarray(x, dtype=float) for x in vehicle))


def window_mask(t, window) -> np.ndarray:
    return (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)


def tracking_metrics(log: RunLog, vehicle: QuadParams, window) -> dict:
    """The metrics of the module docstring, as plain floats."""
    m = window_mask(log.t, window)
    if m.sum() < 2:
        raise ValueError(f"metrics window {window} holds fewer than two samples")
    T = float(window[1] - window[0])
    err = log.p[m] - log.ref_p[m]
    enorm = np.linalg.norm(err, axis=1)
    yaw_err = wrap_angle(to_euler_zyx(log.R[m], xp=np)[:, 2] - log.ref_yaw[m], xp=np)
    thrust, moment = log.cmd_thrust[m], log.cmd_moment[m]
    f_sat, m_sat = saturation(thrust, moment, as_numpy_params(vehicle))
    tilt = tilt_deg(log.R[m])
    return {
        "pos_rmse_m": float(np.sqrt(np.mean(enorm**2))),
        "pos_max_m": float(enorm.max()),
        "pos_rmse_xyz_m": np.sqrt(np.mean(err**2, axis=0)).tolist(),
        "yaw_rmse_rad": float(np.sqrt(np.mean(yaw_err**2))),
        "tv_thrust_N_per_s": float(np.abs(np.diff(thrust)).sum() / T),
        "tv_moment_Nm_per_s": float(np.abs(np.diff(moment, axis=0)).sum() / T),
        "thrust_saturated_fraction": float(np.mean(f_sat)),
        "moment_saturated_fraction": float(np.mean(np.any(m_sat, axis=1))),
        "moment_saturated_fraction_xyz": np.mean(m_sat, axis=0).tolist(),
        "tilt_max_deg": float(tilt.max()),
    }


def run_tilt_metrics(log: RunLog) -> dict:
    """``run_tilt_max_deg`` and ``run_tilt_max_t_s`` over every sample (module docstring)."""
    tilt = tilt_deg(log.R)
    if not np.any(np.isfinite(tilt)):
        return {"run_tilt_max_deg": float("nan"), "run_tilt_max_t_s": float("nan")}
    i = int(np.nanargmax(tilt))
    return {"run_tilt_max_deg": float(tilt[i]), "run_tilt_max_t_s": float(log.t[i])}
