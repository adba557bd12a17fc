"""psta's compiled closed loop against two peers, each at its own default step size.

* **rotorpy** (``Environment`` with its ``SE3Control`` on rotorpy's
  Crazyflie, 100 Hz default ``sim_rate``) on the same 1 m / 0.1 Hz circle
  for 20 s, one vehicle: real-time factor (simulated s per wall s).
* **crazyflow** (``Sim`` with its defaults: first-principles dynamics,
  Euler, 500 Hz, onboard state controller at 100 Hz) flying the same
  circle in one jitted ``lax.scan`` over ``N`` worlds: vehicle-steps per
  second and real-time factor.
* **psta**: the PSTA cascade on ``paper-circle`` at 1 kHz (``psta.experiments.speed``).

Each measurement runs in a fresh subprocess (psta's process set-up sets XLA
flags that must not reach the peers; the peers' own first calls are compiled
and excluded from the timings): psta's under this interpreter, the peers' under
``--peers-python`` (default ``$PSTA_PEERS_PYTHON``, else this interpreter).  A
peer that is not installed is reported and skipped.  crazyflow wants
jax != 0.10.2, so it lives best in a virtual environment of its own, outside the
repository, with psta installed into it too::

    python3 -m venv ~/.cache/psta-peers
    ~/.cache/psta-peers/bin/pip install -e '.[peers]'   # rotorpy, crazyflow; jax 0.10.1
    .venv/bin/python benchmarks/peers.py --peers-python ~/.cache/psta-peers/bin/python \
        [--quick] [--json FILE] [--pin CPU] [--batch-only] [--rounds N]

``--pin CPU`` runs every worker under ``taskset -c CPU`` (one core each,
crazyflow's XLA then has one thread too); ``--batch-only`` measures only the
batch of 4096 (psta's native loop, crazyflow's jitted ``Sim``); ``--rounds N``
repeats the measurements, alternating the sides, and prints each round's ratio.
Besides wall time each timing records the process's CPU time: vehicle-steps per
CPU second, which other jobs on a shared machine disturb much less than the wall
time of a pinned process that waits for its core.

Prints the ratios psta / peer of real-time factors (single vehicle vs
rotorpy) and of vehicle-steps per second (batched, vs crazyflow; psta's batch both as its
XLA program, one thread, and as its native loop, :func:`psta.sim.batch.run_native`, with one
and two threads, in float64 and in float32: crazyflow's precision).
Benchmarks never assert timings.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

DURATION_S = 20.0
RADIUS_M, FREQ_HZ = 1.0, 0.1
BATCH = 4096


def _timed(fn, repeats: int) -> tuple[float, float]:
    """``(wall s, CPU s)`` of ``fn()``: the best of ``repeats`` calls each."""
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return wall, cpu


def _worker_psta(quick: bool, batch_only: bool) -> dict:
    import numpy as np

    from psta._jax import configure_process
    from psta.experiments import speed
    from psta.experiments.batches import prepare_batch
    from psta.sim import batch

    configure_process()  # psta's process set-up, in this subprocess only
    n_b = 200 if quick else 1000
    sc_b, ctrl_b = speed._scenario(n_b)
    prog_b = prepare_batch(sc_b, ctrl_b, **speed.batch_inputs(sc_b, BATCH))
    out = {"dt_s": sc_b.dt, "batch": BATCH}
    for precision, tag in (("float64", ""), ("float32", "_float32")):
        # trace, translate and build (or load) the native loop
        batch.run_native(prog_b, 1, precision=precision)
        native = {th: _timed(lambda th=th, p=precision: batch.run_native(prog_b, th,
                                                                        precision=p), 2)
                  for th in ((1,) if batch_only else (1, 2))}
        out[f"native{tag}_vehicle_steps_per_s"] = {str(k): BATCH * n_b / w
                                                   for k, (w, _) in native.items()}
        out[f"native{tag}_cpu_vehicle_steps_per_s"] = {str(k): BATCH * n_b / c
                                                       for k, (_, c) in native.items()}
    if batch_only:
        return out
    sc, ctrl = speed._scenario(2000 if quick else None)
    prog = prepare_batch(sc, ctrl)
    compiled = prog.lower().compile()
    wall = speed._best(lambda: prog.run(compiled), 3)
    cb = prog_b.lower().compile()
    wall_b = speed._best(lambda: prog_b.run(cb), 2)
    res = prog.result(prog.run(compiled))
    return {**out, "sim_s": sc.n_steps * sc.dt, "wall_s": wall,
            "rtf_single": sc.n_steps * sc.dt / wall,
            "pos_rmse_m": float(np.asarray(res.metrics["pos_rmse_m"])),
            "batch_vehicle_steps_per_s": BATCH * n_b / wall_b,
            "rtf_batch": BATCH * n_b * sc.dt / wall_b}


def _worker_rotorpy(quick: bool, batch_only: bool) -> dict:
    import numpy as np
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    T = 2.0 if quick else DURATION_S
    x0 = {"x": np.array([RADIUS_M, 0.0, 0.0]), "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]),
          "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, 1788.53)}
    traj = ThreeDCircularTraj(center=np.zeros(3), radius=np.array([RADIUS_M, RADIUS_M, 0.0]),
                              freq=np.array([FREQ_HZ, FREQ_HZ, 0.0]))
    env = Environment(vehicle=Multirotor(quad_params, initial_state=x0),
                      controller=SE3Control(quad_params), trajectory=traj)
    t0 = time.perf_counter()
    out = env.run(t_final=T, plot=False, animate_bool=False, verbose=False)
    wall = time.perf_counter() - t0
    err = out["state"]["x"] - out["flat"]["x"]
    return {"dt_s": 1.0 / env.sim_rate, "sim_s": T, "wall_s": wall, "rtf_single": T / wall,
            "pos_rmse_m": float(np.sqrt(np.mean(np.sum(err**2, axis=1))))}


def _worker_crazyflow(quick: bool, batch_only: bool) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from crazyflow.control import Control
    from crazyflow.sim import Sim
    from crazyflow.sim import functional as cf

    jax.config.update("jax_enable_x64", False)  # crazyflow's default precision
    out = {"sizes": {}}
    w = 2 * np.pi * FREQ_HZ
    for N in ((BATCH,) if batch_only else (1, 64) if quick else (1, 64, 1024, BATCH)):
        sim = Sim(n_worlds=N, n_drones=1, control=Control.state, device="cpu")
        sub = sim.freq // sim.control_freq
        n_ctrl = int((0.5 if quick else 2.0) * sim.control_freq)
        step = sim.build_step_fn()

        def rollout(data, step=step, sub=sub, n_ctrl=n_ctrl, sim=sim, N=N):
            def ctrl(data, k):
                t = k / sim.control_freq
                c, s = jnp.cos(w * t), jnp.sin(w * t)
                pos = jnp.stack([RADIUS_M * c, RADIUS_M * s, 1.0 + 0.0 * t])
                vel = jnp.stack([-RADIUS_M * w * s, RADIUS_M * w * c, 0.0 * t])
                acc = jnp.stack([-RADIUS_M * w * w * c, -RADIUS_M * w * w * s, 0.0 * t])
                cmd = jnp.concatenate([pos, vel, acc, jnp.array([0.0, 0.0, 0.0, 1.0]),
                                       jnp.zeros(3)])
                data = cf.state_control(data, jnp.broadcast_to(cmd, (N, 1, 16)))
                return step(data, n_steps=sub), None

            return jax.lax.scan(ctrl, data, jnp.arange(n_ctrl))[0]

        run = jax.jit(rollout)
        jax.block_until_ready(run(sim.data))  # compile
        best, cpu = _timed(lambda run=run, sim=sim: jax.block_until_ready(run(sim.data)), 2)
        steps = n_ctrl * sub
        out["sizes"][str(N)] = {"vehicle_steps_per_s": N * steps / best,
                                "rtf": N * steps / sim.freq / best,
                                "cpu_vehicle_steps_per_s": N * steps / cpu,
                                "cpu_rtf": N * steps / sim.freq / cpu}
        out["dt_s"] = 1.0 / sim.freq
        sim.close()
    return out


WORKERS = {"psta": _worker_psta, "rotorpy": _worker_rotorpy, "crazyflow": _worker_crazyflow}
MODULES = {"rotorpy": "rotorpy", "crazyflow": "crazyflow", "psta": "psta"}


def _run(name: str, quick: bool, batch_only: bool = False, python: str | None = None,
         pin: str | None = None) -> dict:
    python = sys.executable if name == "psta" or not python else python
    probe = subprocess.run([python, "-c", f"import {MODULES[name]}"],
                           capture_output=True, text=True)
    if probe.returncode:
        last = (probe.stderr.strip().splitlines() or ["import failed"])[-1]
        return {"skipped": f"{name} cannot be imported here ({last}); install it with "
                           "pip install '.[peers]', best in a separate environment "
                           "(crazyflow excludes jax 0.10.2, pip then takes jax 0.10.1)"}
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    cmd = ([*(["taskset", "-c", pin] if pin is not None else []), python,
            os.path.abspath(__file__), "--worker", name]
           + ["--quick"] * quick + ["--batch-only"] * batch_only)
    # in a scratch directory: MuJoCo (under crazyflow) writes MUJOCO_LOG.TXT into the cwd
    with tempfile.TemporaryDirectory() as scratch:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=scratch)
    if proc.returncode:
        tail = "\n".join(proc.stderr.strip().splitlines()[-5:])
        return {"skipped": f"{name} failed:\n{tail}"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _report(res: dict) -> tuple[float, ...] | None:
    """Print one round; ``(wall, CPU)`` ratios of real-time factors, psta's native loop on one
    thread / crazyflow's batch, in float64 then float32 (``None`` without both)."""
    p, r, c = res["psta"], res.get("rotorpy", {"skipped": "not run"}), res["crazyflow"]
    for name, val in res.items():
        print(f"{name}: SKIPPED -- {val['skipped']}" if "skipped" in val else
              f"{name}: {json.dumps(val)}")
    if "skipped" in p:
        return None
    if "rtf_single" in p:
        print(f"\npsta single: real-time factor {p['rtf_single']:.0f} at dt = "
              f"{p['dt_s'] * 1e3:g} ms")
    if "skipped" not in r:
        ratio = p["rtf_single"] / r["rtf_single"]
        print(f"rotorpy single: real-time factor {r['rtf_single']:.1f} at dt = "
              f"{r['dt_s'] * 1e3:g} ms -> psta / rotorpy = {ratio:.0f}x")
    if "skipped" in c:
        return None
    size = str(p["batch"]) if str(p["batch"]) in c["sizes"] else max(c["sizes"], key=int)
    cv = c["sizes"][size]
    print(f"crazyflow ({size} worlds, dt = {c['dt_s'] * 1e3:g} ms): "
          f"{cv['vehicle_steps_per_s']:.3g} vehicle-steps/s, real-time factor {cv['rtf']:.3g} "
          f"(per CPU second: {cv['cpu_vehicle_steps_per_s']:.3g}, {cv['cpu_rtf']:.3g})")
    if "batch_vehicle_steps_per_s" in p:
        print(f"psta batched ({p['batch']}), XLA: {p['batch_vehicle_steps_per_s']:.3g} "
              f"vehicle-steps/s (real-time factor {p['rtf_batch']:.3g}) -> psta / crazyflow = "
              f"{p['batch_vehicle_steps_per_s'] / cv['vehicle_steps_per_s']:.2f}x in steps, "
              f"{p['rtf_batch'] / cv['rtf']:.2f}x in real-time factor")
    ratios = []
    for tag, label in (("", "float64"), ("_float32", "float32, crazyflow's precision")):
        for th, v in p[f"native{tag}_vehicle_steps_per_s"].items():
            cpu = p[f"native{tag}_cpu_vehicle_steps_per_s"][th]
            print(f"psta batched, native loop ({label}), {th} thread(s): {v:.3g} vehicle-steps/s "
                  f"(per CPU second {cpu:.3g}) -> psta / crazyflow = "
                  f"{v / cv['vehicle_steps_per_s']:.2f}x in steps, "
                  f"{v * p['dt_s'] / cv['rtf']:.2f}x in real-time factor "
                  f"({cpu * p['dt_s'] / cv['cpu_rtf']:.2f}x per CPU second)")
        v = p[f"native{tag}_vehicle_steps_per_s"]["1"]
        cpu = p[f"native{tag}_cpu_vehicle_steps_per_s"]["1"]
        ratios += [v * p["dt_s"] / cv["rtf"], cpu * p["dt_s"] / cv["cpu_rtf"]]
    return tuple(ratios)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs (smoke)")
    ap.add_argument("--json", help="write all results here")
    ap.add_argument("--peers-python", default=os.environ.get("PSTA_PEERS_PYTHON"),
                    help="interpreter of the peers' environment (default $PSTA_PEERS_PYTHON, "
                         "else this one)")
    ap.add_argument("--pin", metavar="CPU", help="run every worker under taskset -c CPU")
    ap.add_argument("--batch-only", action="store_true",
                    help="only the batch of 4096: psta's native loop and crazyflow")
    ap.add_argument("--rounds", type=int, default=1, help="repeat, alternating the sides")
    ap.add_argument("--worker", choices=sorted(WORKERS), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(WORKERS[args.worker](args.quick, args.batch_only)))
        return 0
    names = ("psta", "crazyflow") if args.batch_only else ("psta", "rotorpy", "crazyflow")
    rounds, ratios = [], []
    for k in range(max(1, args.rounds)):
        print(f"== round {k + 1}")
        res = {n: _run(n, args.quick, args.batch_only, args.peers_python, args.pin)
               for n in (names if k % 2 == 0 else names[::-1])}
        rounds.append(res)
        ratios.append(_report(res))
        if "skipped" in res["psta"]:
            return 1
    if args.rounds > 1 and None not in ratios:
        for i, label in ((0, "float64"), (2, "float32")):
            print(f"\npsta native ({label}, 1 thread) / crazyflow in real-time factor, by "
                  "round: wall " + ", ".join(f"{r[i]:.2f}x" for r in ratios)
                  + "; per CPU second " + ", ".join(f"{r[i + 1]:.2f}x" for r in ratios))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rounds if args.rounds > 1 else rounds[0], fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
