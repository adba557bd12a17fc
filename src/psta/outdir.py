"""The output folder: what psta may write into, and how a results folder is replaced.

A utility of every layer (like :mod:`psta.atomic`, which writes single files).

Ownership
    psta writes only into a folder it owns.  A folder psta wrote carries a
    marker file ``.psta`` (JSON: the kind of results, ``run``, ``laws``,
    ``demo``, ``sweep``, ``tune`` or ``firmware``, and for replaced folders the list of
    files psta wrote).  ``--out`` may be a missing folder, an empty one, or
    a psta folder of the same kind holding nothing psta did not write;
    anything else is refused before any work (:func:`check_out`), and so are
    the current directory, its parents, the home directory and the root, in
    every case.  A symlink to a folder is followed (the link stays); a
    dangling one is refused.

Replacing a results folder (:func:`results_folder`)
    The new results are written into ``OUT/.psta-tmp-*`` inside the folder
    itself, so a mount point, a bind mount or a symlinked folder works like
    any other (the folder is never renamed).  At the end the entries trade
    places in two journaled phases: (1) the old entries move into
    ``OUT/.psta-old-*``, (2) the new entries move in, the marker last.
    Signals are held during the swap.  A run killed at any moment leaves
    either the previous results or the new ones: the next run on the same
    folder rolls a phase-1 swap back and a phase-2 swap forward, and removes
    any other temporary folder a killed run left (recognised by its prefix
    inside a folder psta owns).

Concurrency
    A run holds an ``flock`` on the folder itself from its preflight to its
    end; a second run on the same folder is refused before any work.  The
    kernel drops the lock with the process, so a crashed or killed run never
    leaves it held, and no lock file is written.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path

from psta.core.errors import ValidationError

MARKER = ".psta"  #: marker file of a folder psta wrote
TMP_PREFIX = ".psta-tmp-"  #: new results being written
OLD_PREFIX = ".psta-old-"  #: previous results during a swap
PHASE1 = ".psta-swap-1"  #: journal in the temporary folder: old entries moving out
PHASE2 = ".psta-swap-2"  #: journal in the temporary folder: new entries moving in
INTERNAL = (MARKER,)  #: psta's own names that are not results
MIN_FREE_BYTES = 50_000_000  #: free space an output folder's file system must have
KINDS = ("run", "laws", "demo", "sweep", "tune", "firmware")
_HELD = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_ACTIVE: list[OutFolder] = []  #: folders being written (a signal handler abandons them)


def _error(out, why: str, allowed: str) -> ValidationError:
    return ValidationError("command line", "--out", str(out), f"{allowed} (this folder {why})")


def _is_internal(name: str) -> bool:
    return name in INTERNAL or name.startswith((TMP_PREFIX, OLD_PREFIX))


def read_marker(folder) -> dict | None:
    """The marker of ``folder`` (None when there is none or it is not psta's)."""
    try:
        data = json.loads((Path(folder) / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("kind") in KINDS else None


def _entries(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if not _is_internal(n))


def _protected(real: Path) -> str | None:
    """Why ``real`` may never be an output folder (None when it may)."""
    cwd = Path.cwd().resolve()
    if real == Path(real.anchor):
        return "is the file system's root"
    if real == cwd:
        return "is the current directory"
    if real in cwd.parents:
        return "is a parent of the current directory"
    with contextlib.suppress(RuntimeError, KeyError):
        if real == Path.home().resolve():
            return "is the home directory"
    return None


def _foreign(folder: Path, kind: str) -> str | None:
    """The first entry of ``folder`` that psta did not write for ``kind`` (None: none)."""
    names = _entries(folder)
    if not names:
        return None
    marker = read_marker(folder)
    if kind == "demo":  # a container of psta folders and the files of its own marker
        own = set(marker.get("files", [])) if marker and marker["kind"] == "demo" else set()
        for n in names:
            if n not in own and not ((folder / n).is_dir() and read_marker(folder / n)):
                return n
        return None
    if marker is None or marker["kind"] != kind:
        return names[0]
    if kind in ("sweep", "tune"):  # written in place; psta never deletes a user's file there
        return None
    listed = set(marker.get("files", []))
    return next((rel for rel in _tree(folder) if rel not in listed), None)


def _tree(folder: Path) -> list[str]:
    """Every file, folder and symlink under ``folder`` but psta's own names, relative."""
    found = []
    for root, dirs, files in os.walk(folder):
        base = Path(root).relative_to(folder)
        if base == Path("."):
            dirs[:] = [d for d in dirs if not _is_internal(d)]
            files = [f for f in files if not _is_internal(f)]
        found += [(base / n).as_posix() for n in (*dirs, *files)]
    return sorted(found)


def check_out(out, kind: str) -> Path:
    """The checks of an output folder that need no writing; returns its real path.

    Raises ``ValueError`` (one line naming ``--out``) when ``out`` is empty,
    protected, a file, under a file, a dangling symlink, on a file system with
    less than ``MIN_FREE_BYTES`` free, or a folder psta may not replace
    (module docstring).
    """
    if kind not in KINDS:
        raise ValidationError("outdir", "kind", kind, f"one of {list(KINDS)}")
    if not str(out).strip():
        raise _error(out, "is empty", "a folder path")
    path = Path(out).expanduser()
    if path.is_symlink() and not path.exists():
        raise _error(out, f"is a symlink to {os.readlink(path)!r}, which does not exist",
                     "a folder, or a symlink to one")
    real = path.resolve()
    why = _protected(real)
    if why:
        raise _error(out, why, "a folder of its own, e.g. results/NAME")
    if real.exists() and not real.is_dir():
        raise _error(out, "is a file", "a folder (created if missing)")
    for parent in real.parents:
        if parent.exists():
            if not parent.is_dir():
                raise _error(out, f"has a parent that is a file, {str(parent)!r}",
                             "a path whose parents are folders")
            free = shutil.disk_usage(parent).free
            if free < MIN_FREE_BYTES:
                raise _error(out, f"has {free / 1e6:.0f} MB free on its file system",
                             f"at least {MIN_FREE_BYTES / 1e6:.0f} MB")
            break
    if real.is_dir():
        first = _foreign(real, kind)
        if first is not None:
            marker = read_marker(real)
            if marker and marker["kind"] != kind:
                what = f"is a psta {marker['kind']} folder"
            elif read_marker(real / first):
                what = f"holds the psta results folder {first!r}"
            else:
                what = f"holds {first!r}, which psta did not write"
            raise _error(out, f"{what}; psta replaces only its own results",
                         f"a missing or empty folder, or a psta {kind} folder")
    return real


class OutFolder:
    """An output folder held by this process: lock, recovery, temporary folder.

    Use :func:`results_folder` (replaced as a whole) or :func:`owned_folder`
    (written in place: sweeps, tuning).
    """

    def __init__(self, out, kind: str, *, replace: bool = True):
        self.path = check_out(out, kind)
        self.label, self.kind, self.replace = str(out), kind, replace
        self.created = not self.path.exists()
        self.tmp: Path | None = None
        self._lock_fd: int | None = None
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._lock()
            recover(self.path)
            check_out(self.path, kind)  # again, under the lock
            if replace:
                self.tmp = Path(tempfile.mkdtemp(dir=self.path, prefix=TMP_PREFIX))
                _chmod_default(self.tmp)
                (self.tmp / ".write-test").write_bytes(b"psta")
                (self.tmp / ".write-test").unlink()
            else:
                _write_marker(self.path, kind, None)
        except OSError as exc:
            self.close()
            raise _error(self.label, f"cannot be written ({exc.strerror or exc})",
                         "a writable folder") from None
        except ValueError:
            self.close()
            raise
        _ACTIVE.append(self)

    def _lock(self) -> None:
        fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise _error(self.label, "is in use by another psta process",
                             "one psta process per folder at a time") from None
            raise
        self._lock_fd = fd

    def commit(self) -> None:
        """Swap the finished temporary folder in (module docstring) and release the folder."""
        if self.tmp is not None:
            _write_marker(self.tmp, self.kind, _tree(self.tmp))
            try:
                with held_signals():
                    _swap(self.path, self.tmp)
            finally:
                self.tmp = None
        self.release()

    def close(self) -> None:
        """Remove what this process left unfinished, then release the folder.

        After :meth:`commit` it only releases; before, the temporary folder goes
        (the previous results stay as they were), and so does the folder itself
        when this process created it and nothing was written into it.
        """
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
        if self.created and self.path.is_dir() and not _entries(self.path):
            with contextlib.suppress(OSError):
                for n in os.listdir(self.path):
                    os.unlink(self.path / n)
                self.path.rmdir()
        self.release()

    def record(self, files: list[str]) -> None:
        """List ``files`` (relative paths) in the marker of a folder written in place."""
        _write_marker(self.path, self.kind, files)

    def release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
        if self in _ACTIVE:
            _ACTIVE.remove(self)


@contextlib.contextmanager
def held_signals():
    """Hold SIGINT, SIGTERM and SIGHUP while the block runs; deliver them after it.

    Python runs signal handlers in the main thread whichever thread received
    the signal, so the handlers themselves are swapped for a recorder (masking
    the main thread alone would not do).  Off the main thread: no change.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    saved = {s: signal.signal(s, lambda signum, frame: caught.append(signum)) for s in _HELD}
    try:
        yield
    finally:
        for s, handler in saved.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in dict.fromkeys(caught):
            signal.raise_signal(s)


def _chmod_default(path: Path) -> None:
    """``mkdtemp``'s 0700 -> the usual mode of a new folder."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o777 & ~umask)


def _write_marker(folder: Path, kind: str, files: list[str] | None) -> None:
    from psta.atomic import write_json

    try:
        from importlib.metadata import version

        ver = version("psta")
    except Exception:  # pragma: no cover - a source tree without install
        ver = "unknown"
    data = {"kind": kind, "psta": ver}
    if files is not None:
        data["files"] = files
    old = read_marker(folder)
    if old and old.get("files") and files is None:
        data["files"] = old["files"]
    write_json(folder / MARKER, data)


def _fsync_tree(folder: Path) -> None:
    for f in sorted(folder.rglob("*")):
        if f.is_file():
            with open(f, "rb+") as fh:
                os.fsync(fh.fileno())


def _swap(out: Path, tmp: Path) -> None:
    """Phase 1: old entries to ``.psta-old-*``; phase 2: new entries in, the marker last."""
    _fsync_tree(tmp)
    old = out / (OLD_PREFIX + tmp.name[len(TMP_PREFIX):])
    old.mkdir()
    (tmp / PHASE1).touch()
    for name in [*_entries(out), MARKER]:
        if os.path.lexists(out / name):
            os.rename(out / name, old / name)
    os.rename(tmp / PHASE1, tmp / PHASE2)
    _move_in(tmp, out)
    shutil.rmtree(old, ignore_errors=True)
    shutil.rmtree(tmp, ignore_errors=True)


def _move_in(tmp: Path, out: Path) -> None:
    names = [n for n in _entries(tmp) if n not in (PHASE1, PHASE2)]
    for name in [*names, MARKER]:
        if os.path.lexists(tmp / name):
            os.rename(tmp / name, out / name)


def recover(out) -> None:
    """Finish or undo a swap a killed run left in ``out``; remove its temporary folders.

    Call with the folder's lock held (:class:`OutFolder` does).
    """
    out = Path(out)
    for tmp in sorted(out.glob(TMP_PREFIX + "*")):
        old = out / (OLD_PREFIX + tmp.name[len(TMP_PREFIX):])
        if (tmp / PHASE1).exists() and old.is_dir():  # roll back: the previous results return
            for name in os.listdir(old):
                if not os.path.lexists(out / name):
                    os.rename(old / name, out / name)
        elif (tmp / PHASE2).exists():  # roll forward: the new results were complete
            _move_in(tmp, out)
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    for old in sorted(out.glob(OLD_PREFIX + "*")):
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def results_folder(out, kind: str = "run"):
    """Hold ``out``, yield a temporary folder; on success it replaces ``out``'s results.

    On any exception, ``KeyboardInterrupt`` included, the temporary folder is
    removed and ``out`` is left as it was (module docstring).
    """
    folder = out if isinstance(out, OutFolder) else OutFolder(out, kind)
    try:
        yield folder.tmp
        folder.commit()
    finally:
        folder.close()


def owned_folder(out, kind: str) -> OutFolder:
    """Hold ``out`` for results written in place (sweeps, tuning): checked, marked, locked.

    Call :meth:`OutFolder.close` at the end.
    """
    return OutFolder(out, kind, replace=False)


def close_active() -> None:
    """Close every folder this process holds, the last opened first (a folder made inside
    another is gone before the outer one is looked at): a signal handler's clean-up."""
    for folder in reversed(list(_ACTIVE)):
        folder.close()
