"""GIVEN/WHEN/THEN tests of the shared control math and the default-gain rule.

Oracles: closed forms of each limit, the hover equilibrium, invariants of the
envelope over random demands (hypothesis), and the equivalence of PSTA and
its PD in sliding that the design rule's super-twisting gains rely on.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psta._jax import jax, jnp
from psta.controllers import control_math as cm
from psta.controllers import design
from psta.controllers.base import ControllerContext, build_controller
from psta.core.types import Reference
from psta.geometry import so3
from psta.laws.psmc import psmc_init, psmc_params, psmc_step
from psta.laws.psta import psta_init, psta_params, psta_step
from psta.vehicles.presets import preset
from psta.vehicles.quadrotor import measure, quad_state

G = 9.81
PAPER = dict(a_top=40.0 / 3.81, a_floor=0.2 * G, g=G, tan_tilt=math.tan(math.radians(40.0)))


def _env(**kw):
    e = {**PAPER, **kw}
    side = float(cm.lateral_budget(e["a_top"], e["g"], e["tan_tilt"]))
    return e, side


# --- thrust budget ------------------------------------------------------------------------

def test_vertical_priority_keeps_the_horizontal_reserve():
    """GIVEN the paper's vehicle (thrust/weight 1.07) and a horizontal demand above its
    reserve, WHEN the vertical bounds are computed, THEN the vertical command may take all
    the thrust but the reserve, and at that ceiling exactly the reserve is left sideways."""
    e, side = _env()
    reserve = 0.7 * side
    lo, hi = cm.vertical_bounds(5.0, e["a_top"], e["a_floor"], G, e["tan_tilt"], reserve)
    assert float(hi) == pytest.approx(math.sqrt(e["a_top"] ** 2 - reserve**2), rel=1e-12)
    left = cm.lateral_ceiling(hi, e["a_top"], e["tan_tilt"])
    assert float(left) == pytest.approx(reserve, rel=1e-9)
    assert float(lo) <= float(hi)


def test_small_demand_reserves_only_what_it_needs():
    """GIVEN a horizontal demand below the reserve, WHEN bounded, THEN the vertical command
    keeps exactly that demand free (no more thrust is withheld than asked for)."""
    e, side = _env()
    d = 0.3 * side
    _, hi = cm.vertical_bounds(d, e["a_top"], e["a_floor"], G, e["tan_tilt"], 0.7 * side)
    assert float(hi) == pytest.approx(math.sqrt(e["a_top"] ** 2 - d**2), rel=1e-12)


def test_descent_never_starves_the_horizontal_demand():
    """GIVEN a horizontal demand d, WHEN the vertical floor is computed, THEN the vertical
    command keeps at least d / tan(tilt_max) (up to the hover budget): with it the tilt
    limit still allows the demand sideways."""
    e, side = _env()
    for d in (0.5, 2.0, 10.0):
        lo, _ = cm.vertical_bounds(d, e["a_top"], e["a_floor"], G, e["tan_tilt"], 0.7 * side)
        need = min(d, side)
        assert float(lo) == pytest.approx(max(e["a_floor"], need / e["tan_tilt"]), rel=1e-12)
        assert float(lo) * e["tan_tilt"] >= need - 1e-12


@jax.jit
def _limited(a, a_top, tan_t, share):
    """``limit_acceleration`` of ``a`` with the bounds of ``share`` of the lateral budget."""
    side = cm.lateral_budget(a_top, G, tan_t)
    lo, hi = cm.vertical_bounds(jnp.linalg.norm(a[:2]), a_top, 0.2 * G, G, tan_t, share * side)
    return cm.limit_acceleration(a, lo, hi, a_top, tan_t), lo, hi


@settings(max_examples=200, deadline=None)
@given(ax=st.floats(-50, 50), ay=st.floats(-50, 50), az=st.floats(-50, 50),
       r=st.floats(1.05, 5.0), tilt=st.floats(10.0, 80.0), share=st.floats(0.0, 1.0))
def test_limited_acceleration_never_leaves_the_envelope(ax, ay, az, r, tilt, share):
    """GIVEN any desired acceleration and any envelope, WHEN it is limited, THEN its norm is
    within the thrust, its tilt within the limit and its vertical part within the bounds."""
    a_top, tan_t = r * G, math.tan(math.radians(tilt))
    out, lo, hi = (np.asarray(x) for x in _limited(jnp.array([ax, ay, az]), a_top, tan_t, share))
    assert np.linalg.norm(out) <= a_top * (1 + 1e-9)
    assert np.linalg.norm(out[:2]) <= out[2] * tan_t * (1 + 1e-9) + 1e-12
    assert float(lo) - 1e-9 <= out[2] <= float(hi) + 1e-9


def test_hover_is_left_untouched():
    """GIVEN the hover acceleration g e3, WHEN limited, THEN it is exactly g e3."""
    e, side = _env()
    a = jnp.array([0.0, 0.0, G])
    lo, hi = cm.vertical_bounds(0.0, e["a_top"], e["a_floor"], G, e["tan_tilt"], 0.7 * side)
    assert np.array_equal(np.asarray(cm.limit_acceleration(a, lo, hi, e["a_top"],
                                                           e["tan_tilt"])), [0.0, 0.0, G])


# --- tilt limit, floor --------------------------------------------------------------------

@pytest.mark.parametrize("r,expected", [(1.07, 40.0), (2.0, 56.25), (3.35, 60.0)])
def test_tilt_limit_from_thrust_to_weight(r, expected):
    """GIVEN a thrust/weight ratio, WHEN the tilt limit is derived, THEN it is the tilt that
    holds altitude keeping 20 % of the excess thrust, between the 40 deg floor and the
    60 deg cap (paper 1.07: floor; 2.0: acos(1/1.8); hummingbird 3.35: cap)."""
    assert cm.tilt_limit_deg(r) == pytest.approx(expected, abs=0.01)


def test_tilt_limit_is_monotone_and_capped():
    rs = np.linspace(1.0, 10.0, 200)
    tilts = [cm.tilt_limit_deg(r, cap_deg=75.0) for r in rs]
    assert np.all(np.diff(tilts) >= 0.0)
    assert max(tilts) <= 75.0
    assert cm.tilt_limit_deg(3.35, cap_deg=45.0) == 45.0


def test_thrust_floor_keeps_rotor_authority():
    """GIVEN rotors, WHEN the floor is derived, THEN it is half the hover thrust (a rotor
    vehicle's moment authority shrinks with the collective thrust); 0.2 of it otherwise."""
    assert cm.thrust_floor(10.0, rotors=True) == 5.0
    assert cm.thrust_floor(10.0, rotors=False) == 2.0
    assert cm.thrust_floor(10.0, rotors=True, floor_fraction=0.1) == 1.0


# --- shaping --------------------------------------------------------------------------------

def test_braking_shape_is_odd_monotone_linear_near_zero():
    e0 = 0.2
    e = jnp.linspace(-5.0, 5.0, 2001)
    phi = np.asarray(cm.braking_shape(e, e0))
    assert np.allclose(phi, -phi[::-1])
    assert np.all(np.diff(phi) > 0.0)
    near = np.abs(np.asarray(e)) <= e0
    assert np.array_equal(phi[near], np.asarray(e)[near])
    slope = np.asarray(jax.vmap(jax.grad(lambda x: cm.braking_shape(x, e0)))(e))
    assert np.max(np.abs(np.diff(slope))) < 0.05  # C^1: no jump in the slope at e0


def test_braking_surface_never_asks_more_than_a_brake():
    """On phi(e) + H e' = 0 the deceleration phi phi' / H^2 equals a_brake beyond e0 and is
    below it inside: the surface is planned within what the vehicle can brake with."""
    a_brake, H = 0.3, 0.4
    e0 = a_brake * H * H
    e = jnp.linspace(0.0, 20.0, 4001)
    phi = cm.braking_shape(e, e0)
    dphi = jax.vmap(jax.grad(lambda x: cm.braking_shape(x, e0)))(e)
    decel = np.asarray(phi * dphi / H**2)
    assert decel.max() <= a_brake * (1 + 1e-9)
    assert decel[np.asarray(e) > 2 * e0] == pytest.approx(a_brake, rel=1e-9)


def test_approach_limit_full_at_rest_bounded_while_closing():
    """GIVEN a vehicle above its target, WHEN it is at rest THEN the whole downward range is
    allowed; WHEN it closes in faster than v_eps THEN at most ratio x the braking
    capability; in between the bound falls monotonically with the closing speed."""
    full, brake, ratio, v_eps = 8.0, 0.36, 3.0, 0.1
    at_rest = cm.approach_limit(1.0, 0.0, full, brake, ratio, v_eps)
    fast = cm.approach_limit(1.0, 1.0, full, brake, ratio, v_eps)
    assert float(at_rest) == full
    assert float(fast) == pytest.approx(ratio * brake)
    speeds = jnp.linspace(0.0, 0.2, 50)
    vals = np.asarray(jax.vmap(lambda v: cm.approach_limit(1.0, v, full, brake, ratio,
                                                           v_eps))(speeds))
    assert np.all(np.diff(vals) <= 1e-12)
    moving_away = cm.approach_limit(1.0, -1.0, full, brake, ratio, v_eps)
    assert float(moving_away) == full


# --- desired attitude and the cascade at hover ---------------------------------------------

def test_desired_attitude_points_the_thrust_and_the_heading():
    R = np.asarray(cm.desired_attitude(jnp.array([1.0, 0.0, G]), jnp.asarray(0.3)))
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.allclose(R[:, 2], np.array([1.0, 0.0, G]) / np.hypot(1.0, G))
    assert np.isclose(np.arctan2(R[1, 0], R[0, 0]), 0.3, atol=0.02)


@pytest.mark.parametrize("name", ["psta", "psmc", "psta-obs", "geometric", "pid"])
@pytest.mark.parametrize("vehicle", ["paper", "hummingbird"])
def test_hover_equilibrium_is_exact(name, vehicle):
    """GIVEN the vehicle at rest on its reference, WHEN a controller steps, THEN it commands
    exactly m g of thrust and no moment (the limits leave hover untouched)."""
    model = preset(vehicle)
    c = build_controller(name, ControllerContext(model=model, dt=0.01))
    z3 = jnp.zeros(3)
    ref = Reference(p=z3, v=z3, a=z3, j=z3, yaw=jnp.asarray(0.0), yaw_rate=jnp.asarray(0.0))
    _, cmd = jax.jit(c.step)(c.params, c.state, measure(quad_state()), ref)
    assert float(cmd.thrust) == pytest.approx(float(model.mass) * float(model.g), rel=1e-12)
    assert np.max(np.abs(np.asarray(cmd.moment))) < 1e-12


@pytest.mark.parametrize("source", ["command", "reference"])
def test_omega_d_source(source):
    """GIVEN two measurements that differ by a position error, WHEN the cascade steps twice
    on a moving reference, THEN with "reference" omega_d is the same for both (it
    differentiates the reference's own attitude, no measured signal), with "command" it
    is not (it differentiates the commanded attitude)."""
    c = build_controller("psta", ControllerContext(model=preset("hummingbird"), dt=0.01),
                         {"omega_d_source": source, "motor_lead": False})  # the cascade's state
    step = jax.jit(c.step)
    w_d = []
    for dx in (0.0, 0.05):
        st = c.state
        for k in range(2):
            t = 0.01 * k
            ref = Reference(p=jnp.array([jnp.cos(t), jnp.sin(t), 0.0]),
                            v=jnp.array([-jnp.sin(t), jnp.cos(t), 0.0]),
                            a=jnp.array([-jnp.cos(t), -jnp.sin(t), 0.0]) * 3.0,
                            j=jnp.zeros(3), yaw=jnp.asarray(0.0), yaw_rate=jnp.asarray(0.0))
            st, _ = step(c.params, st, measure(quad_state(p=(1.0 + dx * k, 0.0, 0.0))), ref)
        w_d.append(np.asarray(st.w_d))
    same = np.allclose(w_d[0], w_d[1], rtol=0, atol=1e-12)
    assert same == (source == "reference")


@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
       st.floats(-2.0, 2.0))
@settings(max_examples=30, deadline=None)
def test_attitude_rate_is_the_derivative_of_the_attitude(ax, ay, jx, jy, yaw_rate):
    """GIVEN a desired acceleration a(t) = a0 + j t and a yaw psi(t) = 0.4 + r t
    WHEN attitude_and_rate gives the body rate of desired_attitude along (j, r)
    THEN it equals the central difference (log of R(-h)^T R(h)) / 2h to 1e-7."""
    R, w, R0, fd = _rate_and_difference(jnp.array([ax, ay, G]), jnp.array([jx, jy, 0.5]),
                                        yaw_rate)
    np.testing.assert_allclose(np.asarray(R), np.asarray(R0), atol=1e-15)
    np.testing.assert_allclose(np.asarray(w), np.asarray(fd), atol=1e-7)


@jax.jit
def _rate_and_difference(a0, j, yaw_rate, h=1e-5):
    """``attitude_and_rate`` along ``(j, yaw_rate)`` at ``(a0, 0.4)``, the attitude there
    and the central difference of ``desired_attitude`` over ``+-h`` s."""
    R, w = cm.attitude_and_rate(cm.desired_attitude, (a0, jnp.asarray(0.4)),
                                (j, jnp.asarray(yaw_rate)))
    R_at = [cm.desired_attitude(a0 + j * s, 0.4 + yaw_rate * s) for s in (-h, h)]
    fd = so3.log(R_at[0].T @ R_at[1]) / (2 * h)
    return R, w, cm.desired_attitude(a0, jnp.asarray(0.4)), fd


def test_pure_yaw_rate_is_a_body_z_rate():
    """GIVEN hover thrust and a yaw rate r, WHEN attitude_and_rate, THEN omega = (0, 0, r)."""
    _, w = cm.attitude_and_rate(cm.desired_attitude, (jnp.array([0.0, 0.0, G]),
                                                      jnp.asarray(1.1)),
                                (jnp.zeros(3), jnp.asarray(0.7)))
    np.testing.assert_allclose(np.asarray(w), [0.0, 0.0, 0.7], atol=1e-14)


def test_analytic_omega_d_equals_the_difference_on_a_smooth_reference():
    """GIVEN the cascade on a circle reference (with its jerk) at 1 kHz
    WHEN omega_d is taken analytically and by finite difference of the reference attitude
    THEN after a few steps both agree to the difference's O(dt) lag (1e-3 rad/s); and
    analytic with the 'command' source is refused, naming the field."""
    from psta.schema import SchemaError

    ctx = ControllerContext(model=preset("hummingbird"), dt=0.001)
    w_d = {}
    for method in ("difference", "analytic"):
        c = build_controller("psta", ctx, {"omega_d_method": method, "omega_d_filter_s": 0.0,
                                           "motor_lead": False})  # the cascade's state
        step, st = jax.jit(c.step), c.state
        for k in range(50):
            t, om = 0.001 * k, 2.0
            ref = Reference(p=jnp.array([jnp.cos(om * t), jnp.sin(om * t), 0.0]),
                            v=om * jnp.array([-jnp.sin(om * t), jnp.cos(om * t), 0.0]),
                            a=-om ** 2 * jnp.array([jnp.cos(om * t), jnp.sin(om * t), 0.0]),
                            j=om ** 3 * jnp.array([jnp.sin(om * t), -jnp.cos(om * t), 0.0]),
                            yaw=jnp.asarray(0.3 * t), yaw_rate=jnp.asarray(0.3))
            st, _ = step(c.params, st, measure(quad_state(p=(1.0, 0.0, 0.0))), ref)
        w_d[method] = np.asarray(st.w_d)
    assert np.linalg.norm(w_d["analytic"]) > 0.1
    np.testing.assert_allclose(w_d["analytic"], w_d["difference"], atol=1e-3)
    with pytest.raises(SchemaError, match="omega_d_method"):
        build_controller("psta", ctx, {"omega_d_method": "analytic", "omega_d_source": "command"})


def test_rate_filter_without_filtering_is_the_rate_and_its_difference():
    """GIVEN alpha = 1 (tau = 0) WHEN rate_filter steps THEN w is the raw rate exactly and
    w' its backward difference (w_raw - w_prev) / dt, whatever w'_prev was."""
    w0, wd0 = jnp.array([0.1, -0.2, 0.3]), jnp.array([5.0, 6.0, 7.0])
    raw = jnp.array([0.4, 0.0, -1.0])
    w, wd = cm.rate_filter(w0, wd0, raw, 1.0, 0.002)
    np.testing.assert_array_equal(np.asarray(w), np.asarray(raw))
    np.testing.assert_allclose(np.asarray(wd), (np.asarray(raw) - np.asarray(w0)) / 0.002,
                               rtol=1e-14)


@pytest.mark.parametrize("tau, dt", [(0.009, 0.001), (0.008, 0.002), (0.02, 0.01)])
def test_rate_filter_is_critically_damped_and_its_state_is_its_derivative(tau, dt):
    """GIVEN a unit step of the raw rate from rest WHEN rate_filter runs for 10 tau
    THEN w_k - w_{k-1} = dt w'_k at every step (its derivative is its own state), w rises
    monotonically without overshoot (critically damped), is within 1 % of 1 - (1 + t/tau)
    e^{-t/tau} plus the backward-Euler error (of order dt/tau), and ends above 0.99."""
    alpha = dt / (tau + dt)
    w, wd, ws = jnp.zeros(1), jnp.zeros(1), []
    for _ in range(int(round(10 * tau / dt))):
        w1, wd = cm.rate_filter(w, wd, jnp.ones(1), alpha, dt)
        np.testing.assert_allclose(float(w1[0] - w[0]), dt * float(wd[0]), rtol=1e-12,
                                   atol=1e-15)
        w = w1
        ws.append(float(w[0]))
    ws = np.array(ws)
    assert np.all(np.diff(ws) >= 0.0) and ws.max() <= 1.0
    t = dt * np.arange(1, len(ws) + 1)
    exact = 1.0 - (1.0 + t / tau) * np.exp(-t / tau)
    assert np.max(np.abs(ws - exact)) < 0.01 + 1.5 * dt / tau
    assert ws[-1] > 0.99


@pytest.mark.parametrize("source, rate, expected", [
    ("reference", 1000.0, 0.0), ("command", 100.0, 0.0), ("command", 500.0, 0.008),
    ("command", 1000.0, 0.009), ("feedforward", 1000.0, 0.009)])
def test_difference_omega_d_is_filtered_over_ten_ms_by_default(source, rate, expected):
    """GIVEN the default omega_d_filter_s WHEN the cascade is built THEN the analytic rate
    (reference source) is not filtered, and the difference is filtered with tau = 10 ms - dt
    (none at 100 Hz): alpha = dt / (tau + dt); a given value is kept."""
    dt = 1.0 / rate
    ctx = ControllerContext(model=preset("hummingbird"), dt=dt)
    c = build_controller("psta", ctx, {"omega_d_source": source, "motor_lead": False})
    assert float(c.params.omega_d_alpha) == pytest.approx(dt / (expected + dt), rel=1e-12)
    c = build_controller("psta", ctx, {"omega_d_source": source, "omega_d_filter_s": 0.05,
                                       "motor_lead": False})
    assert float(c.params.omega_d_alpha) == pytest.approx(dt / (0.05 + dt), rel=1e-12)


# --- the default-gain rule ------------------------------------------------------------------

def test_design_point_of_the_hummingbird():
    """GIVEN the RotorS hummingbird at 100 Hz, WHEN designed for 20 ms of latency, THEN the
    delay is 20 + 5 + 12.5 ms, the attitude frequency 0.8 / (2.058 tau) and the position
    frequency a third of it; without latency both are higher."""
    d = design.design_point(preset("hummingbird"), 0.01, 0.02)
    assert d.delay == pytest.approx(0.0375)
    assert d.omega_att[0] == pytest.approx(0.8 / (2.058 * 0.0375), rel=1e-12)
    assert d.omega_pos == pytest.approx(d.omega_att[0] / 3.0)
    fast = design.design_point(preset("hummingbird"), 0.01, 0.0)
    assert fast.omega_pos > d.omega_pos


def test_authority_bounds_the_attitude_frequency():
    """GIVEN the paper's vehicle (20 rad/s^2), WHEN designed without latency, THEN the
    attitude frequency is sqrt(alpha / e_lin) = 16.3 rad/s, not the delay bound."""
    d = design.design_point(preset("paper"), 0.01, 0.0)
    np.testing.assert_allclose(d.omega_att, math.sqrt(20.0 / design.LINEAR_ATTITUDE_RAD))


@pytest.mark.parametrize("name", ["psta", "psmc", "psta-obs", "geometric", "pid", "smc"])
def test_unknown_vehicle_gets_its_own_gains_never_another_vehicles(name):
    """GIVEN a 27 g vehicle built from the hummingbird preset with its own mass and inertia,
    WHEN the default gains resolve under either preset name or none, THEN they are the same
    (a name never selects gains) and differ from the hummingbird's."""
    small = preset("hummingbird", mass=0.027, J=(1.4e-5, 1.4e-5, 2.2e-5))
    gains = [build_controller(name, ControllerContext(model=small, dt=0.01, vehicle=v)).gains
             for v in ("hummingbird", "paper", None)]
    assert gains[0] == gains[1] == gains[2]
    hb = build_controller(name, ControllerContext(model=preset("hummingbird"), dt=0.01)).gains
    assert gains[0] != hb


def test_sta_gains_follow_the_classical_condition():
    F1, F2 = design.sta_gains(40.0, 7.0)
    assert pytest.approx(1.1 * 40.0) == F2
    assert pytest.approx(1.5 * math.sqrt(40.0 * 7.0)) == F1


# --- PSTA = its PD in sliding (the equivalence the rule relies on) ---------------------------

def _sigma_signal(h, n):
    t = np.arange(n) * h
    return 0.2 * np.sin(2.0 * t) + 0.05 * np.sin(7.0 * t)


def test_psta_equals_psmc_once_f2_exceeds_the_pd_slew():
    """GIVEN H = B/K and F2 above max |d(K sigma)/dt|, WHEN both laws follow the same sigma,
    THEN after the finite reaching time PSTA's output is PSMC's (the PD K sigma) to
    round-off."""
    K, B, h = 49.0, 14.0, 1e-3
    sig = _sigma_signal(h, 4000)
    slew = np.max(np.abs(np.diff(K * sig))) / h
    pa = psta_params(K=K, B=B, H=B / K, F1=1.5 * math.sqrt(slew * B), F2=1.1 * slew, F=1e6, h=h)
    pm = psmc_params(K=K, B=B, H=B / K, F=1e6, h=h)
    sa, sm, ua, um = psta_init(pa), psmc_init(pm), [], []
    fa, fm = jax.jit(lambda s, x: psta_step(pa, s, x)), jax.jit(lambda s, x: psmc_step(pm, s, x))
    for x in sig:
        sa, u1 = fa(sa, x)
        sm, u2 = fm(sm, x)
        ua.append(float(u1))
        um.append(float(u2))
    diff = np.abs(np.array(ua) - np.array(um))
    assert diff[1000:].max() < 1e-9 * np.max(np.abs(um))


def test_psta_without_f1_is_slew_limited_by_f2():
    """GIVEN F1 = 0 and H = B/K, WHEN sigma jumps, THEN the output moves towards K sigma by
    at most F2 h per step (F2 is the law's slew-rate bound)."""
    K, B, h, F2 = 25.0, 10.0, 1e-3, 50.0
    p = psta_params(K=K, B=B, H=B / K, F1=0.0, F2=F2, F=1e6, h=h)
    s, out = psta_init(p), []
    step = jax.jit(lambda s, x: psta_step(p, s, x))
    for _ in range(700):
        s, u = step(s, 1.0)
        out.append(float(u))
    du = np.abs(np.diff([0.0, *out]))
    assert du.max() <= F2 * h * (1 + 1e-9)
    assert out[-1] == pytest.approx(K * 1.0, rel=1e-6)  # reached after K / F2 = 0.5 s
