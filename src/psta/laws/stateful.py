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
import math

import numpy as np
from jax.flatten_util import ravel_pytree

from psta._jax import in_x64, jax, jnp, x64
from psta._native import warn_once
from psta.laws.psmc import psmc_init, psmc_params, psmc_step
from psta.laws.psta import psta_init, psta_options, psta_params, psta_step
from psta.laws.sta import sta_init, sta_options, sta_params, sta_step


class _StatefulLaw:
    """Common wrapper: ``params`` + compiled ``step`` + mutable ``state``.

    One call runs one compiled program with the state as one flat vector and
    the parameters as compile-time constants (a pytree of arguments costs
    about 1 µs per leaf to hand over); assigning :attr:`params` recompiles.
    """

    @in_x64
    def __init__(self, params, init, step, **options):
        self._init = init
        self._raw_step = functools.partial(step, **options)
        self.params = params
        self.reset()

    @property
    def params(self):
        """The law's parameters (a NamedTuple); assigning new ones recompiles the step."""
        return self._params

    @params.setter
    def params(self, value) -> None:
        self._params, self._programs, self._natives = value, {}, {}

    @property
    def state(self):
        """The law's state (a NamedTuple of arrays)."""
        with x64():
            return self._unravel(self._flat)

    @state.setter
    def state(self, value) -> None:
        with x64():
            self._flat, self._unravel = ravel_pytree(value)

    @in_x64
    def reset(self) -> None:
        """Return to the initial (zero) state."""
        self.state = self._init(self.params)
        self.nonfinite_inputs = 0

    def _program(self, sigma, lo, hi):
        """The compiled step for inputs shaped like these and the state's current size.

        A first call with ``sigma`` wider than the state (scalar gains, vector
        input) broadcasts the state once, as the step itself would.
        """
        key = (sigma.shape, lo is None, hi is None, self._flat.size)
        if key not in self._programs:
            params, raw, st = self._params, self._raw_step, self.state
            out = jax.eval_shape(raw, params, st, sigma, lo, hi)[0]
            if jax.tree_util.tree_map(jnp.shape, out) != jax.tree_util.tree_map(jnp.shape, st):
                self.state = jax.tree_util.tree_map(lambda a, o: jnp.broadcast_to(a, o.shape),
                                                    st, out)
                key = (*key[:3], self._flat.size)
            unravel = self._unravel

            def flat_step(flat, sigma, lo, hi):
                st, u = raw(params, unravel(flat), sigma, lo, hi)
                return ravel_pytree(st)[0], u

            self._programs[key] = jax.jit(flat_step)
        return self._programs[key]

    def _native(self):
        """The scalar step (no extra bounds) as native code (:mod:`psta._cgen`), or None.

        Built on the first scalar call and cached with the programs; None, with
        a warning once, when there is no C++ compiler or the translator refuses
        the step (the XLA program serves instead, same results).  The
        translator is imported here, on the first scalar call, not with psta.
        """
        key = self._flat.size
        if key not in self._natives:
            from psta import _cgen

            params, raw, unravel = self._params, self._raw_step, self._unravel

            def flat_step(flat, sigma):
                st, u = raw(params, unravel(flat), sigma[0], None, None)
                return ravel_pytree(st)[0], jnp.reshape(u, (1,))

            buf, sig, out = np.array(self._flat, dtype=np.float64), np.zeros(1), np.zeros(1)
            try:
                with x64():
                    shapes = jax.eval_shape(flat_step, buf, sig)
                    native = (_cgen.NativeStep(flat_step, [buf, sig], [buf, out], stem="law")
                              if shapes[0].shape == buf.shape and shapes[1].shape == (1,)
                              else None)
            except (_cgen.TranslationError, _cgen.BuildError, OSError) as exc:
                warn_once(f"psta: native law steps are unavailable ({exc}); XLA programs run "
                          "instead (same results, about 20 us more per call)")
                native = None
            self._natives[key] = native
        return self._natives[key]

    def step(self, sigma, lo=None, hi=None):
        """Advance one control step with sliding variable ``sigma``; return ``u*``."""
        if lo is None and hi is None and isinstance(sigma, (float, int, np.floating)):
            native = self._native()
            if native is not None:  # the scalar fast path: about 1 µs
                x = float(sigma)
                if not math.isfinite(x):
                    self.nonfinite_inputs += 1
                buf = native.ins[0]
                if self._flat is not buf:
                    buf[:] = self._flat
                    self._flat = buf
                native.ins[1][0] = x
                native()
                return float(native.outs[1][0])
        sigma = np.asarray(sigma, dtype=np.float64)
        if not np.isfinite(sigma).all():
            self.nonfinite_inputs += 1
        with x64():
            self._flat, u = self._program(sigma, lo, hi)(self._flat, sigma, lo, hi)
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
