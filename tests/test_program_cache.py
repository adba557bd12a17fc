"""Loop programs kept on disk (``psta.sim.programs``): a second build reads the lowered program
back instead of tracing it, a stale or other key is never read, and a run flies the same
bits whichever way its program was got."""

import json

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.experiments.assembly import build_run, program_key
from psta.scenarios.loader import load_scenario
from psta.sim import programs
from psta.sim.runner import RunLog, rollout

SHORT = ["duration_s=1", "metrics_window_s=[0.5, 1]"]
MANIPULATOR = [*SHORT, "control_rate_hz=1000", "metrics_periods_s.arm_still=[0.5, 0.7]",
               "metrics_periods_s.arm_moving=[0.7, 1]", "manipulator.start_s=0.5"]


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """An empty programs folder of the test's own."""
    monkeypatch.setattr(programs, "folder", lambda: tmp_path)
    return tmp_path


def _needs_serialization():
    pytest.importorskip("flatbuffers", reason="jax.export's serialization needs flatbuffers")


def _fn(x, y):
    return (jnp.sin(x) * y, jnp.sum(x))


ARGS = (np.linspace(0.0, 1.0, 5), np.asarray(2.0))


def _no_tracing(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("traced although the program was stored")

    monkeypatch.setattr(jax.export, "export", refuse)


def test_a_second_build_reads_the_program_back_without_tracing(folder, monkeypatch):
    """GIVEN a function built under a key (stored, with its meta)
    WHEN it is built again under the same key with tracing made impossible
    THEN the program is read back with the meta and computes the same bits."""
    _needs_serialization()
    first = programs.build(_fn, ARGS, "key-a", meta_of=lambda: {"rows": 3}, name="t")
    assert first.source == "traced, stored"
    assert len(list(folder.glob("t-*.jaxexport"))) == 1
    _no_tracing(monkeypatch)
    second = programs.build(_fn, ARGS, "key-a", name="t")
    assert second.source == "read back" and second.meta == {"rows": 3}
    for a, b in zip(first.call(*ARGS), second.call(*ARGS), strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(second.call(*ARGS)[0], np.sin(ARGS[0]) * 2.0)


def test_another_key_or_shape_or_a_stale_file_is_not_read(folder):
    """GIVEN a program stored under key a for 5-vectors
    WHEN built under key b, for 6-vectors, or after its file's stored key was changed
    (a stale file under the same name)
    THEN each is traced anew, never read back."""
    _needs_serialization()
    programs.build(_fn, ARGS, "key-a", name="t")
    assert programs.build(_fn, ARGS, "key-b", name="t").source == "traced, stored"
    six = (np.linspace(0.0, 1.0, 6), np.asarray(2.0))
    assert programs.build(_fn, six, "key-a", name="t").source == "traced, stored"
    for path in folder.glob("t-*.jaxexport"):
        head, blob = path.read_bytes().split(b"\n", 1)
        record = json.loads(head)
        record["key"] = "0" * 64
        path.write_bytes(json.dumps(record).encode() + b"\n" + blob)
    assert programs.build(_fn, ARGS, "key-a", name="t").source == "traced, stored"
    (next(folder.glob("t-*.jaxexport"))).write_bytes(b"not a program")
    assert programs.build(_fn, ARGS, "key-a", name="t").source.startswith("traced")


def test_without_a_key_or_flatbuffers_the_program_is_traced_and_nothing_stored(folder,
                                                                              monkeypatch):
    """GIVEN no key, or no flatbuffers package
    THEN the program is traced, computes the function, and the folder stays empty."""
    none = programs.build(_fn, ARGS, None, name="t")
    assert none.source == "traced (no program key)"
    monkeypatch.setitem(__import__("sys").modules, "flatbuffers", None)
    missing = programs.build(_fn, ARGS, "key-a", name="t")
    assert missing.source == "traced (flatbuffers is not installed)"
    assert np.array_equal(missing.call(*ARGS)[0], np.sin(ARGS[0]) * 2.0)
    assert not list(folder.iterdir())


def _fly(sc, name, key, info=None):
    run = build_run(sc, name)
    return rollout(run.flight, run.guarded, run.plant, program_key=key, info=info)


def _same(a: RunLog, b: RunLog) -> None:
    for field in RunLog._fields:
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), field


@pytest.mark.parametrize(("source", "over", "name", "path"), [
    ("hummingbird-circle", SHORT, "psta", "fused"),
    pytest.param("hummingbird-circle", [*SHORT, "faults.rotor_loss.time_s=0.5",
                                         "faults.rotor_loss.rotor=0"], "smc", "fused",
                 marks=pytest.mark.slow),  # the edit loop keeps the first case
    pytest.param("manipulator-ellipse", MANIPULATOR, "psta", "native", marks=pytest.mark.slow),
    pytest.param("manipulator-ellipse", [*MANIPULATOR, "faults.position_noise_m=0.001"], "smc",
                 "native", marks=pytest.mark.slow),
])
def test_a_run_flies_the_same_bits_traced_stored_or_read_back(folder, source, over, name,
                                                              path):
    """GIVEN a short flight on the rigid body (fused scan, with and without a rotor loss) and
    on the MuJoCo manipulator (native loop, with and without sensor noise)
    WHEN flown without a key, then twice under its program key
    THEN the second keyed flight reads its program back and all three logs are identical."""
    _needs_serialization()
    if source.startswith("manipulator"):
        pytest.importorskip("mujoco")
    sc = load_scenario(source, over)
    key = program_key(sc, name, build_run(sc, name).controller)
    plain, stored, back = {}, {}, {}
    reference = _fly(sc, name, None, plain)
    first = _fly(sc, name, key, stored)
    second = _fly(sc, name, key, back)
    assert plain == {"path": path, "program": "traced"}
    assert stored["program"] == "traced, stored" and back == {"path": path,
                                                              "program": "read back"}
    _same(reference, first)
    _same(reference, second)


def test_the_program_key_follows_the_scenario_the_gains_and_a_trajectory_file(tmp_path):
    """GIVEN hummingbird-circle and the PSTA cascade
    THEN its key is stable, changes with a scenario field and with a gain override, and a
    csv trajectory's key changes with the file's contents (same path)."""
    sc = load_scenario("hummingbird-circle", SHORT)
    ctrl = build_run(sc, "psta").controller
    key = program_key(sc, "psta", ctrl)
    assert key == program_key(load_scenario("hummingbird-circle", SHORT), "psta",
                              build_run(sc, "psta").controller)
    faster = load_scenario("hummingbird-circle", [*SHORT, "control_rate_hz=500"])
    assert program_key(faster, "psta", build_run(faster, "psta").controller) != key
    ctrl = build_run(sc, "psta", {"position": {"K": 3.0}}).controller
    assert program_key(sc, "psta", ctrl) != key
    csv = tmp_path / "path.csv"
    scenario = tmp_path / "s.toml"
    scenario.write_text('extends = "hummingbird-circle"\n[trajectory]\nkind = "csv"\n'
                        'file = "path.csv"\n')
    keys = []
    for z in (1.0, 1.5):
        csv.write_text(f"t,x,y,z\n0,0,0,{z}\n1,0.1,0,{z}\n2,0.2,0,{z}\n")
        sc = load_scenario(str(scenario), SHORT)
        keys.append(program_key(sc, "psta", build_run(sc, "psta").controller))
    assert keys[0] != keys[1]


def test_psta_run_states_each_flights_loop_program_and_speed():
    """GIVEN the metrics of a read-back native flight, a traced fused one and a diverged
    Python-loop one (stopped at 2 s)
    THEN the line names each path and program, and the real-time factor uses the time flown."""
    from psta.cli import _flights_line

    line = _flights_line(13.0, {
        "psta": {"wall_s": 0.5, "stopped_at_s": None,
                 "loop": {"path": "native", "program": "read back"}},
        "smc": {"wall_s": 0.25, "loop": {"path": "fused", "program": "traced, stored"}},
        "mpc": {"wall_s": 4.0, "stopped_at_s": 2.0, "loop": {"path": "python"}}})
    assert line == ("loop: psta native MuJoCo loop (read back) 0.50 s, 26.0x real time; "
                    "smc fused scan (traced, stored) 0.25 s, 52.0x real time; "
                    "mpc Python loop 4.00 s, 0.5x real time")
