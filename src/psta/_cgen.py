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
custom derivatives, ``cond``, ``scan`` -- unrolled, or a C++ loop when unrolling would
emit more than :data:`MAX_SCAN_STATEMENTS` statements) are inlined; a ``cond`` on a
run-time index evaluates every branch and selects, which the branch-free step
functions allow.  Equations whose inputs are all known are evaluated at
translation time by JAX itself.  A primitive, dtype or equation parameter
without a rule raises :class:`TranslationError` (naming the source line);
callers then keep the XLA program.

Only JAX's public API: jaxprs from :func:`jax.make_jaxpr`, their types from
:mod:`jax.extend.core`, source lines from :mod:`jax.extend.source_info_util`,
gather modes as :class:`jax.lax.GatherScatterMode`.  Each rule names the
equation parameters it reads; any other parameter is refused unless it never
changes a value (placement, promises, dtype weakness), so a parameter a new
JAX adds falls back to XLA instead of being ignored.  A scan's layout
(constants, carry, xs) is read from the avals, not from its version-specific
parameters.  A library in the cache is keyed by the jaxpr, the translator's
source (:func:`translator_version`), the prelude, JAX's and jaxlib's versions
and the compiler's version and flags (:func:`cache_key`).

Vector mode (:class:`NativeBatch`, batched rollouts): the same rules with every
value a GCC vector of 4 or 8 float64 lanes, one vehicle per lane; comparisons
give lane masks, selects blend, ``sin`` and ``cos`` are inline vector code
(within 3 ulp of the C library's: :func:`psta._cgen_prelude.sincos_constants`), the
other transcendental functions glibc's vector math (libmvec), and a division by a
constant a multiplication by its reciprocal, as XLA's simplifier rewrites it.
Float32 mode (``NativeBatch(precision="float32")``): a step traced without x64,
every value a vector of 8 or 16 float32 lanes (:data:`psta._cgen_prelude.SINGLE`).

Semantics follow XLA's: IEEE float64 without contraction into fused
multiply-adds (``-ffp-contract=off``, as psta's own XLA programs run), NaN
propagating ``max``/``min``, ``argmax`` taking the first NaN or maximum,
reductions in index order, ``integer_pow`` by JAX's own square-and-multiply;
int32, uint32 and int64 as XLA computes them (wrap-around, division by zero,
shifts past the width, saturating conversions: :mod:`psta._cgen_prelude`).
The math library's transcendental functions may round differently from
XLA's in the last place; the tests bound the difference over closed loops.
Subnormal float64 values stay subnormal here, where XLA:CPU flushes them to
zero.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib.metadata
import inspect
import itertools
import math
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
from jax.extend import source_info_util
from jax.extend.core import ClosedJaxpr, Jaxpr, Literal

from psta import _cgen_prelude as prelude
from psta._jax import jax, jnp, x32, x64
from psta._native import BoundStep, BuildError, build_shared, cache_dir, compiler_version

__all__ = ["BuildError", "NativeStep", "TranslationError", "translate"]


class TranslationError(Exception):
    """The jaxpr uses a primitive, dtype or parameter this translator has no rule for."""


#: Most statements one unrolled ``scan`` of two or more iterations may emit; a longer scan
#: becomes a C++ loop (:meth:`_Translator.scan_loop`): the compiler's time grows faster than
#: the function's size (a rigid body's plant sub-steps: docs/results/speed.md).
MAX_SCAN_STATEMENTS = 4_000
#: Most evaluations of one operation on selects among a batch's parameters
#: (:meth:`_Translator.pushed`).
MAX_PUSHED = 4
#: The dependency bit of every local a rolled ``scan`` defines (no input's bit): such a
#: local and what reads it stay in the step (:func:`_hoisted`).
_LOOP_DEP = 1 << 62

_ISA = prelude.ISA
_INT = "i"  #: the kind of every integer dtype in the rule tables (``d``, ``b``: its own)
_TAG_DTYPES = {tag: dtype for dtype, tag in prelude.TAGS.items()}  #: a tag's own dtype

#: The order comparisons' C++ operators.
_ORDER = {"lt": "<", "le": "<=", "gt": ">", "ge": ">="}
#: Elementwise rules, by primitive and operand kind (``d`` float64, ``i`` integers, ``b``
#: bool); ``{s}`` is the integer helpers' dtype tag (:mod:`psta._cgen_prelude`).  A kind
#: without a rule is refused.
_ELEMENTWISE = {
    "neg": {"d": "(-{0})", "i": "i_neg_{s}({0})"},
    "abs": {"d": "m_fabs({0})", "i": "i_abs_{s}({0})"},
    "sign": {"d": "p_sign({0})", "i": "i_sign_{s}({0})"},
    "square": {"d": "({0} * {0})", "i": "i_mul_{s}({0}, {0})"},
    "copy": {"d": "{0}", "i": "{0}", "b": "{0}"},
    "not": {"i": "i_not_{s}({0})", "b": "b_not({0})"},
    **{name: {"d": fmt} for name, fmt in {
        "sqrt": "m_sqrt({0})", "rsqrt": "(1.0 / m_sqrt({0}))", "cbrt": "m_cbrt({0})",
        "exp": "m_exp({0})", "exp2": "m_exp2({0})", "log": "m_log({0})",
        "log1p": "m_log1p({0})", "expm1": "m_expm1({0})", "sin": "m_sin({0})",
        "cos": "m_cos({0})", "tan": "m_tan({0})", "asin": "m_asin({0})",
        "acos": "m_acos({0})", "atan": "m_atan({0})", "sinh": "m_sinh({0})",
        "cosh": "m_cosh({0})", "tanh": "m_tanh({0})", "asinh": "m_asinh({0})",
        "acosh": "m_acosh({0})", "atanh": "m_atanh({0})", "floor": "m_floor({0})",
        "ceil": "m_ceil({0})", "is_finite": "m_isfinite({0})",
        "logistic": "(1.0 / (1.0 + m_exp(-{0})))", "erf": "m_erf({0})",
        "erfc": "m_erfc({0})", "pow": "m_pow({0}, {1})", "atan2": "m_atan2({0}, {1})",
        "nextafter": "m_nextafter({0}, {1})"}.items()},
    **{name: {"d": f"({{0}} {op} {{1}})", "i": f"i_{fn}_{{s}}({{0}}, {{1}})"}
       for name, op, fn in (("add", "+", "add"), ("add_any", "+", "add"),
                            ("sub", "-", "sub"), ("mul", "*", "mul"), ("div", "/", "div"))},
    "rem": {"d": "m_fmod({0}, {1})", "i": "i_rem_{s}({0}, {1})"},
    "max": {"d": "p_max({0}, {1})", "i": "i_max_{s}({0}, {1})", "b": "({0} | {1})"},
    "min": {"d": "p_min({0}, {1})", "i": "i_min_{s}({0}, {1})", "b": "({0} & {1})"},
    **{name: dict.fromkeys("dib", f"({{0}} {op} {{1}})") for name, op in (("eq", "=="),
                                                                           ("ne", "!="))},
    # booleans ordered false < true: a lane mask's true is -1, so they have helpers
    **{name: {**dict.fromkeys("di", f"({{0}} {op} {{1}})"), "b": f"b_{name}({{0}}, {{1}})"}
       for name, op in _ORDER.items()},
    # bitwise on integers, and on booleans too: no short-circuit branch, and a lane mask's
    # -1 / 0 combine the same way in vector mode
    **{name: dict.fromkeys("ib", f"({{0}} {op} {{1}})")
       for name, op in (("and", "&"), ("or", "|"), ("xor", "^"))},
    "shift_left": {"i": "i_shl_{s}({0}, {1})"},
    "shift_right_logical": {"i": "i_srl_{s}({0}, {1})"},
    "shift_right_arithmetic": {"i": "i_sra_{s}({0}, {1})"},
}
#: Reductions, in index order: the binary rule that folds two elements.
_REDUCE = {"reduce_sum": "add", "reduce_prod": "mul", "reduce_max": "max",
           "reduce_min": "min", "reduce_and": "and", "reduce_or": "or", "reduce_xor": "xor"}
#: Primitives that call their one sub-jaxpr: inlined.  Their other parameters steer
#: compilation, sharding or differentiation, none of which changes a value.
_CALLS = frozenset({"pjit", "jit", "closed_call", "core_call", "call", "custom_jvp_call",
                    "custom_vjp_call", "custom_vjp_call_jaxpr", "remat", "checkpoint"})
#: Parameters that never change an equation's values on one CPU device (placement,
#: promises about the indices, dtype weakness, unrolling hints).
_NO_EFFECT = frozenset({"sharding", "out_sharding", "weak_type", "unroll", "linear",
                        "_split_transpose", "indices_are_sorted", "unique_indices",
                        "precision"})
#: Parameters accepted only at these values (a JAX option this translator does not model).
_DEFAULT_ONLY = {"accuracy": None, "out_dtype": None}
#: Where JAX records a scan's layout (0.10: counts; 0.12: trees): read from the avals
#: instead (:func:`_scan_layout`).
_SCAN_LAYOUT = frozenset({"num_consts", "num_carry", "ft_in", "ft_out"})


def _literal(value, dtype) -> str:
    """A C++ literal of ``value`` as ``dtype`` (exact: hexadecimal floating point)."""
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "true" if bool(value) else "false"
    if dtype.kind in "iu":
        v = int(value)
        return "(-9223372036854775807LL - 1)" if v == -2 ** 63 else f"{v}LL"
    v = float(value)
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return f"({v.hex()})" if v < 0 or (v == 0.0 and math.copysign(1.0, v) < 0) else v.hex()


def _parts(jaxpr) -> tuple:
    """``(open jaxpr, its constants)`` of a sub-jaxpr: a ``ClosedJaxpr`` (JAX 0.10), a
    ``Jaxpr`` carrying its constants (0.12, where ``ClosedJaxpr`` is ``Jaxpr``) or an
    open ``Jaxpr`` (no constants)."""
    inner = getattr(jaxpr, "jaxpr", jaxpr)
    consts = list(getattr(jaxpr, "consts", ()) or ())
    return inner, consts


def _sub_jaxprs(params) -> list:
    """The jaxprs among an equation's parameter values (tuples searched), in order."""
    out = []
    for val in params.values():
        for v in val if isinstance(val, tuple) else (val,):
            if isinstance(v, ClosedJaxpr | Jaxpr):
                out.append(v)
    return out


def _scan_layout(eqn, body) -> tuple[int, int]:
    """``(constants, carries)`` of a ``scan`` from the avals alone.

    The body reads ``consts + carry + x`` and returns ``carry + y``; the
    equation reads ``consts + carry + xs`` and returns ``carry + ys``, ``xs``
    and ``ys`` stacked ``length`` deep.  The one split that fits is the scan's
    layout; none or several: :class:`TranslationError`.
    """
    length = eqn.params["length"]
    b_in = [v.aval for v in body.invars]
    b_out = [v.aval for v in body.outvars]
    e_in = [v.aval for v in eqn.invars]
    e_out = [v.aval for v in eqn.outvars]
    same = lambda a, b: a.shape == b.shape and a.dtype == b.dtype  # noqa: E731
    stacked = lambda a, b: a.shape == (length, *b.shape) and a.dtype == b.dtype  # noqa: E731
    fits = []
    for n_carry in range(len(b_out) + 1):
        for n_const in range(len(b_in) - n_carry + 1):
            k = n_const + n_carry
            if (all(same(e, b) for e, b in zip(e_in[:k], b_in[:k], strict=True))
                    and all(stacked(e, b) for e, b in zip(e_in[k:], b_in[k:], strict=True))
                    and all(same(b_out[i], b_in[n_const + i]) and same(e_out[i], b_out[i])
                            for i in range(n_carry))
                    and all(stacked(e, b) for e, b in zip(e_out[n_carry:], b_out[n_carry:],
                                                         strict=True))):
                fits.append((n_const, n_carry))
    if len(fits) != 1:
        raise TranslationError(f"scan: {len(fits)} layouts of constants, carry and xs fit")
    return fits[0]


def _rule_params(rule) -> frozenset:
    """The parameter names a ``p_`` rule reads (``None``: it hands all of them to JAX)."""
    sig = inspect.signature(rule).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.values()):
        return None
    return frozenset(sig) - {"ins", "dtypes", "out_dtype"}


def _check_params(name: str, params, known) -> None:
    """Refuse an equation with a parameter the rule does not read and that may change its
    values: a new JAX parameter then falls back to XLA instead of being ignored."""
    for key, val in params.items():
        if key in known or key in _NO_EFFECT:
            continue
        if key in _DEFAULT_ONLY and val is _DEFAULT_ONLY[key]:
            continue
        raise TranslationError(f"{name}: parameter {key}={val!r} unknown to the translator")


class _Known:
    """An element whose value is known at translation time."""

    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value


class _Translator:
    def __init__(self, vector: bool = False, hoist: bool = False, precision: str = "float64"):
        #: the value type (:data:`psta._cgen_prelude.PRECISIONS`): its dtypes and C++ types
        self.precision = prelude.PRECISIONS[precision]
        #: the integer dtype of computed indices (the widest integer of the precision)
        self.index = self.held(np.int64)
        self.lines: list[str] = []
        self.count = 0
        self.vector = vector  #: one vehicle per lane of ``VD``/``VI`` values, else scalars
        #: per local: its C++ type and the inputs it depends on (bit ``j``: ``in[j]``)
        self.types: dict[str, str] = {}
        self.deps: dict[str, int] = {}
        #: a batch's step (:func:`_hoisted`): operations on selects among values of
        #: ``params`` become selects among the operations (:meth:`pushed`)
        self.hoist = hoist
        self.selects: dict[str, tuple] = {}  #: a boolean select's local: (mask, [false, true])

    def tag(self, dtype) -> str:
        """A dtype's tag in the helpers' names (``d`` the precision's float)."""
        try:
            return self.precision.tags[np.dtype(dtype)]
        except KeyError:
            raise TranslationError(f"dtype {dtype} in {self.precision.name} mode") from None

    def held(self, dtype) -> np.dtype:
        """The dtype a value of ``dtype`` is computed in, the one of its tag: itself, but in
        float32 mode float64 and int64 as float32 and int32."""
        tag = self.tag(dtype)
        return np.dtype(self.precision.name if tag == "d" else _TAG_DTYPES[tag])

    def kind(self, dtype) -> str:
        """``d``, ``i`` or ``b``: a dtype's kind in the rule tables."""
        tag = self.tag(dtype)
        return tag if tag in "db" else _INT

    def scalar(self, dtype) -> str:
        """A dtype's scalar C++ type (tables; every value in scalar mode)."""
        return self.precision.ctypes[self.tag(dtype)]

    def ctype(self, dtype) -> str:
        if not self.vector:
            return self.scalar(dtype)
        return "VD" if self.tag(dtype) == "d" else "VI"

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
        deps = 0
        for ref in _REFS.findall(expr):
            deps |= 1 << int(ref[3:-1]) if ref.startswith("in[") else self.deps.get(ref, 0)
        self.types[name], self.deps[name] = ctype, deps
        self.lines.append(f"  const {ctype} {name} = {expr};")
        return name

    def text(self, elem, dtype) -> str:
        return self.lit(elem.value, dtype) if isinstance(elem, _Known) else elem

    def fmt(self, name: str, dtype) -> str:
        """The elementwise rule of ``name`` for operands of ``dtype``, or refused."""
        fmt = _ELEMENTWISE[name].get(self.kind(dtype))
        if fmt is None:
            raise TranslationError(f"{name} on {np.dtype(dtype)}")
        if name in _ORDER and self.precision is prelude.SINGLE and self.tag(dtype) == "u32":
            return f"((VU){{0}} {_ORDER[name]} (VU){{1}})"  # 32-bit lanes read as unsigned
        return fmt.replace("{s}", self.tag(dtype))

    def elementwise(self, fmt: str, arrays: list[np.ndarray], dtypes, out_dtype) -> np.ndarray:
        arrays = np.broadcast_arrays(*arrays)
        out = np.empty(arrays[0].shape, dtype=object)
        ctype = self.ctype(out_dtype)
        for idx in np.ndindex(out.shape):
            out[idx] = self.pushed(lambda es: fmt.format(*(
                self.text(e, d) for e, d in zip(es, dtypes, strict=True))),
                [a[idx] for a in arrays], ctype)
        return out

    def _leaves(self, elem) -> int | None:
        """How many values a select tree ``elem`` chooses among, if each is known or reads
        only ``params`` (``in[2]``), else None; an element that is no select: 1."""
        if isinstance(elem, _Known):
            return 1
        if elem in self.selects:
            counts = [self._leaves(c) for c in self.selects[elem][1]]
            return None if None in counts else sum(counts)
        return 1 if self.deps.get(elem, 1) & ~(1 << 2) == 0 else None

    def pushed(self, build: Callable, elems: list, ctype: str) -> str:
        """A local of ``build(elems)`` (C++ from the operand elements).

        In a batch's step an operation ``f(select(m, a, b), c)`` whose operands
        are selects among values of ``params`` (a vehicle's time constants picked by a
        run-time condition) and such values is computed as ``select(m, f(a, c),
        f(b, c))``: the same values, the ``f`` of each reading only ``params``, so
        computed once per row (:func:`_hoisted`) -- a blend per step instead of
        ``f``.  At most :data:`MAX_PUSHED` evaluations of ``f``.
        """
        counts = [self._leaves(e) for e in elems] if self.hoist else [None]
        if None in counts or math.prod(counts) > MAX_PUSHED or not any(
                isinstance(e, str) and e in self.selects for e in elems):
            name = self.local(ctype, build(elems))
            if self.hoist and all(isinstance(e, _Known) for e in elems):
                self.deps[name] = 1 << 2  # a pushed case of literals: with the row's values
            return name
        k = next(i for i, e in enumerate(elems) if isinstance(e, str) and e in self.selects)
        mask, cases = self.selects[elems[k]]
        vals = [self.pushed(build, [*elems[:k], c, *elems[k + 1:]], ctype) for c in cases]
        return self.select(ctype, mask, vals)

    def select(self, ctype: str, mask: str, vals: list, dtype=None) -> str:
        """A local choosing ``vals[1]`` where ``mask`` holds, else ``vals[0]`` (elements;
        ``dtype``: of those known)."""
        texts = [self.text(v, dtype) for v in vals]
        name = self.local(ctype, _select_chain([(mask, texts[1]), (None, texts[0])]))
        self.selects[name] = (mask, vals)
        return name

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
        """:meth:`run` on a sub-jaxpr, its constants known (:func:`_parts`)."""
        inner, consts = _parts(closed)
        return self.run(inner, [_known_array(np.asarray(c)) for c in consts], args)

    def equation(self, eqn, ins) -> list[np.ndarray]:
        name, params = eqn.primitive.name, eqn.params
        if name in _CALLS:
            (sub,) = _sub_jaxprs(params)
            return self.run_closed(sub, ins)
        if name == "cond":
            _check_params(name, params, {"branches", "branches_platforms"})
            branches = _sub_jaxprs(params)
            if params.get("branches_platforms") is not None:  # lowered for the CPU alone
                return self.run_closed(branches[_cpu_index(params["branches_platforms"])],
                                       ins[1:])
            return self.cond(branches, ins[0], ins[1:])
        if name == "scan":
            _check_params(name, params, {"jaxpr", "length", "reverse", *_SCAN_LAYOUT})
            return self.scan(eqn, ins)
        if name == "optimization_barrier":
            return list(ins)
        if name == "platform_index":
            _check_params(name, params, {"platforms", "has_default"})
            return [_known_array(np.asarray(_cpu_index(params["platforms"]), np.int32))]
        for v in (*eqn.invars, *eqn.outvars):
            if np.dtype(v.aval.dtype) not in self.precision.tags:
                raise TranslationError(f"{name}: dtype {v.aval.dtype} in "
                                       f"{self.precision.name} mode")
        if all(_all_known(a) for a in ins):  # iota too: no inputs
            return self.evaluate(eqn, ins)
        rule = getattr(self, "p_" + name, None)
        dtypes = [v.aval.dtype for v in eqn.invars]
        out_dtype = eqn.outvars[0].aval.dtype
        if rule is not None:
            known = _rule_params(rule)
            if known is not None:
                _check_params(name, params, known)
            self.primitive = eqn.primitive
            out = rule(ins, dtypes, out_dtype, **{k: v for k, v in params.items()
                                                   if known is None or k in known})
            return out if isinstance(out, list) else [out]
        if name in _ELEMENTWISE:
            _check_params(name, params, ())
            return [self.elementwise(self.fmt(name, dtypes[0]), ins, dtypes, out_dtype)]
        if name in _REDUCE:
            _check_params(name, params, {"axes"})
            return [self.reduce(self.fmt(_REDUCE[name], dtypes[0]), ins[0], dtypes[0],
                                out_dtype, params["axes"])]
        raise TranslationError(f"primitive {name!r}")

    def evaluate(self, eqn, ins) -> list[np.ndarray]:
        """An equation whose inputs are all known, evaluated by JAX at translation time (in
        float32 mode, a float64 or int64 input -- traced with x64 on -- as float32 or int32)."""
        vals = [jnp.asarray(_values(a), dtype=self.held(v.aval.dtype))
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
        for k, var in enumerate(_parts(branches[0])[0].outvars):
            aval = var.aval
            sel = np.empty(aval.shape, dtype=object)
            for i in np.ndindex(aval.shape):
                sel[i] = self.local(self.ctype(aval.dtype), _select_chain(
                    [(f"({idx} <= {self.lit(j, np.int64)})", self.text(r[k][i], aval.dtype))
                     for j, r in enumerate(results)]))
            outs.append(sel)
        return outs

    def scan(self, eqn, ins) -> list[np.ndarray]:
        """``lax.scan`` unrolled: the body once per iteration, the outputs stacked; a C++
        loop instead (:meth:`scan_loop`) when unrolling two or more iterations would emit
        more than :data:`MAX_SCAN_STATEMENTS` statements."""
        (body,) = _sub_jaxprs(eqn.params)
        length, reverse = int(eqn.params["length"]), bool(eqn.params["reverse"])
        num_consts, num_carry = _scan_layout(eqn, _parts(body)[0])
        consts, carry = ins[:num_consts], ins[num_consts:num_consts + num_carry]
        xs = ins[num_consts + num_carry:]
        ys = [None] * length
        first, carry0 = len(self.lines), carry
        for i in range(length):
            j = length - 1 - i if reverse else i
            outs = self.run_closed(body, [*consts, *carry, *(x[j, ...] for x in xs)])
            carry, ys[j] = outs[:num_carry], outs[num_carry:]
            if length > 1 and (len(self.lines) - first) * length > MAX_SCAN_STATEMENTS * (i + 1):
                del self.lines[first:]
                return self.scan_loop(eqn, body, reverse, consts, carry0, xs)
        stacked = [np.stack([y[k] for y in ys]) if length else
                   np.empty((0, *v.aval.shape), dtype=object)
                   for k, v in enumerate(eqn.outvars[num_carry:])]
        return [*carry, *stacked]

    def scan_loop(self, eqn, body, reverse, consts, carry, xs) -> list[np.ndarray]:
        """``lax.scan`` as a C++ ``for`` loop: the same operations in the same order as
        unrolled, the carry in mutable locals, each iteration's ``xs`` and ``ys`` in arrays
        indexed by the loop counter.

        The loop is one entry of ``lines`` (its first line the definition of its length),
        and every local it defines depends on :data:`_LOOP_DEP`, so it stays whole in the
        step (:func:`_hoisted`); the body's statements that read nothing the loop changes
        are emitted before it instead.
        """
        length = int(eqn.params["length"])
        inner = _parts(body)[0]
        n_carry = len(carry)
        deps = _LOOP_DEP
        for a in (*consts, *carry, *xs):
            for e in a.reshape(-1):
                if isinstance(e, str):
                    for ref in _REFS.findall(e):
                        deps |= (1 << int(ref[3:-1]) if ref.startswith("in[")
                                 else self.deps.get(ref, 0))

        def name(ctype: str) -> str:
            out = f"t{self.count}"
            self.count += 1
            self.types[out], self.deps[out] = ctype, deps
            return out

        bound, it = name("int"), name("int")
        head = [f"  const int {bound} = {length};"]
        step = f"({bound} - 1LL - {it})" if reverse else it
        cvars = []
        for c, var in zip(carry, inner.outvars, strict=False):
            ctype, a = self.ctype(var.aval.dtype), np.empty(c.shape, dtype=object)
            for idx in np.ndindex(c.shape):
                a[idx] = name(ctype)
                head.append(f"  {ctype} {a[idx]} = {self.text(c[idx], var.aval.dtype)};")
            cvars.append(a)

        def table(aval, elems=None):
            """An array of ``length`` slices shaped like ``aval``: ``(name, size)``."""
            size, ctype = int(np.prod(aval.shape, dtype=int)), self.ctype(aval.dtype)
            tab = name(ctype)
            init = "" if elems is None else " = {" + ", ".join(
                self.text(e, aval.dtype) for e in elems.reshape(-1)) + "}"
            head.append(f"  {ctype} {tab}[{max(1, length * size)}]{init};")
            return tab, size

        x_tabs = [table(v.aval, x) for x, v in zip(xs, inner.invars[len(consts) + n_carry:],
                                                    strict=True)]
        y_tabs = [table(v.aval) for v in inner.outvars[n_carry:]]
        first = len(self.lines)
        x_at = []
        for (tab, size), v in zip(x_tabs, inner.invars[len(consts) + n_carry:], strict=True):
            at = np.empty(v.aval.shape, dtype=object)
            for n, idx in enumerate(np.ndindex(*v.aval.shape)):
                at[idx] = self.local(self.ctype(v.aval.dtype), f"{tab}[{step} * {size}LL + {n}LL]")
            x_at.append(at)
        outs = self.run_closed(body, [*consts, *cvars, *x_at])
        # every new carry value first, and the ys stored before the carry changes: an
        # output may read another carry's old value (a carry passed through)
        updates = []
        for a, o, v in zip(cvars, outs, inner.outvars, strict=False):
            updates += [(a[idx], self.local(self.ctype(v.aval.dtype),
                                            self.text(o[idx], v.aval.dtype)))
                        for idx in np.ndindex(a.shape)]
        stores = [f"  {tab}[{step} * {size}LL + {n}LL] = {self.text(y[idx], v.aval.dtype)};"
                  for (tab, size), y, v in zip(y_tabs, outs[n_carry:], inner.outvars[n_carry:],
                                               strict=True)
                  for n, idx in enumerate(np.ndindex(*v.aval.shape))]
        body_lines, before = [], []
        for line in self.lines[first:]:
            m = _DEF.match(line)
            fixed = (self.deps[m.group(1)] & _LOOP_DEP) == 0 if m else \
                line.lstrip().startswith("static const")
            (before if fixed else body_lines).append(line)
        del self.lines[first:]
        self.lines += before
        self.lines.append("\n".join([
            *head, f"  for (int {it} = 0; {it} < {bound}; ++{it}) {{", *body_lines,
            *stores, *(f"  {a} = {b};" for a, b in updates), "  }"]))
        stacked = []
        for (tab, _), v in zip(y_tabs, eqn.outvars[n_carry:], strict=True):
            out = np.empty(v.aval.shape, dtype=object)
            for n, idx in enumerate(np.ndindex(*v.aval.shape)):
                out[idx] = self.local(self.ctype(v.aval.dtype), f"{tab}[{n}LL]")
            stacked.append(out)
        return [*cvars, *stacked]

    def reduce(self, fmt, x, dtype, out_dtype, axes) -> np.ndarray:
        axes = tuple(a % x.ndim for a in axes)
        keep = [d for d in range(x.ndim) if d not in axes]
        moved = np.transpose(x, keep + list(axes))
        out_shape = tuple(x.shape[d] for d in keep)
        flat = moved.reshape(int(np.prod(out_shape, dtype=int)), -1)
        if flat.shape[1] == 0:
            raise TranslationError("reduction over no elements")
        out = np.empty(flat.shape[0], dtype=object)
        ctype = self.ctype(out_dtype)
        for r in range(flat.shape[0]):
            acc = self.text(flat[r, 0], dtype)
            for k in range(1, flat.shape[1]):
                acc = self.local(ctype, fmt.format(acc, self.text(flat[r, k], dtype)))
            out[r] = acc if flat.shape[1] != 1 else self.local(ctype, acc)
        return out.reshape(out_shape)

    # -- rules with parameters ------------------------------------------------------------
    def p_div(self, ins, dtypes, out_dtype):
        """``a / b``; in vector mode, by a float ``b`` known at translation time, ``a`` times
        the reciprocal (rounded once, here), as XLA's simplifier rewrites a division by a
        constant -- a multiplication instead of a division about five times slower; a
        reciprocal that is not a normal number keeps the division."""
        fmt = self.fmt("div", dtypes[0])
        if not self.vector or self.kind(out_dtype) != "d":
            return self.elementwise(fmt, ins, dtypes, out_dtype)
        real = self.held(out_dtype).type

        def build(es):
            x, y = es
            with np.errstate(over="ignore", divide="ignore"):  # inf: keeps the division
                inv = float(real(1) / real(y.value)) if isinstance(y, _Known) and y.value != 0 \
                    else 0.0
            if math.isfinite(inv) and abs(inv) >= np.finfo(real).tiny:
                return f"({self.text(x, dtypes[0])} * {self.lit(inv, out_dtype)})"
            return fmt.format(self.text(x, dtypes[0]), self.text(y, dtypes[1]))

        a, b = np.broadcast_arrays(*ins)
        out = np.empty(a.shape, dtype=object)
        for i in np.ndindex(a.shape):
            out[i] = self.pushed(build, [a[i], b[i]], "VD")
        return out

    def p_pow(self, ins, dtypes, out_dtype):
        """``x^y``; for ``y = 1/2`` known at translation time ``sqrt(x)`` (``m_sqrtpow``:
        with ``pow``'s ``(-0)^(1/2) = +0`` and ``(-inf)^(1/2) = +inf``), as XLA's simplifier
        rewrites it for ``x >= 0``: correctly rounded, where the math library's ``pow`` may
        be an ulp off, and in vector mode one instruction instead of a call."""
        fmt = self.fmt("pow", dtypes[0])
        x, y = np.broadcast_arrays(*ins)
        out = np.empty(x.shape, dtype=object)
        for i in np.ndindex(x.shape):
            half = isinstance(y[i], _Known) and y[i].value == 0.5
            out[i] = self.local(self.ctype(out_dtype), f"m_sqrtpow({self.text(x[i], dtypes[0])})"
                                if half else fmt.format(self.text(x[i], dtypes[0]),
                                                        self.text(y[i], dtypes[1])))
        return out

    def p_convert_element_type(self, ins, dtypes, out_dtype, new_dtype):
        fmt = f"cvt_{self.tag(dtypes[0])}_{self.tag(new_dtype)}({{0}})"
        return self.elementwise(fmt, ins, dtypes, new_dtype)

    def p_integer_pow(self, ins, dtypes, out_dtype, y):
        (x,) = ins
        ctype = self.ctype(out_dtype)
        if self.kind(out_dtype) == "b" or (self.kind(out_dtype) == _INT and y < 0):
            raise TranslationError(f"integer_pow of {np.dtype(out_dtype)} to the power {y}")
        mul = self.fmt("mul", out_dtype)
        out = np.empty(x.shape, dtype=object)
        for i in np.ndindex(x.shape):
            base, acc, n = self.text(x[i], dtypes[0]), None, abs(y)
            if n == 0:
                out[i] = _Known(1)
                continue
            while n > 0:  # JAX's own square-and-multiply (lax._integer_pow)
                if n & 1:
                    acc = base if acc is None else self.local(ctype, mul.format(acc, base))
                n >>= 1
                if n > 0:
                    base = self.local(ctype, mul.format(base, base))
            out[i] = self.local(ctype, f"(1.0 / {acc})") if y < 0 else self.local(ctype, acc)
        return out

    def p_select_n(self, ins, dtypes, out_dtype):
        which, *cases = np.broadcast_arrays(*ins)
        ctype = self.ctype(out_dtype)
        out = np.empty(which.shape, dtype=object)
        boolean = np.dtype(dtypes[0]) == np.bool_
        for i in np.ndindex(which.shape):
            w = self.text(which[i], dtypes[0])
            if boolean:  # select_n(p, false_case, true_case)
                out[i] = self.select(ctype, w, [c[i] for c in cases], out_dtype)
                continue
            vals = [self.text(c[i], out_dtype) for c in cases]
            out[i] = self.local(ctype, _select_chain([(f"({w} <= {self.lit(j, dtypes[0])})", v)
                                                      for j, v in enumerate(vals)]))
        return out

    def p_clamp(self, ins, dtypes, out_dtype):
        lo, x, hi = np.broadcast_arrays(*ins)
        out = np.empty(x.shape, dtype=object)
        for i in np.ndindex(x.shape):
            low = self.minmax("max", x[i], lo[i], out_dtype)
            out[i] = self.local(self.ctype(out_dtype), self.minmax("min", low, hi[i], out_dtype))
        return out

    def p_max(self, ins, dtypes, out_dtype):
        return self._minmax_all("max", ins, out_dtype)

    def p_min(self, ins, dtypes, out_dtype):
        return self._minmax_all("min", ins, out_dtype)

    def _minmax_all(self, name, ins, out_dtype):
        a, b = np.broadcast_arrays(*ins)
        out = np.empty(a.shape, dtype=object)
        for i in np.ndindex(a.shape):
            out[i] = self.local(self.ctype(out_dtype), self.minmax(name, a[i], b[i], out_dtype))
        return out

    def minmax(self, name, a, b, dtype) -> str:
        """XLA's ``max``/``min`` of two elements (NaN propagating, ``-0 < +0``) as C++.

        In vector mode, against a float ``c`` known at translation time (not NaN),
        one instruction of the processor instead of three (``min``) or six (``max``):
        ``vmaxpd(c, x)`` returns its second operand ``x`` when either is NaN or both
        are equal, which is XLA's value unless ``x`` and ``c`` are zeros of
        opposite signs; so ``c = +0`` adds ``+0`` to a ``max`` (``-0 + 0 = +0``), and a
        ``min`` against ``-0`` keeps the general rule.
        """
        general = self.fmt(name, dtype).format(self.text(a, dtype), self.text(b, dtype))
        known = [e for e in (a, b) if isinstance(e, _Known)]
        if not self.vector or self.kind(dtype) != "d" or len(known) != 1:
            return general
        c, x = known[0].value, b if known[0] is a else a
        if math.isnan(c) or (name == "min" and c == 0 and math.copysign(1, c) < 0):
            return general
        expr = f"p_v{name}({self.lit(c, dtype)}, {x})"
        if name == "max" and c == 0 and math.copysign(1, c) > 0:
            expr = f"({expr} + bcd(0.0))"
        return expr

    def p_round(self, ins, dtypes, out_dtype, rounding_method):
        if self.kind(out_dtype) != "d":
            raise TranslationError(f"round on {np.dtype(out_dtype)}")
        away = jax.lax.RoundingMethod(int(rounding_method)) == jax.lax.RoundingMethod.AWAY_FROM_ZERO
        fmt = "m_round({0})" if away else "m_nearbyint({0})"
        return self.elementwise(fmt, ins, dtypes, out_dtype)

    def p_reshape(self, ins, dtypes, out_dtype, new_sizes, dimensions=None):
        if dimensions is not None:
            raise TranslationError("reshape with dimensions")
        return ins[0].reshape(new_sizes)

    def p_broadcast_in_dim(self, ins, dtypes, out_dtype, shape, broadcast_dimensions):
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
        info = np.finfo(self.precision.name)
        if (exponent_bits, mantissa_bits) != (info.nexp, info.nmant):
            raise TranslationError(f"reduce_precision below {self.precision.name}")
        return ins[0]

    def clamp_index(self, e: str, dtype, hi: int) -> str:
        """A local: the run-time index ``e`` (of ``dtype``) clamped into ``[0, hi]``."""
        t = self.tag(self.index)
        return self.local(self.ctype(self.index),
                          f"i_min_{t}(i_max_{t}(cvt_{self.tag(dtype)}_{t}({e}), "
                          f"{self.lit(0, self.index)}), {self.lit(hi, self.index)})")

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
                   self.clamp_index(e, d, m)
                   for e, m, d in zip(starts, lims, dtypes[1:], strict=True)]
        out = np.empty(tuple(slice_sizes), dtype=object)
        ctype = self.ctype(out_dtype)
        if _all_known(x):
            table = f"c{self.count}"
            self.count += 1
            vals = ", ".join(_literal(e.value, dtypes[0]) for e in x.reshape(-1))
            self.lines.append(f"  static const {self.scalar(dtypes[0])} {table}[] = {{{vals}}};")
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

    def p_dot_general(self, ins, dtypes, out_dtype, dimension_numbers,
                      preferred_element_type=None):
        lhs, rhs = ins
        if len({self.tag(d) for d in (*dtypes, out_dtype)}) != 1:  # float32 mode: f64 too
            raise TranslationError(f"dot_general of {dtypes[0]} and {dtypes[1]} to {out_dtype}")
        mul, add = self.fmt("mul", out_dtype), self.fmt("add", out_dtype)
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
            terms = [mul.format(self.text(L[b, m, k], dtypes[0]), self.text(R[b, n, k], dtypes[1]))
                     for k in range(K)]
            acc = terms[0] if terms else self.lit(0, out_dtype)
            for term in terms[1:]:
                acc = add.format(acc, term)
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
            best, idx = self.text(row[0], dtypes[0]), self.lit(0, out_dtype)
            for k in range(1, row.shape[0]):
                xk = self.text(row[k], dtypes[0])
                c = self.local(self.ctype(np.bool_), better.format(xk, best))
                best = self.local(self.ctype(dtypes[0]), f"({c} ? {xk} : {best})")
                idx = self.local(self.ctype(out_dtype),
                                 f"({c} ? {self.lit(k, out_dtype)} : {idx})")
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
        marks = self.primitive.bind(
            jnp.arange(operand.size, dtype=jnp.float64).reshape(operand.shape),
            jnp.asarray(_values(indices)),
            -1.0 - jnp.arange(updates.size, dtype=jnp.float64).reshape(updates.shape), **params)
        flat_op, flat_up = operand.reshape(-1), updates.reshape(-1)
        out = np.empty(operand.size, dtype=object)
        for k, m in enumerate(np.asarray(marks).reshape(-1)):
            out[k] = flat_op[int(m)] if m >= 0 else flat_up[int(-1 - m)]
        return out.reshape(operand.shape)

    def p_gather(self, ins, dtypes, out_dtype, dimension_numbers, slice_sizes, mode,
                 fill_value):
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
    modes = jax.lax.GatherScatterMode
    mode = modes.from_any(mode)
    if mode not in (modes.CLIP, modes.PROMISE_IN_BOUNDS, modes.FILL_OR_DROP):
        raise TranslationError(f"gather mode {mode}")
    clip = mode != modes.FILL_OR_DROP  # XLA's own gather clamps a promised index too
    fill = tr.lit(_gather_fill(fill_value, out_dtype), out_dtype)
    out = np.empty(out_shape, dtype=object)
    for o in np.ndindex(*out_shape):
        b = tuple(o[p] for p in batch_pos)
        off = [o[p] for p in offset_dims]
        vec = indices[b]
        starts = [0] * operand.ndim  # per operand dim: int or run-time expression
        for k, d in enumerate(start_map):
            e, lim = vec[k], operand.shape[d] - slice_sizes[d]
            if isinstance(e, _Known):
                starts[d] = int(e.value)
            elif clip:  # clamped into range first, as XLA does: then one valid start matches
                starts[d] = tr.clamp_index(e, dtypes[1], lim)
            else:
                starts[d] = tr.text(e, dtypes[1])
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


def _gather_fill(fill_value, dtype):
    """A gather's value out of bounds (``mode="fill"``): JAX's default when ``None`` -- NaN,
    the most negative signed, the largest unsigned integer, ``True``."""
    if fill_value is not None:
        return fill_value
    dtype = np.dtype(dtype)
    if dtype.kind == "f":
        return np.nan
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        return info.min if dtype.kind == "i" else info.max
    return True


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


#: What a statement reads: locals (``t12``) and inputs (``in[2]``); tables (``c3``) depend on
#: nothing.
_REFS = re.compile(r"\bt\d+\b|\bin\[\d+\]")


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
              lanes: int = 1, closed=None, hoist: bool = False,
              precision: str = "float64") -> str:
    """C++ source of ``extern "C" void symbol(const double* const* in, double* const* out)``.

    ``fn`` takes 1-D float64 arrays shaped like ``example_args`` and returns a
    tuple of 1-D float64 arrays; the C++ function reads every input before it
    writes any output, so an output may share memory with an input (a state
    updated in place).  ``inline``: a ``static inline`` function for a driver
    in the same source (:class:`NativeBatch`).  ``lanes`` 4 or 8: every value is a
    vector of that many float64 lanes (``VD``, GCC vector extensions; ``in`` and
    ``out`` point to arrays of ``VD``), as many independent evaluations at once.
    ``closed``: ``fn``'s jaxpr when the caller has traced it already.
    ``hoist`` (with ``inline``, for :class:`NativeBatch`'s ``fn(carry, k, params)``): the
    statements that read only ``params`` and those that read only ``k`` move out of the
    step (:func:`_hoisted`).  ``precision`` ``"float32"`` (vector mode only): a jaxpr
    traced without x64, its float32 values in ``VD``'s float32 lanes
    (:data:`psta._cgen_prelude.SINGLE`; ``in`` and ``out`` float32 arrays too).
    Raises :class:`TranslationError`.
    """
    if precision != "float64" and lanes == 1:
        raise TranslationError(f"{precision} is translated in vector mode only")
    closed = jax.make_jaxpr(fn)(*example_args) if closed is None else closed
    jaxpr, consts = _parts(closed)
    for v in (*jaxpr.invars, *jaxpr.outvars):
        if np.dtype(v.aval.dtype) != np.dtype(precision) or len(v.aval.shape) != 1:
            raise TranslationError(f"inputs and outputs must be 1-D {precision} arrays")
    vector = lanes > 1
    tr = _Translator(vector, hoist, precision)
    args = []
    for j, v in enumerate(jaxpr.invars):
        a = np.empty(v.aval.shape, dtype=object)
        for i in range(v.aval.shape[0]):
            a[i] = tr.local(tr.ctype(precision), f"in[{j}][{i}]")
        args.append(a)
    outs = tr.run(jaxpr, [_known_array(np.asarray(c)) for c in consts], args)
    writes = [f"  out[{j}][{i}] = {tr.text(o[i], precision)};"
              for j, o in enumerate(outs) for i in range(o.shape[0])]
    value = "VD" if vector else "double"
    if hoist:
        return f"{_prelude(lanes, precision)}\n{_hoisted(tr, writes, symbol, lanes)}"
    body = "\n".join(tr.lines + writes)
    linkage = "static inline" if inline else 'extern "C"'
    return (f"{_prelude(lanes, precision)}\n{linkage} void {symbol}(const {value}* const* in, "
            f"{value}* const* out) {{\n{body}\n}}\n")


#: A local's definition: ``const T tN = ...``; tables (``static const T cN[]``) do not match.
_DEF = re.compile(r"\s*const (?:\w+ )+(t\d+) = ")
_LOCAL = re.compile(r"\bt\d+\b")


def _hoisted(tr: _Translator, writes: list[str], symbol: str, lanes: int) -> str:
    """The step ``fn(carry, k, params)`` as three ``static inline`` functions.

    ``psta_pre(in, pre)`` computes the statements that read only ``params``
    (``in[2]``: a vehicle's mass, inertia, gains), once per run of steps of a
    row, and ``psta_time(in, kt)`` those that read only ``k`` (``in[1]``, the
    same in every lane: the reference, the disturbance's time signals), once per
    step for every row; ``symbol(in, pre, kt, out)``, the step, reads the values
    it needs of both from those buffers (``psta_npre`` and ``psta_ntime`` 8-byte
    slots: a vector's every lane in ``pre``, lane 0 in ``kt``) and computes the
    rest.  The same statements, so the same values bit for bit; statements that
    read no input (literals, tables) go into each function that needs them.
    """
    vector = tr.vector
    pre_bit, time_bit = 1 << 2, 1 << 1
    parts: dict[int, list[str]] = {pre_bit: [], time_bit: [], 0: []}
    for line in tr.lines:
        m = _DEF.match(line)
        deps = tr.deps[m.group(1)] if m else 0
        if deps == 0:
            for part in parts.values():
                part.append(line)
        else:
            parts[deps if deps in (pre_bit, time_bit) else 0].append(line)
    used = set(_LOCAL.findall("\n".join(parts[0] + writes)))

    def exported(bit):
        names = (_DEF.match(line) for line in parts[bit])
        return [m.group(1) for m in names if m and tr.deps[m.group(1)] == bit
                and m.group(1) in used]

    pre, time = exported(pre_bit), exported(time_bit)
    P = tr.precision
    width = lanes * P.bytes // 8 if vector else 1  # 8-byte slots per value in pre
    lane0 = {"VD": P.float_t, "VI": P.int_t}
    reads = [f"  const {tr.types[n]} {n} = p_get<{tr.types[n]}>(pre + {i * width});"
             for i, n in enumerate(pre)]
    if vector:
        reads += [f"  const {tr.types[n]} {n} = {'bcd' if tr.types[n] == 'VD' else 'bci'}("
                  f"p_get<{lane0[tr.types[n]]}>(kt + {i}));" for i, n in enumerate(time)]
    else:
        reads += [f"  const {tr.types[n]} {n} = p_get<{tr.types[n]}>(kt + {i});"
                  for i, n in enumerate(time)]
    value = "VD" if vector else "double"
    return (f"static constexpr long long psta_npre = {len(pre) * width}, "
            f"psta_ntime = {len(time)};\n"
            f"static inline void psta_pre(const {value}* const* in, double* pre) {{\n"
            + "\n".join([*parts[pre_bit], *(f"  p_put(pre + {i * width}, {n});"
                                            for i, n in enumerate(pre))])
            + f"\n}}\nstatic inline void psta_time(const {value}* const* in, double* kt) {{\n"
            + "\n".join([*parts[time_bit], *(f"  p_put(kt + {i}, {n}{'[0]' if vector else ''});"
                                             for i, n in enumerate(time))])
            + f"\n}}\nstatic inline void {symbol}(const {value}* const* in, const double* pre, "
            f"const double* kt, {value}* const* out) {{\n"
            + "\n".join([*reads, *parts[0], *writes]) + "\n}\n")


def _prelude(lanes: int, precision: str = "float64") -> str:
    return prelude.vector_prelude(lanes, precision) if lanes > 1 else prelude.scalar_prelude()


def _source_digest() -> str:
    h = hashlib.sha256()
    for mod in (__file__, prelude.__file__):
        h.update(Path(mod).read_bytes())
    return h.hexdigest()[:16]


#: Read when this module is imported: the source the running translator was loaded from, even
#: if the files change later (a key read then would name an older translator's libraries).
_SOURCE_DIGEST = _source_digest()


def translator_version() -> str:
    """A digest of the translator's own source (this module and its C++ prelude's, as
    imported): any change to a rule gives new cache keys, so no library of an older
    translator is loaded."""
    return _SOURCE_DIGEST


def cache_key(closed, driver: str, flags, lanes: int, precision: str = "float64") -> str:
    """What a translated library depends on: the jaxpr and its constants, the driver, the
    translator (:func:`translator_version`) and its prelude, JAX's and jaxlib's versions,
    and the compiler (its ``--version``) with its flags."""
    versions = [f"{d}=={_version(d)}" for d in ("jax", "jaxlib")]
    h = hashlib.sha256("\n".join([str(closed), driver, translator_version(),
                                  _prelude(lanes, precision),
                                  *versions, compiler_version(), *flags]).encode())
    for c in _parts(closed)[1]:
        c = np.asarray(c)
        h.update(f"{c.dtype}{c.shape}".encode())
        h.update(np.ascontiguousarray(c).tobytes())
    return h.hexdigest()[:20]


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - a source tree
        return getattr(jax, "__version__", "?") if dist == "jax" else "?"


def _library(fn: Callable, example_args, stem: str, driver: str = "",
             flags: tuple = (), lanes: int = 1, hoist: bool = False,
             known: str | None = None, precision: str = "float64") -> Path:
    """The compiled library of ``fn``, found by :func:`cache_key` before translating it.

    Tracing takes a fraction of a second; translating a cascade step about
    two seconds: a step traced to the same jaxpr and constants as before
    (the same controller at the same gains) is loaded from the cache.
    ``known``: a digest of everything ``fn`` is made of, from a caller that knows
    it before tracing; with the driver, flags, lanes and compiler it names the
    library without tracing once the library was built (or found) under it.
    ``precision`` ``"float32"``: ``fn`` is traced without x64 (:func:`translate`).
    """
    flags = list(flags or FLAGS)
    named = None
    if known:
        text = "\n".join([known, driver, str(lanes), precision, translator_version(),
                          compiler_version(), *flags])
        named = cache_dir() / f"{stem}-known-{hashlib.sha256(text.encode()).hexdigest()[:20]}.path"
        found = _indexed(named)
        if found is not None:
            return found
    with x64() if precision == "float64" else x32():
        closed = jax.make_jaxpr(fn)(*example_args)
    index = cache_dir() / f"{stem}-jaxpr-{cache_key(closed, driver, flags, lanes, precision)}.path"
    path = _indexed(index)
    if path is None:
        source = translate(fn, example_args, "psta_step", inline=bool(driver), lanes=lanes,
                           closed=closed, hoist=hoist, precision=precision) + driver
        path = build_shared(stem, source, flags)
        _index(index, path)
    if named is not None:
        _index(named, path)
    return path


def _indexed(index: Path) -> Path | None:
    """The library an index file names, when both exist."""
    try:
        path = Path(index.read_text())
    except OSError:
        return None
    return path if path.exists() else None


def _index(index: Path, path: Path) -> None:
    """Name ``path`` in the index file ``index`` (written whole, renamed into place)."""
    try:
        tmp = index.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(str(path))
        os.replace(tmp, index)
    except OSError:  # pragma: no cover - an unwritable cache only costs translation time
        pass


FLAGS = ["-O1", "-std=c++17", "-shared", "-fPIC", "-ffp-contract=off", "-fno-math-errno"]


class NativeStep(BoundStep):
    """``fn`` compiled to native code and bound to fixed NumPy buffers.

    ``ins`` and ``outs`` are float64 vectors shaped like ``fn``'s arguments and
    results; :meth:`__call__` computes ``outs = fn(*ins)`` in place.  An entry
    of ``outs`` may be the same array as one of ``ins``.

    Raises :class:`TranslationError` (a primitive without a rule) or
    :class:`BuildError` (no compiler); callers keep their XLA program.
    """

    def __init__(self, fn: Callable, ins: list[np.ndarray], outs: list[np.ndarray],
                 stem: str = "step"):
        BoundStep.check(ins, outs)  # before tracing
        super().__init__(_library(fn, [np.zeros_like(a) for a in ins], stem), ins, outs)


#: Batches run longer: optimise harder (no effect on results: no contraction, no fast math).
BATCH_FLAGS = ("-O2", "-fno-trapping-math", *FLAGS[1:])
#: Instruction scheduling before register allocation, minding register pressure: fewer spills
#: in a closed loop's step of thousands of statements (no effect on results).  Asked for by
#: the simulation's batch (``NativeBatch(schedule=True)``) only: the compile time grows
#: steeply with thousands of values live at once, as in the translator's test tables.
SCHEDULE_FLAGS = ("-fschedule-insns", "-fsched-pressure")


def batch_flags(lanes: int, precision: str = "float64", schedule: bool = False) -> tuple:
    """The compiler flags of :class:`NativeBatch`'s library: :data:`BATCH_FLAGS`, with
    ``schedule`` :data:`SCHEDULE_FLAGS`, and for ``lanes`` > 1 the vector ISA of ``lanes``
    values of ``precision`` with glibc's vector math."""
    return (*BATCH_FLAGS, *(SCHEDULE_FLAGS if schedule else ()),
            *((*prelude.isa(lanes, precision)[1], "-lmvec") if lanes > 1 else ()))


class NativeBatch:
    """A closed loop's step ``fn(carry, k, params) -> (carry,)`` run natively over a batch.

    :meth:`run` advances each vehicle's row of ``carries`` (``(B, n)``, float64,
    in place) by ``steps`` steps from step index ``k0``, with its row of
    ``params`` (``(B, m)``); vehicles are independent, so shards of rows may
    run in parallel threads (``ctypes`` releases the GIL).  ``lanes`` vehicles
    run in the lanes of one vector (:func:`translate`; default: 8 with AVX-512,
    4 with AVX2, else 1); rows are padded to a multiple of ``lanes``.  ``schedule``: compiled
    with :data:`SCHEDULE_FLAGS` too.  ``precision`` ``"float32"``: ``fn`` traced without x64
    on float32 vectors (:func:`translate`), twice the lanes in the same registers (8
    with AVX2, 16 with AVX-512; ``carries`` and ``params`` stay float64 here, rounded to
    float32 on the way in).  The step is translated in three parts
    (:func:`_hoisted`): the driver computes what reads only ``k`` once per step for every
    row, in chunks of :data:`CHUNK` steps, and what reads only ``params`` once per row and
    chunk.  ``known``: a digest of everything ``fn`` is made of (:func:`_library`).
    """

    def __init__(self, fn: Callable, carry0: np.ndarray, params0: np.ndarray,
                 stem: str = "batch", lanes: int | None = None, schedule: bool = False,
                 known: str | None = None, precision: str = "float64"):
        n, m = carry0.shape[0], params0.shape[0]
        per = 8 // prelude.PRECISIONS[precision].bytes  # lanes per float64 lane
        allowed = (1, *_ISA) if per == 1 else tuple(per * w for w in _ISA)
        self.lanes = per * cpu_lanes() if lanes is None else int(lanes)
        if lanes is None and self.lanes not in allowed:
            raise TranslationError(f"{precision} runs in vector lanes only: this CPU has "
                                   "neither AVX2 and FMA nor AVX-512")
        if self.lanes not in allowed:
            raise ValueError(f"NativeBatch lanes: {lanes!r}; allowed for {precision}: "
                             f"{', '.join(map(str, allowed))}")
        driver = _VECTOR_DRIVER if self.lanes > 1 else _SCALAR_DRIVER
        driver = (driver.replace("NN", str(n)).replace("MM", str(m))
                  .replace("LANES", str(self.lanes)).replace("CHUNK", str(CHUNK)))
        flags = batch_flags(self.lanes, precision, schedule)
        zeros = [np.zeros(k, precision) for k in (n, 1, m)]
        self.path = _library(fn, zeros, stem, driver, flags, lanes=self.lanes, hoist=True,
                             known=known, precision=precision)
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


#: Steps per chunk of the drivers: ``psta_time`` runs for a chunk's steps (a table of
#: ``CHUNK * psta_ntime`` values, a few kB), then every row runs that chunk.
CHUNK = 64

_SCALAR_DRIVER = """
#include <vector>
extern "C" void psta_run(double* carries, const double* params, long long rows,
                         long long steps, long long k0) {
  std::vector<double> kt(CHUNK * psta_ntime + 1), pre(psta_npre + 1);
  for (long long j0 = 0; j0 < steps; j0 += CHUNK) {
    const long long n = steps - j0 < CHUNK ? steps - j0 : CHUNK;
    double k[1];
    const double* tin[3] = {nullptr, k, nullptr};
    for (long long j = 0; j < n; ++j) {
      k[0] = static_cast<double>(k0 + j0 + j);
      psta_time(tin, kt.data() + j * psta_ntime);
    }
    for (long long r = 0; r < rows; ++r) {
      double* c = carries + r * NNLL;
      const double* in[3] = {c, k, params + r * MMLL};
      double* out[1] = {c};
      psta_pre(in, pre.data());
      for (long long j = 0; j < n; ++j) psta_step(in, pre.data(), kt.data() + j * psta_ntime, out);
    }
  }
}
"""

#: ``LANES`` rows at a time, transposed into lanes (``rows`` a multiple of ``LANES``).
_VECTOR_DRIVER = """
#include <vector>
extern "C" void psta_run(double* carries, const double* params, long long rows,
                         long long steps, long long k0) {
  std::vector<double> kt(CHUNK * psta_ntime + 1), pre(psta_npre + 1);
  for (long long j0 = 0; j0 < steps; j0 += CHUNK) {
    const long long n = steps - j0 < CHUNK ? steps - j0 : CHUNK;
    VD k[1];
    const VD* tin[3] = {nullptr, k, nullptr};
    for (long long j = 0; j < n; ++j) {
      k[0] = bcd(static_cast<double>(k0 + j0 + j));
      psta_time(tin, kt.data() + j * psta_ntime);
    }
    for (long long r = 0; r < rows; r += LANES) {
      VD c[NN + 1], p[MM + 1];
      for (long long i = 0; i < NN; ++i)
        for (int l = 0; l < LANES; ++l) c[i][l] = carries[(r + l) * NN + i];
      for (long long i = 0; i < MM; ++i)
        for (int l = 0; l < LANES; ++l) p[i][l] = params[(r + l) * MM + i];
      const VD* in[3] = {c, k, p};
      VD* out[1] = {c};
      psta_pre(in, pre.data());
      for (long long j = 0; j < n; ++j) psta_step(in, pre.data(), kt.data() + j * psta_ntime, out);
      for (long long i = 0; i < NN; ++i)
        for (int l = 0; l < LANES; ++l) carries[(r + l) * NN + i] = c[i][l];
    }
  }
}
"""


def cpu_lanes() -> int:
    """float64 lanes of this CPU's widest vectors that glibc's vector math serves: 8 with
    AVX-512, 4 with AVX2 and FMA, else 1 (Linux ``/proc/cpuinfo``).

    ``PSTA_NATIVE_LANES`` asks for a narrower width (1, 4 or 8, at most the CPU's: wider
    code would stop the process on an illegal instruction); another value is a
    ``ValueError`` naming those allowed here.
    """
    detected = _detected_lanes()
    forced = os.environ.get("PSTA_NATIVE_LANES", "").strip()
    if not forced:
        return detected
    allowed = [n for n in (1, *sorted(prelude.ISA)) if n <= detected]
    if forced not in {str(n) for n in allowed}:
        raise ValueError(f"PSTA_NATIVE_LANES={forced!r}; allowed: "
                         f"{', '.join(map(str, allowed))} (this CPU's float64 vectors have "
                         f"{detected} lanes)")
    return int(forced)


@functools.cache  # the CPU does not change under a process
def _detected_lanes() -> int:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            flags = f.read(1 << 16)
    except OSError:
        return 1
    return 8 if " avx512f" in flags else 4 if " avx2" in flags and " fma" in flags else 1
