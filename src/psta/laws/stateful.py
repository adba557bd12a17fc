"""Thin stateful wrappers for per-step use from a robot or MuJoCo loop.

Each wrapper validates its parameters once, jit-compiles the pure step
function and keeps the state between calls::

    law = psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3)
    u = law.step(sigma)      # float for scalar sigma, ndarray for arrays
    law.reset()

A non-finite ``sigma`` never corrupts the state: that channel keeps its state
and repeats its last output (see :func:`psta.laws.psta.psta_step`);
:attr:`nonfinite_inputs` counts such calls.
"""

from __future__ import annotations

import functools

import numpy as np

from psta._jax import in_x64, jax
from psta.laws.psmc import psmc_init, psmc_params, psmc_step
from psta.laws.psta import psta_init, psta_options, psta_params, psta_step
from psta.laws.sta import sta_init, sta_options, sta_params, sta_step


class _StatefulLaw:
    """Common wrapper: ``params`` + jitted ``step`` + mutable ``state``."""

    @in_x64
    def __init__(self, params, init, step, **options):
        self.params = params
        self._init = init
        self._step = jax.jit(functools.partial(step, **options))
        self.nonfinite_inputs = 0
        self.reset()

    @in_x64
    def reset(self) -> None:
        """Return to the initial (zero) state."""
        self.state = self._init(self.params)
        self.nonfinite_inputs = 0

    @in_x64
    def step(self, sigma, lo=None, hi=None):
        """Advance one control step with sliding variable ``sigma``; return ``u*``."""
        sigma = np.asarray(sigma, dtype=np.float64)
        if not np.all(np.isfinite(sigma)):
            self.nonfinite_inputs += 1
        self.state, u = self._step(self.params, self.state, sigma, lo, hi)
        u = np.asarray(u)
        return float(u) if u.ndim == 0 else u


class PSTA(_StatefulLaw):
    """Proxy-based super-twisting law with state (see :mod:`psta.laws.psta`).

    Parameters
    ----------
    K, B, H, F1, F2, F : float or array_like
        Continuous-time gains of ``equ:u01_law``.
    h : float
        Control step, s.
    scheme : {"implicit", "printed", "explicit"}
    saturated_proxy : {"coupled", "kept"}
    L : float or array_like
        Integral gain on the proxy (beyond the paper, which uses 0).
    """

    @in_x64
    def __init__(self, K, B, H, F1, F2, F, h, scheme="implicit", saturated_proxy="coupled",
                 L=0.0):
        super().__init__(
            psta_params(K, B, H, F1, F2, F, h, L),
            psta_init,
            psta_step,
            **psta_options(scheme, saturated_proxy),
        )


class PSMC(_StatefulLaw):
    """Kikuuwe's proxy-based sliding mode control with state (see :mod:`psta.laws.psmc`)."""

    @in_x64
    def __init__(self, K, B, H, F, h, L=0.0):
        super().__init__(psmc_params(K, B, H, F, h, L), psmc_init, psmc_step)


class STA(_StatefulLaw):
    """Super-twisting controller with state (see :mod:`psta.laws.sta`).

    ``F=None`` disables saturation; ``b`` is the nominal input gain the
    implicit step predicts with; ``conditioned=False`` lets the integrator
    wind up while saturated.
    """

    @in_x64
    def __init__(self, k1, k2, h, F=None, b=1.0, scheme="implicit", conditioned=True):
        super().__init__(
            sta_params(k1, k2, h, F, b),
            sta_init,
            sta_step,
            conditioned=bool(conditioned),
            **sta_options(scheme),
        )
