"""Replay a recorded flight open loop: the same inputs, step by step, through the C core and
through the JAX controller (float64, or float32 as :func:`psta.sim.runner.rollout_float32`).

A recording is a dict of arrays over the control steps: the measurement ``p, v, R, w`` and
the reference ``ref_p, ref_v, ref_a, ref_j, ref_yaw, ref_yaw_rate`` (world z up, body FLU,
SI units).  Each replay returns the commands as an ``(n, 4)`` array ``[thrust N, moment N m
(body)]``.  The JAX replay takes the controller's parameters as arguments of the compiled
program (not constants XLA could fold), as a firmware keeps its gains in memory.

The float32 JAX replay must run in a process that traces nothing in float64 (see
``rollout_float32``): ``python -m psta.firmware.replay SPEC.json OUT.npz`` runs a list of
cases there (each ``{"scenario", "sets", "controller", "inputs"}``, inputs an ``.npz`` of a
recording) and writes ``OUT.npz`` with one ``(n, 4)`` array per case.
"""

from __future__ import annotations

import ctypes
import json
import sys

import numpy as np

from psta.controllers.base import ControllerFns
from psta.core.types import Measurement, Reference

FIELDS = ("p", "v", "R", "w", "ref_p", "ref_v", "ref_a", "ref_j", "ref_yaw", "ref_yaw_rate")


def replay_c(ctrl: ControllerFns, rec: dict) -> np.ndarray:
    """The C-core controller ``ctrl`` (``psta-c`` ...) over ``rec``: ``(n, 4)`` float32."""
    from psta.firmware import core

    lib, params = ctrl.params.lib, ctypes.byref(ctrl.params.c)
    state = type(ctrl.state).from_buffer_copy(ctrl.state)
    meas = np.concatenate([np.asarray(rec[k], np.float32).reshape(len(rec["p"]), -1)
                           for k in ("p", "v", "R", "w")], axis=1)
    ref = np.concatenate([np.asarray(rec[k], np.float32).reshape(len(rec["p"]), -1)
                          for k in FIELDS[4:]], axis=1)
    out, o = np.empty((len(meas), 4), np.float32), core.Output()
    for k in range(len(meas)):
        m = core.Measurement.from_buffer_copy(meas[k].tobytes())
        r = core.Reference.from_buffer_copy(ref[k].tobytes())
        lib.psta_step(params, ctypes.byref(state), ctypes.byref(m), ctypes.byref(r),
                      ctypes.byref(o))
        out[k, 0], out[k, 1:] = o.thrust, o.moment
    return out


def replay_jax(ctrl: ControllerFns, rec: dict, single: bool = False) -> np.ndarray:
    """The JAX controller ``ctrl`` over ``rec`` (one ``lax.scan``): ``(n, 4)``.

    ``single``: parameters, state and inputs rounded to float32 and the program traced
    with 64-bit mode off (call it only in a process that runs nothing in float64).
    """
    from psta._jax import jax, jnp, x32, x64

    real = np.float32 if single else np.float64

    def cast(tree):
        return jax.tree_util.tree_map(
            lambda a: np.asarray(a, real) if np.issubdtype(np.asarray(a).dtype, np.floating)
            else a, tree)

    xs = {k: np.asarray(rec[k], real) for k in FIELDS}

    def body(params, state, x):
        meas = Measurement(p=x["p"], v=x["v"], R=x["R"], w=x["w"])
        ref = Reference(p=x["ref_p"], v=x["ref_v"], a=x["ref_a"], j=x["ref_j"],
                        yaw=x["ref_yaw"], yaw_rate=x["ref_yaw_rate"])
        state, cmd = ctrl.step(params, state, meas, ref)
        return state, jnp.concatenate([jnp.atleast_1d(cmd.thrust), cmd.moment])

    with x32() if single else x64():
        params, state = cast(ctrl.params), cast(ctrl.state)
        run = jax.jit(lambda p, s, x: jax.lax.scan(lambda c, xk: body(p, c, xk), s, x)[1])
        out = np.asarray(run(params, state, xs))
    if out.dtype != real:  # pragma: no cover - a JAX change would show here
        raise RuntimeError(f"replay computed in {out.dtype}")
    return out


def _main(spec_path: str, out_path: str) -> None:
    """Float32 replays of the cases in ``spec_path`` (module docstring)."""
    from psta._jax import configure_process

    configure_process()
    from psta.experiments.assembly import build_run
    from psta.scenarios.loader import load_scenario

    out = {}
    with open(spec_path) as f:
        cases = json.load(f)
    for i, case in enumerate(cases):
        sc = load_scenario(case["scenario"], case["sets"])
        ctrl = build_run(sc, case["controller"]).controller
        rec = dict(np.load(case["inputs"]))
        out[f"case{i}"] = replay_jax(ctrl, rec, single=True)
    np.savez(out_path, **out)


if __name__ == "__main__":
    _main(sys.argv[1], sys.argv[2])
