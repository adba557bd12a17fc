"""SO(3) helpers (see :mod:`psta.geometry.so3`)."""
