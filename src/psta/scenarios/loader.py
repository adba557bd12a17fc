"""Load, override and validate scenario files; build the objects a run needs.

``load_scenario(source, overrides)`` accepts a built-in name (``psta list``)
or a path to a TOML file, applies ``--set key=value`` overrides (dotted keys,
TOML values, list items by index: ``disturbance.0.amplitude=[1, 2, 3]``),
validates everything and raises :class:`~psta.core.errors.ValidationError` (a
``ValueError``; ``SchemaError`` of :mod:`psta.schema`) naming the field, the value and
the allowed range.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass

import numpy as np

from psta._jax import in_x64, jax
from psta.controllers.base import check_gains, scenario_gains
from psta.core.errors import ValidationError, closest
from psta.scenarios import disturbances, trajectories, trajectory_file, turbulence, yaw_profiles
from psta.scenarios.schema import (
    DISTURBANCE_KINDS,
    FAULTS,
    INITIAL,
    MANIPULATOR,
    POSITION_LIMIT_M,
    START,
    TOP,
    TRAJECTORY_KINDS,
    VEHICLE,
    VEHICLE_PHYSICAL,
)
from psta.scenarios.sources import apply_overrides, apply_values, holder, read_chain
from psta.schema import REQUIRED, Field, SchemaError, validate
from psta.vehicles.physical import physical_params
from psta.vehicles.presets import PRESETS, preset
from psta.vehicles.quadrotor import QuadParams, QuadState, hover_start, quad_state

MAX_GUSTS = 20_000  #: mean number of gusts a scenario may ask for
MAX_STEPS = 10_000_000  #: control steps a run may take without ``force``
MAX_PLANT_STEPS = 10 * MAX_STEPS  #: plant sub-steps (control steps x plant_substeps), idem
MAX_DISTURBANCES = 64  #: ``[[disturbance]]`` terms (each one is evaluated every sub-step)
MAX_PERIODS = 100  #: named ``metrics_periods_s``
#: one run's log per control step, bytes: the 35 float64 of a psta.sim.runner.RunLog sample
LOG_BYTES_PER_STEP = 35 * 8
LOG_COPIES = 2  #: the compiled loop's output and its host copy are alive together


def memory_bytes() -> int:
    """The machine's physical memory, bytes (what bounds a run's log even with ``force``)."""
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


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
    #: the data it was built from (read, extended and overridden; before validation): what
    #: :func:`rebuilt` changes
    source: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    @property
    def name(self) -> str:
        return self.config["name"]

    @property
    def vehicle_name(self) -> str | None:
        """The vehicle preset's name; None for a physically described vehicle."""
        return self.config["vehicle"]["preset"]

    @property
    def substeps(self) -> int:
        return self.config["plant_substeps"]

    def gains(self, controller: str) -> dict:
        """Gain overrides for ``controller`` from the ``[controllers.NAME]`` tables (with the
        table of the controller it inherits from: ``psta-c`` takes ``psta``'s)."""
        return scenario_gains(controller, self.config["controllers"])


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
    raw, chain = read_chain(source)
    raw = apply_overrides(raw, overrides)
    try:
        return build_scenario(raw, f"scenario {chain[0][1]}", force=force)
    except SchemaError as exc:  # name the file that holds the value
        where = holder(chain, overrides, exc.field)
        if where == chain[0][1]:
            raise
        raise exc.replace(where=f"scenario {where} (extended by {chain[0][1]})") from None


@in_x64
def build_scenario(raw: dict, where: str = "scenario", force: bool = False) -> Scenario:
    """Validate a scenario dict and build its objects."""
    if not raw:
        raise SchemaError(where, "<file>", {}, "a scenario: name, duration_s, [vehicle] and "
                          "[trajectory] at least (see psta list, src/psta/scenarios/data)")
    sections = validate(SECTION_KEYS, raw, where)
    cfg = validate(TOP, {k: v for k, v in raw.items() if k in TOP}, where)
    if not cfg["name"].strip() or not cfg["name"].isprintable():
        raise SchemaError(where, "name", cfg["name"], "a non-empty string without control "
                          "characters (it names the run in one-line summaries)")
    cfg["vehicle"] = validate(VEHICLE, sections["vehicle"], where, "vehicle.")
    cfg["initial"] = validate(INITIAL, sections["initial"], where, "initial.")
    cfg["trajectory"] = _validate_kind(TRAJECTORY_KINDS, sections["trajectory"], where,
                                       "trajectory", extra=START)
    dist = sections["disturbance"]
    if not isinstance(dist, list) or len(dist) > MAX_DISTURBANCES:
        raise SchemaError(where, "disturbance", dist, "an array of at most "
                          f"{MAX_DISTURBANCES} tables [[disturbance]]")
    cfg["disturbance"] = [_validate_disturbance(d, where, f"disturbance.{i}")
                          for i, d in enumerate(dist)]
    _check_disturbances(cfg, where)
    ctrl = sections["controllers"]
    if not isinstance(ctrl, dict):
        raise SchemaError(where, "controllers", ctrl, "tables [controllers.NAME] of gains")
    for name, table in ctrl.items():
        if not isinstance(table, dict):
            raise SchemaError(where, f"controllers.{name}", table,
                              f"a table [controllers.{name}] of gains")
        check_gains(name, table, where, "controllers.")
    cfg["controllers"] = ctrl
    cfg["manipulator"] = validate(MANIPULATOR, sections["manipulator"], where, "manipulator.")
    if cfg["plant"] == "rigid" and sections["manipulator"]:
        raise SchemaError(where, "manipulator", sections["manipulator"],
                          "absent or empty with plant = 'rigid', which ignores it (only the "
                          "MuJoCo plant reads [manipulator]): set plant = 'manipulator', or "
                          "manipulator = {}")
    h = cfg["manipulator"]["timestep_s"]
    dt_ctrl = 1.0 / cfg["control_rate_hz"]
    if cfg["plant"] == "manipulator" and abs(round(dt_ctrl / h) * h - dt_ctrl) > 1e-9 * dt_ctrl:
        raise SchemaError(where, "manipulator.timestep_s", h,
                          f"a divisor of the control period 1/control_rate_hz = {dt_ctrl:g} s")
    cfg["faults"] = validate(FAULTS, sections["faults"], where, "faults.")

    T = cfg["duration_s"]
    dt = 1.0 / cfg["control_rate_hz"]
    n = int(round(T / dt))
    if abs(n * dt - T) > 1e-9 * max(T, 1.0):
        raise SchemaError(where, "duration_s", T,
                          f"a multiple of the control period 1/control_rate_hz = {dt:g} s")
    rate = cfg["control_rate_hz"]
    if n > MAX_STEPS and not force:
        raise SchemaError(where, "duration_s", T,
                          f"at most {MAX_STEPS:.0e} control steps ({n} at control_rate_hz = "
                          f"{rate:g}); psta run --force runs it anyway")
    if n * cfg["plant_substeps"] > MAX_PLANT_STEPS and not force:
        raise SchemaError(where, "plant_substeps", cfg["plant_substeps"],
                          f"at most {MAX_PLANT_STEPS:.0e} plant steps in all (duration_s * "
                          f"control_rate_hz * plant_substeps = {n * cfg['plant_substeps']}); "
                          "psta run --force runs it anyway")
    fits = memory_bytes() // (LOG_BYTES_PER_STEP * LOG_COPIES)
    if n > fits:
        raise SchemaError(where, "duration_s", T,
                          f"at most {fits} control steps at control_rate_hz = {rate:g} "
                          f"(= {fits / rate:.6g} s), even with --force: a run's log takes "
                          f"{LOG_BYTES_PER_STEP} B per step, {LOG_COPIES} copies at once, and "
                          f"this machine has {memory_bytes() / 2**30:.1f} GiB of memory "
                          f"({n} steps need {n * LOG_BYTES_PER_STEP * LOG_COPIES / 2**30:.1f} "
                          "GiB)")
    window = cfg["metrics_window_s"] or [0.0, T]
    if not 0.0 <= window[0] < window[1] <= T + 1e-9:
        raise SchemaError(where, "metrics_window_s", window,
                          f"[t0, t1] with 0 <= t0 < t1 <= duration_s = {T:g}")
    _check_samples(where, "metrics_window_s", window, dt, n)
    cfg["metrics_window_s"] = list(window)
    periods = sections["metrics_periods_s"]
    if not isinstance(periods, dict) or len(periods) > MAX_PERIODS:
        raise SchemaError(where, "metrics_periods_s", periods,
                          f"a table of at most {MAX_PERIODS} entries name = [t0, t1]")
    period_field = Field("floats", size=2, low=0.0, high=T)
    cfg["metrics_periods_s"] = {}
    for key, val in periods.items():
        t01 = period_field.convert(where, f"metrics_periods_s.{key}", val)
        if not t01[0] < t01[1]:
            raise SchemaError(where, f"metrics_periods_s.{key}", val, "[t0, t1] with t0 < t1")
        _check_samples(where, f"metrics_periods_s.{key}", t01, dt, n)
        cfg["metrics_periods_s"][key] = t01
    _check_events(cfg, where, dt, n)
    vehicle = _vehicle(cfg["vehicle"], where)
    wind_drag = _wind_drag(cfg, vehicle, where)
    _check_faults(cfg, vehicle, where)
    return Scenario(
        config=cfg, vehicle=vehicle, model=_model(vehicle, cfg["vehicle"]),
        trajectory=_trajectory(cfg["trajectory"], where),
        disturbance=disturbances.build(cfg["disturbance"], T, drag=wind_drag),
        initial=_hover_initial(vehicle, *(np.asarray(cfg["initial"][k], np.float64) for k in (
            "position_m", "velocity_m_s", "rpy_rad", "angular_velocity_rad_s"))),
        dt=dt, n_steps=n, window_s=(float(window[0]), float(window[1])),
        source=copy.deepcopy(raw),
    )


def rebuilt(scenario: Scenario, values: dict, where: str) -> Scenario:
    """``scenario`` with ``values`` (``{dotted field: value}``, the keys of ``--set``) set in
    its :attr:`~Scenario.source` and validated and built again (:func:`build_scenario`)."""
    return build_scenario(apply_values(scenario.source, values, where), where)


def _check_samples(where: str, field: str, window, dt: float, n: int) -> None:
    """A window must hold two log samples at least: the log samples ``t_k = k dt``,
    ``k = 0 .. n - 1`` (psta.sim.runner), as psta.analysis.metrics.window_mask selects them."""
    first = max(0, int(np.ceil((window[0] - 1e-9) / dt)))
    last = min(n - 1, int(np.floor((window[1] + 1e-9) / dt)))
    if last - first + 1 < 2:
        raise SchemaError(where, field, window,
                          f"a window holding at least two log samples (one every {dt:g} s, "
                          f"at 0 .. {(n - 1) * dt:g} s; this one holds {max(0, last - first + 1)})")


def _check_events(cfg: dict, where: str, dt: float, n: int) -> None:
    """Events must happen within the run: a step or fault before ``duration_s``, and a
    measurement delay that leaves the controller a measurement before the window ends."""
    T = cfg["duration_s"]
    times = [(f"disturbance.{i}.time_s", d["time_s"]) for i, d in enumerate(cfg["disturbance"])
             if d["kind"] == "step"]
    times += [(f"faults.{k}.time_s", cfg["faults"][k]["time_s"]) for k in ("rotor_loss", "payload")]
    for field, t in times:
        if t is not None and t >= T:
            raise SchemaError(where, field, t, f"< duration_s = {T:g} s (the run ends before it)")
    lat, t1 = cfg["faults"]["latency_steps"], cfg["metrics_window_s"][1]
    if lat * dt >= t1 - 1e-9 * dt:
        steps = int(round(t1 / dt))
        raise SchemaError(where, "faults.latency_steps", lat,
                          f"fewer than the {steps} control steps up to the metrics window's "
                          f"end ({t1:g} s at control_rate_hz = {cfg['control_rate_hz']:g}): "
                          "a longer delay shows the controller only the initial state")


def _check_faults(cfg: dict, vehicle: QuadParams, where: str) -> None:
    """Faults that need the rigid-body plant (and its rotors) say so when misplaced."""
    f = cfg["faults"]
    for name in ("rotor_loss", "payload"):
        if f[name]["time_s"] is not None and cfg["plant"] != "rigid":
            raise SchemaError(where, f"faults.{name}.time_s", f[name]["time_s"],
                              "only with plant = 'rigid' (the MuJoCo plant has its own model)")
    if f["rotor_loss"]["time_s"] is None:
        return
    if not float(vehicle.rotors):
        raise SchemaError(where, "faults.rotor_loss.time_s", f["rotor_loss"]["time_s"],
                          "only on a vehicle with rotors (preset 'hummingbird' or "
                          "vehicle.rotors); this one has a wrench actuator")
    n = int(np.shape(vehicle.allocation)[1])
    if f["rotor_loss"]["rotor"] >= n:
        raise SchemaError(where, "faults.rotor_loss.rotor", f["rotor_loss"]["rotor"],
                          f"a rotor index 0..{n - 1} (the vehicle's rotor order)")


def _validate_disturbance(data, where: str, name: str) -> dict:
    """One ``[[disturbance]]`` table; a table that is another kind's (its fields, all of
    that kind's required ones among them) names ``kind`` as the wrong field."""
    if isinstance(data, dict) and isinstance(data.get("kind"), str) \
            and data["kind"] in DISTURBANCE_KINDS:
        kind, keys = data["kind"], set(data) - {"kind"}
        unknown = sorted(keys - set(DISTURBANCE_KINDS[kind]))
        fits = sorted(k for k, schema in DISTURBANCE_KINDS.items()
                      if k != kind and keys <= set(schema)
                      and {f for f, s in schema.items() if s.default is REQUIRED} <= keys)
        if unknown and fits:
            raise SchemaError(where, f"{name}.kind", kind,
                              f"one of {fits}, whose fields the table has (kind '{kind}' has "
                              f"no field {unknown[0]!r})")
    return _validate_kind(DISTURBANCE_KINDS, data, where, name)


def _check_disturbances(cfg: dict, where: str) -> None:
    """Checks across a term's fields: gust counts and amplitudes, pulses, turbulence size."""
    T, dryden = cfg["duration_s"], []
    for i, d in enumerate(cfg["disturbance"]):
        name = f"disturbance.{i}"
        if d["kind"] == "gusts":
            if T / d["mean_interval_s"] > MAX_GUSTS:
                raise SchemaError(where, f"{name}.mean_interval_s", d["mean_interval_s"],
                                  f">= duration_s / {MAX_GUSTS} (at most {MAX_GUSTS} gusts)")
            need, other = (("amplitude_N", "amplitude_Nm") if d["target"] == "force"
                           else ("amplitude_Nm", "amplitude_N"))
            if d[other] is not None:
                raise SchemaError(where, f"{name}.{other}", d[other],
                                  f"absent with target = '{d['target']}' (which takes {need}; "
                                  "amplitude_N: force gusts, amplitude_Nm: torque gusts)")
            if d[need] is None:
                raise SchemaError(where, f"{name}.{need}", REQUIRED,
                                  f"a number >= 0 (required with target = '{d['target']}')")
        elif d["kind"] == "step" and d["end_s"] is not None and d["end_s"] <= d["time_s"]:
            raise SchemaError(where, f"{name}.end_s", d["end_s"],
                              f"> time_s = {d['time_s']:g} (the pulse is on [time_s, end_s)), "
                              "or absent (the step stays on)")
        elif d["kind"] == "wind" and d["turbulence"] == "dryden":
            dryden.append((turbulence.grid_step(d), i))
    if dryden:
        step, i = min(dryden)
        n = turbulence.n_samples(T, step)
        if n > turbulence.MAX_SAMPLES:
            raise SchemaError(where, f"disturbance.{i}.length_scale_m",
                              cfg["disturbance"][i]["length_scale_m"],
                              f"scale lengths giving at most {turbulence.MAX_SAMPLES} table "
                              f"samples over duration_s (grid step min(L) / airspeed / "
                              f"{turbulence.STEPS_PER_TIME_SCALE} = {step:g} s needs {n})")


def _wind_drag(cfg: dict, vehicle: QuadParams, where: str):
    """The drag a ``wind`` term acts through (N s/m, world axes); refuses a wind with none.

    Rigid plant: the vehicle's linear drag ``D`` (the wind force is ``D w``).
    MuJoCo plant: zeros (no body drag; the plant feeds the wind to RotorS's
    rotor drag, which ``manipulator.rotor_drag = true`` must switch on).
    """
    winds = [i for i, d in enumerate(cfg["disturbance"]) if d["kind"] == "wind"]
    if cfg["plant"] == "manipulator":
        if winds and not cfg["manipulator"]["rotor_drag"]:
            raise SchemaError(where, "manipulator.rotor_drag", cfg["manipulator"]["rotor_drag"],
                              f"true with a wind (disturbance.{winds[0]}): the MuJoCo plant "
                              "has no body drag, so the wind acts only through RotorS's "
                              "rotor drag on the air-relative velocity")
        return np.zeros(3)
    drag = np.asarray(vehicle.drag, dtype=float)
    if winds and not np.any(drag > 0.0):
        raise SchemaError(where, "vehicle.drag_Ns_per_m", cfg["vehicle"]["drag_Ns_per_m"],
                          f"> 0 with a wind (disturbance.{winds[0]}): on the rigid plant the "
                          "wind acts only through the linear drag -D (v - w), and this "
                          "vehicle's D is 0; set vehicle.drag_Ns_per_m > 0")
    return drag


def _validate_kind(kinds: dict, data, where: str, name: str, extra: dict | None = None) -> dict:
    if not isinstance(data, dict):
        raise SchemaError(where, name, data, "a table")
    kind = data.get("kind", REQUIRED)
    if not isinstance(kind, str) or kind not in kinds:
        raise SchemaError(where, f"{name}.kind", kind,
                          f"one of {sorted(kinds)}", closest(kind, kinds))
    schema = {"kind": Field("str", choices=tuple(kinds)), **kinds[kind], **(extra or {})}
    return validate(schema, data, where, name + ".")


def _vehicle(v: dict, where: str) -> QuadParams:
    """The plant's parameters: a preset with overrides, or a physical description."""
    given = {k: val for k, val in v.items() if val is not None and not k.startswith("model_")}
    if v["preset"] is None:
        if v["mass_kg"] is None:
            raise SchemaError(where, "vehicle.preset", None, f"one of {list(PRESETS)}, or a "
                              "physical description: mass_kg, inertia_kgm2 and rotors (or "
                              "thrust_max_N and moment_max_Nm for a wrench actuator)")
        given.setdefault("inertia_kgm2", None)
        try:
            params, _ = physical_params(**given)
        except ValidationError as exc:
            raise exc.replace(where=where, field=f"vehicle.{exc.field}") from None
        return params
    for key in VEHICLE_PHYSICAL:
        if v[key] is not None:
            raise SchemaError(where, f"vehicle.{key}", v[key], "only without vehicle.preset "
                              "(a physical description of the vehicle)")
    keys = {"mass_kg": "mass", "inertia_kgm2": "J", "drag_Ns_per_m": "drag",
            "thrust_min_N": "thrust_min", "thrust_max_N": "thrust_max",
            "moment_max_Nm": "moment_max", "gravity_m_s2": "g"}
    over = {keys[k]: val for k, val in given.items() if k in keys}
    try:  # the same validator as a physical description's (psta.vehicles.validity)
        return preset(v["preset"], **over)
    except ValidationError as exc:  # in preset()'s names: the scenario's again
        exc = exc.renamed({name: key for key, name in keys.items()})
        raise exc.replace(where=where, field=f"vehicle.{exc.field}",
                          allowed=exc.allowed + f" (vehicle.preset = '{v['preset']}')") from None
    except ValueError as exc:
        raise SchemaError(where, "vehicle", given, str(exc)) from exc


def _hover_initial(vehicle: QuadParams, p, v, rpy, w) -> QuadState:
    """The run's first state, hovering (:func:`~psta.vehicles.quadrotor.hover_start`: no
    spin-up transient) at position ``p`` (m), velocity ``v`` (m/s), ZYX Euler angles ``rpy``
    (rad) and body rates ``w`` (rad/s): computed in NumPy and moved to the device at once,
    where eager JAX compiled and ran some thirty small programs (and a jitted one traced the
    plant's functions in 64-bit mode, which JAX's tracing caches then hand a float32 trace)."""
    host = jax.tree_util.tree_map(np.asarray, vehicle)
    return jax.device_put(hover_start(host, quad_state(p=p, v=v, rpy=rpy, w=w, xp=np), xp=np))


def _model(vehicle: QuadParams, v: dict) -> QuadParams:
    """The nominal model: the plant with ``model_mass_kg`` / ``model_inertia_kgm2`` if given."""
    out = vehicle
    if v["model_mass_kg"] is not None:
        out = out._replace(mass=jax.device_put(np.float64(v["model_mass_kg"])))
    if v["model_inertia_kgm2"] is not None:
        out = out._replace(J=jax.device_put(np.diag(np.asarray(v["model_inertia_kgm2"],
                                                                np.float64))))
    return out


def _trajectory(t: dict, where: str) -> trajectories.Trajectory:
    """The validated ``[trajectory]`` table as ``t -> Reference``.

    The yaw profile (``yaw_mode``) is applied on the trajectory's own clock,
    before :func:`~psta.scenarios.trajectories.time_warp`, so the warp's
    chain rule scales the yaw rate with the position derivatives
    (``yaw_rate = psi'(tau) tau'``); during ``hover_s`` the yaw holds its
    start value.
    """
    kind, mode = t["kind"], t["yaw_mode"]
    if (mode == "rate") != (t["yaw_rate_rad_s"] is not None):
        raise SchemaError(where, "trajectory.yaw_rate_rad_s", t["yaw_rate_rad_s"],
                          "a turn rate in rad/s with yaw_mode = 'rate', and only there "
                          f"(yaw_mode is '{mode}')")

    def points(n_segments: int) -> np.ndarray:
        pts = t["points_m"]
        ok = (isinstance(pts, list) and len(pts) == n_segments + 1
              and all(isinstance(q, list) and len(q) == 3 and all(
                  isinstance(x, int | float) and not isinstance(x, bool)
                  and abs(x) <= POSITION_LIMIT_M for x in q) for q in pts))
        if not ok:
            raise SchemaError(where, "trajectory.points_m", pts,
                              "len(durations_s) + 1 points of 3 finite numbers within "
                              f"+-{POSITION_LIMIT_M:g} m")
        return np.asarray(pts, float)

    yaw = t["yaw_rad"]
    span, period = (0.0, 0.0), None  # where it moves / its period (yaw_mode = "velocity")
    if kind == "hover":
        tr = trajectories.hover(t["point_m"], yaw)
    elif kind == "circle":
        tr = trajectories.circle(t["center_m"], t["radius_m"], t["frequency_hz"], yaw)
    elif kind == "ellipse":
        tr = trajectories.harmonic(t["center_m"], t["cos_axis_m"], t["sin_axis_m"],
                                   t["frequency_hz"], yaw)
    elif kind == "lemniscate":
        tr = trajectories.lemniscate(t["center_m"], t["size_m"], t["frequency_hz"], yaw)
    elif kind == "helix":
        tr = trajectories.helix(t["center_m"], t["radius_m"], t["frequency_hz"],
                                t["climb_rate_m_s"], yaw)
    elif kind == "waypoints":
        pts = points(len(t["durations_s"]))
        tr = trajectories.waypoints(pts, t["durations_s"], yaw)
        span = (0.0, float(np.sum(t["durations_s"])))
    elif kind == "minimum_snap":
        pts = points(len(t["durations_s"]))
        try:
            tr = trajectories.minimum_snap(pts, t["durations_s"], yaw)
        except ValueError as exc:
            raise SchemaError(where, "trajectory.durations_s", t["durations_s"],
                              f"segment durations of comparable length ({exc})") from exc
        span = (0.0, float(np.sum(t["durations_s"])))
    else:  # csv
        samples = trajectory_file.read_samples(t["file"], where, "trajectory.file",
                                               POSITION_LIMIT_M)
        if yaw is not None and samples.yaw is not None and mode == "constant":
            raise SchemaError(where, "trajectory.yaw_rad", yaw,
                              f"not given: {t['file']} has a yaw column, which yaw_mode = "
                              "'constant' follows")
        if yaw is None:
            yaw = float(samples.yaw[0]) if samples.yaw is not None and mode == "velocity" \
                else 0.0
        off = t["time_offset_s"]
        tr = trajectories.sampled(samples, yaw, off)
        span = (float(samples.t[0] - off), float(samples.t[-1] - off))
    if kind in ("circle", "ellipse", "lemniscate", "helix"):
        period = 1.0 / t["frequency_hz"]
    if mode == "rate":
        tr = yaw_profiles.with_yaw_rate(tr, yaw, t["yaw_rate_rad_s"])
    elif mode == "velocity":
        tr = yaw_profiles.facing_velocity(tr, *span, period, t["yaw_min_speed_m_s"], yaw)
    return trajectories.time_warp(tr, t["hover_s"], t["ramp_s"])
