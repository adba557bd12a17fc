"""A sweep sample's scenario is the scenario the loader builds with the same change by --set.

Oracle: for each sample, the ``--set`` overrides a user would write for it by hand (the
scaled mass, the shifted start, the scaled amplitude ...), loaded by
:func:`psta.scenarios.loader.load_scenario`; the variant must equal it leaf for leaf (true
vehicle, disturbance arrays, initial state, faults, seed), keep the sweep scenario's
nominal model, and a sample the loader would refuse fails with the loader's message.
"""

from __future__ import annotations

import numpy as np
import pytest

from psta._jax import jax
from psta.core.errors import ValidationError
from psta.experiments.variants import make_variant
from psta.scenarios.loader import load_scenario


def _same(a, b) -> None:
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _hand_overrides(sc, s: float, d: float, a: float) -> list[str]:
    """What a user writes for mass and inertia x ``s``, the start moved by ``d`` m along x
    and turned by ``d`` rad in yaw, the first term's amplitude x ``a`` and position noise."""
    m, J = float(sc.vehicle.mass), np.asarray(sc.vehicle.J)
    p, rpy = list(sc.config["initial"]["position_m"]), list(sc.config["initial"]["rpy_rad"])
    amp = np.asarray(sc.config["disturbance"][0]["amplitude"]) * a
    return [f"vehicle.mass_kg={s * m!r}", f"vehicle.inertia_kgm2={(s * J).tolist()!r}",
            f"vehicle.model_mass_kg={m!r}", f"vehicle.model_inertia_kgm2={np.diag(J).tolist()!r}",
            f"initial.position_m={[p[0] + d, p[1], p[2]]!r}",
            f"initial.rpy_rad={[rpy[0], rpy[1], rpy[2] + d]!r}",
            f"disturbance.0.amplitude={amp.tolist()!r}", "faults.position_noise_m=0.01",
            "seed=7"]


SINUSOID = ("disturbance=[{kind = 'sinusoid', target = 'force', amplitude = [0.2, 0.1, 0.0], "
            "frequency_hz = 0.5}]")


@pytest.mark.parametrize(("name", "base", "s", "d", "a"), [
    ("paper-circle", [], 0.95, 0.3, 0.7),  # wrench actuator, 10 m above the circle
    ("paper-circle", [], 1.02, -1.0, 1.1),
    ("hummingbird-circle", [SINUSOID], 1.1, 0.05, 2.0),  # rotors: hovering the true vehicle
])
def test_a_sample_is_the_scenario_its_set_overrides_give(name, base, s, d, a):
    """GIVEN a scenario and a sample scaling mass, inertia and a sinusoid's amplitude,
    moving the start and setting sensor noise and the noise seed
    WHEN the variant is built
    THEN it equals the scenario loaded with the hand-written --set overrides, leaf for leaf,
    and the controllers' nominal model is the unscaled one."""
    sc = load_scenario(name, base)
    var = make_variant(sc, {"vehicle.mass_scale": s, "vehicle.inertia_scale": s,
                            "initial.position_offset_m.x": d, "initial.rpy_offset_rad.yaw": d,
                            "disturbance.0.amplitude_scale": a,
                            "faults.position_noise_m": 0.01, "faults.noise_seed": 7})
    want = load_scenario(name, [*base, *_hand_overrides(sc, s, d, a)])
    for field in ("vehicle", "disturbance", "initial", "model"):
        _same(getattr(var.scenario, field), getattr(want, field))
    assert var.faults == want.config["faults"] and var.seed == want.config["seed"] == 7
    _same(var.scenario.model, sc.model)
    assert float(var.vehicle.mass) == pytest.approx(s * float(sc.vehicle.mass), rel=1e-15)


def test_a_sample_the_loader_refuses_fails_with_its_message():
    """GIVEN paper-circle (thrust / weight 1.07) and samples of 1.2 x its mass and of a
    measurement delay longer than the metrics window
    THEN each is refused by the loader's own check, naming the scenario field."""
    sc = load_scenario("paper-circle")
    with pytest.raises(ValidationError, match="can hover") as exc:
        make_variant(sc, {"vehicle.mass_scale": 1.2})
    assert exc.value.field == "vehicle.thrust_max_N" and "sweep sample" in exc.value.where
    with pytest.raises(ValidationError) as exc:
        make_variant(sc, {"faults.latency_steps": 2000})
    assert exc.value.field == "faults.latency_steps"
