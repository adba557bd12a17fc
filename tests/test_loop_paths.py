"""The runner's loop path follows the plant's declared capabilities (docs/architecture.md,
"Loop paths"): ``sim.runner.loop_path``."""

import pytest

from psta.experiments.assembly import controller_context, scenario_controller
from psta.experiments.plants import make_plant
from psta.scenarios.loader import load_scenario
from psta.sim.runner import ProtocolOnly, loop_path
from psta.vehicles.plant import PlantCapabilities

SHORT = ["duration_s=1", "metrics_window_s=[0.5, 1]"]
MANIPULATOR = [*SHORT, "metrics_periods_s.arm_still=[0.5, 0.7]",
               "metrics_periods_s.arm_moving=[0.7, 1]"]


def _rigid(over=()):
    sc = load_scenario("hummingbird-circle", [*SHORT, *over])
    plant, _ = make_plant(sc)
    return sc, plant


def test_the_rigid_body_takes_the_fused_scan_and_a_host_controller_the_python_loop():
    """GIVEN hummingbird-circle's rigid-body plant (declared jittable only)
    WHEN the jittable PSTA cascade and the host MPC fly it, and the cascade flies it seen
    only through the Plant protocol (ProtocolOnly: declares nothing)
    THEN the paths are the fused scan, the Python loop and the Python loop."""
    sc, plant = _rigid()
    ctx = controller_context(sc, plant)
    assert plant.capabilities == PlantCapabilities(jittable=True)
    assert loop_path(plant, scenario_controller(sc, ctx, "psta")) == "fused"
    assert loop_path(plant, scenario_controller(sc, ctx, "mpc")) == "python"
    assert loop_path(ProtocolOnly(plant), scenario_controller(sc, ctx, "psta")) == "python"


def test_faults_on_the_rigid_body_keep_the_fused_scan():
    """GIVEN the rigid-body plant with a rotor loss at 0.5 s (a FaultyPlant)
    THEN it declares what its inner plant does (jittable, no native handle): fused scan."""
    sc, plant = _rigid(["faults.rotor_loss.time_s=0.5", "faults.rotor_loss.rotor=0"])
    assert type(plant).__name__ == "FaultyPlant"
    assert plant.capabilities == PlantCapabilities(jittable=True)
    assert loop_path(plant, scenario_controller(sc, controller_context(sc, plant), "psta")) \
        == "fused"


@pytest.mark.parametrize(("over", "native_loop"), [([], False),
                                                   (["manipulator.rotor_drag=true"], True)])
def test_the_manipulator_without_a_native_handle_runs_split(over, native_loop):
    """GIVEN the MuJoCo manipulator (compiled period, host stepping, native handle declared)
    WHEN its native loop is off, or rotor drag (host only) is on
    THEN compiled_handle gives no handle and the jittable cascade runs the host split;
    the MPC runs the Python loop."""
    pytest.importorskip("mujoco")
    sc = load_scenario("manipulator-ellipse", [*MANIPULATOR, *over])
    plant, _ = make_plant(sc)
    plant.native_loop = native_loop
    ctx = controller_context(sc, plant)
    assert plant.capabilities == PlantCapabilities(compiled_period=True, host_stepping=True,
                                                   native_handle=True)
    assert plant.compiled_handle()[0] is None
    assert loop_path(plant, scenario_controller(sc, ctx, "psta")) == "host-split"
    assert loop_path(plant, scenario_controller(sc, ctx, "mpc")) == "python"


def test_noise_around_the_manipulator_keeps_its_compiled_period_but_not_host_stepping():
    """GIVEN the manipulator with rotor drag wrapped in sensor noise (a FaultyPlant)
    THEN the wrapper declares the compiled period and native handle of its inner plant but
    no host stepping (the split loop would advance the inner state without the wrapper's),
    so with no handle (rotor drag) the cascade runs the Python loop."""
    pytest.importorskip("mujoco")
    sc = load_scenario("manipulator-ellipse", [*MANIPULATOR, "manipulator.rotor_drag=true",
                                               "faults.position_noise_m=0.001"])
    plant, _ = make_plant(sc)
    assert plant.capabilities == PlantCapabilities(compiled_period=True, native_handle=True)
    assert loop_path(plant, scenario_controller(sc, controller_context(sc, plant), "psta")) \
        == "python"
