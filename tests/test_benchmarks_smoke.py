"""Short smoke runs of the benchmark scripts (no timing assertion, only that they run)."""

import subprocess
import sys

import pytest

from benchmark_scripts import BENCH

pytestmark = pytest.mark.slow  # outside `make test-fast`


@pytest.mark.parametrize("script,marker", [
    ("laws.py", "| implicit |"),
    ("paper_numerical.py", "| paper-circle | 100 Hz | psta |"),
    ("paper_manipulator.py", "| manipulator-ellipse | 100 Hz | psta |"),
    ("faults.py", "| latency 2 steps (20 ms) | psta |"),
    ("disturbance.py", "| 40 % step down, 100 Hz | indi |"),
    ("gusts.py", "| psta | 100 Hz |"),
    ("latency_compensation.py", "| psta | 100 Hz | diagonal up |"),
    ("latency_tradeoff.py", "| psta + LC |"),
    ("step_bound.py", "| hummingbird | 40% sideways | 100 Hz | 20 ms |"),
    ("soak.py", "soak: PASS"),
    ("limits.py", "| force | 40 % weight, diagonal up |"),
    ("sta_study.py", "| exact sliding (hummingbird circle) | PSMC |"),
    ("embed.py", "| psta.make_controller('psta', backend='native').step |"),
    ("mujoco_loop.py", "| psta | 1000 Hz |"),
    ("float32.py", "| implicit | 1 ms |"),
])
def test_benchmark_smoke(script, marker):
    res = subprocess.run([sys.executable, str(BENCH / script), "--smoke"], capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert marker in res.stdout
