"""The vendored Crazyflie firmware: a writable git copy in psta's cache, its Python bindings.

The firmware (Bitcraze, GPL-3.0) is read, never copied into psta: its tree is
``$PSTA_CRAZYFLIE_FIRMWARE`` or ``../shared/vendor/crazyflie-firmware`` beside
the repository.  Its build writes into the tree and stamps a version from
``git``, so :func:`writable_copy` copies it once into
``$PSTA_CRAZYFLIE_CACHE`` (default ``~/.cache/psta``) as
``crazyflie-firmware-<hash>``, a git repository with one commit (a checkout's
own ``.git`` is neither copied nor hashed); the hash is over the tree's file
names and contents (once per process), so the same tree
checked out or unpacked again finds its copy, and the copies least recently
used go when they exceed :func:`psta.cache_limits.max_bytes`.  :func:`bindings`
runs ``make cf2_defconfig`` and ``make bindings_python`` there (SWIG and the
host's C compiler, with this Python), once per copy and Python ABI, under a
file lock so that test workers agree, and imports ``cffirmware``.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from contextlib import contextmanager
from functools import cache
from pathlib import Path

from psta import cache_limits

REPO_ROOT = Path(__file__).resolve().parents[3]


class FirmwareUnavailableError(RuntimeError):
    """No firmware tree, or a tool its build needs is missing (the message says which)."""


class FirmwareBuildError(RuntimeError):
    """A step of the firmware's build failed (its command's last output in the message)."""


def source_tree() -> Path:
    """The vendored firmware tree (read-only); :class:`FirmwareUnavailableError` when absent."""
    env = os.environ.get("PSTA_CRAZYFLIE_FIRMWARE")
    root = Path(env) if env else REPO_ROOT.parent / "shared" / "vendor" / "crazyflie-firmware"
    if not (root / "src" / "modules" / "interface" / "stabilizer_types.h").is_file():
        raise FirmwareUnavailableError(
            f"no Crazyflie firmware tree at {root} (set PSTA_CRAZYFLIE_FIRMWARE to a "
            "crazyflie-firmware checkout with its submodules)")
    return root


def cache_root() -> Path:
    return Path(os.environ.get("PSTA_CRAZYFLIE_CACHE") or Path.home() / ".cache" / "psta")


#: the copies' folder names in :func:`cache_root` (``crazyflie-firmware-<hash>``)
COPY_PATTERN = "crazyflie-firmware-*"


def tree_digest(root: Path) -> str:
    """A short hash of the tree's file names and contents (a link's target, not followed),
    without git's own data (``.git``: a checkout's history, a submodule's pointer)."""
    h = hashlib.sha256()
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != ".git")
        for name in sorted(f for f in filenames if f != ".git"):
            path = Path(dirpath, name)
            body = (os.readlink(path).encode() if path.is_symlink()
                    else hashlib.sha256(path.read_bytes()).digest())
            h.update(f"{path.relative_to(root)}\0{path.is_symlink():d}\0".encode() + body)
    return h.hexdigest()[:12]


@cache
def _copy_name(root: Path) -> str:
    return COPY_PATTERN.replace("*", tree_digest(root))


def prune_copies() -> list[Path]:
    """The firmware copies in :func:`cache_root` held under
    :func:`psta.cache_limits.max_bytes`, least recently used first; returns those removed."""
    return cache_limits.prune_folders(cache_root(), COPY_PATTERN)


def require_tools(*tools: str) -> None:
    """:class:`FirmwareUnavailableError` naming the first of ``tools`` not on ``PATH``."""
    for tool in tools:
        if shutil.which(tool) is None:
            raise FirmwareUnavailableError(f"'{tool}' is not on PATH (scripts/setup-system.sh "
                                      "installs the firmware toolchain)")


@contextmanager
def _locked(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fd:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)


def run_checked(cmd: list[str], cwd: Path, what: str) -> subprocess.CompletedProcess:
    """Run ``cmd`` in ``cwd`` (``$PWD`` set to it, as a shell would: the firmware's
    out-of-tree makefiles read it); :class:`FirmwareBuildError` with its output's tail on
    failure."""
    env = {**os.environ, "PWD": str(cwd)}
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env)
    if res.returncode:
        tail = (res.stdout + res.stderr).strip()[-1500:]
        raise FirmwareBuildError(f"{what} failed in {cwd} (exit {res.returncode}):\n{tail}")
    return res


def writable_copy() -> Path:
    """The firmware copied into the cache as a git repository (made once per tree, marked
    used at each call); :class:`FirmwareUnavailableError` when the tree cannot be read or
    the cache folder not written (the message says which)."""
    src = source_tree()
    try:
        dest = cache_root() / _copy_name(src)
    except OSError as exc:
        raise FirmwareUnavailableError(f"cannot read the firmware tree at {src}: {exc}") from exc
    if (dest / ".git").is_dir():
        cache_limits.used(dest)
        return dest
    require_tools("git")
    try:
        with _locked(cache_root() / ".crazyflie-firmware.lock"):
            if not (dest / ".git").is_dir():
                _make_copy(src, dest)
                prune_copies()
    except OSError as exc:
        raise FirmwareUnavailableError(
            f"cannot copy the firmware into {cache_root()}: {exc} (set PSTA_CRAZYFLIE_CACHE "
            "to a writable folder)") from exc
    return dest


def _make_copy(src: Path, dest: Path) -> None:
    """``src`` copied to ``dest`` (writable, one git commit) through a temporary sibling."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}-", dir=dest.parent))
    try:
        work = tmp / "cf"
        shutil.copytree(src, work, symlinks=True, ignore=shutil.ignore_patterns(".git"))
        for dirpath, _, filenames in os.walk(work):  # the vendored tree is read-only
            os.chmod(dirpath, 0o755)
            for name in filenames:
                p = Path(dirpath, name)
                if not p.is_symlink():
                    os.chmod(p, os.stat(p).st_mode | 0o200)
        git = ["git", "-c", "user.name=psta", "-c", "user.email=psta@localhost"]
        run_checked([*git, "init", "-q"], work, "git init")
        run_checked([*git, "add", "-A"], work, "git add")
        run_checked([*git, "commit", "-qm", f"vendored tree {src}"], work, "git commit")
        os.replace(work, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bindings_dir() -> Path:
    """The copy's ``build/`` holding ``cffirmware.py`` for this Python, built if missing."""
    root = writable_copy()
    tag = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    stamp = root / "build" / f".psta-bindings{tag}.ok"
    if stamp.exists():
        return root / "build"
    require_tools("make", "swig", os.environ.get("CC", "gcc"))
    with _locked(root / ".psta-bindings.lock"):
        if not stamp.exists():
            py = f"PYTHON={sys.executable}"
            run_checked(["make", "cf2_defconfig", py], root, "make cf2_defconfig")
            run_checked(["make", "bindings_python", py], root, "make bindings_python")
            stamp.write_text("ok\n")
    return root / "build"


@cache
def bindings():
    """The firmware's ``cffirmware`` module (SWIG bindings of its controllers and structs)."""
    path = str(bindings_dir())
    if path not in sys.path:
        sys.path.insert(0, path)
    return importlib.import_module("cffirmware")
