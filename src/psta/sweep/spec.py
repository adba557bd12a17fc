"""The sweep and tuning spec files (TOML), validated with :mod:`psta.schema`.

Sweep spec (``psta sweep SPEC.toml``)::

    name = "sweep-small"
    scenario = "paper-circle"          # built-in name or TOML path (relative to this file)
    overrides = ["duration_s=20"]      # --set style, applied to the scenario first
    controllers = ["psta", "smc"]      # every sample runs once per controller
    samples = 64
    seed = 1
    chunk_size = 16                    # samples per Dask task and per Parquet file
    diverged_error_m = 5.0             # window max |p - p_d| beyond which a run "diverged"
    backend = "auto"                   # batch loop: auto (native, else XLA), native or xla

    [[disturbance]]                    # optional terms appended to the scenario's
    kind = "gusts"                     # (same schema as a scenario's [[disturbance]])
    amplitude_N = 4.0
    mean_interval_s = 2.0

    [parameters]                       # PATH = distribution (psta.sweep.samples)
    "vehicle.mass_scale" = { dist = "uniform", low = 0.9, high = 1.1 }
    "disturbance.2.seed" = { dist = "index", start = 100 }
    "controllers.psta.position.K" = { dist = "normal", mean = 25, std = 3, low = 15, high = 35 }

``[parameters]`` may also be nested tables (``[parameters.vehicle.mass_scale]``).
Parameter paths (indices ``N`` count the scenario's terms, then the appended ones):

==========================================  =====  ===========================================
path                                        type   meaning (range)
==========================================  =====  ===========================================
``vehicle.mass_scale``                      float  factor on the true mass (> 0, <= 100); rigid
``vehicle.inertia_scale``                   float  factor on the true inertia J (> 0, <= 100)
``disturbance.N.amplitude_scale``           float  factor on term N's amplitude / value (>= 0)
``disturbance.N.frequency_hz``              float  every axis of sinusoid N, Hz (0..100)
``disturbance.N.phase_offset_rad``          float  added to every phase of sinusoid N, rad
``disturbance.N.time_s``                    float  switch-on time of step N, s (0..duration)
``disturbance.N.seed``                      int    seed of gusts term N (>= 0)
``faults.position_noise_m`` (and            float  sensor noise std dev per axis (the
``velocity_noise_m_s``, ``attitude_noise_``        ``[faults]`` ranges); runs these samples
``rad``, ``rate_noise_rad_s``)                     through ``rollout`` with ``FaultyPlant``
``faults.latency_steps``                    int    measurement delay, control steps (0..1000)
``faults.noise_seed``                       int    the scenario ``seed`` (noise stream)
``initial.position_offset_m.{x,y,z}``       float  added to the initial position, m
``initial.velocity_offset_m_s.{x,y,z}``     float  added to the initial velocity, m/s
``initial.rpy_offset_rad.{roll,pitch,yaw}`` float  added to the initial ZYX angles, rad
``initial.angular_velocity_offset_rad_s.``  float  added to the initial body rates, rad/s
``{x,y,z}``
``controllers.NAME.GAIN.PATH``              any    a gain of controller NAME (its schema)
==========================================  =====  ===========================================

A worker writes a sample's values into the scenario's own fields and builds it again
through the loader (:mod:`psta.experiments.variants`), so a sample the loader refuses (a
vehicle too heavy to hover, a delay beyond the metrics window) is a ``failed`` row whose
error names the scenario's field.

Tuning spec (``psta tune SPEC.toml``)::

    name = "tune-small"                # the Optuna study name
    controller = "psta"
    trials = 8                         # COMPLETE trials the study should reach
    parallel = 2                       # trials in flight (0: the cluster's threads, >= 2)
    samples = 4                        # sampled disturbances per scenario, shared by all trials
    seed = 0                           # samples and sampler seed
    sampler = "tpe"                    # or "random"
    startup_trials = 4                 # random trials before TPE models the objective
    backend = "auto"                   # batch loop, as a sweep's

    [gains]                            # fixed gains for every trial (exported too)
    scheme = "implicit"

    [[scenarios]]
    source = "paper-circle"
    overrides = ["duration_s=12", "metrics_window_s=[6, 12]"]
    weight = 1.0
    [scenarios.parameters]             # as a sweep's [parameters], without controllers.*
    "disturbance.0.amplitude_scale" = { dist = "uniform", low = 0.5, high = 1.5 }

    [search]                           # gain path = range (float, log, step, int) or choices
    "position.K" = { low = 10.0, high = 60.0, log = true }
    "attitude.H" = { choices = [0.08, 0.1, 0.12] }

    [objective]
    position_rmse_weight = 1.0         # 1/m
    moment_tv_weight = 0.1             # s/(N m)
    penalty = 1000.0                   # cost of a failed or diverged rollout

A top-level ``[parameters]`` applies to every scenario (a scenario's own win).
The objective is documented in :mod:`psta.sweep.tune`.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from psta.core.constants import DIVERGED_ERROR_M
from psta.experiments.assembly import controller_context, scenario_controller
from psta.scenarios import sources
from psta.scenarios.loader import Scenario, build_scenario
from psta.scenarios.schema import FAULTS
from psta.scenarios.sources import apply_overrides, builtin_names, read_source
from psta.schema import Field, SchemaError, validate
from psta.sim.batch import BACKENDS
from psta.sweep.samples import (
    INT_LIMIT,
    check_support,
    choice_values,
    support,
    validate_distribution,
)

MAX_PARAMETERS = 256
MAX_DEPTH = 24


# --- parameter targets ---------------------------------------------------------------------

@dataclass(frozen=True)
class Target:
    """A family of parameter paths (module docstring table)."""

    pattern: re.Pattern
    field: Field  #: allowed values
    integer: bool = False
    kinds: tuple = ()  #: disturbance kinds the path applies to (disturbance.N.* only)
    rigid_only: bool = False


def _f(low=None, high=None, strict=False) -> Field:
    return Field("float", low=low, high=high, strict=strict)


_NOISE = {k: FAULTS[k] for k in ("position_noise_m", "velocity_noise_m_s", "attitude_noise_rad",
                                  "rate_noise_rad_s")}
TARGETS = (
    Target(re.compile(r"vehicle\.(mass|inertia)_scale"), _f(0.0, 100.0, True), rigid_only=True),
    Target(re.compile(r"disturbance\.(\d{1,4})\.amplitude_scale"), _f(0.0, 1e3),
           kinds=("sinusoid", "constant", "step", "gusts")),
    Target(re.compile(r"disturbance\.(\d{1,4})\.frequency_hz"), _f(0.0, 100.0),
           kinds=("sinusoid",)),
    Target(re.compile(r"disturbance\.(\d{1,4})\.phase_offset_rad"), _f(-1e3, 1e3),
           kinds=("sinusoid",)),
    Target(re.compile(r"disturbance\.(\d{1,4})\.time_s"), _f(0.0, 86400.0), kinds=("step",)),
    Target(re.compile(r"disturbance\.(\d{1,4})\.seed"), Field("int", low=0, high=INT_LIMIT),
           integer=True, kinds=("gusts",)),
    *(Target(re.compile(rf"faults\.{k}"), f) for k, f in _NOISE.items()),
    Target(re.compile(r"faults\.latency_steps"), FAULTS["latency_steps"], integer=True),
    Target(re.compile(r"faults\.noise_seed"), Field("int", low=0, high=2**32 - 1), integer=True),
    Target(re.compile(r"initial\.(position_offset_m|velocity_offset_m_s|"
                      r"angular_velocity_offset_rad_s)\.(x|y|z)"), _f(-1e4, 1e4)),
    Target(re.compile(r"initial\.rpy_offset_rad\.(roll|pitch|yaw)"), _f(-10.0, 10.0)),
)
CONTROLLER_PATH = re.compile(r"controllers\.([A-Za-z0-9_-]+)\.([A-Za-z0-9_.-]+)")


def target_of(path: str) -> Target | None:
    """The :class:`Target` whose pattern matches ``path`` entirely, if any."""
    for t in TARGETS:
        if t.pattern.fullmatch(path):
            return t
    return None


def nested(path: str, value) -> dict:
    """``"a.b.c", v -> {"a": {"b": {"c": v}}}``."""
    out = value
    for part in reversed(path.split(".")):
        out = {part: out}
    return out


# --- helpers -------------------------------------------------------------------------------

def _plain(data, where: str, name: str = "", depth: int = 0) -> None:
    """Refuse integers beyond int64 and absurd nesting before any conversion."""
    if depth > MAX_DEPTH:
        raise SchemaError(where, name or "<root>", "...", f"at most {MAX_DEPTH} nested levels")
    if isinstance(data, bool):
        return
    if isinstance(data, int) and abs(data) > 2**63 - 1:
        raise SchemaError(where, name or "<root>", data, "an integer within int64")
    if isinstance(data, dict):
        for k, v in data.items():
            _plain(v, where, f"{name}.{k}" if name else str(k), depth + 1)
    elif isinstance(data, list):
        for i, v in enumerate(data):
            _plain(v, where, f"{name}.{i}" if name else str(i), depth + 1)


def _strings(value, where: str, name: str, low: int = 0, high: int = 1000,
             choices=None) -> list[str]:
    ok = (isinstance(value, list) and low <= len(value) <= high
          and all(isinstance(v, str) and 0 < len(v) <= 1000 for v in value))
    if ok and choices is not None:
        ok = all(v in choices for v in value) and len(set(value)) == len(value)
    if not ok:
        what = f"distinct names from {sorted(choices)}" if choices is not None else "strings"
        raise SchemaError(where, name, value, f"a list of {low} to {high} {what}")
    return list(value)


def read_toml(path, kind: str) -> tuple[dict, str]:
    """Parse a spec file as a scenario file is read (:func:`psta.scenarios.sources.read_toml`):
    ``(data, where)``; every problem is a :class:`~psta.core.errors.ValidationError`."""
    where = f"{kind} {path}"
    return sources.read_toml(path, where), where


def flatten(data, where: str, prefix: str, leaf_keys: tuple) -> dict:
    """Dotted paths of a nested table down to the tables holding one of ``leaf_keys``."""
    if not isinstance(data, dict):
        raise SchemaError(where, prefix, data, "a table of PATH = {...}")
    out: dict = {}

    def walk(node: dict, path: str, depth: int):
        for key, val in node.items():
            p = f"{path}.{key}" if path else str(key)
            if isinstance(val, dict) and val and not any(k in val for k in leaf_keys) \
                    and depth < MAX_DEPTH:
                walk(val, p, depth + 1)
            else:
                if p in out:
                    raise SchemaError(where, f"{prefix}.{p}", val, "each path once")
                out[p] = val
            if len(out) > MAX_PARAMETERS:
                raise SchemaError(where, prefix, f"{len(out)} entries",
                                  f"at most {MAX_PARAMETERS} entries")

    walk(data, "", 0)
    return out


def digest(obj) -> str:
    """SHA-256 of the canonical JSON of ``obj`` (hex)."""
    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --- scenarios -----------------------------------------------------------------------------

def resolve_scenario(source, overrides, extra, where: str, prefix: str,
                     base_dir: Path) -> tuple[dict, str, Scenario]:
    """``(raw scenario dict, label, Scenario)``: the source read, overridden and extended.

    ``extra`` terms are appended to the scenario's ``[[disturbance]]`` array;
    ``prefix`` is the spec's path to the table holding ``source``.
    """
    key = "scenario" if not prefix else f"{prefix}source"
    if not isinstance(source, str) or not source:
        raise SchemaError(where, key, source, f"a TOML path or one of {builtin_names()}")
    overrides = _strings(overrides, where, f"{prefix}overrides")
    if not isinstance(extra, list) or len(extra) > 64:
        raise SchemaError(where, f"{prefix}disturbance", extra,
                          "an array of at most 64 tables [[disturbance]]")
    src = source
    if source not in builtin_names():
        src = str(Path(source) if Path(source).is_absolute() else base_dir / source)
        if not Path(src).is_file():
            raise SchemaError(where, key, source, "a TOML file (relative to the spec) or one "
                              f"of {builtin_names()}")
    raw, label = read_source(src)
    raw = apply_overrides(raw, overrides, where=f"{where} overrides")
    if extra:
        terms = raw.get("disturbance", [])
        if not isinstance(terms, list):
            raise SchemaError(f"scenario {label}", "disturbance", terms,
                              "an array of tables [[disturbance]]")
        raw = {**raw, "disturbance": [*terms, *extra]}
    _plain(raw, f"scenario {label}")
    return raw, label, build_scenario(raw, f"scenario {label}")


def check_buildable(scenario: Scenario, name: str, ctx, overrides: list, where: str, field: str,
                    value) -> None:
    """Build controller ``name`` of ``scenario`` as a run does
    (:func:`psta.experiments.assembly.scenario_controller` with ``overrides``); any refusal
    names ``field``."""
    try:
        scenario_controller(scenario, ctx, name, *overrides)
    except (ValueError, TypeError, ArithmeticError) as exc:
        if not isinstance(exc, SchemaError):
            raise SchemaError(where, field, value, str(exc)) from exc
        raise SchemaError(where, field, value, f"{exc.allowed} (controller '{name}' gains "
                          f"field '{exc.field}')", exc.suggestion) from exc


def check_parameters(params: dict, scenario: Scenario, controllers: list[str], ctx,
                     where: str, prefix: str, n_samples: int) -> dict:
    """Validate ``{path: distribution}`` against a scenario and controllers; validated dict."""
    cfg = scenario.config
    out = {}
    for path, raw in params.items():
        name = f"{prefix}.{path}"
        d = validate_distribution(raw, where, name)
        m = CONTROLLER_PATH.fullmatch(path)
        if m:
            ctrl, gain = m.group(1), m.group(2)
            if ctrl not in controllers:
                raise SchemaError(where, name, path,
                                  f"a gain of one of the controllers {controllers}")
            for key, v in support(d, n_samples):
                check_buildable(scenario, ctrl, ctx, [nested(gain, v)], where, f"{name}.{key}", v)
            out[path] = d
            continue
        t = target_of(path)
        if t is None:
            raise SchemaError(where, name, raw, "a known parameter path (see psta.sweep.spec): "
                              "vehicle.mass_scale, vehicle.inertia_scale, disturbance.N."
                              "{amplitude_scale,frequency_hz,phase_offset_rad,time_s,seed}, "
                              "faults.{position_noise_m,velocity_noise_m_s,attitude_noise_rad,"
                              "rate_noise_rad_s,latency_steps,noise_seed}, initial.*_offset_*."
                              "AXIS" + (", controllers.NAME.GAIN" if controllers else ""))
        if t.rigid_only and cfg["plant"] != "rigid":
            raise SchemaError(where, name, path, "only with plant = 'rigid' (the MuJoCo plant "
                              "has its own model)")
        if t.kinds:
            idx = int(path.split(".")[1])
            terms = cfg["disturbance"]
            if idx >= len(terms) or terms[idx]["kind"] not in t.kinds:
                have = [f"{i}: {d_['kind']}" for i, d_ in enumerate(terms)]
                raise SchemaError(where, name, path, f"a disturbance index of kind {t.kinds}; "
                                  f"the scenario's terms are {have}")
            if path.endswith(".time_s"):
                t = Target(t.pattern, _f(0.0, float(cfg["duration_s"])))
        check_support(d, t.field, where, name, n_samples, integer=t.integer)
        out[path] = d
    return out


# --- sweep spec ----------------------------------------------------------------------------

#: the ``backend`` key of both specs (``psta sweep/tune --backend`` overrides it)
BACKEND_DOC = ("loop of the batched rollouts: auto (the native loop where a C++ compiler "
               "builds it, else XLA), native or xla")

SWEEP_TOP = {
    "name": Field("str"),
    "description": Field("str", ""),
    "scenario": Field("str"),
    "overrides": Field("any", []),
    "controllers": Field("any"),
    "samples": Field("int", low=1, high=10_000_000),
    "seed": Field("int", 0, low=0, high=2**63 - 1),
    "chunk_size": Field("int", 16, low=1, high=4096),
    "diverged_error_m": Field("float", DIVERGED_ERROR_M, low=0.0, strict=True, allow_inf=True,
                              doc="window max |p - p_d| beyond which a run counts as diverged"),
    "disturbance": Field("any", []),
    "parameters": Field("any", {}),
    "backend": Field("str", "auto", choices=BACKENDS, doc=BACKEND_DOC),
}


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (module docstring); ``plan`` is what workers receive."""

    name: str
    description: str
    scenario_label: str
    controllers: list
    samples: int
    seed: int
    chunk_size: int
    diverged_error_m: float
    parameters: dict  #: path -> validated distribution
    plan: dict = field(repr=False)  #: plain data: everything a worker needs
    digest: str = ""  #: SHA-256 of ``plan``
    backend: str = "auto"  #: loop of the batched samples (not in ``plan``: same rows to rounding)


def parse_sweep_spec(data, where: str = "sweep", base_dir=".") -> SweepSpec:
    """Validate a parsed sweep spec (dict); raises :class:`SchemaError` naming the field."""
    from psta.controllers.base import controller_names

    _plain(data, where)
    top = validate(SWEEP_TOP, data, where)
    controllers = _strings(top["controllers"], where, "controllers", 1, 16,
                           choices=controller_names())
    raw, label, sc = resolve_scenario(top["scenario"], top["overrides"], top["disturbance"],
                                      where, "", Path(base_dir))
    ctx = controller_context(sc)
    for c in controllers:
        check_buildable(sc, c, ctx, [], where, "scenario", f"[controllers.{c}] gains")
    params = flatten(top["parameters"], where, "parameters", ("dist",))
    params = check_parameters(params, sc, controllers, ctx, where, "parameters",
                              top["samples"])
    plan = {
        "kind": "sweep", "name": top["name"], "scenario": raw, "scenario_label": label,
        "controllers": controllers, "samples": top["samples"], "seed": top["seed"],
        "chunk_size": top["chunk_size"], "diverged_error_m": top["diverged_error_m"],
        "parameters": params,
    }
    return SweepSpec(name=top["name"], description=top["description"], scenario_label=label,
                     controllers=controllers, samples=top["samples"], seed=top["seed"],
                     chunk_size=top["chunk_size"], diverged_error_m=top["diverged_error_m"],
                     parameters=params, plan=plan, digest=digest(plan), backend=top["backend"])


def load_sweep_spec(path) -> SweepSpec:
    """Read and validate a sweep spec file (module docstring)."""
    data, where = read_toml(path, "sweep")
    return parse_sweep_spec(data, where, Path(path).parent)


# --- tuning spec ---------------------------------------------------------------------------

OBJECTIVE = {
    "position_rmse_weight": Field("float", 1.0, low=0.0, high=1e9, doc="1/m"),
    "moment_tv_weight": Field("float", 0.1, low=0.0, high=1e9, doc="s/(N m)"),
    "penalty": Field("float", 1000.0, low=0.0, strict=True, high=1e12,
                     doc="cost of one failed or diverged rollout"),
}

TUNE_TOP = {
    "name": Field("str"),
    "description": Field("str", ""),
    "controller": Field("str"),
    "trials": Field("int", 20, low=1, high=100_000),
    "parallel": Field("int", 0, low=0, high=256),
    "samples": Field("int", 4, low=1, high=4096),
    "seed": Field("int", 0, low=0, high=2**32 - 1),
    "sampler": Field("str", "tpe", choices=("tpe", "random")),
    "startup_trials": Field("int", 10, low=0, high=100_000),
    "diverged_error_m": SWEEP_TOP["diverged_error_m"],
    "gains": Field("any", {}),
    "scenarios": Field("any"),
    "parameters": Field("any", {}),
    "search": Field("any"),
    "objective": OBJECTIVE,
    "backend": SWEEP_TOP["backend"],
}

SCENARIO_ENTRY = {
    "source": Field("str"),
    "overrides": Field("any", []),
    "disturbance": Field("any", []),
    "parameters": Field("any", {}),
    "weight": Field("float", 1.0, low=0.0, strict=True, high=1e9),
}

SEARCH_RANGE = {
    "low": Field("float"), "high": Field("float"), "log": Field("bool", False),
    "step": Field("float", None, low=0.0, strict=True), "int": Field("bool", False),
}


@dataclass(frozen=True)
class TuneSpec:
    """A validated tuning spec (module docstring); ``plan`` is what workers receive."""

    name: str
    description: str
    controller: str
    trials: int
    parallel: int
    samples: int
    seed: int
    sampler: str
    startup_trials: int
    gains: dict  #: fixed gain overrides of every trial
    search: dict  #: gain path -> validated range or choices
    objective: dict
    plan: dict = field(repr=False)
    digest: str = ""  #: SHA-256 of ``plan`` (trials and parallel excluded)
    backend: str = "auto"  #: loop of the trials' batches (not in ``plan``)


def _search_entry(raw, where: str, name: str) -> dict:
    if isinstance(raw, dict) and "choices" in raw:
        d = validate({"choices": Field("any")}, raw, where, name + ".")
        d["choices"] = choice_values(d["choices"], where, f"{name}.choices")
        return d
    if not isinstance(raw, dict):
        raise SchemaError(where, name, raw, "a table {low, high, log, step, int} or {choices}")
    d = validate(SEARCH_RANGE, raw, where, name + ".")
    if not d["low"] < d["high"]:
        raise SchemaError(where, f"{name}.high", d["high"], f"> low = {d['low']}")
    if d["log"] and (d["low"] <= 0.0 or d["step"] is not None):
        raise SchemaError(where, f"{name}.log", True, "log scale needs low > 0 and no step")
    if d["int"]:
        for key in ("low", "high", "step"):
            v = d[key]
            if v is not None and not (float(v).is_integer() and abs(v) <= INT_LIMIT):
                raise SchemaError(where, f"{name}.{key}", v, "an integer with int = true")
        d = {**d, "low": int(d["low"]), "high": int(d["high"]),
             "step": None if d["step"] is None else int(d["step"])}
    elif d["step"] is not None and d["step"] > d["high"] - d["low"]:
        raise SchemaError(where, f"{name}.step", d["step"], f"<= high - low = "
                          f"{d['high'] - d['low']:g}")
    return d


def parse_tune_spec(data, where: str = "tune", base_dir=".") -> TuneSpec:
    """Validate a parsed tuning spec (dict); raises :class:`SchemaError` naming the field."""
    from psta.controllers.base import controller_names

    _plain(data, where)
    top = validate(TUNE_TOP, data, where)
    ctrl = top["controller"]
    if ctrl not in controller_names():
        raise SchemaError(where, "controller", ctrl, f"one of {controller_names()}")
    if not isinstance(top["gains"], dict):
        raise SchemaError(where, "gains", top["gains"], f"a table of gains of '{ctrl}'")
    entries = top["scenarios"]
    if not isinstance(entries, list) or not 1 <= len(entries) <= 16:
        raise SchemaError(where, "scenarios", entries, "an array of 1 to 16 tables "
                          "[[scenarios]] with source = NAME or path")
    shared = flatten(top["parameters"], where, "parameters", ("dist",))
    search_raw = flatten(top["search"], where, "search", ("low", "high", "choices"))
    if not search_raw:
        raise SchemaError(where, "search", top["search"], "at least one gain path = range")
    search = {p: _search_entry(v, where, f"search.{p}") for p, v in search_raw.items()}
    o = top["objective"]
    if o["position_rmse_weight"] == 0.0 and o["moment_tv_weight"] == 0.0:
        raise SchemaError(where, "objective.position_rmse_weight", 0.0,
                          "> 0 when moment_tv_weight is 0")
    scenarios = []
    for j, entry in enumerate(entries):
        name = f"scenarios.{j}"
        if not isinstance(entry, dict):
            raise SchemaError(where, name, entry, "a table with source = NAME or path")
        e = validate(SCENARIO_ENTRY, entry, where, name + ".")
        raw, label, sc = resolve_scenario(e["source"], e["overrides"], e["disturbance"], where,
                                          f"{name}.", Path(base_dir))
        ctx = controller_context(sc)
        check_buildable(sc, ctrl, ctx, [top["gains"]], where, "gains", top["gains"])
        own = flatten(e["parameters"], where, f"{name}.parameters", ("dist",))
        merged = {**shared, **own}
        for p in merged:
            if p.startswith("controllers."):
                pre = f"{name}.parameters" if p in own else "parameters"
                raise SchemaError(where, f"{pre}.{p}", p, "a disturbance, vehicle, fault or "
                                  "initial path (gains are the [search] space)")
        params = check_parameters(merged, sc, [ctrl], ctx, where,
                                  f"{name}.parameters", top["samples"])
        for p, d in search.items():
            values = d["choices"] if "choices" in d else [d["low"], d["high"]]
            for v in values:
                check_buildable(sc, ctrl, ctx, [top["gains"], nested(p, v)], where,
                                f"search.{p}", v)
        scenarios.append({"scenario": raw, "label": label, "weight": e["weight"],
                          "parameters": params})
    plan = {
        "kind": "tune", "name": top["name"], "controller": ctrl, "gains": top["gains"],
        "samples": top["samples"], "seed": top["seed"], "scenarios": scenarios,
        "diverged_error_m": top["diverged_error_m"], "objective": o,
        "search": search, "sampler": top["sampler"], "startup_trials": top["startup_trials"],
    }
    return TuneSpec(name=top["name"], description=top["description"], controller=ctrl,
                    trials=top["trials"], parallel=top["parallel"], samples=top["samples"],
                    seed=top["seed"], sampler=top["sampler"],
                    startup_trials=top["startup_trials"], gains=top["gains"], search=search,
                    objective=o, plan=plan, digest=digest(plan), backend=top["backend"])


def load_tune_spec(path) -> TuneSpec:
    """Read and validate a tuning spec file (module docstring)."""
    data, where = read_toml(path, "tune")
    return parse_tune_spec(data, where, Path(path).parent)

