"""Declarative validation of nested configuration data (scenario files, gains, sweeps).

A schema is a dict from key to :class:`Field` or to a nested schema dict.
:func:`validate` returns a new dict with defaults filled in and values
converted, or raises :class:`~psta.core.errors.ValidationError` (``SchemaError``
here) naming the dotted field, the value and what is allowed.  Unknown keys are
errors.  Messages echo values as :mod:`psta.core.errors` does (:func:`shown`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from psta.core.errors import (  # noqa: F401 -- schema's own names since before psta.core
    REQUIRED,
    SHOWN_CHARS,
    ValidationError,
    Verbatim,
    closest,
    escaped,
    shown,
    suggestion,
)

#: the validation error (:class:`psta.core.errors.ValidationError`) under its first name,
#: kept for the callers that catch or raise ``SchemaError``: the same class
SchemaError = ValidationError


@dataclass(frozen=True)
class Field:
    """One value: ``kind`` in {"float", "int", "str", "bool", "floats", "any"}.

    ``floats`` is a list of floats of length ``size`` (or any length when
    ``size`` is None, from ``min_size`` to ``max_size``); a scalar is broadcast when
    ``broadcast`` is set.  ``low``/``high`` bound numbers (``strict`` for
    open bounds); ``choices`` restricts strings.
    """

    kind: str
    default: Any = REQUIRED
    low: float | None = None
    high: float | None = None
    strict: bool = False
    choices: tuple | None = None
    size: int | None = None
    min_size: int = 0
    max_size: int | None = None
    broadcast: bool = False
    allow_inf: bool = False
    doc: str = ""

    def allowed(self) -> str:
        """Human-readable description of the allowed values."""
        if self.kind == "str":
            return f"one of {list(self.choices)}" if self.choices else "a string"
        if self.kind == "bool":
            return "true or false"
        if self.kind == "any":
            return self.doc or "any value"
        rng = []
        if self.low is not None:
            rng.append(f"{'>' if self.strict else '>='} {self.low:g}")
        if self.high is not None:
            rng.append(f"<= {self.high:g}")
        num = "an integer" if self.kind == "int" else (
            "a finite number" if not self.allow_inf else "a number")
        text = num + (" " + " and ".join(rng) if rng else "")
        if self.kind == "floats":
            n = f"{self.size}" if self.size else f"at least {self.min_size}" + (
                f" and at most {self.max_size}" if self.max_size else "")
            text = f"a list of {n} numbers, each {text.removeprefix('a ')}"
            if self.broadcast:
                text += " (or one number for all)"
        return text

    def convert(self, where: str, name: str, value):
        """Check and convert ``value``; raise :class:`SchemaError` when invalid."""
        def err(given=value) -> SchemaError:  # built only when raised: messages cost
            return SchemaError(where, name, given, self.allowed())

        if self.kind == "any":
            return value
        if self.kind == "str":
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise err()
            return value
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise err()
            return value
        if self.kind == "floats":
            if self.broadcast and _is_number(value):
                value = [value] * (self.size or 1)
            if not isinstance(value, list | tuple):
                raise err()
            if (self.size and len(value) != self.size) or len(value) < self.min_size \
                    or (self.max_size and len(value) > self.max_size):
                raise err()
            return [self._number(err, v) for v in value]
        return self._number(err, value)

    def _number(self, err, v):
        if not _is_number(v) or (self.kind == "int" and not isinstance(v, int)):
            raise err()
        try:
            x = int(v) if self.kind == "int" else float(v)
        except OverflowError:  # an integer beyond the float range
            raise err() from None
        if math.isnan(x) or (math.isinf(x) and not self.allow_inf):
            raise err()
        if self.low is not None and (x <= self.low if self.strict else x < self.low):
            raise err()
        if self.high is not None and x > self.high:
            raise err()
        return x


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def validate(schema: dict, data, where: str, prefix: str = "", partial: bool = False) -> dict:
    """Validate ``data`` against ``schema`` (see module docstring).

    ``partial``: check only the keys present (unknown keys, values), fill in
    nothing -- for tables whose defaults are only known later (controller
    gains, resolved against a vehicle when the controller is built).
    """
    if not isinstance(data, dict):
        raise SchemaError(where, prefix.rstrip(".") or "<root>", data, "a table")
    unknown = sorted(set(data) - set(schema))
    if unknown:
        raise SchemaError(where, prefix + unknown[0], data[unknown[0]],
                          f"known keys here are {sorted(schema)}", closest(unknown[0], schema))
    out = {}
    for key, spec in schema.items():
        name = prefix + key
        if isinstance(spec, dict):
            if key in data or not partial:
                out[key] = validate(spec, data.get(key, {}), where, name + ".", partial)
        elif key in data:
            out[key] = spec.convert(where, name, data[key])
        elif partial:
            continue
        elif spec.default is REQUIRED:
            raise SchemaError(where, name, REQUIRED, spec.allowed())
        else:
            out[key] = spec.default
    return out


def merge(base: dict, override: dict) -> dict:
    """Recursive dict merge: values of ``override`` win; nested dicts merge."""
    out = dict(base)
    for k, v in override.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out
