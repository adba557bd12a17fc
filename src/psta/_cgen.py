"""A JAX step function as straight-line C++: native per-call steps for host loops.

A compiled JAX program called once per control period from Python costs
about 20 µs here, most of it XLA's per-call bookkeeping (one allocation per
constant and per reduction's scratch buffer, about a hundred in a cascade
step), not arithmetic: the same step inside a compiled loop takes 1-2 µs.
For the per-step wrappers (:class:`psta.api.Controller`, the 1-D law wrappers
in :mod:`psta.laws.stateful`) this module translates the step's own jaxpr --
the same JAX functions, so every equation keeps one source -- into one C++
function of scalar statements, compiles it with the host's compiler
(:func:`psta._native.build_shared`, cached) and calls it through ``ctypes``
on NumPy buffers: about 1 µs per call.

Translation.  Every array of the jaxpr is a NumPy object array of its static
shape whose elements are C++ expressions (a local's name or a literal):
shape operations (reshape, broadcast, slice, transpose, concatenate, gather
with indices known at translation time, ...) only rearrange those elements,
and each arithmetic element becomes one ``const`` local.  Sub-jaxprs (``jit``,
custom derivatives, ``cond``, ``scan`` -- unrolled) are inlined; a ``cond`` on a
run-time index evaluates every branch and selects, which the branch-free step
functions allow.  Equations whose inputs are all known are evaluated at
translation time by JAX itself.  A primitive without a rule raises
:class:`TranslationError` (naming the source line); callers then keep the XLA
program.

Vector mode (:class:`NativeBatch`, batched rollouts): the same rules with every
value a GCC vector of 4 or 8 float64 lanes, one vehicle per lane; comparisons
give lane masks, selects blend, and transcendental functions are glibc's
vector math (libmvec).

Semantics follow XLA's: IEEE float64 without contraction into fused
multiply-adds (``-ffp-contract=off``, as psta's own XLA programs run), NaN
propagating ``max``/``min``, ``argmax`` taking the first NaN or maximum,
reductions in index order, ``integer_pow`` by JAX's own square-and-multiply.
The math library's transcendental functions may round differently from
XLA's in the last place; the tests bound the difference over closed loops.
"""

from __future__ import annotations

import ctypes
import hashlib
import itertools
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from jax._src import source_info_util
from jax.extend.core import Literal

from psta._jax import jax, jnp
from psta._native import BuildError, build_shared, cache_dir

__all__ = ["BuildError", "NativeStep", "TranslationError", "translate"]


class TranslationError(Exception):
    """The jaxpr uses a primitive or dtype this translator has no rule for."""


_CTYPE = {np.dtype("float64"): "double", np.dtype("int32"): "long long",
          np.dtype("int64"): "long long", np.dtype("uint32"): "long long",
          np.dtype("bool"): "bool"}

#: One-argument math functions the generated code calls as ``m_NAME``.
_MATH1 = ("fabs", "sqrt", "cbrt", "exp", "exp2", "log", "log1p", "expm1", "sin", "cos", "tan",
          "asin", "acos", "atan", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "floor",
          "ceil", "round", "nearbyint", "erf", "erfc")
_MATH2 = ("pow", "atan2", "fmod", "nextafter")

_PRELUDE = ("#include <cmath>\n#include <cstdint>\nnamespace {\n"
            + "".join(f"inline double m_{f}(double x) {{ return std::{f}(x); }}\n" for f in _MATH1)
            + "".join(f"inline double m_{f}(double x, double y) {{ return std::{f}(x, y); }}\n"
                      for f in _MATH2)
            + r"""inline bool m_isfinite(double x) { return std::isfinite(x); }
inline double p_max(double a, double b) { return (a != a || b != b) ? a + b : (a > b ? a : b); }
inline double p_min(double a, double b) { return (a != a || b != b) ? a + b : (a < b ? a : b); }
inline long long p_max(long long a, long long b) { return a > b ? a : b; }
inline long long p_min(long long a, long long b) { return a < b ? a : b; }
inline double p_sign(double a) { return a > 0.0 ? 1.0 : (a < 0.0 ? -1.0 : a); }
inline long long p_sign(long long a) { return (a > 0) - (a < 0); }
template <class T> inline T m_take(const T* table, long long i) { return table[i]; }
inline double bcd(double x) { return x; }
inline long long bci(long long x) { return x; }
inline bool bcb(bool x) { return x; }
inline double cvt_dd(double x) { return x; }
inline long long cvt_di(double x) { return static_cast<long long>(x); }
inline bool cvt_db(double x) { return x != 0.0; }
inline double cvt_id(long long x) { return static_cast<double>(x); }
inline long long cvt_ii(long long x) { return x; }
inline bool cvt_ib(long long x) { return x != 0; }
inline double cvt_bd(bool x) { return x ? 1.0 : 0.0; }
inline long long cvt_bi(bool x) { return x ? 1 : 0; }
inline bool cvt_bb(bool x) { return x; }
}  // namespace
""")

#: glibc's vector math (libmvec) names, by lanes: AVX2 ("d", 4 float64) and AVX-512 ("e", 8).
_VMATH = ("sin", "cos", "tan", "asin", "acos", "atan", "exp", "exp2", "log", "log1p", "expm1",
          "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "cbrt", "erf", "erfc")
_ISA = {4: ("d", "-mavx2"), 8: ("e", "-mavx512f")}


def _vprelude(lanes: int) -> str:
    """The generated code's helpers over ``VD`` (``lanes`` float64) and ``VI`` (``lanes``
    int64, also the masks of comparisons: -1 true, 0 false), for the vehicle-parallel batch
    loop: libmvec where glibc has the function, else lane by lane."""
    isa = _ISA[lanes][0]
    each = ", ".join(["x"] * lanes)
    take = ", ".join(f"t[i[{k}]]" for k in range(lanes))
    loop = f"VD r; for (int k = 0; k < {lanes}; ++k)"
    return ("#include <cmath>\n#include <cfloat>\n#include <cstdint>\n"
            f"typedef double VD __attribute__((vector_size({8 * lanes})));\n"
            f"typedef long long VI __attribute__((vector_size({8 * lanes})));\n"
            + "".join(f'extern "C" VD _ZGV{isa}N{lanes}v_{f}(VD);\n' for f in _VMATH)
            + f'extern "C" VD _ZGV{isa}N{lanes}vv_pow(VD, VD);\n'
            + f'extern "C" VD _ZGV{isa}N{lanes}vv_atan2(VD, VD);\n'
            + "namespace {\n"
            + "".join(f"inline VD m_{f}(VD x) {{ return _ZGV{isa}N{lanes}v_{f}(x); }}\n"
                      for f in _VMATH)
            + "".join(f"inline VD m_{f}(VD x) {{ {loop} r[k] = std::{f}(x[k]); return r; }}\n"
                      for f in _MATH1 if f not in _VMATH and f != "fabs")
            + f"inline VD m_pow(VD x, VD y) {{ return _ZGV{isa}N{lanes}vv_pow(x, y); }}\n"
            + f"inline VD m_atan2(VD x, VD y) {{ return _ZGV{isa}N{lanes}vv_atan2(x, y); }}\n"
            + "".join(f"inline VD m_{f}(VD x, VD y) {{ {loop} r[k] = std::{f}(x[k], y[k]); "
                      "return r; }\n" for f in ("fmod", "nextafter"))
            + f"inline VD bcd(double x) {{ return VD{{{each}}}; }}\n"
            + f"inline VI bci(long long x) {{ return VI{{{each}}}; }}\n"
            + f"inline VD m_take(const double* t, VI i) {{ return VD{{{take}}}; }}\n"
            + f"inline VI m_take(const long long* t, VI i) {{ return VI{{{take}}}; }}\n"
            + r"""inline VD bcd(VD x) { return x; }
inline VI bci(VI x) { return x; }
inline VI bcb(bool x) { return bci(x ? -1LL : 0LL); }
inline VI bcb(VI x) { return x; }
inline VD m_fabs(VD x) { return (VD)((VI)x & bci(0x7fffffffffffffffLL)); }
inline VI m_isfinite(VD x) { return m_fabs(x) <= bcd(DBL_MAX); }
inline VD p_max(VD a, VD b) { return ((a != a) | (b != b)) ? a + b : (a > b ? a : b); }
inline VD p_min(VD a, VD b) { return ((a != a) | (b != b)) ? a + b : (a < b ? a : b); }
inline VI p_max(VI a, VI b) { return a > b ? a : b; }
inline VI p_min(VI a, VI b) { return a < b ? a : b; }
inline VD p_sign(VD a) { return a > 0.0 ? bcd(1.0) : (a < 0.0 ? bcd(-1.0) : a); }
inline VI p_sign(VI a) { return (a > 0LL ? bci(1) : bci(0)) - (a < 0LL ? bci(1) : bci(0)); }
inline VD cvt_dd(VD x) { return x; }
inline VI cvt_di(VD x) { return __builtin_convertvector(x, VI); }
inline VI cvt_db(VD x) { return x != 0.0; }
inline VD cvt_id(VI x) { return __builtin_convertvector(x, VD); }
inline VI cvt_ii(VI x) { return x; }
inline VI cvt_ib(VI x) { return x != 0LL; }
inline VD cvt_bd(VI x) { return x ? bcd(1.0) : bcd(0.0); }
inline VI cvt_bi(VI x) { return x ? bci(1) : bci(0); }
inline VI cvt_bb(VI x) { return x; }
}  // namespace
""")


_UNARY = {
    "neg": "(-{0})", "abs": "m_fabs({0})", "sqrt": "m_sqrt({0})",
    "rsqrt": "(1.0 / m_sqrt({0}))", "cbrt": "m_cbrt({0})", "exp": "m_exp({0})",
    "exp2": "m_exp2({0})", "log": "m_log({0})", "log1p": "m_log1p({0})",
    "expm1": "m_expm1({0})", "sin": "m_sin({0})", "cos": "m_cos({0})",
    "tan": "m_tan({0})", "asin": "m_asin({0})", "acos": "m_acos({0})",
    "atan": "m_atan({0})", "sinh": "m_sinh({0})", "cosh": "m_cosh({0})",
    "tanh": "m_tanh({0})", "asinh": "m_asinh({0})", "acosh": "m_acosh({0})",
    "atanh": "m_atanh({0})", "floor": "m_floor({0})", "ceil": "m_ceil({0})",
    "is_finite": "m_isfinite({0})", "sign": "p_sign({0})", "square": "({0} * {0})",
    "logistic": "(1.0 / (1.0 + m_exp(-{0})))", "erf": "m_erf({0})",
    "erfc": "m_erfc({0})", "copy": "{0}", "copy_p": "{0}",
}
_BINARY = {
    "add": "({0} + {1})", "add_any": "({0} + {1})", "sub": "({0} - {1})",
    "mul": "({0} * {1})", "div": "({0} / {1})", "pow": "m_pow({0}, {1})",
    "atan2": "m_atan2({0}, {1})", "max": "p_max({0}, {1})", "min": "p_min({0}, {1})",
    "rem": "m_fmod({0}, {1})", "nextafter": "m_nextafter({0}, {1})",
    "eq": "({0} == {1})", "ne": "({0} != {1})", "lt": "({0} < {1})", "le": "({0} <= {1})",
    "gt": "({0} > {1})", "ge": "({0} >= {1})",
    # bitwise on integers, and on booleans too: no short-circuit branch, and a lane mask's
    # -1 / 0 combine the same way in vector mode
    "and": "({0} & {1})", "or": "({0} | {1})", "xor": "({0} ^ {1})",
}
_REDUCE = {"reduce_sum": "({0} + {1})", "reduce_prod": "({0} * {1})",
           "reduce_max": "p_max({0}, {1})", "reduce_min": "p_min({0}, {1})",
           "reduce_and": "({0} & {1})", "reduce_or": "({0} | {1})"}
_INLINE = {"pjit": "jaxpr", "jit": "jaxpr", "closed_call": "call_jaxpr",
           "core_call": "call_jaxpr", "custom_jvp_call": "call_jaxpr",
           "custom_vjp_call": "call_jaxpr", "custom_vjp_call_jaxpr": "fun_jaxpr",
           "remat": "jaxpr", "checkpoint": "jaxpr"}


def _literal(value, dtype) -> str:
    """A C++ literal of ``value`` as ``dtype`` (exact: hexadecimal floating point)."""
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "true" if bool(value) else "false"
    if dtype.kind in "iu":
        return f"{int(value)}LL"
    v = float(value)
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return f"({v.hex()})" if v < 0 or (v == 0.0 and math.copysign(1.0, v) < 0) else v.hex()


class _Known:
    """An element whose value is known at translation time."""

    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value


class _Translator:
    def __init__(self, vector: bool = False):
        self.lines: list[str] = []
        self.count = 0
        self.vector = vector  #: one vehicle per lane of ``VD``/``VI`` values, else scalars

    def ctype(self, dtype) -> str:
        scalar = _ctype(dtype)
        if not self.vector:
            return scalar
        return "VD" if scalar == "double" else "VI"

    def lit(self, value, dtype) -> str:
        """A literal (broadcast to every lane in vector mode)."""
        text = _literal(value, dtype)
        if not self.vector:
            return text
        kind = np.dtype(dtype).kind
        return f"bcb({text})" if kind == "b" else f"bci({text})" if kind in "iu" else \
            f"bcd({text})"

    # -- elements -------------------------------------------------------------------------
    def local(self, ctype: str, expr: str) -> str:
        name = f"t{self.count}"
        self.count += 1
        if self.vector:  # a scalar-valued expression (all literals) becomes a broadcast
            expr = f"{'bcd' if ctype == 'VD' else 'bci'}({expr})"
        self.lines.append(f"  const {ctype} {name} = {expr};")
        return name

    def text(self, elem, dtype) -> str:
        return self.lit(elem.value, dtype) if isinstance(elem, _Known) else elem

    def elementwise(self, fmt: str, arrays: list[np.ndarray], dtypes, out_dtype) -> np.ndarray:
        arrays = np.broadcast_arrays(*arrays)
        out = np.empty(arrays[0].shape, dtype=object)
        ctype = self.ctype(out_dtype)
        for idx in np.ndindex(out.shape):
            args = [self.text(a[idx], d) for a, d in zip(arrays, dtypes, strict=True)]
            out[idx] = self.local(ctype, fmt.format(*args))
        return out

    # -- arrays ---------------------------------------------------------------------------
    def read(self, env, atom) -> np.ndarray:
        if isinstance(atom, Literal):
            return _known_array(np.asarray(atom.val, dtype=atom.aval.dtype))
        return env[atom]

    def run(self, jaxpr, consts, args) -> list[np.ndarray]:
        env = {}
        for var, val in zip(jaxpr.constvars, consts, strict=True):
            env[var] = val
        for var, val in zip(jaxpr.invars, args, strict=True):
            env[var] = val
        for eqn in jaxpr.eqns:
            ins = [self.read(env, v) for v in eqn.invars]
            try:
                outs = self.equation(eqn, ins)
            except TranslationError as exc:
                if " at " not in str(exc):  # name the innermost equation's source line
                    where = source_info_util.summarize(eqn.source_info)
                    raise TranslationError(f"{exc} at {where}") from None
                raise
            for var, val in zip(eqn.outvars, outs, strict=True):
                env[var] = val
        return [self.read(env, v) for v in jaxpr.outvars]

    def run_closed(self, closed, args) -> list[np.ndarray]:
        """:meth:`run` on a closed jaxpr (its constants known), or on an open one."""
        if not hasattr(closed, "jaxpr"):
            return self.run(closed, [], args)
        return self.run(closed.jaxpr, [_known_array(np.asarray(c)) for c in closed.consts],
                        args)

    def equation(self, eqn, ins) -> list[np.ndarray]:
        name, params = eqn.primitive.name, eqn.params
        if name in _INLINE:
            return self.run_closed(params[_INLINE[name]], ins)
        if name == "cond":
            return self.cond(params["branches"], ins[0], ins[1:])
        if name == "scan":
            return self.scan(ins, **params)
        if name == "optimization_barrier":
            return list(ins)
        if name == "platform_index":
            return [_known_array(np.asarray(_cpu_index(params["platforms"]), np.int32))]
        for v in (*eqn.invars, *eqn.outvars):
            if np.dtype(v.aval.dtype) not in _CTYPE:
                raise TranslationError(f"{name}: dtype {v.aval.dtype}")
        if all(_all_known(a) for a in ins):  # iota too: no inputs
            return self.evaluate(eqn, ins)
        rule = getattr(self, "p_" + name, None)
        dtypes = [v.aval.dtype for v in eqn.invars]
        out_dtype = eqn.outvars[0].aval.dtype
        if rule is not None:
            out = rule(ins, dtypes, out_dtype, **params)
            return out if isinstance(out, list) else [out]
        if name in _UNARY:
            return [self.elementwise(_UNARY[name], ins, dtypes, out_dtype)]
        if name in _BINARY:
            return [self.elementwise(_BINARY[name], ins, dtypes, out_dtype)]
        if name in _REDUCE:
            return [self.reduce(_REDUCE[name], ins[0], dtypes[0], out_dtype, params["axes"])]
        raise TranslationError(f"primitive {name!r}")

    def evaluate(self, eqn, ins) -> list[np.ndarray]:
        """An equation whose inputs are all known, evaluated by JAX at translation time."""
        vals = [jnp.asarray(_values(a), dtype=v.aval.dtype)
                for a, v in zip(ins, eqn.invars, strict=True)]
        out = eqn.primitive.bind(*vals, **eqn.params)
        outs = out if eqn.primitive.multiple_results else [out]
        return [_known_array(np.asarray(o)) for o in outs]

    def cond(self, branches, index, operands) -> list[np.ndarray]:
        (idx,) = index.reshape(-1)
        if isinstance(idx, _Known):
            return self.run_closed(branches[int(np.clip(idx.value, 0, len(branches) - 1))],
                                   operands)
        results = [self.run_closed(b, operands) for b in branches]
        outs = []
        for k, aval in enumerate(branches[0].out_avals):
            sel = np.empty(aval.shape, dtype=object)
            for i in np.ndindex(aval.shape):
                sel[i] = self.local(self.ctype(aval.dtype), _select_chain(
                    [(f"({idx} <= {self.lit(j, np.int64)})", self.text(r[k][i], aval.dtype))
                     for j, r in enumerate(results)]))
            outs.append(sel)
        return outs

    def scan(self, ins, jaxpr, num_consts, num_carry, length, reverse, **_):
        """``lax.scan`` unrolled: the body once per iteration, the outputs stacked."""
        consts, carry = ins[:num_consts], ins[num_consts:num_consts + num_carry]
        xs = ins[num_consts + num_carry:]
        ys = [None] * length
        for i in range(length):
            j = length - 1 - i if reverse else i
            outs = self.run_closed(jaxpr, [*consts, *carry, *(x[j] for x in xs)])
            carry, ys[j] = outs[:num_carry], outs[num_carry:]
        stacked = [np.stack([y[k] for y in ys]) if length else np.empty((0,), dtype=object)
                   for k in range(len(jaxpr.out_avals) - num_carry)]
        return [*carry, *stacked]

    def reduce(self, fmt, x, dtype, out_dtype, axes) -> np.ndarray:
        axes = tuple(a % x.ndim for a in axes)
        keep = [d for d in range(x.ndim) if d not in axes]
        moved = np.transpose(x, keep + list(axes))
        out_shape = tuple(x.shape[d] for d in keep)
        flat = moved.reshape(int(np.prod(out_shape, dtype=int)), -1)
        out = np.empty(flat.shape[0], dtype=object)
        ctype = self.ctype(out_dtype)
        for r in range(flat.shape[0]):
            acc = self.text(flat[r, 0], dtype)
            for k in range(1, flat.shape[1]):
                acc = self.local(ctype, fmt.format(acc, self.text(flat[r, k], dtype)))
            out[r] = acc if flat.shape[1] != 1 else self.local(ctype, acc)
        return out.reshape(out_shape)

    # -- rules with parameters ------------------------------------------------------------
    def p_convert_element_type(self, ins, dtypes, out_dtype, new_dtype, **_):
        fmt = f"cvt_{_kind(dtypes[0])}{_kind(new_dtype)}({{0}})"
        return self.elementwise(fmt, ins, dtypes, new_dtype)

    def p_integer_pow(self, ins, dtypes, out_dtype, y):
        (x,) = ins
        ctype = self.ctype(out_dtype)
        out = np.empty(x.shape, dtype=object)
        for i in np.ndindex(x.shape):
            base, acc, n = self.text(x[i], dtypes[0]), None, abs(y)
            if n == 0:
                out[i] = _Known(1)
                continue
            while n > 0:  # JAX's own square-and-multiply (lax._integer_pow)
                if n & 1:
                    acc = base if acc is None else self.local(ctype, f"({acc} * {base})")
                n >>= 1
                if n > 0:
                    base = self.local(ctype, f"({base} * {base})")
            out[i] = self.local(ctype, f"(1.0 / {acc})") if y < 0 else self.local(ctype, acc)
        return out

    def p_select_n(self, ins, dtypes, out_dtype):
        which, *cases = np.broadcast_arrays(*ins)
        ctype = self.ctype(out_dtype)
        out = np.empty(which.shape, dtype=object)
        boolean = np.dtype(dtypes[0]) == np.bool_
        for i in np.ndindex(which.shape):
            w = self.text(which[i], dtypes[0])
            vals = [self.text(c[i], out_dtype) for c in cases]
            if boolean:  # select_n(p, false_case, true_case)
                expr = _select_chain([(w, vals[1]), (None, vals[0])])
            else:
                expr = _select_chain([(f"({w} <= {self.lit(j, dtypes[0])})", v)
                                      for j, v in enumerate(vals)])
            out[i] = self.local(ctype, expr)
        return out

    def p_clamp(self, ins, dtypes, out_dtype):
        lo, x, hi = ins
        return self.elementwise("p_min(p_max({1}, {0}), {2})", [lo, x, hi], dtypes, out_dtype)

    def p_round(self, ins, dtypes, out_dtype, rounding_method):
        fmt = "m_round({0})" if int(rounding_method) == 0 else "m_nearbyint({0})"
        return self.elementwise(fmt, ins, dtypes, out_dtype)

    def p_not(self, ins, dtypes, out_dtype):
        fmt = "(!{0})" if np.dtype(out_dtype) == np.bool_ and not self.vector else "(~{0})"
        return self.elementwise(fmt, ins, dtypes, out_dtype)

    def p_reshape(self, ins, dtypes, out_dtype, new_sizes, dimensions=None, **_):
        if dimensions is not None:
            raise TranslationError("reshape with dimensions")
        return ins[0].reshape(new_sizes)

    def p_broadcast_in_dim(self, ins, dtypes, out_dtype, shape, broadcast_dimensions, **_):
        x = ins[0]
        full = [1] * len(shape)
        for src, dst in enumerate(broadcast_dimensions):
            full[dst] = x.shape[src]
        return np.broadcast_to(x.reshape(full), shape).copy()

    def p_squeeze(self, ins, dtypes, out_dtype, dimensions):
        return np.squeeze(ins[0], axis=tuple(dimensions))

    def p_transpose(self, ins, dtypes, out_dtype, permutation):
        return np.transpose(ins[0], permutation)

    def p_rev(self, ins, dtypes, out_dtype, dimensions):
        return np.flip(ins[0], axis=tuple(dimensions))

    def p_slice(self, ins, dtypes, out_dtype, start_indices, limit_indices, strides):
        strides = strides or (1,) * len(start_indices)
        return ins[0][tuple(slice(a, b, s) for a, b, s in
                            zip(start_indices, limit_indices, strides, strict=True))]

    def p_concatenate(self, ins, dtypes, out_dtype, dimension):
        return np.concatenate(ins, axis=dimension)

    def p_stack(self, ins, dtypes, out_dtype, axis):
        return np.stack(ins, axis=axis)

    def p_split(self, ins, dtypes, out_dtype, sizes, axis):
        return list(np.split(ins[0], np.cumsum(sizes)[:-1], axis=axis))

    def p_reduce_precision(self, ins, dtypes, out_dtype, exponent_bits, mantissa_bits):
        if (exponent_bits, mantissa_bits) != (11, 52):
            raise TranslationError("reduce_precision below float64")
        return ins[0]

    def p_dynamic_slice(self, ins, dtypes, out_dtype, slice_sizes):
        """A slice at starts clamped into range, as XLA does; a run-time start indexes a
        table known at translation time (a static array) or selects among the valid
        starts of a computed operand."""
        x, *starts = ins
        starts = [s.reshape(-1)[0] for s in starts]
        lims = [n - k for n, k in zip(x.shape, slice_sizes, strict=True)]
        if all(isinstance(e, _Known) for e in starts):
            lo = [int(np.clip(e.value, 0, m)) for e, m in zip(starts, lims, strict=True)]
            return x[tuple(slice(a, a + k) for a, k in zip(lo, slice_sizes, strict=True))]
        clamped = [int(np.clip(e.value, 0, m)) if isinstance(e, _Known) else
                   self.local(self.ctype(np.int64),
                              f"p_min(p_max(cvt_{_kind(d)}i({e}), {self.lit(0, np.int64)}), "
                              f"{self.lit(m, np.int64)})")
                   for e, m, d in zip(starts, lims, dtypes[1:], strict=True)]
        out = np.empty(tuple(slice_sizes), dtype=object)
        ctype = self.ctype(out_dtype)
        if _all_known(x):
            table = f"c{self.count}"
            self.count += 1
            vals = ", ".join(_literal(e.value, dtypes[0]) for e in x.reshape(-1))
            self.lines.append(f"  static const {_ctype(dtypes[0])} {table}[] = {{{vals}}};")
            strides = np.cumprod((1, *x.shape[:0:-1]))[::-1]
            for o in np.ndindex(*slice_sizes):
                terms = [f"({c} + {oi}LL) * {st}LL" for c, oi, st in
                         zip(clamped, o, strides, strict=True)]
                out[o] = self.local(ctype, f"m_take({table}, {' + '.join(terms)})")
            return out
        combos = _start_choices(self, clamped, [m + 1 for m in lims])
        if len(combos) > 64:
            raise TranslationError("dynamic_slice of a computed array at many run-time starts")
        for o in np.ndindex(*slice_sizes):
            cases = []
            for test, pos in combos:
                pos = [p + oi for p, oi in zip(pos, o, strict=True)]
                cases.append((test, self.text(x[tuple(pos)], dtypes[0])))
            out[o] = self.local(ctype, _select_chain(cases))
        return out

    def p_dot_general(self, ins, dtypes, out_dtype, dimension_numbers, **_):
        lhs, rhs = ins
        (lc, rc), (lb, rb) = dimension_numbers
        lf = [d for d in range(lhs.ndim) if d not in (*lc, *lb)]
        rf = [d for d in range(rhs.ndim) if d not in (*rc, *rb)]
        size = lambda x, ds: int(np.prod([x.shape[d] for d in ds], dtype=int))  # noqa: E731
        B, M, N, K = size(lhs, lb), size(lhs, lf), size(rhs, rf), size(lhs, lc)
        L = np.transpose(lhs, [*lb, *lf, *lc]).reshape(B, M, K)
        R = np.transpose(rhs, [*rb, *rf, *rc]).reshape(B, N, K)
        ctype = self.ctype(out_dtype)
        out = np.empty((B, M, N), dtype=object)
        for b, m, n in np.ndindex(B, M, N):
            terms = [f"({self.text(L[b, m, k], dtypes[0])} * {self.text(R[b, n, k], dtypes[1])})"
                     for k in range(K)]
            acc = terms[0] if terms else self.lit(0, out_dtype)
            for term in terms[1:]:
                acc = f"({acc} + {term})"
            out[b, m, n] = self.local(ctype, acc)
        shape = ([lhs.shape[d] for d in lb] + [lhs.shape[d] for d in lf]
                 + [rhs.shape[d] for d in rf])
        return out.reshape(shape)

    def _arg(self, ins, dtypes, out_dtype, axes, index_dtype, better):
        (x,) = ins
        (axis,) = axes
        moved = np.moveaxis(x, axis, -1)
        out = np.empty(moved.shape[:-1], dtype=object)
        for i in np.ndindex(out.shape):
            row = moved[i]
            best, idx = self.text(row[0], dtypes[0]), self.lit(0, np.int64)
            for k in range(1, row.shape[0]):
                xk = self.text(row[k], dtypes[0])
                c = self.local(self.ctype(np.bool_), better.format(xk, best))
                best = self.local(self.ctype(dtypes[0]), f"({c} ? {xk} : {best})")
                idx = self.local(self.ctype(np.int64),
                                 f"({c} ? {self.lit(k, np.int64)} : {idx})")
            out[i] = idx if row.shape[0] > 1 else _Known(0)
        return out

    def p_argmax(self, ins, dtypes, out_dtype, axes, index_dtype):
        return self._arg(ins, dtypes, out_dtype, axes, index_dtype,
                         "(({0} > {1}) | (({0} != {0}) & ({1} == {1})))")

    def p_argmin(self, ins, dtypes, out_dtype, axes, index_dtype):
        return self._arg(ins, dtypes, out_dtype, axes, index_dtype,
                         "(({0} < {1}) | (({0} != {0}) & ({1} == {1})))")

    def p_scatter(self, ins, dtypes, out_dtype, **params):
        """``x.at[i].set(v)`` with ``i`` known: where each element comes from, found by
        scattering markers (operand elements ``k >= 0``, updates ``-1 - k``) with JAX."""
        operand, indices, updates = ins
        if not _all_known(indices):
            raise TranslationError("scatter at run-time indices")
        marks = jax.lax.scatter_p.bind(
            jnp.arange(operand.size, dtype=jnp.float64).reshape(operand.shape),
            jnp.asarray(_values(indices)),
            -1.0 - jnp.arange(updates.size, dtype=jnp.float64).reshape(updates.shape), **params)
        flat_op, flat_up = operand.reshape(-1), updates.reshape(-1)
        out = np.empty(operand.size, dtype=object)
        for k, m in enumerate(np.asarray(marks).reshape(-1)):
            out[k] = flat_op[int(m)] if m >= 0 else flat_up[int(-1 - m)]
        return out.reshape(operand.shape)

    def p_gather(self, ins, dtypes, out_dtype, dimension_numbers, slice_sizes, mode,
                 fill_value, **_):
        return _gather(self, ins[0], ins[1], dtypes, out_dtype, dimension_numbers,
                       slice_sizes, mode, fill_value)


def _gather(tr, operand, indices, dtypes, out_dtype, dn, slice_sizes, mode, fill_value):
    """XLA's gather (index vector in the last dimension of ``indices``), element by element.

    A start index known at translation time picks its element directly; one
    known only at run time becomes a chain of selects over the valid starts.
    """
    offset_dims, collapsed = tuple(dn.offset_dims), tuple(dn.collapsed_slice_dims)
    start_map, op_batch = tuple(dn.start_index_map), tuple(dn.operand_batching_dims)
    idx_batch = tuple(dn.start_indices_batching_dims)
    batch_shape = indices.shape[:-1]
    kept = [d for d in range(operand.ndim) if d not in collapsed and d not in op_batch]
    offset_shape = [slice_sizes[d] for d in kept]
    out_rank = len(batch_shape) + len(offset_shape)
    batch_pos = [d for d in range(out_rank) if d not in offset_dims]
    out_shape = [0] * out_rank
    for p, n in zip(batch_pos, batch_shape, strict=True):
        out_shape[p] = n
    for p, n in zip(offset_dims, offset_shape, strict=True):
        out_shape[p] = n
    fill = tr.lit(np.nan if fill_value is None else fill_value, out_dtype)
    clip = "CLIP" in str(mode) or "PROMISE" in str(mode)
    out = np.empty(out_shape, dtype=object)
    for o in np.ndindex(*out_shape):
        b = tuple(o[p] for p in batch_pos)
        off = [o[p] for p in offset_dims]
        vec = indices[b]
        starts = [0] * operand.ndim  # per operand dim: int or run-time expression
        for k, d in enumerate(start_map):
            e = vec[k]
            starts[d] = int(e.value) if isinstance(e, _Known) else tr.text(e, dtypes[1])
        for od, idd in zip(op_batch, idx_batch, strict=True):
            starts[od] = b[idd]
        cases = []
        n_valid = [n - k + 1 for n, k in zip(operand.shape, slice_sizes, strict=True)]
        for test, s in _start_choices(tr, starts, n_valid):
            pos, inb = [], True
            for d in range(operand.ndim):
                lim = operand.shape[d] - slice_sizes[d]
                start = s[d]
                if not 0 <= start <= lim:
                    inb = False
                    start = min(max(start, 0), lim)
                pos.append(start)
            for j, d in enumerate(kept):
                pos[d] += off[j]
            val = tr.text(operand[tuple(pos)], dtypes[0]) if (inb or clip) else fill
            cases.append((test or tr.lit(True, np.bool_), val))
        if not clip:  # a run-time start out of range: the fill value
            cases.append((None, fill))
        out[o] = tr.local(tr.ctype(out_dtype), _select_chain(cases))
    return out


def _start_choices(tr, starts, n_valid) -> list:
    """Every combination of the run-time entries of ``starts`` (C++ expressions; the
    known ones ints) over their ``n_valid`` values: ``[(test, starts with those values)]``,
    ``test`` the C++ condition selecting it (``""`` when nothing is run-time)."""
    dyn = [d for d, s in enumerate(starts) if isinstance(s, str)]
    out = []
    for combo in itertools.product(*(range(n_valid[d]) for d in dyn)):
        chosen = list(starts)
        for d, v in zip(dyn, combo, strict=True):
            chosen[d] = v
        test = " & ".join(f"({starts[d]} == {tr.lit(v, np.int64)})"
                          for d, v in zip(dyn, combo, strict=True))
        out.append((test, chosen))
    return out


def _select_chain(cases) -> str:
    """``(t_1 ? v_1 : (t_2 ? v_2 : ... v_n))`` from ``[(t_1, v_1), ..., (t_n, v_n)]``:
    the last value is the default (its test is not read)."""
    expr = cases[-1][1]
    for test, val in reversed(cases[:-1]):
        expr = f"({test} ? {val} : {expr})"
    return expr


def _kind(dtype) -> str:
    """``d``, ``i`` or ``b``: the conversion helpers' name for a dtype."""
    kind = np.dtype(dtype).kind
    return "b" if kind == "b" else "i" if kind in "iu" else "d"


def _ctype(dtype) -> str:
    try:
        return _CTYPE[np.dtype(dtype)]
    except KeyError:
        raise TranslationError(f"dtype {dtype}") from None


def _cpu_index(platforms) -> int:
    for i, names in enumerate(platforms):
        if names is not None and "cpu" in names:
            return i
    for i, names in enumerate(platforms):
        if names is None:
            return i
    raise TranslationError("platform_index without a CPU branch")


def _known_array(value: np.ndarray) -> np.ndarray:
    out = np.empty(value.shape, dtype=object)
    for i in np.ndindex(value.shape):
        out[i] = _Known(value[i].item())
    return out


def _all_known(a: np.ndarray) -> bool:
    return all(isinstance(e, _Known) for e in a.reshape(-1))


def _values(a: np.ndarray) -> np.ndarray:
    return np.array([e.value for e in a.reshape(-1)]).reshape(a.shape)


def translate(fn: Callable, example_args, symbol: str, inline: bool = False,
              lanes: int = 1, closed=None) -> str:
    """C++ source of ``extern "C" void symbol(const double* const* in, double* const* out)``.

    ``fn`` takes 1-D float64 arrays shaped like ``example_args`` and returns a
    tuple of 1-D float64 arrays; the C++ function reads every input before it
    writes any output, so an output may share memory with an input (a state
    updated in place).  ``inline``: a ``static inline`` function for a driver
    in the same source (:class:`NativeBatch`).  ``lanes`` 4 or 8: every value is a
    vector of that many float64 lanes (``VD``, GCC vector extensions; ``in`` and
    ``out`` point to arrays of ``VD``), as many independent evaluations at once.
    ``closed``: ``fn``'s jaxpr when the caller has traced it already.
    Raises :class:`TranslationError`.
    """
    closed = jax.make_jaxpr(fn)(*example_args) if closed is None else closed
    jaxpr = closed.jaxpr
    for v in (*jaxpr.invars, *jaxpr.outvars):
        if np.dtype(v.aval.dtype) != np.float64 or len(v.aval.shape) != 1:
            raise TranslationError("inputs and outputs must be 1-D float64 arrays")
    vector = lanes > 1
    tr = _Translator(vector)
    args = []
    for j, v in enumerate(jaxpr.invars):
        a = np.empty(v.aval.shape, dtype=object)
        for i in range(v.aval.shape[0]):
            a[i] = tr.local(tr.ctype(np.float64), f"in[{j}][{i}]")
        args.append(a)
    consts = [_known_array(np.asarray(c)) for c in closed.consts]
    outs = tr.run(jaxpr, consts, args)
    writes = [f"  out[{j}][{i}] = {tr.text(o[i], np.float64)};"
              for j, o in enumerate(outs) for i in range(o.shape[0])]
    body = "\n".join(tr.lines + writes)
    linkage = "static inline" if inline else 'extern "C"'
    value = "VD" if vector else "double"
    prelude = _vprelude(lanes) if vector else _PRELUDE
    return (f"{prelude}\n{linkage} void {symbol}(const {value}* const* in, "
            f"{value}* const* out) {{\n{body}\n}}\n")


def _library(fn: Callable, example_args, stem: str, driver: str = "",
             flags: tuple = (), lanes: int = 1) -> Path:
    """The compiled library of ``fn``, found by its jaxpr's hash before translating it.

    Tracing takes a fraction of a second; translating a cascade step about
    two seconds: a step traced to the same jaxpr and constants as before
    (the same controller at the same gains) is loaded from the cache.
    """
    closed = jax.make_jaxpr(fn)(*example_args)
    flags = list(flags or FLAGS)
    h = hashlib.sha256("\n".join([str(closed), driver, os.environ.get("CXX", "g++"),
                                  *flags]).encode())
    for c in closed.consts:
        h.update(np.ascontiguousarray(c).tobytes())
    index = cache_dir() / f"{stem}-jaxpr-{h.hexdigest()[:20]}.path"
    try:
        path = Path(index.read_text())
        if path.exists():
            return path
    except OSError:
        pass
    source = translate(fn, example_args, "psta_step", inline=bool(driver), lanes=lanes,
                       closed=closed) + driver
    path = build_shared(stem, source, flags)
    try:
        tmp = index.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(str(path))
        os.replace(tmp, index)
    except OSError:  # pragma: no cover - an unwritable cache only costs translation time
        pass
    return path


FLAGS = ["-O1", "-std=c++17", "-shared", "-fPIC", "-ffp-contract=off", "-fno-math-errno"]


class NativeStep:
    """``fn`` compiled to native code and bound to fixed NumPy buffers.

    ``ins`` and ``outs`` are float64 vectors shaped like ``fn``'s arguments and
    results; :meth:`__call__` computes ``outs = fn(*ins)`` in place.  An entry
    of ``outs`` may be the same array as one of ``ins``.

    Raises :class:`TranslationError` (a primitive without a rule) or
    :class:`BuildError` (no compiler); callers keep their XLA program.
    """

    def __init__(self, fn: Callable, ins: list[np.ndarray], outs: list[np.ndarray],
                 stem: str = "step"):
        for a in (*ins, *outs):
            if a.dtype != np.float64 or a.ndim != 1 or not a.flags.c_contiguous:
                raise ValueError("NativeStep buffers must be contiguous 1-D float64 arrays")
        self.path = _library(fn, [np.zeros_like(a) for a in ins], stem)
        lib = ctypes.CDLL(str(self.path))
        self._fn = lib.psta_step
        self._fn.restype = None
        self._fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self.ins, self.outs = ins, outs  # keep the buffers alive with the pointers
        self._in = (ctypes.c_void_p * len(ins))(*[a.ctypes.data for a in ins])
        self._out = (ctypes.c_void_p * len(outs))(*[a.ctypes.data for a in outs])
        self._args = (ctypes.addressof(self._in), ctypes.addressof(self._out))

    def __call__(self) -> None:
        self._fn(*self._args)


#: Batches run longer: optimise harder (no effect on results: no contraction, no fast math).
BATCH_FLAGS = ("-O2", "-fno-trapping-math", *FLAGS[1:])


class NativeBatch:
    """A closed loop's step ``fn(carry, k, params) -> (carry,)`` run natively over a batch.

    :meth:`run` advances each vehicle's row of ``carries`` (``(B, n)``, float64,
    in place) by ``steps`` steps from step index ``k0``, with its row of
    ``params`` (``(B, m)``); vehicles are independent, so shards of rows may
    run in parallel threads (``ctypes`` releases the GIL).  ``lanes`` vehicles
    run in the lanes of one vector (:func:`translate`; default: 8 with AVX-512,
    4 with AVX2, else 1); rows are padded to a multiple of ``lanes``.
    """

    def __init__(self, fn: Callable, carry0: np.ndarray, params0: np.ndarray,
                 stem: str = "batch", lanes: int | None = None):
        n, m = carry0.shape[0], params0.shape[0]
        self.lanes = cpu_lanes() if lanes is None else int(lanes)
        if self.lanes not in (1, *_ISA):
            raise ValueError(f"NativeBatch lanes: {lanes!r}; allowed: 1, 4, 8")
        driver = _VECTOR_DRIVER if self.lanes > 1 else _SCALAR_DRIVER
        driver = (driver.replace("NN", str(n)).replace("MM", str(m))
                  .replace("LANES", str(self.lanes)))
        flags = ((*BATCH_FLAGS, _ISA[self.lanes][1], "-lmvec") if self.lanes > 1
                 else BATCH_FLAGS)
        self.path = _library(fn, [np.zeros(n), np.zeros(1), np.zeros(m)], stem, driver,
                             flags, lanes=self.lanes)
        self._run = ctypes.CDLL(str(self.path)).psta_run
        self._run.restype = None
        self._run.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_longlong,
                              ctypes.c_longlong, ctypes.c_longlong]
        self.shape = (n, m)

    def run(self, carries: np.ndarray, params: np.ndarray, steps: int, k0: int = 0) -> None:
        """Advance every row of ``carries`` (C-contiguous ``(B, n)``) in place."""
        if (carries.dtype != np.float64 or not carries.flags.c_contiguous
                or carries.shape[1:] != (self.shape[0],)
                or params.shape != (carries.shape[0], self.shape[1])
                or not params.flags.c_contiguous or params.dtype != np.float64):
            raise ValueError("NativeBatch.run: carries (B, n) and params (B, m), contiguous "
                             "float64")
        rows = carries.shape[0]
        pad = -rows % self.lanes
        if pad:  # whole vectors: repeat the last vehicle, drop it afterwards
            c = np.concatenate([carries, np.repeat(carries[-1:], pad, 0)])
            p = np.ascontiguousarray(np.concatenate([params, np.repeat(params[-1:], pad, 0)]))
            self._run(c.ctypes.data, p.ctypes.data, c.shape[0], int(steps), int(k0))
            carries[:] = c[:rows]
            return
        self._run(carries.ctypes.data, params.ctypes.data, rows, int(steps), int(k0))


_SCALAR_DRIVER = """
extern "C" void psta_run(double* carries, const double* params, long long rows,
                         long long steps, long long k0) {
  for (long long r = 0; r < rows; ++r) {
    double* c = carries + r * NNLL;
    double k[1];
    const double* in[3] = {c, k, params + r * MMLL};
    double* out[1] = {c};
    for (long long j = 0; j < steps; ++j) {
      k[0] = static_cast<double>(k0 + j);
      psta_step(in, out);
    }
  }
}
"""

#: ``LANES`` rows at a time, transposed into lanes (``rows`` a multiple of ``LANES``).
_VECTOR_DRIVER = """
extern "C" void psta_run(double* carries, const double* params, long long rows,
                         long long steps, long long k0) {
  for (long long r = 0; r < rows; r += LANES) {
    VD c[NN + 1], p[MM + 1], k[1];
    for (long long i = 0; i < NN; ++i)
      for (int l = 0; l < LANES; ++l) c[i][l] = carries[(r + l) * NN + i];
    for (long long i = 0; i < MM; ++i)
      for (int l = 0; l < LANES; ++l) p[i][l] = params[(r + l) * MM + i];
    const VD* in[3] = {c, k, p};
    VD* out[1] = {c};
    for (long long j = 0; j < steps; ++j) {
      k[0] = bcd(static_cast<double>(k0 + j));
      psta_step(in, out);
    }
    for (long long i = 0; i < NN; ++i)
      for (int l = 0; l < LANES; ++l) carries[(r + l) * NN + i] = c[i][l];
  }
}
"""


def cpu_lanes() -> int:
    """float64 lanes of this CPU's widest vectors that glibc's vector math serves: 8 with
    AVX-512, 4 with AVX2, else 1 (Linux ``/proc/cpuinfo``; ``PSTA_NATIVE_LANES`` overrides)."""
    forced = os.environ.get("PSTA_NATIVE_LANES")
    if forced:
        return int(forced)
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            flags = f.read(1 << 16)
    except OSError:
        return 1
    return 8 if " avx512f" in flags else 4 if " avx2" in flags else 1
