"""psta: proxy-based super-twisting control for quadrotors and aerial manipulators.

Importing the package enables float64 in JAX.  The 1-D laws are re-exported
here for per-step use::

    import psta
    law = psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3)
    u = law.step(0.1)
"""

from psta import _jax  # noqa: F401  (enables float64 first)
from psta.laws import PSMC, PSTA, STA

__all__ = ["PSMC", "PSTA", "STA"]
__version__ = "0.1.0"
