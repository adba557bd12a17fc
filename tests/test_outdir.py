"""The output folder: psta never deletes or moves what it did not write.

Each case runs the real folder code (:mod:`psta.outdir`) on real folders; the
command-line cases run ``psta`` in a subprocess and check the exit code, the
one line on stderr and the user's files byte for byte.
"""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cli_procs import stopped_while_flying
from psta import outdir
from psta.outdir import OutFolder, check_out, owned_folder, recover, results_folder

ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}
SHORT = ["--controller", "psta", "--set", "duration_s=1", "--set", "metrics_window_s=[0, 1]"]


def digest(root: Path) -> dict:
    """Every file and symlink under ``root`` (psta's temporary folders excepted) -> sha256."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if rel.parts[0].startswith(outdir.TMP_PREFIX):
            continue
        if p.is_symlink():
            out[str(rel)] = "-> " + os.readlink(p)
        elif p.is_file():
            out[str(rel)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def user_folder(path: Path) -> dict:
    (path / "sub").mkdir(parents=True)
    (path / "important.txt").write_text("keep")
    (path / "sub" / "thesis.tex").write_text("keep2")
    return digest(path)


def write_results(out, text="new", names=("metrics.json", "psta/trajectory.csv")):
    with results_folder(out) as work:
        for n in names:
            (work / n).parent.mkdir(parents=True, exist_ok=True)
            (work / n).write_text(text)


def psta_cli(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "psta.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=ENV, cwd=cwd)


def one_line(res) -> str:
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    return lines[0]


# --- ownership ------------------------------------------------------------------------------

def test_a_folder_psta_did_not_write_is_refused_and_kept_byte_for_byte(tmp_path):
    """GIVEN a user's folder WHEN psta run --out names it THEN exit 2, one line, nothing moved."""
    victim = tmp_path / "victim"
    before = user_folder(victim)
    res = psta_cli("run", "hummingbird-circle", *SHORT, "--out", str(victim))
    assert res.returncode == 2
    line = one_line(res)
    assert "--out" in line and "did not write" in line and "important.txt" in line
    assert digest(victim) == before
    with pytest.raises(ValueError, match="did not write"):
        OutFolder(victim, "run")
    assert digest(victim) == before


@pytest.mark.parametrize("value", ["", "   "])
def test_an_empty_out_is_refused(tmp_path, value):
    res = psta_cli("run", "hummingbird-circle", "--out", value, cwd=tmp_path)
    assert res.returncode == 2 and "is empty" in one_line(res)
    res = psta_cli("run", "hummingbird-circle", f"--out={value}", cwd=tmp_path)
    assert res.returncode == 2 and "is empty" in one_line(res)


def test_the_current_directory_its_parents_home_and_root_are_always_refused(tmp_path,
                                                                            monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x").mkdir()
    monkeypatch.chdir(tmp_path / "x")  # empty, and still refused
    for out, why in ((".", "current directory"), ("..", "parent of the current"),
                     ("/", "root"), (str(Path.home()), "home directory")):
        with pytest.raises(ValueError, match=why):
            check_out(out, "run")
    res = psta_cli("run", "hummingbird-circle", "--out", ".", cwd=tmp_path / "x")
    assert res.returncode == 2 and "current directory" in one_line(res)


def test_a_psta_folder_with_a_user_file_added_is_refused(tmp_path):
    out = tmp_path / "out"
    write_results(out)
    (out / "psta" / "notes.txt").write_text("mine")
    before = digest(out)
    with pytest.raises(ValueError, match=r"'psta/notes\.txt', which psta did not write"):
        write_results(out, "newer")
    assert digest(out) == before


def test_a_folder_of_another_kind_and_a_folder_of_results_are_named(tmp_path):
    sweep = tmp_path / "sweep"
    folder = owned_folder(sweep, "sweep")
    (folder.path / "sweep.json").write_text("{}")
    folder.close()
    with pytest.raises(ValueError, match="is a psta sweep folder"):
        check_out(sweep, "run")
    parent = tmp_path / "results"
    write_results(parent / "pc")
    with pytest.raises(ValueError, match="holds the psta results folder 'pc'"):
        check_out(parent, "run")
    check_out(parent, "demo")  # a demo collects run folders


def test_files_and_paths_that_cannot_hold_a_folder(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    for out, why in ((f, "is a file"), (f / "sub", "is a file"),
                     (tmp_path / "dangling", "which does not exist")):
        with pytest.raises(ValueError, match=why):
            OutFolder(out, "run")
        res = psta_cli("run", "hummingbird-circle", "--out", str(out))
        assert res.returncode == 2 and why in one_line(res)
    assert f.read_text() == "x" and sorted(p.name for p in tmp_path.iterdir()) == [
        "afile", "dangling"]


# --- replacing results ----------------------------------------------------------------------

def test_results_replace_results_with_a_marker_and_usual_modes(tmp_path):
    out = tmp_path / "out"
    write_results(out, "old", ("metrics.json", "smc/trajectory.csv", "psta/trajectory.csv"))
    write_results(out, "new")
    assert (out / "metrics.json").read_text() == "new"
    assert not (out / "smc").exists()  # a rerun with fewer controllers leaves nothing stale
    marker = json.loads((out / outdir.MARKER).read_text())
    assert marker["kind"] == "run" and marker["files"] == ["metrics.json", "psta",
                                                           "psta/trajectory.csv"]
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == 0o777 & ~umask
    assert ((out / "psta").stat().st_mode & 0o777) == 0o777 & ~umask
    assert sorted(p.name for p in out.iterdir()) == [outdir.MARKER, "metrics.json", "psta"]


def test_a_failed_run_leaves_the_previous_results_and_a_new_folder_is_removed(tmp_path):
    out = tmp_path / "out"
    write_results(out, "old")
    before = digest(out)
    with pytest.raises(RuntimeError), results_folder(out) as work:
        (work / "metrics.json").write_text("half")
        raise RuntimeError("the simulation failed")
    assert digest(out) == before
    fresh = tmp_path / "fresh"
    with pytest.raises(KeyboardInterrupt), results_folder(fresh) as work:
        raise KeyboardInterrupt
    assert not fresh.exists()


def test_a_symlinked_folder_is_followed_and_the_link_stays(tmp_path):
    write_results(tmp_path / "real", "old")
    (tmp_path / "link").symlink_to(tmp_path / "real")
    write_results(tmp_path / "link", "new")
    assert (tmp_path / "link").is_symlink()
    assert (tmp_path / "real" / "metrics.json").read_text() == "new"


def test_a_second_process_on_the_same_folder_is_refused_until_the_first_ends(tmp_path):
    out = tmp_path / "out"
    first = OutFolder(out, "run")
    with pytest.raises(ValueError, match="in use by another psta process"):
        OutFolder(out, "run")  # a second open file description: flock refuses it
    first.close()
    write_results(out)  # the lock went with the first


@pytest.mark.parametrize("crash_after", range(7))
def test_a_swap_killed_midway_is_rolled_back_or_forward_by_the_next_run(tmp_path, monkeypatch,
                                                                         crash_after):
    """GIVEN a swap that dies after ``crash_after`` renames WHEN the next run recovers THEN the
    folder holds exactly the old or exactly the new results and no temporary folder."""
    out = tmp_path / "out"
    names = ("metrics.json", "psta/trajectory.csv")
    write_results(out, "old", names)
    old = digest(out)
    write_results(tmp_path / "expected", "new", names)
    new = digest(tmp_path / "expected")
    real_rename, calls = os.rename, []

    def dying_rename(a, b):
        calls.append(a)
        if len(calls) > crash_after:
            raise SystemExit("killed")
        real_rename(a, b)

    folder = OutFolder(out, "run")
    for n in names:
        (folder.tmp / n).parent.mkdir(parents=True, exist_ok=True)
        (folder.tmp / n).write_text("new")
    monkeypatch.setattr(os, "rename", dying_rename)
    with pytest.raises(SystemExit):
        folder.commit()
    monkeypatch.setattr(os, "rename", real_rename)
    folder.release()  # the process is gone, and its lock with it
    recover(out)
    assert digest(out) in (old, new)
    assert not [p for p in out.iterdir() if p.name.startswith((outdir.TMP_PREFIX,
                                                                 outdir.OLD_PREFIX))]


def test_temporary_folders_of_a_killed_run_are_removed_by_the_next_run(tmp_path):
    out = tmp_path / "out"
    write_results(out)
    stale = out / (outdir.TMP_PREFIX + "dead")
    (stale / "psta").mkdir(parents=True)
    (stale / "psta" / "half.csv").write_text("x")
    write_results(out, "again")
    assert not stale.exists() and (out / "metrics.json").read_text() == "again"


# --- where users put the folder -------------------------------------------------------------

def _namespace_available() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode == 0


needs_mounts = pytest.mark.skipif(not _namespace_available(),
                                  reason="needs root and unshare -m for a private mount")


@needs_mounts
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_a_bind_mount_and_a_read_only_mount(tmp_path):
    """A bind-mounted folder (as docker -v makes) receives results twice; a read-only mount is
    refused before any work."""
    src, mnt = tmp_path / "src", tmp_path / "mnt"
    src.mkdir()
    mnt.mkdir()
    script = f"""
import os, subprocess, sys
sys.path[:0] = {sys.path!r}
from psta.outdir import results_folder, check_out
subprocess.run(["mount", "--bind", {str(src)!r}, {str(mnt)!r}], check=True)
for text in ("first", "second"):
    with results_folder({str(mnt)!r}) as work:
        (work / "metrics.json").write_text(text)
subprocess.run(["mount", "-o", "remount,bind,ro", {str(mnt)!r}], check=True)
res = subprocess.run([sys.executable, "-m", "psta.cli", "run", "hummingbird-circle", "--out",
                      {str(mnt)!r}], capture_output=True, text=True)
print(res.returncode)
print(res.stderr, end="")
"""
    res = subprocess.run(["unshare", "-m", sys.executable, "-c", script], capture_output=True,
                         text=True, timeout=120, env=ENV)
    assert res.returncode == 0, res.stderr
    code, *err = res.stdout.splitlines()
    assert code == "2" and len(err) == 1, res.stdout
    assert "Read-only file system" in err[0] and "--out" in err[0]
    assert (src / "metrics.json").read_text() == "second"  # the earlier results, intact


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_an_immutable_folder_is_refused_before_any_work(tmp_path):
    imm = tmp_path / "imm"
    write_results(imm, "earlier")
    before = digest(imm)
    if shutil.which("chattr") is None or subprocess.run(
            ["chattr", "+i", str(imm)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not supported here (needs root on ext4/xfs/btrfs)")
    try:
        res = psta_cli("run", "hummingbird-circle", "--out", str(imm))
        assert res.returncode == 2 and "cannot be written" in one_line(res)
    finally:
        subprocess.run(["chattr", "-i", str(imm)], check=True)
    assert digest(imm) == before


# --- stop signals ---------------------------------------------------------------------------

def test_every_command_stops_at_sigint_sigterm_and_sighup():
    from psta import cli

    for command, handler in (("run", cli._stop_now), ("demo", cli._stop_now),
                             ("sweep", cli._raise_stop), ("tune", cli._raise_stop)):
        saved = {s: signal.getsignal(s) for s in cli.STOP_SIGNALS}
        try:
            cli._install_stop_handlers(command)
            assert all(signal.getsignal(s) is handler for s in cli.STOP_SIGNALS)
        finally:
            for s, h in saved.items():
                signal.signal(s, h)
    with pytest.raises(KeyboardInterrupt) as info:
        cli._raise_stop(signal.SIGTERM, None)
    assert info.value.signum == signal.SIGTERM


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_run_stopped_by_a_signal_keeps_the_previous_results_and_leaves_nothing(tmp_path, sig):
    out = tmp_path / "out"
    assert psta_cli("run", "hummingbird-circle", *SHORT, "--out", str(out)).returncode == 0
    before = digest(out)
    code, err = stopped_while_flying(["run", "hummingbird-circle", "--controller", "psta",
                                      "--set", "duration_s=600", "--out", str(out)], sig, ENV)
    assert code == 128 + sig
    last = err.strip().splitlines()[-1]
    assert last.startswith("psta: ") and "earlier results are as they were" in last
    assert "Traceback" not in err
    assert digest(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert not list(out.glob(".psta-*"))


@pytest.mark.slow
def test_demo_stopped_by_sigterm_keeps_only_its_finished_sections(tmp_path):
    """GIVEN ``psta demo`` WHEN SIGTERM arrives while it flies its first run (after the law
    study, which takes about a second with warm caches) THEN the law study's folder is
    whole, and no run folder and no temporary folder is left."""
    out = tmp_path / "results"
    code, err = stopped_while_flying(["demo", "--out", str(out)], signal.SIGTERM, ENV)
    assert code == 128 + signal.SIGTERM and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert "terminated" in last and "but for laws (finished, replaced)" in last
    assert sorted(p.name for p in out.iterdir()) == [".psta", "laws"]
    assert sorted(p.name for p in (out / "laws").iterdir()) == [
        ".psta", "chattering.md", "schemes.png"]


def test_a_stopped_engine_command_says_what_is_kept_and_exits_with_the_signal(capsys):
    from psta import cli

    def run():
        raise cli.Stopped(signal.SIGTERM)

    assert cli._engine_run("sweep", run, lambda: "no chunk was finished") == (None, 143)
    assert capsys.readouterr().err.splitlines() == [
        "psta: sweep terminated (SIGTERM); no chunk was finished"]


def test_a_signal_during_the_swap_is_delivered_after_it(tmp_path):
    """GIVEN a stop signal raised in the middle of the swap WHEN the swap ends THEN the new
    results are complete and the signal reaches the handler only then."""
    out = tmp_path / "out"
    write_results(out, "old")
    seen = []
    saved = signal.signal(signal.SIGTERM, lambda s, f: seen.append(
        (out / "metrics.json").read_text()))
    real_rename = os.rename

    def rename_and_signal(a, b):
        real_rename(a, b)
        if not seen:
            signal.raise_signal(signal.SIGTERM)

    try:
        os.rename = rename_and_signal
        write_results(out, "new")
    finally:
        os.rename = real_rename
        signal.signal(signal.SIGTERM, saved)
    assert seen == ["new"]


def test_the_firmware_build_folder_is_a_results_folder_too(tmp_path, capsys):
    """GIVEN a user's folder WHEN ``python -m psta.crazyflie.oot --build`` names it THEN exit 2
    before any build, the files untouched."""
    from psta.crazyflie import oot

    victim = tmp_path / "victim"
    before = user_folder(victim)
    assert oot.main(["--build", str(victim)]) == 2
    assert "did not write" in capsys.readouterr().err
    assert digest(victim) == before
