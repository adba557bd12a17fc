"""Run many small JAX functions as ONE translated C++ function (scalar and vector) and as XLA.

Each case is ``(fn, args)`` with NumPy ``args`` of any dtype the translator
handles; :func:`pack` concatenates every case's arguments into one float64
vector (integer values are exact in float64: the test values stay within
2^53) and builds one function that unpacks them, converts them to their
dtypes, runs every case and returns every result converted to float64, so a
module compiles once.  The arguments are run-time inputs of the translated code
(not constants that JAX would fold at translation time).  Optimisation
barriers around each case, and a run-time zero added to each integer result,
keep XLA:CPU from fusing the harness's conversions with the case's own: fused,
``int32 -> uint32 -> float64`` converts as signed (-1 gives -1.0, where
XLA's unfused program and its semantics give 4294967295.0).
"""

from __future__ import annotations

import ctypes

import numpy as np

from psta import _cgen, _native
from psta._jax import jax, jnp, x32, x64


def pack(cases):
    """``(whole, x, slices)``: ``whole(x) -> (y,)`` runs every case; ``slices[i]`` is where
    case ``i``'s flattened results are in ``y``, with their shapes and dtypes."""
    flat, layout = [], []
    for _, args in cases:
        spec = []
        for a in args:
            a = np.asarray(a)
            spec.append((len(flat), a.shape, a.dtype))
            flat.extend(np.asarray(a, dtype=np.float64).reshape(-1).tolist())
        layout.append(spec)
    x = np.array(flat, dtype=np.float64)

    def run_all(x):
        outs = []
        for (fn, _), spec in zip(cases, layout, strict=True):
            args = [jnp.reshape(x[s:s + int(np.prod(shape, dtype=int))], shape).astype(dt)
                    for s, shape, dt in spec]
            res = fn(*jax.lax.optimization_barrier(args))
            outs.append(jax.lax.optimization_barrier(res if isinstance(res, tuple | list)
                                                     else (res,)))
        return outs

    with x64():
        shapes = jax.eval_shape(run_all, x)
    slices, start = [], 0
    for res in shapes:
        case = []
        for r in res:
            n = int(np.prod(r.shape, dtype=int))
            case.append((start, r.shape, r.dtype))
            start += n
        slices.append(case)

    def whole(x):
        def as_float(r):
            if jnp.issubdtype(r.dtype, jnp.integer):  # + 0 known only at run time
                r = r + (x[0] * 0.0).astype(r.dtype)
            return jnp.reshape(r, (-1,)).astype(jnp.float64)

        pieces = [as_float(r) for res in run_all(x) for r in res]
        return (jnp.concatenate(pieces) if pieces else jnp.zeros(0),)

    return whole, x, slices


def native_scalar(whole, x) -> np.ndarray:
    """``whole(x)`` as scalar native code (:class:`psta._cgen.NativeStep`)."""
    with x64():
        n = jax.eval_shape(whole, x)[0].shape[0]
        out = np.zeros(n)
        _cgen.NativeStep(whole, [x.copy()], [out], stem="test-cgen")()
    return out


def native_lanes(whole, rows: np.ndarray, precision: str = "float64") -> np.ndarray:
    """``whole`` on each row of ``rows`` as vector native code, one row per lane
    (:class:`psta._cgen.NativeBatch`, this CPU's lanes of ``precision``; ``rows`` float64
    arrays, of float32 values for ``"float32"``)."""
    with x64() if precision == "float64" else x32():
        n = jax.eval_shape(whole, jnp.zeros(rows.shape[1], precision))[0].shape[0]
    batch = _cgen.NativeBatch(lambda c, k, p: whole(p), np.zeros(n), rows[0],
                              stem="test-cgen-lanes", precision=precision)
    carries = np.zeros((rows.shape[0], n))
    batch.run(carries, np.ascontiguousarray(rows, np.float64), 1)
    return carries


def native_many(packed, lanes: int = 1, precision: str = "float64") -> list[np.ndarray]:
    """Each ``(whole, x)`` of ``packed`` (``whole(x) -> (y,)``, ``x`` a row of inputs, or with
    ``lanes`` > 1 one row per lane) as native code of ``precision``, all in ONE library: each
    ``whole`` one translated function (:func:`psta._cgen.translate`, the prelude once), built
    with the flags of :class:`psta._cgen.NativeStep` (scalar) or
    :class:`psta._cgen.NativeBatch` (vector).  GCC's time grows faster than a function's
    length and each build starts by parsing the prelude and the C++ headers, so many short
    functions in one build are the cheapest way to compile a long table of cases."""
    dtype = np.dtype(precision)
    prelude = _cgen._prelude(lanes, precision)
    bodies, sizes = [], []
    with x64() if precision == "float64" else x32():
        for i, (whole, x) in enumerate(packed):
            row = np.asarray(x if lanes == 1 else x[0], dtype)
            closed = jax.make_jaxpr(whole)(row)  # traced once: its result's size, translated
            sizes.append(closed.out_avals[0].shape[0])
            source = _cgen.translate(whole, [row], f"psta_case{i}", lanes=lanes,
                                     closed=closed, precision=precision)
            assert source.startswith(prelude)
            bodies.append(source[len(prelude):])
    flags = list(_cgen.FLAGS if lanes == 1 else _cgen.batch_flags(lanes, precision))
    lib = ctypes.CDLL(str(_native.build_shared("test-cgen-many", prelude + "".join(bodies),
                                               flags)))
    results = []
    for i, ((_, x), n) in enumerate(zip(packed, sizes, strict=True)):
        fn = getattr(lib, f"psta_case{i}")
        fn.restype, fn.argtypes = None, [ctypes.c_void_p, ctypes.c_void_p]
        # vector mode: element-major (element i's lanes side by side), 64-byte aligned
        x_in = _aligned(np.asarray(x, dtype).T.reshape(-1))
        y = _aligned(np.zeros(n * lanes, dtype))
        fn((ctypes.c_void_p * 1)(x_in.ctypes.data), (ctypes.c_void_p * 1)(y.ctypes.data))
        results.append((y if lanes == 1 else y.reshape(n, lanes).T).astype(np.float64))
    return results


def _aligned(a: np.ndarray) -> np.ndarray:
    """A 64-byte aligned copy of the vector ``a``."""
    raw = np.empty(a.size + 64 // a.itemsize, a.dtype)
    start = (-raw.ctypes.data % 64) // a.itemsize
    out = raw[start:start + a.size]
    out[:] = a
    return out


def by_rows(fn, *columns: np.ndarray, row: int, precision: str = "float64") -> np.ndarray:
    """``fn`` of ``columns`` (each a multiple of ``row`` long) in vector lanes, ``row``
    arguments of each per lane (:func:`native_lanes`; ``NativeBatch`` pads the rows to whole
    vectors)."""
    rows = np.concatenate([c.reshape(-1, row) for c in columns], 1)
    k = len(columns)
    return native_lanes(lambda x: (fn(*(x[i * row:(i + 1) * row] for i in range(k))),), rows,
                        precision).reshape(-1)


def xla(whole, x) -> np.ndarray:
    with x64():
        return np.asarray(jax.jit(whole)(x)[0])


def unpack(y, case_slices):
    """A case's results from the packed output (float64 values of its dtypes)."""
    return [y[s:s + int(np.prod(shape, dtype=int))].reshape(shape) for s, shape, _ in case_slices]
