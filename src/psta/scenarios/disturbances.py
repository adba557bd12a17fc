"""External wrench disturbances as pure functions of time.

The disturbance is a sum of terms, each a 6-vector ``[f_ext (world, N),
M_ext (body, N m)]`` (paper Eq. (1)):

``sinusoid``  ``A sin(2 pi f t + phi)`` per component (amplitude, frequency,
              phase per axis); the paper's ``10 cos(2 pi 0.25 t)`` is phase pi/2.
``constant``  a constant wrench.
``step``      a constant wrench switched on at ``time_s``.
``gusts``     "1 - cos" gusts at random times (seeded): each gust has a
              random duration in ``duration_s``, a random horizontal
              direction and a force magnitude up to ``amplitude_N``; the events
              are drawn once, at build time, from ``numpy``'s PCG64 seeded
              with ``seed``, so a seed gives the same gusts everywhere.

:class:`DisturbanceParams` holds arrays only, so the same evaluation
function runs batched over disturbance parameters.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta._jax import jnp


class DisturbanceParams(NamedTuple):
    """Arrays of the disturbance terms; shapes ``(n, 6)`` per kind."""

    sin_amp: jnp.ndarray  #: (n_s, 6) amplitude, N or N m
    sin_freq: jnp.ndarray  #: (n_s, 6) Hz
    sin_phase: jnp.ndarray  #: (n_s, 6) rad
    constant: jnp.ndarray  #: (6,)
    step_time: jnp.ndarray  #: (n_st,) s
    step_amp: jnp.ndarray  #: (n_st, 6)
    gust_t0: jnp.ndarray  #: (n_g,) s
    gust_len: jnp.ndarray  #: (n_g,) s
    gust_amp: jnp.ndarray  #: (n_g, 6)


def empty() -> DisturbanceParams:
    """No disturbance."""
    z6 = jnp.zeros((0, 6))
    return DisturbanceParams(z6, z6, z6, jnp.zeros(6), jnp.zeros(0), z6, jnp.zeros(0),
                             jnp.zeros(0), z6)


def _six(target: str, values) -> np.ndarray:
    out = np.zeros(6)
    out[(0 if target == "force" else 3) : (3 if target == "force" else 6)] = values
    return out


def build(terms: list[dict], duration_s: float) -> DisturbanceParams:
    """Disturbance arrays from validated terms (see :mod:`psta.scenarios.schema`)."""
    sa, sf, sp, const, st_t, st_a, g0, gl, ga = [], [], [], np.zeros(6), [], [], [], [], []
    for term in terms:
        kind, target = term["kind"], term.get("target", "force")
        if kind == "sinusoid":
            sa.append(_six(target, term["amplitude"]))
            sf.append(_six(target, term["frequency_hz"]))
            sp.append(_six(target, term["phase_rad"]))
        elif kind == "constant":
            const = const + _six(target, term["value"])
        elif kind == "step":
            st_t.append(term["time_s"])
            st_a.append(_six(target, term["value"]))
        elif kind == "gusts":
            t0, length, amp = draw_gusts(term, duration_s)
            g0 += t0
            gl += length
            ga += amp
    f = lambda x, shape: jnp.asarray(np.reshape(np.asarray(x, float), shape))  # noqa: E731
    return DisturbanceParams(
        f(sa, (-1, 6)), f(sf, (-1, 6)), f(sp, (-1, 6)), f(const, (6,)), f(st_t, (-1,)),
        f(st_a, (-1, 6)), f(g0, (-1,)), f(gl, (-1,)), f(ga, (-1, 6)),
    )


def draw_gusts(term: dict, duration_s: float):
    """Gust events of one ``gusts`` term: start times, durations, 6-vector peaks."""
    rng = np.random.default_rng(term["seed"])
    t, t0, length, amp = 0.0, [], [], []
    lo, hi = term["duration_s"]
    while True:
        t += rng.exponential(term["mean_interval_s"])
        if t >= duration_s:
            break
        heading = rng.uniform(0.0, 2.0 * np.pi)
        mag = rng.uniform(0.0, term["amplitude_N"])
        t0.append(t)
        length.append(rng.uniform(lo, hi))
        amp.append([mag * np.cos(heading), mag * np.sin(heading), 0.0, 0.0, 0.0, 0.0])
    return t0, length, amp


def evaluate(d: DisturbanceParams, t):
    """``(f_ext world N, M_ext body N m)`` at time ``t``."""
    w = d.constant + jnp.sum(d.sin_amp * jnp.sin(2 * jnp.pi * d.sin_freq * t + d.sin_phase), 0)
    w = w + jnp.sum(d.step_amp * (t >= d.step_time)[:, None], 0)
    u = (t - d.gust_t0) / d.gust_len
    shape = jnp.where((u >= 0.0) & (u <= 1.0), 0.5 * (1.0 - jnp.cos(2 * jnp.pi * u)), 0.0)
    w = w + jnp.sum(d.gust_amp * shape[:, None], 0)
    return w[:3], w[3:]
