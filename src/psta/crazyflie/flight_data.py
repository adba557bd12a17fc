"""Check the Crazyflie plant against the firmware's real flight log (``tools/param_est``).

``data_1901.csv`` (firmware PR #483, INDI work): 500 Hz samples of the PID
controller's log group ``controller``: body rates ``r_roll``, ``r_pitch``
(legacy sign: ``-omega_y``), ``r_yaw`` in rad/s, the legacy commands
``cmd_thrust`` (motor units) and ``cmd_roll/pitch/yaw`` (int16, ``cmd_yaw``
after the PID's sign flip, as the power distribution receives it) and
``accelz`` (the accelerometer's body z, g).

Prediction from the plant's parameters (:mod:`psta.crazyflie.params`): the
firmware's legacy power distribution (``m1 = T - r/2 + p/2 + y``, ...,
``power_distribution_quadrotor.c``, clipped to ``[0, 65535]``), the thrust
``f_i = THRUST_MAX u_i / 65535``, a first-order motor lag ``tau``, the wrench
of the motor geometry, then

.. math::

    \\dot\\omega = J^{-1}(M - \\omega \\times J \\omega), \\qquad a_z = T / m .

Measured angular acceleration: the gyro rates differentiated; measurement and
prediction go through the same zero-phase band-pass (Butterworth, 4th order:
low-pass at ``band_hz[1]``, minus the low-pass at ``band_hz[0]``).  The
slow part is left out because the log is closed loop: a trim moment the plant
does not model (centre-of-mass offset, motor mismatch, growing with thrust)
is what the slow part of the commands cancels, so it shows in the prediction
and not in the measurement.  Scored over the airborne samples
(``cmd_thrust`` above 30000) away from the log's gaps; :func:`score` also gives
the least-squares gain measured / predicted, the model's error in control effectiveness, and
:func:`fit_lag` the motor time constant that fits best.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from psta.crazyflie import params as cf
from psta.crazyflie.interface import MOTORS_TO_WRENCH

SAMPLE_S = 0.002  #: the log's period, s (500 Hz)
AIRBORNE_THRUST = 30000.0  #: ``cmd_thrust`` above which the vehicle is taken to fly


GAP_MARGIN_S = 0.02  #: samples this close to a gap in the log are not scored, s


class FlightLog(NamedTuple):
    """The log on a uniform 2 ms grid (linear interpolation over its gaps)."""

    t: np.ndarray  #: (n,) s
    w: np.ndarray  #: (n, 3) body rates, rad/s, FLU
    commands: np.ndarray  #: (n, 4) legacy thrust, roll, pitch, yaw (firmware units)
    accel_z: np.ndarray  #: (n,) accelerometer body z, m/s^2
    valid: np.ndarray  #: (n,) bool: at least GAP_MARGIN_S from a gap of the original log


class AxisFit(NamedTuple):
    r2: float  #: 1 - SS_res / SS_tot of the deviations from the mean
    rms: float  #: RMS of the residual deviations (rad/s^2 or m/s^2)
    gain: float  #: least-squares measured / predicted (1: the model's effectiveness)
    r2_gain: float  #: R^2 with that gain


def data_file() -> Path:
    from psta.crazyflie.firmware import source_tree

    return source_tree() / "tools" / "param_est" / "data_1901.csv"


def load(path: Path | None = None) -> FlightLog:
    """The flight log in psta's units and frames (module docstring).

    The log skips samples in places (227 gaps of 4 to 36 ms, 1.2 s in all): it is resampled
    onto the uniform grid, and samples near a gap are marked not ``valid``.
    """
    d = np.genfromtxt(path or data_file(), delimiter=",", names=True)
    col = {n.removeprefix("controller"): d[n] for n in d.dtype.names}
    t0 = (d["tick"] - d["tick"][0]) / 1000.0
    t = np.arange(0.0, t0[-1] + 0.5 * SAMPLE_S, SAMPLE_S)

    def on_grid(x):
        return np.interp(t, t0, x)

    w = np.stack([on_grid(col["r_roll"]), -on_grid(col["r_pitch"]), on_grid(col["r_yaw"])], 1)
    cmd = np.stack([on_grid(col[k]) for k in ("cmd_thrust", "cmd_roll", "cmd_pitch",
                                              "cmd_yaw")], 1)
    gaps = t0[1:][np.diff(t0) > 1.5 * SAMPLE_S]
    near = np.zeros(len(t), bool)
    for g in gaps:
        near |= np.abs(t - g) < GAP_MARGIN_S + (g - t0[t0 < g][-1])
    return FlightLog(t, w, cmd, on_grid(col["accelz"]) * 9.81, ~near)


def motor_commands(commands: np.ndarray) -> np.ndarray:
    """The firmware's legacy power distribution of ``(thrust, roll, pitch, yaw)``, M1..M4."""
    T, r, p, y = commands.T
    r, p = np.trunc(r / 2.0), np.trunc(p / 2.0)  # int16 r = roll / 2.0f
    m = np.stack([T - r + p + y, T - r - p - y, T + r - p + y, T + r + p - y], 1)
    return np.clip(m, 0.0, cf.PWM_MAX)


def _lag(x: np.ndarray, tau: float) -> np.ndarray:
    from scipy.signal import lfilter

    a = -np.expm1(-SAMPLE_S / tau)
    return lfilter([a], [1.0, a - 1.0], x, axis=0)


def _lowpass(x: np.ndarray, cutoff_hz: float) -> np.ndarray:
    from scipy.signal import butter, filtfilt

    b, a = butter(4, cutoff_hz / (0.5 / SAMPLE_S))
    return filtfilt(b, a, x, axis=0)


def _bandpass(x: np.ndarray, band_hz: tuple) -> np.ndarray:
    return _lowpass(x, band_hz[1]) - _lowpass(x, band_hz[0])


def accelerations(log: FlightLog, tau: float, J=cf.INERTIA_KGM2, mass: float = cf.MASS_KG,
                  band_hz: tuple = (1.0, 20.0)) -> tuple:
    """``(predicted, measured)``: (n, 4) angular accelerations (rad/s^2) and a_z (m/s^2),
    band-passed (module docstring)."""
    J = np.asarray(J, float)
    f = _lag(cf.THRUST_MAX_N * motor_commands(log.commands) / cf.PWM_MAX, tau)
    wrench = f @ MOTORS_TO_WRENCH.T
    w = _lowpass(log.w, band_hz[1])
    pred = np.column_stack([(wrench[:, 1:] - np.cross(w, w * J)) / J, wrench[:, 0] / mass])
    meas = np.column_stack([np.gradient(log.w, SAMPLE_S, axis=0), log.accel_z])
    return _bandpass(pred, band_hz), _bandpass(meas, band_hz)


def score(pred: np.ndarray, meas: np.ndarray) -> AxisFit:
    """:class:`AxisFit` of one axis (deviations from the means)."""
    p, m = pred - pred.mean(), meas - meas.mean()
    ss = float(m @ m)
    gain = float(p @ m) / float(p @ p)
    return AxisFit(1.0 - float((m - p) @ (m - p)) / ss, float(np.sqrt(np.mean((m - p) ** 2))),
                   gain, 1.0 - float((m - gain * p) @ (m - gain * p)) / ss)


def check(log: FlightLog, tau: float, **kw) -> list[AxisFit]:
    """The fit of roll, pitch, yaw and vertical accelerations over the airborne samples."""
    pred, meas = accelerations(log, tau, **kw)
    air = (log.commands[:, 0] > AIRBORNE_THRUST) & log.valid
    return [score(pred[air, i], meas[air, i]) for i in range(4)]


LAG_GRID_S = np.arange(0.02, 0.1505, 0.005)  #: motor time constants fit_lag tries, s


def fit_lag(log: FlightLog, taus=LAG_GRID_S, **kw) -> float:
    """The motor time constant (s) that maximises the mean roll and pitch R^2."""
    best = [np.mean([a.r2 for a in check(log, tau, **kw)[:2]]) for tau in taus]
    return float(taus[int(np.argmax(best))])
