"""Shared test configuration: float64 JAX, hypothesis profile."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from hypothesis import HealthCheck, settings

import psta  # noqa: F401  (enables float64)

settings.register_profile(
    "psta", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("psta")
