"""Native per-call steps (psta._cgen): the step's own jaxpr as C++, against XLA's program."""

from __future__ import annotations

import numpy as np
import pytest

import psta
from psta import _cgen
from psta._jax import jax, jnp, x64
from psta.geometry import so3


def _native_equals_jit(fn, *args, tol=1e-12):
    """Run ``fn`` natively and as a jitted XLA program on the same inputs; max abs difference."""
    with x64():
        shapes = jax.eval_shape(fn, *args)
        outs = [np.zeros(s.shape) for s in shapes]
        step = _cgen.NativeStep(fn, [np.ascontiguousarray(a, float) for a in args], outs,
                                stem="test")
        step()
        ref = jax.jit(fn)(*args)
    diff = max(float(np.max(np.abs(np.asarray(r) - o), initial=0.0))
               for r, o in zip(ref, outs, strict=True))
    assert diff <= tol, diff
    return outs


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_geometry_translates_exactly(seed):
    """GIVEN rotations (generic, near pi) WHEN so3's log, quaternion conversions and products
    run natively THEN they equal XLA's to round-off."""
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=3)
    near_pi = phi / np.linalg.norm(phi) * (np.pi - 1e-4)
    _native_equals_jit(lambda r: (so3.log(so3.exp(r)),), phi)
    _native_equals_jit(lambda r: (so3.log(so3.exp(r)),), near_pi, tol=1e-9)
    _native_equals_jit(lambda r: (so3.to_quaternion(so3.exp(r)),), phi)
    _native_equals_jit(lambda q: (so3.from_quaternion(q).reshape(-1),), rng.normal(size=4))
    _native_equals_jit(lambda m: (m[:9].reshape(3, 3) @ m[9:],
                                  jnp.trace(m[:9].reshape(3, 3))[None]),
                       rng.normal(size=12))


def test_primitives_with_run_time_choices():
    """GIVEN argmax with ties and NaN, a gather at a run-time index, a cond on a run-time
    branch, integer powers, an n-way select and slices at run-time starts (of a computed
    array and of a table) WHEN run natively THEN they equal XLA's."""
    x = np.array([0.5, 2.0, 2.0, -1.0, 0.25])

    def fn(x):
        i = jnp.argmax(x)
        j = jnp.argmin(x)
        pick = jnp.take(x, i) + jnp.take(x, (j + 1) % 5)
        branch = jax.lax.cond(x[0] > 0.0, lambda v: v * 2.0, lambda v: v - 1.0, x)
        sel = jax.lax.select_n(jnp.clip(i, 0, 2).astype(jnp.int32), x, -x, x * x)
        table = jnp.array([3.0, 1.0, 4.0, 1.0, 5.0, 9.0])
        window = jax.lax.dynamic_slice(x * 2.0, (i,), (2,))  # computed: a select chain
        looked_up = jax.lax.dynamic_slice(table, (j + 2,), (3,))  # known: a static array
        return (jnp.stack([i, j]).astype(float), pick[None], branch, sel, window, looked_up,
                jax.lax.integer_pow(x, 3), jax.lax.integer_pow(x, -2),
                jnp.array([jnp.max(x), jnp.min(x), jnp.sum(x), jnp.prod(x)]))

    _native_equals_jit(fn, x)
    _native_equals_jit(fn, -x)
    nan_first = _native_equals_jit(lambda x: (jnp.argmax(x).astype(float)[None],),
                                   np.array([1.0, np.nan, 3.0]))
    assert nan_first[0][0] == 1.0  # argmax takes the first NaN, as XLA does


def test_unsupported_primitive_is_refused():
    """GIVEN a step with a primitive without a rule (a sort) WHEN translated THEN it is refused."""
    with x64(), pytest.raises(_cgen.TranslationError, match="sort"):
        _cgen.translate(lambda x: (jnp.sort(x),), [np.zeros(3)], "f")


def _fly_both(name, steps=300, **gains):
    """A controller built twice, native and XLA, stepped with the same smooth flight (a slow
    circle with small tracking errors, some calls time-stamped off the period): every
    command agrees to 1e-8 relative, also after a reset."""
    vehicle = psta.Vehicle.from_preset("hummingbird")
    native = psta.make_controller(name, vehicle, rate_hz=100.0, backend="native", **gains)
    xla = psta.make_controller(name, vehicle, rate_hz=100.0, backend="xla", **gains)
    assert (native.backend, xla.backend) == ("native", "xla")
    for k in range(steps):
        t = 0.01 * k + (0.002 if k % 7 == 3 else 0.0)
        c, s = np.cos(0.5 * t), np.sin(0.5 * t)
        half = 0.02 * np.sin(t)
        args = dict(position=[c + 0.01 * s, s, 1.0 + 0.02 * c], velocity=[-0.5 * s, 0.5 * c, 0.0],
                    attitude=[np.cos(half), 0.01 * s, 0.0, np.sin(half)],
                    angular_velocity=[0.01 * c, -0.01, 0.02 * s], ref_position=[c, s, 1.0],
                    ref_velocity=[-0.5 * s, 0.5 * c, 0.0], t=t)
        a, b = native.step(**args), xla.step(**args)
        got = np.r_[a.thrust_N, a.moment_Nm, a.rotor_speeds_rad_s]
        want = np.r_[b.thrust_N, b.moment_Nm, b.rotor_speeds_rad_s]
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-9, err_msg=f"step {k}")
    native.reset()
    xla.reset()
    a, b = native.step(**args), xla.step(**args)
    np.testing.assert_allclose(a.moment_Nm, b.moment_Nm, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("name", ["psta", "psmc", "psta-obs", "geometric", "pid", "smc"])
def test_controller_native_equals_xla(name):
    """GIVEN a controller built twice, native and XLA WHEN both are stepped with the same
    smooth flight THEN every command agrees to 1e-8 relative."""
    _fly_both(name)


#: every option that changes the translated step: the law's discretisation, omega_d's
#: source, method and filter, the feed-forward, and the observer's settings
OPTIONS = [
    ("psta", dict(scheme="printed")),
    ("psta", dict(scheme="explicit")),
    ("psta", dict(omega_d_method="analytic")),
    ("psta", dict(omega_d_source="command", omega_d_filter_s=0.02,
                  angular_acceleration_ff=False)),
    ("psta-obs", dict(omega_d_source="feedforward", omega_d_method="analytic")),
    ("psta-obs", dict(scheme="printed", observer={"force_gain_per_s": 5.0,
                                                  "moment_gain_per_s": 40.0})),
    ("psta-obs", dict(omega_d_source="command", scheme="explicit")),
]


@pytest.mark.slow  # a translation and a build per option
@pytest.mark.parametrize(("name", "gains"), OPTIONS,
                         ids=[f"{n}-{'-'.join(g)}" for n, g in OPTIONS])
def test_controller_options_native_equal_xla(name, gains):
    """GIVEN a controller option that changes the step's jaxpr (printed or explicit scheme,
    analytic omega_d, omega_d from the command with a filter and no feed-forward, each
    observer setting) WHEN built native and XLA and flown the same way THEN every command
    agrees to 1e-8 relative."""
    _fly_both(name, steps=120, **gains)


@pytest.mark.parametrize("rotors", ["hexa", "quad+", None])
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_native_on_other_vehicles(rotors):
    """GIVEN a hexarotor, a + quadrotor and a wrench actuator built from physical parameters
    WHEN PSTA and the geometric controller step natively and as XLA programs from a large
    error THEN the commands agree (rotor speeds included, none for the wrench actuator)."""
    kw = (dict(rotors=rotors, arm_m=0.25, kf=8e-6, km=0.02, rotor_speed_max_rad_s=1000.0,
               motor_time_constant_s=0.03) if rotors else
          dict(thrust_max_N=30.0, moment_max_Nm=[0.5, 0.5, 0.2]))
    vehicle = psta.Vehicle(mass_kg=1.5, inertia_kgm2=[0.02, 0.021, 0.035], **kw)
    for name in ("psta", "geometric"):
        native = psta.make_controller(name, vehicle, rate_hz=250.0, backend="native")
        xla = psta.make_controller(name, vehicle, rate_hz=250.0, backend="xla")
        for k in range(50):
            args = dict(position=[2.0 - 0.01 * k, -1.0, 0.5], velocity=[-0.5, 0.1, 0.0],
                        attitude=np.eye(3), angular_velocity=[0.0, 0.1, -0.05],
                        ref_position=[0.0, 0.0, 1.0])
            a, b = native.step(**args), xla.step(**args)
            assert a.rotor_speeds_rad_s.shape == b.rotor_speeds_rad_s.shape
            np.testing.assert_allclose(np.r_[a.thrust_N, a.moment_Nm, a.rotor_speeds_rad_s],
                                       np.r_[b.thrust_N, b.moment_Nm, b.rotor_speeds_rad_s],
                                       rtol=1e-8, atol=1e-9, err_msg=f"{name} step {k}")


def test_law_native_fast_path_equals_xla():
    """GIVEN two PSTA laws WHEN one gets Python floats (the native path) and the other 0-d
    arrays (the XLA program), through saturation and a NaN THEN outputs, states and the
    non-finite count agree."""
    kw = dict(K=20.0, B=8.0, H=0.4, F1=10.0, F2=5.0, F=20.0, h=1e-3)
    fast, ref = psta.PSTA(**kw), psta.PSTA(**kw)
    for k in range(2000):
        x = 0.3 * np.sin(0.01 * k) + (3.0 if k % 600 == 5 else 0.0)
        x = float("nan") if k == 1000 else x
        a, b = fast.step(x), ref.step(np.asarray(x))
        assert isinstance(a, float)
        assert abs(a - b) <= 1e-12 * (1.0 + abs(b)), k
    assert fast.nonfinite_inputs == ref.nonfinite_inputs == 1
    for f, g in zip(fast.state, ref.state, strict=True):
        assert abs(float(f) - float(g)) <= 1e-12
    assert fast.step(0.1, hi=0.5) == ref.step(0.1, hi=0.5)  # bounds: the XLA program


def test_no_compiler_falls_back_to_xla(monkeypatch, tmp_path):
    """GIVEN no C++ compiler and an empty native cache WHEN a controller is built with the
    default backend THEN it warns once and runs XLA's program; backend='native' refuses
    with one line; an unknown backend names the allowed ones."""
    monkeypatch.setenv("CXX", "no-such-compiler-psta")
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(tmp_path))
    vehicle = psta.Vehicle.from_preset("hummingbird")
    with pytest.warns(RuntimeWarning, match="native controller steps are unavailable"):
        ctrl = psta.make_controller("psta", vehicle, rate_hz=100.0)
    assert ctrl.backend == "xla"
    assert np.isfinite(ctrl.step([0, 0, 1], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0],
                                 [0, 0, 1]).thrust_N)
    with pytest.raises(ValueError, match="backend 'native': unavailable"):
        psta.make_controller("psta", vehicle, rate_hz=100.0, backend="native")
    with pytest.raises(ValueError, match=r"allowed: one of \['auto', 'native', 'xla'\]"):
        psta.make_controller("psta", vehicle, rate_hz=100.0, backend="gpu")


def _small_batch(B=6, n=300):
    from psta.experiments import speed

    sc, ctrl = speed._scenario(n)
    return sc, ctrl, speed.batch_inputs(sc, B, seed=3)


@pytest.mark.parametrize("lanes", [1, 4, 8])
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_native_batch_equals_xla_batch(lanes, monkeypatch):
    """GIVEN six vehicles (mass and inertia 0.8-1.2x, start offsets) on paper-circle at 1 kHz
    WHEN the batch runs as XLA's program and as the native loop, one vehicle per value or
    4 or 8 per vector (where the CPU has them) THEN every metric of every vehicle agrees to
    1e-8 relative."""
    from psta.experiments.batches import fly_batch

    if lanes > _cgen.cpu_lanes():
        pytest.skip(f"this CPU has no {lanes}-lane float64 vectors")
    monkeypatch.setenv("PSTA_NATIVE_LANES", str(lanes))

    sc, ctrl, inputs = _small_batch()
    xla = fly_batch(sc, ctrl, **inputs)
    nat = fly_batch(sc, ctrl, backend="native", threads=2, **inputs)
    assert set(xla.metrics) == set(nat.metrics)
    for key, want in xla.metrics.items():
        np.testing.assert_allclose(np.asarray(nat.metrics[key], float),
                                   np.asarray(want, float), rtol=1e-8, atol=1e-10, err_msg=key)
    np.testing.assert_allclose(np.asarray(nat.final[0].p), np.asarray(xla.final[0].p),
                               rtol=1e-9, atol=1e-10)


def test_native_batch_is_one_by_one_bit_for_bit():
    """GIVEN the same batch WHEN run natively in one thread, in three shards and vehicle by
    vehicle THEN the final states are identical bit for bit."""
    from psta.experiments.batches import fly_batch

    sc, ctrl, inputs = _small_batch(B=5, n=120)
    one = fly_batch(sc, ctrl, backend="native", threads=1, **inputs)
    three = fly_batch(sc, ctrl, backend="native", threads=3, **inputs)
    np.testing.assert_array_equal(np.asarray(one.final[0].p), np.asarray(three.final[0].p))
    for i in range(5):
        alone = {k: jax.tree_util.tree_map(lambda x, i=i: x[i:i + 1], v)
                 for k, v in inputs.items()}
        r = fly_batch(sc, ctrl, backend="native", **alone)
        np.testing.assert_array_equal(np.asarray(r.final[0].p)[0], np.asarray(one.final[0].p)[i])


def test_native_batch_refuses_logs_and_unknown_backends():
    """GIVEN a batch WHEN a log is asked of the native loop, or an unknown backend THEN one
    clear ValueError each."""
    from psta.experiments.batches import fly_batch

    sc, ctrl, inputs = _small_batch(B=2, n=20)
    with pytest.raises(ValueError, match="native batch keeps no log"):
        fly_batch(sc, ctrl, backend="native", log_every=1, **inputs)
    with pytest.raises(ValueError, match=r"allowed: one of \[.auto., .native., .xla.\]"):
        fly_batch(sc, ctrl, backend="gpu", **inputs)


def test_batch_without_a_compiler_falls_back_to_xla_with_one_warning(monkeypatch, tmp_path):
    """GIVEN no C++ compiler and an empty native cache WHEN a batch runs with the default
    backend THEN it warns once, runs XLA's program (the same metrics as backend='xla') and
    says so and why; backend='native' refuses with the reason."""
    from psta.experiments.batches import fly_batch

    monkeypatch.setenv("CXX", "no-such-compiler-psta-batch")
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(tmp_path))
    sc, ctrl, inputs = _small_batch(B=3, n=30)
    with pytest.warns(RuntimeWarning, match="XLA's program runs instead of the native batch "
                      "loop: no C\\+\\+ compiler 'no-such-compiler-psta-batch'"):
        auto = fly_batch(sc, ctrl, **inputs)
    assert auto.backend == "xla" and "no-such-compiler-psta-batch" in auto.fallback
    xla = fly_batch(sc, ctrl, backend="xla", **inputs)
    assert (xla.backend, xla.fallback) == ("xla", "")
    for key, want in xla.metrics.items():
        np.testing.assert_array_equal(auto.metrics[key], want, err_msg=key)
    with pytest.raises(ValueError, match="backend 'native': unavailable \\(no C"):
        fly_batch(sc, ctrl, backend="native", **inputs)
    assert not list(tmp_path.glob("*.so"))


@pytest.mark.slow  # translates the loop before the build fails
def test_batch_whose_build_fails_falls_back_once(monkeypatch, tmp_path):
    """GIVEN a compiler command that fails on every source (``false``) WHEN a batch runs with
    the default backend, twice THEN both run XLA's program, the first says the build failed
    (one warning), and the failure is remembered: the second neither translates nor builds."""
    import shutil

    from psta.experiments.batches import fly_batch
    from psta.sim import batch

    if shutil.which("false") is None:
        pytest.skip("no `false` command")
    monkeypatch.setenv("CXX", "false")
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(tmp_path))
    sc, ctrl, inputs = _small_batch(B=2, n=20)
    with pytest.warns(RuntimeWarning, match="BuildError: false failed"):
        first = fly_batch(sc, ctrl, **inputs)
    assert first.backend == "xla" and first.fallback.startswith("BuildError")
    monkeypatch.setattr(batch, "_native_batch", None)  # would raise if called again
    again = fly_batch(sc, ctrl, **inputs)
    assert (again.backend, again.fallback) == ("xla", first.fallback)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_law_without_compiler_warns_and_runs_xla(monkeypatch, tmp_path):
    """GIVEN no C++ compiler and an empty native cache WHEN a PSTA law gets a Python float
    (its native fast path) THEN it warns that XLA runs instead, and its outputs equal a
    law stepped through the XLA program; psta imports the translator only at that call."""
    import subprocess
    import sys

    code = ("import sys, psta; psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3); "
            "print('psta._cgen' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
    monkeypatch.setenv("CXX", "no-such-compiler-psta")
    monkeypatch.setenv("PSTA_NATIVE_CACHE", str(tmp_path))
    kw = dict(K=20.0, B=8.0, H=0.4, F1=10.0, F2=5.0, F=20.0, h=1e-3)
    law, ref = psta.PSTA(**kw), psta.PSTA(**kw)
    with pytest.warns(RuntimeWarning, match="native law steps are unavailable"):
        first = law.step(0.2)
    assert first == ref.step(np.asarray(0.2))
    for x in (0.1, -0.3, 2.0):
        assert law.step(x) == ref.step(np.asarray(x))


def test_cache_key_follows_translator_prelude_versions_and_compiler(monkeypatch, other_compiler):
    """GIVEN one traced step WHEN the translator's version, the prelude (vector lanes), JAX's
    version, the compiler (its --version) or a flag changes THEN the native library's cache
    key changes, so no stale library is loaded; unchanged, the key is the same."""
    with x64():
        closed = jax.make_jaxpr(lambda x: (x * 2.0,))(np.zeros(2))
    key = lambda **kw: _cgen.cache_key(closed, "", kw.get("flags", _cgen.FLAGS),  # noqa: E731
                                       kw.get("lanes", 1))
    base = key()
    assert key() == base
    assert key(flags=[*_cgen.FLAGS, "-O3"]) != base
    assert key(lanes=4) != base
    monkeypatch.setenv("CXX", other_compiler)
    assert key() != base
    monkeypatch.undo()
    assert key() == base
    monkeypatch.setattr(_cgen, "translator_version", lambda: "another translator")
    assert key() != base
    monkeypatch.undo()
    monkeypatch.setattr(_cgen, "_version", lambda dist: "0.0.0")
    assert key() != base
