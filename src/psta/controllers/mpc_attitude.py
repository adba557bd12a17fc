"""The MPC's inner attitude PID (mav_lowlevel_attitude_controller), numpy on the host.

Part of the mav_control_rw baseline (:mod:`psta.controllers.mpc`, whose docstring
has the sources, the frames and the deviations from the original code).  Not the
attitude loop of :mod:`psta.controllers.pid` (PX4's rotation-error P and body-rate
PID): this one is a PD on ZYX Euler-angle errors with a summed error and a yaw-rate P.

**Inner attitude PID** (``mav_lowlevel_attitude_controller``): its output is an
angular acceleration, rad/s^2 (the original multiplies it by the inertia and
subtracts ``J^{-1}(omega x J omega)`` before its rotor allocation):

.. math::

    \\alpha = \\begin{bmatrix}
      60 e_\\phi - 25 p + 1.0 \\Sigma e_\\phi \\\\
      60 e_\\theta - 22 q + 1.0 \\Sigma e_\\theta \\\\
      1.0 (r_c - r) \\end{bmatrix}, \\quad
    |\\Sigma e| \\le 0.6, \\qquad
    M_u = J \\alpha - \\omega \\times J \\omega

(``gyroscopic = "original"``; ``"compensate"`` adds it, the sign that cancels
the gyroscopic torque; ``"none"`` drops it).  ``e = (phi_c, theta_c) - (phi,
theta)``; ``p, q, r`` body rates.  The original sums the error once per call of
its odometry-rate loop (100 Hz); we add ``e dt / 0.01 s`` so the integral gain
is the same at any control rate.  The moment goes to our plant's ``Wrench``
directly (on the rotor plant, its inverse allocation plays the part of the
original's ``allocation^+ K^{-1} I`` map).
"""

from __future__ import annotations

import numpy as np

PID_REFERENCE_PERIOD_S = 0.01  #: the period the published PID sums its error at


def attitude_pid(gains: dict, att_int, e_att, w, yaw_rate_c: float, dt: float, J,
                 gyro_sign: float):
    """One step of the attitude PID: the new error sums and the moment (module docstring).

    Parameters
    ----------
    gains : dict
        The resolved ``attitude_pid`` gains (:data:`psta.controllers.mpc.PID_SCHEMA`).
    att_int : (2,) ndarray
        Roll and pitch error sums, rad.
    e_att : (2,) ndarray
        Roll and pitch errors ``(phi_c - phi, theta_c - theta)``, rad.
    w : (3,) ndarray
        Body rates ``(p, q, r)``, rad/s.
    yaw_rate_c : float
        Commanded yaw rate, rad/s.
    dt : float
        Control period, s.
    J : (3, 3) ndarray
        Inertia of the moment, kg m^2.
    gyro_sign : float
        -1 (original), +1 (compensate) or 0 (none): the sign of ``omega x J omega``.

    Returns
    -------
    att_int : (2,) ndarray
        The error sums after this step, rad (clamped to ``max_integrator_error``).
    moment : (3,) ndarray
        ``M_u``, N m, body frame.
    """
    lim = gains["max_integrator_error"]
    att_int = np.clip(att_int + e_att * (dt / PID_REFERENCE_PERIOD_S), -lim, lim)
    alpha = np.array([
        gains["roll_gain"] * e_att[0] - gains["p_gain"] * w[0]
        + gains["roll_int_gain"] * att_int[0],
        gains["pitch_gain"] * e_att[1] - gains["q_gain"] * w[1]
        + gains["pitch_int_gain"] * att_int[1],
        gains["r_gain"] * (yaw_rate_c - w[2]),
    ])
    return att_int, J @ alpha + gyro_sign * np.cross(w, J @ w)
