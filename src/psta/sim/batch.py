"""Compiled, batched closed-loop rollouts with streaming metrics and decimated logs.

One control period is :func:`psta.sim.runner.loop_step` (the same function
:func:`~psta.sim.runner.rollout` runs), with a rigid-body plant of Eq. (1)
(:class:`~psta.vehicles.plant.RigidBodyPlant`) and its forcing.
:func:`batch_rollout` compiles the whole loop of a
:class:`~psta.sim.runner.Flight` (reference, forcing, controller, plant,
metrics) with ``jax.jit`` + ``lax.scan`` and maps it with ``jax.vmap`` over
any of

* ``controller_params``: the controller's ``params`` pytree (gains, nominal model);
* ``vehicle``: the true plant's :class:`~psta.vehicles.quadrotor.QuadParams`;
* ``disturbance``: the plant's ``forcing_data`` (a disturbance's parameters;
  :func:`psta.experiments.batches.seeded_disturbances` draws one per seed of a
  scenario's gusts and Dryden winds);
* ``initial``: the plant's :class:`~psta.vehicles.quadrotor.QuadState`;

each a pytree whose leaves all carry a leading batch axis (``None``: the
plant's and the flight's own, shared by every run).  The reference trajectory
is the flight's, shared.  The controller only ever sees its own nominal
model, so batching ``vehicle`` alone is a robustness study (true plant != model).

Memory does not grow with steps x batch: the metrics are running sums in the
scan carry, and the trajectory is stored every ``log_every``-th sample
(samples ``0, k, 2k, ...``, exactly those of the full log) or not at all.
Decimation is a nested scan: an outer scan over ``n // k`` blocks of ``k``
steps, each block keeping the sample of its first step, then a tail of
``n mod k`` steps that keeps its first one.

Streaming metrics (window ``[t0, t1]`` of the flight unless given; the
definitions of :func:`psta.analysis.metrics.tracking_metrics`, which the
tests check equal on the same run; ``T = t1 - t0``):

``pos_rmse_m``, ``pos_max_m``, ``pos_rmse_xyz_m``, ``yaw_rmse_rad``
    RMS and max of ``|p - p_d|`` (m), per-axis RMS (m), RMS wrapped yaw error (rad).
``tv_thrust_N_per_s``, ``tv_moment_Nm_per_s``
    total variation of the commanded thrust (N/s) and moment (1-norm, N m/s) over ``T``.
``thrust_saturated_fraction``, ``moment_saturated_fraction``, ``moment_saturated_fraction_xyz``
    share of window steps whose command is saturated on the *true* vehicle
    (:func:`psta.sim.health.saturation`: within 0.5 % of a limit, or not
    producible by the rotors), the moment on any axis and per axis.
``tilt_max_deg``, ``tilt_max_run_deg``
    largest tilt of body z from world z in the window and over the whole run, degrees.
``window_samples``
    number of samples in the window.
``finite``
    1.0 when every logged signal (state, commands, applied wrench) stayed
    finite over the *whole* run, else 0.0.
``orthonormality_error_max``
    ``max_k max |R_k^T R_k - I|`` over the whole run (SO(3) drift of the integrator).

Exactness: the arguments that are not batched are closed over as
compile-time constants, exactly as in ``rollout``, so an unbatched program
is bit-for-bit ``rollout``; metrics and ``threads`` never change a bit
(:mod:`psta._jax` turns FMA contraction off for that).  Decimation nests the
scan, and XLA may then fold a constant expression of the cascade (a gain
ratio) where the flat program computes it, one rounding apart: measured up
to 7e-16 m over 1 s with the derived gains (tests: <= 1e-12).  A batched
program has run-time parameters where ``rollout`` has constants (XLA
rewrites ``x / constant`` as ``x * (1 / constant)`` and folds differently),
so it is one rounding apart, amplified by the closed loop like any 1-ulp
perturbation (tests: <= 1e-12 over 0.5-1 s).

Only jittable controllers and the rigid-body plant run here, bare or with the sensors'
faults of a :class:`~psta.sim.faults.FaultyPlant` (noise, accelerometer bias, delay: its
:func:`~psta.sim.faults.observed` and :func:`~psta.sim.faults.delayed`, the noise levels
and the key in the batched :class:`~psta.sim.faults.FaultyState`, the delay one per
program; the same log as :func:`~psta.sim.runner.rollout` bit for bit unbatched); a rotor
loss or a payload step, which change the plant, and the other controllers and plants need
:func:`~psta.sim.runner.rollout`.  By default (``backend="auto"``) a batch
without a log runs as the native loop (:func:`run_native`: the same period
translated to C++, the same metrics to rounding), and as XLA's program where
that loop does not apply (:func:`native_unavailable`; one warning saying why).
XLA's batch runs as one XLA CPU kernel per call; ``threads > 1`` splits it into shards called
from that many Python threads (same results; on this shared 2-core machine
it measured no gain, the CPU client appearing to run them one at a time).
"""

from __future__ import annotations

import functools
import itertools
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
from jax.flatten_util import ravel_pytree

from psta._jax import in_x64, jax, jnp, x32, x64
from psta.controllers.base import ControllerFns
from psta.core.errors import ValidationError, closest
from psta.sim import faults
from psta.sim.faults import FaultyPlant
from psta.sim.health import saturation
from psta.sim.runner import Flight, RunLog, loop_step, unraveller
from psta.vehicles.plant import Plant, RigidBodyPlant
from psta.vehicles.quadrotor import QuadParams, QuadState, measure, quad_step

#: XLA CPU options of the batch programs: no YNNPACK library fusions for the
#: small batched 3x3 dots, so the whole scan stays one hoisted kernel
#: (see :mod:`psta._jax`).
COMPILER_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}

BATCHED = ("controller_params", "vehicle", "disturbance", "initial")
BACKENDS = ("auto", "native", "xla")  #: loops of :func:`batch_rollout`
PRECISIONS = ("float64", "float32")  #: of :func:`batch_rollout`'s native loop


class BatchResult(NamedTuple):
    """Output of :func:`batch_rollout` (leading axis: batch, absent when nothing is batched)."""

    metrics: dict | None  #: name -> np.ndarray (B,) ((B, 3) for ``pos_rmse_xyz_m``); see module
    log: RunLog | None  #: decimated log, arrays (B, ceil(n / log_every), ...)
    final: tuple  #: ``(QuadState, controller state)`` after the last step
    batch_size: int | None  #: B, or None for an unbatched run
    log_every: int | None  #: decimation factor of ``log``
    backend: str = "xla"  #: the loop that ran: ``native`` or ``xla``
    fallback: str = ""  #: why the native loop did not run when it was asked for (else "")


class _Acc(NamedTuple):
    """Running sums of the streaming metrics (one vehicle)."""

    count: jnp.ndarray  #: window samples
    e2: jnp.ndarray  #: sum |p - p_d|^2, m^2
    emax: jnp.ndarray  #: max |p - p_d|, m
    e2_xyz: jnp.ndarray  #: (3,) per-axis sum of squares, m^2
    yaw2: jnp.ndarray  #: sum of squared wrapped yaw errors, rad^2
    tv_thrust: jnp.ndarray  #: sum |f_k - f_{k-1}|, N
    tv_moment: jnp.ndarray  #: sum ||M_k - M_{k-1}||_1, N m
    thrust_sat: jnp.ndarray  #: steps with the commanded thrust saturated (psta.sim.health)
    moment_sat: jnp.ndarray  #: steps with any commanded moment axis saturated
    moment_sat_xyz: jnp.ndarray  #: (3,) the same per body axis
    cos_tilt_min: jnp.ndarray  #: min of clip(R_33, -1, 1) in the window
    cos_tilt_run: jnp.ndarray  #: min of clip(R_33, -1, 1) over the whole run
    prev_thrust: jnp.ndarray  #: N
    prev_moment: jnp.ndarray  #: (3,) N m
    prev_in: jnp.ndarray  #: previous sample was in the window
    finite: jnp.ndarray  #: every signal finite so far
    ortho: jnp.ndarray  #: max orthonormality error of R so far


def _acc_init(xp=jnp) -> _Acc:
    """The sums before the first sample (``xp``: ``jnp``, or ``np`` on the host)."""
    z = xp.zeros(())
    return _Acc(count=z, e2=z, emax=xp.asarray(-np.inf), e2_xyz=xp.zeros(3), yaw2=z,
                tv_thrust=z, tv_moment=z, thrust_sat=z, moment_sat=z, moment_sat_xyz=xp.zeros(3),
                cos_tilt_min=xp.asarray(np.inf), cos_tilt_run=xp.asarray(np.inf),
                prev_thrust=z, prev_moment=xp.zeros(3),
                prev_in=xp.asarray(False), finite=xp.asarray(True), ortho=z)


def _acc_update(acc: _Acc, s: RunLog, vehicle: QuadParams, window) -> _Acc:
    """Fold one sample into the running sums (definitions: module docstring)."""
    m = (s.t >= window[0] - 1e-9) & (s.t <= window[1] + 1e-9)  # analysis.metrics.window_mask
    both = m & acc.prev_in

    def add(total, x):
        return total + jnp.where(m, x, 0.0)

    err = s.p - s.ref_p
    enorm = jnp.linalg.norm(err)
    yaw = jnp.arctan2(s.R[1, 0], s.R[0, 0]) - s.ref_yaw
    yaw_err = jnp.arctan2(jnp.sin(yaw), jnp.cos(yaw))
    f, M = s.cmd_thrust, s.cmd_moment
    f_sat, m_axes = saturation(f, M, vehicle, xp=jnp)
    m_sat = jnp.any(m_axes)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(s)]))
    return _Acc(
        count=add(acc.count, 1.0),
        e2=add(acc.e2, enorm * enorm),
        emax=jnp.where(m, jnp.maximum(acc.emax, enorm), acc.emax),
        e2_xyz=acc.e2_xyz + jnp.where(m, err * err, 0.0),
        yaw2=add(acc.yaw2, yaw_err * yaw_err),
        tv_thrust=acc.tv_thrust + jnp.where(both, jnp.abs(f - acc.prev_thrust), 0.0),
        tv_moment=acc.tv_moment + jnp.where(both, jnp.sum(jnp.abs(M - acc.prev_moment)), 0.0),
        thrust_sat=add(acc.thrust_sat, f_sat.astype(jnp.float64)),
        moment_sat=add(acc.moment_sat, m_sat.astype(jnp.float64)),
        moment_sat_xyz=acc.moment_sat_xyz + jnp.where(m, m_axes.astype(jnp.float64), 0.0),
        cos_tilt_min=jnp.where(m, jnp.minimum(acc.cos_tilt_min, jnp.clip(s.R[2, 2], -1.0, 1.0)),
                               acc.cos_tilt_min),
        cos_tilt_run=jnp.minimum(acc.cos_tilt_run, jnp.clip(s.R[2, 2], -1.0, 1.0)),
        prev_thrust=f, prev_moment=M, prev_in=m,
        finite=acc.finite & finite,
        ortho=jnp.maximum(acc.ortho, _orthonormality_error(s.R)),
    )


def _orthonormality_error(R):
    """``max |R^T R - I|`` (as :func:`psta.geometry.so3.orthonormality_error`) without a dot.

    A ``dot`` here would let XLA change the layout of ``R`` inside the fused
    loop and with it the rounding of the controller's own products; the
    element-wise form leaves the loop bit-identical to the runner's.
    """
    i, j = np.triu_indices(3)  # R^T R is symmetric: its upper triangle holds every entry
    RtR = jnp.sum(R[:, i] * R[:, j], axis=0)
    return jnp.max(jnp.abs(RtR - np.eye(3)[i, j]))


def _finish(acc, window) -> dict:
    """Metrics (numpy, on the host) from the accumulated sums; batch axis kept."""
    a = jax.tree_util.tree_map(np.asarray, acc)
    T = float(window[1] - window[0])
    n = a.count
    return {
        "pos_rmse_m": np.sqrt(a.e2 / n),
        "pos_max_m": a.emax,
        "pos_rmse_xyz_m": np.sqrt(a.e2_xyz / n[..., None]),
        "yaw_rmse_rad": np.sqrt(a.yaw2 / n),
        "tv_thrust_N_per_s": a.tv_thrust / T,
        "tv_moment_Nm_per_s": a.tv_moment / T,
        "thrust_saturated_fraction": a.thrust_sat / n,
        "moment_saturated_fraction": a.moment_sat / n,
        "moment_saturated_fraction_xyz": a.moment_sat_xyz / n[..., None],
        "tilt_max_deg": np.degrees(np.arccos(a.cos_tilt_min)),
        "tilt_max_run_deg": np.degrees(np.arccos(a.cos_tilt_run)),
        "window_samples": n,
        "finite": a.finite.astype(float),
        "orthonormality_error_max": a.ortho,
    }


class _Spec(NamedTuple):
    """Static description of a compiled loop (hashable: the cache key)."""

    trajectory: Any
    ctrl_step: Any
    external: Any  #: ``(forcing data, t) -> (f_ext, M_ext)`` of the plant
    dt: float
    substeps: int
    n_steps: int
    window: tuple
    log_every: int | None
    metrics: bool
    axes: tuple  #: vmap in_axes of (controller_params, vehicle, disturbance, initial)
    #: the sensors' delay in control steps when the plant is a sensor-faulty rigid body (the
    #: initial state a :class:`~psta.sim.faults.FaultyState`); None: the bare rigid body
    latency: int | None = None


def _advance(spec: _Spec, cparams, vehicle: QuadParams, dist):
    """One vehicle's control period with its metrics: ``((loop, acc), k) -> (carry, sample)``."""

    def rigid_step(xs, cmd, t):  # = RigidBodyPlant.step with the forcing data dist
        return quad_step(vehicle, xs, cmd, t, spec.dt, spec.substeps,
                         lambda tt: spec.external(dist, tt))

    plant_step, seen, truth = rigid_step, measure, None
    if spec.latency is not None:  # = FaultyPlant.step / measure / truth, the sensors' faults

        def plant_step(fs, cmd, t):
            x1, applied = rigid_step(fs.inner, cmd, t)
            return faults.observed(fs, x1, measure), applied

        seen, truth = faults.delayed, lambda fs: measure(fs.inner)
    step = functools.partial(loop_step, spec.trajectory, seen, spec.ctrl_step, cparams,
                             plant_step, spec.dt, truth=truth)

    def advance(carry, k):
        loop, acc = carry
        loop, sample = step(loop, k)
        if spec.metrics:
            acc = _acc_update(acc, sample, vehicle, spec.window)
        return (loop, acc), sample

    return advance


def _initial(spec: _Spec, x0: QuadState, cstate):
    return (x0, cstate), _acc_init() if spec.metrics else None


def _simulate(spec: _Spec, cparams, vehicle: QuadParams, dist, x0: QuadState, cstate):
    """One vehicle's closed loop: ``(final carry, accumulators or None, log or None)``."""
    advance = _advance(spec, cparams, vehicle, dist)
    carry = _initial(spec, x0, cstate)
    n, k = spec.n_steps, spec.log_every
    if k is None:
        carry, _ = jax.lax.scan(lambda c, i: (advance(c, i)[0], None), carry, jnp.arange(n))
        log = None
    elif k == 1:
        carry, log = jax.lax.scan(advance, carry, jnp.arange(n))
    else:
        carry, log = _decimated(advance, carry, n, k)
    return carry[0], carry[1], log


def _decimated(advance, carry, n: int, k: int):
    """Nested scan keeping samples ``0, k, 2k, ...`` (module docstring)."""
    blank = jax.eval_shape(lambda c: advance(c, 0)[1], carry)
    blank = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), blank)

    def block(c, start, length):
        def inner(ci, i):
            c1, kept = ci
            c1, sample = advance(c1, start + i)
            kept = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, b, a), kept, sample)
            return (c1, kept), None

        (c, kept), _ = jax.lax.scan(inner, (c, blank), jnp.arange(length))
        return c, kept

    q, r = divmod(n, k)
    logs = []
    if q:
        carry, full = jax.lax.scan(lambda c, s: block(c, s, k), carry, jnp.arange(q) * k)
        logs.append(full)
    if r:
        carry, tail = block(carry, q * k, r)
        logs.append(jax.tree_util.tree_map(lambda x: x[None], tail))
    log = logs[0] if len(logs) == 1 else jax.tree_util.tree_map(
        lambda a, b: jnp.concatenate([a, b]), *logs)
    return carry, log


class _Const:
    """An argument closed over as a compile-time constant, keyed by identity."""

    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value

    def __hash__(self):
        return id(self.value)

    def __eq__(self, other):
        return isinstance(other, _Const) and other.value is self.value


@functools.lru_cache(maxsize=32)
def _program(spec: _Spec, consts: tuple):
    """The jitted (and, when something is batched, vmapped) loop for ``spec``.

    ``consts`` holds, per argument of :func:`_simulate`, a :class:`_Const`
    (closed over, folded into the program as :func:`~psta.sim.runner.rollout`
    does) or ``None`` (a run-time argument, batched when ``spec.axes`` says so).
    """

    def fn(*dynamic):
        it = iter(dynamic)
        args = [next(it) if c is None else c.value for c in consts]
        return _simulate(spec, *args)

    axes = tuple(ax for ax, c in zip((*spec.axes, None), consts, strict=True) if c is None)
    if any(a is not None for a in axes):
        fn = jax.vmap(fn, in_axes=axes)
    return jax.jit(fn, compiler_options=COMPILER_OPTIONS)


def _batch_size(trees: dict) -> int | None:
    sizes = {}
    for name, tree in trees.items():
        if tree is None:
            continue
        leaves = jax.tree_util.tree_leaves(tree)
        shapes = {np.shape(x)[0] if np.ndim(x) else None for x in leaves}
        if len(shapes) != 1 or None in shapes:
            raise ValueError(f"batch_rollout: every leaf of '{name}' needs the same leading "
                             f"batch axis, got leading sizes {sorted(map(str, shapes))}")
        sizes[name] = shapes.pop()
    if len(set(sizes.values())) > 1:
        raise ValueError(f"batch_rollout: batch sizes disagree: {sizes}")
    return next(iter(sizes.values()), None)


class BatchProgram(NamedTuple):
    """A compiled-on-demand loop and its arguments (see :func:`prepare`)."""

    fn: Any  #: jitted function of ``args``
    args: tuple  #: the batched arguments, in the order of ``BATCHED``
    spec: _Spec
    batch_size: int | None
    consts: tuple  #: per argument of the loop: its constant value, or None when in ``args``

    def lower(self):
        """``jax.jit(...).lower(*args)`` (for ``.compile()``, ``.cost_analysis()``)."""
        return self.fn.lower(*self.args)

    def run(self, compiled=None, args=None):
        """Execute (``compiled``: a ``Compiled`` of :meth:`lower`) and block; raw outputs."""
        out = (compiled or self.fn)(*(args or self.args))
        return jax.block_until_ready(out)

    def result(self, raw, backend: str = "xla", fallback: str = "") -> BatchResult:
        """Package raw outputs as a :class:`BatchResult` (metrics finished on the host)."""
        final, acc, log = raw
        metrics = _finish(acc, self.spec.window) if acc is not None else None
        if log is not None:
            log = RunLog(*(np.asarray(x) for x in log))
        return BatchResult(metrics=metrics, log=log, final=final, batch_size=self.batch_size,
                           log_every=self.spec.log_every, backend=backend, fallback=fallback)


def _external(plant: RigidBodyPlant):
    """``(forcing data, default data)`` of ``plant`` for :func:`_advance`."""
    if plant.forcing_data is not None:
        return plant.external, plant.forcing_data
    return _Ignoring(plant.external), None


class _Ignoring:
    """``(data, t) -> external(t)``: a plant whose forcing has no data (hashable by value)."""

    __slots__ = ("external",)

    def __init__(self, external):
        self.external = external

    def __call__(self, data, t):
        return self.external(t)

    def __hash__(self):
        return hash(self.external)

    def __eq__(self, other):
        return isinstance(other, _Ignoring) and other.external == self.external


def _host_or_device(x):
    """A batched leaf as :func:`prepare` keeps it: a JAX array as it is, else NumPy."""
    return x if isinstance(x, jax.Array) else np.asarray(x)


@in_x64
def prepare(flight: Flight, plant: Plant, controller: ControllerFns, *, controller_params=None,
            vehicle: QuadParams | None = None, disturbance=None,
            initial: QuadState | None = None, log_every: int | None = None,
            metrics: bool = True, window=None) -> BatchProgram:
    """Build the program of :func:`batch_rollout` without running it (same arguments)."""
    if not controller.jittable:
        raise ValueError(f"batch_rollout needs a jittable controller; '{controller.name}' "
                         "runs from Python (use psta.sim.runner.rollout)")
    latency = None
    if isinstance(plant, FaultyPlant):
        if not (plant.sensor_only and isinstance(plant.inner, RigidBodyPlant)):
            raise ValueError("batch_rollout models the sensors' faults (noise, bias, latency) "
                             "of the rigid body only; a rotor loss or a payload step changes "
                             "the plant: use rollout")
        plant, latency = plant.inner, plant.latency
    if not isinstance(plant, RigidBodyPlant):
        raise ValueError("batch_rollout runs the rigid-body plant only (RigidBodyPlant), got "
                         f"{type(plant).__name__}")
    if initial is not None and (latency is None) != isinstance(initial, QuadState):
        raise ValueError("batch_rollout: initial= must be the plant's state: a QuadState for "
                         "the rigid body, a FaultyState (FaultyPlant.initial_state) for one "
                         "with sensor faults")
    if abs(plant.dt - flight.dt) > 1e-12 * flight.dt:
        raise ValueError(f"batch_rollout: the plant's period {plant.dt} s is not the flight's "
                         f"dt = {flight.dt} s")
    external, forcing_data = _external(plant)
    if disturbance is not None and forcing_data is None:
        raise ValueError("batch_rollout: disturbance= needs a plant with forcing_data (its "
                         "external reads no data)")
    if log_every is not None and (int(log_every) != log_every or log_every < 1):
        raise ValidationError("batch_rollout", "log_every", log_every,
                              "a positive integer or None")
    given = dict(zip(BATCHED, (controller_params, vehicle, disturbance, initial), strict=True))
    B = _batch_size(given)
    if window is None:
        window = flight.window_s or (0.0, (flight.n_steps - 1) * flight.dt)
    window = tuple(float(w) for w in window)
    if metrics:
        t = np.arange(flight.n_steps) * flight.dt
        if np.sum((t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)) < 2:
            raise ValueError(f"metrics window {list(window)} holds fewer than two samples")
    defaults = (controller.params, plant.params, forcing_data, flight.initial, controller.state)
    # batched arguments are run-time arrays; the shared ones are closed over as constants,
    # exactly as in rollout, so that XLA folds them the same way (an unbatched program is
    # then bit-identical to rollout).
    consts = tuple(_Const(d) if g is None else None
                   for g, d in zip((*given.values(), None), defaults, strict=True))
    # host arrays stay NumPy (the native loop reads them so, a jitted call takes them as they
    # are): jnp.asarray would compile a copy program for every new leaf shape
    args = tuple(jax.tree_util.tree_map(_host_or_device, g) for g in given.values()
                 if g is not None)
    spec = _Spec(trajectory=flight.trajectory, ctrl_step=controller.step, external=external,
                 dt=flight.dt, substeps=plant.substeps, n_steps=flight.n_steps, window=window,
                 log_every=None if log_every is None else int(log_every), metrics=bool(metrics),
                 axes=tuple(None if g is None else 0 for g in given.values()), latency=latency)
    return BatchProgram(fn=_program(spec, consts), args=args, spec=spec, batch_size=B,
                        consts=consts)


@in_x64
def batch_rollout(flight: Flight, plant: Plant, controller: ControllerFns, *,
                  controller_params=None, vehicle: QuadParams | None = None, disturbance=None,
                  initial: QuadState | None = None, log_every: int | None = None,
                  metrics: bool = True, window=None, threads: int = 1,
                  backend: str = "auto", native_key: str | None = None,
                  precision: str = "float64") -> BatchResult:
    """Fly ``flight`` with ``controller`` on ``plant`` for a batch of parameters, compiled
    end to end.

    Parameters
    ----------
    flight : Flight
        Trajectory, control period, steps, initial state and metrics window.
    plant : RigidBodyPlant or FaultyPlant
        The nominal plant: vehicle, sub-steps and forcing (``external``,
        ``forcing_data``); or a :class:`~psta.sim.faults.FaultyPlant` with the sensors'
        faults only around one (noise, bias, delay), whose runs then start from
        :class:`~psta.sim.faults.FaultyState` s (``initial``: each run's noise levels,
        bias and key; XLA's program only).
    controller : ControllerFns
        A jittable controller; its ``step`` and initial ``state`` are used for every run.
    controller_params, vehicle, disturbance, initial : pytree, optional
        Batched replacements of ``controller.params``, ``plant.params``,
        ``plant.forcing_data`` and ``flight.initial``: every leaf has the
        same leading batch axis (see :func:`stack`).  ``None``: the default,
        shared.  Controller params must come from a controller of the same
        kind and static options as ``controller`` (same ``step``).
    log_every : int, optional
        Keep every ``log_every``-th sample of the log (``1``: all); ``None``: no log.
    metrics : bool
        Stream the metrics of the module docstring.
    window : (float, float), optional
        Metrics window, s (default: ``flight.window_s``).
    threads : int
        Split the batch into this many shards run concurrently (CPU cores).
    backend : {"auto", "native", "xla"}
        ``"native"``: the loop as C++ translated from the same step
        (:func:`run_native`; metrics only), the same metrics to rounding;
        ``"xla"``: the compiled XLA program; ``"auto"``: the native loop
        where it runs (:func:`native_unavailable`: no log asked for, a C++
        compiler, a step the translator and compiler accept), else XLA's
        program with one :class:`RuntimeWarning` saying why.
    native_key : str, optional
        A digest of everything the loop is made of but the batched arguments' values
        (the flight, the plant, the controller as built, with its gains), from a caller
        that knows it before tracing (:func:`psta.sweep.worker.batch_key`): the native
        loop's library is then found without tracing the step (:func:`run_native`).
    precision : {"float64", "float32"}
        ``"float32"``: the native loop computes the same equations in float32 (crazyflow's
        precision), twice the vehicles per vector (:func:`run_native`); the metrics then
        differ from float64's by float32's rounding as the closed loop carries it (a
        saturated sample more or less; ``max |R^T R - I|`` float32's; docs/results/speed.md),
        the equations and the integrator the same.  Native only: with ``backend="xla"`` or
        where the native loop cannot run, a ``ValueError``.

    Returns
    -------
    BatchResult
        Metrics, decimated log and final states (without any batched
        argument, one run without the batch axis), the loop that ran
        (``backend``) and why the native loop did not (``fallback``).
    """
    if backend not in BACKENDS:
        raise ValidationError("batch_rollout", "backend", backend, f"one of {list(BACKENDS)}",
                              closest(backend, BACKENDS))
    if precision not in PRECISIONS:
        raise ValidationError("batch_rollout", "precision", precision,
                              f"one of {list(PRECISIONS)}", closest(precision, PRECISIONS))
    if precision != "float64" and backend == "xla":
        raise ValueError(f"batch_rollout precision {precision!r} runs on the native loop "
                         "only: backend 'auto' or 'native'")
    prog = prepare(flight, plant, controller, controller_params=controller_params,
                   vehicle=vehicle,
                   disturbance=disturbance, initial=initial, log_every=log_every,
                   metrics=metrics, window=window)
    B = prog.batch_size
    fallback = ""
    if backend != "xla":
        fallback = native_unavailable(prog)
        if not fallback:
            try:
                return prog.result(run_native(prog, threads, native_key, precision),
                                   backend="native")
            except NativeUnavailableError as exc:
                fallback = str(exc)
        if precision != "float64":
            raise ValueError(f"batch_rollout precision {precision!r}: the native loop is "
                             f"unavailable ({fallback})")
        if backend == "native":
            raise ValueError(f"batch_rollout backend 'native': unavailable ({fallback})")
        from psta._native import warn_once

        warn_once(f"batch_rollout: XLA's program runs instead of the native batch loop: "
                  f"{fallback}")
    if threads <= 1 or B is None or 2 * threads > B:
        return prog.result(prog.run(), fallback=fallback)
    return prog.result(run_sharded(prog, threads), fallback=fallback)


class NativeUnavailableError(RuntimeError):
    """The native batch loop cannot run this program (the message says why)."""


#: why the native loop of a program key failed to build, per process (not tried again)
_NATIVE_FAILED: dict = {}


def native_unavailable(prog: BatchProgram) -> str:
    """Why :func:`run_native` cannot run ``prog``, or ``""`` when it may.

    A log asked for (the native loop keeps metrics only), no C++ compiler
    (:func:`psta._native.compiler`), or an earlier failure to translate or
    compile the same loop in this process.  A first translation or build
    failure shows only when the loop is built (:class:`NativeUnavailableError`
    from :func:`run_native`).
    """
    from psta._native import BuildError, compiler

    if prog.spec.log_every is not None:
        return f"the native batch keeps no log (log_every = {prog.spec.log_every})"
    if prog.spec.latency is not None:
        return ("sensor faults (noise, bias, latency) run XLA's batch: the native loop has "
                "no rule for JAX's random numbers")
    try:
        compiler()
    except BuildError as exc:
        return str(exc)
    return _NATIVE_FAILED.get((prog.spec, prog.consts), "")


def run_sharded(prog: BatchProgram, threads: int):
    """Run ``prog`` as ``threads`` equal shards in parallel threads; raw outputs, concatenated.

    The batch is padded to a multiple of ``threads`` by repeating its last
    element (the padding is dropped from the outputs).
    """
    B = prog.batch_size
    size = -(-B // threads)

    def shard(i):
        lo = i * size

        def take(x):
            idx = np.minimum(np.arange(lo, lo + size), B - 1)
            return jnp.asarray(x)[idx]

        return tuple(jax.tree_util.tree_map(take, a) for a in prog.args)

    shards = [shard(i) for i in range(threads)]
    with ThreadPoolExecutor(threads) as pool:
        outs = list(pool.map(lambda a: prog.run(args=a), shards))
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[:B], *outs)


def run_native(prog: BatchProgram, threads: int = 1, key: str | None = None,
               precision: str = "float64"):
    """Run ``prog`` as native code (:class:`psta._cgen.NativeBatch`); raw outputs as
    :meth:`BatchProgram.run`.

    One vehicle's control period -- the same :func:`_advance` the XLA program
    scans, with the batched arguments as one input vector -- is translated to
    C++ and looped over the steps and the vehicles (up to ``threads`` shards of
    whole vectors of vehicles in parallel).  ``key``: :func:`batch_rollout`'s
    ``native_key``.  Metrics only: ``log_every`` must be None.  Raises
    :class:`NativeUnavailableError` when the loop cannot be translated or compiled
    (no compiler, or the compiler's error), remembered for the program.
    ``precision`` ``"float32"``: the same step computed in float32 (:func:`_vehicle_step`),
    twice the vehicles per vector; its outputs float64 arrays of float32 values (the step
    index too is a float32, exact up to 2^24 steps).
    """
    from psta import _cgen
    from psta._native import BuildError

    spec, B = prog.spec, prog.batch_size
    if spec.log_every is not None:
        raise ValueError("the native batch keeps no log: log_every must be None")
    if spec.latency is not None:
        raise NativeUnavailableError(native_unavailable(prog))
    failed = _NATIVE_FAILED.get((spec, prog.consts, precision))
    if failed:
        raise NativeUnavailableError(failed)
    with x64():
        leaves, treedef = jax.tree_util.tree_flatten(prog.args)
        shapes = tuple((x.shape[1:], str(x.dtype)) for x in leaves)  # one vehicle's
        try:
            native, pack, unpack = _native_batch(spec, prog.consts, treedef, shapes,
                                                 _cgen.cpu_lanes(), key, precision)
        except (BuildError, _cgen.TranslationError) as exc:
            reason = f"{exc.__class__.__name__}: {str(exc)[-300:]}"
            _NATIVE_FAILED[(spec, prog.consts, precision)] = reason
            raise NativeUnavailableError(reason) from exc
    rows = 1 if B is None else B
    params = np.ascontiguousarray(np.concatenate(
        [np.asarray(x, np.float64).reshape(rows, -1) for x in leaves] or [np.zeros((1, 0))],
        axis=1))  # ravel_pytree's order and values, per vehicle
    carries = pack(params)
    # shards of whole vectors (NativeBatch pads a shard to a multiple of its lanes)
    vectors = -(-rows // native.lanes)
    cuts = np.minimum(np.linspace(0, vectors, max(1, min(threads, vectors)) + 1).astype(int)
                      * native.lanes, rows)
    shards = [(carries[a:b], params[a:b]) for a, b in itertools.pairwise(cuts)]
    with ThreadPoolExecutor(len(shards)) as pool:
        list(pool.map(lambda cp: native.run(*cp, spec.n_steps), shards))
    final = unpack(carries)
    if B is None:
        final = jax.tree_util.tree_map(lambda x: x[0], final)
    loop, acc = final
    return loop, acc, None


def _single(tree):
    """``tree`` (arrays or ``ShapeDtypeStruct``) as JAX holds it without x64 (call it so):
    its dtypes canonicalized, float64 to float32 and int64 to int32."""
    def leaf(x):
        if isinstance(x, jax.ShapeDtypeStruct):
            return jax.ShapeDtypeStruct(x.shape, jax.dtypes.canonicalize_dtype(x.dtype))
        # a new host copy: a float64 JAX array would stay float64, and so, with JAX 0.10, does
        # a read-only NumPy array (psta.core.arrays) once a program has taken it under x64
        return jnp.asarray(np.array(x))

    return jax.tree_util.tree_map(leaf, tree)


def _vehicle_step(spec: _Spec, consts: tuple, first, carry, precision: str = "float64"):
    """One vehicle's control period (:func:`_advance`) on raveled vectors, ``(carry, k,
    params) -> (carry,)``, for batched arguments shaped like ``first`` and a carry like
    ``carry``.  float32: to be traced without x64, with the shared arguments (``consts``)
    and both vectors' leaves in float32 (:func:`_single`), the same equations."""
    cast = _single if precision == "float32" else (lambda tree: tree)
    with x32() if precision == "float32" else x64():
        unravel_p = unraveller(cast(first))[1]
        unravel_c = unraveller(cast(carry))[1]
        values = [None if c is None else cast(c.value) for c in consts]

    def one(c, k, p):
        it = iter(unravel_p(p))
        cparams, vehicle, dist, *_ = [next(it) if v is None else v for v in values]
        new, _ = _advance(spec, cparams, vehicle, dist)(unravel_c(c), k[0])
        return (ravel_pytree(new)[0],)

    return one


@functools.lru_cache(maxsize=16)
def _native_batch(spec: _Spec, consts: tuple, treedef, shapes: tuple, lanes: int,
                  key: str | None = None, precision: str = "float64"):
    """The native loop of :func:`run_native` for batched arguments of structure ``treedef``
    and one vehicle's ``shapes``, with NumPy functions from the vehicles' parameter rows to
    their initial carries (``pack``) and from carries to ``(final loop state, metric
    sums)`` (``unpack``), both in :func:`ravel_pytree`'s layout (cached like
    :func:`_program`).  ``key`` (:func:`run_native`) is completed with what this call
    knows: the loop's plain settings, the batched structure and shapes, the lanes
    (:func:`psta._cgen.cpu_lanes`, a key of the cache: the loop takes this CPU's, twice as
    many in float32).  ``precision``: of the step (:func:`_vehicle_step`)."""
    from psta import _cgen

    first = jax.tree_util.tree_unflatten(treedef, [jax.ShapeDtypeStruct(shape, dtype)
                                                   for shape, dtype in shapes])
    vec_p, unravel_p = unraveller(first)
    n_p = vec_p.shape[0]

    def arguments(p):
        it = iter(unravel_p(p))
        return [next(it) if c is None else c.value for c in consts]

    carry = jax.eval_shape(lambda p: _initial(spec, *arguments(p)[3:]),
                           jax.ShapeDtypeStruct((n_p,), np.float64))
    n_c = unraveller(carry)[0].shape[0]

    known = None if key is None else "\n".join(map(str, (
        key, spec.dt, spec.substeps, spec.n_steps, spec.window, spec.log_every, spec.metrics,
        spec.axes, [c is None for c in consts], treedef, shapes, lanes, precision)))
    native = _cgen.NativeBatch(_vehicle_step(spec, consts, first, carry, precision),
                               np.zeros(n_c), np.zeros(n_p), stem="batch", schedule=True,
                               known=known, precision=precision)  # this CPU's lanes

    # the carry: ((x0, controller state), metric sums); x0 the last columns of a row when
    # the initial state is batched (the last of BATCHED)
    def flat(tree) -> np.ndarray:
        vals = [np.asarray(x, np.float64).reshape(-1) for x in jax.tree_util.tree_leaves(tree)]
        return np.concatenate(vals) if vals else np.zeros(0)

    x0 = consts[3]
    tail = np.concatenate([flat(consts[4].value),
                           flat(_acc_init(np) if spec.metrics else None)])
    n_x0 = n_c - tail.size

    def pack(params: np.ndarray) -> np.ndarray:
        rows = params.shape[0]
        head = params[:, n_p - n_x0:] if x0 is None else np.tile(flat(x0.value), (rows, 1))
        return np.ascontiguousarray(np.concatenate([head, np.tile(tail, (rows, 1))], axis=1))

    structure = jax.tree_util.tree_structure(carry)
    parts = [(int(np.prod(x.shape, dtype=int)), x.shape, x.dtype)
             for x in jax.tree_util.tree_leaves(carry)]

    def unpack(carries: np.ndarray):
        out, at = [], 0
        for size, shape, dtype in parts:
            out.append(carries[:, at:at + size].reshape(-1, *shape).astype(dtype))
            at += size
        return jax.tree_util.tree_unflatten(structure, out)

    return native, pack, unpack


def stack(trees) -> Any:
    """Stack same-structure pytrees along a new leading batch axis (NumPy arrays: no JAX
    operation to compile; :func:`prepare` moves them to the device).

    Leaves of different but broadcast-compatible shapes (a gain given as a
    scalar in one tree and per axis in another) are broadcast first.
    """
    trees = list(trees)

    def leaf(*xs):
        if jax.dtypes.issubdtype(getattr(xs[0], "dtype", None), jax.dtypes.prng_key):
            # typed PRNG keys (a FaultyState's): stacked as their data
            return jax.random.wrap_key_data(
                np.stack([np.asarray(jax.random.key_data(x)) for x in xs]),
                impl=jax.random.key_impl(xs[0]))
        xs = [np.asarray(x) for x in xs]
        shape = np.broadcast_shapes(*(x.shape for x in xs))
        return np.stack([np.broadcast_to(x, shape) for x in xs])

    return jax.tree_util.tree_map(leaf, *trees)


def broadcast(tree, batch_size: int) -> Any:
    """Repeat every leaf of ``tree`` along a new leading axis of ``batch_size``."""
    return jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (batch_size, *jnp.shape(x))), tree)


def vehicle_variants(vehicle: QuadParams, mass_scale=None, inertia_scale=None) -> QuadParams:
    """A batch of ``vehicle`` with mass and inertia scaled per element.

    Parameters
    ----------
    vehicle : QuadParams
        The nominal plant.
    mass_scale, inertia_scale : array_like (B,), optional
        Factors on ``mass`` (kg) and on the whole inertia ``J`` (kg m^2); the
        other fields are repeated.  At least one is required.
    """
    scales = [np.asarray(s, float) for s in (mass_scale, inertia_scale) if s is not None]
    if not scales:
        raise ValueError("vehicle_variants needs mass_scale or inertia_scale")
    B = len(scales[0])
    ms = np.ones(B) if mass_scale is None else np.asarray(mass_scale, float)
    js = np.ones(B) if inertia_scale is None else np.asarray(inertia_scale, float)
    if ms.shape != (B,) or js.shape != (B,) or np.any(ms <= 0) or np.any(js <= 0):
        raise ValueError("mass_scale and inertia_scale must be positive 1-D arrays of one length")
    out = broadcast(vehicle, B)
    return out._replace(mass=jnp.asarray(ms) * vehicle.mass,
                        J=jnp.asarray(js)[:, None, None] * vehicle.J)


def metrics_row(result: BatchResult, i: int | None = None) -> dict:
    """Metrics of element ``i`` as floats (lists for vectors), as ``tracking_metrics`` gives."""
    out = {}
    for key, val in result.metrics.items():
        v = np.asarray(val if i is None else val[i])
        out[key] = v.tolist() if v.ndim else float(v)
    return out
