"""What a Dask worker runs: one chunk of a sweep, or one tuning trial.

A sample is a dict ``{parameter path: value}`` (:mod:`psta.sweep.spec`).
:func:`run_samples` runs a list of samples for each controller and returns
one row per rollout:

* samples the compiled batch can express (jittable controller, rigid-body
  plant, no rotor loss or payload step in ``[faults]`` after the sample's values)
  run together as one :func:`psta.experiments.batches.fly_batch` per controller
  (and per sensor delay: the samples with sensor faults on their
  :class:`~psta.sim.faults.FaultyPlant`, XLA's batch), with the sample's
  vehicle (mass and inertia scaled), disturbance (rebuilt from the modified
  terms; gust arrays zero-padded to a common length), initial state (with its
  noise levels, bias and seed) and controller params batched.  The batch is
  padded to ``pad_to`` elements by repeating its last one, so every chunk of a
  sweep runs the same compiled program (one compilation per worker process and
  controller);
* the others (a rotor loss or payload step, the non-jittable
  ``mpc``, the MuJoCo plant) run one by one through
  :func:`psta.experiments.assembly.fly` on the same variant of the scenario, and
  their metrics come from :func:`psta.analysis.metrics.tracking_metrics`
  (the MuJoCo plant's samples and tuning trials of one controller differ
  only in data -- the disturbance's arrays, the start, the gains -- and share
  one compiled :class:`psta.sim.runner.NativeLoop`, kept per worker process)
  (plus ``window_samples``, ``finite`` and ``orthonormality_error_max`` as
  the batch defines them).  Every controller is built by
:func:`psta.experiments.assembly.scenario_controller` (the scenario's gains,
then the run-wide ones, then the sample's).  With a
:class:`~psta.sim.faults.FaultyPlant` the
  controller sees the noisy, delayed measurement and the metrics the true
  state (the runner logs ``plant.truth``).

A row: ``sample`` (index), ``chunk``, ``controller``, ``path`` (``native``: the
batch on the native loop, ``xla``: on XLA's program -- ``backend`` chooses,
``auto`` the native loop where it builds, :func:`psta.sim.batch.batch_rollout`
--, ``rollout``, or ``none`` when the run could not be built), ``status``,
``error``, ``param.PATH`` (the sample's values), the metrics of
:data:`METRICS` (as :mod:`psta.sim.batch` defines them, over the scenario's
metrics window: m, rad, N/s, N m/s, deg, fractions) and ``wall_s`` (s, a
batch's wall time shared by its elements).  ``status``: the flight status of
:func:`psta.sim.health.classify` (``ok``, ``lost-track`` beyond the
scenario's ``tracking_bound_m``, ``tilt-exceeded``, ``flipped``,
``diverged``: a non-finite signal, or the window maximum of ``|p - p_d|``
above ``diverged_error_m``), or ``failed`` (an exception while building or
running it: metrics NaN, ``error`` says why).

Compiled programs are cached per worker process (scenario and base
controller objects are kept, so the batch's compile cache hits), and JAX's
persistent compilation cache (``jax_cache`` directory, ``~`` expanded on the
worker) lets a new worker process load them instead of compiling again.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import socket
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from psta._jax import configure_process, jax
from psta.analysis.metrics import tracking_metrics
from psta.controllers.base import ControllerContext, ControllerFns
from psta.experiments.assembly import (
    controller_context,
    flight_spec,
    fly,
    program_key,
    scenario_controller,
)
from psta.experiments.batches import fly_batch
from psta.experiments.plants import NO_FAULTS, make_plant, with_faults
from psta.experiments.variants import Variant, make_variant
from psta.scenarios.disturbances import DisturbanceParams
from psta.scenarios.loader import Scenario, build_scenario
from psta.sim import batch
from psta.sim.faults import FaultyPlant, sensor_faults_only
from psta.sim.health import classify, tilt_deg
from psta.sim.runner import NativeLoop
from psta.sweep.samples import chunk_bounds, draw_sample

#: metric columns of a row, in order (``pos_rmse_xyz_m`` is split per axis)
METRICS = ("pos_rmse_m", "pos_max_m", "pos_rmse_x_m", "pos_rmse_y_m", "pos_rmse_z_m",
           "yaw_rmse_rad", "tv_thrust_N_per_s", "tv_moment_Nm_per_s",
           "thrust_saturated_fraction", "moment_saturated_fraction", "tilt_max_deg",
           "tilt_max_run_deg", "window_samples", "finite", "orthonormality_error_max")
GUST_PAD = 8  #: gust arrays are padded to a multiple of this (fewer distinct shapes)
#: values of a row's ``path``: the native batch loop, XLA's batch program, one rollout, none
PATHS = ("native", "xla", "rollout", "none")


def counted_path(path: str, status: str) -> str:
    """What a row counts under in a run's ``paths``: its loop ``path``, or ``failed`` when it
    did not fly (its error says why)."""
    return "failed" if status == "failed" else path


_SCENARIOS: OrderedDict = OrderedDict()
_BASES: dict = {}
_CONTROLLERS: OrderedDict = OrderedDict()  #: (scenario, name, gains digest) -> ControllerFns
_VARIANTS: OrderedDict = OrderedDict()  #: (scenario, sample digest) -> Variant
_LOOPS: OrderedDict = OrderedDict()  #: (scenario, static_key) -> (plant, NativeLoop) or None


# --- worker set-up and caches --------------------------------------------------------------

def setup(jax_cache: str | None) -> None:
    """psta's process configuration (:func:`psta._jax.configure_process`) with JAX's
    persistent compilation cache in ``jax_cache`` (``""``: none; None: ``$PSTA_JAX_CACHE`` or
    its default), set once per process."""
    if jax_cache is not None:
        os.environ["PSTA_JAX_CACHE"] = jax_cache  # a worker process: psta's own
    configure_process()


def _digest(obj) -> str:
    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()




def scenario_of(raw: dict) -> tuple[str, Scenario, ControllerContext]:
    """``(key, Scenario, context)`` of a raw scenario dict, kept per process (8 at most)."""
    key = _digest(raw)
    if key in _SCENARIOS:
        _SCENARIOS.move_to_end(key)
        return (key, *_SCENARIOS[key])
    sc = build_scenario(copy.deepcopy(raw), f"scenario {raw.get('name', '?')}")
    _SCENARIOS[key] = (sc, controller_context(sc))
    while len(_SCENARIOS) > 8:
        old, _ = _SCENARIOS.popitem(last=False)
        for cache in (_BASES, _CONTROLLERS, _VARIANTS):
            for k in [k for k in cache if k[0] == old]:
                del cache[k]
    return (key, *_SCENARIOS[key])


def _numbers_blanked(x):
    if isinstance(x, dict):
        return {k: _numbers_blanked(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_numbers_blanked(v) for v in x]
    if isinstance(x, int | float) and not isinstance(x, bool):
        return "#"
    return x


def static_key(ctrl: ControllerFns) -> str:
    """What must agree for two controllers to share one compiled batch program.

    The non-numeric gains (options such as ``scheme``), the structure and
    leaf shapes of ``params`` and the initial ``state`` (which the batch
    does not vary).
    """
    leaves, tree = jax.tree_util.tree_flatten(ctrl.params)
    state = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(ctrl.state):
        a = np.asarray(leaf)
        state.update(str((a.shape, a.dtype)).encode() + a.tobytes())
    return json.dumps([ctrl.name, _numbers_blanked(ctrl.gains), str(tree),
                       [list(np.shape(x)) for x in leaves], state.hexdigest()],
                      sort_keys=True, default=str)


def controller_of(scenario_key: str, sc: Scenario, ctx: ControllerContext, name: str,
                  *layers: dict) -> ControllerFns:
    """:func:`~psta.experiments.assembly.scenario_controller` of ``sc`` with the gain
    ``layers``, kept per process (64 at most): the samples of a sweep, or of a tuning
    trial, that set the same gains share one build."""
    return _kept(_CONTROLLERS, (scenario_key, name, _digest(layers)),
                 lambda: scenario_controller(sc, ctx, name, *layers))


def variant_of(scenario_key: str, sc: Scenario, values: dict) -> Variant:
    """:func:`~psta.experiments.variants.make_variant` of a sample's ``values`` (its
    ``controllers.*`` gains play no part), kept per process (64 at most): the samples that
    every trial of a tuning flies are built once."""
    values = {k: v for k, v in values.items() if not k.startswith("controllers.")}
    return _kept(_VARIANTS, (scenario_key, _digest(values)), lambda: make_variant(sc, values))


def _kept(cache: OrderedDict, key, build, size: int = 64):
    """``cache[key]``, built by ``build()`` when missing; the least recently used entries
    beyond ``size`` are dropped."""
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = cache[key] = build()
    while len(cache) > size:
        cache.popitem(last=False)
    return value


def batch_key(sc: Scenario, ctrl: ControllerFns) -> str | None:
    """What the batch program of ``ctrl`` on ``sc`` is made of, known before tracing
    (:func:`psta.sim.batch.batch_rollout`'s ``native_key``): the rollout's
    :func:`~psta.experiments.assembly.program_key` (the scenario, the controller and its
    gains, psta's source and versions) and :func:`static_key`; None where
    ``program_key`` has none."""
    key = program_key(sc, ctrl.name, ctrl)
    return None if key is None else _digest([key, static_key(ctrl)])


def _base(scenario_key: str, ctrl: ControllerFns) -> ControllerFns:
    key = (scenario_key, ctrl.name, static_key(ctrl))
    return _BASES.setdefault(key, ctrl)


# --- a batch's variants (built by psta.experiments.variants): gust padding ---------------

def gust_capacity(sc: Scenario) -> int:
    """Gust slots every batch of ``sc`` is padded to (unless a sample draws more).

    Per ``gusts`` term the mean count ``lambda = duration / mean_interval``
    plus ``6 sqrt(lambda) + 4`` (a Poisson count exceeds it with
    probability below 1e-9), rounded up to a multiple of :data:`GUST_PAD`;
    a fixed size keeps every chunk on one compiled program.
    """
    T = float(sc.config["duration_s"])
    n = 0.0
    for term in sc.config["disturbance"]:
        if term["kind"] == "gusts":
            lam = T / term["mean_interval_s"]
            n += lam + 6.0 * math.sqrt(lam) + 4.0
    return int(-(-math.ceil(n) // GUST_PAD) * GUST_PAD)


def _pad_gusts(dists: list[DisturbanceParams], capacity: int = 0) -> list[DisturbanceParams]:
    n = max(capacity, *(d.gust_t0.shape[0] for d in dists))
    n = -(-n // GUST_PAD) * GUST_PAD

    def pad(d: DisturbanceParams) -> DisturbanceParams:
        extra = n - d.gust_t0.shape[0]
        if not extra:
            return d
        return d._replace(gust_t0=np.concatenate([d.gust_t0, np.zeros(extra)]),
                          gust_len=np.concatenate([d.gust_len, np.ones(extra)]),
                          gust_amp=np.concatenate([d.gust_amp, np.zeros((extra, 6))]))

    return [pad(d) for d in dists]  # NumPy: no JAX operation to compile per gust count


# --- the fallback: one rollout ------------------------------------------------------------

def _orthonormality(R) -> float:
    R = np.asarray(R)
    RtR = np.einsum("kji,kjl->kil", R, R)
    return float(np.max(np.abs(RtR - np.eye(3)))) if len(R) else math.nan


def rollout_metrics(sc: Scenario, ctrl: ControllerFns, var: Variant) -> dict:
    """Metrics of one sample through :func:`~psta.experiments.assembly.fly` (module docstring).

    The runner logs the true state (``plant.truth`` of a
    :class:`~psta.sim.faults.FaultyPlant`) and stops a run early beyond the
    scenario's ``abort_position_error_m``: a stopped or non-finite run has
    ``finite = 0`` (status ``diverged``), and metrics only when its window
    still holds two samples.
    """
    return log_metrics(sc, var, fly(var.scenario, ctrl))


def native_metrics(scenario_key: str, sc: Scenario, ctrl: ControllerFns,
                   var: Variant) -> dict | None:
    """:func:`rollout_metrics` of a MuJoCo sample through a shared :class:`NativeLoop`.

    One loop (plant and compiled program, the controller's params an input)
    per scenario, controller structure (:func:`static_key`) and sensor delay in this
    process (8 at most): a sample or a tuning trial changes only its inputs -- the
    disturbance's arrays, the initial state (with sensor faults its
    :class:`~psta.sim.faults.FaultyState`: noise levels, bias, seed) and the gains.  None
    when the native loop does not apply (a host-only controller or plant option).
    """
    if sc.config["plant"] != "manipulator" or not ctrl.jittable:
        return None
    key = (scenario_key, *_group(ctrl, var))  # (the MuJoCo plant has sensor faults only)
    if key not in _LOOPS:
        plant, _ = make_plant(var.scenario)
        # no native loop (no compiler, rotor drag): remembered, so that the fallback does not
        # build a second plant for every sample
        _LOOPS[key] = None if plant.compiled_handle()[0] is None else (plant, NativeLoop(
            flight_spec(sc), ctrl, plant, params_input=True))
        while len(_LOOPS) > 8:
            _LOOPS.popitem(last=False)
    if _LOOPS[key] is None:
        return None
    plant, loop = _LOOPS[key]
    data = None if plant.forcing_data is None else var.disturbance
    # the sample's own start (with sensor faults its noise levels, bias and seed in the state)
    bare = plant.inner if isinstance(plant, FaultyPlant) else plant
    _, start = with_faults(bare, bare.initial_state(var.initial), var.scenario)
    return log_metrics(sc, var, loop(start, data, ctrl.params))


def log_metrics(sc: Scenario, var: Variant, log) -> dict:
    """The row metrics of one sample's log (:func:`rollout_metrics`)."""
    mask = (log.t >= sc.window_s[0] - 1e-9) & (log.t <= sc.window_s[1] + 1e-9)
    m = (tracking_metrics(log, var.vehicle, sc.window_s) if np.sum(mask) >= 2
         else {"pos_rmse_m": math.nan, "pos_max_m": math.nan})
    finite = all(np.all(np.isfinite(np.asarray(x))) for x in log)
    m["window_samples"] = float(np.sum(mask))
    m["tilt_max_run_deg"] = float(np.max(tilt_deg(log.R)))
    m["finite"] = float(finite and len(log.t) == sc.n_steps)
    m["orthonormality_error_max"] = _orthonormality(log.R)
    return m


# --- rows ----------------------------------------------------------------------------------

def _metric_columns(m: dict) -> dict:
    out = dict.fromkeys(METRICS, math.nan)
    for k in METRICS:
        if k in m:
            out[k] = float(m[k])
    xyz = m.get("pos_rmse_xyz_m")
    if xyz is not None:
        for axis, val in zip("xyz", xyz, strict=True):
            out[f"pos_rmse_{axis}_m"] = float(val)
    return out


def status_of(m: dict, limit: float, tracking_bound_m: float = math.inf,
              tilt_bound_deg: float = 90.0) -> str:
    """The flight status of a finished run's metric columns (:func:`psta.sim.health.classify`).

    ``limit`` is the sweep's ``diverged_error_m``; the bounds are the scenario's.
    """
    return classify(m["finite"] >= 0.5, m["pos_max_m"], m["tilt_max_run_deg"],
                    tracking_bound_m, tilt_bound_deg, limit)


def _row(sample: int, name: str, path: str, values: dict, metrics: dict | None,
         bounds: tuple, error: str = "", wall: float = math.nan) -> dict:
    """One row; ``bounds`` = ``(diverged_error_m, tracking_bound_m, tilt_bound_deg)``."""
    cols = _metric_columns(metrics) if metrics is not None else dict.fromkeys(METRICS, math.nan)
    status = "failed" if metrics is None else status_of(cols, *bounds)
    row = {"sample": int(sample), "controller": name, "path": path, "status": status,
           "error": error[:500]}
    row.update({f"param.{k}": v for k, v in values.items()})
    row.update(cols)
    row["wall_s"] = float(wall)
    return row


def _error(exc: BaseException) -> str:
    return f"{exc.__class__.__name__}: {exc}"


def compiled_per_sample(raw: dict, controllers: list[str], parameters: dict,
                        gains: dict | None = None) -> bool:
    """Whether samples of the raw scenario ``raw`` may run :func:`rollout_metrics`, its
    program compiled for each sample: a rotor loss or payload step in its ``[faults]``
    (which change the plant; the sensors' faults are batched), or a controller that is not
    jittable (``gains``: its run-wide layer)."""
    key, sc, ctx = scenario_of(raw)
    if not sensor_faults_only(sc.config["faults"]):
        return True
    return any(not controller_of(key, sc, ctx, name, gains).jittable for name in controllers)


def _batchable(sc: Scenario, ctrl: ControllerFns, var: Variant) -> bool:
    return ctrl.jittable and sc.config["plant"] == "rigid" and sensor_faults_only(var.faults)


def _group(ctrl: ControllerFns, var: Variant) -> tuple:
    """Samples that share one batch program: the controller's structure (:func:`static_key`)
    and the sensors' delay (the delay line's length; None: no faults, the bare plant)."""
    return static_key(ctrl), None if var.faults == NO_FAULTS else var.faults["latency_steps"]


def run_samples(raw: dict, controllers: list[str], ids: list[int], values: list[dict],
                pad_to: int, diverged_error_m: float, gains: dict | None = None,
                backend: str = "auto", notes: set | None = None,
                threads: int = 1) -> list[dict]:
    """Rows of every (sample, controller) rollout (module docstring).

    Parameters
    ----------
    raw : dict
        The raw scenario (as :func:`psta.scenarios.loader.build_scenario` takes it).
    controllers : list of str
        Registered controller names.
    ids, values : list
        Sample indices and their values (``{path: value}``).
    pad_to : int
        Batch size the compiled programs are padded to.
    diverged_error_m : float
        Window max of ``|p - p_d|`` beyond which a run is ``diverged``, m.
    gains : dict, optional
        ``{controller: [gain overrides, ...]}`` applied to every sample, in
        order (after the scenario's own ``[controllers.NAME]`` and before the
        sample's).
    backend : {"auto", "native", "xla"}
        The loop of the batched samples (:func:`psta.sim.batch.batch_rollout`).
    notes : set, optional
        Receives why a batch ran XLA's program instead of the native loop.
    threads : int
        Threads of the batches (:func:`psta.sim.batch.batch_rollout`; the same rows); with
        more than one and the native loop, shared among the controllers, each controller's
        batches in a thread of its own (:func:`_per_controller`).
    """
    key, sc, ctx = scenario_of(raw)
    diverged_error_m = (diverged_error_m, sc.config["tracking_bound_m"],
                        sc.config["tilt_bound_deg"])  # the row's status bounds
    variants: list = []
    for vals in values:
        try:
            variants.append(variant_of(key, sc, vals))
        except (ValueError, TypeError, KeyError, IndexError, ArithmeticError) as exc:
            variants.append(exc)
    rows: dict = {}
    groups: dict = {name: {} for name in controllers}  # per controller, its batches
    for name in controllers:
        for k, (i, vals, var) in enumerate(zip(ids, values, variants, strict=True)):
            if isinstance(var, BaseException):
                rows[(k, name)] = _row(i, name, "none", vals, None, diverged_error_m,
                                       _error(var))
                continue
            prefix = f"controllers.{name}."
            sample_gains = [_nested(path[len(prefix):], val) for path, val in vals.items()
                            if path.startswith(prefix)]
            try:
                ctrl = controller_of(key, sc, ctx, name, *(gains or {}).get(name, ()),
                                     *sample_gains)
            except (ValueError, TypeError, ArithmeticError) as exc:
                rows[(k, name)] = _row(i, name, "none", vals, None, diverged_error_m,
                                       _error(exc))
                continue
            if _batchable(sc, ctrl, var):
                groups[name].setdefault(_group(ctrl, var), []).append((k, ctrl, var))
                continue
            t0 = time.perf_counter()
            try:
                m = native_metrics(key, sc, ctrl, var)
                m = rollout_metrics(sc, ctrl, var) if m is None else m
                rows[(k, name)] = _row(i, name, "rollout", vals, m, diverged_error_m,
                                       wall=time.perf_counter() - t0)
            except Exception as exc:
                rows[(k, name)] = _row(i, name, "rollout", vals, None, diverged_error_m,
                                       _error(exc), wall=time.perf_counter() - t0)

    def run(name: str, threads: int) -> None:
        for members in groups[name].values():
            _run_group(key, sc, members, pad_to, ids, values, name, diverged_error_m, rows,
                       backend, notes, threads)

    _per_controller(run, [name for name in controllers if groups[name]], threads, backend)
    return [rows[(k, name)] for k in range(len(ids)) for name in controllers]


def _per_controller(run, names: list[str], threads: int, backend: str) -> None:
    """``run(name, threads)`` for each controller: one after the other, or -- the native loop
    on more than one thread -- each controller in a thread of its own with its share of the
    threads, so that one controller's library builds (the compiler's own process) while the
    next one is traced and translated; the rows are the same either way."""
    if backend == "xla" or threads < 2 or len(names) < 2:
        for name in names:
            run(name, threads)
        return
    with ThreadPoolExecutor(min(len(names), threads)) as pool:
        list(pool.map(lambda name: run(name, max(1, threads // len(names))), names))


def _nested(path: str, value) -> dict:
    out = value
    for part in reversed(path.split(".")):
        out = {part: out}
    return out


def _run_group(key, sc, members, pad_to, ids, values, name, limit, rows, backend,
               notes, threads) -> None:
    base = _base(key, members[0][1])
    B = len(members)
    idx = list(range(B)) + [B - 1] * max(pad_to - B, 0)
    t0 = time.perf_counter()
    try:
        ctrls = [members[j][1] for j in idx]
        vars_ = [members[j][2] for j in idx]
        # with sensor faults: the sweep's scenario (its trajectory, the same program for every
        # chunk) with the first sample's [faults] (their shared delay), and each sample's
        # FaultyPlant start (its noise levels, bias and seed in the state) batched
        faulty = vars_[0].faults != NO_FAULTS
        res = fly_batch(
            dataclasses.replace(sc, config={**sc.config, "faults": vars_[0].faults})
            if faulty else sc, base,
            controller_params=batch.stack(c.params for c in ctrls),
            vehicle=batch.stack(v.vehicle for v in vars_),
            disturbance=batch.stack(_pad_gusts([v.disturbance for v in vars_], gust_capacity(sc))),
            initial=batch.stack(make_plant(v.scenario)[1] if faulty else v.initial
                                for v in vars_),
            # "native" asks for the native loop where it runs: sensor faults run XLA's batch
            # (the fallback noted), as they ran rollout before they were batched
            backend="auto" if faulty and backend == "native" else backend, threads=threads,
            native_key=None if backend == "xla" else batch_key(sc, base))
        wall = (time.perf_counter() - t0) / B
        if res.fallback and notes is not None:
            notes.add(res.fallback)
        for j, (k, _, _) in enumerate(members):
            rows[(k, name)] = _row(ids[k], name, res.backend, values[k],
                                   batch.metrics_row(res, j), limit, wall=wall)
    except Exception as exc:
        wall = (time.perf_counter() - t0) / B
        for k, _, _ in members:
            rows[(k, name)] = _row(ids[k], name, "xla" if backend == "xla" else "native",
                                   values[k], None, limit, _error(exc), wall=wall)


def worker_id() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def run_chunk(plan: dict, chunk: int, jax_cache: str | None = None,
              backend: str = "auto", threads: int = 1) -> dict:
    """The Dask task of one sweep chunk.

    Parameters
    ----------
    plan : dict
        :attr:`psta.sweep.spec.SweepSpec.plan`.
    chunk : int
        Chunk id: samples ``[chunk * chunk_size, (chunk + 1) * chunk_size)``.
    jax_cache : str, optional
        Persistent compilation cache directory of this worker.
    backend : {"auto", "native", "xla"}
        Loop of the batched samples (:func:`run_samples`).
    threads : int
        Threads of the batches (:func:`run_samples`).

    Returns
    -------
    dict
        ``chunk``, ``rows`` (:func:`run_samples`, with ``chunk``), ``worker``
        (host:pid), ``wall_s`` (s) and ``fallbacks`` (why a batch ran XLA's
        program instead of the native loop).  The samples are drawn here from
        ``(seed, i)`` (:func:`psta.sweep.samples.draw_sample`), so the task
        is a pure function of ``(plan, chunk)``: a retried task recomputes
        exactly the same rows.
    """
    setup(jax_cache)
    t0 = time.perf_counter()
    lo, hi = chunk_bounds(plan["samples"], plan["chunk_size"], chunk)
    ids = list(range(lo, hi))
    values = [draw_sample(plan["parameters"], plan["seed"], i) for i in ids]
    notes: set = set()
    rows = run_samples(plan["scenario"], plan["controllers"], ids, values, plan["chunk_size"],
                       plan["diverged_error_m"], backend=backend, notes=notes,
                       threads=threads)
    for r in rows:
        r["chunk"] = int(chunk)
    return {"chunk": int(chunk), "rows": rows, "worker": worker_id(),
            "wall_s": time.perf_counter() - t0, "fallbacks": sorted(notes)}


# --- tuning --------------------------------------------------------------------------------

def rollout_cost(row: dict, objective: dict) -> float:
    """Cost of one rollout (:mod:`psta.sweep.tune`).

    Parameters
    ----------
    row : dict
        A row of :func:`run_samples` (``status``, ``pos_rmse_m`` in m,
        ``tv_moment_Nm_per_s`` in N m/s).
    objective : dict
        ``position_rmse_weight`` (1/m), ``moment_tv_weight`` (s/(N m)),
        ``penalty`` (dimensionless).

    Returns
    -------
    float
        ``w_p RMSE + w_tv TV_M`` for an ``ok`` run; ``penalty`` for a
        ``diverged`` or ``failed`` one (or a non-finite cost).
    """
    if row["status"] != "ok":
        return float(objective["penalty"])
    cost = (objective["position_rmse_weight"] * row["pos_rmse_m"]
            + objective["moment_tv_weight"] * row["tv_moment_Nm_per_s"])
    return float(cost) if math.isfinite(cost) else float(objective["penalty"])


def evaluate_trial(plan: dict, params: dict, jax_cache: str | None = None,
                   backend: str = "auto") -> dict:
    """The Dask task of one tuning trial: :func:`evaluate_trials` of ``[params]``."""
    return evaluate_trials(plan, [params], jax_cache, backend)[0]


def evaluate_trials(plan: dict, trials: list[dict], jax_cache: str | None = None,
                    backend: str = "auto", threads: int = 1,
                    pad_to: int | None = None) -> list[dict]:
    """Tuning trials (objective: :mod:`psta.sweep.tune`), evaluated together.

    Parameters
    ----------
    plan : dict
        :attr:`psta.sweep.spec.TuneSpec.plan`.
    trials : list of dict
        Per trial: gain path -> the trial's value (the spec's ``[search]`` space).
    jax_cache : str, optional
        Persistent compilation cache directory of this process.
    backend : {"auto", "native", "xla"}
        Loop of the batches (:func:`run_samples`).
    threads : int
        Threads of a batch (:func:`run_samples`).
    pad_to : int, optional
        Trials each scenario's batch is padded to (default: ``len(trials)``), so that
        a smaller last generation runs the same compiled program.

    Returns
    -------
    list of dict
        Per trial: ``value`` (the objective), ``scenarios`` (per scenario: cost,
        mean RMSE in m and moment TV in N m/s of the ok runs, failed and diverged
        counts), ``worker``, ``wall_s`` (s, the evaluation's wall time shared by
        its trials), ``paths`` (rollouts per loop path) and ``fallbacks`` (why a
        batch ran XLA's program instead of the native loop).  Per scenario, the
        ``samples`` sampled disturbances (drawn from ``(seed, scenario, i)``, the
        same for every trial) of every trial run as one batch, each trial's gains
        a sample's own (``controllers.NAME.PATH`` values, :func:`run_samples`).
    """
    setup(jax_cache)
    t0 = time.perf_counter()
    name, obj = plan["controller"], plan["objective"]
    own = [{f"controllers.{name}.{path}": val for path, val in params.items()}
           for params in trials]
    n, T = plan["samples"], len(trials)
    totals, per = np.zeros(T), [[] for _ in trials]
    notes: set = set()
    paths: list[dict] = [{} for _ in trials]
    for j, entry in enumerate(plan["scenarios"]):
        drawn = [draw_sample(entry["parameters"], plan["seed"], i, stream=j + 1)
                 for i in range(n)]
        values = [{**v, **gains} for gains in own for v in drawn]  # trial-major
        rows = run_samples(entry["scenario"], [name], list(range(n)) * T, values,
                           n * max(T, pad_to or T), plan["diverged_error_m"],
                           gains={name: [plan["gains"]]}, backend=backend, notes=notes,
                           threads=threads)
        for t in range(T):
            mine = rows[t * n:(t + 1) * n]
            for r in mine:
                key = counted_path(r["path"], r["status"])
                paths[t][key] = paths[t].get(key, 0) + 1
            cost = float(np.mean([rollout_cost(r, obj) for r in mine]))
            ok = [r for r in mine if r["status"] == "ok"]
            per[t].append({
                "label": entry["label"], "weight": entry["weight"], "cost": cost,
                "failed": sum(r["status"] == "failed" for r in mine),
                "diverged": sum(r["status"] == "diverged" for r in mine),
                "pos_rmse_m": float(np.mean([r["pos_rmse_m"] for r in ok])) if ok else None,
                "tv_moment_Nm_per_s": (float(np.mean([r["tv_moment_Nm_per_s"] for r in ok]))
                                       if ok else None),
                "errors": sorted({r["error"] for r in mine if r["error"]})[:3],
            })
            totals[t] += entry["weight"] * cost
    weight = sum(entry["weight"] for entry in plan["scenarios"])
    wall = (time.perf_counter() - t0) / T
    return [{"value": float(totals[t] / weight), "scenarios": per[t], "worker": worker_id(),
             "wall_s": wall, "paths": paths[t], "fallbacks": sorted(notes)} for t in range(T)]
