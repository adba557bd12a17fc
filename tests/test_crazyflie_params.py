"""Every Crazyflie constant of psta.crazyflie.params against its cited source file."""

import importlib.util
import math
import re
import tomllib
from pathlib import Path

import pytest

from psta.crazyflie import params as cf
from psta.crazyflie.firmware import FirmwareUnavailableError, source_tree


def _header_defines(path) -> dict:
    """``NAME -> first float`` of every ``#define NAME value`` in a header (first wins)."""
    out = {}
    for m in re.finditer(r"#define\s+(\w+)\s+\(?(-?[0-9.eE+-]+)f?", path.read_text()):
        out.setdefault(m.group(1), float(m.group(2)))
    return out


def _cf21_plus_block(text: str) -> str:
    start = text.index("#if defined(CONFIG_CRAZYFLIE_21_PLUS)")
    return text[start:text.index("#elif", start)]


def test_firmware_constants_are_the_cf2_header_with_21_plus_propellers():
    try:
        root = source_tree()
    except FirmwareUnavailableError as exc:
        pytest.skip(str(exc))
    header = root / "src" / "platform" / "interface" / "platform_defaults_cf2.h"
    text = header.read_text()
    block = {m.group(1): float(m.group(2)) for m in re.finditer(
        r"#define\s+(\w+)\s+(-?[0-9.eE+-]+)f", _cf21_plus_block(text))}
    assert block["THRUST_MAX"] == cf.THRUST_MAX_N
    assert block["THRUST_MIN"] == cf.THRUST_MIN_N
    assert block["THRUST2TORQUE"] == cf.THRUST2TORQUE_M
    top = _header_defines(header)
    assert top["ARM_LENGTH"] == cf.ARM_LENGTH_M
    assert re.search(r"#define CF_MASS 0\.029f", text) and cf.FIRMWARE_MASS_KG == 0.029


def test_identified_constants_are_drone_models_cf2x_p250():
    # the package's data file, without importing it (drone_models refuses an interpreter
    # that imported scipy first, as psta has)
    spec = importlib.util.find_spec("drone_models")
    if spec is None:
        pytest.skip("drone_models is not installed (the extra 'crazyflie')")
    path = Path(spec.submodule_search_locations[0]) / "data" / "params.toml"
    table = tomllib.loads(path.read_text())["cf2x_P250"]
    assert table["mass"] == cf.MASS_KG
    assert [table["J"][i][i] for i in range(3)] == list(cf.INERTIA_KGM2)
    assert table["L"] == pytest.approx(cf.ARM_XY_M, abs=1e-5)  # 0.046 / sqrt(2)
    assert tuple(table["rpm2thrust"]) == cf.RPM2THRUST
    assert table["thrust2torque"] == cf.THRUST2TORQUE_M  # the firmware's and theirs agree
    assert table["thrust_dyn_coef"] == cf.THRUST_DYN_COEF_1_S
    assert tuple(-table["drag_matrix"][i][i] for i in range(3)) == cf.DRAG_NS_PER_M
    assert table["thrust_max"] == cf.THRUST_MAX_N


def test_rotor_model_passes_through_the_largest_thrust():
    # GIVEN the identified rpm curve  THEN KF * SPEED_MAX^2 = THRUST_MAX, and the curve agrees
    assert pytest.approx(cf.THRUST_MAX_N, rel=1e-12) == cf.KF * cf.SPEED_MAX_RAD_S**2
    rpm = cf.SPEED_MAX_RAD_S * 60.0 / (2.0 * math.pi)
    c0, c1, c2 = cf.RPM2THRUST
    assert c0 + c1 * rpm + c2 * rpm**2 == pytest.approx(cf.THRUST_MAX_N, rel=1e-9)
