"""Smoke run of benchmarks/crazyflie.py (no timing assertion: only that it runs and tabulates)."""

import subprocess
import sys

import pytest

from benchmark_scripts import BENCH

SCRIPT = BENCH / "crazyflie.py"


@pytest.mark.slow
def test_crazyflie_benchmark_smoke():
    from crazyflie_support import firmware_bindings

    firmware_bindings()  # skips, saying why, without the firmware tree or its tools
    res = subprocess.run([sys.executable, str(SCRIPT), "--smoke"], capture_output=True,
                         text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    for name in ("cf-pid", "cf-mellinger", "cf-lee", "cf-brescianini", "psta-c",
                 "psta-obs-c", "cf-oot-psta", "cf-oot-psta-obs"):
        assert f"| `{name}` |" in res.stdout
    assert "| crazyflie-step |" in res.stdout  # the goals table
