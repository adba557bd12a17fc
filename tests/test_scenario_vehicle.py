"""A scenario's ``[vehicle]`` as a physical description, and ``extends`` replacing tables."""

import numpy as np
import pytest

import psta
from psta.scenarios.loader import load_scenario
from psta.schema import SchemaError

PHYSICAL = """
extends = "hummingbird-circle"
name = "physical"
replace = ["vehicle"]
[vehicle]
mass_kg = 1.2
inertia_kgm2 = [[0.012, 0.0, 0.0], [0.0, 0.012, 0.0], [0.0, 0.0, 0.021]]
rotors = "quadx"
arm_m = 0.18
kf = 1.1e-5
km = 0.016
rotor_speed_max_rad_s = 900.0
motor_time_constant_s = [0.02, 0.03]
"""


def _write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_physical_vehicle_equals_the_public_api_vehicle(tmp_path):
    """GIVEN a [vehicle] table with mass, full inertia and a quad-X layout
    WHEN the scenario loads
    THEN its plant parameters equal psta.Vehicle's for the same description, to the bit."""
    sc = load_scenario(_write(tmp_path, PHYSICAL))
    v = psta.Vehicle(mass_kg=1.2, inertia_kgm2=np.diag([0.012, 0.012, 0.021]), rotors="quadx",
                     arm_m=0.18, kf=1.1e-5, km=0.016, rotor_speed_max_rad_s=900.0,
                     motor_time_constant_s=(0.02, 0.03))
    for name, a, b in zip(v.params._fields, sc.vehicle, v.params, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    assert sc.vehicle_name is None


def test_rotor_list_as_array_of_tables(tmp_path):
    """GIVEN rotors one by one as [[vehicle.rotors]] tables
    WHEN loaded
    THEN the allocation has one column per rotor and the hover thrust is reachable."""
    rotors = "".join(f"""
[[vehicle.rotors]]
position_m = [{0.2 * np.cos(a):.6f}, {0.2 * np.sin(a):.6f}]
direction = {1 if i % 2 else -1}
kf = 1e-5
km = 0.015
""" for i, a in enumerate(np.arange(6) * np.pi / 3))
    text = PHYSICAL.split("rotors =")[0] + "rotor_speed_max_rad_s = 900.0\n" + rotors
    sc = load_scenario(_write(tmp_path, text))
    assert np.shape(sc.vehicle.allocation) == (4, 6)
    assert float(sc.vehicle.thrust_max) == pytest.approx(6 * 1e-5 * 900.0**2)


@pytest.mark.parametrize("override,field", [
    ("vehicle.kf=-1.0", "vehicle.kf"),
    ('vehicle.rotors="quadz"', "vehicle.rotors"),
    ("vehicle.inertia_kgm2=[1.0, 2.0]", "vehicle.inertia_kgm2"),
    ("vehicle.inertia_kgm2=[[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
     "vehicle.inertia_kgm2"),
    ('vehicle.preset="hummingbird"', "vehicle.rotors"),
    ("faults.rotor_loss.rotor=4", "faults.rotor_loss.rotor"),
])
def test_physical_vehicle_errors_name_the_field(tmp_path, override, field):
    """GIVEN a bad physical field (or one next to a preset)
    WHEN loaded
    THEN the SchemaError names that field."""
    extra = ["faults.rotor_loss.time_s=1.0"] if "rotor_loss" in override else []
    with pytest.raises(SchemaError) as exc:
        load_scenario(_write(tmp_path, PHYSICAL), [override, *extra])
    assert exc.value.field == field


def test_rotor_loss_on_a_physical_vehicle_runs(tmp_path):
    """GIVEN a physically described quad-X with rotor 3 at 80 % from 1 s
    WHEN loaded
    THEN it is accepted (rotor faults need rotors, not a preset's name)."""
    sc = load_scenario(_write(tmp_path, PHYSICAL), ["faults.rotor_loss.time_s=1.0",
                                                    "faults.rotor_loss.rotor=3"])
    assert sc.config["faults"]["rotor_loss"]["rotor"] == 3


def test_missing_vehicle_description_is_explained(tmp_path):
    """GIVEN a [vehicle] table with neither a preset nor a mass
    WHEN loaded
    THEN the error names vehicle.preset and says what a physical description needs."""
    with pytest.raises(SchemaError, match="physical description") as exc:
        load_scenario(_write(tmp_path, PHYSICAL.replace("mass_kg = 1.2\n", "")))
    assert exc.value.field == "vehicle.preset"


def test_extends_switches_the_trajectory_kind(tmp_path):
    """GIVEN a file extending the circle scenario with a hover trajectory
    WHEN loaded
    THEN the trajectory is the child's table alone (no circle keys left over)."""
    sc = load_scenario(_write(tmp_path, 'extends = "paper-circle"\nname = "h"\n'
                              '[trajectory]\nkind = "hover"\npoint_m = [0.0, 0.0, 2.0]\n'))
    assert sc.config["trajectory"]["kind"] == "hover"
    assert "radius_m" not in sc.config["trajectory"]
    np.testing.assert_allclose(np.asarray(sc.trajectory(3.0).p), [0.0, 0.0, 2.0])


def test_extends_replace_drops_the_base_table(tmp_path):
    """GIVEN replace = ["controllers.psta"] and a new [controllers.psta] table
    WHEN loaded
    THEN the base's psta keys are gone and its other controller tables stay."""
    sc = load_scenario(_write(tmp_path, 'extends = "paper-circle"\nname = "r"\n'
                              'replace = ["controllers.psta"]\n[controllers.psta]\n'
                              'omega_d_source = "reference"\n'))
    assert sc.gains("psta") == {"omega_d_source": "reference"}
    assert sc.gains("psmc")["omega_d_source"] == "command"


@pytest.mark.parametrize("text,match", [
    ('extends = "paper-circle"\nname = "r"\nreplace = ["trajectory"]\n', "tables this file"),
    ('extends = "paper-circle"\nname = "r"\nreplace = "trajectory"\n', "an array"),
    ('name = "r"\nreplace = ["trajectory"]\n', "only in a file that extends"),
])
def test_bad_replace_is_refused(tmp_path, text, match):
    """GIVEN a replace list naming a table the file does not give, not a list, or no extends
    WHEN loaded
    THEN the error names 'replace'."""
    with pytest.raises(SchemaError, match=match) as exc:
        load_scenario(_write(tmp_path, text))
    assert exc.value.field == "replace"
