"""Smoke run of ``benchmarks/compare.py`` (no timing assertion: only that it runs and writes)."""

import subprocess
import sys

import pytest

from benchmark_scripts import BENCH

pytestmark = pytest.mark.slow  # outside `make test-fast`


def test_compare_smoke(tmp_path):
    out = tmp_path / "compare.md"
    res = subprocess.run([sys.executable, str(BENCH / "compare.py"), "--smoke", "--out", str(out)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    for marker in ("| paper-circle | 100 Hz | psta | default |",
                   "| paper-circle | 100 Hz | smc | tuned |",
                   "| paper-circle | 100 Hz | mpc | published |",
                   "| paper-circle | 100 Hz | indi | default |",
                   "| paper-circle | 100 Hz | psta-c | default |",
                   "| manipulator-ellipse | 100 Hz | mpc | tuned |"):
        assert marker in res.stdout, marker
    assert out.read_text() == res.stdout
    header = res.stdout.splitlines()[0]
    assert "step med / p99 [µs]" in header and "QP med / p99 [µs]" in header
