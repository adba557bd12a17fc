"""MuJoCo's steps inside compiled programs: one control period as an XLA FFI call.

:class:`~psta.vehicles.manipulator.ManipulatorPlant` steps MuJoCo from
Python (:meth:`~psta.vehicles.manipulator.ManipulatorPlant.advance`), so a
closed loop on it pays a compiled call and Python glue every period.  This
module compiles ``native/mujoco_period.cc`` -- the same period: state in,
each MuJoCo step's actuator controls and the base's external wrench, then
``mj_step`` -- into a small shared library with the host's C++ compiler
(:func:`psta._native.build_shared`: ``$CXX``, about 2 s, once per source and
library versions), registers
it with JAX as the custom call ``psta_mujoco_period`` and exposes it as
:func:`period`, a JAX function that a ``lax.scan`` can call like any other.
The whole loop -- reference, controller, motor lag, MuJoCo -- is then one
compiled program (:func:`psta.sim.runner.rollout`).

:func:`available` says whether the library could be built and loaded (and if
not, why); callers fall back to the Python loop.
"""

from __future__ import annotations

import ctypes
import functools
import warnings
from pathlib import Path

import numpy as np

from psta._jax import jax, jnp
from psta._native import BuildError, build_shared

TARGET = "psta_mujoco_period"
SOURCE = Path(__file__).with_name("native") / "mujoco_period.cc"


def _build() -> Path:
    """The compiled library for this source, compiler and library versions (built if missing)."""
    import jaxlib
    import mujoco

    mj_dir = Path(mujoco.__file__).parent
    libs = sorted(mj_dir.glob("libmujoco.so*"))
    if not libs:
        raise BuildError(f"no libmujoco.so in {mj_dir}")
    flags = ["-O2", "-std=c++17", "-shared", "-fPIC", "-isystem", jax.ffi.include_dir(),
             "-isystem", str(mj_dir / "include"), f"-L{mj_dir}", f"-l:{libs[0].name}",
             f"-Wl,-rpath,{mj_dir}"]
    return build_shared("mujoco_period", SOURCE.read_text(), flags,
                        key=f"{jaxlib.__version__} {mujoco.__version__}")


@functools.cache
def _register() -> str:
    """Build, load and register the custom call; ``""`` on success, else the reason."""
    try:
        lib = ctypes.CDLL(str(_build()))
        jax.ffi.register_ffi_target(TARGET, jax.ffi.pycapsule(lib.PstaMujocoPeriod),
                                    platform="cpu")
    except (OSError, RuntimeError, AttributeError) as exc:
        warnings.warn(f"psta: the compiled MuJoCo loop is unavailable ({exc}); MuJoCo steps "
                      "from Python instead (same results, about 3x slower)", RuntimeWarning,
                      stacklevel=3)
        return str(exc)
    return ""


def available() -> tuple[bool, str]:
    """``(True, "")`` when :func:`period` can run, else ``(False, reason)``."""
    reason = _register()
    return not reason, reason


def handles(model, data, log: np.ndarray | None = None) -> np.ndarray:
    """The ``(4,)`` int64 input naming ``model``, ``data`` and ``log`` (their C addresses).

    ``log`` (optional) is a C-contiguous float64 ``(rows, row size)`` array
    into which :func:`period` copies each period's row.  An input rather than
    a constant, so that plants built alike share one compiled program; all
    three must outlive every call.
    """
    if log is None:
        return np.array([model._address, data._address, 0, 0], dtype=np.int64)
    if log.dtype != np.float64 or log.ndim != 2 or not log.flags.c_contiguous:
        raise ValueError("mujoco_ffi.handles: log must be a C-contiguous float64 2-D array")
    return np.array([model._address, data._address, log.ctypes.data, log.shape[0]],
                    dtype=np.int64)


def period(handle, t, qpos, qvel, thrust, setpoint, wrench, row, k, *, thrust_act,
           setpoint_act, body: int, quat_adr: int, bad_warnings) -> tuple:
    """MuJoCo over one control period, inside a JAX program.

    Parameters
    ----------
    handle : (4,) int64 array
        :func:`handles` of the model, the data it steps and the log.
    t : float
        Time at the period's start, s.
    qpos, qvel : arrays
        State at ``t`` (``(nq,)``, ``(nv,)``).
    thrust : (n, len(thrust_act)) array
        Rotor thrusts, N, for each of the period's ``n`` MuJoCo steps.
    setpoint : (n, len(setpoint_act)) array
        Servo set points, rad, for each step.
    wrench : (n, 6) array
        Force on ``body`` (N, world) and moment (N m, **body** frame) for each
        step; the moment is rotated to world at each step's attitude.
    row : 1-D array
        The period's log row, copied to row ``k`` of the handle's log (if any
        and ``0 <= k < rows``).
    k : int
        Its index.
    thrust_act, setpoint_act : sequences of int
        Actuator ids the thrusts and set points drive.
    body : int
        Body id the wrench acts on (at its centre of mass, ``xfrc_applied``).
    quat_adr : int
        ``qpos`` address of that body's free-joint quaternion.
    bad_warnings : iterable of int
        ``mjtWarning`` values that mark the result as failed (all NaN).

    Returns
    -------
    qpos, qvel : arrays
        State at ``t + n h``.
    """
    if not available()[0]:
        raise RuntimeError(f"psta's MuJoCo custom call is unavailable: {available()[1]}")
    f64 = functools.partial(jnp.asarray, dtype=jnp.float64)
    qpos, qvel = f64(qpos), f64(qvel)
    mask = int(sum(1 << int(w) for w in bad_warnings))
    call = jax.ffi.ffi_call(TARGET, (jax.ShapeDtypeStruct(qpos.shape, jnp.float64),
                                     jax.ShapeDtypeStruct(qvel.shape, jnp.float64)),
                            has_side_effect=True)
    return call(jnp.asarray(handle, dtype=jnp.int64), f64(t), qpos, qvel, f64(thrust),
                f64(setpoint), f64(wrench), f64(row), jnp.asarray(k, dtype=jnp.int64),
                thrust_act=np.asarray(thrust_act, dtype=np.int64),
                setpoint_act=np.asarray(setpoint_act, dtype=np.int64), body=np.int64(body),
                quat_adr=np.int64(quat_adr), bad_warnings=np.int64(mask))
