"""Shared by the loader, sweep and tune tests: fuzz strategies for TOML-like values, the
fuzz check (accepted or a SchemaError, never another exception), and the check that a bad
spec names its field."""

import contextlib
import copy

import pytest
from hypothesis import strategies as st

from psta.cli import main
from psta.schema import SchemaError

#: scalars a TOML file or a --set can hold, and a few that it cannot (None, NaN, inf,
#: integers beyond the float range)
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
#: nested lists and tables of ``scalars``
values = st.recursive(scalars, lambda c: st.one_of(st.lists(c, max_size=4),
                                                   st.dictionaries(st.text(max_size=6), c,
                                                                   max_size=4)), max_leaves=12)


def accepted_or_schema_error(fn) -> None:
    """Call ``fn``: it may return or raise :class:`SchemaError`; anything else propagates."""
    with contextlib.suppress(SchemaError):
        fn()


def assert_names_field(load, command: str, path, field: str, out_dir, capsys) -> None:
    """``load(path)`` raises naming ``field``; ``psta COMMAND path`` exits 2 saying so,
    without a traceback and without creating ``out_dir``."""
    with pytest.raises(SchemaError) as err:
        load(path)
    assert f"field '{field}'" in str(err.value)
    assert main([command, str(path), "--out", str(out_dir)]) == 2
    msg = capsys.readouterr().err
    assert msg.startswith(f"psta: error: {command} ") and field in msg and "Traceback" not in msg
    assert not out_dir.exists()


def put_at(tree: dict, path: str, value) -> dict:
    """``tree`` with ``value`` at ``path``, creating tables (list items by index)."""
    out = copy.deepcopy(tree)
    node, parts = out, path.split(".")
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
    if isinstance(node, list):
        node[int(parts[-1])] = value
    else:
        node[parts[-1]] = value
    return out
