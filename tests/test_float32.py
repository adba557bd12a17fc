"""The float32 loop (``psta.sim.runner.rollout_float32``): single precision, within a stated
bound of float64 where the float32 study (``benchmarks/float32.py``) says it is safe.

The float32 runs happen in a fresh interpreter, as the function's docstring asks (JAX's
tracing caches do not tell a 32-bit trace of a function from a 64-bit one)."""

import os
import subprocess
import sys

import numpy as np
import pytest

from psta.experiments.assembly import build_run, fly
from psta.scenarios.loader import load_scenario
from psta.sim.runner import rollout_float32

SC = ["control_rate_hz=100", "duration_s=6", "metrics_window_s=[4, 6]"]
NAMES = ("psta", "psta-obs", "geometric")
FLOAT32_RUNS = f"""
import sys, numpy as np
from psta._jax import configure_process
configure_process()
from psta.scenarios.loader import load_scenario
from psta.experiments.assembly import build_run
from psta.sim.runner import rollout_float32
sc = load_scenario("hummingbird-circle", {SC!r})
out = {{}}
for name in {NAMES!r}:
    run = build_run(sc, name)
    log = rollout_float32(run.flight, run.guarded, run.plant)
    out[name + "_p"], out[name + "_ref"] = log.p, log.ref_p
np.savez(sys.argv[1], **out)
"""


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_float32_tracks_like_float64_at_100_hz(tmp_path):
    """GIVEN hummingbird-circle at 100 Hz
    WHEN PSTA, PSTA-obs and the geometric controller fly it in float64 and (in a process of
    its own) in float32
    THEN each float32 flight differs, being single precision, by less than 0.5 mm (measured
    0.18 mm at most over the 6 s) and tracks within 2 mm after 4 s."""
    out = tmp_path / "f32.npz"
    subprocess.run([sys.executable, "-c", FLOAT32_RUNS, str(out)], check=True, timeout=600,
                   env={**os.environ, "JAX_PLATFORMS": "cpu"})
    f32 = np.load(out)
    sc = load_scenario("hummingbird-circle", SC)
    for name in NAMES:
        run = build_run(sc, name)
        a = fly(sc, run.guarded, run.plant, run.initial)
        p32 = f32[name + "_p"]
        assert p32.shape == a.p.shape
        assert 0.0 < np.abs(a.p - p32).max() < 5e-4, name
        w = a.t >= 4.0
        assert np.linalg.norm(p32 - f32[name + "_ref"], axis=1)[w].max() < 2e-3, name


def test_float32_needs_the_compiled_loop():
    man = load_scenario("manipulator-ellipse", ["duration_s=1", "metrics_window_s=[0.5, 1]",
                                                "metrics_periods_s.arm_still=[0.5, 0.7]",
                                                "metrics_periods_s.arm_moving=[0.7, 1]"])
    run = build_run(man, "psta")
    with pytest.raises(ValueError, match="rigid body"):
        rollout_float32(run.flight, run.guarded, run.plant)
