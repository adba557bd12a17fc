"""Closed-loop runner: reference -> controller -> plant, one control period per step.

The loop body is the same for every controller and plant::

    t_k = k dt;  ref = trajectory(t_k);  meas = plant.measure(x_k)
    c_{k+1}, cmd = controller.step(params, c_k, meas, ref)
    x_{k+1}, applied = plant.step(x_k, cmd, t_k)        # held over [t_k, t_k + dt]

When both are pure JAX it is compiled end to end with ``jax.jit`` +
``lax.scan``; otherwise it runs from Python with the same calls.  The log
holds the samples at ``t_k`` (before the step) and the command of step k;
its pose is the plant's *true* state (``plant.truth`` when the plant has
one, e.g. with sensor faults), while the controller sees ``plant.measure``.

What to fly is a :class:`Flight`: the reference, the control period, the
number of steps, the initial state and the abort bound (:mod:`psta.experiments`
builds it from a scenario); the engine never reads a scenario.  The loop path
follows the plant's declared :class:`~psta.vehicles.plant.PlantCapabilities`
(:func:`loop_path`).

Divergence: a run whose true state becomes non-finite, or whose
``|p - p_d|`` exceeds the flight's ``abort_m``, stops there; the log keeps
every sample up to and including the first bad one, whose ``flags`` say why
(:func:`run_status`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from jax.flatten_util import ravel_pytree

from psta._jax import in_x64, jax, jnp, join_small, split_small, unless, x32
from psta.controllers.base import ControllerFns
from psta.controllers.safety import GuardState
from psta.vehicles.plant import Plant, PlantCapabilities


class Flight(NamedTuple):
    """What the engine flies: reference, clock, start and abort bound."""

    trajectory: Callable  #: ``t (s) -> Reference`` (world frame)
    dt: float  #: control period, s
    n_steps: int  #: control periods flown
    initial: Any  #: the plant's initial state
    abort_m: float  #: ``|p - p_d|`` beyond which the run stops, m
    window_s: tuple | None = None  #: the metrics window ``(t0, t1)``, s (None: every sample)


class RunLog(NamedTuple):
    """Samples of one run (leading axis: time step)."""

    t: np.ndarray  #: (n,) s
    p: np.ndarray  #: (n, 3) m, world
    v: np.ndarray  #: (n, 3) m/s, world
    R: np.ndarray  #: (n, 3, 3) body -> world
    w: np.ndarray  #: (n, 3) rad/s, body
    ref_p: np.ndarray  #: (n, 3) m
    ref_v: np.ndarray  #: (n, 3) m/s
    ref_yaw: np.ndarray  #: (n,) rad
    cmd_thrust: np.ndarray  #: (n,) N, commanded
    cmd_moment: np.ndarray  #: (n, 3) N m, commanded
    thrust: np.ndarray  #: (n,) N, applied (mean over the period)
    moment: np.ndarray  #: (n, 3) N m, applied
    flags: np.ndarray  #: (n,) bit field: FLAG_HELD | FLAG_NONFINITE | FLAG_ERROR


FLAG_HELD = 1  #: the controller's guard repeated its last command (non-finite input)
FLAG_NONFINITE = 2  #: the true state became non-finite: the run stopped here
FLAG_ERROR = 4  #: |p - p_d| exceeded the abort bound: the run stopped here


def loop_step(trajectory, measure, ctrl_step, ctrl_params, plant_step, dt, carry, k,
              truth=None):
    """One control period of the closed loop (module docstring), the single source of truth.

    Shared by :func:`rollout` and :mod:`psta.sim.batch`.

    Parameters
    ----------
    trajectory : callable
        ``t -> Reference`` (s -> world-frame reference).
    measure : callable
        ``plant state -> Measurement``.
    ctrl_step : callable
        ``(params, state, meas, ref) -> (state, Wrench)``.
    ctrl_params : pytree
        The controller's ``params``.
    plant_step : callable
        ``(plant state, Wrench, t) -> (plant state, applied Wrench)`` over ``dt``.
    dt : float
        Control period, s.
    carry : tuple
        ``(plant state x_k, controller state c_k)``.
    k : int or float
        Step index; ``t_k = k dt``.
    truth : callable, optional
        ``plant state -> Measurement`` of the true state, logged (default: ``measure``).

    Returns
    -------
    carry : tuple
        ``(x_{k+1}, c_{k+1})``.
    sample : RunLog
        The samples at ``t_k`` (one row of the log).
    """
    xs, cs = carry
    t = k * dt
    ref = trajectory(t)
    meas = measure(xs)
    cs, cmd = ctrl_step(ctrl_params, cs, meas, ref)
    xs1, applied = plant_step(xs, cmd, t)
    true = meas if truth is None else truth(xs)
    held = cs.held * FLAG_HELD if isinstance(cs, GuardState) else 0.0 * t
    sample = RunLog(t=t, p=true.p, v=true.v, R=true.R, w=true.w, ref_p=ref.p, ref_v=ref.v,
                    ref_yaw=ref.yaw, cmd_thrust=cmd.thrust, cmd_moment=cmd.moment,
                    thrust=applied.thrust, moment=applied.moment, flags=held)
    return (xs1, cs), sample


def _body(plant: Plant, controller: ControllerFns, trajectory, dt, compile_parts: bool = False):
    """The loop body; with ``compile_parts`` each jittable piece is jitted on its own."""
    jit = jax.jit if compile_parts else (lambda f: f)
    ref_fn = jit(trajectory)
    measure = jit(plant.measure) if plant.capabilities.jittable else plant.measure
    truth = getattr(plant, "truth", None)
    if truth is not None and plant.capabilities.jittable:
        truth = jit(truth)
    plant_step = jit(plant.step) if plant.capabilities.jittable else plant.step
    ctrl_step = jit(controller.step) if controller.jittable else controller.step
    return functools.partial(loop_step, ref_fn, measure, ctrl_step, controller.params,
                             plant_step, dt, truth=truth)


def _stop_flags(s: RunLog, abort_m: float) -> tuple:
    """``(sample with its divergence flags, stop)`` for one sample (module docstring)."""
    leaves = (s.p, s.v, s.R, s.w)
    bad = ~jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
    far = jnp.linalg.norm(s.p - s.ref_p) > abort_m
    flags = s.flags + FLAG_NONFINITE * bad + FLAG_ERROR * (far & ~bad)
    return s._replace(flags=flags), bad | far


def _with_stop(body, abort_m):
    """Wrap the loop body: flag divergence and freeze everything after it."""

    def step(carry, k):
        inner, stopped = carry
        new, s = body(inner, k)
        s, stop = _stop_flags(s, abort_m)
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(stopped, b, a), new, inner)
        return (new, stopped | stop), s

    return step


def _actuated_period(flight: Flight, controller: ControllerFns, params, plant, xs, cs, k,
                     data) -> tuple:
    """``(actuation, controller state, sample, stop)`` of period ``k`` from ``(xs, cs)``.

    :func:`loop_step` with the plant's actuation (motor lag, set points,
    forcing from ``data``) as its plant step, and the divergence flags: the
    compiled part of a MuJoCo period, shared by :func:`_host_split_rollout`
    and :class:`NativeLoop`.  The log's pose is ``plant.truth_traced`` when the
    plant has one (a :class:`~psta.sim.faults.FaultyPlant`).
    """

    def actuate(xs, cmd, t):
        act = plant.actuation_at(xs, cmd, t, data)
        return act, act.applied

    (act, cs), sample = loop_step(flight.trajectory, plant.measure_traced, controller.step,
                                  params, actuate, flight.dt, (xs, cs), k,
                                  truth=getattr(plant, "truth_traced", None))
    sample, stop = _stop_flags(sample, flight.abort_m)
    return act, cs, sample, stop


def _host_split_rollout(flight: Flight, controller: ControllerFns, plant,
                        progress=None) -> RunLog:
    """The loop for a plant whose period is a compiled part and a host part (MuJoCo).

    Such a plant (:class:`~psta.vehicles.manipulator.ManipulatorPlant`) has a
    pure ``actuation_at(state, cmd, t, data)`` (motor lag, set points, forcing,
    applied wrench) and a host ``advance(state, actuation, t)`` (the MuJoCo
    steps).  Each period is then one compiled call, :func:`loop_step` with the
    actuation as its plant step (reference, measurement, controller, actuation
    and the log row, its state and outputs one flat vector each), and one
    ``advance``: about 40 µs of Python and JAX per period instead of about 600.
    """
    c0, c_unravel = ravel_pytree(controller.state)
    f0, f_unravel = ravel_pytree(plant.forcing_data)  # the disturbance's arrays: an input
    # small buffers run inline (psta._jax.SMALL_BUFFER)
    c0, f0 = split_small(np.asarray(c0)), split_small(np.asarray(f0))
    layouts = {}

    def program(c_pieces, xvec, k, f_pieces):
        act, cs, sample, stop = _actuated_period(
            flight, controller, controller.params, plant, plant.unpack(xvec),
            c_unravel(join_small(c_pieces)), k, f_unravel(join_small(f_pieces)))
        layouts["act"], layouts["log"] = _layout(act), _layout(sample)  # when traced
        return (split_small(ravel_pytree(cs)[0]),
                split_small(ravel_pytree((act, sample, stop * 1.0))[0]))

    x0 = flight.initial
    xvec0 = plant.pack(x0)
    # the gains are compile-time constants: as inputs the step costs about 3 times as much
    # (their products and the laws' implicit coefficients would be computed every period)
    run = jax.jit(program).lower(c0, xvec0, 0.0, f0).compile()
    (act_layout, n_act), (log_layout, n_log) = layouts["act"], layouts["log"]
    rows = np.empty((flight.n_steps, n_log))
    x, c, n = x0, c0, 0
    for k in range(flight.n_steps):
        c, out = run(c, plant.pack(x), float(k), f0)
        out = np.concatenate(out)
        rows[k] = out[n_act:n_act + n_log]
        n = k + 1
        if progress and n % 100 == 0:
            progress(100)
        if out[-1]:
            break
        x = plant.advance(x, _unflatten(out[:n_act], act_layout), k * flight.dt)
    if progress:
        progress(n % 100)
    return _unflatten(rows[:n], log_layout, batch=n)


class NativeLoop:
    """The closed loop compiled end to end around a plant whose host part is a custom call.

    Such a plant (:class:`~psta.vehicles.manipulator.ManipulatorPlant`, or a
    :class:`~psta.sim.faults.FaultyPlant` with noise or latency around it) has
    ``compiled_handle``, ``actuation_at``, ``mujoco_controls``,
    ``compiled_advance`` and ``measure_traced`` (and ``truth_traced`` when the
    controller sees something else than the truth) and steps MuJoCo from inside
    the program (:mod:`psta.vehicles.mujoco_ffi`), so the whole run is one
    ``lax.scan`` as on the rigid body.  Each period is
    :func:`loop_step` with the plant's actuation as its plant step (as in
    :func:`_host_split_rollout`), compiled as one kernel (:func:`psta._jax.unless`;
    skipped after a stop, the log is cut there), then the custom call, which
    also copies the period's log row to a host array.  So the loop touches no
    buffer over 512 bytes (the controller state goes in pieces,
    :func:`psta._jax.split_small`), and XLA:CPU runs its few kernels one after
    the other on the calling thread: with the log as the scan's output it
    handed them to its thread pool, 8-15 µs more per period.

    Calling it with ``(x0, forcing_data)`` runs ``flight`` (its reference,
    period, steps and abort bound) from the plant state
    ``x0`` with the disturbance's arrays ``forcing_data`` (the plant's
    :attr:`~psta.vehicles.manipulator.ManipulatorPlant.forcing_data` structure):
    both are inputs, so flights that differ only in them (sweep samples) share
    one traced and compiled program, compiled at the first call of each shape.
    With ``params_input`` the controller's ``params`` are an input too (in pieces
    of at most 24 floats): ``params=`` then flies other gains of the same
    controller and structure (tuning trials) in the same program, each period
    recomputing what the gains determine (one rounding apart from constants).
    With ``program_key`` (what the flight, controller and plant are made of:
    :func:`psta.experiments.assembly.program_key`) the lowered program is kept on
    disk and read back by a later loop with the same key instead of traced
    (:mod:`psta.sim.programs`; :attr:`program` says which it was).
    """

    def __init__(self, flight: Flight, controller: ControllerFns, plant,
                 params_input: bool = False, program_key: str | None = None):
        self.n_steps, self._plant, self._params_input = flight.n_steps, plant, params_input
        self._key, self.program = program_key, ""
        c0, c_unravel = _raveled(controller.state)
        self._c0 = split_small(c0)
        p0, p_unravel = _raveled(controller.params)
        self._p0 = split_small(p0) if params_input else ()
        self._layouts, self._programs = {}, {}

        def step(data, handle, pv, carry, _):
            xs, c, k, stopped = carry

            def period(xs, c, k, data, pv):
                params = p_unravel(join_small(pv)) if params_input else controller.params
                act, cs, sample, stop = _actuated_period(
                    flight, controller, params, plant, xs, c_unravel(join_small(c)), k, data)
                self._layouts["log"] = _layout(sample)  # when traced
                return (act.speeds[-1], plant.mujoco_controls(act),
                        split_small(ravel_pytree(cs)[0]), ravel_pytree(sample)[0], stop)

            speed, controls, c1, row, stop = unless(stopped, period, xs, c, k, data, pv)
            xs1 = plant.compiled_advance(xs, speed, controls, k * flight.dt, handle, row, k)
            return (xs1, c1, k + 1, stopped | stop), None

        def run(xs, data, handle, c, pv):
            body = functools.partial(step, data, handle, pv)
            init = (xs, c, jnp.asarray(0), jnp.asarray(False))
            return jax.lax.scan(body, init, length=flight.n_steps)[0][3]

        self._run = jax.jit(run)

    @in_x64
    def __call__(self, x0, forcing_data=None, params=None) -> RunLog:
        if params is not None and not self._params_input:
            raise ValueError("NativeLoop: params= needs params_input=True")
        pv = self._p0 if params is None else split_small(_raveled(params)[0])
        args = (jax.tree_util.tree_map(_array, x0), forcing_data)
        leaves, tree = jax.tree_util.tree_flatten((args, pv))
        sig = (tree, tuple((np.shape(a), str(jnp.result_type(a))) for a in leaves))
        if sig not in self._programs:
            self._programs[sig] = self._build(args, pv)
        run, log_layout, n_log = self._programs[sig]
        rows = np.zeros((self.n_steps, n_log))
        handle = self._plant.compiled_handle(rows)[0]
        jax.block_until_ready(run(*args, handle, self._c0, pv))
        return _truncate(_unflatten(rows, log_layout, batch=self.n_steps))

    def _build(self, args, pv) -> tuple:
        """``(program, log layout, log row size)`` for arguments like ``args`` and ``pv``."""
        from psta.sim import programs
        from psta.vehicles.mujoco_ffi import TARGET

        example = (*args, self._plant.compiled_handle()[0], self._c0, pv)
        if self._key is None:
            self.program = "traced"
            run = self._run.lower(*example).compile()
            return (run, *self._layouts["log"])
        built = programs.build(lambda *a: (self._run(*a),), example, self._key,
                               meta_of=lambda: {"log": _layout_record(self._layouts["log"])},
                               name="native-loop", custom_calls=(TARGET,))
        self.program = built.source
        return (built.call, *_layout_from_record(built.meta["log"]))


def unraveller(tree) -> tuple[jax.ShapeDtypeStruct, Callable]:
    """``(shape and dtype of ravel_pytree(tree)'s vector, its unravel function)`` from an
    abstract trace: no eager JAX operation (each would compile a program per shape);
    ``tree``'s leaves may be arrays or ``ShapeDtypeStruct``."""
    box = {}

    def flat(t):
        vec, box["unravel"] = ravel_pytree(t)
        return vec

    return jax.eval_shape(flat, tree), box["unravel"]


def _raveled(tree) -> tuple[np.ndarray, Callable]:
    """``ravel_pytree(tree)`` with the vector made on the host: ``tree``'s leaves in
    order, raveled, in their promoted dtype (:func:`unraveller`)."""
    vec, unravel = unraveller(tree)
    leaves = [np.ravel(np.asarray(x)).astype(vec.dtype) for x in jax.tree_util.tree_leaves(tree)]
    return (np.concatenate(leaves) if leaves else np.zeros(0, vec.dtype)), unravel


def _array(x):
    """``jnp.asarray(x)`` as an argument of a compiled program, without its eager copy
    (which compiles a program per shape): JAX arrays and Python scalars as they are (a
    scalar stays weakly typed), anything else a NumPy array."""
    return x if isinstance(x, jax.Array | int | float | complex | bool) else np.asarray(x)


class ProtocolOnly:
    """``plant`` seen only through the :class:`~psta.vehicles.plant.Plant` protocol.

    :func:`rollout` then runs it in its generic Python loop (``plant.step`` and
    the controller's step called one by one) even when the plant could run
    split: the reference the split loop is checked and measured against.
    """

    capabilities = PlantCapabilities()

    def __init__(self, plant: Plant):
        self.inner, self.dt, self.params = plant, plant.dt, plant.params

    def step(self, state, cmd, t):
        return self.inner.step(state, cmd, t)

    def measure(self, state):
        return self.inner.measure(state)


def _layout(tree) -> tuple:
    """``((treedef, [(start, stop, shape)]), size)`` of a pytree of shapes flattened in order."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    slots, o = [], 0
    for leaf in leaves:
        size = int(np.prod(leaf.shape, dtype=int))
        slots.append((o, o + size, tuple(leaf.shape)))
        o += size
    return (treedef, slots), o


_LOG_TREE = jax.tree_util.tree_structure(RunLog(*range(len(RunLog._fields))))


def _layout_record(layout) -> dict:
    """A log :func:`_layout` as JSON (:mod:`psta.sim.programs` stores it with the program)."""
    (treedef, slots), size = layout
    if treedef != _LOG_TREE:
        raise TypeError(f"a log row of another structure: {treedef}")
    return {"slots": [[a, b, list(sh)] for a, b, sh in slots], "size": size}


def _layout_from_record(record: dict) -> tuple:
    """``(layout, size)`` of a :func:`_layout_record`."""
    slots = [(a, b, tuple(sh)) for a, b, sh in record["slots"]]
    return (_LOG_TREE, slots), record["size"]


def _unflatten(vec: np.ndarray, layout, batch: int | None = None):
    """The pytree of NumPy views of ``vec`` (rows of ``vec`` with ``batch``) by ``layout``."""
    treedef, slots = layout
    lead = () if batch is None else (batch,)
    return jax.tree_util.tree_unflatten(
        treedef, [vec[..., a:b].reshape(lead + sh) for a, b, sh in slots])


def _floats_as(tree, dtype):
    """``tree`` with its floating-point leaves cast to ``dtype`` (JAX or NumPy arrays)."""
    def cast(a):
        a = a if hasattr(a, "astype") else np.asarray(a)
        return a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a

    return jax.tree_util.tree_map(cast, tree)


def single_precision(controller: ControllerFns, meas, ref) -> ControllerFns:
    """``controller`` computing in float32, as a flight controller's FPU, inside float64 loops.

    Its step is traced once with JAX's 64-bit mode off (parameters, state, measurement and
    reference float32, so every constant and intermediate is float32) and evaluated from
    that trace (``jax.extend.core.jaxpr_as_fun``) inside psta's float64 programs: the
    measurement and the reference are rounded to float32 on the way in, as a firmware
    receives its state estimate and set point, and the command leaves in float64.  Its
    state stays float32.  ``meas`` and ``ref`` are one measurement and one reference (their
    shapes and dtypes are what the trace needs).
    """
    from jax.extend.core import jaxpr_as_fun

    def spec(tree):
        return jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(
            np.shape(a), np.float32 if np.issubdtype(np.asarray(a).dtype, np.floating)
            else np.asarray(a).dtype), tree)

    params, state = (_floats_as(x, np.float32) for x in (controller.params, controller.state))
    with x32():
        closed, out = jax.make_jaxpr(controller.step, return_shape=True)(
            params, state, spec(meas), spec(ref))
    fn, out_tree = jaxpr_as_fun(closed), jax.tree_util.tree_structure(out)

    def step(p, s, m, r):
        leaves = jax.tree_util.tree_leaves(_floats_as((p, s, m, r), jnp.float32))
        s1, cmd = jax.tree_util.tree_unflatten(out_tree, fn(*leaves))
        return s1, _floats_as(cmd, jnp.float64)

    return controller._replace(params=params, state=state, step=step)


@in_x64
def rollout_float32(flight: Flight, controller: ControllerFns, plant: Plant,
                    whole_loop: bool = False) -> RunLog:
    """:func:`rollout` with the controller in float32: what a flight controller computes.

    By default the controller alone (:func:`single_precision`) on the plant and the
    reference as they are (float64), on every loop path (the MuJoCo plant too).
    ``whole_loop``: the fused loop -- controller, reference and rigid-body plant -- traced
    and run with JAX's 64-bit mode off, parameters and states rounded to float32; the
    plant's own float32 integration and the reference at a float32 time then add rounding
    of their own, which a flight controller does not see (docs/results/float32.md).  The
    log is returned in float64 (``benchmarks/float32.py`` measures what float32 changes).

    **Run it in a process that traces neither the controller (nor, with ``whole_loop``,
    the plant) in float64**: JAX's tracing caches do not tell a 32-bit trace of a function
    from a 64-bit one, and a process that traced the loop both ways failed intermittently
    (mismatched element types at lowering).
    """
    if not controller.jittable:
        raise ValueError(f"rollout_float32 needs a JAX controller, not '{controller.name}' "
                         "(a host controller computes in its own precision)")
    if not whole_loop:
        single = single_precision(controller, plant.measure(flight.initial),
                                  flight.trajectory(0.0))
        return rollout(flight, single, plant)
    if loop_path(plant, controller) != "fused":
        raise ValueError("rollout_float32(whole_loop=True) needs a compiled plant and "
                         "controller (the rigid body)")
    ctrl = controller._replace(params=_floats_as(controller.params, np.float32),
                               state=_floats_as(controller.state, np.float32))
    with x32():
        log = _fused_log(flight._replace(initial=_floats_as(flight.initial, np.float32),
                                         abort_m=np.float32(flight.abort_m)), plant, ctrl)
        if log.p.dtype != jnp.float32:  # pragma: no cover - a JAX change would show here
            raise RuntimeError(f"float32 rollout computed in {log.p.dtype}")
        log = RunLog(*(np.asarray(x, dtype=np.float64) for x in log))
    return _truncate(log)


def _fused_log(flight: Flight, plant: Plant, controller: ControllerFns,
               program_key: str | None = None, info: dict | None = None):
    """The raw log of the loop compiled end to end (``jax.jit`` + ``lax.scan``); with
    ``program_key``, its program kept on disk (:mod:`psta.sim.programs`), how it was got
    in ``info["program"]``."""
    step = _with_stop(_body(plant, controller, flight.trajectory, flight.dt), flight.abort_m)

    def run(carry):
        return jax.lax.scan(step, carry, jnp.arange(flight.n_steps))[1]

    carry = ((flight.initial, controller.state), jnp.asarray(False))
    if program_key is None:
        _note(info, "traced")
        return jax.jit(run)(carry)
    from psta.sim import programs

    built = programs.build(lambda c: tuple(run(c)), (carry,), program_key, name="fused-loop")
    _note(info, built.source)
    return RunLog(*built.call(carry))


def _note(info: dict | None, program: str) -> None:
    if info is not None:
        info["program"] = program


def run_status(log: RunLog) -> dict:
    """``{"status": "ok" | "diverged", "reason", "stopped_at_s", "held_steps"}`` of a log."""
    f = log.flags.astype(int)
    held = int(np.count_nonzero(f & FLAG_HELD))
    stop = np.flatnonzero(f & (FLAG_NONFINITE | FLAG_ERROR))
    if not len(stop):
        return {"status": "ok", "reason": "", "stopped_at_s": None, "held_steps": held}
    i = int(stop[0])
    why = ("non-finite state" if f[i] & FLAG_NONFINITE else
           f"|p - p_d| = {np.linalg.norm(log.p[i] - log.ref_p[i]):.3g} m beyond the abort bound")
    return {"status": "diverged", "reason": why, "stopped_at_s": float(log.t[i]),
            "held_steps": held}


def _truncate(log: RunLog) -> RunLog:
    stop = np.flatnonzero(log.flags.astype(int) & (FLAG_NONFINITE | FLAG_ERROR))
    return log if not len(stop) else RunLog(*(x[: stop[0] + 1] for x in log))


def loop_path(plant: Plant, controller: ControllerFns) -> str:
    """The path :func:`rollout` takes, from ``plant.capabilities`` (docs/architecture.md).

    ``"native"`` (:class:`NativeLoop`): a jittable controller on a plant with a
    compiled period and a native handle available now; ``"host-split"``
    (:func:`_host_split_rollout`): with a compiled period and host stepping;
    ``"fused"``: a jittable plant and controller, one ``lax.scan``; else
    ``"python"``, the generic loop.
    """
    cap = plant.capabilities
    if controller.jittable and cap.compiled_period:
        if cap.native_handle and plant.compiled_handle()[0] is not None:
            return "native"
        if cap.host_stepping:
            return "host-split"
    if controller.jittable and cap.jittable:
        return "fused"
    return "python"


@in_x64
def rollout(flight: Flight, controller: ControllerFns, plant: Plant, progress=None,
            program_key: str | None = None, info: dict | None = None) -> RunLog:
    """Fly ``flight`` with ``controller`` on ``plant`` and return the log.

    The loop is :func:`loop_path`'s.  ``progress`` (optional) is called with
    the number of steps done since its last call (:func:`rollout_float32`:
    the controller in single precision).  ``program_key`` (optional: what
    ``flight``, ``controller`` and ``plant`` are made of) keeps the compiled loops'
    programs on disk (:mod:`psta.sim.programs`); ``info`` (a dict, optional) gets the
    ``path`` and, for the compiled loops, how the ``program`` was got.
    """
    path = loop_path(plant, controller)
    if info is not None:
        info["path"] = path
    if path == "native":
        loop = NativeLoop(flight, controller, plant, program_key=program_key)
        log = loop(flight.initial, plant.forcing_data)
        _note(info, loop.program)
        if progress:
            progress(flight.n_steps)
        return log
    if path == "host-split":
        _note(info, "traced")
        return _host_split_rollout(flight, controller, plant, progress)
    if path == "fused":
        log = _fused_log(flight, plant, controller, program_key, info)
        if progress:
            progress(flight.n_steps)
        return _truncate(RunLog(*(np.asarray(x) for x in log)))
    body = _body(plant, controller, flight.trajectory, flight.dt, compile_parts=True)
    carry, logs = (flight.initial, controller.state), []
    for k in range(flight.n_steps):
        carry, log = body(carry, float(k))
        log = jax.tree_util.tree_map(np.asarray, log)
        bad = not all(np.all(np.isfinite(x)) for x in (log.p, log.v, log.R, log.w))
        far = not bad and float(np.linalg.norm(log.p - log.ref_p)) > flight.abort_m
        log = log._replace(flags=log.flags + FLAG_NONFINITE * bad + FLAG_ERROR * far)
        logs.append(log)
        if progress and (k + 1) % 100 == 0:
            progress(100)
        if bad or far:
            break
    if progress:
        progress(len(logs) % 100)
    return RunLog(*(np.stack([getattr(lg, f) for lg in logs]) for f in RunLog._fields))
