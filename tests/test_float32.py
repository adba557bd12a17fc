"""The float32 controller mode (``rollout(..., dtype="float32")``): single precision throughout
the controller, within a stated bound of float64 where the study says it is safe."""

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.scenarios.loader import load_scenario
from psta.sim.assembly import build_run
from psta.sim.runner import rollout, single_precision
from psta.vehicles.types import Measurement

SC = ["control_rate_hz=100", "duration_s=6", "metrics_window_s=[4, 6]"]


def test_the_controller_computes_in_float32_only():
    """GIVEN the PSTA cascade made single precision
    WHEN its step is traced
    THEN every value is float32 but the float64 inputs and the command handed to the plant."""
    sc = load_scenario("hummingbird-circle", SC)
    c = single_precision(build_run(sc, "psta").guarded)
    meas = Measurement(p=jnp.zeros(3), v=jnp.zeros(3), R=jnp.eye(3), w=jnp.zeros(3))
    eqns = jax.make_jaxpr(lambda s, m, r: c.step(c.params, s, m, r))(
        c.state, meas, sc.trajectory(0.5)).jaxpr.eqns
    f64_out = [e for e in eqns if any(getattr(v.aval, "dtype", None) == jnp.float64
                                      for v in e.outvars)]
    # the only float64 results: the command's thrust and moment converted for the plant
    assert len(f64_out) == 2
    assert all(e.primitive.name == "convert_element_type" for e in f64_out)
    assert all(jnp.asarray(x).dtype == jnp.float32 for x in jax.tree_util.tree_leaves(c.state))


def test_float32_tracks_like_float64_at_100_hz():
    """GIVEN hummingbird-circle at 100 Hz
    WHEN PSTA flies it in float64 and in float32
    THEN the positions agree within 0.05 mm (measured 0.000 mm over [4, 6] s of 20 s runs)
    and the float32 flight is finite and tracks within 2 mm."""
    sc = load_scenario("hummingbird-circle", SC)
    run = build_run(sc, "psta")
    a, b = (rollout(sc, run.guarded, run.plant, run.initial, dtype=d)
            for d in ("float64", "float32"))
    assert len(a.t) == len(b.t) == sc.n_steps
    assert np.abs(a.p - b.p).max() < 5e-5
    w = b.t >= 4.0
    assert np.all(np.isfinite(b.p)) and np.linalg.norm(b.p - b.ref_p, axis=1)[w].max() < 2e-3


def test_unknown_dtype_is_refused():
    sc = load_scenario("hummingbird-circle", SC)
    run = build_run(sc, "psta")
    with pytest.raises(ValueError, match="'float16'"):
        rollout(sc, run.guarded, run.plant, run.initial, dtype="float16")
