"""The native batch's step (psta._cgen.NativeBatch): hoisted parts, chunks of steps, selects.

GIVEN a closed-loop step ``fn(carry, k, params)`` that reads the time index, a
vehicle's parameters and its carry, WHEN translated for the batch THEN what reads only
the parameters is computed once per row (``psta_pre``), what reads only ``k`` once per
step for every row (``psta_time``), an operation on a select among parameters is a select
among hoisted operations, and the native loop over chunks of steps (from any ``k0``, the
last chunk partial) equals the same step iterated by XLA.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from psta import _cgen
from psta._jax import jax, jnp, x64

DT = 1e-3


TABLE = np.array([0.0, 0.3, -0.2, 0.1])


def _lag(c, k, p):
    """A motor lag (RotorS's asymmetric time constants, ``p[0]`` up, ``p[1]`` down, 0 an
    ideal motor) toward a command that is a sine of the time, scaled per vehicle, plus a
    table's entry at a run-time index of the time; a second state integrates it with a
    table's entry at an index of the carry (integer statements in each part)."""
    t = k[0] * DT
    gust = jnp.asarray(TABLE)[jnp.floor(t * 20.0).astype(jnp.int32) % 4]
    cmd = p[2] * jnp.sin(3.0 * t) + jnp.cos(t) ** 2 + gust
    tau = jnp.where(cmd > c[0], p[0], p[1])
    alpha = jnp.where(tau > 0.0, -jnp.expm1(-DT / jnp.where(tau > 0.0, tau, 1.0)), 1.0)
    x = c[0] + alpha * (cmd - c[0])
    level = jnp.asarray(TABLE)[jnp.clip(jnp.floor(c[1] * 4.0).astype(jnp.int32), 0, 3)]
    return (jnp.stack([x, c[1] + x * DT * p[3] + 1e-3 * level]),)


def _parts(src: str) -> dict[str, str]:
    """The bodies of ``psta_pre``, ``psta_time`` and ``psta_step`` in ``src``."""
    return {name: re.search(rf"void {name}\(.*?\n}}\n", src, re.S).group(0)
            for name in ("psta_pre", "psta_time", "psta_step")}


@pytest.mark.parametrize("lanes", [1, 4])
def test_hoisted_parts_hold_what_reads_only_params_or_time(lanes):
    """GIVEN the motor lag WHEN translated for the batch THEN its time signals (sin, cos)
    are in psta_time only, the time constants' exponentials and divisions in psta_pre
    only (pushed through the run-time select: one per case), and the step reads neither
    input itself."""
    with x64():
        src = _cgen.translate(_lag, [np.zeros(2), np.zeros(1), np.zeros(4)], "psta_step",
                              inline=True, lanes=lanes, hoist=True)
    parts = _parts(src)
    assert "m_sin(" in parts["psta_time"] and "m_sin(" not in parts["psta_step"]
    assert "m_take(" in parts["psta_time"] and "m_take(" in parts["psta_step"]
    assert parts["psta_pre"].count("m_expm1(") == 3  # tau_up, tau_down, the ideal motor's
    assert "m_expm1(" not in parts["psta_step"] and " / " not in parts["psta_step"]
    assert "in[2]" not in parts["psta_step"] and "in[1]" not in parts["psta_step"]


@pytest.mark.parametrize("lanes", [1, 4, 8])
def test_chunked_loop_equals_the_step_iterated_by_xla(lanes):
    """GIVEN six vehicles (time constants up and down, one ideal motor, scales) WHEN the
    lag runs natively for 150 steps from k0 = 7 (chunks of CHUNK steps, the last partial),
    and again as 100 + 50 steps THEN the carries equal XLA's step iterated 150 times (the
    C library's expm1 and XLA's may differ in the last place), and the split run the whole
    one bit for bit."""
    if lanes > _cgen.cpu_lanes():
        pytest.skip(f"this CPU has no {lanes}-lane float64 vectors")
    params = np.array([[0.02, 0.05, 1.0, 0.5], [0.05, 0.02, -0.5, 1.0], [0.0, 0.0, 2.0, 2.0],
                       [0.01, 0.0, 0.3, 0.1], [0.03, 0.03, 1.5, 0.7], [0.0, 0.04, -1.0, 3.0]])
    c0 = np.array([[0.1 * i, -0.2 * i] for i in range(6)])
    steps, k0 = 150, 7
    assert steps > 2 * _cgen.CHUNK and steps % _cgen.CHUNK
    with x64():
        native = _cgen.NativeBatch(_lag, np.zeros(2), np.zeros(4), stem="test-batch",
                                   lanes=lanes)
        whole, split = c0.copy(), c0.copy()
        native.run(whole, params, steps, k0)
        native.run(split, params, 100, k0)
        native.run(split, params, steps - 100, k0 + 100)
        step = jax.jit(jax.vmap(lambda c, k, p: _lag(c, k, p)[0], in_axes=(0, None, 0)))
        want = jnp.asarray(c0)
        for j in range(steps):
            want = step(want, jnp.array([float(k0 + j)]), jnp.asarray(params))
    np.testing.assert_allclose(whole, np.asarray(want), rtol=1e-13, atol=1e-15)
    assert np.array_equal(whole, split)


@pytest.mark.parametrize(("asked", "ok"), [("1", True), ("4", True), (" 4 ", True),
                                           ("8", False), ("3", False), ("banana", False),
                                           ("-4", False)])
def test_a_forced_width_is_one_this_cpu_runs(monkeypatch, asked, ok):
    """GIVEN a CPU with 4 float64 lanes (AVX2) WHEN PSTA_NATIVE_LANES asks for a width
    THEN 1 or 4 is taken, and anything else (8 would stop on an illegal instruction) is a
    ValueError naming the variable, the value and the widths allowed here."""
    monkeypatch.setattr(_cgen, "_detected_lanes", lambda: 4)
    monkeypatch.setenv("PSTA_NATIVE_LANES", asked)
    if ok:
        assert _cgen.cpu_lanes() == int(asked)
        return
    with pytest.raises(ValueError, match=r"PSTA_NATIVE_LANES='[^']*'; allowed: 1, 4 \(this "
                                         r"CPU's float64 vectors have 4 lanes\)"):
        _cgen.cpu_lanes()
    monkeypatch.delenv("PSTA_NATIVE_LANES")
    assert _cgen.cpu_lanes() == 4
