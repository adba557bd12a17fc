"""One build per native library: processes that ask for the same library at once."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import textwrap

BUILD = textwrap.dedent("""
    from psta._native import build_shared
    print(build_shared("locktest", "extern \\"C\\" int psta_one(void) { return 1; }\\n",
                       ["-shared", "-fPIC", "-O0"]))
""")


def test_two_processes_asking_at_once_compile_the_library_once(tmp_path):
    # GIVEN a compiler wrapper that logs each compilation and is slow enough to overlap
    log = tmp_path / "compiles.log"
    wrapper = tmp_path / "cxx"
    wrapper.write_text(f"#!/bin/sh\ncase \"$1\" in --version) exec g++ --version;; esac\n"
                       f"echo build >> {log}\nsleep 1\nexec g++ \"$@\"\n")
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    env = {**os.environ, "CXX": str(wrapper), "PSTA_NATIVE_CACHE": str(tmp_path / "cache")}
    # WHEN two processes build the same library at the same time
    procs = [subprocess.Popen([sys.executable, "-c", BUILD], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    # THEN both get the same library, compiled once, and nothing temporary is left
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    paths = {o[0].strip() for o in outs}
    assert len(paths) == 1 and os.path.exists(paths.pop())
    assert log.read_text().count("build") == 1
    left = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert [n for n in left if not n.endswith((".so", ".lock"))] == [], left
