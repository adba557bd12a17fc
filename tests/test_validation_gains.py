"""A partial gain override re-derives what the design rule derives from it.

The cascades' rule (:mod:`psta.controllers.cascade`): ``H = B/K``, the position loop's
``L = K B / 8`` and, with super-twisting, ``F1 = 1.5 sqrt(slew B)``.  Overriding ``K``
alone must give ``H = B/K`` for the new ``K`` (the issue: K = 30 kept the default's
``H``); a gain given explicitly is kept as given.
"""

from __future__ import annotations

import math

import pytest

import psta
from psta.controllers.base import ControllerContext, build_controller
from psta.schema import SchemaError
from psta.vehicles.presets import preset

QUADX = dict(mass_kg=1.2, inertia_kgm2=[0.012, 0.012, 0.021], rotors="quadx", arm_m=0.18,
             kf=1.1e-5, km=0.016, rotor_speed_max_rad_s=900.0)


def _pos(name, overrides=None, vehicle="hummingbird"):
    ctx = ControllerContext(model=preset(vehicle), dt=0.01)
    return build_controller(name, ctx, overrides).gains["position"]


def test_the_issue_case_through_the_public_api():
    """GIVEN psta.make_controller("psta", v, 200, position={"K": 30.0})
    THEN H = B/K with K = 30 and the default B, and L = K B / 8."""
    v = psta.Vehicle(**QUADX)
    default = psta.make_controller("psta", v, 200.0, backend="xla").gains["position"]
    g = psta.make_controller("psta", v, 200.0, backend="xla", position={"K": 30.0})
    pos = g.gains["position"]
    assert pos["B"] == default["B"]
    for H, B, L in zip(pos["H"], pos["B"], pos["L"], strict=True):
        assert math.isclose(H, B / 30.0, rel_tol=1e-15)
        assert math.isclose(L, 30.0 * B / 8.0, rel_tol=1e-15)
    assert pos["H"] != default["H"]


@pytest.mark.parametrize("name", ["psta", "psmc", "psta-obs"])
def test_a_new_K_rederives_H_and_keeps_B(name):
    """GIVEN each cascade controller and K overridden alone THEN H = B/K for the new K; the
    super-twisting F1 (which depends on B only) is the default's."""
    default = _pos(name)
    pos = _pos(name, {"position": {"K": 30.0}})
    assert pos["B"] == default["B"]
    assert pos["H"] == pytest.approx([b / 30.0 for b in default["B"]], rel=1e-15)
    if "F1" in default:
        assert pos["F1"] == default["F1"]


def test_a_new_B_rederives_H_L_and_F1():
    """GIVEN B overridden alone THEN H = B/K, L = K B / 8 and F1 = 1.5 sqrt(slew B) scale
    with it: F1 by sqrt(B_new / B_default), hand-derived from the rule."""
    default = _pos("psta")
    pos = _pos("psta", {"position": {"B": 5.0}})
    K = default["K"][0]
    assert pos["H"] == pytest.approx([5.0 / K] * 3, rel=1e-15)
    assert pos["L"] == pytest.approx([K * 5.0 / 8.0] * 3, rel=1e-15)
    ratio = math.sqrt(5.0 / default["B"][0])
    assert pos["F1"] == pytest.approx([f * ratio for f in default["F1"]], rel=1e-12)
    assert pos["F2"] == default["F2"]  # F2 = 1.1 slew: no B in it


def test_an_attitude_override_rederives_the_attitude_H_only():
    """GIVEN the attitude K overridden per axis THEN the attitude H follows it, and the
    position loop is the default's."""
    default = _pos("psta")
    ctx = ControllerContext(model=preset("hummingbird"), dt=0.01)
    g = build_controller("psta", ctx, {"attitude": {"K": [100.0, 200.0, 50.0]}}).gains
    assert g["attitude"]["H"] == pytest.approx(
        [b / k for b, k in zip(g["attitude"]["B"], [100.0, 200.0, 50.0], strict=True)],
        rel=1e-15)
    assert g["position"] == default


def test_given_gains_are_kept_as_given():
    """GIVEN K with an explicit H, and an explicit L THEN those are kept (the other way of
    the rule: what is given is not derived)."""
    pos = _pos("psta", {"position": {"K": 30.0, "H": 0.5, "L": 1.0}})
    assert pos["H"] == [0.5] * 3 and pos["L"] == [1.0] * 3 and pos["K"] == [30.0] * 3


def test_a_zero_K_needs_an_explicit_H():
    """GIVEN K = 0 (allowed: no proportional action) THEN without H it is refused by name,
    since H = B/K is undefined; with H it builds."""
    with pytest.raises(SchemaError, match=r"position.K.*H = B/K"):
        _pos("psta", {"position": {"K": 0.0}})
    assert _pos("psta", {"position": {"K": 0.0, "H": 0.3}})["H"] == [0.3] * 3


def test_the_defaults_satisfy_the_rule():
    """GIVEN the default gains of every cascade controller on two vehicles
    THEN H = B/K and L = K B / 8 exactly as the docs state."""
    for vehicle in ("hummingbird", "paper"):
        for name in ("psta", "psmc"):
            pos = _pos(name, vehicle=vehicle)
            for K, B, H, L in zip(pos["K"], pos["B"], pos["H"], pos["L"], strict=True):
                assert H == B / K and math.isclose(L, K * B / 8.0, rel_tol=1e-15)


def test_a_misspelt_controller_name_gets_a_suggestion():
    """GIVEN make_controller with a misspelt name THEN the error suggests the registered one."""
    v = psta.Vehicle(**QUADX)
    with pytest.raises(ValueError, match="did you mean 'psta-obs'"):
        psta.make_controller("psta_obs", v, 200.0)
    with pytest.raises(ValueError, match="did you mean 'geometric'"):
        psta.make_controller("geometrik", v, 200.0)
