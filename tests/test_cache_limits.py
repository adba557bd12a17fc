"""psta's caches stay bounded, least recently used first (psta.cache_limits)."""

import ctypes
import os
import time

from psta import _native, cache_limits


def _file(folder, name, size, age_s, now):
    path = folder / name
    path.write_bytes(b"x" * size)
    os.utime(path, (now - age_s, now - age_s))
    return path


def test_prune_removes_the_least_recently_used_until_the_folder_fits(tmp_path):
    """GIVEN four 100-byte libraries used 4, 3, 2 and 1 days ago and a 250-byte limit
    WHEN the folder is pruned THEN the two oldest go and the two newest stay."""
    now = time.time()
    day = 86400.0
    files = [_file(tmp_path, f"lib{i}.so", 100, (4 - i) * day, now) for i in range(4)]
    other = _file(tmp_path, "notes.txt", 1000, 9 * day, now)  # not a pattern: never counted
    removed = cache_limits.prune(tmp_path, ("*.so",), limit=250, now=now)
    assert sorted(removed) == files[:2]
    assert [f.exists() for f in files] == [False, False, True, True] and other.exists()


def test_folders_are_pruned_whole_least_recently_used_first(tmp_path):
    """GIVEN three firmware copies of 300 bytes each (in two files), used 3 and 2 days ago
    and 10 minutes ago, and a 400-byte limit WHEN pruned THEN the two old copies go with
    everything in them, the recent one stays; files beside them are not counted."""
    now = time.time()
    copies = []
    for i, age_s in enumerate((3 * 86400.0, 2 * 86400.0, 600.0)):
        copy = tmp_path / f"crazyflie-firmware-{i}"
        (copy / "src").mkdir(parents=True)
        _file(copy, "a.c", 100, age_s, now)
        _file(copy / "src", "b.c", 200, age_s, now)
        os.utime(copy, (now - age_s, now - age_s))
        copies.append(copy)
    lock = _file(tmp_path, ".crazyflie-firmware.lock", 0, 9 * 86400.0, now)
    removed = cache_limits.prune_folders(tmp_path, "crazyflie-firmware-*", limit=400, now=now)
    assert removed == copies[:2]
    assert [c.exists() for c in copies] == [False, False, True] and lock.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [lock.name, copies[2].name]
    assert cache_limits.prune_folders(tmp_path, "crazyflie-firmware-*", limit=0,
                                      now=now) == []  # the recent one stays


def test_recently_used_files_stay_whatever_the_size(tmp_path):
    """GIVEN files used within the last hour, over the limit WHEN pruned THEN none goes."""
    now = time.time()
    files = [_file(tmp_path, f"p{i}.jaxexport", 100, 60.0 * i, now) for i in range(3)]
    assert cache_limits.prune(tmp_path, ("*.jaxexport",), limit=0, now=now) == []
    assert all(f.exists() for f in files)


def test_using_a_file_makes_it_the_newest(tmp_path):
    """GIVEN an old and a newer library WHEN the old one is used THEN the newer one goes."""
    now = time.time()
    old = _file(tmp_path, "a.so", 100, 5 * 86400.0, now)
    newer = _file(tmp_path, "b.so", 100, 2 * 86400.0, now)
    cache_limits.used(old)
    assert cache_limits.prune(tmp_path, ("*.so",), limit=150) == [newer]


def test_the_limit_comes_from_the_environment(monkeypatch):
    monkeypatch.delenv("PSTA_CACHE_MAX_MB", raising=False)
    assert cache_limits.max_bytes() == cache_limits.DEFAULT_MAX_MB * 10**6
    monkeypatch.setenv("PSTA_CACHE_MAX_MB", "2.5")
    assert cache_limits.max_bytes() == 2_500_000
    for off in ("0", "-1"):
        monkeypatch.setenv("PSTA_CACHE_MAX_MB", off)
        assert cache_limits.max_bytes() == -1
        assert cache_limits.prune(".", ("*.so",)) == []
    monkeypatch.setenv("PSTA_CACHE_MAX_MB", "lots")
    assert cache_limits.max_bytes() == cache_limits.DEFAULT_MAX_MB * 10**6


def test_a_new_native_library_evicts_an_old_one_and_its_lock(tmp_path, monkeypatch):
    """GIVEN a native cache holding an old library at the limit WHEN another library is
    built THEN the old one and its lock file are removed and the new one loads."""
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(tmp_path))
    monkeypatch.setenv("PSTA_CACHE_MAX_MB", "0.000001")  # 1 byte: anything old goes
    now = time.time()
    old = _file(tmp_path, "old-0123.so", 10, 2 * 86400.0, now)
    lock = _file(tmp_path, "old-0123.lock", 0, 2 * 86400.0, now)
    lib = _native.build_shared("tiny", "int psta_answer(void) { return 42; }\n",
                               ["-shared", "-fPIC", "-O1"], lang="c")
    assert lib.exists() and not old.exists() and not lock.exists()
    assert ctypes.CDLL(str(lib)).psta_answer() == 42


def test_entries_of_an_unbounded_jax_cache_get_access_times_so_eviction_works(tmp_path):
    """GIVEN a JAX cache entry written while the cache was unbounded (no ``-atime`` file)
    WHEN psta adds the access times THEN JAX's bounded cache stores a new entry and evicts
    the old one instead of refusing to store (it read every entry's access time)."""
    from jax._src.lru_cache import LRUCache

    old = tmp_path / "old-cache"
    old.write_bytes(b"x" * 100)
    assert cache_limits.jax_access_times(tmp_path) == 1
    assert int.from_bytes((tmp_path / "old-atime").read_bytes(), "little") == old.stat(
        ).st_mtime_ns
    assert cache_limits.jax_access_times(tmp_path) == 0  # once
    cache = LRUCache(str(tmp_path), max_size=150)
    cache.put("new", b"y" * 100)
    assert cache.get("new") == b"y" * 100 and not old.exists()


def test_prune_jax_removes_the_least_recently_used_entries_with_their_access_times(tmp_path):
    """GIVEN three 100-byte JAX cache entries, the oldest written 3 days ago but read an hour
    and a half ago (its ``-atime`` file), the others written 2 days and 1 day ago (one without
    an access time) and a 250-byte limit WHEN the folder is pruned THEN the entry of 2 days
    goes with its access time; the one read recently and the newest stay."""
    now = time.time()
    day = 86400.0
    read = _file(tmp_path, "a-cache", 100, 3 * day, now)
    read_at = _file(tmp_path, "a-atime", 8, 1.5 * 3600.0, now)
    old = _file(tmp_path, "b-cache", 100, 2 * day, now)
    old_at = _file(tmp_path, "b-atime", 8, 2 * day, now)
    new = _file(tmp_path, "c-cache", 100, day, now)
    assert cache_limits.prune_jax(tmp_path, limit=250, now=now) == [old]
    assert not old.exists() and not old_at.exists()
    assert read.exists() and read_at.exists() and new.exists()
    assert cache_limits.prune_jax(tmp_path, limit=-1, now=now) == []  # no limit
    assert cache_limits.prune_jax(tmp_path, limit=0, now=now) == [new, read]  # none recent


def test_a_cache_folder_that_cannot_be_written_costs_the_build_not_the_run(tmp_path,
                                                                           monkeypatch):
    """GIVEN PSTA_NATIVE_CACHE under a file (no folder can be made there) WHEN a library is
    built THEN it is built in a temporary folder of the process and loads, with one warning
    naming the folder and the variable."""
    import warnings

    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(blocker / "native"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        lib = _native.build_shared("tiny-unwritable", "int psta_answer(void) { return 7; }\n",
                                   ["-shared", "-fPIC", "-O1"], lang="c")
    said = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len(said) == 1 and str(blocker / "native") in said[0]
    assert "PSTA_NATIVE_CACHE" in said[0]
    assert ctypes.CDLL(str(lib)).psta_answer() == 7
    assert blocker not in lib.parents and blocker.read_text() == "x"
