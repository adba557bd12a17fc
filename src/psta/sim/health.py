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

import numpy as np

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


def flight_status(run: dict, log, window, tracking_bound_m: float,
                  tilt_bound_deg: float) -> dict:
    """``{"status", "reason"}`` of one run (module docstring).

    ``run`` is :func:`psta.sim.runner.run_status` of ``log``.
    """
    if run["status"] != "ok":
        return {"status": "diverged", "reason": run["reason"]}
    tilt = np.degrees(np.arccos(np.clip(np.asarray(log.R)[:, 2, 2], -1.0, 1.0)))
    i = int(np.argmax(tilt))
    if tilt[i] > 90.0:
        return {"status": "flipped", "reason": f"tilt {tilt[i]:.0f} deg at t = {log.t[i]:.2f} s"}
    if tilt[i] > tilt_bound_deg:
        return {"status": "tilt-exceeded",
                "reason": f"tilt {tilt[i]:.0f} deg > {tilt_bound_deg:g} deg at "
                          f"t = {log.t[i]:.2f} s"}
    t = np.asarray(log.t)
    m = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    if m.any():
        err = np.linalg.norm(np.asarray(log.p)[m] - np.asarray(log.ref_p)[m], axis=1)
        j = int(np.argmax(err))
        if err[j] > tracking_bound_m:
            return {"status": "lost-track",
                    "reason": f"|p - p_d| = {err[j]:.3g} m > {tracking_bound_m:g} m at "
                              f"t = {t[m][j]:.2f} s"}
    return {"status": "ok", "reason": ""}
