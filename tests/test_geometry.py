"""SO(3) helpers: round trips and the attitude error."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from psta._jax import jax, jnp
from psta.geometry import so3

vec = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)
#: the JAX paths compiled once for the property tests' many examples
exp, log, to_quaternion, from_quaternion, from_euler_zyx = (jax.jit(f) for f in (
    so3.exp, so3.log, so3.to_quaternion, so3.from_quaternion, so3.from_euler_zyx))
orthonormality_error, to_euler_zyx, attitude_error = (jax.jit(f) for f in (
    so3.orthonormality_error, so3.to_euler_zyx, so3.attitude_error))


@given(phi=vec)
def test_exp_log_round_trip(phi):
    phi = np.asarray(phi)
    if np.linalg.norm(phi) < np.pi - 1e-3:
        assert np.allclose(log(exp(phi)), phi, atol=1e-9)
    assert float(orthonormality_error(exp(phi))) < 1e-14


@given(rpy=st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3))
def test_euler_round_trip(rpy):
    assert np.allclose(to_euler_zyx(from_euler_zyx(jnp.asarray(rpy))), rpy, atol=1e-9)


@given(phi=vec)
def test_quaternion_matches_rotation(phi):
    R = np.asarray(exp(jnp.asarray(phi)))
    w, x, y, z = np.asarray(to_quaternion(R))
    Rq = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    assert np.allclose(Rq, R, atol=1e-12) and w >= 0


@given(axis=vec, angle=st.floats(-1.5, 1.5))
def test_attitude_error_is_sin_theta_axis(axis, angle):
    a = np.asarray(axis)
    if np.linalg.norm(a) < 1e-3:
        return
    a = a / np.linalg.norm(a)
    Rd = exp(jnp.array([0.3, -0.2, 1.0]))
    R = Rd @ exp(jnp.asarray(angle * a))
    assert np.allclose(attitude_error(R, Rd), np.sin(angle) * a, atol=1e-12)


def test_hat_vee():
    w = jnp.array([1.0, -2.0, 3.0])
    x = jnp.array([0.5, 0.1, -0.7])
    assert np.allclose(so3.hat(w) @ x, np.cross(w, x))
    assert np.allclose(so3.vee(so3.hat(w)), w)


def test_wrap_angle_hand_values_in_jax_and_numpy():
    # GIVEN angles whose wrapped values are known by hand
    a = np.array([1.5 * np.pi, -1.5 * np.pi, 0.25, np.pi, -np.pi, 7.0 * np.pi])
    expected = np.array([-0.5 * np.pi, 0.5 * np.pi, 0.25, np.pi, -np.pi, np.pi])
    # WHEN wrapped with either array module
    host, traced = so3.wrap_angle(a, xp=np), so3.wrap_angle(jnp.asarray(a))
    # THEN both give them, and the NumPy path stays NumPy (host loops: the MPC, metrics)
    assert isinstance(host, np.ndarray)
    assert np.allclose(host, expected, atol=1e-12) and np.allclose(traced, expected, atol=1e-12)


@given(rpy=st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3))
def test_euler_numpy_path_matches_jax_path(rpy):
    R = np.asarray(so3.from_euler_zyx(jnp.asarray(rpy)))
    host = so3.to_euler_zyx(R, xp=np)
    assert isinstance(host, np.ndarray)
    assert np.allclose(host, so3.to_euler_zyx(jnp.asarray(R)), atol=1e-12)
    assert np.allclose(host, rpy, atol=1e-9)


@given(rpy=st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3))
def test_quaternion_and_rotation_numpy_paths_match_the_jax_paths(rpy):
    # GIVEN an attitude from Euler angles (either array module)
    R = so3.from_euler_zyx(np.asarray(rpy), xp=np)
    assert isinstance(R, np.ndarray)
    assert np.allclose(R, from_euler_zyx(jnp.asarray(rpy)), atol=1e-14)
    # WHEN its quaternion is taken on the host (the TUM export) and in JAX
    q = so3.to_quaternion(R, xp=np)
    # THEN both agree, the scalar part is not negative and the rotation comes back
    assert isinstance(q, np.ndarray) and q[0] >= 0.0
    assert np.allclose(q, to_quaternion(jnp.asarray(R)), atol=1e-14)
    assert np.allclose(from_quaternion(jnp.asarray(q)), R, atol=1e-12)


def _right_jacobian(phi):
    """The right Jacobian of SO(3), written independently of psta (its inverse is under test)."""
    t = np.linalg.norm(phi)
    K = np.asarray(so3.hat(phi))
    return np.eye(3) - (1 - np.cos(t)) / t**2 * K + (t - np.sin(t)) / t**3 * (K @ K)


jr_inv, hat_squared = jax.jit(so3.right_jacobian_inv), jax.jit(so3.hat_squared)


@given(phi=vec)
def test_inverse_right_jacobian_undoes_the_right_jacobian(phi):
    phi = np.asarray(phi)
    if not 1e-3 < np.linalg.norm(phi) < 3.0:  # away from the series and from 2 pi
        return
    assert np.allclose(_right_jacobian(phi) @ np.asarray(jr_inv(phi)), np.eye(3), atol=1e-10)


def test_inverse_right_jacobian_by_hand():
    # GIVEN phi = theta e3: phi^ e1 = theta e2 and (phi^)^2 e1 = -theta^2 e1
    theta = 0.3
    c = 1 / theta**2 - (1 + np.cos(theta)) / (2 * theta * np.sin(theta))
    # WHEN applied to e1; THEN e1 + theta/2 e2 - c theta^2 e1
    got = np.asarray(jr_inv(np.array([0.0, 0.0, theta]))) @ np.array([1.0, 0.0, 0.0])
    assert np.allclose(got, [1 - c * theta**2, theta / 2, 0.0], atol=1e-15)
    # and at zero it is the identity (the series branch)
    assert np.array_equal(np.asarray(jr_inv(np.zeros(3))), np.eye(3))


#: components whose products stay normal (XLA flushes subnormals, NumPy keeps them)
normal = st.floats(-3.0, 3.0).filter(lambda v: v == 0.0 or abs(v) > 1e-150)


@given(w=st.lists(normal, min_size=3, max_size=3))
def test_hat_squared_is_the_product_of_hats_bit_for_bit(w):
    K = np.asarray(so3.hat(np.asarray(w)))
    KK = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):  # the product's sums in their order, zeros included
            KK[i, j] = (K[i, 0] * K[0, j] + K[i, 1] * K[1, j]) + K[i, 2] * K[2, j]
    assert np.array_equal(np.asarray(hat_squared(np.asarray(w))), KK)
