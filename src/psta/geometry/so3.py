"""SO(3) helpers: hat/vee, exponential and logarithm maps, attitude errors, Euler angles.

Conventions: ``R`` maps body to world (columns are the body axes in world
coordinates); world z up, body FLU (x forward, y left, z up).  Euler angles
are ZYX (yaw, pitch, roll applied as ``R = Rz(yaw) Ry(pitch) Rx(roll)``) and
returned in the order ``(roll, pitch, yaw)``.  All functions broadcast over
leading batch axes.
"""

from __future__ import annotations

from psta._jax import jnp


def hat(w):
    """Skew-symmetric matrix ``w^`` with ``hat(w) @ x = w × x``."""
    w = jnp.asarray(w)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2
    )


def vee(S):
    """Inverse of :func:`hat` (uses the antisymmetric part of ``S``)."""
    S = jnp.asarray(S)
    return 0.5 * jnp.stack(
        [S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]], -1
    )


def _sinc_terms(theta2):
    """``sin(t)/t`` and ``(1 - cos t)/t^2`` as functions of ``t^2``, series near 0."""
    small = theta2 < 1e-8
    t2 = jnp.where(small, 1.0, theta2)
    t = jnp.sqrt(t2)
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(t)) / t2)
    return a, b


def hat_squared(w):
    """``(w^)^2 = w w^T - |w|^2 I``, entry by entry.

    Each entry sums the products of ``hat(w) @ hat(w)`` in their order, those of
    the matrices' zeros left out: the same values for finite ``w``, at a third of
    the operations.
    """
    w = jnp.asarray(w)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    xy, xz, yz = x * y, x * z, y * z  # products commute exactly: (w^)^2 is symmetric
    return jnp.stack([jnp.stack([-(z * z + y * y), xy, xz], -1),
                      jnp.stack([xy, -(z * z + x * x), yz], -1),
                      jnp.stack([xz, yz, -(y * y + x * x)], -1)], -2)


def exp(phi):
    """Rodrigues' formula: ``exp(phi^) = I + a phi^ + b phi^2``."""
    phi = jnp.asarray(phi)
    th2 = jnp.sum(phi * phi, -1)
    a, b = _sinc_terms(th2)
    K = hat(phi)
    eye = jnp.broadcast_to(jnp.eye(3), K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * hat_squared(phi)


def log(R):
    """Rotation vector ``phi`` with ``exp(phi^) = R`` (angle in ``[0, pi]``).

    Accurate near the identity; near ``pi`` it uses the symmetric part of
    ``R`` to recover the axis.
    """
    R = jnp.asarray(R)
    cos = jnp.clip(0.5 * (jnp.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    theta = jnp.arccos(cos)
    v = vee(R)  # = sin(theta) * axis
    sin = jnp.sin(theta)
    near0 = theta < 1e-6
    near_pi = theta > jnp.pi - 1e-3
    scale = jnp.where(near0, 1.0 + theta**2 / 6.0, theta / jnp.where(near0, 1.0, sin))
    generic = scale[..., None] * v
    # near pi: axis from the diagonal of (R + I)/2 = a a^T (sign fixed by v)
    B = 0.5 * (R + jnp.eye(3))
    diag = jnp.sqrt(jnp.clip(jnp.diagonal(B, axis1=-2, axis2=-1), 0.0, None))
    i = jnp.argmax(diag, -1)
    idx = jnp.broadcast_to(i[..., None, None], (*B.shape[:-1], 1))
    col = jnp.take_along_axis(B, idx, axis=-1)[..., 0]
    axis = col / jnp.linalg.norm(col, axis=-1, keepdims=True)
    sgn = jnp.where(jnp.sum(axis * v, -1) < 0.0, -1.0, 1.0)
    return jnp.where(near_pi[..., None], (theta * sgn)[..., None] * axis, generic)


def right_jacobian_inv(phi):
    """Inverse right Jacobian of SO(3), ``theta_dot = Jr^{-1}(theta) omega``.

    .. math:: J_r^{-1}(\\phi) = I + \\tfrac12 \\phi^\\wedge
        + \\Big(\\frac{1}{\\theta^2} - \\frac{1 + \\cos\\theta}{2\\theta\\sin\\theta}\\Big)
          (\\phi^\\wedge)^2

    Used by the Runge-Kutta-Munthe-Kaas integrator (series below 1e-4 rad).
    """
    phi = jnp.asarray(phi)
    th2 = jnp.sum(phi * phi, -1)
    small = th2 < 1e-8
    t2 = jnp.where(small, 1.0, th2)
    t = jnp.sqrt(t2)
    c = jnp.where(small, 1.0 / 12.0 + th2 / 720.0,
                  1.0 / t2 - (1.0 + jnp.cos(t)) / (2.0 * t * jnp.sin(t)))
    K = hat(phi)
    eye = jnp.broadcast_to(jnp.eye(3), K.shape)
    return eye + 0.5 * K + c[..., None, None] * hat_squared(phi)


def attitude_error(R, R_d):
    """Lee et al. 2010 attitude error ``e_R = 1/2 (R_d^T R - R^T R_d)^vee`` (actual - desired).

    For ``R = R_d exp(theta a^)`` it is ``sin(theta) a``.  (:func:`vee` takes
    the antisymmetric part, so ``1/2 (E - E^T)^vee = vee(E)``.)
    """
    return vee(jnp.swapaxes(R_d, -1, -2) @ R)


def orthonormality_error(R):
    """``max |R^T R - I|``: distance of ``R`` from SO(3)'s constraint."""
    return jnp.max(jnp.abs(jnp.swapaxes(R, -1, -2) @ R - jnp.eye(3)), axis=(-2, -1))


def from_euler_zyx(rpy, xp=jnp):
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` from ``rpy = (roll, pitch, yaw)``, rad (``xp``: the
    array module, as in :func:`to_euler_zyx`)."""
    rpy = xp.asarray(rpy)
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp, cy, sy = xp.cos(r), xp.sin(r), xp.cos(p), xp.sin(p), xp.cos(y), xp.sin(y)
    return xp.stack(
        [
            xp.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            xp.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            xp.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )


def to_euler_zyx(R, xp=jnp):
    """``(roll, pitch, yaw)`` of ``R = Rz Ry Rx``; pitch in ``[-pi/2, pi/2]``.

    ``xp`` is the array module (``jax.numpy``, or ``numpy`` for host code such
    as the MPC's NumPy loop).
    """
    R = xp.asarray(R)
    roll = xp.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = xp.arcsin(xp.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = xp.arctan2(R[..., 1, 0], R[..., 0, 0])
    return xp.stack([roll, pitch, yaw], -1)


def to_quaternion(R, xp=jnp):
    """Unit quaternion ``(w, x, y, z)`` of ``R`` (Shepperd's method, ``w >= 0``; ``xp``: the
    array module, as in :func:`to_euler_zyx`)."""
    R = xp.asarray(R)
    tr = xp.trace(R, axis1=-2, axis2=-1)
    d = xp.diagonal(R, axis1=-2, axis2=-1)
    cand = xp.stack([tr, d[..., 0], d[..., 1], d[..., 2]], -1)
    i = xp.argmax(cand, -1)
    w0 = xp.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                   R[..., 1, 0] - R[..., 0, 1]], -1)
    x0 = xp.stack([R[..., 2, 1] - R[..., 1, 2], 1 + 2 * d[..., 0] - tr,
                   R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1)
    y0 = xp.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0],
                   1 + 2 * d[..., 1] - tr, R[..., 1, 2] + R[..., 2, 1]], -1)
    z0 = xp.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0],
                   R[..., 1, 2] + R[..., 2, 1], 1 + 2 * d[..., 2] - tr], -1)
    q = xp.choose(i[..., None], [w0, x0, y0, z0], mode="clip")
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    return xp.where(q[..., :1] < 0.0, -q, q)


def from_quaternion(q):
    """``R`` (body -> world) of a unit quaternion ``(w, x, y, z)``, Hamilton, scalar first.

    The quaternion is normalised first; ``q`` and ``-q`` give the same ``R``.
    """
    q = jnp.asarray(q)
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def wrap_angle(a, xp=jnp):
    """Wrap angles (rad) to ``[-pi, pi]`` (``pi`` and ``-pi`` map to themselves).

    ``xp`` is the array module (``jax.numpy``, or ``numpy`` for host code).
    """
    return xp.arctan2(xp.sin(a), xp.cos(a))
