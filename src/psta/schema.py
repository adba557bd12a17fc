"""Declarative validation of nested configuration data (scenario files, gains, sweeps).

A schema is a dict from key to :class:`Field` or to a nested schema dict.
:func:`validate` returns a new dict with defaults filled in and values
converted, or raises :class:`SchemaError` naming the dotted field, the
value and what is allowed.  Unknown keys are errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

REQUIRED = object()


class SchemaError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""

    def __init__(self, where: str, field: str, value: Any, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        shown = "missing" if value is REQUIRED else repr(value)
        super().__init__(f"{where} field '{field}': {shown}; allowed: {allowed}")


@dataclass(frozen=True)
class Field:
    """One value: ``kind`` in {"float", "int", "str", "bool", "floats", "any"}.

    ``floats`` is a list of floats of length ``size`` (or any length when
    ``size`` is None, at least ``min_size``); a scalar is broadcast when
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
            n = f"{self.size}" if self.size else f"at least {self.min_size}"
            text = f"a list of {n} numbers, each {text.removeprefix('a ')}"
            if self.broadcast:
                text += " (or one number for all)"
        return text

    def convert(self, where: str, name: str, value):
        """Check and convert ``value``; raise :class:`SchemaError` when invalid."""
        err = SchemaError(where, name, value, self.allowed())
        if self.kind == "any":
            return value
        if self.kind == "str":
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise err
            return value
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise err
            return value
        if self.kind == "floats":
            if self.broadcast and _is_number(value):
                value = [value] * (self.size or 1)
            if not isinstance(value, list | tuple):
                raise err
            if (self.size and len(value) != self.size) or len(value) < self.min_size:
                raise err
            return [self._number(err, v) for v in value]
        return self._number(err, value)

    def _number(self, err, v):
        if not _is_number(v) or (self.kind == "int" and not isinstance(v, int)):
            raise err
        try:
            x = int(v) if self.kind == "int" else float(v)
        except OverflowError:  # an integer beyond the float range
            raise err from None
        if math.isnan(x) or (math.isinf(x) and not self.allow_inf):
            raise err
        if self.low is not None and (x <= self.low if self.strict else x < self.low):
            raise err
        if self.high is not None and x > self.high:
            raise err
        return x


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def suggestion(name: str, known) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``known`` to a misspelt ``name``, or ``""``."""
    import difflib

    close = difflib.get_close_matches(str(name), [str(k) for k in known], n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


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
                          f"known keys here are {sorted(schema)}"
                          + suggestion(unknown[0], schema))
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
