"""The position loop's linear oracle, shared by the closed-loop tests.

In sliding the PSTA (and PSMC) position loop is the PID ``u = K e + B e' + L int(e)``: the
proxy offset equals the error (``docs/controllers.md``, "The super-twisting gains"). A
sinusoidal acceleration disturbance of amplitude ``d`` at ``w`` then leaves an error of
amplitude ``d / |K - w^2 + i (B w - L / w)|`` (a rotating one: an error of constant norm).
"""

import numpy as np


def disturbance_error(controller, w: float, d: float) -> float:
    """The error amplitude (m) that ``controller``'s own position gains leave under ``d``
    (m/s^2) at ``w`` (rad/s); the gains are those it was built with (the design rule's,
    :mod:`psta.controllers.design`, unless overridden)."""
    g = controller.gains["position"]
    K, B, L = (float(np.asarray(g[k]).ravel()[0]) for k in ("K", "B", "L"))
    return d / abs(K - w**2 + 1j * (B * w - L / w))
