"""JAX for psta: float64 where psta computes, and psta's XLA:CPU options in its own programs.

Importing psta changes nothing in the host program: no environment variable,
no global JAX option.  Two ways in:

* **psta's own programs** (``psta`` on the command line, the benchmarks, the
  test suite, the sweep workers) call :func:`configure_process` before JAX
  starts its backend: it switches JAX to 64-bit for the whole process and
  adds two XLA:CPU options to ``XLA_FLAGS`` (each kept as the user set it if
  ``XLA_FLAGS`` already names it):

  ``xla_cpu_small_while_loop_byte_threshold`` = ``PSTA_XLA_SMALL_LOOP_BYTES`` (default 1e9)
      XLA compiles a ``lax.scan`` whose buffers stay under this many bytes
      into one kernel instead of dispatching its ~200 small operations one by
      one every step (XLA's default is 1 kB): a 20,000-step rollout at 1 kHz
      takes about 40 ms instead of 0.5-0.8 s.
  ``xla_cpu_max_isa`` = ``PSTA_XLA_MAX_ISA`` (default ``AVX``)
      no FMA instructions.  XLA:CPU lets LLVM contract any ``a * b + c`` into
      a fused multiply-add, and whether it does depends on the code around it,
      so the same loop rounded differently inside programs of different shape
      (with or without metrics, batched or not).  Without FMA every program
      rounds the same way.  It costs about 4 % of speed here.

  It also runs JAX's CPU computations inline (``jax_cpu_enable_async_dispatch``
  off, read when the backend starts): a small compiled step called from a
  Python loop (a controller in a MuJoCo or robot loop) then costs about 23 µs
  instead of about 50 µs, the hand-over to JAX's dispatch thread and back
  being most of a call that small.

  And it keeps JAX's persistent compilation cache in ``PSTA_JAX_CACHE``
  (default ``~/.cache/psta/jax``; empty: none), so a program compiled once
  (a scenario's rollout, a controller at its gains) is read back instead of
  compiled again by later runs, other test workers and sweep workers.

  The first two change results at the level of one rounding, which the closed loop
  amplifies as it does any 1-ulp perturbation.  An empty ``PSTA_XLA_...``
  value leaves that option to XLA's default.  XLA reads ``XLA_FLAGS`` when
  JAX starts its backend, so :func:`xla_configured` tells whether they were
  in time.

* **A host program** that imports psta as a library (its public controllers
  and laws, the scenario loader, the runners) keeps its own configuration:
  psta's entry points run inside :func:`x64` (``jax.enable_x64``, scoped to
  the call and the thread), so their arrays and compiled programs are float64
  while the host's own JAX code stays as it was (float32 by default), and the
  host's ``XLA_FLAGS`` and dispatch mode are left alone (psta's compiled steps
  then run with XLA's defaults, correct but slower in long scans; a host that
  wants the inline dispatch sets ``jax.config.update("jax_cpu_enable_async_dispatch",
  False)`` itself before its first JAX computation).
"""

import contextlib
import functools
import importlib.util
import os
import warnings
from pathlib import Path

import numpy as np

from psta import cache_limits

SMALL_LOOP_KEY = "xla_cpu_small_while_loop_byte_threshold"
MAX_ISA_KEY = "xla_cpu_max_isa"


def psta_xla_flags(flags: str, threshold: str, max_isa: str) -> str:
    """``flags`` (an ``XLA_FLAGS`` string) with psta's options added (module docstring).

    An option already in ``flags`` or given as ``""`` is left alone; the
    threshold joins an existing ``--xla_backend_extra_options=...``.
    """
    parts = flags.split()
    if max_isa and MAX_ISA_KEY not in flags:
        parts.append(f"--{MAX_ISA_KEY}={max_isa}")
    if threshold and SMALL_LOOP_KEY not in flags:
        opt = "--xla_backend_extra_options="
        for i, part in enumerate(parts):
            if part.startswith(opt):
                sep = "," if part != opt else ""
                parts[i] = f"{part}{sep}{SMALL_LOOP_KEY}={threshold}"
                break
        else:
            parts.append(f"{opt}{SMALL_LOOP_KEY}={threshold}")
    return " ".join(parts)


import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

_CONFIGURED = {"xla": False}


def _started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # pragma: no cover - private API moved
        return False


def configure_process() -> bool:
    """Set psta's process-wide JAX configuration (module docstring); True if XLA took it.

    For programs psta owns: the command line, benchmarks, tests, sweep workers.
    """
    if not _started():
        flags = psta_xla_flags(os.environ.get("XLA_FLAGS", ""),
                               os.environ.get("PSTA_XLA_SMALL_LOOP_BYTES", "1000000000"),
                               os.environ.get("PSTA_XLA_MAX_ISA", "AVX"))
        if flags:
            os.environ["XLA_FLAGS"] = flags
        jax.config.update("jax_cpu_enable_async_dispatch", False)
        _CONFIGURED["xla"] = True
    jax.config.update("jax_enable_x64", True)
    enable_compilation_cache(cache_limits.jax_cache_dir())
    return _CONFIGURED["xla"]

#: Vectors that psta's per-step programs take and return are cut into pieces of at most
#: this many floats when longer than :data:`WHOLE_BUFFER` (``split_small``).  XLA:CPU runs a
#: small program's kernels inline on the calling thread only while its buffers are small;
#: with a larger buffer it spreads independent kernels over its thread pool and pays the
#: hand-over.  Measured here (API step, median): PSTA-obs with its 78-float state as one
#: vector 160-190 us, as four pieces of at most 24 floats 56 us; PSTA's 43-float state is
#: fastest whole (33 us, 50 us in two pieces).
#: Beyond :data:`MAX_PIECES` pieces a vector stays whole too (a table, not a state): each
#: piece is one more argument to hand over, about 1 us.
SMALL_BUFFER = 24
WHOLE_BUFFER = 48
MAX_PIECES = 20


def split_small(vec) -> tuple:
    """``vec`` (1-D, NumPy or JAX) as a tuple: whole, or as consecutive pieces of at most
    :data:`SMALL_BUFFER` floats when longer than :data:`WHOLE_BUFFER` and at most
    :data:`MAX_PIECES` pieces long.  :func:`join_small` is the inverse."""
    n = vec.shape[0]
    cut = WHOLE_BUFFER < n <= MAX_PIECES * SMALL_BUFFER
    cuts = list(range(SMALL_BUFFER, n, SMALL_BUFFER)) if cut else []
    return tuple(np.split(vec, cuts) if isinstance(vec, np.ndarray) else jnp.split(vec, cuts))


def join_small(pieces):
    """The vector :func:`split_small` cut, inside a compiled program."""
    return jnp.concatenate(pieces)


def unless(skip, fn, *args):
    """``fn(*args)`` inside a compiled loop body, or zeros of its shapes when ``skip``.

    A ``lax.while_loop`` of one iteration (none when ``skip``).  Besides
    skipping the work after a run stopped, it keeps ``fn`` one XLA:CPU kernel
    in a loop body that cannot be one (it holds a custom call, such as
    :func:`psta.vehicles.mujoco_ffi.period`): XLA:CPU compiles a while loop
    whose buffers stay under ``xla_cpu_small_while_loop_byte_threshold``
    (:func:`configure_process`) into one kernel, while the rest of such a body
    runs as about a hundred separate kernels at about 0.15 µs each.  ``fn`` is
    traced once; everything it reads must be in ``args`` (what it closes over
    XLA moves out of the loop, and out of the kernel).
    """
    from jax.extend.core import jaxpr_as_fun

    closed, shapes = jax.make_jaxpr(fn, return_shape=True)(*args)
    flat_fn, treedef = jaxpr_as_fun(closed), jax.tree_util.tree_structure(shapes)
    zeros = [jnp.zeros(s.shape, s.dtype) for s in jax.tree_util.tree_leaves(shapes)]

    def body(c):
        # the barrier ties the arguments to the iteration: XLA would otherwise hoist all of
        # ``fn`` out of the loop as loop-invariant code, into the body around it
        i, inputs = jax.lax.optimization_barrier((c[0], jax.tree_util.tree_leaves(args)))
        return i + 1, list(flat_fn(*inputs))

    _, out = jax.lax.while_loop(lambda c: c[0] < 1, body,
                                (jnp.asarray(skip, dtype=jnp.int32), zeros))
    return jax.tree_util.tree_unflatten(treedef, out)


def enable_compilation_cache(path: str | None) -> None:
    """JAX's persistent compilation cache in ``path`` (``~`` expanded), once per process.

    ``""`` or None: no cache.  Programs that compile in under 0.3 s are not
    stored; JAX removes the least recently used entries beyond
    :func:`psta.cache_limits.max_bytes`.  An unwritable directory only costs
    compile time.
    """
    if _CONFIGURED.get("cache") or not path:
        return
    path = os.path.expanduser(path)
    try:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.3)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
        if importlib.util.find_spec("filelock") is not None:  # JAX's eviction locks with it
            cache_limits.jax_access_times(Path(path))
            jax.config.update("jax_compilation_cache_max_size", cache_limits.max_bytes())
    except OSError:  # pragma: no cover - an unwritable cache only costs compile time
        return
    _CONFIGURED["cache"] = path


def xla_configured() -> bool:
    """Whether :func:`configure_process` set ``XLA_FLAGS`` before JAX started its backend."""
    return _CONFIGURED["xla"]


def x64():
    """Context in which JAX computes in 64-bit (``jax.enable_x64(True)``), this thread only."""
    return jax.enable_x64(True)


@contextlib.contextmanager
def x32():
    """Context in which JAX computes without 64-bit mode (``jax.enable_x64(False)``), this
    thread only: psta's float32 traces.  JAX's warning at each float64 a function asks for
    (it gets float32) is silenced within."""
    with jax.enable_x64(False), warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Explicitly requested dtype", UserWarning)
        yield


def in_x64(fn):
    """Decorator: run ``fn`` inside :func:`x64` (psta's entry points for host programs)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with x64():
            return fn(*args, **kwargs)

    return wrapper


__all__ = [
    "MAX_PIECES",
    "SMALL_BUFFER",
    "WHOLE_BUFFER",
    "configure_process",
    "enable_compilation_cache",
    "in_x64",
    "jax",
    "jnp",
    "join_small",
    "split_small",
    "unless",
    "x32",
    "x64",
    "xla_configured",
]
