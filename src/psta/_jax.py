"""JAX configuration shared by every psta module: float64 on the CPU, fused, deterministic.

Importing :mod:`psta` enables 64-bit floats before any array is created, so
every law, plant and controller computes in double precision.

It also adds two XLA:CPU options to ``XLA_FLAGS`` before JAX reads them
(each kept as the user set it if ``XLA_FLAGS`` already names it):

``xla_cpu_small_while_loop_byte_threshold`` = ``PSTA_XLA_SMALL_LOOP_BYTES`` (default 1e9)
    XLA compiles a ``lax.scan`` whose buffers stay under this many bytes
    into one kernel instead of dispatching its ~200 small operations one by
    one every step (XLA's default is 1 kB): a 20,000-step rollout at 1 kHz
    takes about 40 ms instead of 0.5-0.8 s.
``xla_cpu_max_isa`` = ``PSTA_XLA_MAX_ISA`` (default ``AVX``)
    no FMA instructions.  XLA:CPU lets LLVM contract any ``a * b + c`` into
    a fused multiply-add, and whether it does depends on the code around it,
    so the same loop rounded differently inside programs of different shape
    (with or without metrics, decimated or not, batched or not).  Without
    FMA every program rounds the same way: a batched or decimated run is
    bit-for-bit the one-by-one run.  It costs about 4 % of speed here.

Both change results at the level of one rounding, which the closed loop
amplifies as it does any 1-ulp perturbation (about 1e-13 m in position and
1e-10 N m in moment over 20 s at 1 kHz).  An empty ``PSTA_XLA_...`` value
leaves that option to XLA's default.  The options only take effect when
:mod:`psta` is imported before JAX has compiled anything; :data:`XLA_CONFIGURED`
tells whether they were in time.
"""

import os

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


_FLAGS = psta_xla_flags(os.environ.get("XLA_FLAGS", ""),
                        os.environ.get("PSTA_XLA_SMALL_LOOP_BYTES", "1000000000"),
                        os.environ.get("PSTA_XLA_MAX_ISA", "AVX"))
if _FLAGS:
    os.environ["XLA_FLAGS"] = _FLAGS

import jax  # noqa: E402  (XLA_FLAGS must be set first)


def _started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # pragma: no cover - private API moved
        return False


#: True when ``XLA_FLAGS`` held psta's options before JAX started its backend.
XLA_CONFIGURED = not _started()

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402  (after the x64 switch on purpose)

__all__ = ["XLA_CONFIGURED", "jax", "jnp"]
