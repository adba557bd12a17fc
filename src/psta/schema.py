"""Declarative validation of nested configuration data (scenario files, gains, sweeps).

A schema is a dict from key to :class:`Field` or to a nested schema dict.
:func:`validate` returns a new dict with defaults filled in and values
converted, or raises :class:`SchemaError` naming the dotted field, the
value and what is allowed.  Unknown keys are errors.  A message echoes a
value briefly (:func:`shown`: at most :data:`SHOWN_CHARS` characters, then its
shape) and escapes control characters (:func:`escaped`), so it stays one line.
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass
from typing import Any

REQUIRED = object()
SHOWN_CHARS = 80  #: longest echo of a value in a message, characters (then its shape)


def escaped(text: str) -> str:
    """``text`` with control and other non-printable characters escaped (``\\n``, ``\\x00``)."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def _shape(value) -> str:
    """What ``value`` is: ``"a list of 3 items"``, ``"a list of shape 3 x 2"``,
    ``"a table of 4 keys"``, ``"a string of 90 characters"``."""
    if isinstance(value, str):
        return f"a string of {len(value)} characters"
    if isinstance(value, dict):
        return f"a table of {len(value)} keys"
    dims, node = [], value
    while isinstance(node, list | tuple):
        dims.append(len(node))
        if not node or any(not isinstance(x, list | tuple) or len(x) != len(node[0])
                           for x in node):
            break
        node = node[0]
    return (f"a list of {dims[0]} items" if len(dims) == 1
            else "a list of shape " + " x ".join(map(str, dims)))


class Verbatim(str):
    """A value the program composed (``"file.csv: row 3 column 'x'"``), echoed whole by
    :func:`shown`; whoever composes it bounds the parts that came from the user."""


def shown(value) -> str:
    """A value as a message echoes it: its ``repr`` (control characters escaped), cut to
    :data:`SHOWN_CHARS` characters and followed by its shape or length when longer
    (a :class:`Verbatim` text whole)."""
    if isinstance(value, Verbatim):
        return escaped(value)
    brief = reprlib.Repr()
    brief.maxlevel, brief.maxstring, brief.maxother = 4, 2 * SHOWN_CHARS, 2 * SHOWN_CHARS
    brief.maxlist = brief.maxtuple = brief.maxdict = SHOWN_CHARS // 2
    text = escaped(brief.repr(value))
    if len(text) <= SHOWN_CHARS and "..." not in text:
        return text
    return f"{text[:SHOWN_CHARS - 3]}... ({_shape(value)})"


class SchemaError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""

    def __init__(self, where: str, field: str, value: Any, allowed: str):
        self.where, self.field, self.value, self.allowed = where, field, value, allowed
        echo = "missing" if value is REQUIRED else shown(value)
        super().__init__(f"{escaped(where)} field '{escaped(field)}': {echo}; "
                         f"allowed: {allowed}")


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


def suggestion(name: str, known) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``known`` to a misspelt ``name``, or ``""``."""
    import difflib

    if not isinstance(name, str):
        return ""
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
