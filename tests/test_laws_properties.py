"""Property-based tests of the public laws: bounds, robustness, validation."""

import functools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import psta
from psta._jax import jax
from psta.laws import (
    psmc_init,
    psmc_params,
    psmc_step,
    psta_init,
    psta_params,
    psta_step,
    solve_sta_inclusion,
    spow,
    sta_init,
    sta_params,
    sta_step,
)

EXTREMES = [1e12, -1e12, 5e-324, -5e-324, 2.2e-308, 0.0, -0.0, 1e300, -1e300, 1.7e308]
wide = st.one_of(
    st.floats(-1e12, 1e12),
    st.sampled_from(EXTREMES),
    st.floats(allow_nan=False, allow_infinity=False),
)
gain = st.floats(0.0, 1e4)
pos = st.floats(1e-3, 1e4)
steps = {
    "implicit": jax.jit(functools.partial(psta_step, scheme="implicit")),
    "printed": jax.jit(functools.partial(psta_step, scheme="printed")),
    "explicit": jax.jit(functools.partial(psta_step, scheme="explicit")),
    "kept": jax.jit(functools.partial(psta_step, saturated_proxy="kept")),
}


@given(
    scheme=st.sampled_from(sorted(steps)),
    K=gain, B=pos, H=st.floats(0.0, 10.0), F1=gain, F2=gain, F=pos,
    h=st.floats(1e-5, 0.1), sigmas=st.lists(wide, min_size=1, max_size=12),
    L=st.sampled_from([0.0, 1.0, 1e3]),
)
def test_psta_output_bounded_and_state_finite(scheme, K, B, H, F1, F2, F, h, sigmas, L):
    p = psta_params(K, B, H, F1, F2, F, h, L)
    state = psta_init(p)
    for s in sigmas:
        state, u = steps[scheme](p, state, s)
        assert abs(float(u)) <= F
        assert all(math.isfinite(float(x)) for x in state)


@given(K=gain, B=pos, H=st.floats(0.0, 10.0), L=gain, F=pos, h=st.floats(1e-5, 0.1),
       sigmas=st.lists(wide, min_size=1, max_size=12))
def test_psmc_output_bounded(K, B, H, L, F, h, sigmas):
    p = psmc_params(K, B, H, F, h, L)
    state = psmc_init(p)
    for s in sigmas:
        state, u = jax.jit(psmc_step)(p, state, s)
        assert abs(float(u)) <= F
        assert all(math.isfinite(float(x)) for x in state)


@given(k1=gain, k2=gain, F=pos, h=st.floats(1e-5, 0.1), scheme=st.sampled_from(["implicit",
       "explicit"]), conditioned=st.booleans(), sigmas=st.lists(wide, min_size=1, max_size=12))
@pytest.mark.slow
def test_sta_output_bounded(k1, k2, F, h, scheme, conditioned, sigmas):
    p = sta_params(k1, k2, h, F)
    step = jax.jit(functools.partial(sta_step, scheme=scheme, conditioned=conditioned))
    state = sta_init(p)
    for s in sigmas:
        state, u = step(p, state, s)
        assert abs(float(u)) <= F


@given(r=st.floats(-1e12, 1e12), beta=st.floats(0.0, 1e3), gamma=st.floats(0.0, 1e3))
def test_inclusion_solution_satisfies_inclusion(r, beta, gamma):
    w, sel = (float(x) for x in solve_sta_inclusion(r, beta, gamma))
    assert abs(sel) <= 1.0
    if w != 0.0:
        assert sel == math.copysign(1.0, w)
    lhs = w + beta * float(spow(w, 0.5)) + gamma * sel
    assert lhs == pytest.approx(r, rel=1e-9, abs=1e-9 * (1 + beta + gamma))


@given(channels=st.lists(st.floats(-10, 10), min_size=2, max_size=6))
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_channels_are_independent(channels):
    """A vector of channels equals the channels stepped one by one."""
    p = psta_params(20.0, 8.0, 0.4, 10.0, 5.0, 3.0, 1e-2)
    sig = np.array(channels)
    sv, uv = psta_step(p, psta_init(p, sig.shape), sig)
    for i, s in enumerate(channels):
        s1, u1 = psta_step(p, psta_init(p), s)
        assert float(uv[i]) == pytest.approx(float(u1), abs=1e-14)
        assert float(sv.a[i]) == pytest.approx(float(s1.a), abs=1e-14)


def test_nan_sigma_keeps_state_and_output():
    law = psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3)
    u1 = law.step(0.3)
    before = law.state
    for bad in (math.nan, math.inf, -math.inf):
        assert law.step(bad) == u1
        assert all(float(a) == float(b) for a, b in zip(law.state, before, strict=True))
    assert law.nonfinite_inputs == 3
    vec = psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3)
    u = vec.step(np.array([0.3, math.nan]))
    assert math.isfinite(u[0]) and u[1] == 0.0


BAD = [0.0, -1.0, math.nan, math.inf, -math.inf]
GOOD = dict(K=20.0, B=8.0, H=0.4, F1=10.0, F2=5.0, F=20.0, h=1e-3)


@pytest.mark.parametrize("name", list(GOOD))
@pytest.mark.parametrize("value", BAD)
def test_psta_bad_parameters_raise_naming_them(name, value):
    must_raise = (
        math.isnan(value) or math.isinf(value) or value < 0
        or (value == 0 and name in ("B", "F", "h"))
    )
    kwargs = dict(GOOD, **{name: value})
    if must_raise:
        with pytest.raises(ValueError, match=f"'{name}'"):
            psta.PSTA(**kwargs)
    else:
        psta.PSTA(**kwargs)


@pytest.mark.parametrize("name,value", [("h", 0.0), ("B", -1.0), ("K", -1.0), ("F", 0.0),
                                        ("L", math.nan), ("H", math.inf)])
def test_psmc_bad_parameters_raise(name, value):
    kwargs = dict(K=20.0, B=8.0, H=0.4, F=20.0, h=1e-3, L=0.0, **{})
    kwargs[name] = value
    with pytest.raises(ValueError, match=f"'{name}'"):
        psta.PSMC(**kwargs)


@pytest.mark.parametrize("name,value", [("h", -1.0), ("k1", math.nan), ("k2", -2.0),
                                        ("F", 0.0), ("b", 0.0)])
def test_sta_bad_parameters_raise(name, value):
    kwargs = dict(k1=1.0, k2=1.0, h=1e-3, F=5.0, b=1.0)
    kwargs[name] = value
    with pytest.raises(ValueError, match=f"'{name}'"):
        psta.STA(**kwargs)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="'scheme'"):
        psta.PSTA(**GOOD, scheme="rk4")
    with pytest.raises(ValueError, match="'saturated_proxy'"):
        psta.PSTA(**GOOD, saturated_proxy="free")
    with pytest.raises(ValueError, match="'K'"):
        psta.PSTA(**dict(GOOD, K="abc"))


def test_wrapper_reset_and_batch():
    law = psta.PSTA(K=[20, 10], B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3)
    u = law.step([0.1, 0.2])
    assert u.shape == (2,)
    law.reset()
    assert float(np.max(np.abs(np.asarray(law.state.a)))) == 0.0


def test_wrapper_equals_the_pure_step_with_vector_input_bounds_and_new_params():
    """GIVEN the stateful wrapper with scalar gains
    WHEN it is fed a vector, then run-time bounds, then new parameters
    THEN every output equals the pure step's, state carried the same way."""
    law = psta.PSTA(**GOOD)
    p = psta_params(*(GOOD[k] for k in ("K", "B", "H", "F1", "F2", "F", "h")))
    sig = np.array([0.3, -0.2, 0.05])
    s = psta_init(p, sig.shape)
    for k in range(5):
        bounds = (-1.0, 2.0) if k >= 3 else (None, None)
        s, u = psta_step(p, s, sig * (k + 1), *bounds)
        np.testing.assert_array_equal(law.step(sig * (k + 1), *bounds), np.asarray(u))
    law.params = p2 = psta_params(5.0, 2.0, 0.1, 1.0, 1.0, 3.0, 1e-2)
    s, u = psta_step(p2, s, sig)
    np.testing.assert_array_equal(law.step(sig), np.asarray(u))
