"""Build small C++ shared libraries once, with the host's compiler, into psta's cache.

Used by the compiled MuJoCo loop (:mod:`psta.vehicles.mujoco_ffi`) and by the
native per-call steps (:mod:`psta._cgen`).  The compiler is ``$CXX`` (default
``g++``); a library is named by a hash of its source, flags and ``key`` and kept
in ``$PSTA_NATIVE_CACHE`` (default ``~/.cache/psta/native``), so it is built
once per source and versions; the file is written under a temporary name and
renamed into place, so concurrent builders (test or sweep workers) agree.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path


class BuildError(RuntimeError):
    """No compiler, or the compiler refused the source (the message says which)."""


def cache_dir() -> Path:
    root = os.environ.get("PSTA_NATIVE_CACHE") or Path.home() / ".cache" / "psta" / "native"
    return Path(root)


def compiler() -> str:
    """The C++ compiler's command; :class:`BuildError` when it is not on ``PATH``."""
    cxx = os.environ.get("CXX", "g++")
    if shutil.which(cxx) is None:
        raise BuildError(f"no C++ compiler {cxx!r} on PATH (set CXX or install g++)")
    return cxx


def build_shared(stem: str, source: str, flags: list[str], key: str = "") -> Path:
    """The shared library compiled from ``source`` (C++ text) with ``flags``, built if missing.

    ``key`` adds whatever else the library depends on (library versions) to its
    name.  Raises :class:`BuildError` with the compiler's last words on failure.
    """
    cxx = compiler()
    digest = hashlib.sha256("\n".join([source, key, cxx, *flags]).encode()).hexdigest()[:16]
    out = cache_dir() / f"{stem}-{digest}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, src = tempfile.mkstemp(suffix=".cc", dir=out.parent)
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
