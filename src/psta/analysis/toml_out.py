"""Nested dicts written as TOML text: exact (files to load again) or rounded (for reading).

``digits=None`` writes every float as ``repr`` (it loads back bit for bit);
``digits=4`` writes 4 significant figures, for reports.  TOML has no null:
``None`` values are left out (psta's schemas read a missing key as its
default, so the text still loads to the same configuration).
"""

from __future__ import annotations

import json
import math
import re

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _float(x: float, digits: int | None) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = repr(x) if digits is None else f"{x:.{digits}g}"
    return text if any(c in text for c in ".en") else text + ".0"


def _string(text: str) -> str:
    """A TOML basic string: JSON's escapes (all valid in TOML) for quotes, backslashes and
    control characters, DEL escaped too, every other character as it is."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_value(x, digits: int | None = None) -> str:
    """``x`` (number, bool, string, list of them) written as a TOML value."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return _float(x, digits)
    if isinstance(x, str):
        return _string(x)
    if isinstance(x, list | tuple):
        return "[" + ", ".join(toml_value(v, digits) for v in x) + "]"
    if isinstance(x, dict):
        items = [f"{toml_key(k)} = {toml_value(v, digits)}" for k, v in x.items()
                 if v is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise TypeError(f"no TOML value for {x!r}")


def toml_key(key) -> str:
    """A TOML key: bare when it can be, else quoted."""
    key = str(key)
    return key if _BARE_KEY.fullmatch(key) else _string(key)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(e, dict) for e in v)


def _lines(d: dict, prefix: str, digits: int | None, array: bool) -> list[str]:
    values = [f"{toml_key(k)} = {toml_value(v, digits)}" for k, v in d.items()
              if v is not None and not isinstance(v, dict) and not _is_table_array(v)]
    subs = [(k, v) for k, v in d.items() if isinstance(v, dict) or _is_table_array(v)]
    lines = []
    if prefix and (values or array or not subs):
        lines.append(f"[[{prefix}]]" if array else f"[{prefix}]")
    lines += values
    for k, v in subs:
        name = f"{prefix}.{toml_key(k)}" if prefix else toml_key(k)
        for entry, is_array in ([(v, False)] if isinstance(v, dict) else
                                [(e, True) for e in v]):
            block = _lines(entry, name, digits, is_array)
            lines += ["", *block] if lines else block
    return lines


def toml_document(d: dict, prefix: str = "", digits: int | None = None) -> str:
    """``d`` as a TOML document (under the table ``prefix`` when given).

    Plain values first, then one ``[table]`` per nested dict and one
    ``[[table]]`` per dict of a list of dicts, in ``d``'s order.
    """
    return "\n".join(_lines(d, prefix, digits, False)) + "\n"
