"""A vehicle that cannot exist or cannot hover is refused, by one validator on every path.

Oracles: a rigid body's principal moments satisfy the triangle inequalities
(``J1 + J2 - J3 = 2 int z^2 dm >= 0``), and a vehicle hovers only when
``thrust_min <= m g <= thrust_max``.  The preset path (``preset(..., **overrides)``, a
scenario's ``[vehicle] preset = ...`` with overrides) and the physical description
(:func:`psta.vehicles.physical.physical_params`, :class:`psta.Vehicle`, a scenario's
physical ``[vehicle]``) must give the same verdict and name the same field.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import psta
from psta.scenarios.loader import load_scenario
from psta.schema import SchemaError
from psta.vehicles.physical import PhysicalError, physical_params
from psta.vehicles.presets import PARAM_NAMES, preset

MASS, G = 3.81, 9.81  # the paper preset's mass and gravity: weight 37.3761 N
WEIGHT = MASS * G

moments = st.floats(1e-4, 1.0)
angles = st.floats(-np.pi, np.pi)


def rotation(a, b, c) -> np.ndarray:
    """Z-Y-X rotation by the three angles (any orthonormal frame will do)."""
    def rz(x):
        return np.array([[np.cos(x), -np.sin(x), 0], [np.sin(x), np.cos(x), 0], [0, 0, 1]])

    def ry(x):
        return np.array([[np.cos(x), 0, np.sin(x)], [0, 1, 0], [-np.sin(x), 0, np.cos(x)]])

    def rx(x):
        return np.array([[1, 0, 0], [0, np.cos(x), -np.sin(x)], [0, np.sin(x), np.cos(x)]])

    return rz(a) @ ry(b) @ rx(c)


def expected_field(J1, J2, J3, tmin, tmax):
    """The field the validator must name (None: a possible vehicle), checked in order:
    the inertia, the thrust range, then the weight within it."""
    big, small = max(J1, J2, J3), J1 + J2 + J3 - max(J1, J2, J3)
    if big > small:
        return "inertia_kgm2"
    if not tmin < tmax or tmin > WEIGHT:
        return "thrust_min_N"
    if tmax < WEIGHT:
        return "thrust_max_N"
    return None


def field_of(fn):
    try:
        fn()
    except PhysicalError as exc:
        return exc.field
    return None


@settings(max_examples=80)
@given(J1=moments, J2=moments, J3=moments, frame=st.tuples(angles, angles, angles),
       tmin=st.floats(-60.0, 60.0), tmax=st.floats(0.5, 80.0))
def test_preset_and_physical_paths_agree_with_the_oracle(J1, J2, J3, frame, tmin, tmax):
    """GIVEN principal moments in any body frame and a thrust range
    WHEN the vehicle is built from the paper preset with overrides, and as a physical
    wrench-actuated description with the same numbers
    THEN both refuse exactly the impossible ones, naming the same field."""
    big, small = max(J1, J2, J3), J1 + J2 + J3 - max(J1, J2, J3)
    assume(abs(big - small) > 1e-6 * big)  # not on the boundary (a flat plate)
    assume(abs(tmin - WEIGHT) > 1e-6 and abs(tmax - WEIGHT) > 1e-6 and abs(tmax - tmin) > 1e-6)
    Q = rotation(*frame)
    J = Q @ np.diag([J1, J2, J3]) @ Q.T
    J = 0.5 * (J + J.T)
    want = expected_field(J1, J2, J3, tmin, tmax)
    by_preset = field_of(lambda: preset("paper", J=J, thrust_min=tmin, thrust_max=tmax))
    by_description = field_of(lambda: physical_params(
        MASS, J, thrust_max_N=tmax, thrust_min_N=tmin, moment_max_Nm=2.0, gravity_m_s2=G))
    assert by_description == want
    assert by_preset == PARAM_NAMES.get(want, want)  # the same field in preset()'s names


@settings(max_examples=25)
@given(J1=moments, J2=moments, J3=moments)
def test_the_scenario_loader_refuses_what_the_validator_refuses(J1, J2, J3):
    """GIVEN principal moments on the hummingbird preset and on a physical description
    WHEN a scenario with them loads
    THEN both load or both raise a SchemaError naming vehicle.inertia_kgm2."""
    big, small = max(J1, J2, J3), J1 + J2 + J3 - max(J1, J2, J3)
    assume(abs(big - small) > 1e-6 * big)
    over = [f"vehicle.inertia_kgm2=[{J1!r}, {J2!r}, {J3!r}]"]
    physical = ['vehicle={mass_kg = 1.2, rotors = "quadx", arm_m = 0.18, kf = 1.1e-5, '
                'km = 0.016, rotor_speed_max_rad_s = 900.0}']
    verdicts = []
    for extra in ([], physical):
        try:
            load_scenario("hummingbird-circle", [*extra, *over])
            verdicts.append(None)
        except SchemaError as exc:
            verdicts.append(exc.field)
    assert verdicts == [None if big <= small else "vehicle.inertia_kgm2"] * 2


@pytest.mark.parametrize("override,field,words", [
    ("vehicle.inertia_kgm2=[1e-3, 1e-3, 1.0]", "vehicle.inertia_kgm2", "sum of the other two"),
    ("vehicle.inertia_kgm2=[0.001, 0.001, 0.05]", "vehicle.inertia_kgm2", "sum of the other"),
    ("vehicle.inertia_kgm2=[1e300, 1e300, 1e300]", "vehicle.inertia_kgm2", "within +-1e+06"),
    ("vehicle.inertia_kgm2=[[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
     "vehicle.inertia_kgm2", "positive-definite"),
    ("vehicle.thrust_min_N=30", "vehicle.thrust_min_N", "below thrust_max_N = 24.01"),
    ("vehicle.thrust_min_N=10", "vehicle.thrust_min_N", "cannot hover"),
    ("vehicle.mass_kg=3", "vehicle.mass_kg", "can hover"),
])
def test_impossible_hummingbirds_are_refused_by_name(override, field, words):
    """GIVEN the issue's impossible vehicles on the hummingbird preset (weight 7.17 N, rotors
    good for 24.0 N) WHEN loaded THEN the field is named with the reason."""
    with pytest.raises(SchemaError) as exc:
        load_scenario("hummingbird-circle", [override])
    assert exc.value.field == field and words in str(exc.value)


def test_a_rotated_flat_plate_is_possible():
    """GIVEN a thin square plate (Jz = Jx + Jy exactly) in a rotated frame WHEN built THEN it
    is accepted: the triangle inequality holds with equality."""
    Q = rotation(0.3, -0.2, 0.5)
    J = Q @ np.diag([0.01, 0.01, 0.02]) @ Q.T
    params = preset("paper", J=0.5 * (J + J.T))
    np.testing.assert_allclose(np.linalg.eigvalsh(np.asarray(params.J)), [0.01, 0.01, 0.02],
                               rtol=1e-9)


def test_the_public_vehicle_uses_the_same_validator():
    """GIVEN psta.Vehicle with a weight above its rotors' thrust, or zero rotor coefficients
    WHEN built THEN its ValueError names the field."""
    quad = dict(mass_kg=1.2, inertia_kgm2=[0.012, 0.012, 0.021], rotors="quadx", arm_m=0.18,
                kf=1.1e-5, km=0.016, rotor_speed_max_rad_s=900.0)
    with pytest.raises(ValueError, match=r"field 'mass_kg'.*can hover"):
        psta.Vehicle(**{**quad, "mass_kg": 5.0})  # 49 N against 4 kf 900^2 = 35.6 N
    with pytest.raises(ValueError, match="field 'kf'"):
        psta.Vehicle(**{**quad, "kf": 0.0})
    with pytest.raises(ValueError, match="field 'inertia_kgm2'"):
        psta.Vehicle(**{**quad, "inertia_kgm2": [1e-3, 1e-3, 1.0]})


def test_the_cli_refuses_a_floor_above_the_weight_before_flying(tmp_path, capsys):
    """GIVEN the issue's thrust_min_N = 30 on the hummingbird (which ran and diverged at
    2.95 s) WHEN `psta run` THEN exit 2, one line naming the field, no output folder."""
    from psta.cli import main

    out = tmp_path / "out"
    code = main(["run", "hummingbird-circle", "--set", "vehicle.thrust_min_N=30", "--out",
                 str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "'vehicle.thrust_min_N'" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
