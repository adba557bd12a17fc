"""The public API: vehicles from physical parameters, compiled controllers, frames, hygiene."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import psta
from psta.geometry import frames, so3
from psta.vehicles.presets import preset

QUADX = dict(mass_kg=1.2, inertia_kgm2=[0.012, 0.012, 0.021], rotors="quadx", arm_m=0.18,
             kf=1.1e-5, km=0.016, rotor_speed_max_rad_s=900.0, motor_time_constant_s=0.02)


@pytest.mark.parametrize("layout", ["quad+", "quadx", "hexa"])
def test_allocation_round_trip(layout):
    """GIVEN a layout, WHEN a feasible wrench goes to rotor speeds and back, THEN it is the
    same wrench (hexa: the least-squares allocation of six rotors)."""
    v = psta.Vehicle(**{**QUADX, "rotors": layout})
    n = {"quad+": 4, "quadx": 4, "hexa": 6}[layout]
    assert v.allocation.shape == (4, n)
    T, M = 0.7 * 1.2 * 9.81 * 1.5, np.array([0.05, -0.04, 0.01])
    w = v.rotor_speeds(T, M)
    assert w.shape == (n,) and np.all(w > 0)
    thrust, moment = v.wrench(w)
    assert thrust == pytest.approx(T, rel=1e-12)
    np.testing.assert_allclose(moment, M, atol=1e-12)


def test_rotor_list_and_presets_agree():
    """The RotorS hummingbird given rotor by rotor equals the preset's allocation."""
    kf, km, arm = 8.54858e-06, 0.016, 0.17
    rotors = [psta.Rotor((arm, 0.0), -1, kf, km), psta.Rotor((0.0, arm), 1, kf, km),
              psta.Rotor((-arm, 0.0), -1, kf, km), psta.Rotor((0.0, -arm), 1, kf, km)]
    v = psta.Vehicle(mass_kg=0.731, inertia_kgm2=[0.007, 0.007, 0.012], rotors=rotors,
                     rotor_speed_max_rad_s=838.0, motor_time_constant_s=(0.0125, 0.025))
    hb = preset("hummingbird")
    np.testing.assert_allclose(v.allocation, np.asarray(hb.allocation), rtol=1e-12)
    assert float(v.params.thrust_max) == pytest.approx(float(hb.thrust_max))


@pytest.mark.parametrize("kwargs,field", [
    (dict(mass_kg=-1), "mass_kg"),
    (dict(inertia_kgm2=[1, 1]), "inertia_kgm2"),
    (dict(inertia_kgm2=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]), "inertia_kgm2"),
    (dict(rotors="octo"), "rotors"),
    (dict(kf=None), "kf"),
    (dict(rotor_speed_max_rad_s=0), "rotor_speed_max_rad_s"),
    (dict(motor_time_constant_s=-0.1), "motor_time_constant_s"),
    (dict(rotors=None), "rotors"),
    (dict(rotors=[psta.Rotor((0.1, 0), 1, 1e-5, 0.01)] * 4), "rotors"),
])
def test_bad_vehicles_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"field '{field}"):
        psta.Vehicle(**{**QUADX, **kwargs})


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_wrench_vehicle_with_limits_per_axis():
    v = psta.Vehicle(mass_kg=3.81, inertia_kgm2=[0.1, 0.1, 0.1], thrust_max_N=40.0,
                     moment_max_Nm=[2.0, 2.0, 1.0])
    np.testing.assert_allclose(np.asarray(v.params.moment_max), [2.0, 2.0, 1.0])
    assert float(v.params.rotors) == 0.0 and v.rotors == ()
    c = psta.make_controller("psta", v, 100.0)
    cmd = c.step([0, 0, 0], [0, 0, 0], np.eye(3), [0, 0, 0], ref_position=[0, 0, 0])
    assert cmd.thrust_N == pytest.approx(3.81 * 9.81) and cmd.rotor_speeds_rad_s.size == 0


def test_quaternion_and_rotation_matrix_give_the_same_command():
    c = psta.make_controller("psta", psta.Vehicle(**QUADX), 200.0)
    q = np.array([np.cos(0.2), 0.1, 0.0, np.sin(0.2)])
    q /= np.linalg.norm(q)
    R = np.asarray(so3.from_quaternion(q))
    args = dict(position=[0.1, 0, 1], velocity=[0, 0.2, 0], angular_velocity=[0, 0, 0.1],
                ref_position=[0, 0, 1.2])
    a = c.step(attitude=q, **args)
    c.reset()
    b = c.step(attitude=R, **args)
    assert a.thrust_N == pytest.approx(b.thrust_N, rel=1e-12)
    np.testing.assert_allclose(a.moment_Nm, b.moment_Nm, atol=1e-12)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_controller_flies_the_simulator_and_resets():
    """The API's controller in a hand-written loop on psta's rigid body reaches the set point;
    reset() reproduces the first command exactly; a jittered time stamp changes the step."""
    from psta._jax import jax, x64
    from psta.core.types import Wrench
    from psta.vehicles.quadrotor import QuadState, quad_step

    v = psta.Vehicle(**QUADX)
    c = psta.make_controller("psta", v, 200.0)
    with x64():
        s = QuadState(p=np.array([0.5, -0.3, 1.0]), v=np.zeros(3), R=np.eye(3), w=np.zeros(3),
                      rotor_speed=v.rotor_speeds(1.2 * 9.81, np.zeros(3)))
        step = jax.jit(lambda s, cmd: quad_step(v.params, s, cmd, 0.0, 0.005, 5)[0])
        first = None
        for _ in range(1000):  # 5 s
            cmd = c.step(np.asarray(s.p), np.asarray(s.v), np.asarray(s.R), np.asarray(s.w),
                         ref_position=[0.0, 0.0, 1.5])
            first = first or cmd
            s = step(s, Wrench(np.float64(cmd.thrust_N), cmd.moment_Nm))
    assert np.linalg.norm(np.asarray(s.p) - [0, 0, 1.5]) < 0.01
    c.reset()
    again = c.step([0.5, -0.3, 1.0], [0, 0, 0], np.eye(3), [0, 0, 0], ref_position=[0, 0, 1.5])
    assert again.thrust_N == first.thrust_N
    c.reset()
    c.step([0.5, -0.3, 1.0], [0, 0, 0], np.eye(3), [0, 0, 0], ref_position=[0, 0, 1.5], t=0.0)
    on = c.step([0.5, -0.3, 1.0], [0, 0, 0], np.eye(3), [0, 0, 0], ref_position=[0, 0, 1.5],
                t=0.005)
    c.reset()
    c.step([0.5, -0.3, 1.0], [0, 0, 0], np.eye(3), [0, 0, 0], ref_position=[0, 0, 1.5], t=0.0)
    late = c.step([0.5, -0.3, 1.0], [0, 0, 0], np.eye(3), [0, 0, 0], ref_position=[0, 0, 1.5],
                  t=0.009)
    assert late.thrust_N != on.thrust_N


def test_gains_override_and_bad_names():
    v = psta.Vehicle(**QUADX)
    c = psta.make_controller("psta", v, 200.0, position={"K": 30.0})
    assert c.gains["position"]["K"] == [30.0] * 3
    with pytest.raises(ValueError, match="positon"):
        psta.make_controller("psta", v, 200.0, positon={"K": 30.0})
    with pytest.raises(ValueError, match="unknown controller"):
        psta.make_controller("pstaa", v, 200.0)


def test_frames_against_known_rotations():
    """GIVEN a vehicle heading north, level, in NED (R = I), THEN in ENU its body x points
    north (+y) and its yaw is 90 deg; vectors and rotations convert back exactly."""
    R = frames.rotation_ned_frd_to_enu_flu(np.eye(3))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, 1])  # FLU z up = -FRD z down
    assert frames.yaw_ned_to_enu(0.0) == pytest.approx(np.pi / 2)
    p = np.array([1.0, 2.0, -3.0])  # 1 m north, 2 m east, 3 m up
    np.testing.assert_allclose(frames.ned_to_enu(p), [2.0, 1.0, 3.0])
    np.testing.assert_allclose(frames.enu_to_ned(frames.ned_to_enu(p)), p)
    Rr = np.asarray(so3.exp(np.array([0.1, -0.2, 0.3])))
    np.testing.assert_allclose(frames.rotation_enu_flu_to_ned_frd(
        frames.rotation_ned_frd_to_enu_flu(Rr)), Rr, atol=1e-15)


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_importing_and_using_psta_leaves_the_host_jax_alone():
    """A float32 host computation before and after building and stepping a controller and a
    law: same dtype and bits, XLA_FLAGS and jax_enable_x64 untouched; psta's results are
    float64 all the same."""
    code = textwrap.dedent("""
        import os, json
        import numpy as np, jax, jax.numpy as jnp
        flags = os.environ.get("XLA_FLAGS")
        f = jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)
        before = f(jnp.linspace(0.0, 1.0, 7))
        import psta
        v = psta.Vehicle(mass_kg=1.2, inertia_kgm2=[0.012, 0.012, 0.021], rotors="quadx",
                         arm_m=0.18, kf=1.1e-5, km=0.016, rotor_speed_max_rad_s=900.0)
        c = psta.make_controller("psta-obs", v, 200.0)
        cmd = c.step([0, 0, 1], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0], ref_position=[0, 0, 1.5])
        law = psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3)
        u = law.step(0.1)
        after = f(jnp.linspace(0.0, 1.0, 7))
        print(json.dumps({
            "dtype": [str(before.dtype), str(after.dtype), str(jnp.ones(2).dtype)],
            "same": bool(jnp.all(before == after)),
            "flags": os.environ.get("XLA_FLAGS") == flags,
            "x64": bool(jax.config.jax_enable_x64),
            "thrust": cmd.thrust_N, "u": u, "u_type": type(u).__name__}))
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    import json

    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["dtype"] == ["float32", "float32", "float32"]
    assert out["same"] and out["flags"] and not out["x64"]
    v = psta.Vehicle(**{k: QUADX[k] for k in QUADX if k != "motor_time_constant_s"})
    here = psta.make_controller("psta-obs", v, 200.0).step(
        [0, 0, 1], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0], ref_position=[0, 0, 1.5])
    assert out["thrust"] == pytest.approx(here.thrust_N, rel=1e-9)  # float64 in both
    assert out["u_type"] == "float"
    # the law's output in float64: a float32 computation would be off by about 1e-7
    ref = psta.PSTA(K=20, B=8, H=0.4, F1=10, F2=5, F=20, h=1e-3).step(0.1)
    assert out["u"] == pytest.approx(ref, rel=1e-12)


def test_readme_api_example_runs():
    """The README's example, extracted and run as it is printed."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    start = text.index("<!-- api-example -->")
    block = text[start:].split("```python", 1)[1].split("```", 1)[0]
    res = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "thrust" in res.stdout


@pytest.mark.parametrize("n", [0, 1, 24, 48, 49, 78, 230, 480, 481, 5000])
def test_split_small_cuts_only_long_vectors_and_loses_nothing(n):
    """GIVEN a vector of n floats (NumPy or JAX)
    WHEN psta._jax.split_small cuts it for a per-step program
    THEN up to WHOLE_BUFFER floats, and beyond MAX_PIECES pieces, it stays whole; in between
    every piece has at most SMALL_BUFFER floats; join_small puts the pieces back together."""
    from psta._jax import MAX_PIECES, SMALL_BUFFER, WHOLE_BUFFER, jnp, join_small, split_small

    v = np.arange(float(n))
    for vec in (v, jnp.asarray(v)):
        pieces = split_small(vec)
        if n <= WHOLE_BUFFER or n > MAX_PIECES * SMALL_BUFFER:
            assert len(pieces) == 1
        else:
            assert 1 < len(pieces) <= MAX_PIECES
            assert all(0 < len(p) <= SMALL_BUFFER for p in pieces)
        np.testing.assert_array_equal(np.asarray(join_small(pieces)), v)


def test_unless_runs_the_function_once_or_gives_zeros():
    """GIVEN a function of several arrays returning a pytree, a constant inside it
    WHEN psta._jax.unless calls it inside a jitted scan, with skip False, then True
    THEN it gives fn's values, then zeros of the same shapes and dtypes."""
    from psta._jax import jax, jnp, unless

    def fn(a, b, k):
        return {"x": a * b + jnp.array([1.0, 2.0, 3.0]), "n": k + 1, "s": jnp.sum(a)}

    def body(carry, skip):
        out = unless(skip, fn, carry, jnp.full(3, 2.0), jnp.asarray(4))
        return carry + 1.0, out

    _, out = jax.jit(lambda c, s: jax.lax.scan(body, c, s))(jnp.ones(3),
                                                         jnp.array([False, True]))
    np.testing.assert_array_equal(np.asarray(out["x"]), [[3.0, 4.0, 5.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(np.asarray(out["n"]), [5, 0])
    np.testing.assert_array_equal(np.asarray(out["s"]), [3.0, 0.0])
    assert out["n"].dtype == jnp.asarray(4).dtype
