"""Validation of law parameters at construction time (outside ``jit``).

Every public law validates its concrete parameters once, when its parameter
record is built, and raises :class:`ValueError` naming the offending
parameter.  The jitted step functions then assume valid parameters.
"""

from __future__ import annotations

import numpy as np


def check(law: str, name: str, value, *, low: float, strict: bool, allow_inf: bool = False):
    """Return ``value`` as a float64 array after checking its range.

    Parameters
    ----------
    law, name : str
        Used in the error message (``"PSTA parameter 'B' ..."``).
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
    ValueError
        If any element is NaN, infinite (unless allowed) or out of range.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{law} parameter '{name}' must be a real number, got {value!r}") from exc
    op = ">" if strict else ">="
    allowed = f"{op} {low:g}" + ("" if allow_inf else " and finite")
    if np.any(np.isnan(arr)) or (not allow_inf and np.any(np.isinf(arr))):
        raise ValueError(f"{law} parameter '{name}' must be {allowed}, got {value!r}")
    bad = arr <= low if strict else arr < low
    if np.any(bad):
        raise ValueError(f"{law} parameter '{name}' must be {allowed}, got {value!r}")
    return arr


def check_choice(law: str, name: str, value: str, choices: tuple[str, ...]) -> str:
    """Check that a string option is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{law} option '{name}' must be one of {choices}, got {value!r}")
    return value
