"""The concrete arrays of a record being built: parameters, gains, initial states.

A controller's, a law's or a trajectory's numbers are known when its record is built,
outside any trace.  Built with ``jax.numpy`` (``jnp.asarray(x, dtype)``, ``jnp.zeros``,
``jnp.eye``, ``jnp.sqrt`` of a float), each operation runs eagerly through XLA, which
compiles a small program per operation and shape the first time a process meets it.
:func:`f64` builds the same values with NumPy instead.  They enter a compiled step as its
arguments or constants exactly as JAX arrays do, and they are read-only, as JAX arrays are,
so a record shared by many samples (a kept controller of a sweep) cannot be changed in
place.
"""

from __future__ import annotations

import numpy as np


def f64(x) -> np.ndarray:
    """``x`` (a number, a nested sequence or an array) as a new read-only float64 array."""
    a = np.array(x, dtype=np.float64)
    a.flags.writeable = False
    return a
