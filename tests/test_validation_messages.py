"""Error messages name the real cause and the file holding the value, echo values briefly,
escape control characters and suggest the intended name; the issues' tracebacks are gone."""

from __future__ import annotations

import json

import pytest

from psta.cli import main
from psta.scenarios.loader import build_scenario, load_scenario
from psta.scenarios.sources import MAX_EXTENDS, apply_overrides, read_source
from psta.schema import SHOWN_CHARS, SchemaError, shown


def _chain(tmp_path, n: int):
    """Files s0 -> s1 -> ... -> s{n-1} -> hummingbird-circle (n extends through files)."""
    for i in range(n):
        base = f"s{i + 1}.toml" if i + 1 < n else "hummingbird-circle"
        (tmp_path / f"s{i}.toml").write_text(f'extends = "{base}"\n')
    return str(tmp_path / "s0.toml")


def test_a_deep_extends_chain_is_refused_as_deep_not_as_a_cycle(tmp_path):
    """GIVEN a 10-level extends chain THEN refused naming the depth limit 8 and the file where
    the chain exceeds it, not a cycle; 8 levels load."""
    with pytest.raises(SchemaError) as exc:
        load_scenario(_chain(tmp_path, 10))
    msg = str(exc.value)
    assert f"at most {MAX_EXTENDS} extends" in msg and "cycle" not in msg
    assert msg.startswith(f"scenario {tmp_path / f's{MAX_EXTENDS}.toml'} field 'extends'")
    load_scenario(_chain(tmp_path, MAX_EXTENDS))


def test_a_cycle_is_named_a_cycle(tmp_path):
    """GIVEN a.toml -> b.toml -> ./a.toml THEN refused as a cycle (the same file, however
    its path is spelt)."""
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "./a.toml"\n')
    with pytest.raises(SchemaError, match="cycle"):
        load_scenario(str(tmp_path / "a.toml"))


def test_an_error_in_a_base_file_is_reported_under_that_file(tmp_path):
    """GIVEN top.toml extending base.toml, whose radius is negative
    THEN the error names base.toml (extended by top.toml); when --set gives the bad value,
    the error is the scenario given's; an error in top.toml is top.toml's."""
    base, top = tmp_path / "base.toml", tmp_path / "top.toml"
    base.write_text('extends = "hummingbird-circle"\n[trajectory]\nradius_m = -1.0\n')
    top.write_text('extends = "base.toml"\nname = "top"\n')
    with pytest.raises(SchemaError) as exc:
        load_scenario(str(top))
    assert str(exc.value).startswith(f"scenario {base} (extended by {top}) field "
                                     "'trajectory.radius_m'")
    with pytest.raises(SchemaError) as exc:
        load_scenario(str(top), ["trajectory.radius_m=-2"])
    assert str(exc.value).startswith(f"scenario {top} field 'trajectory.radius_m': -2")
    top.write_text('extends = "base.toml"\nname = "top"\n[trajectory]\nradius_m = -3.0\n')
    with pytest.raises(SchemaError) as exc:
        load_scenario(str(top))
    assert str(exc.value).startswith(f"scenario {top} field 'trajectory.radius_m': -3")


def test_a_huge_value_is_echoed_briefly_with_its_shape():
    """GIVEN a 1,000,000-element position_m THEN the message is one short line: at most
    SHOWN_CHARS of the value, then its length."""
    big = [1.0] * 1_000_000
    with pytest.raises(SchemaError) as exc:
        build_scenario({**read_source("hummingbird-circle")[0], "initial": {"position_m": big}})
    msg = str(exc.value)
    assert "(a list of 1000000 items)" in msg and len(msg) < 400
    assert shown([[1, 2, 3]] * 500).endswith("... (a list of shape 500 x 3)")
    assert shown("x" * 200) == "'" + "x" * (SHOWN_CHARS - 4) + "... (a string of 200 characters)"
    assert shown([1.5, 2.5, 3.5]) == "[1.5, 2.5, 3.5]"


def test_control_characters_are_escaped_and_refused_in_names():
    """GIVEN a scenario name with a newline or NUL THEN refused (it names the run in one-line
    summaries), and the message itself stays one line; an unknown key with a control
    character is echoed escaped."""
    for name in ("a\nb", "x\u0000y"):
        with pytest.raises(SchemaError) as exc:
            load_scenario("hummingbird-circle", [f"name={json.dumps(name)}"])  # TOML escapes
        msg = str(exc.value)
        assert exc.value.field == "name" and "\n" not in msg and "\x00" not in msg
        assert "control characters" in msg
    with pytest.raises(SchemaError) as exc:
        build_scenario({**read_source("hummingbird-circle")[0], "na\nme\x07": 1})
    assert "na\\nme\\x07" in str(exc.value) and "\n" not in str(exc.value)


def test_a_misspelt_scenario_gets_a_suggestion(tmp_path, capsys):
    """GIVEN `psta run paper-circel` THEN exit 2, one line with "did you mean
    'paper-circle'", and a misspelt trajectory kind gets one too."""
    out = tmp_path / "out"
    assert main(["run", "paper-circel", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'paper-circle'?" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    with pytest.raises(SchemaError, match="did you mean 'circle'"):
        load_scenario("hummingbird-circle", ['trajectory.kind="circel"'])


#: the tracebacks of issues 20 and 25, each now an exit-2 line naming the field
ISSUE_CASES = [
    (["--set", "trajectory={kind = {a = 1}, radius_m = 1.0, frequency_hz = 0.2}"],
     "trajectory.kind"),
    (["--set", 'trajectory.kind=["circle"]'], "trajectory.kind"),
    (["--set", "trajectory.kind={a=1}"], "trajectory.kind"),
    (["--set", "initial.position_m.0.1=3"], "initial.position_m.0.1"),
    (["--set", "disturbance=[{kind=[1]}]"], "disturbance.0.kind"),
    (["--set", "disturbance=[{kind = {a = 1}}]"], "disturbance.0.kind"),
    (["--set", 'vehicle={mass_kg = 1.0, inertia_kgm2 = [0.01, 0.01, 0.02], rotors = 4}'],
     "vehicle.rotors"),
]


@pytest.mark.parametrize("argv,field", ISSUE_CASES)
def test_the_issues_tracebacks_are_exit_2_lines(tmp_path, capsys, argv, field):
    """GIVEN each input that ended in a traceback (issues 20 and 25)
    WHEN `psta run` starts THEN exit 2, one line naming the field, no output folder."""
    out = tmp_path / "out"
    assert main(["run", "hummingbird-circle", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("psta: error: ") and f"'{field}'" in err
    assert not out.exists()


@pytest.mark.parametrize("item", ["initial.position_m.0.1=3", "name.x=1", "seed.0=1",
                                  "disturbance.0.kind.x=1", "a.b.0=1"])
def test_set_paths_through_scalars_are_named(item):
    """GIVEN --set paths through a value (a number, a string) or into a missing list
    THEN a SchemaError naming the key, never a TypeError."""
    data = {"initial": {"position_m": [1.0, 2.0, 3.0]}, "name": "n", "seed": 0,
            "disturbance": [{"kind": "constant"}]}
    with pytest.raises(SchemaError) as exc:
        apply_overrides(data, [item])
    assert exc.value.field == item.partition("=")[0]
