"""Analytic and numerical oracles of the PSTA family on the double integrator."""

import functools
import itertools
import math

import numpy as np
import pytest

from psta._jax import jax
from psta.laws import (
    psmc_init,
    psmc_params,
    psmc_step,
    psta_init,
    psta_params,
    psta_step,
    sta_init,
    sta_params,
    sta_step,
)
from psta.sim.channel import simulate_channel
from psta.vehicles.double_integrator import Disturbance1D

GAINS = dict(K=20.0, B=8.0, H=0.4, F1=10.0, F2=5.0)


def run_psta(h, scheme, T, dist, F=20.0, target=1.0, release_s=0.0, **opts):
    p = psta_params(h=h, F=F, **GAINS)
    step = functools.partial(psta_step, scheme=scheme, **opts)
    n = int(round(T / h))
    sim = jax.jit(
        lambda p: simulate_channel(
            step, p, psta_init(p), h=h, n_steps=n, target=target, H=GAINS["H"],
            dist=dist, release_s=release_s,
        )
    )
    return jax.tree_util.tree_map(np.asarray, sim(p))


def test_implicit_converges_at_first_order():
    """Implicit PSTA -> continuous law: log-log slope of the max error >= 0.9.

    The reference is forward Euler at h = 10 us, an independent scheme that
    converges to the same Filippov solution (its own error is ~5e-6, two
    orders below the errors measured here).
    """
    dist = Disturbance1D(2.0, 0.5, 3.0)
    T, h_ref = 2.0, 1e-5
    ref = run_psta(h_ref, "explicit", T, dist)
    hs = [8e-3, 4e-3, 2e-3, 1e-3]
    errs = []
    for h in hs:
        log = run_psta(h, "implicit", T, dist)
        stride = int(round(h / h_ref))
        errs.append(np.max(np.abs(log.p - ref.p[::stride][: len(log.p)])))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert slope >= 0.9, (slope, errs)
    assert errs[-1] < 2e-3


def test_printed_scheme_does_not_converge():
    """Erratum 4: the |rho|^(1/2) approximation leaves an O(1) error as h -> 0."""
    dist = Disturbance1D(2.0, 0.5, 3.0)
    ref = run_psta(1e-5, "explicit", 2.0, dist)
    errs = []
    for h in (2e-3, 5e-4):
        log = run_psta(h, "printed", 2.0, dist)
        errs.append(np.max(np.abs(log.p - ref.p[:: int(round(h / 1e-5))][: len(log.p)])))
    assert min(errs) > 0.05 and errs[1] > 0.5 * errs[0], errs


def steady_p2p(log):
    tail = log.u[int(0.75 * len(log.u)) :]
    return float(tail.max() - tail.min())


@pytest.mark.parametrize("scheme", ["implicit", "printed"])
def test_no_numerical_chattering(scheme):
    for h in (1e-3, 5e-3, 1e-2, 2e-2):
        log = run_psta(h, scheme, 20.0, Disturbance1D(2.0))
        assert steady_p2p(log) < 1e-8, (scheme, h)


def test_explicit_chatters_more_with_larger_h():
    p2p = [steady_p2p(run_psta(h, "explicit", 20.0, Disturbance1D(2.0))) for h in
           (1e-3, 5e-3, 1e-2, 2e-2)]
    assert p2p[0] > 1e-6
    assert all(b > 1.5 * a for a, b in itertools.pairwise(p2p)), p2p


@pytest.mark.parametrize("scheme", ["implicit", "printed", "explicit"])
def test_psta_steady_error_is_minus_d_over_K(scheme):
    d = 2.0
    log = run_psta(1e-3, scheme, 20.0, Disturbance1D(d))
    assert 1.0 - log.p[-1] == pytest.approx(-d / GAINS["K"], abs=1e-5)
    assert log.u[-1] == pytest.approx(-d, abs=1e-4)


def run_psmc(L, d, h=1e-3, T=20.0, F=20.0, release_s=0.0):
    p = psmc_params(K=GAINS["K"], B=GAINS["B"], H=GAINS["H"], F=F, h=h, L=L)
    n = int(round(T / h))
    sim = jax.jit(
        lambda p: simulate_channel(
            psmc_step, p, psmc_init(p), h=h, n_steps=n, target=1.0, H=GAINS["H"],
            dist=Disturbance1D(d), release_s=release_s,
        )
    )
    return jax.tree_util.tree_map(np.asarray, sim(p))


def test_psmc_without_integral_leaves_minus_d_over_K():
    log = run_psmc(L=0.0, d=2.0)
    assert 1.0 - log.p[-1] == pytest.approx(-2.0 / GAINS["K"], abs=1e-6)


def test_psmc_integral_gain_removes_steady_error():
    log = run_psmc(L=10.0, d=2.0, T=40.0)
    assert abs(1.0 - log.p[-1]) < 1e-6


def test_psmc_equals_pid_when_unsaturated():
    """With a backward-difference velocity the unsaturated PSMC is the discrete PID."""
    h, K, B, H, L = 1e-2, 20.0, 8.0, 0.4, 5.0
    rng = np.random.default_rng(3)
    e = np.cumsum(rng.normal(0.0, 0.01, 400))
    p = psmc_params(K=K, B=B, H=H, F=1e6, h=h, L=L)
    state, step = psmc_init(p), jax.jit(psmc_step)
    e_prev, integral = 0.0, 0.0
    for ek in e:
        state, u = step(p, state, ek + H * (ek - e_prev) / h)
        integral += h * ek
        pid = L * integral + K * ek + B * (ek - e_prev) / h
        assert float(u) == pytest.approx(pid, rel=1e-9, abs=1e-9)
        e_prev = ek
    assert np.max(np.abs(e)) * K < 1e6  # never saturated


def overshoot(log):
    return float(log.p.max() - 1.0)


@pytest.mark.parametrize("F", [3.0, 10.0])
@pytest.mark.parametrize("saturated_proxy", ["coupled", "kept"])
def test_recovery_after_long_saturation_without_windup(F, saturated_proxy):
    """Plant held still 5 s, 1 m from the target, then released (h = 1 ms).

    The comparison is a saturated STA on the same sliding variable whose
    integrator is not conditioned (it winds up while the plant is held).
    """
    h, T = 1e-3, 12.0
    psta_log = run_psta(h, "implicit", T, Disturbance1D(), F=F, release_s=5.0,
                        saturated_proxy=saturated_proxy)
    sp = sta_params(k1=10.0, k2=5.0, h=h, F=F, b=GAINS["H"])
    sta_log = jax.tree_util.tree_map(np.asarray, jax.jit(lambda p: simulate_channel(
        functools.partial(sta_step, conditioned=False), p, sta_init(p), h=h,
        n_steps=int(T / h), target=1.0, H=GAINS["H"], release_s=5.0))(sp))
    ov_psta, ov_sta = overshoot(psta_log), overshoot(sta_log)
    assert ov_sta > 3.0, ov_sta  # the reference does wind up
    assert ov_psta < 0.25 * ov_sta and ov_psta < 1.0, (ov_psta, ov_sta)
    assert abs(psta_log.p[-1] - 1.0) < 1e-3


def test_psmc_recovers_without_overshoot():
    """Kikuuwe 2010: overdamped resumption after saturation."""
    log = run_psmc(L=0.0, d=0.0, T=12.0, F=3.0, release_s=5.0)
    assert overshoot(log) < 0.01


def test_printed_step_by_hand():
    """One printed step, K=2 B=1 H=0.5 F1=1 F2=1 F=10 h=0.25, a0=0.1 v0=0.2 sigma=1.

    By hand: c = 2, kappa_1 = kappa_2 = 1, lambda_1 = 0.75 / 1.5 = 0.5,
    h sigma + H a0 = 0.3, rho = 0.5 (0.1 + 0.05) - 0.3 = -0.225,
    kappa_3 = 0.5 (0.5 sqrt(0.225) + 0.0625) = 0.1498354123,
    Proj(rho) = -0.1498354123, a = (0.3 - 0.225 + 0.1498354123) / 0.75
    = 0.2997805497, v = 0.2 - 0.25 (-1) = 0.45,
    u = 2 a + (a - 0.1) / 0.25 = 1.3986832981.
    """
    p = psta_params(K=2.0, B=1.0, H=0.5, F1=1.0, F2=1.0, F=10.0, h=0.25)
    state = psta_init(p)._replace(a=0.1, v=0.2)
    state, u = psta_step(p, state, 1.0, scheme="printed")
    assert float(state.a) == pytest.approx(0.2997805497, abs=1e-9)
    assert float(state.v) == pytest.approx(0.45, abs=1e-12)
    assert float(u) == pytest.approx(1.3986832981, abs=1e-9)


def test_sta_implicit_is_chattering_free_on_first_order_plant():
    """sigma' = -u + d: the implicit STA settles on u = d exactly; explicit chatters."""
    h, d = 1e-2, 0.7
    out = {}
    for scheme in ("implicit", "explicit"):
        p = sta_params(k1=3.0, k2=2.0, h=h)
        step = jax.jit(functools.partial(sta_step, scheme=scheme))
        st, s, us = sta_init(p), 1.0, []
        for _ in range(3000):
            st, u = step(p, st, s)
            s = s + h * (-float(u) + d)
            us.append(float(u))
        tail = np.array(us[-500:])
        out[scheme] = tail.max() - tail.min()
        assert tail.mean() == pytest.approx(d, abs=1e-3)
    assert out["implicit"] < 1e-9 < 1e-4 < out["explicit"]


def test_solver_handles_zero_gains():
    p = psta_params(K=1.0, B=1.0, H=0.0, F1=0.0, F2=0.0, F=5.0, h=1e-3)
    state, u = psta_step(p, psta_init(p), 0.5)
    assert math.isfinite(float(u)) and math.isfinite(float(state.a))


@pytest.mark.parametrize("scheme", ["implicit", "explicit"])
def test_psta_integral_gain_removes_steady_error(scheme):
    """Beyond the paper: L > 0 integrates the proxy offset, so -d/K disappears."""
    h, d = 1e-3, 2.0
    p = psta_params(h=h, F=20.0, L=10.0, **GAINS)
    log = jax.jit(lambda p: simulate_channel(
        functools.partial(psta_step, scheme=scheme), p, psta_init(p), h=h, n_steps=40_000,
        target=1.0, H=GAINS["H"], dist=Disturbance1D(d)))(p)
    assert abs(1.0 - float(log.p[-1])) < 1e-5
    assert float(log.u[-1]) == pytest.approx(-d, abs=1e-4)


def test_psta_with_L_recovers_from_saturation_without_windup():
    """While saturated the coupled proxy bounds the integral (L a_1 -> u*), so the
    overshoot after 5 s against a wall stays bounded: measured 0.19 m with L = 10
    (0.05 m with L = 0; about 7 m for the unconditioned STA)."""
    h = 1e-3
    p = psta_params(h=h, F=3.0, L=10.0, **GAINS)
    log_l = jax.tree_util.tree_map(np.asarray, jax.jit(lambda p: simulate_channel(
        psta_step, p, psta_init(p), h=h, n_steps=25_000, target=1.0, H=GAINS["H"],
        release_s=5.0))(p))
    assert overshoot(log_l) < 0.3 and abs(log_l.p[-1] - 1.0) < 1e-3


LAW_FLOAT32 = """
import sys, warnings, json
import numpy as np
from psta._jax import jax, jnp
from psta.laws import psta_params, psta_step
from psta.laws.psta import PSTAState

def u_of(single, scheme, h, a0, v0, a1, sigma):
    p = psta_params(K=20.0, B=8.0, H=0.4, F1=10.0, F2=5.0, F=1e6, h=h, L=2.0)
    real = np.float32 if single else np.float64
    with jax.enable_x64(not single), warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Explicitly requested dtype", UserWarning)
        q = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x, real)), p)
        st = PSTAState(*(jnp.asarray(real(x)) for x in (a0, v0, 0.0, a1)))
        new, u = psta_step(q, st, jnp.asarray(real(sigma)), scheme=scheme)
        assert u.dtype == real
        return float(u)

rng = np.random.default_rng(0)
worst = {}
for scheme in ("implicit", "printed"):
    for h in (1e-3, 1e-4):
        err = 0.0
        for _ in range(50):
            a0, v0, a1 = (float(np.float32(x)) for x in rng.uniform(-1.0, 1.0, 3))
            sigma = float(np.float32(a0 + rng.uniform(-0.01, 0.01)))
            err = max(err, abs(u_of(True, scheme, h, a0, v0, a1, sigma)
                               - u_of(False, scheme, h, a0, v0, a1, sigma)))
        worst[f"{scheme} {h}"] = err
print(json.dumps(worst))
"""


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_float32_output_has_no_rounding_divided_by_the_step():
    """GIVEN proxy offsets, integrators and integrals up to 1 (sigma within 0.01 of the
    offset: near sliding), K = 20, B = 8, L = 2, F1 = 10
    WHEN the implicit and printed steps run in float32 and in float64 (a process of its own,
    64-bit mode off) at h = 1 ms and 0.1 ms
    THEN the outputs differ by at most 20 eps32 (K + B + L + F1) = 9.5e-5 at both steps: the
    output uses the step's own rate a', so no float32 difference a - a0 is divided by h
    (that form, the note's u = K a + B (a - a0)/h, differed by 2.4e-4 at 1 ms and 2.4e-3 at
    0.1 ms in the same draw; the rewrite 3.8e-6 at most)."""
    import json
    import os
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", LAW_FLOAT32], check=True, timeout=600,
                         capture_output=True, text=True, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    worst = json.loads(out.stdout.strip().splitlines()[-1])
    bound = 20 * float(np.finfo(np.float32).eps) * (20.0 + 8.0 + 2.0 + 10.0)
    assert len(worst) == 4
    for case, err in worst.items():
        assert 0.0 < err < bound, (case, err)


@pytest.mark.parametrize("scheme", ["implicit", "printed"])
def test_output_equals_the_notes_difference_form(scheme):
    """GIVEN random states, sigmas and gains (L > 0), unsaturated (F large), float64
    WHEN psta_step steps THEN its output equals the discretization note's
    u = L a1 + K a + B (a - a0)/h of the new state to 1e-9 (the rate form is the same number,
    docs/psta-discretization sec. 2, erratum 3)."""
    rng = np.random.default_rng(1)
    step = jax.jit(functools.partial(psta_step, scheme=scheme))
    for _ in range(40):
        K, B, H, F1, F2, L = rng.uniform(0.1, 30.0, 6)
        h = 10 ** rng.uniform(-4, -1.5)
        p = psta_params(K=K, B=B, H=H, F1=F1, F2=F2, F=1e9, h=h, L=L)
        st = psta_init(p)._replace(a=rng.uniform(-1, 1), v=rng.uniform(-1, 1),
                                   a1=rng.uniform(-1, 1))
        new, u = step(p, st, rng.uniform(-2, 2))
        note = L * new.a1 + K * new.a + B * (new.a - st.a) / h
        assert float(u) == pytest.approx(float(note), rel=1e-9, abs=1e-9 * (1 + B / h))
