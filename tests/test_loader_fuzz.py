"""Fuzzing the scenario loader: any file content gives a scenario or a SchemaError."""

import tomllib

from hypothesis import given, settings
from hypothesis import strategies as st

from psta.scenarios.loader import build_scenario, load_scenario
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
from psta.scenarios.sources import apply_overrides, read_source
from spec_checks import accepted_or_schema_error, put_at, values

KEYS = ["name", "duration_s", "control_rate_hz", "plant_substeps", "metrics_window_s", "seed",
        "plant", "vehicle", "initial", "trajectory", "disturbance", "controllers", "manipulator",
        "metrics_periods_s", "description"]


@settings(max_examples=150)
@given(data=st.dictionaries(st.sampled_from(KEYS), values, max_size=8))
def test_any_structure_is_a_scenario_or_a_schema_error(data):
    base, _ = read_source("paper-circle")
    accepted_or_schema_error(lambda: build_scenario({**base, **data}))
    accepted_or_schema_error(lambda: build_scenario(data))


@settings(max_examples=150)
@given(text=st.text(max_size=300))
def test_any_file_text_is_a_scenario_or_a_schema_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "s.toml"
    path.write_text(text)
    accepted_or_schema_error(lambda: load_scenario(str(path)))


@settings(max_examples=100)
@given(raw=st.binary(max_size=200))
def test_binary_files_are_refused_cleanly(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("fuzz") / "b.toml"
    path.write_bytes(raw)
    accepted_or_schema_error(lambda: load_scenario(str(path)))


@settings(max_examples=150)
@given(key=st.text(max_size=20), value=st.text(max_size=20))
def test_any_set_override_is_accepted_or_named(key, value):
    accepted_or_schema_error(lambda: load_scenario("paper-circle", [f"{key}={value}"]))


@given(toml=st.sampled_from([
    'extends = "paper-circle"\nextends = 1', 'extends = 5', 'extends = "nope.toml"',
    "extends = 'paper-circle'\n[trajectory]\nkind = 'waypoints'\npoints_m = 'x'\n"
    "durations_s = [1]",
    "extends = 'paper-circle'\n[[disturbance]]\nkind = 'gusts'\namplitude_N = 1\n"
    "mean_interval_s = 1e-300",
    "extends = 'paper-circle'\nduration_s = 86400\n[[disturbance]]\nkind = 'gusts'\n"
    "amplitude_N = 1\nmean_interval_s = 0.01",
]))
def test_tricky_files(tmp_path_factory, toml):
    path = tmp_path_factory.mktemp("fuzz") / "t.toml"
    path.write_text(toml)
    accepted_or_schema_error(lambda: load_scenario(str(path)))


def test_overrides_never_crash_on_nested_paths():
    base = tomllib.loads("a = 1\n[b]\nc = [1, 2]")
    for item in ("a.x=1", "b.c.5=1", "b.c.x=1", "=1", "b..c=1"):
        accepted_or_schema_error(lambda item=item: apply_overrides(base, [item]))


def _schema_paths(tree: dict, prefix: str = ""):
    for key, spec in tree.items():
        yield prefix + key
        if isinstance(spec, dict):
            yield from _schema_paths(spec, f"{prefix}{key}.")


#: every field and table of the scenario schema, with one trajectory and disturbance term
FIELD_PATHS = sorted({*_schema_paths({**TOP, "vehicle": VEHICLE, "initial": INITIAL,
                                      "manipulator": MANIPULATOR, "faults": FAULTS}),
                      *(f"trajectory.{k}" for kind in TRAJECTORY_KINDS.values()
                        for k in (*kind, *START, "kind")),
                      *(f"disturbance.0.{k}" for kind in DISTURBANCE_KINDS.values()
                        for k in (*kind, "kind"))})


@settings(max_examples=200)
@given(path=st.sampled_from(FIELD_PATHS), value=values)
def test_any_value_in_any_field_is_accepted_or_named(path, value):
    """A table, list, string or number where a scalar or string is expected (the shape that
    found `[trajectory] kind = {...}`), in every field, tables and arrays of tables too."""
    base, _ = read_source("hummingbird-circle")
    base = {**base, "disturbance": [{"kind": "constant"}]}
    accepted_or_schema_error(lambda: build_scenario(put_at(base, path, value)))


@settings(max_examples=150)
@given(path=st.sampled_from(FIELD_PATHS),
       tail=st.lists(st.sampled_from(["0", "1", "2", "kind", "x"]), max_size=3),
       value=st.sampled_from(["3", "{a = 1}", "[1]", "[[1, 2]]", '"x"', "true", "[{kind=[1]}]"]))
def test_set_paths_through_scalars_and_lists_are_accepted_or_named(path, tail, value):
    """`--set` keys running through scalars and into lists (`initial.position_m.0.1=3`)."""
    key = ".".join([path, *tail])
    accepted_or_schema_error(lambda: load_scenario("hummingbird-circle", [f"{key}={value}"]))
