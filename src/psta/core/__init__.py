"""What every layer shares, below all of them: one validation error, constants, record types.

* :mod:`psta.core.errors`: :class:`ValidationError`, the one error of a refused
  value (a scenario field, a gain, a vehicle parameter, a law parameter, a
  command-line value), and the helpers its messages use;
* :mod:`psta.core.constants`: the numbers several layers default to;
* :mod:`psta.core.types`: the records plants, controllers, trajectories and the
  engine exchange (``Wrench``, ``Measurement``, ``Reference``; JAX arrays, so
  imported from there, not here);
* :mod:`psta.core.arrays`: the numbers of a record being built (``f64``: read-only
  NumPy arrays, no XLA program compiled to build them).

It imports no layer (``tests/test_layers.py``), and this package itself no JAX.
"""

from psta.core.constants import DIVERGED_ERROR_M, GRAVITY_M_S2, LATENCY_BUDGET_S
from psta.core.errors import ValidationError

__all__ = ["DIVERGED_ERROR_M", "GRAVITY_M_S2", "LATENCY_BUDGET_S", "ValidationError"]
