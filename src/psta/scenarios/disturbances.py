"""External wrench disturbances as pure functions of time.

The disturbance is a sum of terms, each a 6-vector ``[f_ext (world, N),
M_ext (body, N m)]`` (paper Eq. (1)):

``sinusoid``  ``A sin(2 pi f t + phi)`` per component (amplitude, frequency,
              phase per axis); the paper's ``10 cos(2 pi 0.25 t)`` is phase pi/2.
``constant``  a constant wrench.
``step``      a constant wrench switched on at ``time_s`` and, with
              ``end_s``, off again at ``end_s`` (a pulse on ``[time_s, end_s)``).
``gusts``     "1 - cos" gusts at random times (seeded): each gust has a
              random duration in ``duration_s``; ``target = "force"``: a
              random horizontal direction and a force magnitude up to
              ``amplitude_N`` (world); ``target = "torque"``: a random 3-D
              direction and a torque magnitude up to ``amplitude_Nm`` (body).
              The events are drawn once, at build time, from ``numpy``'s
              PCG64 seeded with ``seed``, so a seed gives the same gusts
              everywhere.
``wind``      an air velocity ``w(t)`` (m/s, world): ``mean_m_s`` plus
              sinusoids (``amplitude_m_s``, ``frequency_hz``, ``phase_rad``
              per axis) plus optional Dryden turbulence
              (:mod:`psta.scenarios.turbulence`, a seeded table built once).
              It acts through the vehicle's drag on the air-relative
              velocity: on the rigid-body plant the drag is linear,
              ``-D (v - w) = -D v + D w``, so the wind adds exactly the
              world force ``D w(t)`` (:func:`evaluate`); the MuJoCo plant has
              no linear drag and feeds :func:`wind_velocity` to RotorS's
              rotor drag instead.

:class:`DisturbanceParams` holds arrays only, so the same evaluation
function runs batched over disturbance parameters; every array's shape
depends only on the scenario's terms and duration (not on the seeds or the
amplitudes), apart from the number of gusts (see
:func:`psta.experiments.batches.seeded_disturbances`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta._jax import in_x64, jax, jnp
from psta.scenarios import turbulence


class DisturbanceParams(NamedTuple):
    """Arrays of the disturbance terms (shapes per kind; module docstring)."""

    sin_amp: jnp.ndarray  #: (n_s, 6) amplitude, N or N m
    sin_freq: jnp.ndarray  #: (n_s, 6) Hz
    sin_phase: jnp.ndarray  #: (n_s, 6) rad
    constant: jnp.ndarray  #: (6,)
    step_time: jnp.ndarray  #: (n_st,) s
    step_amp: jnp.ndarray  #: (n_st, 6)
    gust_t0: jnp.ndarray  #: (n_g,) s
    gust_len: jnp.ndarray  #: (n_g,) s
    gust_amp: jnp.ndarray  #: (n_g, 6)
    step_end_s: jnp.ndarray  #: (n_st,) s, when each step switches off (inf: never)
    wind_drag: jnp.ndarray  #: (3,) N s/m, linear drag the wind acts through, world axes
    wind_mean_m_s: jnp.ndarray  #: (3,) mean air velocity, world
    wind_sin_amp_m_s: jnp.ndarray  #: (n_w, 3) sinusoid amplitudes of the air velocity
    wind_sin_freq_hz: jnp.ndarray  #: (n_w, 3)
    wind_sin_phase_rad: jnp.ndarray  #: (n_w, 3)
    turb_step_s: jnp.ndarray  #: () grid step of the turbulence table
    turb_table_m_s: jnp.ndarray  #: (n_t, 3) turbulence at t = k turb_step_s, world


def empty() -> DisturbanceParams:
    """No disturbance."""
    return build([], 0.0)


def _six(target: str, values) -> np.ndarray:
    out = np.zeros(6)
    out[(0 if target == "force" else 3) : (3 if target == "force" else 6)] = values
    return out


@in_x64
def build(terms: list[dict], duration_s: float, drag=None) -> DisturbanceParams:
    """Disturbance arrays from validated terms (see :mod:`psta.scenarios.schema`).

    Parameters
    ----------
    terms : list of dict
        Validated ``[[disturbance]]`` tables.
    duration_s : float
        Run length, s: gusts are drawn and the turbulence table covers ``[0, duration_s]``.
    drag : float or (3,) array_like, optional
        The linear drag ``D`` (N s/m, world axes) a ``wind`` term acts through
        (the rigid plant's ``QuadParams.drag``; zeros on a plant that applies
        the wind itself, the MuJoCo manipulator).  Required with a ``wind`` term.

    Returns
    -------
    DisturbanceParams
        float64 arrays; the step's ``end_s = None`` becomes ``inf``.
    """
    sa, sf, sp, const, st_t, st_e, st_a = [], [], [], np.zeros(6), [], [], []
    g0, gl, ga = [], [], []
    wm, wa, wf, wp, dryden = np.zeros(3), [], [], [], []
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
            st_e.append(np.inf if term.get("end_s") is None else term["end_s"])
            st_a.append(_six(target, term["value"]))
        elif kind == "gusts":
            t0, length, amp = draw_gusts(term, duration_s)
            g0 += t0
            gl += length
            ga += amp
        elif kind == "wind":
            wm = wm + np.asarray(term["mean_m_s"], float)
            wa.append(term["amplitude_m_s"])
            wf.append(term["frequency_hz"])
            wp.append(term["phase_rad"])
            if term["turbulence"] == "dryden":
                dryden.append(term)
    if any(term["kind"] == "wind" for term in terms) and drag is None:
        raise ValueError("a 'wind' disturbance needs the vehicle's drag (build(..., drag=))")
    step, table = turbulence_table(dryden, duration_s)
    # device_put, not jnp.asarray: JAX 0.10 compiles a copy program for every new shape it
    # is given a NumPy array of (25-50 ms; the gust arrays take a new shape per gust count);
    # one device_put of all the fields
    f = lambda x, shape: np.reshape(np.asarray(x, float), shape)  # noqa: E731
    return jax.device_put(DisturbanceParams(
        f(sa, (-1, 6)), f(sf, (-1, 6)), f(sp, (-1, 6)), f(const, (6,)), f(st_t, (-1,)),
        f(st_a, (-1, 6)), f(g0, (-1,)), f(gl, (-1,)), f(ga, (-1, 6)), f(st_e, (-1,)),
        f(np.broadcast_to(0.0 if drag is None else drag, (3,)), (3,)), f(wm, (3,)),
        f(wa, (-1, 3)), f(wf, (-1, 3)), f(wp, (-1, 3)), f(step, ()), f(table, (-1, 3)),
    ))


def turbulence_table(terms: list[dict], duration_s: float) -> tuple[float, np.ndarray]:
    """``(step_s, (n, 3) m/s world)``: the sum of the Dryden ``wind`` terms' series.

    All terms share the finest of their grid steps
    (:func:`psta.scenarios.turbulence.grid_step`); without a term the table is
    two zero rows (a zero wind).  Raises ``ValueError`` beyond
    :data:`psta.scenarios.turbulence.MAX_SAMPLES` samples.
    """
    if not terms:
        return 1.0, np.zeros((2, 3))
    step = min(turbulence.grid_step(term) for term in terms)
    n = turbulence.n_samples(duration_s, step)
    if n > turbulence.MAX_SAMPLES:
        raise ValueError(f"the turbulence table would have {n} samples (step {step:g} s over "
                         f"{duration_s:g} s), more than {turbulence.MAX_SAMPLES}")
    return step, sum(turbulence.dryden_table(term, n, step) for term in terms)


def draw_gusts(term: dict, duration_s: float):
    """Gust events of one ``gusts`` term: start times, durations, 6-vector peaks.

    ``target = "force"`` (default): a heading uniform in ``[0, 2 pi)`` and a
    magnitude uniform in ``[0, amplitude_N]``, horizontal force (world).
    ``target = "torque"``: a direction uniform on the unit sphere (a
    normalised standard-normal 3-vector) and a magnitude uniform in
    ``[0, amplitude_Nm]``, torque (body).  Inter-arrival times are exponential
    with mean ``mean_interval_s``; the bound holds per gust (overlapping
    gusts add).
    """
    rng = np.random.default_rng(term["seed"])
    torque = term.get("target", "force") == "torque"
    t, t0, length, amp = 0.0, [], [], []
    lo, hi = term["duration_s"]
    while True:
        t += rng.exponential(term["mean_interval_s"])
        if t >= duration_s:
            break
        if torque:
            direction = rng.standard_normal(3)
            direction = direction / max(float(np.linalg.norm(direction)), 1e-300)
            mag = rng.uniform(0.0, term["amplitude_Nm"])
            peak = [0.0, 0.0, 0.0, *(mag * direction)]
        else:
            heading = rng.uniform(0.0, 2.0 * np.pi)
            mag = rng.uniform(0.0, term["amplitude_N"])
            peak = [mag * np.cos(heading), mag * np.sin(heading), 0.0, 0.0, 0.0, 0.0]
        t0.append(t)
        length.append(rng.uniform(lo, hi))
        amp.append(peak)
    return t0, length, amp


def _turbulence(d: DisturbanceParams, t):
    """Linear interpolation of the turbulence table at ``t`` (held beyond its ends).

    The grid is uniform, so the interval is found by ``floor(t / h)``
    (``O(1)``, branch-free); the values equal ``jnp.interp`` on the grid
    ``k h`` per component.
    """
    n = d.turb_table_m_s.shape[0]
    x = t / d.turb_step_s
    i = jnp.clip(jnp.floor(x), 0, n - 2)
    a = jnp.clip(x - i, 0.0, 1.0)
    i = i.astype(jnp.int32)
    return (1.0 - a) * d.turb_table_m_s[i] + a * d.turb_table_m_s[i + 1]


def wind_velocity(d: DisturbanceParams, t):
    """Air velocity ``w(t)``, m/s, world (the sum of the ``wind`` terms).

    .. math::

        w(t) = \\bar w + \\sum_j a_j \\sin(2 \\pi f_j t + \\phi_j) + w_{turb}(t)

    per component, ``w_turb`` linearly interpolated from the Dryden table.
    """
    w = d.wind_mean_m_s + jnp.sum(
        d.wind_sin_amp_m_s * jnp.sin(2 * jnp.pi * d.wind_sin_freq_hz * t + d.wind_sin_phase_rad),
        0)
    return w + _turbulence(d, t)


def evaluate(d: DisturbanceParams, t):
    """``(f_ext world N, M_ext body N m)`` at time ``t``.

    .. math::

        f_{ext} = f_{terms}(t) + D\\, w(t), \\qquad M_{ext} = M_{terms}(t)

    with ``D`` = ``wind_drag`` and ``w`` :func:`wind_velocity`: with
    the rigid plant's drag ``-D v`` this is the drag on the air-relative
    velocity, ``-D (v - w)``.  A step counts on ``time_s <= t < end_s``.
    Branch-free: jit-, vmap- and grad-able in ``d`` and ``t``.
    """
    w = d.constant + jnp.sum(d.sin_amp * jnp.sin(2 * jnp.pi * d.sin_freq * t + d.sin_phase), 0)
    on = (t >= d.step_time) & (t < d.step_end_s)
    w = w + jnp.sum(d.step_amp * on[:, None], 0)
    u = (t - d.gust_t0) / d.gust_len
    shape = jnp.where((u >= 0.0) & (u <= 1.0), 0.5 * (1.0 - jnp.cos(2 * jnp.pi * u)), 0.0)
    w = w + jnp.sum(d.gust_amp * shape[:, None], 0)
    return w[:3] + d.wind_drag * wind_velocity(d, t), w[3:]
