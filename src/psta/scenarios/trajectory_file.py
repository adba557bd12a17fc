"""The trajectory file reader: CSV rows ``t, x, y, z[, yaw]``, checked with errors naming the row.

The ``csv`` trajectory kind (:func:`psta.scenarios.trajectories.sampled`) interpolates
the rows :func:`read_samples` returns.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

CSV_COLUMNS = {"t": "t", "t_s": "t", "x": "x", "x_m": "x", "y": "y", "y_m": "y", "z": "z",
               "z_m": "z", "yaw": "yaw", "yaw_rad": "yaw"}
MAX_CSV_ROWS = 1_000_000  #: data rows a trajectory file may have
CSV_ALLOWED = ("comma-separated rows t [s], x, y, z [m][, yaw [rad]] (4 or 5 finite numbers, "
               "t strictly increasing, at least 2 rows), an optional first header line naming "
               "the columns (t, x, y, z[, yaw]; t_s, x_m, ... also), '#' comments")


class Samples(NamedTuple):
    """Rows of a trajectory file."""

    t: np.ndarray  #: (n,) s, strictly increasing
    p: np.ndarray  #: (n, 3) m
    yaw: np.ndarray | None  #: (n,) rad, or None without a yaw column


def read_samples(path, where: str, field: str = "trajectory.file",
                 position_limit_m: float = 1.0e4) -> Samples:
    """Read and check a trajectory CSV file (:data:`CSV_ALLOWED`).

    Raises :class:`~psta.schema.SchemaError` on ``field`` naming the file,
    the row (data rows counted from 1, with the file's line number) and the
    column of the first problem, and what is allowed.
    """
    from pathlib import Path

    from psta.schema import SchemaError, Verbatim, shown

    def fail(what: str, allowed: str = CSV_ALLOWED):
        raise SchemaError(where, field, Verbatim(f"{path}: {what}"), allowed)

    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise SchemaError(where, field, Verbatim(f"{path}: cannot be read "
                                                 f"({exc.__class__.__name__})"),
                          "an existing, readable UTF-8 CSV file") from None
    names, rows, lines = None, [], []
    for lineno, line in enumerate(text.splitlines(), 1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        cells = [c.strip() for c in body.split(",")]
        at = f"row {len(rows) + 1} (line {lineno})"
        if names is None and not rows and not all(_is_float(c) for c in cells):
            names = [CSV_COLUMNS.get(c.lower(), c) for c in cells]
            if len(cells) not in (4, 5) or sorted(names) not in (
                    sorted("txyz"), sorted([*"txyz", "yaw"])):
                fail(f"header (line {lineno}) names the columns {shown(cells)}",
                     "a header naming t, x, y, z and optionally yaw once each")
            continue
        if len(cells) not in (4, 5):
            fail(f"{at} has {len(cells)} columns", "4 or 5 columns: t, x, y, z[, yaw]")
        want = len(names) if names else len(rows[0]) if rows else len(cells)
        if len(cells) != want:
            fail(f"{at} has {len(cells)} columns, the {'header' if names else 'first row'} "
                 f"{want}", f"every row with {want} columns")
        cols = names or ["t", "x", "y", "z", "yaw"][: len(cells)]
        vals = []
        for name, cell in zip(cols, cells, strict=True):
            if not _is_float(cell):
                fail(f"{at} column '{name}': {shown(cell)} is not a number")
            x = float(cell)
            if not np.isfinite(x):
                fail(f"{at} column '{name}': {shown(cell)} is not finite")
            if name in ("x", "y", "z") and abs(x) > position_limit_m:
                fail(f"{at} column '{name}': {x:g} m", f"positions within +-{position_limit_m:g} m")
            vals.append(x)
        rows.append(vals)
        lines.append(lineno)
        if len(rows) > MAX_CSV_ROWS:
            fail(f"more than {MAX_CSV_ROWS} rows", f"at most {MAX_CSV_ROWS} rows")
    if len(rows) < 2:
        fail(f"{len(rows)} data row{'s' if len(rows) != 1 else ''}", "at least 2 rows")
    cols = names or ["t", "x", "y", "z", "yaw"][: len(rows[0])]
    arr = np.asarray(rows, float)
    col = {name: arr[:, i] for i, name in enumerate(cols)}
    t = col["t"]
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        k = int(bad[0]) + 1
        fail(f"row {k + 1} (line {lines[k]}) column 't': {float(t[k])!r} s is not after the "
             f"previous row's {float(t[k - 1])!r} s",
             "strictly increasing times (" + CSV_ALLOWED + ")")
    return Samples(t, np.stack([col["x"], col["y"], col["z"]], axis=1), col.get("yaw"))


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
