"""Oracles of the baseline controllers: geometric (Lee et al. 2010) and the cascaded PID.

Closed loops run on the rigid-body plant (:func:`psta.sim.runner.rollout`)
at 100 Hz with 10 plant sub-steps unless stated, on the RotorS hummingbird
(rotor model, motor lag, no drag) and the paper's vehicle (m = 3.81 kg,
J = 0.1 I, |T| <= 40 N, |M| <= 2 N m, drag 0.85 N s/m).  Every bound is
derived in the test's docstring, mostly from the linearised translational
loop, and asserted with margin.
"""

import math

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.controllers import design
from psta.controllers.base import (
    ControllerContext,
    build_controller,
    controller_names,
    resolve_gains,
)
from psta.core.types import Reference
from psta.experiments.assembly import fly
from psta.scenarios.loader import build_scenario, load_scenario
from psta.vehicles.presets import preset
from psta.vehicles.quadrotor import measure, quad_state

W = 2.0 * math.pi * 0.1  #: rad/s, the circle's angular rate (1 m, 0.1 Hz)
OFFSET = (0.6, -0.48, 0.64)  #: m, a 1 m start offset from the hover point
DRAG = 0.85  #: N s/m, the paper vehicle's drag
VEHICLES = ("hummingbird", "paper")
PX4_XY = dict(K_p=0.95, K_vp=1.8, K_vi=0.4, K_vd=0.2)  #: PX4 horizontal defaults


def hover_scenario(vehicle, duration_s=20.0, initial=OFFSET, disturbance=(), **vehicle_over):
    return build_scenario({
        "name": "hover-test", "duration_s": duration_s, "control_rate_hz": 100.0,
        "plant_substeps": 10, "vehicle": {"preset": vehicle, **vehicle_over},
        "initial": {"position_m": list(initial)},
        "trajectory": {"kind": "hover", "point_m": [0.0, 0.0, 0.0]},
        "disturbance": list(disturbance),
    })


def circle_scenario(vehicle, duration_s=30.0, rate_hz=100.0, substeps=10, extra=()):
    """``paper-circle`` without disturbances, started on the circle at the reference velocity."""
    return load_scenario("paper-circle", [
        "disturbance=[]", f'vehicle.preset="{vehicle}"', "initial.position_m=[1, 0, 0]",
        f"initial.velocity_m_s=[0, {W!r}, 0]", f"duration_s={duration_s}",
        f"metrics_window_s=[0, {duration_s}]",
        f"control_rate_hz={rate_hz}", f"plant_substeps={substeps}", *extra])


def run(name, scenario, gains=None):
    ctx = ControllerContext(model=scenario.vehicle, dt=scenario.dt,
                            vehicle=scenario.vehicle_name)
    return fly(scenario, build_controller(name, ctx, gains))


def error(log):
    return np.linalg.norm(log.p - log.ref_p, axis=1)


def window(log, t0):
    return log.t >= t0 - 1e-9


def px4_circle_amplitude(c):
    """Steady error amplitude of the linearised PX4 horizontal loop on the circle, m.

    With the attitude loop taken as instantaneous, per horizontal axis
    (``e = x_d - x``, ``c`` = drag / mass):

    .. math::

        [(1 + K_{vd}) s^2 + (K_{vp} + c) s + K_{vp} K_p + K_{vi} (K_p + s)/s] E
        = (K_{vd} s^2 + c s) X_d

    The D term acts on the measured acceleration, so it cancels the share
    ``K_vd`` of the acceleration feed-forward (as in PX4), and the drag is
    not modelled by the controller.
    """
    g = PX4_XY
    s = 1j * W
    lhs = ((1 + g["K_vd"]) * s**2 + (g["K_vp"] + c) * s + g["K_vp"] * g["K_p"]
           + g["K_vi"] * (g["K_p"] + s) / s)
    return abs((g["K_vd"] * s**2 + c * s) / lhs)


# --- registration and gains -----------------------------------------------------------------

def test_registered():
    assert {"geometric", "pid"} <= set(controller_names())


def test_geometric_default_gains_are_published_only_on_their_vehicle():
    """GIVEN the RotorS hummingbird, the paper's vehicle and a 27 g vehicle under the
    hummingbird's preset name, WHEN the geometric gains resolve, THEN only the unmodified
    hummingbird gets RotorS's published numbers; the others get the design rule
    ``k_x = m omega_p^2``, ``k_v = 2 m omega_p``, ``k_R = J omega_a^2``,
    ``k_omega = 2 J omega_a`` of their own design point."""
    hb = preset("hummingbird")
    g = resolve_gains("geometric", ControllerContext(model=hb, dt=0.01, vehicle="hummingbird"))
    assert g["position_gain_N_per_m"] == [4.0] * 3
    assert g["velocity_gain_Ns_per_m"] == [2.2] * 3
    assert g["attitude_gain_Nm_per_rad"] == [0.7, 0.7, 0.035]
    assert g["rate_gain_Nms_per_rad"] == [0.1, 0.1, 0.025]
    small = preset("hummingbird", mass=0.027, J=(1.4e-5, 1.4e-5, 2.2e-5))
    for model, name in ((preset("paper"), "paper"), (small, "hummingbird")):
        ctx = ControllerContext(model=model, dt=0.01, vehicle=name)
        p = resolve_gains("geometric", ctx)
        d = design.design_point(model, 0.01, ctx.latency_s)
        m, J = float(model.mass), np.diagonal(np.asarray(model.J))
        np.testing.assert_allclose(p["position_gain_N_per_m"], m * d.omega_pos**2)
        np.testing.assert_allclose(p["velocity_gain_Ns_per_m"], 2 * m * d.omega_pos)
        np.testing.assert_allclose(p["attitude_gain_Nm_per_rad"], J * d.omega_att**2)
        np.testing.assert_allclose(p["rate_gain_Nms_per_rad"], 2 * J * d.omega_att)
    over = resolve_gains("geometric", ControllerContext(model=preset("paper"), dt=0.01),
                         {"position_gain_N_per_m": 10.0})
    assert over["position_gain_N_per_m"] == [10.0] * 3


def test_pid_preset_overrides_and_validation():
    ctx = ControllerContext(model=preset("paper"), dt=0.01, vehicle="paper")
    c = build_controller("pid", ctx, {"preset": "platform", "velocity_p_per_s": 2.0})
    assert c.gains["velocity_p_per_s"] == [2.0] * 3
    np.testing.assert_allclose(c.gains["position_p_per_s"], [0.028 / 0.076, 0.058 / 0.11,
                                                             50.0 / 23.0])
    with pytest.raises(ValueError, match="preset"):
        build_controller("pid", ctx, {"preset": "ardupilot"})


def test_pid_platform_preset_reproduces_the_platform_pd_gains():
    """One step at hover on the paper vehicle: the printed N m and N gains come out.

    Small roll ``phi``: ``tau_x = -7.63 phi``; roll rate ``p``:
    ``tau_x = -0.95 p`` (pitch 1.55); height error ``dz``:
    ``T = m g + 50 dz`` (no tilt compensation, level vehicle).
    """
    model = preset("paper")
    c = build_controller("pid", ControllerContext(model=model, dt=0.01, vehicle="paper"),
                        {"preset": "platform"})
    z3 = np.zeros(3)
    ref = Reference(p=z3, v=z3, a=z3, j=z3, yaw=np.float64(0.0), yaw_rate=np.float64(0.0))

    step = jax.jit(c.step)

    def wrench(**kw):
        _, cmd = step(c.params, c.state, measure(quad_state(**kw)), ref)
        return np.asarray(cmd.moment), float(cmd.thrust)

    phi = 1e-3
    M, _ = wrench(rpy=(phi, 0.0, 0.0))
    assert M[0] == pytest.approx(-7.63 * phi, rel=1e-4)
    M, _ = wrench(w=(1e-3, 2e-3, 0.0))
    np.testing.assert_allclose(M[:2], [-0.95e-3, -1.55 * 2e-3], rtol=1e-9)
    _, thrust = wrench(p=(0.0, 0.0, -0.02))
    assert thrust == pytest.approx(3.81 * 9.81 + 50.0 * 0.02, rel=1e-12)


@pytest.mark.parametrize("name", ["geometric", "pid"])
def test_step_is_batchable(name):
    """Branch-free steps: ``vmap`` over a batch of states equals the single calls."""
    c = build_controller(name, ControllerContext(model=preset("paper"), dt=0.01, vehicle="paper"))
    z3 = jnp.zeros(3)
    ref = Reference(p=z3, v=z3, a=z3, j=z3, yaw=jnp.asarray(0.3), yaw_rate=jnp.asarray(0.1))
    starts = [dict(p=(0.1, 0.0, 0.0), rpy=(0.05, 0.0, 0.0)),
              dict(p=(0.0, 0.2, -0.3), w=(0.1, -0.2, 0.3))]
    meas = [measure(quad_state(**kw)) for kw in starts]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *meas)
    states = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), c.state)
    _, cmd = jax.jit(jax.vmap(c.step, in_axes=(None, 0, 0, None)))(c.params, states, batch, ref)
    single = jax.jit(c.step)
    for i, m in enumerate(meas):
        _, one = single(c.params, c.state, m, ref)
        np.testing.assert_allclose(cmd.thrust[i], one.thrust, rtol=1e-12)
        np.testing.assert_allclose(cmd.moment[i], one.moment, rtol=1e-10, atol=1e-14)


# --- hover from a 1 m offset -----------------------------------------------------------------

@pytest.mark.parametrize("vehicle", VEHICLES)
def test_geometric_hover_from_1m_offset(vehicle):
    """Exact hover model, no disturbance: exponential convergence to the point.

    The slowest closed-loop pole of the translational loop has real part
    ``-(k_v + D) / (2 m)`` = -1.50 1/s (hummingbird) and -1.65 1/s (paper);
    over 15 s that is a factor ``e^{-22.6} = 1.5e-10``.  The bound 1e-6 m
    leaves four orders of magnitude for the saturated start (thrust and
    moment clamps bind on the paper vehicle for the first second).
    """
    log = run("geometric", hover_scenario(vehicle))
    e = error(log)
    assert e[0] == pytest.approx(1.0)
    assert np.all(np.isfinite(e))
    assert e[window(log, 15.0)].max() < 1e-6


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_pid_hover_from_1m_offset(vehicle):
    """PX4 preset (asked for: the default is the design rule): settles to below 1 cm by 15 s.

    The linearised horizontal loop ``(1 + K_vd) s^3 + (K_vp + c) s^2 +
    (K_vp K_p + K_vi) s + K_vi K_p`` has its slowest pole at -0.21 1/s (the
    velocity integrator; -0.22 with the paper's drag), so the error decays
    like ``e^{-0.21 t}``; from 1 m that bounds it by 4 cm at 15 s, and the
    linear model's own prediction is 1.1 mm (its residue is small).  The
    1 cm bound is about 7x that prediction, for the attitude loop's lag.
    """
    log = run("pid", hover_scenario(vehicle), {"preset": "px4"})
    e = error(log)
    assert np.all(np.isfinite(e))
    assert e[window(log, 15.0)].max() < 1e-2
    assert e[-1] < e[window(log, 10.0)].max()  # still converging, no limit cycle


# --- the undisturbed circle --------------------------------------------------------------------

@pytest.mark.parametrize("vehicle", VEHICLES)
def test_geometric_tracks_the_circle(vehicle):
    """Steady error equals the drag-forced response of the linear loop (5 %).

    The law does not model drag; with the attitude tracked,
    ``m e'' + (k_v + D) e' + k_x e = -D v_d``, so on the circle
    ``|e| = D |v_d| / |k_x - m w^2 + i (k_v + D) w|`` = 2.51 cm on the paper
    vehicle (``|v_d| = 0.63 m/s``) and 0 on the drag-free hummingbird, where
    only the rotor lag and the zero-order hold remain (measured 2e-5 m;
    bound 1e-4 m).
    """
    sc = circle_scenario(vehicle)
    log = run("geometric", sc)
    e = error(log)[window(log, 20.0)]
    m = float(sc.vehicle.mass)
    D = float(sc.vehicle.drag[0])
    gains = resolve_gains("geometric", ControllerContext(sc.vehicle, sc.dt, vehicle))
    k_x, k_v = gains["position_gain_N_per_m"][0], gains["velocity_gain_Ns_per_m"][0]
    predicted = D * W / abs(k_x - m * W**2 + 1j * (k_v + D) * W)
    assert e.max() == pytest.approx(predicted, rel=0.05, abs=1e-4)
    assert e.max() - e.min() < 0.05 * predicted + 1e-4  # a steady circle of error


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_pid_tracks_the_circle(vehicle):
    """PX4 preset: within [0.6, 1.5] of the linear loop's amplitude, and below 10 cm.

    :func:`px4_circle_amplitude` predicts 4.6 cm (hummingbird: the D term on
    the measured acceleration cancels 20 % of the feed-forward) and 9.1 cm
    (paper: drag as well); the attitude loop (about 8 rad/s) and the motor
    lag add a phase lag the linear model leaves out, hence the band.
    """
    sc = circle_scenario(vehicle)
    log = run("pid", sc, {"preset": "px4"})
    e = error(log)[window(log, 20.0)]
    predicted = px4_circle_amplitude(float(sc.vehicle.drag[0]) / float(sc.vehicle.mass))
    assert 0.6 * predicted < e.max() < 1.5 * predicted
    assert e.max() < 0.10


def test_pid_platform_preset_circle_matches_its_linear_loop():
    """The platform's PID (no feed-forward) lags the circle by the amount its gains imply.

    Per axis, ``a = K_vp (K_p e + e')`` with ``e = x_d - x`` and drag
    ``c = D/m``: ``E/X_d = (s^2 + c s) / (s^2 + (K_vp + c) s + K_vp K_p)``;
    with ``K_vp K_p = g kp``, ``K_vp = g kd`` this is 0.675 m in x and
    0.501 m in y.  The measured amplitudes agree within 15 % (the platform's
    position loop is slower than the circle: its poles are at 0.52 and
    0.75 rad/s against w = 0.63 rad/s).
    """
    sc = circle_scenario("paper")
    log = run("pid", sc, {"preset": "platform"})
    d = np.abs(log.p - log.ref_p)[window(log, 20.0)]
    c = DRAG / 3.81
    s = 1j * W
    for axis, (kp, kd) in enumerate([(0.028, 0.076), (0.058, 0.11)]):
        predicted = abs((s**2 + c * s) / (s**2 + (9.81 * kd + c) * s + 9.81 * kp))
        assert d[:, axis].max() == pytest.approx(predicted, rel=0.15)
    assert d[:, 2].max() < 0.01


def test_pid_platform_preset_holds_hover():
    """No integrators, exact hover thrust: converges; the platform's slow x loop sets the pace.

    Slowest pole of ``s^2 + (g kd + c) s + g kp`` (x: kp 0.028, kd 0.076):
    real part -0.48 1/s, so 1 m decays to about ``e^{-0.48 * 20} = 7e-5`` m
    by 20 s; bound 1 mm.
    """
    log = run("pid", hover_scenario("paper", duration_s=25.0), {"preset": "platform"})
    e = error(log)
    assert e[window(log, 20.0)].max() < 1e-3


# --- exact model: Lee et al.'s exponential stability -------------------------------------------

def test_geometric_exact_model_error_converges_to_zero():
    """Exact model (drag 0), analytic ``omega_d``: the error decays to a residual O(dt).

    Lee et al. prove exponential stability in continuous time; the sampled
    loop keeps a residual from the zero-order hold and the backward
    difference of ``omega_d``, first order in ``dt``.  Measured: 1.8e-6 m at
    100 Hz, 1.8e-7 m at 1 kHz (the start transient is 1.4 cm).  Asserted:
    the residual is below 1e-5 m at 100 Hz and shrinks at least 5x for a
    10x smaller ``dt``.
    """
    residual = []
    for rate, substeps in ((100.0, 10), (1000.0, 1)):
        sc = circle_scenario("paper", duration_s=12.0, rate_hz=rate, substeps=substeps,
                             extra=("vehicle.drag_Ns_per_m=0.0",))
        log = run("geometric", sc, {"desired_rates": "analytic"})
        e = error(log)
        assert e.max() > 2e-3  # there is a transient to decay
        residual.append(e[window(log, 8.0)].max())
        assert residual[-1] < 1e-3 * e.max()
    assert residual[0] < 1e-5
    assert residual[1] < residual[0] / 5.0


# --- anti-windup -----------------------------------------------------------------------------

def test_pid_integrator_does_not_wind_up():
    """Held at the thrust limit by a 5 N downward load for 3 s, then released: no overshoot.

    The load exceeds the thrust margin (``T_max - m g = 2.6 N``), so the
    thrust sits at 40 N and the vehicle sinks 2.4 m.  With conditional
    integration the vertical integrator freezes as soon as the thrust
    saturates, so after the release it holds at most the acceleration
    headroom ``T_max/m - g = 0.69 m/s^2`` it had accumulated before; the
    vehicle climbs back at the 3 m/s limit and settles from below
    (measured: it never crosses the target; bound 5 cm above).  A plain
    integrator, same run, overshoots by metres (measured 6.8 m).
    """
    load = [{"kind": "constant", "target": "force", "value": [0.0, 0.0, -5.0]},
            {"kind": "step", "target": "force", "value": [0.0, 0.0, 5.0], "time_s": 3.0}]
    sc = hover_scenario("paper", duration_s=15.0, initial=(0.0, 0.0, 0.0), disturbance=load)
    overshoot = {}
    for aw in (True, False):
        log = run("pid", sc, {"preset": "px4", "anti_windup": aw})
        held = log.t < 3.0
        assert np.mean(log.cmd_thrust[held] >= 40.0 - 1e-9) > 0.9
        assert log.p[held, 2].min() < -2.0
        overshoot[aw] = log.p[~held, 2].max()
    assert overshoot[True] < 0.05
    assert overshoot[False] > 1.0
