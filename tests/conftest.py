"""Shared test configuration: psta's process set-up (float64 JAX), hypothesis profile."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from hypothesis import HealthCheck, settings

from psta._jax import configure_process

configure_process()  # the suite is a psta program: float64 and psta's XLA options

settings.register_profile(
    "psta", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("psta")
