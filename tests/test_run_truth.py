"""``psta run`` tells the truth and never loses results.

Bad inputs are refused before any simulation (exit code 2, one line naming the
field, a suggestion for a misspelling), results folders are replaced as a
whole (SIGINT and SIGKILL leave the previous one byte for byte, a rerun with
fewer controllers leaves no stale folder), and the flight status says when a
flight did not work.
"""

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cli_procs import stopped_while_flying
from psta.analysis.runs import run_controllers
from psta.cli import main
from psta.scenarios.loader import load_scenario

ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}
SHORT = ["--set", "duration_s=2", "--set", "metrics_window_s=[1, 2]"]


def psta_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "psta.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=ENV)


def psta_lines(stderr: str) -> list[str]:
    """The lines psta itself wrote to ``stderr`` (not a progress bar's)."""
    return [line for line in stderr.splitlines() if line.startswith("psta:")]


def modules_after(*args) -> tuple[int, set]:
    """``psta.main(args)`` in a fresh interpreter: its exit code and the modules it imported."""
    code = ("import json, sys\nfrom psta.cli import main\nrc = main(json.loads(sys.argv[1]))\n"
            "print(json.dumps(sorted(sys.modules)))\nsys.exit(rc)")
    res = subprocess.run([sys.executable, "-c", code, json.dumps(list(args))],
                         capture_output=True, text=True, timeout=120, env=ENV)
    return res.returncode, set(json.loads(res.stdout.strip().splitlines()[-1]))


def tree_digest(root: Path) -> dict:
    """The results under ``root``: a killed run's temporary folder (``psta.outdir``) is not one."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()
            and not p.relative_to(root).parts[0].startswith(".psta-tmp-")}


# --- preflight ------------------------------------------------------------------------------

def test_out_that_is_a_file_or_under_a_file_is_refused_at_once(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    for out, says in ((f, "is a file"), (f / "sub", "is a file")):
        res = psta_cli("run", "paper-circle", "--out", str(out))
        assert res.returncode == 2
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "--out" in lines[0] and says in lines[0]
        # refused before any simulation: neither JAX nor the scenario loader was imported
        rc, modules = modules_after("run", "paper-circle", "--out", str(out))
        assert rc == 2 and "jax" not in modules and "psta.scenarios.loader" not in modules
    assert f.read_text() == "x"


def test_full_file_system_is_refused(tmp_path, monkeypatch, capsys):
    import shutil

    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage._replace(free=1_000_000))
    assert main(["run", "paper-circle", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "MB free" in err and "--out" in err
    assert not list(tmp_path.iterdir())  # nothing left behind


@pytest.mark.parametrize("args,field,hint", [
    (["--set", "controllers.pstaa.position.K=3"], "controllers.pstaa", "did you mean 'psta'"),
    (["--set", "controllers.psta.positon.K=3"], "controllers.psta.positon",
     "did you mean 'position'"),
    (["--set", "duraton_s=3"], "duraton_s", "did you mean 'duration_s'"),
    (["--controller", "psat"], "field '--controller': 'psat'", "did you mean 'psta'"),
    (["--controller", "psta", "--controller", "psta"], "field '--controller': 'psta'",
     "more than once"),
    (["--set", "trajectory.radius_m=1e308"], "trajectory.radius_m", "<= 10000"),
    (["--set", "vehicle.mass_kg=1e-30"], "vehicle.mass_kg", ">= 0.0001"),
    (["--set", "vehicle.mass_kg=1e308"], "vehicle.mass_kg", "<= 10000"),
    (["--set", "duration_s=86400", "--set", "control_rate_hz=100000"], "duration_s", "--force"),
    (["--set", "metrics_window_s=[1, 1.005]"], "metrics_window_s", "two log samples"),
    (["--set", 'name=""'], "name", "non-empty"),
])
def test_bad_input_is_one_line_naming_the_field(tmp_path, capsys, args, field, hint):
    # in-process (the subprocess path and its exit code are checked above)
    assert main(["run", "paper-circle", *args, "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert field in lines[0] and hint in lines[0]
    assert not (tmp_path / "out").exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("tree", ["missing", "no-firmware"])
def test_a_firmware_controller_without_the_firmware_is_an_error_not_a_crash(
        tmp_path, monkeypatch, capsys, tree):
    """GIVEN no Crazyflie firmware tree where PSTA_CRAZYFLIE_FIRMWARE points (nothing there,
    or a folder that is not the firmware) WHEN a firmware controller is asked to fly THEN
    ``psta run`` says so on one line naming the variable, exits 2, writes nothing."""
    from psta.crazyflie import firmware

    where = tmp_path / tree
    if tree == "no-firmware":
        (where / "src").mkdir(parents=True)
    monkeypatch.setenv("PSTA_CRAZYFLIE_FIRMWARE", str(where))
    firmware.bindings.cache_clear()  # this process may have loaded them from the real tree
    try:
        rc = main(["run", "crazyflie-hover", "--controller", "cf-pid", "--set",
                   "duration_s=0.5", "--set", "metrics_window_s=[0, 0.5]",
                   "--out", str(tmp_path / "out")])
    finally:
        firmware.bindings.cache_clear()
    error = psta_lines(capsys.readouterr().err)
    assert rc == 2 and len(error) == 1, error
    assert error[0].startswith("psta: error: no Crazyflie firmware tree")
    assert "PSTA_CRAZYFLIE_FIRMWARE" in error[0] and str(where) in error[0]
    assert not (tmp_path / "out").exists()


def test_a_c_controller_without_a_c_compiler_is_an_error_not_a_crash(tmp_path, monkeypatch,
                                                                      capsys):
    """GIVEN no C compiler on PATH (``$CC`` names none) and an empty native cache WHEN the C
    core's controller is asked to fly THEN ``psta run`` names the compiler and the variable
    on one line, exits 2, writes nothing."""
    monkeypatch.setenv("CC", str(tmp_path / "no-cc"))
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(tmp_path / "native"))
    rc = main(["run", "hummingbird-circle", "--controller", "psta-c", "--set", "duration_s=0.5",
               "--set", "metrics_window_s=[0, 0.5]", "--out", str(tmp_path / "out")])
    error = psta_lines(capsys.readouterr().err)
    assert rc == 2 and len(error) == 1, error
    assert "no C compiler" in error[0] and "no-cc" in error[0] and "set CC" in error[0]
    assert not (tmp_path / "out").exists()


def test_a_failing_firmware_build_is_reported_with_its_output(tmp_path, monkeypatch, capsys):
    """GIVEN the firmware's bindings failing to build WHEN a firmware controller is asked to
    fly THEN ``psta run`` prints the build's message (no traceback) and exits 1."""
    from psta.crazyflie import firmware

    def failing():
        raise firmware.FirmwareBuildError("make bindings_python failed in /cf (exit 2):\nswig: "
                                          "error")

    monkeypatch.setattr(firmware, "bindings", failing)
    rc = main(["run", "crazyflie-hover", "--controller", "cf-pid", "--set", "duration_s=0.5",
               "--set", "metrics_window_s=[0, 0.5]", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 1 and "psta: error: make bindings_python failed" in err and "swig" in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()


RENDER_RUN = ["run", "manipulator-ellipse", "--controller", "psta", "--set", "duration_s=0.3",
              "--set", "metrics_window_s=[0, 0.3]", "--set", "metrics_periods_s={}", "--render"]


@pytest.mark.slow  # a MuJoCo flight and its video, in a fresh interpreter
def test_render_without_mujoco_gl_chooses_a_back_end_and_writes_the_video(tmp_path):
    """GIVEN no ``MUJOCO_GL`` (as a user's shell has none; the suite sets one) WHEN ``psta run
    --render`` flies the manipulator THEN psta chooses the OpenGL back end before MuJoCo is
    first imported and writes the video and the still."""
    env = {k: v for k, v in ENV.items() if k != "MUJOCO_GL"}
    res = subprocess.run([sys.executable, "-m", "psta.cli", *RENDER_RUN,
                          "--out", str(tmp_path / "out")], capture_output=True, text=True,
                         timeout=600, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    for name in ("flight.mp4", "still.png"):
        assert (tmp_path / "out" / "psta" / name).stat().st_size > 1000


@pytest.mark.slow  # a fresh interpreter: MuJoCo reads MUJOCO_GL once, on its first import
def test_render_with_a_back_end_that_cannot_work_is_refused_before_flying(tmp_path):
    """GIVEN ``MUJOCO_GL=glfw`` and no display WHEN ``psta run --render`` is asked THEN it
    says on one line that MuJoCo cannot render with that back end and what to set, before
    any flight (no progress), exits 2 and writes nothing."""
    env = {**{k: v for k, v in ENV.items() if k != "DISPLAY"}, "MUJOCO_GL": "glfw"}
    res = subprocess.run([sys.executable, "-m", "psta.cli", *RENDER_RUN,
                          "--out", str(tmp_path / "out")], capture_output=True, text=True,
                         timeout=600, env=env)
    error = psta_lines(res.stderr)
    assert res.returncode == 2 and len(error) == 1, res.stderr[-2000:]
    assert "MUJOCO_GL='glfw'" in error[0] and "MUJOCO_GL=egl" in error[0]
    assert "Traceback" not in res.stderr and "step/s" not in res.stderr
    assert not (tmp_path / "out").exists()


def test_a_vector_width_this_cpu_cannot_run_is_refused_at_once(tmp_path, monkeypatch, capsys):
    """GIVEN PSTA_NATIVE_LANES naming no width this CPU runs WHEN any command starts THEN one
    line names the variable and the widths allowed, exit 2, before any flight or file."""
    monkeypatch.setenv("PSTA_NATIVE_LANES", "16")
    assert main(["run", "paper-circle", *SHORT, "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and error[0].startswith("psta: error: PSTA_NATIVE_LANES='16'; "
                                                   "allowed: 1")
    assert not (tmp_path / "out").exists()


def test_empty_scenario_file_says_what_a_scenario_needs(tmp_path, capsys):
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    assert main(["run", str(empty), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "'<file>'" in err and "duration_s" in err and "[vehicle]" in err


# --- results replaced as a whole ------------------------------------------------------------

@pytest.mark.slow
def test_rerun_with_fewer_controllers_leaves_no_stale_folder(tmp_path):
    out = tmp_path / "out"
    assert psta_cli("run", "paper-circle", "--controller", "psta", "--controller", "smc",
                    *SHORT, "--out", str(out)).returncode == 0
    assert (out / "smc").is_dir()
    assert psta_cli("run", "paper-circle", "--controller", "psta", *SHORT,
                    "--out", str(out)).returncode == 0
    assert not (out / "smc").exists()
    assert list(json.loads((out / "metrics.json").read_text())["controllers"]) == ["psta"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary sibling left


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_run_leaves_the_previous_results_byte_for_byte(tmp_path, sig):
    """GIVEN a finished run, WHEN a longer rerun into the same folder is interrupted while it
    flies (signalled once its progress bar moves, whatever the caches make of its start-up),
    THEN the folder holds the first run's files byte for byte."""
    out = tmp_path / "out"
    assert psta_cli("run", "paper-circle", "--controller", "psta", *SHORT,
                    "--out", str(out)).returncode == 0
    before = tree_digest(out)
    code, err = stopped_while_flying(["run", "paper-circle", "--controller", "psta",
                                      "--controller", "smc", "--set", "duration_s=600",
                                      "--out", str(out)], sig, ENV)
    if sig == signal.SIGINT:
        assert code == 130
        lines = err.strip().splitlines()
        assert lines[-1].startswith("psta: interrupted") and "Traceback" not in err
    else:
        assert code == -signal.SIGKILL
    assert tree_digest(out) == before


# --- flight health --------------------------------------------------------------------------

@pytest.mark.slow
def test_lost_and_flipped_flights_are_not_ok():
    sc = load_scenario("paper-circle", ["duration_s=4", "metrics_window_s=[2, 4]",
                                        "tracking_bound_m=0.3"])
    _, m = run_controllers(sc, ["psta", "smc"], show_progress=False)
    assert m["psta"]["status"] == "lost-track"  # still descending at 2 s
    flip = load_scenario("hummingbird-circle", ["duration_s=2", "metrics_window_s=[1, 2]",
                                                "initial.rpy_rad=[3.0, 0, 0]"])
    _, m = run_controllers(flip, ["psta"], show_progress=False)
    assert m["psta"]["status"] == "flipped" and "tilt" in m["psta"]["reason"]


@pytest.mark.slow
def test_strict_exit_code_and_the_status_on_the_summary_line(tmp_path):
    res = psta_cli("run", "paper-circle", "--controller", "smc", *SHORT,
                      "--set", "tracking_bound_m=0.05", "--strict", "--out", str(tmp_path / "o"))
    assert res.returncode == 1
    assert "lost-track" in res.stdout and "not ok" in res.stderr
    data = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert data["controllers"]["smc"]["status"] == "lost-track"


def test_saturation_counts_a_command_just_under_the_clamp():
    """A thrust 6e-5 N under the 40 N clamp is saturated (within 0.5 % of the limit)."""
    import numpy as np

    from psta.analysis.metrics import as_numpy_params
    from psta.sim.health import saturation
    from psta.vehicles.presets import preset

    v = as_numpy_params(preset("paper"))
    f, m = saturation(np.array([40.0 - 6e-5, 30.0]), np.array([[1.995, 0, 0], [1.0, 0, 0]]), v)
    assert f.tolist() == [True, False]
    assert m[:, 0].tolist() == [True, False]
