"""Speed of the compiled closed loop: ``paper-circle``, PSTA cascade, 1 kHz, float64, CPU.

:func:`measure_speed` is the benchmark of the issue (``psta bench speed``):

``compile_s``
    tracing, lowering and XLA compilation of the single 20 s rollout, s.
``single_steps_per_s``
    control steps per second of that rollout (20,000 steps, streaming
    metrics, no stored trajectory), best of ``repeats`` runs after compilation.
``batch_vehicle_steps_per_s``
    vehicle-steps per second of :func:`psta.sim.batch.batch_rollout` for 1,
    64, 1024 and 4096 vehicles.  The batch is real: the true mass and
    inertia are scaled per vehicle (0.8-1.2, shuffled independently) and the
    start is offset by up to 0.5 m per axis; the controller keeps the nominal
    model.  Each size flies ``min(20 s, 4e6 / B steps)`` (at least 200 steps)
    so that every measurement takes a few seconds; best of ``repeats``.
``peak_rss_mb``
    peak resident memory of the process (``ru_maxrss``), MB.

The scenario is ``load_scenario("paper-circle", ["control_rate_hz=1000",
"plant_substeps=1"])``: one RKMK4 sub-step per 1 ms control period is the
same plant step (1 ms) as the scenario's default 100 Hz x 10 sub-steps, so
the plant is integrated exactly as accurately as in the paper setting.

:func:`profile` reports what limits the speed: XLA's cost analysis per step,
whether the loop was compiled into one kernel (:mod:`psta._jax`), and the
time of the plant, the controller and the reference + disturbance each run
alone on the inputs recorded from a real run.

``python -m psta.experiments.speed [--smoke] [--profile] [--threads N]`` prints the results.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numpy as np

from psta._jax import jax, jnp, xla_configured
from psta.experiments.assembly import build_run
from psta.experiments.batches import prepare_batch
from psta.scenarios import disturbances
from psta.scenarios.loader import load_scenario
from psta.sim import batch
from psta.vehicles.quadrotor import quad_step

SCENARIO = "paper-circle"
BASE = ["control_rate_hz=1000", "plant_substeps=1"]
BATCH_SIZES = (1, 64, 1024, 4096)
BATCH_VEHICLE_STEPS = 4_000_000  #: vehicle-steps per batch measurement (sets its duration)
MIN_BATCH_STEPS = 200


def _scenario(n_steps: int | None = None):
    """The benchmark scenario, shortened to ``n_steps`` 1 ms steps when given."""
    extra = []
    if n_steps is not None:
        T = n_steps / 1000.0
        extra = [f"duration_s={T!r}", f"metrics_window_s=[{T / 2!r}, {T!r}]" if n_steps > 3
                 else f"metrics_window_s=[0, {T!r}]"]
    sc = load_scenario(SCENARIO, BASE + extra)
    return sc, build_run(sc, "psta").controller


def _best(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def batch_inputs(scenario, B: int, seed: int = 0) -> dict:
    """Vehicles (mass, inertia x 0.8-1.2) and initial offsets (+-0.5 m) for a batch of ``B``."""
    rng = np.random.default_rng(seed)
    scale = np.linspace(0.8, 1.2, B)
    vehicle = batch.vehicle_variants(scenario.vehicle, mass_scale=rng.permutation(scale),
                                     inertia_scale=rng.permutation(scale))
    x0 = batch.broadcast(scenario.initial, B)
    x0 = x0._replace(p=x0.p + jnp.asarray(rng.uniform(-0.5, 0.5, (B, 3))))
    return {"vehicle": vehicle, "initial": x0}


def measure_speed(smoke: bool = False, repeats: int = 3, threads: int = 1,
                  progress=None, backend: str = "xla") -> dict:
    """The benchmark of the module docstring.

    Parameters
    ----------
    smoke : bool
        Tiny sizes for CI (50 steps single, 20 steps per batch, one run
        each); same keys, meaningless numbers.
    repeats : int
        Timed runs per measurement after compilation (the best is kept).
    threads : int
        Shards of each batch run concurrently (:func:`psta.sim.batch.run_sharded`).
    progress : callable, optional
        Called with one line of text as each measurement starts and ends.
    backend : {"xla", "native"}
        Compiled XLA programs, or the same loop as native code
        (:func:`psta.sim.batch.run_native`; "compile" is then tracing,
        translation and the C++ build, or the cache lookup).

    Returns
    -------
    dict
        ``{"compile_s", "single_steps_per_s", "batch_vehicle_steps_per_s":
        {"1", "64", "1024", "4096"}, "peak_rss_mb"}`` as floats.
    """
    say = progress or (lambda text: None)
    if smoke:
        repeats = 1
    sc, ctrl = _scenario(50 if smoke else None)
    prog = prepare_batch(sc, ctrl)
    say(f"compiling the {sc.n_steps}-step rollout ({backend})")
    t0 = time.perf_counter()
    if backend == "native":
        batch.run_native(prog)
        compile_s = time.perf_counter() - t0
        single = sc.n_steps / _best(lambda: batch.run_native(prog), repeats)
    else:
        compiled = prog.lower().compile()
        compile_s = time.perf_counter() - t0
        single = sc.n_steps / _best(lambda: prog.run(compiled), repeats)
    say(f"compiled in {compile_s:.2f} s; single rollout {single:,.0f} steps/s")

    per_size = {}
    for B in BATCH_SIZES:
        n = 20 if smoke else max(MIN_BATCH_STEPS, min(20_000, BATCH_VEHICLE_STEPS // B))
        say(f"batch of {B} vehicles, {n} steps each ...")
        sc_b, ctrl_b = _scenario(n)
        prog_b = prepare_batch(sc_b, ctrl_b, **batch_inputs(sc_b, B))
        if backend == "native":
            run = lambda p=prog_b: batch.run_native(p, threads)  # noqa: E731
        elif threads > 1 and 2 * threads <= B:
            run = lambda p=prog_b: batch.run_sharded(p, threads)  # noqa: E731
        else:
            compiled_b = prog_b.lower().compile()
            run = lambda p=prog_b, c=compiled_b: p.run(c)  # noqa: E731
        run()  # compile (sharded) / warm up
        per_size[str(B)] = float(B * n / _best(run, repeats))
        say(f"batch of {B}: {per_size[str(B)]:,.0f} vehicle-steps/s")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    return {"compile_s": float(compile_s), "single_steps_per_s": float(single),
            "batch_vehicle_steps_per_s": per_size, "peak_rss_mb": float(peak)}


def speed_table(result: dict) -> str:
    """The result of :func:`measure_speed` as a markdown table."""
    rows = [("compilation of the rollout", f"{result['compile_s']:.2f} s"),
            ("single rollout, steps/s", f"{result['single_steps_per_s']:,.0f}")]
    rows += [(f"batch of {b}, vehicle-steps/s", f"{v:,.0f}")
             for b, v in result["batch_vehicle_steps_per_s"].items()]
    rows.append(("peak resident memory", f"{result['peak_rss_mb']:.0f} MB"))
    return "\n".join(["| measurement | value |", "|---|---:|",
                      *(f"| {a} | {b} |" for a, b in rows)])


def profile(repeats: int = 3, batch_size: int = 1024, n_batch: int = 1000) -> dict:
    """What limits the speed (module docstring); times in microseconds per (vehicle-)step."""
    sc, ctrl = _scenario()
    n = sc.n_steps
    out = {"xla_flags_in_time": xla_configured()}
    prog = prepare_batch(sc, ctrl)
    compiled = prog.lower().compile()
    out["single_one_kernel"] = "xla_cpu_small_call" in compiled.as_text()
    # the fused kernel hides its body from XLA's cost analysis: count one step instead
    sc1, ctrl1 = _scenario(1)
    cost = prepare_batch(sc1, ctrl1, metrics=False).lower().compile().cost_analysis() or {}
    out["cost_per_step"] = {k: float(cost.get(k, 0.0))
                            for k in ("flops", "transcendentals", "bytes accessed")}
    out["single_us_per_step"] = 1e6 * _best(lambda: prog.run(compiled), repeats) / n
    full = prepare_batch(sc, ctrl, log_every=1)
    fc = full.lower().compile()
    out["single_full_log_us_per_step"] = 1e6 * _best(lambda: full.run(fc), repeats) / n
    log = full.result(full.run(fc)).log

    # the parts alone, on the inputs of the recorded run
    def timed(fn, *xs):
        f = jax.jit(fn).lower(*xs).compile()
        jax.block_until_ready(f(*xs))
        return 1e6 * _best(lambda: jax.block_until_ready(f(*xs)), repeats) / n

    d, veh = sc.disturbance, sc.vehicle
    from psta.core.types import Measurement, Wrench

    meas = Measurement(p=jnp.asarray(log.p), v=jnp.asarray(log.v), R=jnp.asarray(log.R),
                       w=jnp.asarray(log.w))
    refs = jax.vmap(sc.trajectory)(jnp.asarray(log.t))
    cmds = Wrench(thrust=jnp.asarray(log.cmd_thrust), moment=jnp.asarray(log.cmd_moment))

    def ctrl_alone(ms, rs):
        return jax.lax.scan(lambda c, x: (ctrl.step(ctrl.params, c, *x)[0], None), ctrl.state,
                            (ms, rs))[0]

    def plant_alone(cs):
        def body(x, kc):
            k, c = kc
            return quad_step(veh, x, c, k * sc.dt, sc.dt, sc.substeps,
                             lambda t: disturbances.evaluate(d, t))[0], None
        return jax.lax.scan(body, sc.initial, (jnp.arange(n), cs))[0]

    def ref_dist_alone(ks):
        def body(acc, k):
            t = k * sc.dt
            r = sc.trajectory(t)
            f, m = disturbances.evaluate(d, t)
            return acc + r.p + f + m, None
        return jax.lax.scan(body, jnp.zeros(3), ks)[0]

    out["controller_alone_us_per_step"] = timed(ctrl_alone, meas, refs)
    out["plant_alone_us_per_step"] = timed(plant_alone, cmds)
    out["reference_disturbance_alone_us_per_step"] = timed(ref_dist_alone, jnp.arange(n))

    sc_b, ctrl_b = _scenario(n_batch)
    prog_b = prepare_batch(sc_b, ctrl_b, **batch_inputs(sc_b, batch_size))
    cb = prog_b.lower().compile()
    out[f"batch_{batch_size}_one_kernel"] = "xla_cpu_small_call" in cb.as_text()
    out[f"batch_{batch_size}_us_per_vehicle_step"] = (
        1e6 * _best(lambda: prog_b.run(cb), repeats) / (n_batch * batch_size))
    out["threads_2_batch_us_per_vehicle_step"] = (
        1e6 * _best(lambda: batch.run_sharded(prog_b, 2), repeats) / (n_batch * batch_size))
    return out


def main(argv=None) -> int:
    """``python -m psta.experiments.speed``: print :func:`measure_speed` (and :func:`profile`)."""
    from psta._jax import configure_process

    configure_process()
    ap = argparse.ArgumentParser(prog="python -m psta.experiments.speed", description=__doc__.split(
        "\n")[0])
    ap.add_argument("--smoke", action="store_true", help="tiny sizes (CI)")
    ap.add_argument("--profile", action="store_true", help="also print the profile")
    ap.add_argument("--threads", type=int, default=1, help="shards per batch run")
    args = ap.parse_args(argv)
    print(json.dumps(measure_speed(smoke=args.smoke, threads=args.threads), indent=2))
    if args.profile:
        print(json.dumps(profile(), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
