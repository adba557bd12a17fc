"""Faults in flight: the FaultyPlant wrapper's noise, latency, rotor loss and payload."""

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.core.types import Wrench
from psta.experiments.plants import make_plant
from psta.scenarios.loader import load_scenario
from psta.schema import SchemaError


def steps(plant, x, cmd, n):
    step = jax.jit(plant.step)
    seen, truth = [], []
    for k in range(n):
        seen.append(np.asarray(plant.measure(x).p))
        truth.append(np.asarray(plant.truth(x).p))
        x, _ = step(x, cmd, k * plant.dt)
    return x, np.array(seen), np.array(truth)


def hover_cmd(plant):
    p = plant.params
    return Wrench(p.mass * p.g, jnp.zeros(3))


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_latency_delays_the_measurement_by_exactly_k_steps():
    sc = load_scenario("hummingbird-circle", ["faults.latency_steps=3"])
    plant, x = make_plant(sc)
    cmd = Wrench(plant.params.mass * plant.params.g * 1.1, jnp.zeros(3))  # climbing
    _, seen, truth = steps(plant, x, cmd, 20)
    assert np.array_equal(seen[3:], truth[:-3])
    assert np.array_equal(seen[:3], np.repeat(truth[:1], 3, axis=0))


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_noise_is_seeded_and_has_the_stated_spread():
    over = ["faults.position_noise_m=0.01", "faults.rate_noise_rad_s=0.05"]
    sc = load_scenario("hummingbird-circle", over)
    plant, x = make_plant(sc)
    _, seen, truth = steps(plant, x, hover_cmd(plant), 400)
    err = seen - truth
    assert np.std(err) == pytest.approx(0.01, rel=0.15)
    assert abs(np.mean(err)) < 3 * 0.01 / np.sqrt(err.size)
    _, seen2, _ = steps(*make_plant(sc), hover_cmd(plant), 400)
    assert np.array_equal(seen, seen2)
    _, seen3, _ = steps(*make_plant(load_scenario("hummingbird-circle", [*over, "seed=1"])),
                        hover_cmd(plant), 400)
    assert not np.array_equal(seen, seen3)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_payload_step_makes_hover_thrust_insufficient():
    sc = load_scenario("hummingbird-circle", ["faults.payload.time_s=0.5"])
    plant, x = make_plant(sc)
    x, _, truth = steps(plant, x, hover_cmd(plant), 150)
    # at rest until 0.5 s, then a = -g * 0.2 / 1.2 for 1.0 s
    assert np.allclose(truth[:50, 2], 1.0, atol=1e-9)
    assert truth[-1, 2] - 1.0 == pytest.approx(-0.5 * 9.81 * (0.2 / 1.2) * 0.99**2, rel=0.03)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_rotor_loss_unbalances_the_vehicle():
    sc = load_scenario("hummingbird-circle", ["faults.rotor_loss.time_s=0.2",
                                              "faults.rotor_loss.rotor=1"])
    plant, x = make_plant(sc)
    x, _, _ = steps(plant, x, hover_cmd(plant), 40)
    # rotor 1 sits at +y: losing thrust there rolls the vehicle negative about x
    assert float(x.inner.w[0]) < -0.1


def test_faults_that_need_a_rigid_plant_say_so():
    with pytest.raises(SchemaError, match="plant"):
        load_scenario("manipulator-ellipse", ["faults.payload.time_s=3"])
    with pytest.raises(SchemaError, match="rotors"):
        load_scenario("paper-circle", ["faults.rotor_loss.time_s=3"])
