"""Conventional sliding-mode control (SMC), the paper's baseline.

A port of the cascaded SMC of L'Afflitto, Anderson and Mohammadi (2018) as
the paper's numerical platform, nonlinearquad, implements it (facts:
``../shared/docs/reference-systems.md``, section A).

References
----------
A. L'Afflitto, R. B. Anderson and K. Mohammadi, "An introduction to
nonlinear robust control for unmanned quadrotor aircraft", IEEE Control
Systems Magazine 38(3), 102-121, 2018: the equivalent control (their
Eq. 18), the switching term (Eq. 20) and their sum (Eq. 23), on each loop
written in the regular form of H. K. Khalil, Nonlinear Systems, Eq. 14.4.

Frames
------
The law works as the platform does: world NED (z down), body FRD, ZYX Euler
angles ``(phi, theta, psi)`` with ``R_ned = Rz(psi) Ry(theta) Rx(phi)`` (body
to world), thrust ``u_1`` along ``-z`` FRD.  This project is world z up, body
FLU; both sides differ by the rotation ``T = diag(1, -1, -1)``, so the
adapter (:func:`measurement_to_ned`, :func:`reference_to_ned`,
:func:`wrench_to_flu`) is

.. math::

    p_{ned} = T p, \\quad v_{ned} = T v, \\quad R_{ned} = T R T, \\quad
    \\omega_{frd} = T \\omega, \\quad \\psi^d_{ned} = -\\psi^d, \\quad
    f_u = u_1, \\quad M_u = T \\tau_{frd}

(roll is unchanged, pitch and yaw change sign; thrust along ``+z`` FLU is
thrust along ``-z`` FRD).  The platform's Euler angles are integrated
states, so its yaw is continuous: the measured yaw is unwrapped from step to
step, on the branch nearest the commanded yaw at the first step.

Inner loop (altitude and attitude)
----------------------------------
With ``eta = (z, phi, theta, psi)``, ``xi = (v_z, p, q, r)`` (small angles,
``phi' ~ p`` ...) and the reference ``y = (z_d, phi_d, theta_d, psi_d)``,

.. math::

    e = \\eta - y, \\qquad \\dot e = \\xi - \\dot y, \\qquad s = \\dot e + K_1 e,

.. math::

    u_1 = \\frac{\\hat m}{\\cos\\phi\\cos\\theta}
          \\left(g - \\ddot z_d + K_{1,z} \\dot e_z\\right)
          + \\beta_z\\, \\mathrm{sat}(s_z / \\Phi_z),

.. math::

    \\tau = \\omega \\times \\hat J \\omega
            - \\hat J \\left(K_{1,\\Theta} \\dot e_\\Theta - \\ddot y_\\Theta\\right)
            - \\beta_\\Theta\\, \\mathrm{sat}(s_\\Theta / \\Phi_\\Theta),

``Theta = (phi, theta, psi)``, ``sat(v) = clip(v, -1, 1)``, units N and
N m (``beta`` is not scaled by the model).  For a diagonal ``J_hat`` the
gyroscopic term is the platform's ``-J_x ((J_y - J_z)/J_x) q r`` etc.

Outer loop (horizontal position)
--------------------------------
With ``eta = (x, y)``, ``xi = (v_x, v_y)`` and ``y = (x_d, y_d)``,

.. math::

    s = (\\xi - \\dot y) + K_2 (\\eta - y), \\qquad
    a = \\hat m \\left(\\ddot y - K_2 (\\xi - \\dot y)\\right) - \\beta\\, \\mathrm{sat}(s/\\Phi),

.. math::

    \\theta_d = \\frac{-\\cos\\psi\\, a_x - \\sin\\psi\\, a_y}{u_1^-}, \\qquad
    \\phi_d = \\frac{-\\sin\\psi\\, a_x + \\cos\\psi\\, a_y}{u_1^-},

``a`` in N, ``psi`` the measured yaw and ``u_1^-`` the inner loop's
*previous-step, unclamped* thrust, N.  While ``u_1^- = 0`` (the first step)
the outer loop outputs ``phi_d = theta_d = 0`` and does not run at all, so
its filters do not advance.  ``phi_d``, ``theta_d`` are not limited.

Reference derivatives
---------------------
Every derivative of a commanded signal comes from a dirty derivative
``s / (tau s + 1)`` discretised by Tustin (:func:`dirty_update`), the second
derivative being the dirty derivative of the first; a filter that is the
``n``-th in such a chain outputs zeros for its first ``n`` calls.  The
reference's analytic ``v``, ``a``, ``j`` are not used (the platform does not
have them).

Order of one step: outer loop (with the previous thrust) -> inner reference
``(z_d, phi_d, theta_d, psi_d)`` -> inner filters -> inner law -> store
``u_1`` -> convert the command to FLU.  The plant clamps the command.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from psta._jax import jnp
from psta.controllers import design
from psta.controllers.base import ControllerContext, ControllerFns, register
from psta.core.arrays import f64
from psta.core.types import Measurement, Reference, Wrench
from psta.geometry import so3
from psta.schema import Field

#: ``T = diag(1, -1, -1)``: world z up <-> NED and body FLU <-> FRD.
FLIP = np.array([1.0, -1.0, -1.0])

#: calls a first (second) dirty derivative in a chain outputs zeros for
FIRST_WARMUP = 1
SECOND_WARMUP = 2


# --- dirty derivative ---------------------------------------------------------------------------

class DirtyState(NamedTuple):
    """State of a vector dirty-derivative filter."""

    x_prev: jnp.ndarray  #: last input, unit of the signal
    rate: jnp.ndarray  #: last output, unit of the signal per s
    calls: jnp.ndarray  #: number of updates so far


def dirty_init(n: int) -> DirtyState:
    """A filter over ``n`` channels that has seen nothing."""
    return DirtyState(x_prev=f64(np.zeros(n)), rate=f64(np.zeros(n)), calls=f64(0.0))


def dirty_update(state: DirtyState, x, tau, dt, warmup, gate=True):
    """One update of the dirty derivative ``G(s) = s / (tau s + 1)`` (Tustin).

    .. math::

        \\dot x_k = a_1 \\dot x_{k-1} + a_2 (x_k - x_{k-1}), \\qquad
        a_1 = \\frac{2\\tau - T_s}{2\\tau + T_s}, \\quad a_2 = \\frac{2}{2\\tau + T_s}

    For its first ``warmup`` calls the filter only stores ``x`` and outputs
    zeros; the recursion then starts from ``x_dot = 0``.  With ``gate``
    false the filter is not called: its state is unchanged and it outputs
    zeros.

    Parameters
    ----------
    state : DirtyState
    x : array
        Input sample, any unit.
    tau : float
        Time constant, s.
    dt : float
        Sample period ``T_s``, s.
    warmup : int
        Calls that output zeros.
    gate : bool or array
        Whether the filter is called this step.

    Returns
    -------
    state : DirtyState
    rate : array
        Derivative estimate, unit of ``x`` per s.
    """
    a1 = (2.0 * tau - dt) / (2.0 * tau + dt)
    a2 = 2.0 / (2.0 * tau + dt)
    warm = state.calls >= warmup
    rate = jnp.where(warm, a1 * state.rate + a2 * (x - state.x_prev), 0.0)
    gate = jnp.asarray(gate)
    new = DirtyState(x_prev=jnp.where(gate, x, state.x_prev),
                     rate=jnp.where(gate, rate, state.rate),
                     calls=jnp.where(gate, state.calls + 1.0, state.calls))
    return new, jnp.where(gate, rate, 0.0)


# --- frame adapter ------------------------------------------------------------------------------

class NedMeasurement(NamedTuple):
    """The measurement as the platform's SMC sees it."""

    p: jnp.ndarray  #: (3,) m, NED
    v: jnp.ndarray  #: (3,) m/s, NED
    euler: jnp.ndarray  #: (3,) rad, ZYX (phi, theta, psi) of body FRD -> NED, psi unwrapped
    w: jnp.ndarray  #: (3,) rad/s, body FRD (p, q, r)


def measurement_to_ned(meas: Measurement, psi_hint) -> NedMeasurement:
    """World z up / body FLU -> NED / FRD; the yaw on the branch nearest ``psi_hint`` (rad)."""
    R_ned = FLIP[:, None] * meas.R * FLIP[None, :]
    euler = so3.to_euler_zyx(R_ned)
    psi = psi_hint + so3.wrap_angle(euler[2] - psi_hint)
    return NedMeasurement(p=FLIP * meas.p, v=FLIP * meas.v, euler=euler.at[2].set(psi),
                          w=FLIP * meas.w)


def reference_to_ned(ref: Reference):
    """Commanded NED position (m) and yaw (rad) of a world-frame reference."""
    return FLIP * ref.p, -ref.yaw


def wrench_to_flu(u1, tau_frd) -> Wrench:
    """Platform command ``(u_1`` N along ``-z`` FRD, ``tau`` N m FRD) -> FLU wrench."""
    return Wrench(thrust=u1, moment=FLIP * tau_frd)


# --- the law ------------------------------------------------------------------------------------

class SMCParams(NamedTuple):
    """Gains and model values of the SMC (arrays; batchable)."""

    mass: jnp.ndarray  #: model mass ``m_hat``, kg
    J: jnp.ndarray  #: (3, 3) model inertia ``J_hat``, body FRD, kg m^2
    g: jnp.ndarray  #: m/s^2
    K1: jnp.ndarray  #: (4,) inner surface slopes (z, phi, theta, psi), 1/s
    beta1: jnp.ndarray  #: (4,) inner switching gains, N then N m
    phi1: jnp.ndarray  #: (4,) inner boundary layers, m/s then rad/s
    tau1: jnp.ndarray  #: (2,) inner dirty-derivative time constants (first, second), s
    K2: jnp.ndarray  #: (2,) outer surface slopes (x, y), 1/s
    beta2: jnp.ndarray  #: (2,) outer switching gains, N
    phi2: jnp.ndarray  #: (2,) outer boundary layers, m/s
    tau2: jnp.ndarray  #: (2,) outer dirty-derivative time constants (first, second), s
    dt: jnp.ndarray  #: control period, s


class SMCState(NamedTuple):
    """Explicit state of the SMC."""

    inner_d1: DirtyState  #: first derivative of (z_d, phi_d, theta_d, psi_d)
    inner_d2: DirtyState  #: second derivative (dirty derivative of the first)
    outer_d1: DirtyState  #: first derivative of (x_d, y_d)
    outer_d2: DirtyState  #: second derivative
    u1_prev: jnp.ndarray  #: previous step's unclamped thrust ``u_1``, N
    psi_prev: jnp.ndarray  #: previous measured NED yaw (continuous), rad
    step: jnp.ndarray  #: control steps taken


def smc_init() -> SMCState:
    """State before the first step (``u_1^- = 0``: the outer loop is off)."""
    z = f64(0.0)
    return SMCState(inner_d1=dirty_init(4), inner_d2=dirty_init(4), outer_d1=dirty_init(2),
                    outer_d2=dirty_init(2), u1_prev=z, psi_prev=z, step=z)


def sat(v):
    """Unit saturation ``clip(v, -1, 1)``."""
    return jnp.clip(v, -1.0, 1.0)


def outer_loop(p: SMCParams, state: SMCState, x: NedMeasurement, pos_d):
    """Outer loop: ``(outer_d1, outer_d2, phi_d, theta_d)`` (module docstring), rad."""
    on = state.u1_prev != 0.0
    y = pos_d[:2]
    d1, yd = dirty_update(state.outer_d1, y, p.tau2[0], p.dt, FIRST_WARMUP, on)
    d2, ydd = dirty_update(state.outer_d2, yd, p.tau2[1], p.dt, SECOND_WARMUP, on)
    ev = x.v[:2] - yd
    s = ev + p.K2 * (x.p[:2] - y)
    a = p.mass * (ydd - p.K2 * ev) - p.beta2 * sat(s / p.phi2)
    psi = x.euler[2]
    c, sn = jnp.cos(psi), jnp.sin(psi)
    u1 = jnp.where(on, state.u1_prev, 1.0)
    theta_d = jnp.where(on, (-c * a[0] - sn * a[1]) / u1, 0.0)
    phi_d = jnp.where(on, (-sn * a[0] + c * a[1]) / u1, 0.0)
    return d1, d2, phi_d, theta_d


def inner_loop(p: SMCParams, state: SMCState, x: NedMeasurement, y):
    """Inner loop: ``(inner_d1, inner_d2, u_1 N, tau N m FRD)``, ``y = (z, phi, theta, psi)_d``."""
    d1, yd = dirty_update(state.inner_d1, y, p.tau1[0], p.dt, FIRST_WARMUP)
    d2, ydd = dirty_update(state.inner_d2, yd, p.tau1[1], p.dt, SECOND_WARMUP)
    eta = jnp.concatenate([x.p[2:3], x.euler])
    xi = jnp.concatenate([x.v[2:3], x.w])
    ed = xi - yd
    s = ed + p.K1 * (eta - y)
    sw = p.beta1 * sat(s / p.phi1)
    phi, theta = x.euler[0], x.euler[1]
    u1 = p.mass / (jnp.cos(phi) * jnp.cos(theta)) * (p.g - ydd[0] + p.K1[0] * ed[0]) + sw[0]
    gyro = jnp.cross(x.w, p.J @ x.w)
    tau = gyro - p.J @ (p.K1[1:] * ed[1:] - ydd[1:]) - sw[1:]
    return d1, d2, u1, tau


def smc_step(params: SMCParams, state: SMCState, meas: Measurement, ref: Reference):
    """One control step: ``(state, Wrench)``, the command in body FLU (module docstring)."""
    p = params
    pos_d, psi_d = reference_to_ned(ref)
    hint = jnp.where(state.step > 0.0, state.psi_prev, psi_d)
    x = measurement_to_ned(meas, hint)
    o1, o2, phi_d, theta_d = outer_loop(p, state, x, pos_d)
    y = jnp.stack([pos_d[2], phi_d, theta_d, psi_d])
    i1, i2, u1, tau = inner_loop(p, state, x, y)
    new = SMCState(inner_d1=i1, inner_d2=i2, outer_d1=o1, outer_d2=o2, u1_prev=u1,
                   psi_prev=x.euler[2], step=state.step + 1.0)
    return new, wrench_to_flu(u1, tau)


# --- gains, registration ------------------------------------------------------------------------

def _floats(n, default, doc, strict=True):
    return Field("floats", list(default), low=0.0, strict=strict, size=n, broadcast=True, doc=doc)


#: nonlinearquad's values (sliding_mode_control.ipynb, class SMC)
PLATFORM_MODEL = {"mass_kg": 3.81, "inertia_kgm2": [0.1, 0.1, 0.1], "gravity_m_s2": 9.81}

SMC_SCHEMA = {
    "mass_kg": Field("float", 3.81, low=0.0, strict=True, doc="model mass m_hat"),
    "inertia_kgm2": _floats(3, (0.1, 0.1, 0.1), "model principal inertia J_hat, body FRD"),
    "gravity_m_s2": Field("float", 9.81, low=0.0, strict=True),
    "inner": {
        "K1": _floats(4, (2.0, 5.0, 5.0, 1.0), "surface slopes (z, phi, theta, psi), 1/s"),
        "beta": _floats(4, (11.0, 5.0, 5.0, 2.0), "switching gains, N (z) and N m", False),
        "boundary": _floats(4, (1.0, 1.0, 1.0, 1.0), "boundary layers of sat(s / layer)"),
        "tau_s": _floats(2, (0.0125, 0.025), "dirty derivative time constants, s"),
    },
    "outer": {
        "K2": _floats(2, (1.0, 1.0), "surface slopes (x, y), 1/s"),
        "beta": _floats(2, (15.0, 15.0), "switching gains, N", False),
        "boundary": _floats(2, (1.0, 1.0), "boundary layers of sat(s / layer)"),
        "tau_s": _floats(2, (0.025, 0.05), "dirty derivative time constants, s"),
    },
}


def _smc_defaults(ctx: ControllerContext) -> dict:
    """The platform's published model values on its vehicle; the nominal model on the others.

    The published set applies while the model is nonlinearquad's vehicle
    (``paper`` or ``platform`` unmodified, :func:`psta.controllers.design.is_vehicle`).
    On other vehicles the switching gains (forces and moments tuned for the
    3.81 kg, J = 0.1 I platform) are scaled so that the design is the same per
    unit mass and inertia: ``beta_z, beta_xy`` by ``m / 3.81`` and the attitude
    ``beta`` by ``J_i / 0.1``.  Unscaled, the 15 N / 5 N m switching terms flip
    the 0.93 kg hummingbird, whose rotors give at most 1.02 N m.
    """
    from psta.vehicles.presets import preset

    if any(design.is_vehicle(ctx.model, preset(n)) for n in ("paper", "platform")):
        return dict(PLATFORM_MODEL)
    m = ctx.model
    J = np.diag(np.asarray(m.J))
    rm = float(m.mass) / PLATFORM_MODEL["mass_kg"]
    rj = J / np.asarray(PLATFORM_MODEL["inertia_kgm2"])
    base_in, base_out = SMC_SCHEMA["inner"]["beta"].default, SMC_SCHEMA["outer"]["beta"].default
    return {"mass_kg": float(m.mass), "inertia_kgm2": J.tolist(), "gravity_m_s2": float(m.g),
            "inner": {"beta": [base_in[0] * rm, *(np.asarray(base_in[1:]) * rj).tolist()]},
            "outer": {"beta": [b * rm for b in base_out]}}


def smc_params(ctx: ControllerContext, gains: dict) -> SMCParams:
    """:class:`SMCParams` from validated gains (:data:`SMC_SCHEMA`)."""
    i, o = gains["inner"], gains["outer"]
    return SMCParams(
        mass=f64(gains["mass_kg"]), J=f64(np.diag(gains["inertia_kgm2"])),
        g=f64(gains["gravity_m_s2"]),
        K1=f64(i["K1"]), beta1=f64(i["beta"]), phi1=f64(i["boundary"]), tau1=f64(i["tau_s"]),
        K2=f64(o["K2"]), beta2=f64(o["beta"]), phi2=f64(o["boundary"]), tau2=f64(o["tau_s"]),
        dt=f64(ctx.dt),
    )


@register("smc", "conventional SMC (L'Afflitto et al. 2018), nonlinearquad's port, NED adapter",
          SMC_SCHEMA, _smc_defaults)
def make_smc(ctx: ControllerContext, gains: dict) -> ControllerFns:
    """The platform's conventional SMC (module docstring)."""
    params: Any = smc_params(ctx, gains)
    return ControllerFns(name="smc", params=params, state=smc_init(), step=smc_step, jittable=True,
                      gains=gains)
