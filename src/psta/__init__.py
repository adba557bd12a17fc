"""psta: proxy-based super-twisting control for quadrotors and aerial manipulators.

The 1-D laws are exported here for per-step use::

    import psta
    law = psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3)
    u = law.step(0.1)

and the controllers for a vehicle of your own (:mod:`psta.api`)::

    vehicle = psta.Vehicle(mass_kg=1.2, inertia_kgm2=[0.012, 0.012, 0.021], rotors="quadx",
                           arm_m=0.18, kf=1.1e-5, km=0.016, rotor_speed_max_rad_s=900.0)
    ctrl = psta.make_controller("psta", vehicle, rate_hz=200.0)

Importing ``psta`` itself loads nothing heavy: JAX is imported (and set up
by :mod:`psta._jax`) the first time a law, controller or simulator is used,
so ``psta --version`` and a bad command line answer at once.  A
:class:`Vehicle` is NumPy, and a controller whose native step was built before
from the same inputs is loaded from the cache without JAX (:mod:`psta.api`).
"""

__all__ = ["PSMC", "PSTA", "STA", "Rotor", "ValidationError", "Vehicle", "make_controller"]
__version__ = "0.1.0"

_LAWS = ("PSMC", "PSTA", "STA")


def __getattr__(name):  # PEP 562: nothing heavy is imported before it is used
    if name in _LAWS:
        from psta import laws

        return getattr(laws, name)
    if name in ("Rotor", "Vehicle", "make_controller"):
        from psta import api

        return getattr(api, name)
    if name == "ValidationError":  # what every refused value raises (psta.core.errors)
        from psta.core.errors import ValidationError

        return ValidationError
    raise AttributeError(f"module 'psta' has no attribute {name!r}")
