"""Oracles for the conventional SMC baseline (:mod:`psta.controllers.smc`).

The platform (nonlinearquad) documents one SMC demo: start ``r0 = [0, 0, -10]``
NED at rest with ``Phi0 = [-0.1, 0, 0]``, command ``x = cos(2 pi 0.25 t)``,
``y = 2``, ``z = -1`` (NED), ``psi = pi/2``, ``Ts = 0.01 s``, 2000 steps, on its
true plant (m = 3.81 kg, J = diag(0.060224, 0.122198, 0.132166), drag
0.85 N s/m, ``|T| <= 40 N``, ``|M_i| <= 2 N m``).  Its printed end state is
``r = [1.004, 2.000, -1.000]``, ``Phi = [0.246, 0.000, 1.571]``,
``v = [0.065, 0.000, -0.000]``, ``omega = [0.063, -0.000, 0.000]``.

Two plants are used:

* this project's coupled RKMK4 rigid body (the issue's oracle: within 2 cm
  and 0.02 rad).  RKMK4 is converged at the 10 ms control period (1 and 50
  sub-steps agree to 1e-10), so the scenario default of 10 sub-steps stands
  for the continuous-time plant.  The platform instead advances each
  sub-state by RK4 with the others frozen at the step's start (position with
  the old velocity, velocity with the old attitude): a first-order scheme
  whose O(Ts) error is the residual here (5.8 mm in x, 1.9 mrad in roll);
  refining the platform's own scheme with sub-steps converges to the RKMK4
  end state at first order.
* a re-creation of the platform's own per-sub-state integrator, on which
  the port must reproduce the printed end state to the printed precision.

In this project's world frame (z up, body FLU) NED ``p`` is ``T p`` and the
NED attitude is ``T R T`` with ``T = diag(1, -1, -1)``: the demo starts at
world ``(0, 0, 10)`` with roll ``-0.1`` and tracks world
``(cos(2 pi 0.25 t), -2, 1)`` at yaw ``-pi/2``.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from psta._jax import jax, jnp
from psta.controllers import smc
from psta.controllers.base import ControllerContext, build_controller
from psta.core.types import Measurement, Reference, Wrench
from psta.experiments.assembly import fly
from psta.geometry import so3
from psta.scenarios.loader import build_scenario
from psta.schema import SchemaError
from psta.vehicles.plant import PlantCapabilities
from psta.vehicles.presets import preset

FLIP = np.array([1.0, -1.0, -1.0])
DT = 0.01
EXPECTED_R_NED = np.array([1.004, 2.000, -1.000])
EXPECTED_PHI_NED = np.array([0.246, 0.000, 1.571])
EXPECTED_V_NED = np.array([0.065, 0.000, 0.000])
EXPECTED_W_FRD = np.array([0.063, 0.000, 0.000])


def _controller(vehicle: str = "platform", overrides=None):
    ctx = ControllerContext(model=preset(vehicle), dt=DT, vehicle=vehicle)
    return build_controller("smc", ctx, overrides)


def _demo_scenario(substeps: int = 10):
    """The platform's demo in world z up; 2001 samples so the last one is t = 20 s."""
    return build_scenario({
        "name": "nonlinearquad-smc-demo",
        "duration_s": 20.01,
        "control_rate_hz": 1.0 / DT,
        "plant_substeps": substeps,
        "vehicle": {"preset": "platform"},
        "initial": {"position_m": [0.0, 0.0, 10.0], "rpy_rad": [-0.1, 0.0, 0.0]},
        "trajectory": {"kind": "ellipse", "center_m": [0.0, -2.0, 1.0],
                       "cos_axis_m": [1.0, 0.0, 0.0], "sin_axis_m": [0.0, 0.0, 0.0],
                       "frequency_hz": 0.25, "yaw_rad": -np.pi / 2},
    })


def _ned_end_state(log):
    """Final NED position, ZYX Euler angles, velocity and FRD body rates of a run log."""
    R_ned = FLIP[:, None] * log.R[-1] * FLIP[None, :]
    return (FLIP * log.p[-1], np.asarray(so3.to_euler_zyx(R_ned)), FLIP * log.v[-1],
            FLIP * log.w[-1])


# --- a re-creation of the platform's integrator ----------------------------------------------

class PlatformPlant:
    """nonlinearquad's plant and integrator, as a jittable :class:`psta.vehicles.plant.Plant`.

    State ``(r, v, Phi, omega)``: NED position and inertial velocity, ZYX
    Euler angles, FRD body rates.  Per control step, with the clamped command
    held: ``r`` by RK4 of ``r' = v_0``, ``Phi`` by RK4 of
    ``Phi' = Gamma(Phi) omega_0``, ``v`` by RK4 of
    ``m v' = m g e3 - R(Phi_0) [0, 0, u1] - mu v``, ``omega`` by RK4 of
    ``J omega' = -omega x J omega + tau`` (the others frozen at the step's
    start).  Written from the facts of reference-systems.md, section A.
    """

    capabilities = PlantCapabilities(jittable=True)

    def __init__(self, dt=DT, drag=0.85, J=(0.060224, 0.122198, 0.132166)):
        self.dt, self.params = dt, preset("platform")
        self.m, self.g, self.mu = 3.81, 9.81, drag
        self.J = jnp.diag(jnp.asarray(J))

    @staticmethod
    def initial(r, Phi):
        z = jnp.zeros(3)
        return (jnp.asarray(r, dtype=jnp.float64), z, jnp.asarray(Phi, dtype=jnp.float64), z)

    @staticmethod
    def _rk4(f, y, h):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        return y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    @staticmethod
    def _gamma(Phi):
        ph, th = Phi[0], Phi[1]
        sp, cp, tt, ct = jnp.sin(ph), jnp.cos(ph), jnp.tan(th), jnp.cos(th)
        return jnp.array([[1.0, sp * tt, cp * tt], [0.0, cp, -sp], [0.0, sp / ct, cp / ct]])

    def step(self, state, cmd: Wrench, t):
        r, v, Phi, w = state
        u1 = jnp.clip(cmd.thrust, -40.0, 40.0)
        tau = jnp.clip(jnp.asarray(FLIP) * cmd.moment, -2.0, 2.0)
        h = self.dt
        R0 = so3.from_euler_zyx(Phi)
        e3 = jnp.array([0.0, 0.0, 1.0])
        r1 = self._rk4(lambda _r: v, r, h)
        Phi1 = self._rk4(lambda P: self._gamma(P) @ w, Phi, h)
        v1 = self._rk4(lambda vv: (self.m * self.g * e3 - R0 @ (u1 * e3) - self.mu * vv) / self.m,
                       v, h)
        w1 = self._rk4(lambda ww: jnp.linalg.solve(self.J, tau - jnp.cross(ww, self.J @ ww)), w, h)
        applied = Wrench(thrust=u1, moment=jnp.asarray(FLIP) * tau)
        return (r1, v1, Phi1, w1), applied

    def measure(self, state) -> Measurement:
        r, v, Phi, w = state
        F = jnp.asarray(FLIP)
        R_ned = so3.from_euler_zyx(Phi)
        return Measurement(p=F * r, v=F * v, R=F[:, None] * R_ned * F[None, :], w=F * w)


# --- the oracle -----------------------------------------------------------------------------

def test_platform_demo_end_state_on_rkmk4_plant():
    """Issue 3 oracle: within 2 cm of r and 0.02 rad of Phi at t = 20 s."""
    log = fly(_demo_scenario(), _controller())
    assert log.t[-1] == pytest.approx(20.0)
    r, Phi, v, w = _ned_end_state(log)
    assert np.all(np.isfinite(log.p))
    assert np.abs(r - EXPECTED_R_NED).max() < 0.02, r
    assert np.abs(Phi - EXPECTED_PHI_NED).max() < 0.02, Phi
    # the tracking has converged: velocity and rates as printed, with the integrator's margin
    assert np.abs(v - EXPECTED_V_NED).max() < 0.015, v
    assert np.abs(w - EXPECTED_W_FRD).max() < 0.015, w


def test_port_reproduces_platform_on_its_own_integrator():
    """On the platform's per-sub-state RK4 the printed end state is reproduced to its digits."""
    plant = PlatformPlant()
    sc = _demo_scenario(substeps=1)
    log = fly(sc, _controller(), plant=plant,
                  initial=PlatformPlant.initial([0.0, 0.0, -10.0], [-0.1, 0.0, 0.0]))
    r, Phi, v, w = _ned_end_state(log)
    half_digit = 5e-4 + 1e-9
    assert np.abs(r - EXPECTED_R_NED).max() <= half_digit, r
    assert np.abs(Phi - EXPECTED_PHI_NED).max() <= half_digit, Phi
    assert np.abs(v - EXPECTED_V_NED).max() <= half_digit, v
    assert np.abs(w - EXPECTED_W_FRD).max() <= half_digit, w


# --- the step itself ------------------------------------------------------------------------

def _hover_inputs(p=(0.3, -0.2, 1.5), rpy=(0.05, -0.02, 0.4), yaw_d=0.1):
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    meas = Measurement(p=f(p), v=f([0.1, 0.0, -0.2]), R=so3.from_euler_zyx(f(rpy)),
                       w=f([0.01, -0.02, 0.03]))
    ref = Reference(p=f([0.0, 0.0, 1.0]), v=jnp.zeros(3), a=jnp.zeros(3), j=jnp.zeros(3),
                    yaw=f(yaw_d), yaw_rate=f(0.0))
    return meas, ref


def test_step_is_jittable_and_deterministic():
    c = _controller()
    meas, ref = _hover_inputs()
    step = jax.jit(c.step)

    def run(fn, n=5):
        st, out = c.state, []
        for _ in range(n):
            st, cmd = fn(c.params, st, meas, ref)
            out.append(np.concatenate([np.atleast_1d(cmd.thrust), cmd.moment]))
        return np.array(out), st

    a, st_a = run(step)
    b, _ = run(step)
    eager, st_e = run(c.step)
    assert np.all(np.isfinite(a))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a, eager, rtol=1e-12, atol=1e-12)
    assert float(st_a.step) == 5.0
    # the state is a pytree the scan can carry: its structure and every leaf's shape kept
    leaves = jax.tree_util.tree_leaves
    assert jax.tree_util.tree_structure(st_e) == jax.tree_util.tree_structure(c.state)
    assert [np.shape(x) for x in leaves(st_e)] == [np.shape(x) for x in leaves(c.state)]


def test_step_sees_only_measurement_and_reference():
    """The disturbance cannot reach the law: the step takes (params, state, meas, ref)."""
    assert list(inspect.signature(smc.smc_step).parameters) == ["params", "state", "meas", "ref"]
    c = _controller()
    assert c.step is smc.smc_step and c.jittable


def test_first_step_outer_loop_off_and_filters_warm_up():
    """Step 1: no previous thrust, so phi_d = theta_d = 0; reference derivatives are zero."""
    c = _controller()
    meas, ref = _hover_inputs(p=(0.0, 0.0, 1.0), rpy=(0.0, 0.0, 0.1))
    meas = meas._replace(v=jnp.zeros(3), w=jnp.zeros(3))
    st, cmd = c.step(c.params, c.state, meas, ref)
    # at rest on the reference: u1 = m_hat g, tau = 0
    assert float(cmd.thrust) == pytest.approx(3.81 * 9.81, rel=1e-12)
    np.testing.assert_allclose(np.asarray(cmd.moment), 0.0, atol=1e-12)
    assert float(st.outer_d1.calls) == 0.0 and float(st.inner_d1.calls) == 1.0
    assert float(st.u1_prev) == pytest.approx(3.81 * 9.81)
    st, _ = c.step(c.params, st, meas, ref)
    assert float(st.outer_d1.calls) == 1.0 and float(st.inner_d2.calls) == 2.0


def test_dirty_derivative_warm_up_and_ramp():
    """An n-th filter outputs zeros for n calls, then its Tustin recursion tends to the slope."""
    tau, dt, slope = 0.05, 0.01, 3.0
    st = smc.dirty_init(1)
    outs = []
    for k in range(400):
        st, d = smc.dirty_update(st, jnp.array([slope * k * dt]), tau, dt, 2)
        outs.append(float(d[0]))
    assert outs[:2] == [0.0, 0.0]
    a2 = 2.0 / (2.0 * tau + dt)
    assert outs[2] == pytest.approx(a2 * slope * dt)
    assert outs[-1] == pytest.approx(slope, rel=1e-10)
    # a gated-off update changes nothing and outputs zero
    st2, d = smc.dirty_update(st, jnp.array([1e3]), tau, dt, 2, gate=False)
    assert float(d[0]) == 0.0
    for x, y in zip(st2, st, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_frame_adapter_round_trip_and_signs():
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    rpy = f([0.2, -0.3, 2.5])
    meas = Measurement(p=f([1.0, 2.0, 3.0]), v=f([0.1, 0.2, 0.3]), R=so3.from_euler_zyx(rpy),
                       w=f([0.4, 0.5, 0.6]))
    x = smc.measurement_to_ned(meas, f(-2.5))
    np.testing.assert_allclose(np.asarray(x.p), [1.0, -2.0, -3.0])
    np.testing.assert_allclose(np.asarray(x.v), [0.1, -0.2, -0.3])
    np.testing.assert_allclose(np.asarray(x.w), [0.4, -0.5, -0.6])
    # roll kept, pitch and yaw negated
    np.testing.assert_allclose(np.asarray(x.euler), [0.2, 0.3, -2.5], atol=1e-12)
    # yaw on the branch of the hint
    x2 = smc.measurement_to_ned(meas, f(-2.5 + 2 * np.pi))
    assert float(x2.euler[2]) == pytest.approx(-2.5 + 2 * np.pi)
    # T R T maps back: the NED attitude rebuilt from its angles is T R T
    R_ned = so3.from_euler_zyx(x.euler)
    np.testing.assert_allclose(np.asarray(FLIP[:, None] * R_ned * FLIP[None, :]),
                               np.asarray(meas.R), atol=1e-12)
    # command: u1 along -z FRD is thrust along +z FLU; tau_frd -> (tau_x, -tau_y, -tau_z)
    w = smc.wrench_to_flu(f(30.0), f([0.1, 0.2, 0.3]))
    assert float(w.thrust) == 30.0
    np.testing.assert_allclose(np.asarray(w.moment), [0.1, -0.2, -0.3])
    p_d, psi_d = smc.reference_to_ned(Reference(p=f([1.0, 2.0, 3.0]), v=jnp.zeros(3),
                                                a=jnp.zeros(3), j=jnp.zeros(3), yaw=f(0.7),
                                                yaw_rate=f(0.0)))
    np.testing.assert_allclose(np.asarray(p_d), [1.0, -2.0, -3.0])
    assert float(psi_d) == pytest.approx(-0.7)


def test_hover_from_offsets_converges_through_the_adapter():
    """Signs through the adapter: 1 m off in x, y, z and 0.6 rad off in yaw, it settles."""
    sc = build_scenario({
        "name": "smc-hover", "duration_s": 15.0, "control_rate_hz": 1.0 / DT,
        "plant_substeps": 1, "vehicle": {"preset": "platform"},
        "initial": {"position_m": [1.0, -1.0, 3.0], "rpy_rad": [0.0, 0.0, 0.4]},
        "trajectory": {"kind": "hover", "point_m": [0.0, 0.0, 2.0], "yaw_rad": 1.0},
    })
    log = fly(sc, _controller())
    err = np.linalg.norm(log.p - np.array([0.0, 0.0, 2.0]), axis=1)
    yaw = np.asarray(so3.to_euler_zyx(jnp.asarray(log.R)))[:, 2]
    assert np.all(np.isfinite(err))
    assert err[-1] < 0.01 and abs(yaw[-1] - 1.0) < 0.01
    assert err.max() <= err[0] + 1e-6  # never farther than at the start: no run-away
    # each axis moves towards the target during the first second
    k = int(1.0 / DT)
    assert log.p[k, 0] < 1.0 and log.p[k, 1] > -1.0 and log.p[k, 2] < 3.0
    assert yaw[k] > 0.4


def test_gains_from_schema():
    c = _controller(overrides={"inner": {"K1": [3.0, 5.0, 5.0, 1.0]}, "outer": {"beta": 10.0}})
    np.testing.assert_allclose(np.asarray(c.params.K1), [3.0, 5.0, 5.0, 1.0])
    np.testing.assert_allclose(np.asarray(c.params.beta2), [10.0, 10.0])
    d = _controller()
    assert float(d.params.mass) == 3.81
    np.testing.assert_allclose(np.asarray(d.params.J), 0.1 * np.eye(3))
    np.testing.assert_allclose(np.asarray(d.params.tau1), [0.0125, 0.025])
    np.testing.assert_allclose(np.asarray(d.params.tau2), [0.025, 0.05])
    with pytest.raises(SchemaError, match=r"inner\.tau_s"):
        _controller(overrides={"inner": {"tau_s": [0.0, 0.025]}})
    # another vehicle: its nominal model, the platform's switching gains
    h = _controller("hummingbird")
    assert float(h.params.mass) == pytest.approx(0.731)
