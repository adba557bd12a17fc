"""JAX configuration shared by every psta module: float64 on the CPU.

Importing :mod:`psta` enables 64-bit floats before any array is created, so
every law, plant and controller computes in double precision.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402  (after the x64 switch on purpose)

__all__ = ["jax", "jnp"]
