"""Build small C++ (and C) shared libraries once, with the host's compiler, into psta's cache.

Used by the compiled MuJoCo loop (:mod:`psta.vehicles.mujoco_ffi`), by the
native per-call steps (:mod:`psta._cgen`) and, for C, by the firmware core's
host build (:mod:`psta.firmware.core`).  The compiler is ``$CXX`` (default
``g++``; C: ``$CC``, default ``cc``); a library is named by a hash of its
source, flags, ``key`` and the compiler's ``--version`` and kept in
``$PSTA_NATIVE_CACHE`` (default
``~/.cache/psta/native``; a folder that cannot be written: a temporary one of the
process, with one warning), so it is built once per source and versions; the file
is written under a temporary name and renamed into place, so concurrent builders
(test or sweep workers) agree.  The folder is held under a size limit, least
recently used libraries first (:mod:`psta.cache_limits`).

A caller that knows what its library is made of before generating its source
stores a record beside it (:func:`remember`, :func:`prebuilt`: JSON under a key of
its inputs and :func:`source_key`) and binds the library to its buffers
(:class:`BoundStep`) without generating anything: :func:`psta.make_controller`
then needs no JAX.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import fcntl
import functools
import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

from psta import cache_limits


class BuildError(RuntimeError):
    """No compiler, or the compiler refused the source (the message says which)."""


class NoCompilerError(BuildError):
    """The compiler a build needs is not on ``PATH`` (the message names it)."""


def cache_dir() -> Path:
    root = os.environ.get("PSTA_NATIVE_CACHE") or Path.home() / ".cache" / "psta" / "native"
    return Path(root)


def compiler(lang: str = "c++") -> str:
    """The C++ (``lang="c"``: C) compiler's command; :class:`NoCompilerError` when not on
    ``PATH``."""
    var, default = ("CC", "cc") if lang == "c" else ("CXX", "g++")
    cxx = os.environ.get(var, default)
    if shutil.which(cxx) is None:
        raise NoCompilerError(f"no {lang.upper()} compiler {cxx!r} on PATH (set {var} or "
                              f"install {'gcc' if lang == 'c' else 'g++'})")
    return cxx


@functools.cache
def _version_of(cc: str) -> str:
    try:
        res = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return f"{cc} (no version)"
    return (res.stdout.strip().splitlines() or [f"{cc} (no version)"])[0]


def compiler_version() -> str:
    """The first line of the C++ compiler's ``--version`` (``$CXX``, default ``g++``; a
    placeholder when it does not run): part of every library's name, so a new compiler
    rebuilds."""
    return _version_of(os.environ.get("CXX", "g++"))


@functools.cache
def warn_once(message: str) -> None:
    """One :class:`RuntimeWarning` per distinct message and process: a native path that is
    unavailable (no compiler, a step the translator refuses), the XLA program serving
    instead; ``stacklevel`` points at the caller of the public function."""
    warnings.warn(message, RuntimeWarning, stacklevel=4)


def build_shared(stem: str, source: str, flags: list[str], key: str = "",
                 lang: str = "c++") -> Path:
    """The shared library compiled from ``source`` (C++ text, or C with ``lang="c"``) with
    ``flags``, built if missing.

    ``key`` adds whatever else the library depends on (library versions) to its
    name.  Raises :class:`BuildError` with the compiler's last words on failure.
    """
    cxx = compiler(lang)
    digest = hashlib.sha256("\n".join([source, key, cxx, _version_of(cxx), *flags])
                            .encode()).hexdigest()[:16]
    out = cache_dir() / f"{stem}-{digest}.so"
    if out.exists():
        cache_limits.used(out)
        return out
    out = _build_dir() / out.name
    # one build per library: a second process waits for the first and finds it built
    with open(out.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not out.exists():
            _compile(cxx, stem, source, flags, lang, out)
            prune()
    return out


def _build_dir() -> Path:
    """:func:`cache_dir`, made if missing; when it cannot be written, a temporary folder of
    this process (removed at its exit) with one warning: an unwritable cache costs the
    builds, not the run."""
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError(f"no write permission on {folder}")
        return folder
    except OSError as exc:
        warn_once(f"the native cache {folder} cannot be written ({exc}): psta builds its "
                  "libraries in a temporary folder of this process instead (set "
                  "PSTA_NATIVE_CACHE to a writable folder to keep them)")
        return _private_dir()


@functools.cache
def _private_dir() -> Path:
    folder = Path(tempfile.mkdtemp(prefix="psta-native-"))
    atexit.register(shutil.rmtree, folder, True)
    return folder


def prune() -> None:
    """The cache folder held under :func:`psta.cache_limits.max_bytes` (libraries least
    recently used first), and the lock files and records of the libraries removed."""
    for lib in cache_limits.prune(cache_dir(), ("*.so",)):
        with contextlib.suppress(OSError):
            lib.with_suffix(".lock").unlink()


def _compile(cxx: str, stem: str, source: str, flags: list[str], lang: str, out: Path) -> None:
    """Compile ``source`` into ``out`` through a temporary file in its folder (atomic)."""
    fd, src = tempfile.mkstemp(suffix=".c" if lang == "c" else ".cc", dir=out.parent)
    with os.fdopen(fd, "w") as f:
        f.write(source)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        res = subprocess.run([cxx, src, *flags, "-o", tmp], capture_output=True, text=True)
        if res.returncode:
            raise BuildError(f"{cxx} failed on {stem}: {res.stderr.strip()[-400:]}")
        os.replace(tmp, out)
    finally:
        for path in (src, tmp):
            if os.path.exists(path):
                os.unlink(path)


class BoundStep:
    """A library's ``psta_step(double **in, double **out)`` bound to fixed NumPy buffers.

    ``ins`` and ``outs`` are contiguous 1-D float64 vectors; :meth:`__call__`
    computes ``outs`` from ``ins`` in place (an entry of ``outs`` may be one of
    ``ins``).  :class:`psta._cgen.NativeStep` builds the library from a JAX
    function; a library found by :func:`prebuilt` is bound directly.
    """

    def __init__(self, path: Path, ins: list, outs: list):
        self.check(ins, outs)
        self.path = Path(path)
        self._fn = ctypes.CDLL(str(self.path)).psta_step
        self._fn.restype = None
        self._fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self.ins, self.outs = ins, outs  # keep the buffers alive with the pointers
        self._in = (ctypes.c_void_p * len(ins))(*[a.ctypes.data for a in ins])
        self._out = (ctypes.c_void_p * len(outs))(*[a.ctypes.data for a in outs])
        self._args = (ctypes.addressof(self._in), ctypes.addressof(self._out))

    def __call__(self) -> None:
        self._fn(*self._args)

    @staticmethod
    def check(ins: list, outs: list) -> None:
        """``ValueError`` unless every buffer is a contiguous 1-D float64 vector."""
        for a in (*ins, *outs):
            if a.dtype.char != "d" or a.ndim != 1 or not a.flags.c_contiguous:
                raise ValueError("NativeStep buffers must be contiguous 1-D float64 arrays")


def json_plain(x):
    """NumPy values as JSON (``json.dumps(..., default=json_plain)``), for the cache keys
    built from gains (``psta.api``'s prebuilt key, ``psta.experiments.assembly.program_key``);
    anything else is refused with ``TypeError``."""
    import numpy as np

    if isinstance(x, np.ndarray | np.generic):
        return x.tolist()
    raise TypeError(type(x).__name__)


def source_key() -> str:
    """What every library psta generates depends on besides its own inputs: psta's files
    (every file of the installed package: the translator, the controllers, their data),
    the versions of Python, NumPy, JAX and jaxlib (their ``version.py``, read without
    importing them), and the C++ compiler (``$CXX``, its ``--version``).  Part of
    :func:`prebuilt`'s keys, so any change to them rebuilds."""
    cxx = os.environ.get("CXX", "g++")
    return hashlib.sha256("\n".join([_files_key(), cxx, _version_of(cxx)]).encode()).hexdigest()


@functools.cache
def _files_key() -> str:
    """:func:`source_key`'s part read once per process: psta's files and the versions."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    for name in ("numpy", "jax", "jaxlib"):  # their version.py: read, not imported
        spec = importlib.util.find_spec(name)
        version = Path(spec.submodule_search_locations[0]) / "version.py" if spec else None
        h.update(version.read_bytes() if version and version.is_file() else name.encode())
    h.update(sys.version.encode())
    return h.hexdigest()


def prebuilt(stem: str, key: str | None) -> dict | None:
    """The record :func:`remember` stored for ``key`` (a library and what its caller needs
    besides it), or None: no key, no record, or its library gone."""
    if key is None:
        return None
    try:
        record = json.loads((cache_dir() / f"{stem}-inputs-{key}.json").read_text())
        if not Path(record["library"]).exists():
            return None
        cache_limits.used(Path(record["library"]))
        return record
    except (OSError, ValueError, KeyError, TypeError):
        return None


def remember(stem: str, key: str | None, record: dict) -> None:
    """Store ``record`` (JSON; ``record["library"]`` the library's path) under ``key``, so a
    later :func:`prebuilt` finds it before the library's source is made again."""
    if key is None:
        return
    from psta.atomic import write_text

    with contextlib.suppress(OSError):  # an unwritable cache only costs the next build
        write_text(cache_dir() / f"{stem}-inputs-{key}.json", json.dumps(record))
