"""psta: proxy-based super-twisting control for quadrotors and aerial manipulators.

The 1-D laws are exported here for per-step use::

    import psta
    law = psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3)
    u = law.step(0.1)

Importing ``psta`` itself loads nothing heavy: JAX is imported (and set up
by :mod:`psta._jax`) the first time a law, controller or simulator is used,
so ``psta --version`` and a bad command line answer at once.
"""

__all__ = ["PSMC", "PSTA", "STA"]
__version__ = "0.1.0"


def __getattr__(name):  # PEP 562: the laws are imported on first use
    if name in __all__:
        from psta import laws

        return getattr(laws, name)
    raise AttributeError(f"module 'psta' has no attribute {name!r}")
