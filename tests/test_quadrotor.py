"""Oracles of the rigid-body plant: equilibria, closed forms, invariants, actuators."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from psta._jax import jax, jnp
from psta.core.types import Wrench
from psta.geometry import so3
from psta.vehicles.presets import preset, quad_params
from psta.vehicles.quadrotor import (
    _exp_e3,
    actuate,
    hover_rotor_speed,
    quad_state,
    quad_step,
)
from psta.vehicles.rotors import rotor_speed_command


def run(params, state, cmd, dt, n, substeps=1, external=None):
    kw = {} if external is None else {"external": external}

    @jax.jit
    def go(state):
        def body(s, k):
            s, _ = quad_step(params, s, cmd, k * dt, dt, substeps, **kw)
            return s, None

        return jax.lax.scan(body, state, jnp.arange(n))[0]

    return go(state)


@pytest.mark.parametrize("name,tol", [("paper", 1e-12), ("platform", 1e-12),
                                      ("hummingbird", 1e-9)])
def test_hover_is_an_exact_equilibrium(name, tol):
    """20 s of hover; with rotors the inverse allocation's round-off (1e-20 N m of moment)
    is all that moves the vehicle, hence the looser bound there."""
    p = preset(name)
    s0 = quad_state(p=(1.0, -2.0, 3.0), rotor_speed=hover_rotor_speed(p))
    s = run(p, s0, Wrench(p.mass * p.g, jnp.zeros(3)), 0.01, 2000, substeps=4)
    assert np.max(np.abs(s.p - s0.p)) < tol
    assert np.max(np.abs(s.v)) < tol and np.max(np.abs(s.w)) < tol
    assert np.max(np.abs(s.R - np.eye(3))) < tol


def test_free_fall_matches_closed_form():
    p = quad_params(mass=2.0, J=(0.1, 0.1, 0.2))
    v0 = jnp.array([1.0, -0.5, 2.0])
    s = run(p, quad_state(v=v0), Wrench(0.0, jnp.zeros(3)), 0.01, 300)
    T = 3.0
    expected = np.asarray(v0) * T - 0.5 * 9.81 * T**2 * np.array([0, 0, 1])
    assert np.allclose(s.p, expected, atol=1e-10)
    assert np.allclose(s.v, np.asarray(v0) - 9.81 * T * np.array([0, 0, 1]), atol=1e-10)


def test_drag_decay_matches_closed_form():
    """Thrust balancing gravity, drag D: v(t) = v0 exp(-D t / m)."""
    p = quad_params(mass=3.81, J=(0.1, 0.1, 0.1), drag=0.85)
    v0 = jnp.array([2.0, -1.0, 0.0])
    s = run(p, quad_state(v=v0), Wrench(p.mass * p.g, jnp.zeros(3)), 0.01, 500)
    assert np.allclose(s.v, np.asarray(v0) * np.exp(-0.85 * 5.0 / 3.81), atol=1e-9)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_constant_torque_spin_about_a_principal_axis(axis):
    """w = (M/J) t and R = exp(1/2 (M/J) t^2 e_axis)."""
    J = np.array([0.06, 0.12, 0.13])
    p = quad_params(mass=1.0, J=J, g=1e-9)
    M = np.zeros(3)
    M[axis] = 0.02
    T = 2.0
    s = run(p, quad_state(), Wrench(0.0, jnp.asarray(M)), 0.001, 2000)
    alpha = M[axis] / J[axis]
    assert float(s.w[axis]) == pytest.approx(alpha * T, abs=1e-12)
    expected = so3.exp(jnp.asarray(np.eye(3)[axis] * 0.5 * alpha * T**2))
    assert np.max(np.abs(s.R - expected)) < 1e-10


def test_rotation_stays_orthonormal_over_1e5_steps():
    p = preset("platform")
    s0 = quad_state(w=(3.0, -2.0, 5.0))
    s = run(p, s0, Wrench(p.mass * p.g, jnp.array([0.01, -0.02, 0.005])), 1e-3, 100_000)
    assert float(so3.orthonormality_error(s.R)) < 1e-9
    assert abs(float(jnp.linalg.det(s.R)) - 1.0) < 1e-9


@given(theta=st.lists(st.floats(-3.0, 3.0).filter(lambda v: v == 0.0 or abs(v) > 1e-150),
                      min_size=3, max_size=3))  # products stay normal (XLA flushes)
def test_body_z_of_a_stage_is_the_third_column_of_exp_bit_for_bit(theta):
    theta = jnp.asarray(theta)
    assert np.array_equal(np.asarray(_exp_e3_jit(theta)), np.asarray(_exp_jit(theta))[:, 2])


_exp_e3_jit, _exp_jit = jax.jit(_exp_e3), jax.jit(so3.exp)


def test_torque_free_rotation_conserves_energy_and_momentum():
    p = quad_params(mass=1.0, J=(0.06, 0.12, 0.13), g=1e-9)
    s0 = quad_state(w=(1.0, 0.1, 2.0))
    s = run(p, s0, Wrench(0.0, jnp.zeros(3)), 1e-3, 5000)
    J = np.asarray(p.J)

    def energy(st):
        return 0.5 * np.asarray(st.w) @ J @ np.asarray(st.w)

    def momentum(st):
        return np.asarray(st.R) @ J @ np.asarray(st.w)

    assert energy(s) == pytest.approx(energy(s0), rel=1e-9)
    assert np.allclose(momentum(s), momentum(s0), atol=1e-9)


@given(T=st.floats(1.0, 20.0), M=st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3))
def test_allocation_and_inverse_round_trip(T, M):
    p = preset("hummingbird")
    vec = jnp.concatenate([jnp.array([T]), jnp.asarray(M)])
    speed = rotor_speed_command(p.allocation_inv, vec, jnp.inf)
    back = p.allocation @ (speed * speed)
    sq = p.allocation_inv @ vec
    if bool(jnp.all(sq >= 0)):
        assert np.allclose(back, vec, atol=1e-9)


def test_rotor_speed_limit_and_asymmetric_lag():
    p = preset("hummingbird")
    speed0 = jnp.full(4, 400.0)
    sp, applied = actuate(p, speed0, Wrench(1e3, jnp.zeros(3)), 1e-3)
    assert np.allclose(sp, 400.0 + (838.0 - 400.0) * (1 - np.exp(-1e-3 / 0.0125)))
    sp, _ = actuate(p, speed0, Wrench(0.0, jnp.zeros(3)), 1e-3)
    assert np.allclose(sp, 400.0 * np.exp(-1e-3 / 0.025))
    assert float(applied.thrust) <= 4 * 8.54858e-06 * 838.0**2 + 1e-9


def test_paper_eq2_layout_signs():
    """Eq. (2): rotor 1 (+x) pitches negative, rotor 4 (+y) rolls positive."""
    p = preset("hummingbird")
    A = np.asarray(p.allocation)
    assert A[2, 0] < 0 and A[1, 1] > 0 and np.allclose(A[0], 8.54858e-06)
    assert A[3, 0] > 0 and A[3, 1] < 0  # RotorS: cw rotors (+-x) give +z reaction


def test_wrench_clamps():
    p = preset("paper")
    _, w = actuate(p, jnp.zeros(4), Wrench(100.0, jnp.array([5.0, -5.0, 1.0])), 0.01)
    assert float(w.thrust) == 40.0 and np.allclose(w.moment, [2.0, -2.0, 1.0])


def test_bad_vehicle_parameters_raise():
    with pytest.raises(ValueError, match="'mass'"):
        quad_params(mass=-1.0, J=(1, 1, 1))
    with pytest.raises(ValueError, match="'J'"):
        quad_params(mass=1.0, J=(1, -1, 1))
    with pytest.raises(ValueError, match="'preset'"):
        preset("blimp")
