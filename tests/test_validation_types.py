"""Every field of the scenario schema, given a value of every wrong type, is refused by name.

The cases are generated from the schema itself (:mod:`psta.scenarios.schema` and each
registered controller's gain schema): for every field a value of each type the field does
not take (integer, float, string, list, table, boolean) goes into a scenario file and, as a
second way in, through ``--set``.  Every case must raise :class:`~psta.schema.SchemaError`
naming that field (the CLI turns it into exit code 2); a handful run through the real CLI.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from psta.controllers.base import REGISTRY, controller_names
from psta.scenarios import schema as sch
from psta.scenarios.loader import build_scenario, load_scenario
from psta.scenarios.sources import read_source
from psta.schema import Field, SchemaError
from spec_checks import put_at

#: one value of each TOML type, as Python data and as a TOML literal
PROBES = {"int": (7, "7"), "float": (0.5, "0.5"), "string": ("x", '"x"'),
          "list": ([1], "[1]"), "table": ({"a": 1}, "{a = 1}"), "bool": (True, "true")}
#: the probe types each field kind accepts (a list of numbers is probed with ["x"])
TAKES = {"float": {"int", "float"}, "int": {"int"}, "str": {"string"}, "bool": {"bool"},
         "floats": {"list"}, "any": set()}
LIST_OF_STRINGS = (["x"], '["x"]')

#: the least each trajectory / disturbance kind needs besides its defaults
TRAJECTORY_BASES = {
    "hover": {}, "circle": {"radius_m": 1.0, "frequency_hz": 0.2},
    "ellipse": {"cos_axis_m": [1.0, 0.0, 0.0], "sin_axis_m": [0.0, 1.0, 0.0],
                "frequency_hz": 0.2},
    "lemniscate": {"size_m": 1.0, "frequency_hz": 0.2},
    "waypoints": {"points_m": [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]], "durations_s": [2.0]},
    "helix": {"radius_m": 1.0, "frequency_hz": 0.2, "climb_rate_m_s": 0.1},
    "minimum_snap": {"points_m": [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]],
                     "durations_s": [1.0, 1.0]},
    "csv": {"file": "CSV"},
}
DISTURBANCE_BASES = {"sinusoid": {}, "constant": {}, "step": {"time_s": 1.0},
                     "gusts": {"amplitude_N": 1.0, "mean_interval_s": 1.0}, "wind": {}}
PHYSICAL = {"mass_kg": 1.2, "inertia_kgm2": [0.012, 0.012, 0.021], "rotors": "quadx",
            "arm_m": 0.18, "kf": 1.1e-5, "km": 0.016, "rotor_speed_max_rad_s": 900.0}
ROTORS = [{"position_m": xy, "direction": d, "kf": 1e-5, "km": 0.015}
          for xy, d in (([0.2, 0.0], -1), ([0.0, 0.2], 1), ([-0.2, 0.0], -1), ([0.0, -0.2], 1))]
ROTOR_FIELDS = {"position_m": Field("floats", size=2), "direction": Field("int"),
                "kf": Field("float"), "km": Field("float")}


def _base(tmp: Path) -> dict:
    base, _ = read_source("hummingbird-circle")
    (tmp / "ref.csv").write_text("t,x,y,z\n0,0,0,1\n1,1,0,1\n2,2,0,1\n3,3,0,1\n")
    base["duration_s"], base["metrics_window_s"] = 4.0, [0.0, 4.0]
    return base


def _fields(tree: dict, prefix: str):
    """``(dotted path, Field)`` of every leaf of a (nested) schema, and of its tables."""
    for key, spec in tree.items():
        if isinstance(spec, dict):
            yield prefix + key, None  # the table itself
            yield from _fields(spec, f"{prefix}{key}.")
        else:
            yield prefix + key, spec


def cases(tmp: Path):
    """``(base scenario, path, probe name, value, TOML literal)`` for every field and type."""
    base = _base(tmp)
    csv = str(tmp / "ref.csv")
    groups = [(base, _fields(sch.TOP, "")),
              (base, _fields({k: v for k, v in sch.VEHICLE.items()
                              if k not in sch.VEHICLE_PHYSICAL}, "vehicle.")),
              (base, _fields(sch.INITIAL, "initial.")),
              (base, _fields(sch.FAULTS, "faults.")),
              ({**base, "plant": "manipulator"}, _fields(sch.MANIPULATOR, "manipulator."))]
    physical = {**base, "vehicle": PHYSICAL}
    groups.append((physical, _fields(sch.VEHICLE_PHYSICAL, "vehicle.")))
    rotors = {**base, "vehicle": {**PHYSICAL, "rotors": ROTORS}}
    groups.append((rotors, _fields(ROTOR_FIELDS, "vehicle.rotors.0.")))
    groups.append((rotors, [("vehicle.rotors.0", None)]))
    assert set(TRAJECTORY_BASES) == set(sch.TRAJECTORY_KINDS), "a kind without a base"
    for kind, table in TRAJECTORY_BASES.items():
        table = {k: csv if v == "CSV" else v for k, v in table.items()}
        groups.append(({**base, "trajectory": {"kind": kind, **table}},
                       _fields({**sch.TRAJECTORY_KINDS[kind], **sch.START}, "trajectory.")))
    assert set(DISTURBANCE_BASES) == set(sch.DISTURBANCE_KINDS), "a kind without a base"
    for kind, table in DISTURBANCE_BASES.items():
        sc = {**base, "disturbance": [{"kind": kind, **table}],
              "vehicle": {**base["vehicle"], "drag_Ns_per_m": 0.1}}
        groups.append((sc, _fields(sch.DISTURBANCE_KINDS[kind], "disturbance.0.")))
    for name in controller_names():
        groups.append((base, [(f"controllers.{name}", None),
                              *_fields(REGISTRY[name].schema, f"controllers.{name}.")]))
    tables = ("vehicle", "initial", "trajectory", "faults", "manipulator", "controllers",
              "disturbance.0", "metrics_periods_s", "metrics_periods_s.a")
    sections = [({**base, "disturbance": [{"kind": "constant"}]}, [(k, None) for k in tables])]
    for sc, fields in groups + sections:
        for path, spec in fields:
            takes = TAKES[spec.kind] if spec is not None else {"table"}
            if spec is not None and spec.kind == "floats" and spec.broadcast:
                takes = takes | {"int", "float"}
            for probe, (value, literal) in PROBES.items():
                if probe in takes:
                    continue
                if probe == "list" and spec is not None and spec.kind in ("floats", "any"):
                    value, literal = LIST_OF_STRINGS
                yield sc, path, probe, value, literal


def _toml(value) -> str:
    """A TOML value (inline tables and arrays), for a file of ``key = value`` lines."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return json.dumps(value)


def _file(tmp: Path, tree: dict, name: str = "case") -> str:
    path = tmp / f"{name}.toml"
    path.write_text("".join(f"{json.dumps(k)} = {_toml(v)}\n" for k, v in tree.items()))
    return str(path)


def _names(err: SchemaError, path: str) -> bool:
    """Whether the error is about ``path`` (or a part of it: an item, a key inside it)."""
    field = err.field.replace("[", ".").replace("]", "")
    return field == path or field.startswith(path + ".")


def test_every_base_loads(tmp_path):
    """GIVEN the base scenario of each group of cases WHEN loaded THEN it is valid, so a
    refusal below is about the probed field."""
    seen = set()
    for sc, *_ in cases(tmp_path):
        if id(sc) not in seen:
            seen.add(id(sc))
            build_scenario(sc)
    assert len(seen) > 10


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_every_field_refuses_every_wrong_type_by_name(tmp_path):
    """GIVEN every field of the schema and a value of each type it does not take
    WHEN the value is in the scenario file, or given with --set
    THEN loading raises a SchemaError naming that field (never another exception)."""
    n, wrong, bases = 0, [], {}
    for sc, path, _, value, literal in cases(tmp_path):
        if id(sc) not in bases:
            bases[id(sc)] = _file(tmp_path, sc, f"base{len(bases)}")
        for how, source, over in (("file", _file(tmp_path, put_at(sc, path, value)), []),
                                  ("--set", bases[id(sc)], [f"{path}={literal}"])):
            n += 1
            try:
                load_scenario(source, over)
                wrong.append(f"{how} {path} = {literal}: accepted")
            except SchemaError as err:
                if not _names(err, path):
                    wrong.append(f"{how} {path} = {literal}: names {err.field!r}: {err}")
            except Exception as err:  # the point: nothing else escapes
                wrong.append(f"{how} {path} = {literal}: {type(err).__name__}: {err}")
    assert n > 1000
    assert not wrong, f"{len(wrong)} of {n} cases:\n" + "\n".join(wrong[:60])


@pytest.mark.parametrize("path,literal", [
    ("vehicle.rotors", "4"), ("trajectory.kind", "{a = 1}"),
    ("disturbance", "[{kind = [1]}]"), ("initial.position_m.0.1", "3"),
])
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_the_cli_exits_2_naming_the_field(tmp_path, path, literal):
    """GIVEN a wrong-typed --set value WHEN `psta run` starts THEN one line, exit 2, field
    named, no traceback, no output folder."""
    sc = _file(tmp_path, {**_base(tmp_path), "vehicle": PHYSICAL} if "rotors" in path
               else _base(tmp_path))
    out = tmp_path / "out"
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([str(Path(sys.executable).with_name("psta")), "run", sc, "--set",
                           f"{path}={literal}", "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("psta: error: ") and path.split(".")[0] in \
        lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()
