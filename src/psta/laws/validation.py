"""Validation of law parameters at construction time (outside ``jit``).

Every public law validates its concrete parameters once, when its parameter
record is built, and raises :class:`~psta.core.errors.ValidationError` (a
``ValueError``) whose ``where`` is the law and whose ``field`` the offending
parameter.  The jitted step functions then assume valid parameters.
"""

from __future__ import annotations

import numpy as np

from psta.core.arrays import f64
from psta.core.errors import ValidationError, closest


def check(law: str, name: str, value, *, low: float, strict: bool, allow_inf: bool = False):
    """Return ``value`` as a float64 array after checking its range.

    Parameters
    ----------
    law, name : str
        The error's ``where`` and ``field`` (``"PSTA field 'B': ..."``).
    value : float or array_like
        Scalar or per-channel values.
    low : float
        Lower bound.
    strict : bool
        ``True`` for ``value > low``, ``False`` for ``value >= low``.
    allow_inf : bool
        Accept ``+inf`` (used for "no saturation").

    Raises
    ------
    ValidationError
        If any element is NaN, infinite (unless allowed) or out of range.
    """
    op = ">" if strict else ">="
    allowed = f"real numbers {op} {low:g}" + ("" if allow_inf else ", finite")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValidationError(law, name, value, allowed) from exc
    if np.any(np.isnan(arr)) or (not allow_inf and np.any(np.isinf(arr))):
        raise ValidationError(law, name, value, allowed)
    bad = arr <= low if strict else arr < low
    if np.any(bad):
        raise ValidationError(law, name, value, allowed)
    return arr


def checked(law: str, values: dict, positive: tuple[str, ...]) -> dict:
    """``values`` (``{name: value}``, each ``>= 0``, those in ``positive`` ``> 0``), each
    checked by :func:`check` and returned read-only (:func:`psta.core.arrays.f64`)."""
    return {name: f64(check(law, name, value, low=0.0, strict=name in positive))
            for name, value in values.items()}


def check_choice(law: str, name: str, value: str, choices: tuple[str, ...]) -> str:
    """Check that a string option is one of ``choices``."""
    if value not in choices:
        raise ValidationError(law, name, value, f"one of {list(choices)}",
                              closest(value, choices))
    return value
