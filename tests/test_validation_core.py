"""One validation error: every refused value raises psta.core.errors.ValidationError, whose
message names where, the field, the value, what is allowed and the name probably meant.

Oracles: the error's fields against the value given on each path (scenario file, vehicle,
law, public API, gains, sweep spec, command line, output folder), and the message built
from them; the older names are the same class.
"""

from __future__ import annotations

import pickle

import pytest

import psta
from psta.core.errors import ValidationError, shown
from psta.schema import SchemaError
from psta.vehicles.validity import PhysicalError


def test_the_older_names_are_the_one_class():
    """GIVEN the names callers catch THEN they are one class, a ValueError, exported."""
    assert SchemaError is PhysicalError is ValidationError is psta.ValidationError
    assert issubclass(ValidationError, ValueError)


def test_the_message_names_where_field_value_allowed_and_suggestion():
    """GIVEN the parts of an error THEN the message is built from them, one line, and the
    error survives pickling (a Dask worker's) and a caller's restatement with its parts."""
    exc = ValidationError("scenario a.toml", "trajectory.kind", "circel\n", "one of ['circle']",
                          "circle")
    assert str(exc) == ("scenario a.toml field 'trajectory.kind': 'circel\\n'; allowed: one of "
                        "['circle']; did you mean 'circle'?")
    back = pickle.loads(pickle.dumps(exc))
    assert (type(back), str(back), back.field, back.suggestion) == (
        ValidationError, str(exc), "trajectory.kind", "circle")
    moved = exc.replace(where="scenario b.toml")
    assert str(moved) == str(exc).replace("a.toml", "b.toml")
    assert str(ValidationError("", "mass", 0, "> 0").renamed({"mass": "mass_kg"})) == \
        "field 'mass_kg': 0; allowed: > 0"


def _vehicle(**kw):
    return psta.Vehicle(**{"mass_kg": 1.0, "inertia_kgm2": [0.01, 0.01, 0.02],
                           "rotors": "quadx", "arm_m": 0.2, "kf": 1e-5, "km": 0.016,
                           "rotor_speed_max_rad_s": 1000.0, **kw})


def _scenario_kind(tmp_path):
    from psta.scenarios.loader import load_scenario

    path = tmp_path / "s.toml"
    path.write_text('extends = "hummingbird-circle"\n[trajectory]\nkind = "circel"\n')
    load_scenario(str(path))


def _gains():
    from psta.controllers.base import check_gains

    check_gains("psta", {"positon": {"K": 1.0}}, "scenario x")


def _sweep_sample():
    from psta.experiments.variants import make_variant
    from psta.scenarios.loader import load_scenario

    make_variant(load_scenario("paper-circle"), {"vehicle.mass_scale": 1.2})  # T/W is 1.07


def _preset():
    from psta.vehicles.presets import preset

    preset("papr")


def _out_folder():
    from psta.outdir import check_out

    check_out("/", "run")


CASES = [  # (what raises, field, value, suggestion)
    ("scenario file", _scenario_kind, "trajectory.kind", "circel", "circle"),
    ("psta.Vehicle", lambda _: _vehicle(mass_kg=-1.0), "mass_kg", -1.0, None),
    ("psta.Vehicle rotors", lambda _: _vehicle(rotors="quadz"), "rotors", "quadz", "quadx"),
    ("a preset", lambda _: _preset(), "preset", "papr", "paper"),
    ("a law", lambda _: psta.PSTA(K=-20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3), "K", -20,
     None),
    ("a law's option", lambda _: psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3,
                                           scheme="implict"), "scheme", "implict", "implicit"),
    ("make_controller", lambda _: psta.make_controller("pstaa", _vehicle(), 200.0), "name",
     "pstaa", "psta"),
    ("make_controller rate", lambda _: psta.make_controller("psta", _vehicle(), 0.0), "rate_hz",
     0.0, None),
    ("controller gains", lambda _: _gains(), "psta.positon", {"K": 1.0}, "position"),
    ("a sweep sample", lambda _: _sweep_sample(), "vehicle.thrust_max_N", 40.0, None),
    ("an output folder", lambda _: _out_folder(), "--out", "/", None),
]


@pytest.mark.parametrize(("what", "fn", "field", "value", "suggestion"), CASES,
                         ids=[c[0] for c in CASES])
def test_every_path_raises_the_one_error_naming_its_parts(tmp_path, what, fn, field, value,
                                                          suggestion):
    """GIVEN a refused value on each path of the package
    THEN a ValidationError whose field, value and suggestion are the ones given and whose
    message shows each of them and what is allowed."""
    with pytest.raises(ValidationError) as info:
        fn(tmp_path)
    exc = info.value
    assert (exc.field, exc.suggestion) == (field, suggestion)
    assert exc.value == value
    msg = str(exc)
    assert f"field '{field}': {shown(exc.value)}; allowed: {exc.allowed}" in msg
    assert exc.allowed and ((f"did you mean '{suggestion}'?" in msg) == (suggestion is not None))
