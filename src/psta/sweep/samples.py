"""Distributions of sweep parameters, the seeded draw, and chunking.

A distribution is a TOML table with a ``dist`` key:

``uniform``   ``low``, ``high`` (``low <= high``); ``log = true`` draws
              ``exp(U(ln low, ln high))`` (needs ``low > 0``).
``normal``    ``mean``, ``std > 0``, optional bounds ``low``, ``high``
              (default unbounded): the normal truncated to ``[low, high]``,
              drawn by inverting its CDF (in the lower tail, for precision).
``choice``    ``values`` (1 to 1000 numbers, strings or booleans of one kind),
              optional ``weights`` (non-negative, same length, positive sum).
``integers``  ``low``, ``high``: a uniform integer in ``[low, high]``, ends included.
``index``     ``start + step * i`` for sample ``i`` (distinct seeds per sample).
``fixed``     ``value``: the same value for every sample.

The draw of parameter ``name`` for sample ``i`` uses numpy's PCG64 seeded
with ``SeedSequence(seed, spawn_key=(stream, i, crc32(name)))``: it is a
function of ``(seed, stream, i, name)`` only, so any chunk of samples is
reproducible on any worker, in any order, and adding a parameter leaves the
draws of the others unchanged.
"""

from __future__ import annotations

import math
import statistics
import zlib

import numpy as np

from psta.schema import Field, SchemaError, validate

#: bound of integer values (they are stored as int64 columns)
INT_LIMIT = 2**62
MAX_CHOICES = 1000

DISTRIBUTIONS = {
    "uniform": {"low": Field("float"), "high": Field("float"), "log": Field("bool", False)},
    "normal": {"mean": Field("float"), "std": Field("float", low=0.0, strict=True),
               "low": Field("float", -math.inf, allow_inf=True),
               "high": Field("float", math.inf, allow_inf=True)},
    "choice": {"values": Field("any"), "weights": Field("floats", None, low=0.0, min_size=1)},
    "integers": {"low": Field("int", low=-INT_LIMIT, high=INT_LIMIT),
                 "high": Field("int", low=-INT_LIMIT, high=INT_LIMIT)},
    "index": {"start": Field("int", 0, low=-INT_LIMIT, high=INT_LIMIT),
              "step": Field("int", 1, low=-INT_LIMIT, high=INT_LIMIT)},
    "fixed": {"value": Field("any")},
}


def _is_num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def validate_distribution(data, where: str, name: str) -> dict:
    """Check one distribution table (module docstring); the validated dict.

    Raises :class:`~psta.schema.SchemaError` naming ``name.KEY``.
    """
    if not isinstance(data, dict):
        raise SchemaError(where, name, data, "a table with dist = one of "
                          f"{sorted(DISTRIBUTIONS)}")
    kind = data.get("dist")
    if not isinstance(kind, str) or kind not in DISTRIBUTIONS:
        raise SchemaError(where, f"{name}.dist", kind if "dist" in data else None,
                          f"one of {sorted(DISTRIBUTIONS)}")
    schema = {"dist": Field("str", choices=tuple(DISTRIBUTIONS)), **DISTRIBUTIONS[kind]}
    d = validate(schema, data, where, name + ".")
    if kind in ("uniform", "integers") and d["low"] > d["high"]:
        raise SchemaError(where, f"{name}.high", d["high"], f">= low = {d['low']}")
    if kind == "uniform" and d["log"] and d["low"] <= 0.0:
        raise SchemaError(where, f"{name}.low", d["low"], "> 0 with log = true")
    if kind == "normal":
        if not d["low"] < d["high"]:
            raise SchemaError(where, f"{name}.high", d["high"], f"> low = {d['low']}")
        a, b = ((d["low"] - d["mean"]) / d["std"], (d["high"] - d["mean"]) / d["std"])
        if a > 30.0 or b < -30.0:
            raise SchemaError(where, f"{name}.mean", d["mean"],
                              "within 30 std of the interval [low, high] (the truncated "
                              "normal must have probability mass)")
    if kind == "choice":
        d["values"] = choice_values(d["values"], where, f"{name}.values")
        w = d["weights"]
        if w is not None and (len(w) != len(d["values"]) or not sum(w) > 0.0):
            raise SchemaError(where, f"{name}.weights", w,
                              f"{len(d['values'])} non-negative numbers with a positive sum")
    if kind == "fixed":
        d["value"] = choice_values([d["value"]], where, f"{name}.value")[0]
    return d


def choice_values(values, where: str, name: str) -> list:
    """Validate a list of choices (numbers, strings or booleans of one kind)."""
    ok = isinstance(values, list) and 1 <= len(values) <= MAX_CHOICES
    kinds = set()
    if ok:
        for v in values:
            if isinstance(v, bool):
                kinds.add("bool")
            elif (isinstance(v, int) and abs(v) <= INT_LIMIT) or (
                    isinstance(v, float) and math.isfinite(v)):
                kinds.add("number")
            elif isinstance(v, str) and len(v) <= 200:
                kinds.add("str")
            else:
                ok = False
    if not ok or len(kinds) != 1:
        raise SchemaError(where, name, values, f"1 to {MAX_CHOICES} finite numbers, strings or "
                          "booleans, all of one kind")
    return list(values)


def value_kind(d: dict) -> str:
    """``"float"``, ``"int"``, ``"str"`` or ``"bool"``: the type of the drawn values."""
    kind = d["dist"]
    if kind in ("uniform", "normal"):
        return "float"
    if kind in ("integers", "index"):
        return "int"
    vals = d["values"] if kind == "choice" else [d["value"]]
    if isinstance(vals[0], bool):
        return "bool"
    if isinstance(vals[0], str):
        return "str"
    return "int" if all(isinstance(v, int) for v in vals) else "float"


def support(d: dict, n_samples: int) -> list[tuple[str, object]]:
    """``(key, value)`` pairs whose values bound every draw (for range checks)."""
    kind = d["dist"]
    if kind in ("uniform", "normal", "integers"):
        return [("low", d["low"]), ("high", d["high"])]
    if kind == "index":
        last = d["start"] + d["step"] * max(n_samples - 1, 0)
        return [("start", d["start"]), ("step", last)]
    if kind == "choice":
        return [("values", v) for v in d["values"]]
    return [("value", d["value"])]


def check_support(d: dict, field: Field, where: str, name: str, n_samples: int,
                  integer: bool = False) -> None:
    """Raise a :class:`SchemaError` unless every value ``d`` can draw is allowed by ``field``.

    An infinite bound of a normal is allowed where ``field`` has no bound on that side.
    """
    if integer and value_kind(d) != "int":
        raise SchemaError(where, f"{name}.dist", d["dist"],
                          "an integer distribution (integers, index, or choice/fixed of "
                          "integers)")
    for key, v in support(d, n_samples):
        if isinstance(v, float) and math.isinf(v) and d["dist"] == "normal":
            side = field.low if v < 0 else field.high
            if side is None:
                continue
        if not _is_num(v) or (isinstance(v, int) and abs(v) > INT_LIMIT):
            raise SchemaError(where, f"{name}.{key}", v, field.allowed())
        field.convert(where, f"{name}.{key}", float(v) if field.kind == "float" else v)


def rng_for(seed: int, i: int, name: str, stream: int = 0) -> np.random.Generator:
    """The generator of parameter ``name`` for sample ``i`` (module docstring)."""
    key = (int(stream), int(i), zlib.crc32(name.encode("utf-8")))
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=key)))


def normal_cdf(x: float) -> float:
    """The standard normal CDF, with its relative precision in the lower tail.

    .. math:: \\Phi(x) = \\tfrac12 \\operatorname{erfc}(-x / \\sqrt 2)
    """
    return 0.5 * math.erfc(-x / math.sqrt(2.0))


def normal_quantile(p: float) -> float:
    """:math:`\\Phi^{-1}(p)` (the standard library's, Wichura's AS 241); ``-inf`` / ``+inf``
    at and beyond 0 and 1."""
    if not 0.0 < p < 1.0:
        return -math.inf if p <= 0.0 else math.inf
    return _STANDARD_NORMAL.inv_cdf(p)


_STANDARD_NORMAL = statistics.NormalDist()


def draw_one(d: dict, seed: int, i: int, name: str, stream: int = 0):
    """One value of the validated distribution ``d`` for sample ``i`` (a Python scalar)."""
    kind = d["dist"]
    if kind == "fixed":
        return d["value"]
    if kind == "index":
        return int(d["start"] + d["step"] * i)
    rng = rng_for(seed, i, name, stream)
    if kind == "uniform":
        u = rng.random()
        if d["log"]:
            lo, hi = math.log(d["low"]), math.log(d["high"])
            return float(min(max(math.exp(lo + (hi - lo) * u), d["low"]), d["high"]))
        return float(min(d["low"] + (d["high"] - d["low"]) * u, d["high"]))
    if kind == "normal":
        u = (float(rng.integers(0, 2**53)) + 0.5) / 2.0**53  # in (0, 1): finite quantiles
        a = (d["low"] - d["mean"]) / d["std"]
        b = (d["high"] - d["mean"]) / d["std"]
        flip = a > 0.0  # work in the lower tail, where the CDF keeps its relative precision
        if flip:
            a, b = -b, -a
        z = normal_quantile(normal_cdf(a) + u * (normal_cdf(b) - normal_cdf(a)))
        x = d["mean"] + d["std"] * (-z if flip else z)
        if not math.isfinite(x):
            x = d["mean"]
        return float(min(max(x, d["low"]), d["high"]))
    if kind == "integers":
        return int(rng.integers(d["low"], d["high"], endpoint=True))
    values = d["values"]
    w = d["weights"]
    p = None if w is None else np.asarray(w, float) / float(np.sum(w))
    return values[int(rng.choice(len(values), p=p))]


def draw_sample(params: dict, seed: int, i: int, stream: int = 0) -> dict:
    """``{name: value}`` of sample ``i`` for the validated ``params`` (module docstring)."""
    return {name: draw_one(d, seed, i, name, stream) for name, d in params.items()}


def chunk_bounds(n_samples: int, chunk_size: int, chunk: int) -> tuple[int, int]:
    """Samples ``[lo, hi)`` of chunk ``chunk``."""
    lo = chunk * chunk_size
    return lo, min(lo + chunk_size, n_samples)


def n_chunks(n_samples: int, chunk_size: int) -> int:
    """Number of chunks of ``chunk_size`` samples (the last may be shorter)."""
    return -(-n_samples // chunk_size)
