"""Per-call cost of psta's controllers embedded in a user's Python loop.

Measures, in one run on this machine: construction and first-call time of
``psta.make_controller`` (the step is compiled at construction, so the
first call has no compile stall), the median and 99th percentile of
``Controller.step`` for ``psta`` and ``psta-obs`` on rotorpy's hummingbird,
with each backend (``native``: the step's jaxpr translated to C++ by
:mod:`psta._cgen`; ``xla``: a compiled XLA program),
the same through :class:`psta.integrations.rotorpy.PstaControl`, the 1-D law
wrapper ``psta.PSTA.step``, and, beside them, rotorpy's own ``SE3Control``
(NumPy) on the same state.  Each call is timed alone with
``time.perf_counter``; the inputs change from call to call (a slow circle), so
nothing is cached.  A benchmark, not a timed test: the smoke test only checks
that it runs.

Each row is measured in two processes: one set up as a host program that
imports psta and changes nothing (JAX's defaults: asynchronous CPU dispatch,
float32 outside psta's calls) and one set up by
:func:`psta._jax.configure_process`, as psta's own programs are (computations
run inline on the calling thread); the difference is the hand-over to JAX's
dispatch thread, most of a call this small.

Run:  .venv/bin/python benchmarks/embed.py [--calls N] [--out FILE] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import docs_page
from psta._jax import configure_process

GOALS_US = {"controller": (20.0, 100.0), "law": (5.0, None)}


def _hummingbird():
    """rotorpy's hummingbird parameters, or None when rotorpy is not installed."""
    try:
        from rotorpy.vehicles.hummingbird_params import quad_params
    except ImportError:
        return None
    return quad_params


def _states(n):
    """``n`` rotorpy-style states and flat outputs on a 1 m circle at 0.2 Hz."""
    out = []
    for k in range(n):
        t = 0.01 * k
        c, s = np.cos(0.4 * np.pi * t), np.sin(0.4 * np.pi * t)
        half = 0.05 * np.sin(t)  # a slowly varying yaw, quaternion (x, y, z, w)
        state = {"x": np.array([c, s, 1.0]) + 0.01, "v": 0.4 * np.pi * np.array([-s, c, 0.0]),
                 "q": np.array([0.0, 0.0, np.sin(half), np.cos(half)]),
                 "w": np.array([0.01, -0.02, 0.03])}
        flat = {"x": np.array([c, s, 1.0]), "x_dot": state["v"],
                "x_ddot": -(0.4 * np.pi) ** 2 * np.array([c, s, 0.0]),
                "x_dddot": np.zeros(3), "x_ddddot": np.zeros(3), "yaw": 0.0, "yaw_dot": 0.0}
        out.append((t, state, flat))
    return out


def _time_calls(fn, inputs):
    """Median and 99th percentile (µs) of ``fn(*x)`` over ``inputs``, first call (ms)."""
    t0 = time.perf_counter()
    fn(*inputs[0])
    first = (time.perf_counter() - t0) * 1e3
    ts = np.empty(len(inputs) - 1)
    for i, x in enumerate(inputs[1:]):
        t0 = time.perf_counter()
        fn(*x)
        ts[i] = time.perf_counter() - t0
    return float(np.median(ts) * 1e6), float(np.percentile(ts, 99) * 1e6), first


def _rows(n_calls):
    import psta
    from psta.integrations.rotorpy import PstaControl, vehicle_from_quad_params

    qp = _hummingbird()
    states = _states(n_calls)
    rows = []
    if qp is not None:
        vehicle = vehicle_from_quad_params(qp)
    else:
        vehicle = psta.Vehicle(mass_kg=0.5, inertia_kgm2=[3.65e-3, 3.68e-3, 7.03e-3],
                               rotors="quadx", arm_m=0.12, kf=5.57e-6, km=0.0136,
                               rotor_speed_max_rad_s=1500.0, motor_time_constant_s=0.005)
    for name, backend in (("psta", "native"), ("psta", "xla"), ("psta-obs", "native"),
                          ("psta-obs", "xla")):
        t0 = time.perf_counter()
        ctrl = psta.make_controller(name, vehicle, rate_hz=100.0, backend=backend)
        build = time.perf_counter() - t0

        def call(t, st, fl, ctrl=ctrl):
            q = st["q"]
            return ctrl.step(position=st["x"], velocity=st["v"], attitude=np.r_[q[3], q[:3]],
                             angular_velocity=st["w"], ref_position=fl["x"],
                             ref_velocity=fl["x_dot"], ref_acceleration=fl["x_ddot"],
                             ref_yaw=fl["yaw"], t=t)

        rows.append((f"psta.make_controller({name!r}, backend={backend!r}).step", build,
                     *_time_calls(call, states), "controller"))
    if qp is not None:
        from rotorpy.controllers.quadrotor_control import SE3Control

        t0 = time.perf_counter()
        wrapped = PstaControl(qp)
        build = time.perf_counter() - t0
        rows.append(("PstaControl.update (rotorpy interface)", build,
                     *_time_calls(wrapped.update, states), "controller"))
        t0 = time.perf_counter()
        se3 = SE3Control(qp)
        build = time.perf_counter() - t0
        rows.append(("rotorpy SE3Control.update (NumPy)", build,
                     *_time_calls(se3.update, states), None))
    t0 = time.perf_counter()
    law = psta.PSTA(K=20.0, B=8.0, H=0.4, F1=10.0, F2=5.0, F=20.0, h=1e-3)
    build = time.perf_counter() - t0
    sig = [(0.1 * np.sin(0.01 * k),) for k in range(n_calls)]
    rows.append(("psta.PSTA.step (1-D law, scalar)", build, *_time_calls(law.step, sig), "law"))
    return rows


SETUPS = {"host": "host defaults (async dispatch)", "psta": "configure_process (inline)"}


def table(rows) -> str:
    lines = ["| call | JAX set-up | build [s] | first call [ms] | median [µs] | p99 [µs] | "
             "goal (median / p99) | reached |", "|---|---|---:|---:|---:|---:|---|---|"]
    for name, setup, build, med, p99, first, goal in rows:
        if goal is None:
            goal_s, ok = "-", "-"
        else:
            g_med, g_p99 = GOALS_US[goal]
            goal_s = f"<= {g_med:g} µs" + (f" / <= {g_p99:g} µs" if g_p99 else "")
            ok = "yes" if med <= g_med and (g_p99 is None or p99 <= g_p99) else "no"
        lines.append(f"| {name} | {SETUPS[setup]} | {build:.2f} | {first:.2f} | {med:.1f} | "
                     f"{p99:.1f} | {goal_s} | {ok} |")
    return "\n".join(lines)


def _measure(setup: str, n: int) -> list:
    """The rows measured in a fresh process set up as ``setup`` (module docstring)."""
    res = subprocess.run([sys.executable, __file__, "--calls", str(n), "--only", setup],
                         capture_output=True, text=True, check=True)
    return [tuple(r) for r in json.loads(res.stdout)]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=5000, help="timed calls per row")
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    ap.add_argument("--smoke", action="store_true", help="a few calls per row (CI)")
    ap.add_argument("--only", choices=sorted(SETUPS), help=argparse.SUPPRESS)
    docs_page.add_argument(ap, "results/embed.md", "embed")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    n = 20 if args.smoke else max(args.calls, 10)
    if args.only:  # one process, one set-up: rows as JSON on stdout
        if args.only == "psta":
            configure_process()
        print(json.dumps([(r[0], args.only, *r[1:]) for r in _rows(n)]))
        return
    rows = _measure("host", n) + _measure("psta", n)
    order = [r[0] for r in rows]
    rows.sort(key=lambda r: order.index(r[0]))  # each call's two rows together
    text = table(rows)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
