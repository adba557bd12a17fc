"""Shared test configuration: psta's process set-up (float64 JAX), hypothesis profile, and the
order in which the workers take the tests (long ones first)."""

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
from hypothesis import HealthCheck, settings

from psta import _native, cache_limits
from psta.crazyflie import firmware

#: The suite's XLA programs are compiled with LLVM's optimisation level 0 (XLA's own graph
#: passes still run): the same values bit for bit, without fused multiply-adds
#: (``xla_cpu_max_isa``) or fast math, and about a fifth less compile time from empty caches
#: (tests/test_xla_options.py checks the values).  psta's own programs keep XLA's default.
SUITE_XLA_OPTION = "--xla_backend_optimization_level=0"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {SUITE_XLA_OPTION}".strip()

#: The suite keeps every program it compiles in JAX's persistent cache, however quick (psta
#: keeps those over 0.3 s), so that a second run compiles none of its many small ones.  JAX's
#: eviction lists the whole cache folder at every entry it stores, so the suite's processes
#: (and the programs they start) leave psta's caches unbounded and the suite bounds them once
#: at its end, at the limit the caller set (pytest_sessionfinish).
CALLER_CACHE_LIMIT = os.environ.get("PSTA_CACHE_MAX_MB")
os.environ["PSTA_CACHE_MAX_MB"] = "0"


def pytest_configure(config):
    """psta's process set-up (float64, psta's XLA options and compilation cache) where tests
    run: not in xdist's controller, which only hands them out (no JAX there)."""
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput"):
        return
    from psta._jax import configure_process, jax

    configure_process()  # the suite is a psta program
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


settings.register_profile(
    "psta", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("psta")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items):
    """The tests marked slow first, each module's in their order, then the others.

    ``make test`` runs two workers with ``--dist loadgroup``: xdist hands out the
    groups (``xdist_group``: tests that share one expensive build) first, then one test
    at a time in this order, so the long tests start early and the short ones fill
    the end of both workers' runs instead of one worker finishing a long test alone.
    """
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def pytest_sessionfinish(session):
    """psta's caches back under the caller's limit, once (by the controller under xdist)."""
    if hasattr(session.config, "workerinput"):
        return
    if CALLER_CACHE_LIMIT is None:
        os.environ.pop("PSTA_CACHE_MAX_MB", None)
    else:
        os.environ["PSTA_CACHE_MAX_MB"] = CALLER_CACHE_LIMIT
    folder = cache_limits.jax_cache_dir()
    if folder:
        folder = Path(folder).expanduser()
        cache_limits.prune_jax(folder)
        cache_limits.prune(folder / "programs", ("*.jaxexport",))
    _native.prune()
    firmware.prune_copies()


@pytest.fixture
def other_compiler(tmp_path) -> str:
    """A C++ "compiler" that only answers ``--version`` with another version: set it as
    ``$CXX`` to check that a native cache key follows the compiler."""
    fake = tmp_path / "fake-cxx"
    fake.write_text("#!/bin/sh\necho 'fake-cxx 99.1'\n")
    fake.chmod(0o755)
    return str(fake)
