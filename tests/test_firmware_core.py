"""The float32 C core (``firmware/core``): build rules, the 1-D laws against hand-computed
values and against psta's JAX laws, the guard, the parameter presets' regeneration, and its
registration as psta controllers.  (Open- and closed-loop equivalence with the JAX
controllers: ``tests/test_firmware_core_equivalence.py``.)"""

import ctypes
import re
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psta._jax import jax
from psta.controllers import motor_lead
from psta.controllers.base import build_controller, controller_names
from psta.experiments.assembly import build_run, controller_context
from psta.firmware import core
from psta.firmware.core import LawParams, LawState, Measurement, Output, Reference, State
from psta.firmware.params import c_params
from psta.geometry import so3
from psta.laws import psmc_init, psmc_params, psmc_step, psta_init, psta_params, psta_step
from psta.scenarios.loader import load_scenario

INF = float("inf")


@pytest.fixture(scope="module")
def lib():
    return core.load()


def _c_sources() -> dict:
    return {p.name: p.read_text() for p in sorted(core.core_dir().glob("*.[ch]"))}


def _code(text: str) -> str:
    """C text without comments and string literals."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    return re.sub(r'"(\\.|[^"\\])*"', '""', text)


def test_sources_have_no_double_and_only_single_precision_maths():
    """GIVEN every C source and header of the core
    WHEN their code (comments and strings removed) is searched
    THEN no `double` appears, no unsuffixed floating constant, and no double-precision
    maths function (sqrt, sin, ...) is called, only their f forms; and no heap."""
    banned_calls = r"\b(sqrt|sin|cos|tan|acos|asin|atan2?|fabs|hypot|exp|log|pow|fmin|fmax)\s*\("
    for name, text in _c_sources().items():
        code = _code(text)
        assert not re.search(r"\bdouble\b", code), name
        assert not re.search(banned_calls, code), name
        assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", code), name
        # a floating literal must carry the f suffix (1.0f, 2e-3f); integers are fine
        for lit in re.findall(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d*\.\d+(?:[eE][-+]?\d+)?"
                              r"|\d+[eE][-+]?\d+)([fF]?)", code):
            assert lit[1], (name, lit[0])


def test_core_builds_cleanly_with_the_firmware_warnings(tmp_path):
    """GIVEN the core's sources WHEN each is compiled alone with -std=c99 -Wall -Wextra
    -Wdouble-promotion -Wfloat-conversion -Werror at -O2 and -Os
    THEN the compiler accepts them (no warning: -Werror), and the host library's undefined
    maths symbols are single precision only."""
    root = core.core_dir()
    for opt in ("-O2", "-Os"):
        for src in core.SOURCES:
            res = subprocess.run(["cc", *core.WARNINGS, opt, "-c", str(root / src), "-o",
                                  str(tmp_path / "x.o")], capture_output=True, text=True)
            assert res.returncode == 0, (src, opt, res.stderr)
    syms = subprocess.run(["nm", "-D", "--undefined-only", str(core.build())],
                          capture_output=True, text=True, check=True).stdout.split()
    maths = {s.split("@")[0] for s in syms} & {
        "sqrt", "sin", "cos", "acos", "fabs", "hypot", "sqrtf", "sinf", "cosf", "acosf"}
    assert maths and all(s.endswith("f") for s in maths), maths


def test_stack_usage_is_reported_and_bounded(tmp_path):
    """GIVEN the core compiled with -fstack-usage at -O2
    WHEN the per-function figures are read
    THEN every function's frame is static or bounded, and the deepest call chain
    (psta_step -> psta_obs_step -> psta_cascade_step -> ...) stays far below a Crazyflie
    app's 350-word (1400 byte) stack budget... of the *controller task*: < 4 KiB."""
    root = core.core_dir()
    for src in core.SOURCES:
        subprocess.run(["cc", *core.WARNINGS, "-O2", "-ffp-contract=off", "-fstack-usage",
                        "-c", str(root / src), "-o", str(tmp_path / (src + ".o"))],
                       check=True)
    frames = {}
    for su in tmp_path.glob("*.su"):
        for line in su.read_text().splitlines():
            where, size, kind = line.split("\t")
            frames[where.split(":")[-1]] = int(size)
            assert kind in ("static", "dynamic,bounded"), line
    chain = ["psta_step", "psta_obs_step", "psta_cascade_step", "psta_desired_attitude_rate",
             "normalise_rate"]
    assert sum(frames.get(f, 0) for f in chain) < 4096, frames


def _law(**kw) -> LawParams:
    base = dict(K=4.0, B=2.0, H=0.5, F1=0.0, F2=0.0, F=10.0, h=0.01, L=0.0)
    return LawParams(**{**base, **kw})


def test_psmc_unsaturated_is_the_discrete_pd(lib):
    """GIVEN PSMC with K = 4, B = 2, H = B/K = 0.5, h = 0.01, L = 0, F = 100 from rest
    WHEN it is fed sigma_k = e_k + H (e_k - e_{k-1})/h for errors e = 0.1, 0.12, 0.13, 0.13
    THEN (module docstring of psta.laws.psmc) the proxy follows a_2 = e exactly and the output
    is K e_k + B (e_k - e_{k-1})/h, by hand 0.4 + 20, 0.48 + 4, 0.52 + 2, 0.52."""
    p, s = _law(F=100.0), LawState()
    e_prev, out = 0.0, []
    for e in (0.1, 0.12, 0.13, 0.13):
        sigma = e + 0.5 * (e - e_prev) / 0.01
        out.append(lib.psmc_law1d_step(ctypes.byref(p), ctypes.byref(s), sigma, -INF, INF))
        e_prev = e
    assert out == pytest.approx([20.4, 4.48, 2.52, 0.52], rel=2e-5)
    assert s.a == pytest.approx(0.13, rel=1e-5)
    p.F = 10.0  # now the bound: u* = F
    assert lib.psmc_law1d_step(ctypes.byref(p), ctypes.byref(s), 10.0, -INF, INF) == F(10.0)


def test_psta_saturates_and_its_integrator_moves_by_at_most_h_kappa2(lib):
    """GIVEN PSTA (implicit) with F = 10, F2 = 50, B = 2, h = 0.01 at rest
    WHEN a large error sigma = 5 arrives
    THEN the output is the bound F = 10, and the integrator moved by exactly the
    conditioned step h F2 / B = 0.25 toward u*/B = 5 (paper sat_active02)."""
    p, s = _law(F1=10.0, F2=50.0), LawState()
    u = lib.psta_law1d_step(ctypes.byref(p), ctypes.byref(s), 0, 5.0, -INF, INF)
    assert u == F(10.0)
    assert s.v == pytest.approx(0.25, rel=1e-6)
    # a run-time bound below F wins; lo = hi pins the output
    u = lib.psta_law1d_step(ctypes.byref(p), ctypes.byref(s), 0, 5.0, 3.0, 3.0)
    assert u == F(3.0)


def F(x):  # a float32 value, exactly
    return pytest.approx(float(np.float32(x)), abs=0.0)


@pytest.mark.parametrize("scheme", [0, 1, 2])
def test_law_holds_on_a_non_finite_sigma(lib, scheme):
    """GIVEN a PSTA channel after two steps WHEN sigma is NaN or inf
    THEN the state is unchanged and the previous output is repeated."""
    p, s = _law(F1=5.0, F2=20.0), LawState()
    for sigma in (0.2, 0.3):
        u = lib.psta_law1d_step(ctypes.byref(p), ctypes.byref(s), scheme, sigma, -INF, INF)
    before = bytes(s)
    for bad in (float("nan"), INF):
        assert lib.psta_law1d_step(ctypes.byref(p), ctypes.byref(s), scheme, bad, -INF,
                                   INF) == u
        assert bytes(s) == before


@pytest.fixture(scope="module")
def jax_laws():
    """The JAX laws over a sequence, float64, gains as arguments (one compilation each)."""
    def run(step, init):
        def scan(p, sig, lo, hi):
            def body(s, x):
                s, u = step(p, s, x[0], x[1], x[2])
                return s, u
            return jax.lax.scan(body, init(p), (sig, lo, hi))[1]
        return jax.jit(scan)

    return {s: run(lambda p, st_, x, lo, hi, s=s: psta_step(p, st_, x, lo, hi, scheme=s),
                   psta_init) for s in ("implicit", "printed", "explicit")} | {
        "psmc": run(psmc_step, psmc_init)}


gains = st.fixed_dictionaries({
    "K": st.floats(0.5, 200.0), "B": st.floats(0.5, 40.0), "F1": st.floats(0.0, 300.0),
    "F2": st.floats(0.0, 2000.0), "F": st.floats(0.5, 150.0), "L": st.floats(0.0, 20.0),
    "h": st.sampled_from([1e-3, 2e-3, 1e-2])})


@settings(max_examples=25)
@given(g=gains, seed=st.integers(0, 2**31 - 1), scheme=st.sampled_from(
    ["implicit", "printed", "psmc"]))
def test_c_laws_follow_the_jax_laws(lib, jax_laws, g, seed, scheme):
    """GIVEN random gains (H = B/K as the design rule sets it), a random error sequence of
    200 steps (with run-time bounds part of the time)
    WHEN the C law (float32) and psta's JAX law (float64) run it
    THEN the outputs agree to 2e-4 of the saturation level F (float32 rounding of states
    that integrate over the run; both saturate at the same bounds) up to the first step where
    the output comes within rounding of a bound: there rounding may decide whether a law is
    saturated (seen: float64 1 ulp inside the bound, float32 on it; and both on it, one of
    them saturated), and the saturated one holds its integral a1 while the other does not, a
    discrete decision that moves the later output by up to L h a; after it both stay within
    the bounds.  The explicit scheme is left out here: it
    chatters by design, so a rounding flips its sign decisions
    (test_explicit_law_first_step_by_hand checks it)."""
    rng = np.random.default_rng(seed)
    n = 200
    sigma = np.cumsum(rng.normal(0.0, 0.02, n)) + 0.05 * np.sin(np.arange(n) * g["h"] * 6)
    lo = np.where(rng.random(n) < 0.2, -0.5 * g["F"], -np.inf)
    hi = np.where(rng.random(n) < 0.2, 0.3 * g["F"], np.inf)
    H = g["B"] / g["K"]
    if scheme == "psmc":
        jp = psmc_params(K=g["K"], B=g["B"], H=H, F=g["F"], h=g["h"], L=g["L"])
    else:
        jp = psta_params(H=H, **g)
    want = np.asarray(jax_laws[scheme](jp, sigma, lo, hi))
    p, s = LawParams(H=H, **g), LawState()
    got = []
    for k in range(n):
        if scheme == "psmc":
            got.append(lib.psmc_law1d_step(ctypes.byref(p), ctypes.byref(s), sigma[k], lo[k],
                                           hi[k]))
        else:
            code = ("implicit", "printed", "explicit").index(scheme)
            got.append(lib.psta_law1d_step(ctypes.byref(p), ctypes.byref(s), code, sigma[k],
                                           lo[k], hi[k]))
    got, F = np.asarray(got), g["F"]
    lo64, hi64 = np.maximum(-F, lo), np.minimum(F, hi)
    lo32, hi32 = lo64.astype(np.float32), hi64.astype(np.float32)  # the C law's bounds
    flips = np.flatnonzero(np.minimum(abs(want - lo64), abs(want - hi64)) <= 1e-4 * F)
    upto = flips[0] + 1 if flips.size else n
    assert np.abs(got[:upto] - want[:upto]).max() <= 2e-4 * F
    assert np.all((got >= lo32) & (got <= hi32))


def test_explicit_law_first_step_by_hand(lib):
    """GIVEN the explicit PSTA with K = 4, B = 2, H = 0, F1 = 4 (kappa_1 = 2), F2 = 6
    (kappa_2 = 3), h = 0.01 at rest WHEN sigma = 0.25 arrives
    THEN s = sigma, a' = kappa_1 sqrt(s) = 1, u = B a' = 2, v = h kappa_2 = 0.03 and
    a = h a' = 0.01 (forward Euler from the state at the start of the step)."""
    p, s = _law(H=0.0, F1=4.0, F2=6.0), LawState()
    assert lib.psta_law1d_step(ctypes.byref(p), ctypes.byref(s), 2, 0.25, -INF, INF) == F(2.0)
    assert (s.a, s.v, s.a1) == pytest.approx((0.01, 0.03, 0.0), rel=1e-6)


# --- the controllers ------------------------------------------------------------------------

HOVER_SC = ["duration_s=4", "metrics_window_s=[3, 4]"]


@pytest.fixture(scope="module")
def hover_ctrl():
    sc = load_scenario("limits-force", HOVER_SC)
    return build_run(sc, "psta-obs-c")


def _meas(p=(0.0, 0.0, 1.0), v=(0.0, 0.0, 0.0), R=None, w=(0.0, 0.0, 0.0)):
    R = np.eye(3) if R is None else R
    return Measurement.from_buffer_copy(np.concatenate(
        [p, v, np.ravel(R), w]).astype(np.float32).tobytes())


def _ref(p=(0.0, 0.0, 1.0)):
    return Reference.from_buffer_copy(np.concatenate(
        [p, np.zeros(9), [0.0, 0.0]]).astype(np.float32).tobytes())


def _step(lib, ctrl, state, meas, ref):
    out = Output()
    flags = lib.psta_step(ctypes.byref(ctrl.params.c), ctypes.byref(state), ctypes.byref(meas),
                          ctypes.byref(ref), ctypes.byref(out))
    return flags, (out.thrust, *out.moment)


def test_non_finite_input_holds_the_output_and_raises_the_flag(lib, hover_ctrl):
    """GIVEN PSTA-obs (C) on the hummingbird, 0.1 m off its hover point
    WHEN the first measurement has a NaN, then good ones follow with one inf in between
    THEN the first output is the hover command m g (flag HELD_INPUT), the inf step repeats
    the previous output, and the run after it is the run without that step, bit for bit
    (the state was not touched)."""
    ctrl = hover_ctrl.controller
    s = State.from_buffer_copy(ctrl.state)
    flags, out = _step(lib, ctrl, s, _meas(p=(np.nan, 0.0, 1.0)), _ref())
    assert flags & 0x1 and out == (np.float32(ctrl.params.c.hover_thrust), 0.0, 0.0, 0.0)
    assert out[0] == pytest.approx(0.731 * 9.81, rel=1e-6)
    clean = State.from_buffer_copy(ctrl.state)
    seq = [_meas(p=(0.1 * k / 5, 0.0, 0.9), w=(0.01 * k, 0.0, 0.0)) for k in range(6)]
    outs_clean = [_step(lib, ctrl, clean, m, _ref())[1] for m in seq]
    outs = []
    for k, m in enumerate(seq):
        outs.append(_step(lib, ctrl, s, m, _ref())[1])
        if k == 2:
            flags, held = _step(lib, ctrl, s, _meas(w=(np.inf, 0.0, 0.0)), _ref())
            assert flags & 0x1 and held == outs[-1]
    assert outs == outs_clean
    assert s.faults == 2


def test_bad_parameters_are_named_and_give_the_hover_command(lib, hover_ctrl):
    """GIVEN the hummingbird's parameters with dt = 0 (or a PSTA-obs gain K_f dt >= 2)
    WHEN psta_init checks them THEN it returns the code naming the field, and psta_step only
    repeats the hover command with the BAD_PARAMS flag."""
    p = type(hover_ctrl.controller.params.c).from_buffer_copy(hover_ctrl.controller.params.c)
    s = State()
    p.dt = 0.0
    code = lib.psta_init(ctypes.byref(s), ctypes.byref(p))
    assert lib.psta_error_name(code) == b"dt"
    out = Output()
    assert lib.psta_step(ctypes.byref(p), ctypes.byref(s), ctypes.byref(_meas()),
                         ctypes.byref(_ref()), ctypes.byref(out)) == 0x20
    assert out.thrust == np.float32(p.hover_thrust)
    p.dt, p.K_f = 0.01, 250.0
    assert lib.psta_error_name(lib.psta_init(ctypes.byref(s), ctypes.byref(p))) == b"K_f/K_M"


@given(q=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1))
def test_quaternion_to_rotation_is_psta_s(lib, q):
    """GIVEN any quaternion (w, x, y, z) WHEN the core converts it THEN R equals
    psta.geometry.so3.from_quaternion to float32 rounding (row-major, body -> world)."""
    qa = (ctypes.c_float * 4)(*q)
    R = (ctypes.c_float * 9)()
    lib.psta_quat_to_rotation(qa, R)
    assert np.allclose(np.reshape(R[:], (3, 3)), np.asarray(so3.from_quaternion(np.array(q))),
                       atol=3e-6)


def test_c_params_are_the_python_controllers_own(hover_ctrl):
    """GIVEN psta-obs built by psta's factory on the hummingbird, by default (no motor lead:
    its 12.5 ms lag is shorter than the latency budget) and with ``motor_lead = true``
    WHEN its parameters are written into psta_params_t
    THEN each field is the Python controller's value rounded to float32 (a few checked by
    name: the design rule's attitude K, the thrust floor, the observer gain, the lead's
    discrete lag coefficients)."""
    sc = load_scenario("limits-force", HOVER_SC)
    py = build_run(sc, "psta-obs").controller
    c = hover_ctrl.controller.params.c
    obs, cas = py.params, py.params.cascade
    assert float(c.att[0].K) == float(np.float32(np.asarray(cas.att.K)[0]))
    assert c.thrust_min == np.float32(cas.thrust_min) and c.K_f == np.float32(obs.K_f)
    assert c.kind == 2 and c.n_rotors == 4 and c.rotors == 1 and c.motor_lead == 0
    led = build_run(sc, "psta-obs", {"motor_lead": True}).controller
    lead = led.params  # the motor lead around it (psta.controllers.motor_lead)
    c = c_params(led, hover_ctrl.context)
    assert float(c.att[0].K) == float(np.float32(np.asarray(lead.inner.cascade.att.K)[0]))
    a_up, a_down, a_r = (float(a) for a in motor_lead.alphas(lead))
    assert c.motor_lead == 1 and c.motor_alpha_lead == np.float32(a_r)
    assert c.motor_alpha_down == np.float32(a_down) < c.motor_alpha_up == np.float32(a_up)
    with pytest.raises(ValueError, match="allowed"):
        c_params(build_run(sc, "geometric").controller, hover_ctrl.context)


def test_committed_presets_equal_a_fresh_generation():
    """GIVEN the committed firmware/core/psta_params_presets.{h,c}
    WHEN the generator renders them again from psta's design rule and scenario files
    THEN the text is identical (regenerate with python -m psta.firmware.generate)."""
    from psta.firmware.generate import render

    h, c = render()
    root = core.core_dir()
    assert (root / "psta_params_presets.h").read_text() == h
    assert (root / "psta_params_presets.c").read_text() == c


def test_compiled_preset_is_byte_for_byte_the_python_struct(lib):
    """GIVEN the preset hummingbird_psta_500hz compiled into the library
    WHEN it is compared with c_params of psta's controller at 500 Hz
    THEN every byte agrees (the generator's literals are exact float32 values)."""
    from psta.firmware.generate import preset_params

    got = lib.psta_params_preset(b"hummingbird_psta_500hz").contents
    assert bytes(got) == bytes(preset_params("hummingbird-circle", "psta", 500))
    assert not lib.psta_params_preset(b"nope")


def test_c_core_controllers_are_registered_and_take_the_scenario_gains():
    """GIVEN the registry WHEN it is listed THEN psta-c, psmc-c and psta-obs-c are there, and
    on paper-circle psta-c takes [controllers.psta]'s gains (omega_d_source = command)."""
    names = controller_names()
    assert {"psta-c", "psmc-c", "psta-obs-c"} <= set(names)
    sc = load_scenario("paper-circle", ["duration_s=1", "metrics_window_s=[0.5, 1]"])
    run = build_run(sc, "psta-c")
    assert run.controller.gains["omega_d_source"] == "command"
    assert run.controller.params.c.omega_d_from_reference == 0
    assert not run.controller.jittable
    ctx = controller_context(sc)
    own = build_controller("psta-c", ctx, {"omega_d_source": "feedforward"})
    assert own.params.c.omega_d_include_estimate == 1


@pytest.mark.slow
def test_sweep_runs_the_c_core_one_by_one_like_the_python_controller():
    """GIVEN a 2-sample sweep of hummingbird-circle (mass and start varied) for psta-c
    WHEN the sweep worker runs it THEN its samples take the rollout path (a host controller),
    end ok, and their RMSE is within 2 % or 0.5 mm of the Python psta's on the same samples."""
    from psta.sweep import samples, worker
    from psta.sweep.spec import parse_sweep_spec

    spec = parse_sweep_spec({
        "name": "c", "scenario": "hummingbird-circle", "controllers": ["psta-c"],
        "samples": 2, "overrides": ["duration_s=2", "metrics_window_s=[1, 2]"],
        "parameters": {
            "vehicle.mass_scale": {"dist": "uniform", "low": 0.9, "high": 1.1},
            "initial.position_offset_m.x": {"dist": "uniform", "low": -0.1, "high": 0.1}}})
    vals = [samples.draw_sample(spec.parameters, spec.seed, i) for i in range(2)]
    rows = worker.run_samples(spec.plan["scenario"], ["psta-c"], [0, 1], vals, 2, 5.0)
    _, sc, ctx = worker.scenario_of(spec.plan["scenario"])
    for v, row in zip(vals, rows, strict=True):
        py = worker.rollout_metrics(sc, build_controller("psta", ctx, sc.gains("psta")),
                                    worker.make_variant(sc, v))
        assert row["path"] == "rollout" and row["status"] == "ok"
        assert abs(row["pos_rmse_m"] - py["pos_rmse_m"]) <= max(0.02 * py["pos_rmse_m"], 5e-4)
