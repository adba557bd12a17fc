"""Flight health: one definition of "the flight worked", and of actuator saturation.

Used by ``psta run`` (the summary line and ``metrics.json``), the batched
rollouts' streaming metrics, the sweeps and the benchmarks.

Statuses, the first that applies:

``diverged``
    the runner stopped the run: a non-finite state, or ``|p - p_d|`` beyond
    the scenario's ``abort_position_error_m`` (:func:`psta.sim.runner.run_status`);
``flipped``
    the tilt of body z from world z exceeded 90 deg at any time;
``tilt-exceeded``
    the tilt exceeded the scenario's ``tilt_bound_deg`` (default 80) at any time;
``lost-track``
    ``|p - p_d|`` exceeded the scenario's ``tracking_bound_m`` (default 1 m)
    inside the metrics window;
``ok``
    none of these.

Saturation (:func:`saturation`): a command counts as saturated when it lies
within ``SAT_TOLERANCE`` (0.5 %) of the limit that applies to it, or beyond:
the thrust within 0.5 % of ``T_max`` above, or of ``T_min`` below (a
controller that clips its own command just under the clamp is saturated
too); a moment axis within 0.5 % of its clamp; and with rotors, a command
the mixer cannot produce (a rotor's squared speed below 0.5 % of its range
or above 99.5 %) on every axis whose produced moment then misses the command
by more than 0.5 % of that axis' clamp (the thrust likewise).
"""

from __future__ import annotations

import math

import numpy as np

from psta.core.constants import DIVERGED_ERROR_M  # :func:`diverged`'s default bound, m

SAT_TOLERANCE = 0.005  #: share of a limit within which a command counts as saturated
STATUSES = ("ok", "lost-track", "tilt-exceeded", "flipped", "diverged")


def saturation(f_cmd, M_cmd, vehicle, xp=np):
    """``(thrust_sat, moment_sat)`` booleans of commands (module docstring).

    ``f_cmd`` (...,) N and ``M_cmd`` (..., 3) N m are the commanded thrust
    and moment; ``vehicle`` the true plant's
    :class:`~psta.vehicles.quadrotor.QuadParams`; ``xp`` is ``numpy`` or
    ``jax.numpy`` (the batched rollouts accumulate it inside the scan).
    """
    tmax, tmin = vehicle.thrust_max, vehicle.thrust_min
    tol_t = SAT_TOLERANCE * xp.abs(tmax)
    mmax = vehicle.moment_max
    f_sat = (f_cmd >= tmax - tol_t) | (f_cmd <= tmin + tol_t)
    m_sat = xp.abs(M_cmd) >= (1.0 - SAT_TOLERANCE) * mmax
    wrench = xp.concatenate([xp.asarray(f_cmd)[..., None], M_cmd], axis=-1)
    sq = xp.einsum("ij,...j->...i", vehicle.allocation_inv, wrench)
    top = vehicle.rotor_speed_max**2
    mixer = xp.any((sq <= SAT_TOLERANCE * top) | (sq >= (1.0 - SAT_TOLERANCE) * top), axis=-1)
    made = xp.einsum("ij,...j->...i", vehicle.allocation, xp.clip(sq, 0.0, top))
    missed_f = xp.abs(made[..., 0] - f_cmd) > tol_t
    missed_m = xp.abs(made[..., 1:] - M_cmd) > SAT_TOLERANCE * xp.where(
        xp.isfinite(mmax), mmax, xp.abs(made[..., 1:]) + 1.0)
    rotors = vehicle.rotors > 0.5
    f_sat = f_sat | (rotors & mixer & missed_f)
    m_sat = m_sat | (rotors & mixer[..., None] & missed_m)
    return f_sat, m_sat


def classify(finite: bool, pos_max_m: float, tilt_max_run_deg: float, tracking_bound_m: float,
             tilt_bound_deg: float, abort_m: float = float("inf")) -> str:
    """The status of the module docstring from a run's numbers (the one definition).

    ``finite``: the run kept a finite state to its end (the runner did not
    stop it); ``pos_max_m``: the window's maximum of ``|p - p_d|``;
    ``tilt_max_run_deg``: the largest tilt over the whole run; ``abort_m``: a
    window maximum beyond it counts as diverged (the sweeps' ``diverged_error_m``).
    """
    if not finite or not np.isfinite(pos_max_m) or pos_max_m > abort_m:
        return "diverged"
    if tilt_max_run_deg > 90.0:
        return "flipped"
    if tilt_max_run_deg > tilt_bound_deg:
        return "tilt-exceeded"
    if pos_max_m > tracking_bound_m:
        return "lost-track"
    return "ok"


def tilt_deg(R) -> np.ndarray:
    """Tilt of body z from world z, deg, of body -> world rotations (..., 3, 3)."""
    return np.degrees(np.arccos(np.clip(np.asarray(R)[..., 2, 2], -1.0, 1.0)))


def flight_status(run: dict, log, window, tracking_bound_m: float,
                  tilt_bound_deg: float) -> dict:
    """``{"status", "reason"}`` of one logged run (module docstring, :func:`classify`).

    ``run`` is :func:`psta.sim.runner.run_status` of ``log``.
    """
    if run["status"] != "ok":
        return {"status": "diverged", "reason": run["reason"]}
    tilt = tilt_deg(log.R)
    i = int(np.argmax(tilt))
    t = np.asarray(log.t)
    m = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    err = np.linalg.norm(np.asarray(log.p)[m] - np.asarray(log.ref_p)[m], axis=1)
    j = int(np.argmax(err)) if err.size else 0
    pos_max = float(err[j]) if err.size else 0.0
    status = classify(True, pos_max, float(tilt[i]), tracking_bound_m, tilt_bound_deg)
    reason = {
        "ok": "",
        "flipped": f"tilt {tilt[i]:.0f} deg at t = {t[i]:.2f} s",
        "tilt-exceeded": f"tilt {tilt[i]:.0f} deg > {tilt_bound_deg:g} deg at t = {t[i]:.2f} s",
        "lost-track": f"|p - p_d| = {pos_max:.3g} m > {tracking_bound_m:g} m at "
                      f"t = {t[m][j] if err.size else 0.0:.2f} s",
        "diverged": "non-finite error",
    }[status]
    return {"status": status, "reason": reason}


def diverged(m: dict, limit_m: float = DIVERGED_ERROR_M) -> bool:
    """Whether a run was stopped by the runner (``status`` not ``"ok"``) or its window
    maximum of ``|p - p_d|`` is not finite or above ``limit_m``."""
    if m.get("status", "ok") != "ok":
        return True
    return not (math.isfinite(m["pos_max_m"]) and m["pos_max_m"] <= limit_m)
