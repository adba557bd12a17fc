"""Whether a vehicle can exist and fly: the one validator of every vehicle's parameters.

:func:`psta.vehicles.presets.quad_params` (every preset, a preset with
overrides, and the physical description of :mod:`psta.vehicles.physical`)
checks through these functions, so a value refused on one path is refused on
all.  Errors are :class:`~psta.core.errors.ValidationError` (a ``ValueError``,
``PhysicalError`` here) of ``where = "vehicle"``, named after the physical
description's fields (``mass_kg``, ``inertia_kgm2``, ``thrust_min_N`` ...), which a
scenario's ``[vehicle]`` table uses too.

Facts: an inertia tensor is symmetric positive definite and its principal
moments satisfy the triangle inequalities :math:`J_1 \\le J_2 + J_3` (and
cyclic), since :math:`J_1 + J_2 - J_3 = 2 \\int z^2 dm \\ge 0` in principal
axes (e.g. Goldstein, *Classical Mechanics*, ch. 5); a vehicle can hover
only when its thrust range holds its weight, :math:`T_{min} \\le m g \\le
T_{max}`.
"""

from __future__ import annotations

import numpy as np

from psta.core.errors import ValidationError

INERTIA_RANGE_KGM2 = (1e-12, 1e6)  #: bounds on a principal moment of inertia, kg m^2
TRIANGLE_RTOL = 1e-9  #: relative slack of the triangle inequalities (a flat plate: equality)


#: the validation error (:class:`psta.core.errors.ValidationError`) under the name its
#: callers catch (``except PhysicalError``): the same class; this module raises it with
#: ``where = "vehicle"`` and the physical description's field names
PhysicalError = ValidationError
WHERE = "vehicle"  #: the ``where`` of this module's errors


def number(field: str, value, low: float = 0.0, strict: bool = True,
           allow_inf: bool = False) -> float:
    """``value`` as a float: a real number (not a bool), ``> low`` (``>=`` unless strict)."""
    op = ">" if strict else ">="
    allowed = f"a {'finite ' if not allow_inf else ''}number {op} {low:g}"
    try:
        if isinstance(value, bool | str):
            raise TypeError(value)
        x = float(value)
    except (TypeError, ValueError):
        raise ValidationError(WHERE, field, value, allowed) from None
    if np.isnan(x) or (np.isinf(x) and not allow_inf) or (x <= low if strict else x < low):
        raise ValidationError(WHERE, field, value, allowed)
    return x


def inertia_matrix(value) -> np.ndarray:
    """The 3 x 3 inertia (kg m^2) from 3 principal moments or a matrix, checked physical.

    Finite, symmetric, principal moments within :data:`INERTIA_RANGE_KGM2`
    (so the eigen-decomposition is well posed) and satisfying the triangle
    inequalities (module docstring).
    """
    lo, hi = INERTIA_RANGE_KGM2
    shape = "3 principal moments or a symmetric 3 x 3 matrix, kg m^2"
    try:
        if isinstance(value, str | bool | dict):
            raise TypeError(value)
        J = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValidationError(WHERE, "inertia_kgm2", value, shape) from None
    if J.shape not in ((3,), (3, 3)):
        raise ValidationError(WHERE, "inertia_kgm2", value, shape)
    Jm = np.diag(J) if J.shape == (3,) else J
    if not (np.all(np.isfinite(Jm)) and np.all(np.abs(Jm) <= hi)):
        raise ValidationError(WHERE, "inertia_kgm2", value,
                              f"{shape}, entries finite and within +-{hi:g}")
    if not np.allclose(Jm, Jm.T, rtol=1e-9, atol=0.0):
        raise ValidationError(WHERE, "inertia_kgm2", value,
                              f"{shape} (this one is not symmetric)")
    moments = np.linalg.eigvalsh(0.5 * (Jm + Jm.T))
    if not np.all((moments >= lo) & (moments <= hi)):
        raise ValidationError(WHERE, "inertia_kgm2", value, f"positive-definite: principal "
                              f"moments from {lo:g} to {hi:g} kg m^2 (these are "
                              f"{moments.tolist()})")
    big = moments[-1]
    if big > (moments[0] + moments[1]) * (1.0 + TRIANGLE_RTOL):
        raise ValidationError(WHERE, "inertia_kgm2", value, "principal moments each at most "
                              "the sum of the other two (a rigid body's; these are "
                              f"{moments.tolist()}: {big:g} > {moments[0]:g} + "
                              f"{moments[1]:g})")
    return Jm


def thrust_range(mass: float, g: float, thrust_min: float, thrust_max: float,
                 rotors: bool) -> None:
    """``thrust_min < thrust_max`` and the weight within them (module docstring).

    ``thrust_max`` is the usable one (the rotors' authority when smaller).
    """
    if np.isnan(thrust_min) or thrust_min == np.inf:
        raise ValidationError(WHERE, "thrust_min_N", thrust_min, "a number below thrust_max_N")
    if not thrust_max > thrust_min:
        raise ValidationError(WHERE, "thrust_min_N", thrust_min,
                              f"below thrust_max_N = {thrust_max:g} N")
    weight = mass * g
    if thrust_min > weight:
        raise ValidationError(WHERE, "thrust_min_N", thrust_min,
                              f"<= the weight m g = {weight:.4g} N (mass_kg {mass:g} x "
                              f"gravity_m_s2 {g:g}): with a higher thrust floor the vehicle "
                              "cannot hover")
    if thrust_max < weight:
        source = "its rotors' full-speed thrust" if rotors else "thrust_max_N"
        raise ValidationError(WHERE, "mass_kg" if rotors else "thrust_max_N",
                              mass if rotors else thrust_max,
                              f"a vehicle that can hover: the weight m g = {weight:.4g} N "
                              f"exceeds {source}, {thrust_max:.4g} N")
