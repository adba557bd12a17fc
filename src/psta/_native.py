"""Build small C++ (and C) shared libraries once, with the host's compiler, into psta's cache.

Used by the compiled MuJoCo loop (:mod:`psta.vehicles.mujoco_ffi`), by the
native per-call steps (:mod:`psta._cgen`) and, for C, by the firmware core's
host build (:mod:`psta.firmware.core`).  The compiler is ``$CXX`` (default
``g++``; C: ``$CC``, default ``cc``); a library is named by a hash of its
source, flags, ``key`` and the compiler's ``--version`` and kept in
``$PSTA_NATIVE_CACHE`` (default
``~/.cache/psta/native``), so it is built once per source and versions; the file
is written under a temporary name and renamed into place, so concurrent builders
(test or sweep workers) agree.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path


class BuildError(RuntimeError):
    """No compiler, or the compiler refused the source (the message says which)."""


def cache_dir() -> Path:
    root = os.environ.get("PSTA_NATIVE_CACHE") or Path.home() / ".cache" / "psta" / "native"
    return Path(root)


def compiler(lang: str = "c++") -> str:
    """The C++ (``lang="c"``: C) compiler's command; :class:`BuildError` when not on ``PATH``."""
    var, default = ("CC", "cc") if lang == "c" else ("CXX", "g++")
    cxx = os.environ.get(var, default)
    if shutil.which(cxx) is None:
        raise BuildError(f"no {lang.upper()} compiler {cxx!r} on PATH (set {var} or install "
                         f"{'gcc' if lang == 'c' else 'g++'})")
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
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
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
    return out
