"""Reference trajectories with analytic derivatives (world frame, z up).

Each trajectory is a pure function ``t -> Reference`` (position, velocity,
acceleration, jerk, yaw, yaw rate), built from validated parameters by the
scenario loader (:mod:`psta.scenarios.loader`).  A start-up :func:`time_warp`
(hover, then a smooth ramp of the trajectory's clock) composes with any of them
by the chain rule.

Kinds:

``hover``       ``p = point``.
``circle``      ``p = c + r (cos wt, sin wt, 0)``, ``w = 2 pi f`` (paper Section IV).
``ellipse``     ``p = c + A cos(wt) + B sin(wt)`` with vectors ``A``, ``B``
                (the paper's Section V ellipse is ``c = (0, 1, 1.6)``,
                ``A = (-1.5, 0, 0)``, ``B = (0, -1.5, -0.6)``).
``lemniscate``  Gerono: ``p = c + (a sin wt, a sin wt cos wt, 0)``.
``waypoints``   minimum-jerk quintic segments through the points, at rest at
                each point, for the given segment durations; holds the last.
``helix``       the circle climbing at a constant rate (:func:`helix`).
``minimum_snap`` degree-7 segments through the points, at rest at the ends,
                C6 at interior points (:mod:`psta.scenarios.minimum_snap`); holds
                the last.
``csv``         an interpolating spline through a file's samples (:func:`sampled`;
                the file reader is :mod:`psta.scenarios.trajectory_file`); C4 from
                6 samples on.

``minimum_snap`` and ``csv`` share one evaluator of piecewise polynomials
(:mod:`psta.scenarios.piecewise`).  Yaw profiles for any kind: the kind's own
yaw, or those of :mod:`psta.scenarios.yaw_profiles` (constant turn rate, facing
the horizontal velocity).  All ``t -> Reference`` functions are branch-free JAX
(jit-able, vmap-able over ``t``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from psta._jax import jnp
from psta.core.arrays import f64
from psta.core.types import Reference
from psta.scenarios.minimum_snap import minimum_snap_pp
from psta.scenarios.piecewise import PiecewisePoly, piecewise_evaluator, spline_pp
from psta.scenarios.trajectory_file import Samples

Trajectory = Callable[[jnp.ndarray], Reference]


def _ref(p, v, a, j, yaw, yaw_rate=0.0) -> Reference:
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    return Reference(p=f(p), v=f(v), a=f(a), j=f(j), yaw=f(yaw), yaw_rate=f(yaw_rate))


def hover(point, yaw=0.0) -> Trajectory:
    """Constant position and yaw."""
    pt = f64(point)
    z = f64(np.zeros(3))
    return lambda t: _ref(pt + 0.0 * t, z, z, z, yaw + 0.0 * t)


def harmonic(center, A, B, frequency_hz, yaw=0.0) -> Trajectory:
    """``p = c + A cos(w t) + B sin(w t)``: the circle and the ellipse."""
    c, A, B = (f64(x) for x in (center, A, B))
    w = 2.0 * np.pi * frequency_hz

    def ref(t):
        cs, sn = jnp.cos(w * t), jnp.sin(w * t)
        return _ref(c + A * cs + B * sn, w * (-A * sn + B * cs), -w**2 * (A * cs + B * sn),
                    w**3 * (A * sn - B * cs), yaw + 0.0 * t)

    return ref


def circle(center, radius, frequency_hz, yaw=0.0) -> Trajectory:
    """Horizontal circle, counter-clockwise seen from above, starting at ``c + (r, 0, 0)``."""
    return harmonic(center, (radius, 0.0, 0.0), (0.0, radius, 0.0), frequency_hz, yaw)


def lemniscate(center, a, frequency_hz, yaw=0.0) -> Trajectory:
    """Lemniscate of Gerono ``(a sin wt, a sin wt cos wt) = (a sin wt, a/2 sin 2wt)``."""
    c = f64(center)
    w = 2.0 * np.pi * frequency_hz

    def ref(t):
        s1, c1, s2, c2 = jnp.sin(w * t), jnp.cos(w * t), jnp.sin(2 * w * t), jnp.cos(2 * w * t)
        h = 0.5 * a
        z = 0.0 * t
        return _ref(
            c + jnp.stack([a * s1, h * s2, z]),
            jnp.stack([a * w * c1, 2 * h * w * c2, z]),
            jnp.stack([-a * w**2 * s1, -4 * h * w**2 * s2, z]),
            jnp.stack([-a * w**3 * c1, -8 * h * w**3 * c2, z]),
            yaw + z,
        )

    return ref


def waypoints(points, durations, yaw=0.0) -> Trajectory:
    """Rest-to-rest minimum-jerk segments ``s(u) = 10u^3 - 15u^4 + 6u^5``."""
    P = jnp.asarray(points, dtype=jnp.float64)  # indexed by a traced segment below
    D = jnp.asarray(durations, dtype=jnp.float64)
    T = jnp.concatenate([jnp.zeros(1), jnp.cumsum(D)])

    def ref(t):
        i = jnp.clip(jnp.searchsorted(T, t, side="right") - 1, 0, len(D) - 1)
        d = D[i]
        u = jnp.clip((t - T[i]) / d, 0.0, 1.0)
        moving = (t < T[-1]).astype(jnp.float64)
        s = u**3 * (10 - 15 * u + 6 * u**2)
        s1 = 30 * u**2 * (1 - u) ** 2 / d * moving
        s2 = 60 * u * (1 - 3 * u + 2 * u**2) / d**2 * moving
        s3 = 60 * (1 - 6 * u + 6 * u**2) / d**3 * moving
        dp = P[i + 1] - P[i]
        return _ref(P[i] + s * dp, s1 * dp, s2 * dp, s3 * dp, yaw + 0.0 * t)

    return ref


def helix(center, radius, frequency_hz, climb_rate_m_s, yaw=0.0) -> Trajectory:
    r"""Horizontal circle climbing at a constant rate, starting at ``c + (r, 0, 0)``.

    .. math::

        p(t) = c + \left(r \cos\omega t,\; r \sin\omega t,\; \dot z\, t\right),
        \qquad \omega = 2 \pi f,

    counter-clockwise seen from above, with ``v = (-r w sin wt, r w cos wt, zdot)``,
    ``a = -r w^2 (cos wt, sin wt, 0)``, ``j = r w^3 (sin wt, -cos wt, 0)``;
    ``zdot < 0`` descends.  Analytic, C-infinity.
    """
    c = f64(center)
    w = 2.0 * np.pi * frequency_hz

    def ref(t):
        cs, sn = jnp.cos(w * t), jnp.sin(w * t)
        z = 0.0 * t
        return _ref(
            c + jnp.stack([radius * cs, radius * sn, climb_rate_m_s * t]),
            jnp.stack([-radius * w * sn, radius * w * cs, climb_rate_m_s + z]),
            jnp.stack([-radius * w**2 * cs, -radius * w**2 * sn, z]),
            jnp.stack([radius * w**3 * sn, -radius * w**3 * cs, z]),
            yaw + z,
        )

    return ref


def piecewise(pp: PiecewisePoly, yaw=0.0, yaw_pp: PiecewisePoly | None = None) -> Trajectory:
    """A trajectory from a 3-D :class:`PiecewisePoly` of positions (at rest outside its span).

    ``yaw_pp`` (optional, 1-D) gives yaw and yaw rate; otherwise yaw is the
    constant ``yaw``.
    """
    pos = piecewise_evaluator(pp, 3)
    yaw_eval = None if yaw_pp is None else piecewise_evaluator(yaw_pp, 1)

    def ref(t):
        y = pos(t)
        if yaw_eval is None:
            psi, rate = yaw + 0.0 * t, 0.0 * t
        else:
            yy = yaw_eval(t)
            psi, rate = yy[0, 0], yy[1, 0]
        return _ref(y[0], y[1], y[2], y[3], psi, rate)

    return ref


def minimum_snap(points, durations, yaw=0.0) -> Trajectory:
    """Minimum-snap trajectory, holding the last point after the end.

    The pieces are :func:`~psta.scenarios.minimum_snap.minimum_snap_pp`'s.

    Continuity: C6 at interior waypoints (snap continuous), C-infinity inside
    the segments; at rest (``v = a = j = 0``) at both ends.
    """
    return piecewise(minimum_snap_pp(points, durations), yaw)


def position_degree(n: int) -> int:
    """Spline degree for ``n`` samples: 5 from 6 samples, else the highest odd degree < n."""
    return 5 if n >= 6 else (3 if n >= 4 else 1)


def sampled(samples: Samples, yaw=0.0, time_offset_s: float = 0.0) -> Trajectory:
    r"""Trajectory through sampled positions (and yaw) of a trajectory file.

    The rows are :func:`~psta.scenarios.trajectory_file.read_samples`'s.

    Positions: an interpolating spline of degree :func:`position_degree`
    (5 from 6 samples: C4, so v, a, j and snap are continuous; 3 for 4-5
    samples: C2; 1 for 2-3 samples: C0, piecewise-constant velocity).  A yaw
    column is unwrapped (``np.unwrap``) and interpolated by a spline of
    degree ``min(3, n - 1)`` that gives yaw and yaw rate; without one yaw is
    the constant ``yaw``.  The reference at time ``t`` is the file's at
    ``t + time_offset_s``; before the first sample it holds the first at
    rest, after the last the last at rest (v = a = j = yaw rate = 0).
    """
    t = np.asarray(samples.t, float) - time_offset_s
    pp = spline_pp(t, samples.p, position_degree(len(t)))
    yaw_pp = None
    if samples.yaw is not None:
        yaw_pp = spline_pp(t, np.unwrap(np.asarray(samples.yaw, float)), min(3, len(t) - 1))
    return piecewise(pp, yaw, yaw_pp)


def time_warp(traj: Trajectory, hover_s: float, ramp_s: float) -> Trajectory:
    """Start-up: hold the trajectory's start for ``hover_s``, then ramp its clock.

    The warped clock ``tau(t)`` has ``tau' = 0`` before ``hover_s``, rises to
    1 over ``ramp_s`` along the smooth step ``S(u) = 10u^3 - 15u^4 + 6u^5``
    (so ``tau'``, ``tau''`` are continuous), then runs at rate 1.  The
    reference is ``traj(tau(t))`` with chain-rule derivatives
    ``v = p' tau'``, ``a = p'' tau'^2 + p' tau''``,
    ``j = p''' tau'^3 + 3 p'' tau' tau'' + p' tau'''``.  With ``ramp_s = 0``
    there is no warp.
    """
    if ramp_s <= 0.0 and hover_s <= 0.0:
        return traj
    R = max(ramp_s, 1e-9)
    # integral of S over [0, 1] is 1/2: tau = R * int_0^u S = R (u^4 (5/2 - 3u + u^2))
    def ref(t):
        u = jnp.clip((t - hover_s) / R, 0.0, 1.0)
        after = t >= hover_s + R
        S = u**3 * (10 - 15 * u + 6 * u**2)
        S1 = 30 * u**2 * (1 - u) ** 2 / R
        S2 = 60 * u * (1 - 3 * u + 2 * u**2) / R**2
        tau_ramp = R * u**4 * (2.5 - 3 * u + u**2)
        tau = jnp.where(after, 0.5 * R + (t - hover_s - R), tau_ramp)
        r = traj(tau)
        d1 = jnp.where(after, 1.0, S)
        d2 = jnp.where(after, 0.0, S1)
        d3 = jnp.where(after, 0.0, S2)
        # derivatives of traj with respect to its own clock
        pv, pa, pj = r.v, r.a, r.j
        return Reference(
            p=r.p, v=pv * d1, a=pa * d1**2 + pv * d2,
            j=pj * d1**3 + 3 * pa * d1 * d2 + pv * d3,
            yaw=r.yaw, yaw_rate=r.yaw_rate * d1,
        )

    return ref
