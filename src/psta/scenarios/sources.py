"""Scenario sources: built-in names and TOML files, ``extends`` and ``--set`` overrides.

``read_source`` parses a built-in name (``psta list``) or a TOML path into a
dict, following ``extends`` chains (tables merge onto the base; another
``kind`` or a ``replace`` list replaces a table whole); ``apply_overrides``
applies ``key=value`` strings, and ``apply_values`` the same keys with values (a
sweep sample's).  ``read_toml`` reads every TOML file psta takes (scenarios, specs).
Validation happens later, in :mod:`psta.scenarios.loader`.
"""

from __future__ import annotations

import copy
import functools
import tomllib
from importlib import resources
from pathlib import Path

from psta.core.errors import closest
from psta.schema import SchemaError, merge, shown

DATA = "psta.scenarios.data"


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return list(_builtin_names())


@functools.cache
def _builtin_names() -> tuple[str, ...]:  # the package's files: listed once per process
    return tuple(sorted(p.name[:-5] for p in resources.files(DATA).iterdir()
                        if p.name.endswith(".toml")))


MAX_EXTENDS = 8  #: files an ``extends`` chain may pass through above the first
MAX_FILE_BYTES = 16 * 2**20  #: size of a scenario or spec file (long paths belong in a CSV file)


def read_toml(path, where: str) -> dict:
    """The TOML file ``path`` parsed (a scenario's, or a sweep or tuning spec's).

    Every problem is a :class:`~psta.core.errors.ValidationError` of ``where``: field
    ``<file>`` (missing, larger than :data:`MAX_FILE_BYTES`, not UTF-8) or ``<toml>``.
    """
    path = Path(path)
    if not path.is_file():
        raise SchemaError(where, "<file>", str(path), "an existing TOML file")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise SchemaError(where, "<file>", f"{path.stat().st_size} bytes",
                          f"a file of at most {MAX_FILE_BYTES // 2**20} MiB (a long "
                          "trajectory belongs in a kind = 'csv' file)")
    try:
        text = path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError) as exc:
        raise SchemaError(where, "<file>", str(path),
                          f"a readable UTF-8 TOML file ({exc.__class__.__name__})") from exc
    return _parsed(text, where)


def _parsed(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SchemaError(where, "<toml>", str(exc), "valid TOML") from exc


def read_source(source: str) -> tuple[dict, str]:
    """Parse a built-in name or a TOML path into a dict; ``(data, where)``.

    A file may start from another scenario with ``extends = "NAME or path"``
    (relative paths are relative to the file); its tables are merged onto
    the base, arrays and values replace the base's.  A table replaces the
    base's table whole when its ``kind`` differs from the base's (a circle
    becomes a helix without the circle's keys), or when it is named in the
    file's top-level ``replace = ["trajectory", "controllers.psta", ...]``.
    A relative ``trajectory.file`` is relative to the file that names it.
    Chains are at most :data:`MAX_EXTENDS` deep and without cycles.
    """
    data, chain = read_chain(source)
    return data, chain[0][1]


def read_chain(source: str, _seen: tuple = ()) -> tuple[dict, list[tuple[dict, str]]]:
    """:func:`read_source`'s data and its ``extends`` chain: ``[(own data, where), ...]``
    from ``source`` to its first base, each file's own keys (for :func:`holder`)."""
    path = Path(source)
    if source in builtin_names():
        where = source
        data = _parsed(resources.files(DATA).joinpath(f"{source}.toml").read_text(),
                       f"scenario {where}")
    elif path.suffix == ".toml" or path.exists():
        data, where = read_toml(path, f"scenario '{source}'"), str(path)
    else:
        raise SchemaError("scenario", "<name>", source,
                          f"a TOML path or one of {builtin_names()}",
                          closest(source, builtin_names()))
    _resolve_files(data, Path(str(resources.files(DATA))) if where == source and
                   source in builtin_names() else path.parent)
    base = data.pop("extends", None)
    replace = data.pop("replace", [])
    if base is None:
        if replace:
            raise SchemaError(f"scenario {where}", "replace", replace,
                              "only in a file that extends another scenario")
        return data, [(data, where)]
    seen = (*_seen, _identity(source))
    if not isinstance(base, str):
        raise SchemaError(f"scenario {where}", "extends", base,
                          "the name or path of another scenario (a string)")
    if base not in builtin_names() and not Path(base).is_absolute() and source not in \
            builtin_names():
        base = str(path.parent / base)
    if _identity(base) in seen:
        raise SchemaError(f"scenario {where}", "extends", base, "a scenario not already in "
                          f"this chain (a cycle back to {base})")
    if len(seen) > MAX_EXTENDS:
        raise SchemaError(f"scenario {where}", "extends", base,
                          f"a chain of at most {MAX_EXTENDS} extends (this file is "
                          f"{len(seen) - 1} below the scenario given)")
    parent, chain = read_chain(base, seen)
    return merge(_without(parent, data, replace, where), data), [(data, where), *chain]


def _identity(source: str) -> str:
    """The same scenario's one name: a built-in's name, or a file's resolved path."""
    return source if source in builtin_names() else str(Path(source).resolve())


def holder(chain: list[tuple[dict, str]], overrides, field: str) -> str:
    """The ``where`` of the file in ``chain`` that holds ``field``'s value (dotted, list
    items by index or ``[i]``): the most derived file with the deepest part of its path;
    the first file's when ``--set`` gave it (``overrides``) or nobody holds it."""
    parts = field.replace("[", ".").replace("]", "").split(".")
    for item in overrides:
        key = item.partition("=")[0].strip().split(".")
        if key[:len(parts)] == parts[:len(key)]:
            return chain[0][1]
    best, where = 0, chain[0][1]
    for own, name in chain:
        node, depth = own, 0
        for part in parts:
            if isinstance(node, dict) and part in node:
                node = node[part]
            elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
            else:
                break
            depth += 1
        if depth > best:
            best, where = depth, name
    return where


def _resolve_files(data: dict, folder: Path) -> None:
    """Make a relative ``trajectory.file`` relative to the scenario file's folder."""
    traj = data.get("trajectory")
    if not isinstance(traj, dict) or not isinstance(traj.get("file"), str):
        return
    if not Path(traj["file"]).is_absolute():
        traj["file"] = str(folder / traj["file"])


def _without(parent: dict, data: dict, replace, where: str) -> dict:
    """``parent`` without the tables ``data`` replaces whole (:func:`read_source`)."""
    if not isinstance(replace, list) or not all(isinstance(r, str) for r in replace):
        raise SchemaError(f"scenario {where}", "replace", replace,
                          "an array of table names, e.g. [\"trajectory\", \"controllers.psta\"]")
    out = dict(parent)
    for key, table in data.items():
        old = out.get(key)
        if isinstance(table, dict) and isinstance(old, dict) and "kind" in table \
                and table["kind"] != old.get("kind"):
            out.pop(key)
    for name in replace:
        mine = data
        for part in name.split("."):
            mine = mine.get(part) if isinstance(mine, dict) else None
        if not isinstance(mine, dict):
            raise SchemaError(f"scenario {where}", "replace", name,
                              "names of tables this file itself gives")
        out = _drop(out, name.split("."))
    return out


def _drop(tree: dict, parts: list[str]) -> dict:
    """A copy of ``tree`` without the nested key ``parts``."""
    out = dict(tree)
    if len(parts) == 1:
        out.pop(parts[0], None)
    elif isinstance(out.get(parts[0]), dict):
        out[parts[0]] = _drop(out[parts[0]], parts[1:])
    return out


def parse_value(text: str):
    """A ``--set`` value: TOML syntax (``1e3``, ``[1, 2]``, ``true``, ``"x"``) or a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides, where: str = "--set") -> dict:
    """Apply ``key=value`` strings to a nested dict (copying what it changes)."""
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise SchemaError(where, item, item, "key=value")
        _set(data, key, parse_value(raw), raw, where)
    return data


def apply_values(data: dict, values: dict, where: str) -> dict:
    """``data`` with ``values`` (``{dotted key: value}``) set as :func:`apply_overrides` sets
    a ``--set key=value`` (copying what it changes): a sweep sample's changes."""
    data = copy.deepcopy(data)
    for key, value in values.items():
        _set(data, key, value, value, where)
    return data


def _set(data: dict, key: str, value, given, where: str) -> None:
    """Set the dotted ``key`` of ``data`` (list items by index) to ``value``; errors echo
    ``given``."""
    parts = key.strip().split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            node = node[_index(where, key, part, node)]
        else:
            if part not in node:
                node[part] = [] if parts[i + 1].isdigit() else {}
            node = node[part]
        if not isinstance(node, dict | list):
            raise SchemaError(where, key, given,
                              f"a path through tables and lists; {'.'.join(parts[:i + 1])!r} "
                              f"is a value ({shown(node)}), not a table or a list")
    last = parts[-1]
    if isinstance(node, list):
        node[_index(where, key, last, node)] = value
    else:
        node[last] = value


def _index(where, key, part, node):
    if not part.isdigit() or int(part) >= len(node):
        raise SchemaError(where, key, part, f"an index below {len(node)}")
    return int(part)
