"""The one validation error of psta, and how its messages echo a value.

Every refused value -- a scenario or spec field, a controller gain, a vehicle
or law parameter, an argument of the public API, a command-line value --
raises :class:`ValidationError` (a ``ValueError``), whose message names
where the value came from, the field, the value, what is allowed and, for a
misspelt name, the name probably meant::

    scenario hover.toml field 'trajectory.kind': 'circel'; allowed: one of ['circle', ...];
    did you mean 'circle'?

A message echoes a value briefly (:func:`shown`: at most :data:`SHOWN_CHARS`
characters, then its shape) and escapes control characters (:func:`escaped`),
so it stays one line.
"""

from __future__ import annotations

import reprlib
from typing import Any

REQUIRED = object()  #: the value of a missing field (its message says "missing")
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


def closest(name, known) -> str | None:
    """The one of ``known`` closest to a misspelt ``name`` (``difflib``, ratio >= 0.6), or None."""
    import difflib

    if not isinstance(name, str):
        return None
    close = difflib.get_close_matches(name, [str(k) for k in known], n=1, cutoff=0.6)
    return close[0] if close else None


def suggestion(name, known) -> str:
    """``"; did you mean 'x'?"`` for :func:`closest` of ``name`` in ``known``, or ``""``."""
    close = closest(name, known)
    return f"; did you mean '{close}'?" if close else ""


class ValidationError(ValueError):
    """A refused value: ``field`` of ``where`` holds ``value``; ``allowed`` says what would do.

    Parameters
    ----------
    where : str
        What holds the field: ``"scenario hover.toml"``, ``"controller 'psta' gains"``,
        ``"vehicle"``, ``"--set"``; ``""`` when the caller names it (the message then
        starts with ``field``).
    field : str
        The field's dotted name in ``where``'s own terms (``trajectory.kind``, ``mass_kg``).
    value
        The value given (:data:`REQUIRED`: none was).
    allowed : str
        What is allowed, as a phrase (``"a finite number > 0"``).
    suggestion : str, optional
        The name probably meant, for a misspelt key or name (:func:`closest`).
    """

    def __init__(self, where: str, field: str, value: Any, allowed: str,
                 suggestion: str | None = None):
        self.where, self.field, self.value, self.allowed = where, field, value, allowed
        self.suggestion = suggestion
        echo = "missing" if value is REQUIRED else shown(value)
        head = f"{escaped(where)} field" if where else "field"
        tail = f"; did you mean '{escaped(suggestion)}'?" if suggestion else ""
        super().__init__(f"{head} '{escaped(field)}': {echo}; allowed: {allowed}{tail}")

    def __reduce__(self):  # pickled across processes (Dask workers) with its fields
        return (type(self), (self.where, self.field, self.value, self.allowed,
                             self.suggestion))

    def replace(self, **changes) -> ValidationError:
        """The same error with some of ``where``, ``field``, ``value``, ``allowed`` and
        ``suggestion`` changed (a caller naming the field in its own terms)."""
        parts = {k: getattr(self, k) for k in ("where", "field", "value", "allowed",
                                               "suggestion")}
        return ValidationError(**{**parts, **changes})

    def renamed(self, names: dict) -> ValidationError:
        """The same error with the field in another caller's name (``{name: its name}``)."""
        return self.replace(field=names.get(self.field, self.field))
