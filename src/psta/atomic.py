"""Atomic outputs: files and whole results folders.

A utility of every layer (like :mod:`psta.schema`).

A file is written to a temporary sibling, fsynced, then renamed onto its
name: a reader (or a run killed with SIGKILL) sees either the previous file
or the complete new one, never a truncated file.

A results folder (:func:`atomic_dir`) is written as a whole into a temporary
sibling folder ``.NAME.tmp-*`` and swapped in at the end, with Linux's
``renameat2(RENAME_EXCHANGE)`` where it exists (one atomic step: the old
folder and the new trade places, then the old one is deleted), else by two
renames.  An interrupted or failed run leaves the previous folder as it was,
byte for byte, and no stale files of an earlier run survive in the new one.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import json
import os
import shutil
import tempfile
from pathlib import Path

TMP_MARK = ".tmp-"  #: infix of the temporary sibling of a results folder


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; on success rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 -> the usual mode of a new file
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_text(path, text: str) -> None:
    """Atomically write ``text`` to ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path, obj) -> None:
    """Atomically write ``obj`` as indented JSON (NaN written as null)."""
    write_text(path, json.dumps(_finite(obj), indent=2, sort_keys=False) + "\n")


def _finite(obj):
    if isinstance(obj, float) and obj != obj:
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically (``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, exchange = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), exchange)
    return rc == 0


def new_sibling_dir(path) -> Path:
    """Create the temporary sibling folder a results folder ``path`` is written into.

    Raises ``OSError`` when ``path`` cannot be written (a file in the way, a
    read-only or full file system): the caller's preflight.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}{TMP_MARK}"))


def swap_in(tmp: Path, path) -> None:
    """Make the finished folder ``tmp`` the folder ``path`` (module docstring)."""
    path = Path(path)
    for f in sorted(tmp.rglob("*")):
        if f.is_file():
            with open(f, "rb+") as fh:
                os.fsync(fh.fileno())
    if path.is_dir() and not path.is_symlink():
        if _exchange(tmp, path):
            shutil.rmtree(tmp, ignore_errors=True)
            return
        old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.old-"))
        old.rmdir()
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
        return
    os.replace(tmp, path)


@contextlib.contextmanager
def atomic_dir(path, tmp: Path | None = None):
    """Yield a temporary sibling folder; on success it replaces ``path`` as a whole.

    ``tmp`` may be a folder made earlier by :func:`new_sibling_dir` (a
    preflight).  On any exception, ``KeyboardInterrupt`` included, the
    temporary folder is removed and ``path`` is left as it was.
    """
    tmp = tmp if tmp is not None else new_sibling_dir(path)
    try:
        yield tmp
        swap_in(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
