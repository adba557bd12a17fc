"""psta's caches on disk stay bounded: the least recently used files go first.

psta keeps four caches (``~/.cache/psta`` by default): JAX's persistent
compilation cache (``$PSTA_JAX_CACHE``), the lowered loop programs in its
``programs/`` folder (:mod:`psta.sim.programs`), the native libraries
(``$PSTA_NATIVE_CACHE``, :mod:`psta._native`) and the writable copies of the
Crazyflie firmware (:mod:`psta.crazyflie.firmware`, one folder each, counted
whole by :func:`prune_folders`).  Each is held under
``$PSTA_CACHE_MAX_MB`` megabytes (default :data:`DEFAULT_MAX_MB`; ``0`` or a
negative value: no limit).  JAX bounds its own cache
(``jax_compilation_cache_max_size``: it orders its entries by an ``-atime`` file
beside each, which :func:`jax_access_times` adds to entries written without
one, by a JAX that did not bound the cache); for the other two, a file is touched
when it is used (:func:`used`) and, after a new file is written,
:func:`prune` removes the least recently used ones until the folder fits.  A
file used in the last :data:`KEEP_RECENT_S` seconds is never removed, so a
library another process is about to load stays, and a folder of only recent
files may exceed the limit for that long.  A program that stores many entries
runs unbounded and bounds the caches once afterwards (:func:`prune_jax` for
JAX's), as the test suite does (``tests/conftest.py``).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from pathlib import Path

DEFAULT_MAX_MB = 1024  #: [MB] per cache folder
DEFAULT_JAX_CACHE = "~/.cache/psta/jax"  #: JAX's persistent compilation cache of psta's programs
KEEP_RECENT_S = 3600.0  #: [s] a file used this recently is kept whatever the size


def jax_cache_dir() -> str:
    """``$PSTA_JAX_CACHE`` (empty: no persistent cache) or :data:`DEFAULT_JAX_CACHE`."""
    return os.environ.get("PSTA_JAX_CACHE", DEFAULT_JAX_CACHE)


def max_bytes() -> int:
    """``$PSTA_CACHE_MAX_MB`` (default :data:`DEFAULT_MAX_MB`) in bytes; ``-1``: no limit.

    A value that is not a number is the default (a cache limit never stops a run).
    """
    try:
        mb = float(os.environ.get("PSTA_CACHE_MAX_MB", DEFAULT_MAX_MB))
    except ValueError:
        mb = DEFAULT_MAX_MB
    return int(mb * 1e6) if mb > 0 else -1


def used(path: Path) -> None:
    """Mark ``path`` as just used (its modification time: what :func:`prune` orders by)."""
    with contextlib.suppress(OSError):
        os.utime(path)


def prune(folder: Path, patterns: tuple[str, ...], limit: int | None = None,
          now: float | None = None) -> list[Path]:
    """Remove the least recently used files of ``folder`` matching ``patterns`` until the
    matching files total at most ``limit`` bytes (default :func:`max_bytes`).

    Files modified within :data:`KEEP_RECENT_S` of ``now`` stay.  Returns the removed
    files; a file that vanishes or cannot be removed meanwhile is skipped.
    """
    limit = max_bytes() if limit is None else limit
    if limit < 0:
        return []
    files = []
    for pattern in patterns:
        for path in Path(folder).glob(pattern):
            with contextlib.suppress(OSError):
                st = path.stat()
                files.append((st.st_mtime, st.st_size, path))
    return _remove_oldest(files, limit, now)


def prune_jax(folder: Path, limit: int | None = None, now: float | None = None) -> list[Path]:
    """Hold JAX's compilation cache in ``folder`` under ``limit`` bytes (default
    :func:`max_bytes`) in one pass: the entries (``KEY-cache``) least recently used first
    (the later of its modification time and that of its ``KEY-atime``), each with its
    access time; recent entries stay as in :func:`prune`.  Returns the entries removed.

    JAX's own eviction lists the whole folder at every entry it stores; a process storing
    many entries (the test suite) leaves the cache unbounded and calls this once.
    """
    limit = max_bytes() if limit is None else limit
    if limit < 0:
        return []
    files = []
    for path in Path(folder).glob("*-cache"):
        with contextlib.suppress(OSError):
            st = path.stat()
            try:
                used_at = max(st.st_mtime, _access_time(path).stat().st_mtime)
            except OSError:
                used_at = st.st_mtime
            files.append((used_at, st.st_size, path))
    removed = _remove_oldest(files, limit, now)
    for path in removed:
        with contextlib.suppress(OSError):
            _access_time(path).unlink()
    return removed


def prune_folders(folder: Path, pattern: str, limit: int | None = None,
                  now: float | None = None) -> list[Path]:
    """Remove the least recently used subfolders of ``folder`` matching ``pattern``, each
    with all it holds, until they total at most ``limit`` bytes (default
    :func:`max_bytes`); a subfolder's last use is its own modification time
    (:func:`used`), and recent ones stay as in :func:`prune`.  Returns those removed."""
    limit = max_bytes() if limit is None else limit
    if limit < 0:
        return []
    folders = []
    for path in Path(folder).glob(pattern):
        with contextlib.suppress(OSError):
            if path.is_dir() and not path.is_symlink():
                folders.append((path.stat().st_mtime, _size_of(path), path))
    return _remove_oldest(folders, limit, now, remove=_remove_folder)


def _remove_folder(path: Path) -> None:
    """``path`` renamed aside first (a reader finds it whole or not at all), then removed."""
    aside = path.with_name(f".{path.name}.removing-{os.getpid()}")
    os.replace(path, aside)
    shutil.rmtree(aside, ignore_errors=True)


def _size_of(folder: Path) -> int:
    """[bytes] the files under ``folder`` (symbolic links not followed)."""
    total = 0
    for dirpath, _, filenames in os.walk(folder):
        for name in filenames:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(dirpath, name)).st_size
    return total


def _access_time(entry: Path) -> Path:
    """The ``KEY-atime`` file beside JAX's cache entry ``KEY-cache``."""
    return entry.with_name(entry.name[: -len("cache")] + "atime")


def _remove_oldest(files: list, limit: int, now: float | None,
                   remove=Path.unlink) -> list[Path]:
    """``remove`` the ``(last used, size, path)`` entries, oldest first, until their total is
    at most ``limit``, keeping those used within :data:`KEEP_RECENT_S` of ``now``."""
    now = time.time() if now is None else now
    total = sum(size for _, size, _ in files)
    removed = []
    for used_at, size, path in sorted(files, key=lambda f: f[0]):
        if total <= limit or now - used_at < KEEP_RECENT_S:
            break
        with contextlib.suppress(OSError):
            remove(path)
            removed.append(path)
            total -= size
    return removed


def jax_access_times(folder: Path) -> int:
    """Give each entry of JAX's compilation cache in ``folder`` (``KEY-cache``) that has no
    access time (``KEY-atime``: nanoseconds, 8 bytes little-endian) its modification time as
    one; returns how many were added.  JAX's eviction reads every entry's access time and,
    missing one, stores nothing new."""
    folder = Path(folder)
    try:
        names = set(os.listdir(folder))  # one listing: this runs at every process's start
    except OSError:
        return 0
    added = 0
    for name in names:
        key = name[: -len("-cache")]
        if not name.endswith("-cache") or key + "-atime" in names:
            continue
        with contextlib.suppress(OSError):
            mtime = (folder / name).stat().st_mtime_ns
            (folder / (key + "-atime")).write_bytes(mtime.to_bytes(8, "little"))
            added += 1
    return added
