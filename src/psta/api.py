"""psta's public controller API: your vehicle, your loop, NumPy in and out.

::

    import numpy as np
    import psta

    vehicle = psta.Vehicle(mass_kg=1.2, inertia_kgm2=[0.012, 0.012, 0.021],
                           rotors="quadx", arm_m=0.18, kf=1.1e-5, km=0.016,
                           rotor_speed_max_rad_s=900.0, motor_time_constant_s=0.02)
    ctrl = psta.make_controller("psta", vehicle, rate_hz=200.0)
    cmd = ctrl.step(position=[0, 0, 1.0], velocity=[0, 0, 0],
                    attitude=[1, 0, 0, 0], angular_velocity=[0, 0, 0],
                    ref_position=[0, 0, 1.5])
    cmd.thrust_N, cmd.moment_Nm, cmd.rotor_speeds_rad_s

Frames, stated once: world ENU (x east, y north, z up), body FLU (x forward,
y left, z up); ``attitude`` is the body -> world rotation, either a unit
quaternion ``(w, x, y, z)`` (Hamilton, scalar first) or a 3 x 3 matrix;
angular velocity and moments are in the body frame.  Data in NED / FRD:
:mod:`psta.geometry.frames`.  Units: SI (m, s, kg, N, rad).

The controller is compiled when it is built (no stall at the first call),
in 64-bit, inside ``jax.enable_x64`` only: the host program's JAX settings
are left alone (:mod:`psta._jax`).  Its gains default to the vehicle's
design point (:mod:`psta.controllers.design`); keyword gains override them in
the controller's own schema (``psta list``; errors name the field).

Importing this module and building a :class:`Vehicle` import no JAX (a
vehicle's numbers are NumPy); building a controller traces it with JAX, unless
its native step was built before from the same inputs (:func:`_prebuilt_key`):
then the cached library is loaded and JAX is not imported at all.
"""

from __future__ import annotations

import hashlib
import json
from typing import NamedTuple

import numpy as np

from psta import _native
from psta.controllers.catalog import controller_names
from psta.core.constants import GRAVITY_M_S2, LATENCY_BUDGET_S
from psta.core.errors import ValidationError, closest
from psta.vehicles.physical import Rotor, physical_numbers
from psta.vehicles.presets import params_of

__all__ = ["Command", "Controller", "Rotor", "Vehicle", "make_controller"]


class Vehicle:
    """A multirotor from its physical parameters (module docstring for frames and units).

    Parameters
    ----------
    mass_kg : float
        Total mass, kg.
    inertia_kgm2 : (3,) or (3, 3) array_like
        Principal moments or the full symmetric positive-definite inertia
        about the centre of mass, body frame, kg m^2.
    rotors : {"quad+", "quadx", "hexa"} or sequence of :class:`Rotor`, optional
        A layout preset (with ``arm_m``, ``kf``, ``km``: "quad+" has rotors on
        +x, +y, -x, -y spinning cw, ccw, cw, ccw; "quadx" the same turned by
        45 deg, the first front-left; "hexa" six at 60 deg steps, alternating)
        or the rotors one by one.  ``None``: a wrench actuator (give
        ``thrust_max_N`` and ``moment_max_Nm``).
    arm_m, kf, km : float, optional
        Arm length (m), thrust coefficient (N/(rad/s)^2) and moment-to-thrust
        ratio (m) of a layout preset.
    rotor_speed_max_rad_s : float, optional
        Largest rotor speed (needed with rotors).
    motor_time_constant_s : float or (float, float)
        First-order motor lag, or (speeding up, slowing down); 0: ideal.
    thrust_max_N, thrust_min_N : float, optional
        Collective thrust clamp (with rotors, the rotors' own limit applies
        when smaller).
    moment_max_Nm : float or (3,), optional
        Moment clamp per body axis.
    drag_Ns_per_m : float
        Linear drag of the rigid-body simulator, N s/m (controllers ignore it).
    gravity_m_s2 : float
    """

    def __init__(self, mass_kg, inertia_kgm2, *, rotors=None, arm_m=None, kf=None, km=None,
                 rotor_speed_max_rad_s=None, motor_time_constant_s=0.0, thrust_max_N=None,
                 thrust_min_N=None, moment_max_Nm=None, drag_Ns_per_m=0.0,
                 gravity_m_s2=GRAVITY_M_S2):
        try:
            numbers, self.rotors = physical_numbers(
                mass_kg, inertia_kgm2, rotors=rotors, arm_m=arm_m, kf=kf, km=km,
                rotor_speed_max_rad_s=rotor_speed_max_rad_s,
                motor_time_constant_s=motor_time_constant_s, thrust_max_N=thrust_max_N,
                thrust_min_N=thrust_min_N, moment_max_Nm=moment_max_Nm,
                drag_Ns_per_m=drag_Ns_per_m, gravity_m_s2=gravity_m_s2)
        except ValidationError as exc:
            raise exc.replace(where="psta.Vehicle") from None
        self._set(numbers, None)

    def _set(self, numbers: dict, params) -> None:
        """Keep the validated numbers (read-only) and the JAX parameters if made already."""
        for a in numbers.values():
            a.flags.writeable = False
        self._numbers, self._params = numbers, params

    @classmethod
    def from_preset(cls, name: str, **overrides) -> Vehicle:
        """A psta preset (``paper``, ``platform``, ``hummingbird``) as a :class:`Vehicle`."""
        from psta.vehicles.presets import preset

        v = cls.__new__(cls)
        v.rotors = ()
        params = preset(name, **overrides)
        v._set({k: np.array(x) for k, x in params._asdict().items()}, params)
        return v

    @property
    def params(self):
        """The vehicle as :class:`~psta.vehicles.quadrotor.QuadParams` of float64 JAX arrays
        (made, and JAX imported, on first use)."""
        if self._params is None:
            self._params = params_of(self._numbers)
        return self._params

    @property
    def allocation(self) -> np.ndarray:
        """``A`` (4 x n) with ``[T, Mx, My, Mz] = A Omega^2`` (identity for a wrench actuator)."""
        return self._numbers["allocation"]

    def rotor_speeds(self, thrust_N, moment_Nm) -> np.ndarray:
        """Rotor speeds (rad/s) for a wrench: ``sqrt(clip(A^+ [T; M], 0, Omega_max^2))``."""
        from psta._jax import x64
        from psta.vehicles.rotors import rotor_speed_command

        vec = np.concatenate([[float(thrust_N)], np.asarray(moment_Nm, float)])
        with x64():
            return np.asarray(rotor_speed_command(self.params.allocation_inv, vec,
                                                  self.params.rotor_speed_max))

    def wrench(self, rotor_speeds_rad_s) -> tuple[float, np.ndarray]:
        """``(thrust N, moment N m)`` the rotors make at ``rotor_speeds_rad_s``."""
        w = self.allocation @ np.square(np.asarray(rotor_speeds_rad_s, float))
        return float(w[0]), w[1:]


class Command(NamedTuple):
    """One control command (body FLU)."""

    thrust_N: float  # noqa: N815  (unit in the name)  collective thrust along body z
    moment_Nm: np.ndarray  # noqa: N815  (3,) body moment
    rotor_speeds_rad_s: np.ndarray  #: (n,) through the vehicle's allocation (empty: wrench)


#: Input slots of the compiled step: p 3, v 3, R 9, w 3, ref p 3, v 3, a 3, j 3, yaw,
#: yaw rate, dt, quaternion 4, 1 if the attitude is the quaternion (else the matrix).
N_IN = 38
_SLOTS = (("position", 0, 3), ("velocity", 3, 6), ("angular_velocity", 15, 18),
          ("ref_position", 18, 21), ("ref_velocity", 21, 24), ("ref_acceleration", 24, 27),
          ("ref_jerk", 27, 30), ("ref_yaw", 30, 31), ("ref_yaw_rate", 31, 32))


def _vec(x, n: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size == 1 and n > 1:
        a = np.full(n, float(a[0]))
    if a.size != n:
        raise ValidationError("step argument", name, np.asarray(x).tolist(), f"{n} numbers")
    return a


def _pack(u: np.ndarray, values: tuple) -> None:
    """Write the step's vector arguments (in :data:`_SLOTS`' order) into their slots of ``u``
    (errors name the argument).

    The fast path is NumPy's slice assignment (a scalar fills the slot); anything
    it refuses is checked by :func:`_vec`, which says what is allowed.
    """
    for (name, i, j), value in zip(_SLOTS, values, strict=True):
        try:
            u[i:j] = value
        except (TypeError, ValueError):
            u[i:j] = _vec(value, j - i, name)


def _pack_attitude(u: np.ndarray, attitude) -> None:
    """Quaternion ``(w, x, y, z)`` into slots 33..36 (flag 37 = 1) or ``R`` into 6..14."""
    a = np.asarray(attitude, dtype=np.float64)
    if a.shape == (4,):
        if not np.dot(a, a) > 0:
            raise ValidationError("step argument", "attitude", a.tolist(), "a unit quaternion "
                                  "(w, x, y, z) or a 3 x 3 rotation matrix")
        u[33:37], u[37] = a, 1.0
    elif a.shape == (3, 3):
        u[6:15], u[37] = a.reshape(-1), 0.0
    else:
        raise ValidationError("step argument", "attitude", f"shape {a.shape}", "a quaternion "
                              "(w, x, y, z) or a 3 x 3 rotation matrix")


class Controller:
    """A compiled, stateful controller for a host loop; built by :func:`make_controller`.

    One call runs the step on one input vector and the flat controller state,
    giving the new state and ``[T, M, Omega]`` (the quaternion's rotation and
    the rotor speeds are computed inside it), so the Python side is a few
    slice assignments.  :attr:`backend` says how the step runs: ``"native"``
    (code translated from the step's JAX functions by :mod:`psta._cgen`,
    state updated in place) or ``"xla"`` (two compiled XLA programs, the
    period a constant or an input).
    """

    def __init__(self, name: str, vehicle: Vehicle, rate_hz: float, latency_s: float,
                 backend: str, gains: dict):
        self.name, self.vehicle = name, vehicle
        try:
            self.rate_hz = float(rate_hz)
        except (TypeError, ValueError):
            self.rate_hz = float("nan")
        if not (self.rate_hz > 0 and np.isfinite(self.rate_hz)):
            raise ValidationError("make_controller", "rate_hz", rate_hz,
                                  "a finite number > 0 (Hz)")
        if backend not in BACKENDS:
            raise ValidationError("make_controller", "backend", backend,
                                  f"one of {list(BACKENDS)}", closest(backend, BACKENDS))
        self.dt = 1.0 / self.rate_hz
        self.latency_s = None if latency_s is None else float(latency_s)  # None: the budget
        self._u = np.zeros(N_IN)
        stem = f"controller-{name}"
        key = None if backend == "xla" else _prebuilt_key(name, vehicle, self.dt,
                                                          self.latency_s, gains)
        record = _native.prebuilt(stem, key)
        if record is not None:  # built before from the same inputs: no JAX at all
            s0 = np.array(record["state"], dtype=np.float64)
            self.gains, self._s0, state = record["gains"], (s0,), s0.copy()
            self.latency_s = record["latency_s"]
            self._native = _native.BoundStep(record["library"], [state, self._u],
                                             [state, np.zeros(record["n_out"])])
        else:
            self._build(name, vehicle, backend, gains)
            if self._native is not None:
                _native.remember(stem, key, {"library": str(self._native.path),
                                             "state": np.concatenate(self._s0).tolist(),
                                             "n_out": int(self._native.outs[1].shape[0]),
                                             "latency_s": self.latency_s,
                                             "gains": self.gains})
        self.backend = "xla" if self._native is None else "native"
        self.reset()

    def _build(self, name: str, vehicle: Vehicle, backend: str, gains: dict) -> None:
        """Trace the step: the native library (translated, or found by its jaxpr) or the
        two XLA programs."""
        from jax.flatten_util import ravel_pytree

        from psta._jax import jax, jnp, join_small, split_small, x64
        from psta.controllers.base import ControllerContext, build_controller
        from psta.controllers.safety import guarded
        from psta.core.types import Measurement, Reference
        from psta.geometry import so3
        from psta.vehicles.rotors import rotor_speed_command

        if self.latency_s is None:
            self.latency_s = LATENCY_BUDGET_S
        with x64():
            ctx = ControllerContext(model=vehicle.params, dt=self.dt, latency_s=self.latency_s)
            inner = build_controller(name, ctx, gains)
            if not inner.jittable:
                raise ValidationError("make_controller", "name", name, "a compiled "
                                      "controller: psta, psmc, psta-obs, geometric, pid, smc")
            self.gains = inner.gains
            ctrl = guarded(inner, ctx)
            s0, unravel = ravel_pytree(ctrl.state)
            self._s0 = split_small(np.asarray(s0))  # small buffers: XLA runs them inline
            params, model = ctrl.params, vehicle.params
            has_rotors = bool(vehicle.rotors)

            def flat(pieces, u, retimed: bool):
                st = unravel(join_small(pieces))
                R = jnp.where(u[37] > 0.5, so3.from_quaternion(u[33:37]), u[6:15].reshape(3, 3))
                meas = Measurement(p=u[0:3], v=u[3:6], R=R, w=u[15:18])
                ref = Reference(p=u[18:21], v=u[21:24], a=u[24:27], j=u[27:30], yaw=u[30],
                                yaw_rate=u[31])
                p = _retime(params, u[32]) if retimed else params
                st, cmd = ctrl.step(p, st, meas, ref)
                vec = jnp.concatenate([jnp.atleast_1d(cmd.thrust), cmd.moment])
                speeds = (rotor_speed_command(model.allocation_inv, vec, model.rotor_speed_max)
                          if has_rotors else jnp.zeros(0))
                return split_small(ravel_pytree(st)[0]), jnp.concatenate([vec, speeds])

            # two programs: the control period as a compile-time constant (periodic calls,
            # about half the cost) and as an input (time-stamped calls off the period)
            u0 = np.zeros(N_IN)
            u0[33] = u0[37] = 1.0
            self._native = _native_step(backend, flat, self._s0, self._u, name)
            if self._native is None:
                self._step = jax.jit(lambda s, u: flat(s, u, False)).lower(self._s0, u0).compile()
                self._step_dt = jax.jit(lambda s, u: flat(s, u, True)).lower(self._s0,
                                                                              u0).compile()

    def reset(self) -> None:
        """Back to the state before the first step."""
        if self._native is not None:
            self._native.ins[0][:] = np.concatenate(self._s0)
        self._state = tuple(piece.copy() for piece in self._s0)
        self._t_prev: float | None = None

    def step(self, position, velocity, attitude, angular_velocity, ref_position,
             ref_velocity=0.0, ref_acceleration=0.0, ref_yaw=0.0, ref_yaw_rate=0.0,
             t=None, ref_jerk=0.0) -> Command:
        """One control step from a measurement and a reference (world ENU, body FLU, SI).

        ``t`` (s), when given, time-stamps the call: the step then integrates
        over the time since the previous call (clipped to [0.25, 4] control
        periods), for loops that do not run exactly periodically.
        """
        u = self._u
        _pack(u, (position, velocity, angular_velocity, ref_position, ref_velocity,
                  ref_acceleration, ref_jerk, ref_yaw, ref_yaw_rate))
        _pack_attitude(u, attitude)
        dt = self.dt
        if t is not None:
            t = float(t)
            if self._t_prev is not None:
                dt = min(max(t - self._t_prev, 0.25 * self.dt), 4.0 * self.dt)
            self._t_prev = t
        u[32] = dt
        if self._native is not None:
            self._native()
            out = self._native.outs[1].copy()
        else:
            from psta._jax import x64

            step = self._step if abs(dt - self.dt) <= 1e-9 * self.dt else self._step_dt
            with x64():
                self._state, out = step(self._state, u)
            out = np.asarray(out)
        return Command(thrust_N=float(out[0]), moment_Nm=out[1:4], rotor_speeds_rad_s=out[4:])


BACKENDS = ("auto", "native", "xla")


def _native_step(backend: str, flat, s0_pieces, u: np.ndarray, name: str):
    """The step as native code (:mod:`psta._cgen`) bound to ``u``, or None for XLA's.

    The native function is the time-stamped program (the period an input), so
    one translation serves periodic and jittered calls alike.
    """
    if backend == "xla":
        return None
    from psta import _cgen
    from psta._jax import jax, join_small, split_small

    s0 = np.concatenate(s0_pieces)

    def whole(s, u):
        st, out = flat(split_small(s), u, True)
        return join_small(st), out

    n_out = jax.eval_shape(whole, s0, u)[1].shape[0]
    state = s0.copy()
    try:
        return _cgen.NativeStep(whole, [state, u], [state, np.zeros(n_out)],
                                stem=f"controller-{name}")
    except (_cgen.TranslationError, _cgen.BuildError, OSError) as exc:
        if backend == "native":
            raise ValueError(f"make_controller backend 'native': unavailable ({exc})") from None
        _native.warn_once(f"psta: native controller steps are unavailable ({exc}); XLA "
                          "programs run instead (same results, about 20 us more per call)")
        return None


def _retime(params, dt):
    """``params`` with every control period (fields ``dt`` of controllers, ``h`` of laws) set
    to ``dt``: one step over the time since the previous call."""
    if hasattr(params, "_fields"):
        vals = {}
        for f in params._fields:
            v = getattr(params, f)
            vals[f] = dt if f in ("dt", "h") else _retime(v, dt)
        return type(params)(**vals)
    return params


def _prebuilt_key(name: str, vehicle: Vehicle, dt: float, latency_s: float | None,
                  gains: dict) -> str | None:
    """The native step's cache key from everything it is made of, before anything is traced:
    the controller's name, period, latency (None: the design's budget, a value in psta's
    files) and gain overrides, the vehicle's numbers, the
    input layout and :func:`psta._native.source_key` (psta's own files, the versions of
    Python, NumPy, JAX and the compiler); None for gains that are not plain data.

    A change to any of these changes the key; one found (:func:`psta._native.prebuilt`)
    gives the library its jaxpr was translated into, with the initial state and the
    resolved gains, so a controller built before is bound without importing JAX.  Not in
    the key: a host program's own JAX options (psta traces inside ``jax.enable_x64``; an
    option that changed a jaxpr would need a new cache, ``$PSTA_NATIVE_CACHE``).
    """
    try:
        overrides = json.dumps(gains, sort_keys=True, allow_nan=True, default=_native.json_plain)
    except (TypeError, ValueError):
        return None
    h = hashlib.sha256("\0".join([name, repr(dt), repr(latency_s), overrides,
                                   repr(bool(vehicle.rotors)), str(N_IN),
                                   _native.source_key()]).encode())
    for field in sorted(vehicle._numbers):
        a = np.ascontiguousarray(vehicle._numbers[field], dtype=np.float64)
        h.update(f"\0{field}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:24]


def make_controller(name: str, vehicle: Vehicle, rate_hz: float,
                    latency_s: float | None = None, backend: str = "auto",
                    **gains) -> Controller:
    """A compiled controller for ``vehicle`` at ``rate_hz`` (module docstring).

    ``latency_s`` is the measurement latency the default gains are designed
    to tolerate (:mod:`psta.controllers.design`; None: its ``LATENCY_BUDGET_S``,
    20 ms); ``gains`` override the
    defaults in the controller's schema, e.g. ``position={"K": 30.0}``; what the
    design rule derives from a given gain is derived again from it (the
    cascades' ``H = B/K``, ``F1`` and ``L = K B / 8``) unless given too.
    ``backend``: ``"native"`` runs each step as native code translated from
    the step's own JAX functions (:mod:`psta._cgen`, about 1 µs; needs a C++
    compiler, ``$CXX`` or ``g++``), ``"xla"`` as a compiled XLA program (about
    20 µs), ``"auto"`` (default) native when it can be built, else XLA with a
    warning.  A native step built once is kept in psta's cache
    (``~/.cache/psta/native``) under its inputs (:func:`_prebuilt_key`): building
    it again, in any process, only loads it.
    """
    if not isinstance(vehicle, Vehicle):
        raise ValidationError("make_controller", "vehicle", type(vehicle).__name__,
                              "a psta.Vehicle")
    names = controller_names()
    if not isinstance(name, str) or name not in names:
        raise ValidationError("make_controller", "name", name,
                              f"one of {names} (unknown controller)", closest(name, names))
    return Controller(name, vehicle, rate_hz, latency_s, backend, gains)
