"""Loop programs kept on disk: a run that was traced once is not traced again.

Building a compiled loop costs three steps before it runs: JAX traces the
Python functions into a jaxpr, lowers that to StableHLO, and XLA compiles it.
JAX's persistent compilation cache (:func:`psta._jax.configure_process`)
skips only the last.  This module keeps the lowered program too: the first
build exports it (:func:`jax.export.export`) and stores it serialized
(:meth:`jax.export.Exported.serialize`, which needs the ``flatbuffers``
package) in ``programs/`` of JAX's cache folder; a later build with the same key
deserializes it and compiles that (read back from JAX's cache as before), so
it neither traces nor lowers.  Both builds compile the exported program, so a
run gives the same bits whether its program was traced or read back.

The key is the caller's: what the traced function is made of (for a
scenario's run, :func:`psta.experiments.assembly.program_key`: the scenario,
the controller and its gains, psta's files and the versions of the
libraries).  Here it is completed with the arguments' tree, shapes and
dtypes, JAX's and jaxlib's versions, the 64-bit mode and the backend; the
file stores the completed key and is read only when it matches.  Without a
key, a cache folder or ``flatbuffers``, or when the stored file cannot be
read, the program is traced as usual; :attr:`Program.source` says which and why.
The folder is held under a size limit, least recently used programs first
(:mod:`psta.cache_limits`).
"""

from __future__ import annotations

import hashlib
import json
import struct
from pathlib import Path
from typing import Any, NamedTuple

from psta import cache_limits
from psta._jax import jax


class Program(NamedTuple):
    """A compiled loop and where it came from."""

    call: Any  #: ``call(*args)``: the compiled program on arguments shaped as at the build
    meta: dict  #: what the builder stored with it (e.g. the log's layout)
    source: str  #: ``"read back"``, ``"traced, stored"`` or ``"traced (why not stored)"``


def folder() -> Path | None:
    """``programs/`` in JAX's persistent cache folder, or None when JAX has none."""
    root = jax.config.jax_compilation_cache_dir
    return Path(root).expanduser() / "programs" if root else None


def build(fn, args: tuple, key: str | None, meta_of=dict, name: str = "loop",
          custom_calls: tuple = ()) -> Program:
    """``fn(*args)`` compiled, its lowered program stored under ``key`` or read back.

    Parameters
    ----------
    fn : callable
        Pure JAX function of ``args`` returning a tuple of arrays.
    args : tuple
        Example arguments (pytrees of arrays): the program's shapes and dtypes.
    key : str or None
        What ``fn`` is made of, beyond its arguments (module docstring); None:
        trace, store nothing.
    meta_of : callable
        ``() -> dict`` (JSON) called after tracing: stored with the program and
        returned as :attr:`Program.meta` by a later read.
    name : str
        The file's prefix.
    custom_calls : tuple of str
        Custom-call targets ``fn`` uses (exported only with their names declared).
    """
    leaves, tree = jax.tree_util.tree_flatten(args)

    def flat(*xs):
        return tuple(fn(*jax.tree_util.tree_unflatten(tree, xs)))

    path, full, why = _where(name, key, tree, leaves)
    if path is not None:
        found = _read(path, full)
        if found is not None:
            exported, meta = found
            return Program(_caller(exported, leaves, tree), meta, "read back")
    checks = [jax.export.DisabledSafetyCheck.custom_call(c) for c in custom_calls]
    exported = jax.export.export(jax.jit(flat), disabled_checks=checks)(*leaves)
    meta = meta_of()
    if path is not None:
        why = _write(path, full, exported, meta)
    return Program(_caller(exported, leaves, tree), meta,
                   "traced, stored" if not why else f"traced ({why})")


def _where(name: str, key: str | None, tree, leaves) -> tuple:
    """``(file, completed key, "")`` or ``(None, None, why nothing is stored)``."""
    if key is None:
        return None, None, "no program key"
    root = folder()
    if root is None:
        return None, None, "no JAX cache folder"
    try:
        import flatbuffers  # noqa: F401  (jax.export's serialization)
    except ImportError:
        return None, None, "flatbuffers is not installed"
    import jaxlib

    avals = [(tuple(jax.numpy.shape(x)), str(jax.numpy.result_type(x))) for x in leaves]
    full = hashlib.sha256("\0".join([
        key, str(tree), repr(avals), jax.__version__, jaxlib.__version__,
        str(jax.config.jax_enable_x64), jax.default_backend(), name]).encode()).hexdigest()
    return root / f"{name}-{full[:32]}.jaxexport", full, ""


def _read(path: Path, full: str):
    """``(exported, meta)`` stored at ``path`` under the completed key ``full``, or None."""
    try:
        head, blob = path.read_bytes().split(b"\n", 1)
        record = json.loads(head)
        if record.get("key") != full:
            return None
        found = jax.export.deserialize(bytearray(blob)), record["meta"]
    except (OSError, ValueError, KeyError, TypeError, IndexError, struct.error):
        return None  # no file, or a damaged one: traced anew
    cache_limits.used(path)
    return found


def _write(path: Path, full: str, exported, meta: dict) -> str:
    """Store ``exported`` and ``meta`` at ``path`` (atomically); ``""`` or why not."""
    from psta.atomic import atomic_path

    try:
        head = json.dumps({"key": full, "meta": meta}).encode()
        blob = exported.serialize()
        with atomic_path(path) as tmp:
            tmp.write_bytes(head + b"\n" + bytes(blob))
    except (OSError, ValueError, TypeError, KeyError, NotImplementedError) as exc:
        return f"not stored: {exc.__class__.__name__}: {exc}"
    cache_limits.prune(path.parent, ("*.jaxexport",))
    return ""


def _caller(exported, leaves, tree):
    """The compiled ``exported`` as ``call(*args)`` (args flattened as at the build)."""
    compiled = jax.jit(exported.call).lower(*leaves).compile()

    def call(*args):
        xs, t = jax.tree_util.tree_flatten(args)
        if t != tree:
            raise ValueError(f"programs: arguments of another structure: {t} != {tree}")
        return compiled(*xs)

    return call
