"""Load, override and validate scenario files; build the objects a run needs.

``load_scenario(source, overrides)`` accepts a built-in name (``psta list``)
or a path to a TOML file, applies ``--set key=value`` overrides (dotted keys,
TOML values, list items by index: ``disturbance.0.amplitude=[1, 2, 3]``),
validates everything and raises :class:`~psta.schema.SchemaError` (a
``ValueError``) naming the field, the value and the allowed range.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from psta._jax import in_x64, jnp
from psta.controllers.base import check_gains
from psta.scenarios import disturbances, trajectories
from psta.scenarios.schema import (
    DISTURBANCE_KINDS,
    FAULTS,
    INITIAL,
    MANIPULATOR,
    START,
    TOP,
    TRAJECTORY_KINDS,
    VEHICLE,
)
from psta.schema import Field, SchemaError, merge, validate
from psta.vehicles.presets import PRESETS, preset
from psta.vehicles.quadrotor import QuadParams, QuadState, hover_rotor_speed, quad_state

DATA = "psta.scenarios.data"
MAX_GUSTS = 20_000  #: mean number of gusts a scenario may ask for
MAX_STEPS = 10_000_000  #: control steps a run may take without ``force``


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files(DATA).iterdir()
                  if p.name.endswith(".toml"))


def read_source(source: str, _seen: tuple = ()) -> tuple[dict, str]:
    """Parse a built-in name or a TOML path into a dict; ``(data, where)``.

    A file may start from another scenario with ``extends = "NAME or path"``
    (relative paths are relative to the file); its tables are merged onto
    the base, arrays and values replace the base's.
    """
    path = Path(source)
    if source in builtin_names():
        text, where = resources.files(DATA).joinpath(f"{source}.toml").read_text(), source
    elif path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise SchemaError(f"scenario '{source}'", "<file>", source, "an existing TOML file")
        try:
            text, where = path.read_text(encoding="utf-8"), str(path)
        except (UnicodeDecodeError, OSError) as exc:
            raise SchemaError(f"scenario '{source}'", "<file>", source,
                              f"a readable UTF-8 TOML file ({exc.__class__.__name__})") from exc
    else:
        raise SchemaError("scenario", "<name>", source,
                          f"a TOML path or one of {builtin_names()}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SchemaError(f"scenario {where}", "<toml>", str(exc), "valid TOML") from exc
    base = data.pop("extends", None)
    if base is None:
        return data, where
    if not isinstance(base, str) or base in _seen or len(_seen) > 8:
        raise SchemaError(f"scenario {where}", "extends", base,
                          "the name or path of another scenario, without cycles")
    if base not in builtin_names() and not Path(base).is_absolute() and source not in \
            builtin_names():
        base = str(path.parent / base)
    parent, _ = read_source(base, (*_seen, source))
    return merge(parent, data), where


def parse_value(text: str):
    """A ``--set`` value: TOML syntax (``1e3``, ``[1, 2]``, ``true``, ``"x"``) or a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides, where: str = "--set") -> dict:
    """Apply ``key=value`` strings to a nested dict (copying what it changes)."""
    import copy

    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise SchemaError(where, item, item, "key=value")
        parts = key.strip().split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            nxt = parts[i + 1]
            if isinstance(node, list):
                idx = _index(where, key, part, node)
                node = node[idx]
                continue
            if part not in node:
                node[part] = [] if nxt.isdigit() else {}
            node = node[part]
            if not isinstance(node, dict | list):
                raise SchemaError(where, key, raw, f"'{part}' is a value, not a table")
        last = parts[-1]
        if isinstance(node, list):
            node[_index(where, key, last, node)] = parse_value(raw)
        else:
            node[last] = parse_value(raw)
    return data


def _index(where, key, part, node):
    if not part.isdigit() or int(part) >= len(node):
        raise SchemaError(where, key, part, f"an index below {len(node)}")
    return int(part)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario and the objects built from it."""

    config: dict  #: the validated scenario tree (defaults filled in)
    vehicle: QuadParams  #: true plant parameters
    model: QuadParams  #: what the controllers know (nominal mass and inertia, same limits)
    trajectory: trajectories.Trajectory
    disturbance: disturbances.DisturbanceParams
    initial: QuadState
    dt: float  #: control period, s
    n_steps: int
    window_s: tuple[float, float]

    @property
    def name(self) -> str:
        return self.config["name"]

    @property
    def vehicle_name(self) -> str:
        return self.config["vehicle"]["preset"]

    @property
    def substeps(self) -> int:
        return self.config["plant_substeps"]

    def gains(self, controller: str) -> dict:
        """Gain overrides for ``controller`` from the ``[controllers.NAME]`` tables."""
        return self.config["controllers"].get(controller, {})


SECTION_KEYS = {**{k: Field("any", None) for k in TOP},
                "vehicle": Field("any", doc=f"a table [vehicle] with preset = one of {PRESETS}"),
                "initial": Field("any", {}),
                "trajectory": Field("any", doc="a table [trajectory] with kind = one of "
                                              f"{sorted(TRAJECTORY_KINDS)}"),
                "disturbance": Field("any", []), "controllers": Field("any", {}),
                "manipulator": Field("any", {}), "metrics_periods_s": Field("any", {}),
                "faults": Field("any", {})}


@in_x64
def load_scenario(source: str, overrides=(), force: bool = False) -> Scenario:
    """Read, override, validate and build a scenario (module docstring).

    ``force`` accepts a run longer than :data:`MAX_STEPS` control steps.
    """
    raw, where = read_source(source)
    raw = apply_overrides(raw, overrides)
    return build_scenario(raw, f"scenario {where}", force=force)


@in_x64
def build_scenario(raw: dict, where: str = "scenario", force: bool = False) -> Scenario:
    """Validate a scenario dict and build its objects."""
    if not raw:
        raise SchemaError(where, "<file>", {}, "a scenario: name, duration_s, [vehicle] and "
                          "[trajectory] at least (see psta list, src/psta/scenarios/data)")
    sections = validate(SECTION_KEYS, raw, where)
    cfg = validate(TOP, {k: v for k, v in raw.items() if k in TOP}, where)
    if not cfg["name"].strip():
        raise SchemaError(where, "name", cfg["name"], "a non-empty string")
    cfg["vehicle"] = validate(VEHICLE, sections["vehicle"], where, "vehicle.")
    cfg["initial"] = validate(INITIAL, sections["initial"], where, "initial.")
    cfg["trajectory"] = _validate_kind(TRAJECTORY_KINDS, sections["trajectory"], where,
                                       "trajectory", extra=START)
    dist = sections["disturbance"]
    if not isinstance(dist, list):
        raise SchemaError(where, "disturbance", dist, "an array of tables [[disturbance]]")
    cfg["disturbance"] = [_validate_kind(DISTURBANCE_KINDS, d, where, f"disturbance.{i}")
                          for i, d in enumerate(dist)]
    for i, d in enumerate(cfg["disturbance"]):
        if d["kind"] == "gusts" and cfg["duration_s"] / d["mean_interval_s"] > MAX_GUSTS:
            raise SchemaError(where, f"disturbance.{i}.mean_interval_s", d["mean_interval_s"],
                              f">= duration_s / {MAX_GUSTS} (at most {MAX_GUSTS} gusts)")
    ctrl = sections["controllers"]
    if not isinstance(ctrl, dict) or not all(isinstance(v, dict) for v in ctrl.values()):
        raise SchemaError(where, "controllers", ctrl, "tables [controllers.NAME] of gains")
    for name, table in ctrl.items():
        check_gains(name, table, where, "controllers.")
    cfg["controllers"] = ctrl
    cfg["manipulator"] = validate(MANIPULATOR, sections["manipulator"], where, "manipulator.")
    h = cfg["manipulator"]["timestep_s"]
    dt_ctrl = 1.0 / cfg["control_rate_hz"]
    if cfg["plant"] == "manipulator" and abs(round(dt_ctrl / h) * h - dt_ctrl) > 1e-9 * dt_ctrl:
        raise SchemaError(where, "manipulator.timestep_s", h,
                          f"a divisor of the control period 1/control_rate_hz = {dt_ctrl:g} s")
    cfg["faults"] = validate(FAULTS, sections["faults"], where, "faults.")
    _check_faults(cfg, where)

    T = cfg["duration_s"]
    dt = 1.0 / cfg["control_rate_hz"]
    n = int(round(T / dt))
    if abs(n * dt - T) > 1e-9 * max(T, 1.0):
        raise SchemaError(where, "duration_s", T,
                          f"a multiple of the control period 1/control_rate_hz = {dt:g} s")
    if n > MAX_STEPS and not force:
        raise SchemaError(where, "duration_s", T,
                          f"at most {MAX_STEPS:.0e} control steps ({n} at control_rate_hz = "
                          f"{cfg['control_rate_hz']:g}); psta run --force runs it anyway")
    window = cfg["metrics_window_s"] or [0.0, T]
    if not 0.0 <= window[0] < window[1] <= T + 1e-9:
        raise SchemaError(where, "metrics_window_s", window,
                          f"[t0, t1] with 0 <= t0 < t1 <= duration_s = {T:g}")
    if window[1] - window[0] < dt * (1 - 1e-9):
        raise SchemaError(where, "metrics_window_s", window,
                          f"a window of at least two control steps ({dt:g} s apart)")
    cfg["metrics_window_s"] = list(window)
    periods = sections["metrics_periods_s"]
    if not isinstance(periods, dict):
        raise SchemaError(where, "metrics_periods_s", periods, "a table of name = [t0, t1]")
    period_field = Field("floats", size=2, low=0.0, high=T)
    cfg["metrics_periods_s"] = {}
    for key, val in periods.items():
        t01 = period_field.convert(where, f"metrics_periods_s.{key}", val)
        if not t01[0] < t01[1]:
            raise SchemaError(where, f"metrics_periods_s.{key}", val, "[t0, t1] with t0 < t1")
        cfg["metrics_periods_s"][key] = t01
    vehicle = _vehicle(cfg["vehicle"], where)
    return Scenario(
        config=cfg, vehicle=vehicle, model=_model(vehicle, cfg["vehicle"]),
        trajectory=_trajectory(cfg["trajectory"], where),
        disturbance=disturbances.build(cfg["disturbance"], T),
        initial=quad_state(p=cfg["initial"]["position_m"], v=cfg["initial"]["velocity_m_s"],
                           rpy=cfg["initial"]["rpy_rad"],
                           w=cfg["initial"]["angular_velocity_rad_s"],
                           rotor_speed=hover_rotor_speed(vehicle)),  # no spin-up transient
        dt=dt, n_steps=n, window_s=(float(window[0]), float(window[1])),
    )


def _check_faults(cfg: dict, where: str) -> None:
    """Faults that need the rigid-body plant (and its rotors) say so when misplaced."""
    f = cfg["faults"]
    for name in ("rotor_loss", "payload"):
        if f[name]["time_s"] is not None and cfg["plant"] != "rigid":
            raise SchemaError(where, f"faults.{name}.time_s", f[name]["time_s"],
                              "only with plant = 'rigid' (the MuJoCo plant has its own model)")
    if f["rotor_loss"]["time_s"] is not None and cfg["vehicle"]["preset"] != "hummingbird":
        raise SchemaError(where, "faults.rotor_loss.time_s", f["rotor_loss"]["time_s"],
                          "only on a vehicle with rotors (preset = 'hummingbird'); "
                          f"'{cfg['vehicle']['preset']}' has a wrench actuator")


def _validate_kind(kinds: dict, data, where: str, name: str, extra: dict | None = None) -> dict:
    if not isinstance(data, dict):
        raise SchemaError(where, name, data, "a table")
    kind = data.get("kind")
    if kind not in kinds:
        raise SchemaError(where, f"{name}.kind", kind if "kind" in data else None,
                          f"one of {sorted(kinds)}")
    schema = {"kind": Field("str", choices=tuple(kinds)), **kinds[kind], **(extra or {})}
    return validate(schema, data, where, name + ".")


def _vehicle(v: dict, where: str) -> QuadParams:
    v = {k: val for k, val in v.items() if not k.startswith("model_")}
    keys = {"mass_kg": "mass", "inertia_kgm2": "J", "drag_Ns_per_m": "drag",
            "thrust_min_N": "thrust_min", "thrust_max_N": "thrust_max",
            "moment_max_Nm": "moment_max", "gravity_m_s2": "g"}
    over = {keys[k]: val for k, val in v.items() if k in keys and val is not None}
    try:
        return preset(v["preset"], **over)
    except ValueError as exc:
        raise SchemaError(where, "vehicle", {k: v[k] for k in v if v[k] is not None},
                          str(exc)) from exc


def _model(vehicle: QuadParams, v: dict) -> QuadParams:
    """The nominal model: the plant with ``model_mass_kg`` / ``model_inertia_kgm2`` if given."""
    out = vehicle
    if v["model_mass_kg"] is not None:
        out = out._replace(mass=jnp.asarray(v["model_mass_kg"]))
    if v["model_inertia_kgm2"] is not None:
        out = out._replace(J=jnp.diag(jnp.asarray(v["model_inertia_kgm2"])))
    return out


def _trajectory(t: dict, where: str) -> trajectories.Trajectory:
    kind = t["kind"]
    if kind == "hover":
        tr = trajectories.hover(t["point_m"], t["yaw_rad"])
    elif kind == "circle":
        tr = trajectories.circle(t["center_m"], t["radius_m"], t["frequency_hz"], t["yaw_rad"])
    elif kind == "ellipse":
        tr = trajectories.harmonic(t["center_m"], t["cos_axis_m"], t["sin_axis_m"],
                                   t["frequency_hz"], t["yaw_rad"])
    elif kind == "lemniscate":
        tr = trajectories.lemniscate(t["center_m"], t["size_m"], t["frequency_hz"], t["yaw_rad"])
    else:
        pts = t["points_m"]
        ok = (isinstance(pts, list) and len(pts) == len(t["durations_s"]) + 1
              and all(isinstance(q, list) and len(q) == 3 and all(
                  isinstance(x, int | float) and not isinstance(x, bool) and np.isfinite(x)
                  for x in q) for q in pts))
        if not ok:
            raise SchemaError(where, "trajectory.points_m", t["points_m"],
                              "len(durations_s) + 1 points of 3 finite numbers")
        tr = trajectories.waypoints(np.asarray(pts, float), t["durations_s"], t["yaw_rad"])
    return trajectories.time_warp(tr, t["hover_s"], t["ramp_s"])
