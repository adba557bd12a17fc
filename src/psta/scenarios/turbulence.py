"""Dryden turbulence as a seeded, precomputed wind-velocity table (world frame, m/s).

Form: the continuous Dryden shaping filters of MIL-F-8785C (also in
MIL-HDBK-1797), with intensities ``sigma`` (m/s), scale lengths ``L`` (m)
and the airspeed ``V`` (m/s) that carries the frozen turbulence past the
vehicle (Taylor's hypothesis, spatial frequency ``Omega = omega / V``):

.. math::

    H_u(s) = \\sigma_u \\sqrt{\\frac{2 L_u}{\\pi V}} \\frac{1}{1 + \\frac{L_u}{V} s},
    \\qquad
    H_{v,w}(s) = \\sigma \\sqrt{\\frac{L}{\\pi V}}
    \\frac{1 + \\sqrt{3} \\frac{L}{V} s}{\\left(1 + \\frac{L}{V} s\\right)^2}.

PSD convention: MIL-F-8785C's ``Phi(omega) = |H(j omega)|^2`` is one-sided
in ``omega`` (rad/s), ``sigma^2 = int_0^inf Phi(omega) d omega``, i.e. the
filters are driven by white noise of two-sided intensity ``pi``
(``E[n(t) n(t')] = pi delta(t - t')``).  With that input each component has
variance exactly ``sigma^2``: for ``u`` a first-order (Ornstein-Uhlenbeck)
process with correlation ``exp(-|tau| V / L_u)``; for ``v`` and ``w`` the
stationary covariance of the filter's state gives ``C P C^T = sigma^2``
(:func:`stationary_covariance`; ``tests/test_wind_gusts.py`` checks both
this identity and the sample standard deviations of long series).

Axes: ``u`` along the horizontal direction of the mean wind (world ``x``
when the horizontal mean is zero), ``v`` horizontal and perpendicular to it
(``e_v = e_z x e_u``), ``w`` along world ``z`` (up; the sign convention of a
zero-mean symmetric process does not matter).

Discretisation: exact (zero-order-hold-free) discretisation of the linear
stochastic filters on a uniform grid of step ``h``: ``x_{k+1} = Phi x_k +
e_k`` with ``Phi = exp(A h)`` and ``e_k ~ N(0, Q_d)``, ``Q_d = int_0^h
exp(A s) q B B^T exp(A^T s) ds`` in closed form (lower incomplete gamma
functions, accurate for small ``h``); the first sample is drawn from the
stationary distribution, so the series is stationary from ``t = 0``.
``h = min(0.01 s, min_i(L_i / V) / 20)`` (100 Hz, finer for short time
scales).  The noise is ``numpy``'s PCG64 seeded with the term's ``seed``;
grid sample ``k`` uses the ``k``-th row of a ``(n, 3, 2)`` standard-normal
draw, so a longer run extends the same series.
"""

from __future__ import annotations

import math

import numpy as np

GRID_STEP_S = 0.01  #: largest grid step of the turbulence table, s (100 Hz)
STEPS_PER_TIME_SCALE = 20  #: grid steps per shortest time scale L / V at least
MIN_AIRSPEED_M_S = 1.0  #: the default airspeed is |mean wind| but at least this, m/s
MAX_SAMPLES = 10_000_000  #: grid samples a scenario's turbulence table may have


def airspeed(term: dict) -> float:
    """``V`` of a ``wind`` term, m/s: ``airspeed_m_s`` or ``max(|mean_m_s|, 1 m/s)``."""
    if term.get("airspeed_m_s") is not None:
        return float(term["airspeed_m_s"])
    return max(float(np.linalg.norm(term["mean_m_s"])), MIN_AIRSPEED_M_S)


def axes(mean_m_s) -> np.ndarray:
    """``(3, 3)`` matrix whose columns are ``e_u, e_v, e_w`` in world axes (module docstring)."""
    mean = np.asarray(mean_m_s, dtype=float)
    horizontal = math.hypot(mean[0], mean[1])
    psi = math.atan2(mean[1], mean[0]) if horizontal > 0.0 else 0.0
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def grid_step(term: dict) -> float:
    """Grid step ``h`` of a ``wind`` term's table, s: ``min(0.01, min(L) / V / 20)``."""
    tau_min = min(term["length_scale_m"]) / airspeed(term)
    return min(GRID_STEP_S, tau_min / STEPS_PER_TIME_SCALE)


def n_samples(duration_s: float, step_s: float) -> int:
    """Grid samples covering ``[0, duration_s]`` with step ``step_s`` (at least 2)."""
    return max(int(math.ceil(duration_s / step_s - 1e-9)) + 1, 2)


def stationary_covariance(tau_s: float) -> np.ndarray:
    """Stationary covariance ``P`` of the second-order filter's state (input intensity pi).

    State ``z = (z_1, z_2)`` with ``tau z_1' = -z_1 + n`` and ``tau z_2' = -z_2 + z_1``,
    so that ``(1 + sqrt(3) tau s) / (1 + tau s)^2 n = sqrt(3) z_1 + (1 - sqrt(3)) z_2``.

    .. math::

        A P + P A^T + \\pi B B^T = 0 \\;\\Rightarrow\\;
        P = \\frac{\\pi}{2 \\tau} \\begin{pmatrix} 1 & 1/2 \\\\ 1/2 & 1/2 \\end{pmatrix}.
    """
    return math.pi / (2.0 * tau_s) * np.array([[1.0, 0.5], [0.5, 0.5]])


def second_order_step(tau_s: float, step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Q_d)`` of the second-order filter over one step ``h`` (input intensity pi).

    With ``X = h / tau``, ``rho = exp(-X)``:

    .. math::

        \\Phi = \\rho \\begin{pmatrix} 1 & 0 \\\\ X & 1 \\end{pmatrix}, \\qquad
        Q_d = \\frac{\\pi}{\\tau} \\begin{pmatrix} J_0 & J_1 \\\\ J_1 & J_2 \\end{pmatrix},
        \\quad J_n = \\int_0^X x^n e^{-2x} dx = \\frac{n!}{2^{n+1}} P(n + 1, 2X)

    (``P`` the regularised lower incomplete gamma function).
    """
    x = step_s / tau_s
    rho = math.exp(-x)
    phi = rho * np.array([[1.0, 0.0], [x, 1.0]])
    from scipy.special import gammainc  # on first use, as in _recursion

    j = [math.factorial(n) / 2.0 ** (n + 1) * float(gammainc(n + 1, 2.0 * x)) for n in range(3)]
    q_d = math.pi / tau_s * np.array([[j[0], j[1]], [j[1], j[2]]])
    return phi, q_d


def _recursion(rho: float, e: np.ndarray) -> np.ndarray:
    """``y_k = rho y_{k-1} + e_k`` from ``y_{-1} = 0`` (scipy's ``lfilter``, imported on first
    use: scipy.signal costs every scenario's load about a second)."""
    from scipy.signal import lfilter

    return lfilter([1.0], [1.0, -rho], e)


def first_order_series(sigma: float, tau_s: float, step_s: float, xi: np.ndarray) -> np.ndarray:
    """Exact samples of the ``u`` filter: ``x_0 = sigma xi_0``,
    ``x_k = rho x_{k-1} + sigma sqrt(1 - rho^2) xi_k``, ``rho = exp(-h / tau)``."""
    rho = math.exp(-step_s / tau_s)
    e = sigma * math.sqrt(-math.expm1(-2.0 * step_s / tau_s)) * xi
    e[0] = sigma * xi[0]
    return _recursion(rho, e)


def second_order_series(sigma: float, tau_s: float, step_s: float, xi: np.ndarray) -> np.ndarray:
    """Exact samples of the ``v`` / ``w`` filter from standard normals ``xi`` ``(n, 2)``.

    ``z_0 ~ N(0, P)``, ``z_k = Phi z_{k-1} + e_k``, ``e_k ~ N(0, Q_d)``; the
    output is ``sigma sqrt(tau / pi) (sqrt(3) z_1 + (1 - sqrt(3)) z_2)``.
    """
    phi, q_d = second_order_step(tau_s, step_s)
    rho, x = phi[0, 0], step_s / tau_s
    e = xi @ np.linalg.cholesky(q_d).T
    e[0] = np.linalg.cholesky(stationary_covariance(tau_s)) @ xi[0]
    z1 = _recursion(rho, e[:, 0])
    u2 = e[:, 1].copy()
    u2[1:] += rho * x * z1[:-1]
    z2 = _recursion(rho, u2)
    gain = sigma * math.sqrt(tau_s / math.pi)
    return gain * (math.sqrt(3.0) * z1 + (1.0 - math.sqrt(3.0)) * z2)


def dryden_table(term: dict, n: int, step_s: float) -> np.ndarray:
    """Turbulence of one ``wind`` term on the grid ``k h``, ``k < n``: ``(n, 3)`` m/s, world.

    ``term`` needs ``sigma_m_s``, ``length_scale_m`` (u, v, w), ``mean_m_s``,
    ``airspeed_m_s`` (or None) and ``seed`` (module docstring).
    """
    V = airspeed(term)
    sigma, length = term["sigma_m_s"], term["length_scale_m"]
    xi = np.random.default_rng(term["seed"]).standard_normal((n, 3, 2))
    uvw = np.empty((n, 3))
    uvw[:, 0] = first_order_series(sigma[0], length[0] / V, step_s, xi[:, 0, 0].copy())
    for c in (1, 2):
        uvw[:, c] = second_order_series(sigma[c], length[c] / V, step_s, xi[:, c, :])
    return uvw @ axes(term["mean_m_s"]).T
