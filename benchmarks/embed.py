"""Start-up and per-call cost of psta's controllers embedded in a user's Python loop.

Start-up, each in fresh processes (the median of ``--runs``): the wall time of
``psta --help``, ``psta --version`` and ``psta list`` (the console script's
``psta.cli.main``), the time of ``import psta``, of ``psta.Vehicle(...)`` and of
building a native controller found in the cache (``make_controller`` in a new
process after one that built it), each with whether JAX was imported.

Per call, in one run on this machine: construction and first-call time of
``psta.make_controller`` (the step is compiled at construction, so the
first call has no compile stall), the median and 99th percentile of
``Controller.step`` for ``psta`` and ``psta-obs`` on rotorpy's hummingbird,
with each backend (``native``: the step's jaxpr translated to C++ by
:mod:`psta._cgen`; ``xla``: a compiled XLA program),
the same through :class:`psta.integrations.rotorpy.PstaControl` and
:class:`psta.integrations.mujoco.MujocoController` (and what each adds to the
step of its own controller on the same inputs), the 1-D law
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

Run:  .venv/bin/python benchmarks/embed.py [--calls N] [--runs N] [--out FILE] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import docs_page
from psta._jax import configure_process

GOALS_US = {"controller": (20.0, 100.0), "law": (5.0, None)}
OVERHEAD_GOAL_US = 20.0  #: what an integration may add to its controller's step, median
STARTUP_GOALS_S = {"cli": 0.3, "build": 0.2}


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
    # the controllers' own rows take the quaternion as psta orders it, (w, x, y, z)
    steps = [(t, st, fl, np.r_[st["q"][3], st["q"][:3]]) for t, st, fl in states]
    rows, overhead = [], []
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

        rows.append((f"psta.make_controller({name!r}, backend={backend!r}).step", build,
                     *_time_calls(_stepper(ctrl), steps), "controller"))
    if qp is not None:
        from rotorpy.controllers.quadrotor_control import SE3Control

        t0 = time.perf_counter()
        wrapped = PstaControl(qp)
        build = time.perf_counter() - t0
        update = _time_calls(wrapped.update, states)
        rows.append(("PstaControl.update (rotorpy interface)", build, *update, "controller"))
        own = _time_calls(_stepper(wrapped.controller), steps)[0]
        overhead.append(("PstaControl.update (rotorpy)", update[0], own))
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
    overhead.extend(_mujoco_overhead(n_calls))
    return rows, overhead


def _stepper(ctrl):
    """``Controller.step`` on one of the ``steps`` inputs (:func:`_rows`)."""

    def call(t, st, fl, q_wxyz):
        return ctrl.step(position=st["x"], velocity=st["v"], attitude=q_wxyz,
                         angular_velocity=st["w"], ref_position=fl["x"],
                         ref_velocity=fl["x_dot"], ref_acceleration=fl["x_ddot"],
                         ref_jerk=fl["x_dddot"], ref_yaw=fl["yaw"], ref_yaw_rate=fl["yaw_dot"],
                         t=t)

    return call


#: a 1 kg MJCF quadrotor whose CoM is off the body origin (the integration's lever arm)
QUAD_XML = """
<mujoco>
  <worldbody>
    <body name="quad" pos="0 0 1">
      <freejoint/>
      <geom type="box" size="0.08 0.08 0.02" mass="0.7"/>
      <geom type="sphere" size="0.03" pos="0.01 0 -0.06" mass="0.3"/>
      <site name="r1" pos="0.12 0.12 0.02"/><site name="r2" pos="-0.12 0.12 0.02"/>
      <site name="r3" pos="-0.12 -0.12 0.02"/><site name="r4" pos="0.12 -0.12 0.02"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" site="r1" gear="0 0 1 0 0 -0.02" ctrlrange="0 8"/>
    <motor name="m2" site="r2" gear="0 0 1 0 0 0.02" ctrlrange="0 8"/>
    <motor name="m3" site="r3" gear="0 0 1 0 0 -0.02" ctrlrange="0 8"/>
    <motor name="m4" site="r4" gear="0 0 1 0 0 0.02" ctrlrange="0 8"/>
  </actuator>
</mujoco>
"""


def _mujoco_overhead(n: int) -> list:
    """``MujocoController.step`` (state read from ``MjData``, commands written to ``ctrl``)
    and its controller's own ``step`` on the state it reads, median µs; [] without MuJoCo."""
    try:
        import mujoco

        from psta.integrations.mujoco import MujocoController
    except ImportError:
        return []
    model = mujoco.MjModel.from_xml_string(QUAD_XML)
    data = mujoco.MjData(model)
    mc = MujocoController(model, "quad", ["m1", "m2", "m3", "m4"], rate_hz=100.0)
    poses = []
    for k in range(n):  # a slow yaw and roll, drifting sideways
        half = 0.05 * np.sin(0.01 * k)
        poses.append((np.r_[0.01 * k, 0.0, 1.0, np.cos(half), 0.01, 0.0, np.sin(half)],
                      np.r_[0.1, 0.0, 0.0, 0.01 * np.sin(0.1 * k), 0.02, 0.03], 0.01 * k))
    ref = [0.0, 0.0, 1.2]
    wrapped, own = np.empty(n), np.empty(n)
    for i, (qpos, qvel, t) in enumerate(poses):
        data.qpos[:], data.qvel[:], data.time = qpos, qvel, t
        t0 = time.perf_counter()
        mc.step(data, ref)
        wrapped[i] = time.perf_counter() - t0
    mc.reset()
    for i, (qpos, qvel, t) in enumerate(poses):
        data.qpos[:], data.qvel[:], data.time = qpos, qvel, t
        state = mc.craft.state(data)
        t0 = time.perf_counter()
        mc.controller.step(**state, ref_position=ref, t=t)
        own[i] = time.perf_counter() - t0
    return [("MujocoController.step (MuJoCo)", float(np.median(wrapped[1:]) * 1e6),
             float(np.median(own[1:]) * 1e6))]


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


def overhead_table(rows) -> str:
    """What each integration adds to its own controller's step (same inputs, same process)."""
    lines = ["| integration | JAX set-up | its call, median [µs] | its controller's step, "
             "median [µs] | added [µs] | goal | reached |", "|---|---|---:|---:|---:|---|---|"]
    for name, setup, wrapped, own in rows:
        added = wrapped - own
        ok = "yes" if added <= OVERHEAD_GOAL_US else "no"
        lines.append(f"| {name} | {SETUPS[setup]} | {wrapped:.1f} | {own:.1f} | {added:.1f} | "
                     f"<= {OVERHEAD_GOAL_US:g} µs | {ok} |")
    return "\n".join(lines)


VEHICLE = ("psta.Vehicle(mass_kg=1.2, inertia_kgm2=[0.012, 0.012, 0.021], rotors='quadx', "
           "arm_m=0.18, kf=1.1e-5, km=0.016, rotor_speed_max_rad_s=900.0, "
           "motor_time_constant_s=0.02)")
#: a command line as the console script runs it; prints whether JAX was imported
CLI = ("import sys\nfrom psta.cli import main\ntry:\n    main({argv!r})\nexcept SystemExit:\n"
       "    pass\nprint('jax' in sys.modules, file=sys.stderr)")
#: a statement timed after its set-up in a fresh interpreter: prints seconds, JAX imported
TIMED = ("import sys, time\n{setup}\nt0 = time.perf_counter()\n{stmt}\n"
         "print(time.perf_counter() - t0, 'jax' in sys.modules, file=sys.stderr)")
#: start-up: (what, code, the process's wall time counts (else the statement's), goal key)
STARTUP = [
    ("psta --help", CLI.format(argv=["--help"]), True, "cli"),
    ("psta --version", CLI.format(argv=["--version"]), True, "cli"),
    ("psta list", CLI.format(argv=["list"]), True, "cli"),
    ("import psta", TIMED.format(setup="", stmt="import psta"), False, None),
    ("psta.Vehicle(...) (after import psta)",
     TIMED.format(setup="import psta", stmt=f"v = {VEHICLE}"), False, None),
    ("psta.make_controller('psta', vehicle, 200 Hz), native, from the cache (a new process)",
     TIMED.format(setup=f"import psta\nv = {VEHICLE}",
                  stmt="psta.make_controller('psta', v, rate_hz=200.0)"), False, "build"),
]


def _startup_once(code: str, wall: bool) -> tuple[float, float, bool]:
    """Seconds (the process's or the statement's), the process's CPU seconds (user + system:
    what a shared machine's load does not stretch) and whether JAX was imported."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True, check=True)
    seconds = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    words = res.stderr.split()
    return (seconds if wall else float(words[-2])), cpu, words[-1] == "True"


def startup(runs: int) -> list:
    """``(what, median s, median CPU s of the process, JAX imported in any run, goal key)``
    over ``runs`` processes each (after one unmeasured run: it fills the native cache and the
    OS's file cache)."""
    rows = []
    for what, code, wall, goal in STARTUP:
        _startup_once(code, wall)
        got = np.array([_startup_once(code, wall) for _ in range(runs)])
        rows.append((what, float(np.median(got[:, 0])), float(np.median(got[:, 1])),
                     bool(got[:, 2].any()), goal))
    return rows


def startup_table(rows, runs: int) -> str:
    lines = [f"| start-up | median [s] of {runs} fresh processes | the process's CPU time [s] | "
             "JAX imported | goal | reached |", "|---|---:|---:|---|---|---|"]
    for what, seconds, cpu, jax_imported, goal in rows:
        if goal is None:
            goal_s, ok = "no JAX", "no" if jax_imported else "yes"
        else:
            limit = STARTUP_GOALS_S[goal]
            goal_s, ok = f"< {limit:g} s", "yes" if seconds < limit else "no"
        lines.append(f"| {what} | {seconds:.3f} | {cpu:.3f} | "
                     f"{'yes' if jax_imported else 'no'} | {goal_s} | {ok} |")
    return "\n".join(lines)


def _measure(setup: str, n: int) -> tuple[list, list]:
    """The rows measured in a fresh process set up as ``setup`` (module docstring)."""
    res = subprocess.run([sys.executable, __file__, "--calls", str(n), "--only", setup],
                         capture_output=True, text=True, check=True)
    calls, overhead = json.loads(res.stdout)
    return [tuple(r) for r in calls], [tuple(r) for r in overhead]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=5000, help="timed calls per row")
    ap.add_argument("--runs", type=int, default=7, help="fresh processes per start-up row")
    ap.add_argument("--out", type=Path, help="also write the tables to this file")
    ap.add_argument("--smoke", action="store_true", help="a few calls per row (CI)")
    ap.add_argument("--only", choices=sorted(SETUPS), help=argparse.SUPPRESS)
    docs_page.add_argument(ap, "results/embed.md", "embed")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    n = 20 if args.smoke else max(args.calls, 10)
    if args.only:  # one process, one set-up: rows as JSON on stdout
        if args.only == "psta":
            configure_process()
        calls, overhead = _rows(n)
        print(json.dumps([[(r[0], args.only, *r[1:]) for r in calls],
                          [(r[0], args.only, *r[1:]) for r in overhead]]))
        return
    runs = 1 if args.smoke else max(args.runs, 1)
    started = startup(runs)
    (host, host_over), (own, own_over) = _measure("host", n), _measure("psta", n)
    rows = host + own
    order = [r[0] for r in rows]
    rows.sort(key=lambda r: order.index(r[0]))  # each call's two rows together
    text = "\n\n".join([f"Measured {docs_page.machine()}.", startup_table(started, runs),
                         table(rows), overhead_table(host_over + own_over)])
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
