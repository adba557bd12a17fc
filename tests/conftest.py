"""Shared test configuration: psta's process set-up (float64 JAX), hypothesis profile, and the
order in which the workers take the tests (long ones first)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
from hypothesis import HealthCheck, settings

from psta._jax import configure_process

#: The suite's XLA programs are compiled with LLVM's optimisation level 0 (XLA's own graph
#: passes still run): the same values bit for bit, without fused multiply-adds
#: (``xla_cpu_max_isa``) or fast math, and about a fifth less compile time from empty caches
#: (tests/test_xla_options.py checks the values).  psta's own programs keep XLA's default.
SUITE_XLA_OPTION = "--xla_backend_optimization_level=0"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {SUITE_XLA_OPTION}".strip()

configure_process()  # the suite is a psta program: float64 and psta's XLA options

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


@pytest.fixture
def other_compiler(tmp_path) -> str:
    """A C++ "compiler" that only answers ``--version`` with another version: set it as
    ``$CXX`` to check that a native cache key follows the compiler."""
    fake = tmp_path / "fake-cxx"
    fake.write_text("#!/bin/sh\necho 'fake-cxx 99.1'\n")
    fake.chmod(0o755)
    return str(fake)
