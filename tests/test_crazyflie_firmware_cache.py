"""The firmware's writable copies in psta's cache: found again by content, bounded
(psta.crazyflie.firmware)."""

import os
import shutil
import subprocess
import time

import pytest

from psta.crazyflie import firmware


def _tree(root, header="#define RATE_MAIN_LOOP 1000\n"):
    """A stand-in firmware tree: the header psta looks for, a source file and a link."""
    (root / "src" / "modules" / "interface").mkdir(parents=True)
    (root / "src" / "modules" / "interface" / "stabilizer_types.h").write_text(header)
    (root / "Makefile").write_text("all:\n")
    (root / "Kbuild").symlink_to("Makefile")
    return root


def _age(path, days):
    t = time.time() - days * 86400.0
    for dirpath, _, filenames in os.walk(path):
        for name in filenames:
            os.utime(os.path.join(dirpath, name), (t, t), follow_symlinks=False)
        os.utime(dirpath, (t, t))


def test_the_digest_follows_contents_not_times(tmp_path):
    """GIVEN a tree WHEN unpacked again (every file newer) THEN its digest is the same;
    WHEN one byte changes (same size) or a link points elsewhere THEN it differs."""
    a = _tree(tmp_path / "a")
    b = tmp_path / "b"
    shutil.copytree(a, b, symlinks=True)
    _age(a, 3)
    assert firmware.tree_digest(a) == firmware.tree_digest(b)
    c = _tree(tmp_path / "c", header="#define RATE_MAIN_LOOP 2000\n")
    assert firmware.tree_digest(c) != firmware.tree_digest(a)
    (b / "Kbuild").unlink()
    (b / "Kbuild").symlink_to("src")
    assert firmware.tree_digest(b) != firmware.tree_digest(a)


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not on PATH")
def test_a_tree_unpacked_again_finds_its_copy_and_old_copies_go(tmp_path, monkeypatch):
    """GIVEN a firmware tree copied into the cache WHEN the same tree, unpacked again, is
    asked for THEN the same copy serves it; WHEN another tree comes, the first copy last
    used two days ago and the limit 1 byte THEN the new copy replaces it."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("PSTA_CRAZYFLIE_CACHE", str(cache))
    monkeypatch.setenv("PSTA_CRAZYFLIE_FIRMWARE", str(_tree(tmp_path / "one")))
    first = firmware.writable_copy()
    assert (first / ".git").is_dir() and (first / "Makefile").read_text() == "all:\n"
    again = tmp_path / "one-again"
    shutil.copytree(tmp_path / "one", again, symlinks=True)
    _age(tmp_path / "one", 1)
    monkeypatch.setenv("PSTA_CRAZYFLIE_FIRMWARE", str(again))
    assert firmware.writable_copy() == first
    _age(first, 2)
    monkeypatch.setenv("PSTA_CACHE_MAX_MB", "0.000001")
    monkeypatch.setenv("PSTA_CRAZYFLIE_FIRMWARE",
                       str(_tree(tmp_path / "two", header="#define RATE_MAIN_LOOP 500\n")))
    second = firmware.writable_copy()
    assert second != first and second.is_dir() and not first.exists()
    assert sorted(p.name for p in cache.glob(firmware.COPY_PATTERN)) == [second.name]


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not on PATH")
def test_a_checkouts_git_data_is_neither_hashed_nor_copied(tmp_path, monkeypatch):
    """GIVEN a firmware checkout: its ``.git`` folder and a submodule's ``.git`` pointer to
    it WHEN hashed THEN as the same files without them; WHEN copied THEN the copy is a
    repository of its own whose one commit holds the submodule's files."""
    plain = _tree(tmp_path / "plain")
    (plain / "vendor" / "FreeRTOS").mkdir(parents=True)
    (plain / "vendor" / "FreeRTOS" / "tasks.c").write_text("void vTaskDelay(void);\n")
    checkout = tmp_path / "checkout"
    shutil.copytree(plain, checkout, symlinks=True)
    (checkout / ".git" / "modules" / "FreeRTOS").mkdir(parents=True)
    (checkout / ".git" / "HEAD").write_text("ref: refs/heads/master\n")
    (checkout / "vendor" / "FreeRTOS" / ".git").write_text(
        "gitdir: ../../.git/modules/FreeRTOS\n")
    assert firmware.tree_digest(checkout) == firmware.tree_digest(plain)
    monkeypatch.setenv("PSTA_CRAZYFLIE_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("PSTA_CRAZYFLIE_FIRMWARE", str(checkout))
    copy = firmware.writable_copy()
    assert not (copy / "vendor" / "FreeRTOS" / ".git").exists()
    assert not (copy / ".git" / "modules").exists()
    files = subprocess.run(["git", "ls-files"], cwd=copy, capture_output=True, text=True,
                           check=True).stdout.split()
    assert "vendor/FreeRTOS/tasks.c" in files and "Kbuild" in files


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not on PATH")
def test_a_cache_folder_that_cannot_be_written_is_named(tmp_path, monkeypatch):
    """GIVEN PSTA_CRAZYFLIE_CACHE under a file (no folder can be made there) WHEN a copy is
    asked for THEN FirmwareUnavailableError names the folder and the variable."""
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.setenv("PSTA_CRAZYFLIE_CACHE", str(blocker / "cache"))
    monkeypatch.setenv("PSTA_CRAZYFLIE_FIRMWARE", str(_tree(tmp_path / "tree")))
    with pytest.raises(firmware.FirmwareUnavailableError,
                       match=r"cannot copy the firmware into .*a-file/cache: .*set "
                             r"PSTA_CRAZYFLIE_CACHE to a writable folder"):
        firmware.writable_copy()
    assert blocker.read_text() == "x"
