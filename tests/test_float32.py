"""The float32 mode of the compiled loop (``rollout(..., dtype="float32")``): single precision,
within a stated bound of float64 where the float32 study says it is safe."""

import numpy as np
import pytest

from psta.scenarios.loader import load_scenario
from psta.sim.assembly import build_run
from psta.sim.runner import rollout

SC = ["control_rate_hz=100", "duration_s=6", "metrics_window_s=[4, 6]"]


@pytest.mark.parametrize("name", ["psta", "psta-obs", "geometric"])
def test_float32_tracks_like_float64_at_100_hz(name):
    """GIVEN hummingbird-circle at 100 Hz
    WHEN a controller flies it in float64 and in float32
    THEN the float32 flight differs (it is single precision) by less than 0.5 mm (measured
    0.18 mm at most, over the whole 6 s), and tracks within 2 mm."""
    sc = load_scenario("hummingbird-circle", SC)
    run = build_run(sc, name)
    a, b = (rollout(sc, run.guarded, run.plant, run.initial, dtype=d)
            for d in ("float64", "float32"))
    assert len(a.t) == len(b.t) == sc.n_steps
    diff = np.abs(a.p - b.p).max()
    assert 0.0 < diff < 5e-4
    w = b.t >= 4.0
    assert np.all(np.isfinite(b.p)) and np.linalg.norm(b.p - b.ref_p, axis=1)[w].max() < 2e-3


def test_float32_is_refused_where_it_cannot_run():
    sc = load_scenario("hummingbird-circle", SC)
    run = build_run(sc, "psta")
    with pytest.raises(ValueError, match="'float16'"):
        rollout(sc, run.guarded, run.plant, run.initial, dtype="float16")
    man = load_scenario("manipulator-ellipse", ["duration_s=1", "metrics_window_s=[0.5, 1]",
                                                "metrics_periods_s.arm_still=[0.5, 0.7]",
                                                "metrics_periods_s.arm_moving=[0.7, 1]"])
    mrun = build_run(man, "psta")
    with pytest.raises(ValueError, match="rigid body"):
        rollout(man, mrun.guarded, mrun.plant, mrun.initial, dtype="float32")
