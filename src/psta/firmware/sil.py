"""The C core as psta controllers, software in the loop: ``psta-c``, ``psmc-c``, ``psta-obs-c``.

Each is the Python controller of the same name without ``-c`` (same gains schema, same
defaults from the design rule, and the scenario's ``[controllers.psta]`` ... table first,
:func:`psta.controllers.base.scenario_gains`), built by psta's own factory, its parameters
written into ``psta_params_t`` (:func:`psta.firmware.params.c_params`) and stepped by the
host build of ``firmware/core`` (:func:`psta.firmware.core.load`) in float32: measurement and
reference are rounded to float32 on the way in, the command comes back in float32.

The controllers are host controllers (``jittable = False``, as ``mpc``): ``psta run
--controller psta-c``, the sweeps' one-by-one fallback and :func:`psta.sim.runner.rollout`
fly them from the runner's Python loop; the compiled batch and the embedding API, which need
JAX controllers, refuse them with a message naming the JAX controllers.  The step is pure:
it copies the C state and returns the copy, so a controller's initial state can start any
number of flights.
"""

from __future__ import annotations

import ctypes
from typing import Any, NamedTuple

import numpy as np

from psta.controllers.base import ControllerContext, ControllerFns, register
from psta.controllers.cascade import (
    PSMC_SCHEMA,
    PSTA_SCHEMA,
    _psmc_defaults,
    _psta_defaults,
    make_psmc,
    make_psta,
)
from psta.controllers.observer import OBS_SCHEMA, _obs_defaults, make_psta_obs
from psta.core.types import Wrench
from psta.firmware.core import Measurement, Output, Params, Reference, State, load
from psta.firmware.params import c_params
from psta.schema import SchemaError


class CCoreParams(NamedTuple):
    """``params`` of a C-core controller."""

    c: Params  #: psta_params_t
    lib: Any  #: the loaded host library (psta.firmware.core.load)


def _f32(*parts) -> bytes:
    return np.concatenate([np.ravel(np.asarray(x, dtype=np.float32)) for x in parts]).tobytes()


def c_step(params: CCoreParams, state: State, meas, ref) -> tuple[State, Wrench]:
    """One step of the C core: ``(new state, Wrench)``; ``state`` is left unchanged."""
    new = State.from_buffer_copy(state)
    m = Measurement.from_buffer_copy(_f32(meas.p, meas.v, meas.R, meas.w))
    r = Reference.from_buffer_copy(_f32(ref.p, ref.v, ref.a, ref.j, ref.yaw, ref.yaw_rate))
    out = Output()
    params.lib.psta_step(ctypes.byref(params.c), ctypes.byref(new), ctypes.byref(m),
                         ctypes.byref(r), ctypes.byref(out))
    return new, Wrench(thrust=np.float64(out.thrust), moment=np.array(out.moment, np.float64))


def c_controller(name: str, inner: ControllerFns, ctx: ControllerContext) -> ControllerFns:
    """The C core configured as the built Python controller ``inner``."""
    p = c_params(inner, ctx)
    lib = load()
    state = State()
    code = lib.psta_init(ctypes.byref(state), ctypes.byref(p))
    if code:
        raise ValueError(f"controller '{name}' gains: the C core refused the parameters "
                         f"(psta_init: {lib.psta_error_name(code).decode()}); allowed: what "
                         f"the Python controller '{inner.name}' accepts")
    return ControllerFns(name=name, params=CCoreParams(p, lib), state=state, step=c_step,
                      jittable=False, gains=inner.gains)


def _register(name: str, base: str, summary: str, schema: dict, defaults, make) -> None:
    @register(name, f"{summary} -- the float32 C core (firmware/core), software in the loop",
              schema, defaults, inherits=base)
    def factory(ctx: ControllerContext, gains: dict) -> ControllerFns:
        if gains.get("latency_compensation"):
            raise SchemaError(f"controller '{name}' gains", "latency_compensation", True,
                              f"false (the C core has no predictor; '{base}' has one)")
        return c_controller(name, make(ctx, gains), ctx)


_register("psta-c", "psta", "PSTA cascade", PSTA_SCHEMA, _psta_defaults, make_psta)
_register("psmc-c", "psmc", "PSMC cascade", PSMC_SCHEMA, _psmc_defaults, make_psmc)
_register("psta-obs-c", "psta-obs", "PSTA cascade + wrench observer", OBS_SCHEMA, _obs_defaults,
          make_psta_obs)
