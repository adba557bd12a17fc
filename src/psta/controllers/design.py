r"""Default gains from a vehicle's physical parameters: the design point and its rules.

Every controller's default gains come from :func:`design_point`, which reads
only physical quantities of the nominal model and the loop: mass, inertia,
thrust and moment authority (the rotors' when the vehicle has rotors), the
motor time constant, the control period and a stated latency budget.  A
vehicle's *name* never enters; a published gain set replaces the rule only
where a source gives gains for that very vehicle (:func:`is_vehicle`).

The rule (one for every controller, so comparisons stay fair)
-------------------------------------------------------------

Effective delay of the inner loop: the latency budget, half a control
period (zero-order hold) and the motor time constant,

.. math::

    \tau = \tau_{lat} + \tfrac12 T_s + \tau_{motor}.

A pure delay costs the phase ``omega tau`` at the crossover ``omega``; the
attitude loop is a PD on a double integrator with damping 1, whose
crossover is :math:`2.06\,\omega_a` with 76 deg of phase margin, and the
delay may take ``PHASE_BUDGET_RAD`` = 0.8 rad (46 deg) of it (the upper end of
the usual 0.5-0.8 rad: 30 deg of margin remain).  The attitude natural
frequency per body axis is the smallest of three bounds,

.. math::

    \omega_{a,i} = \min\Big(\frac{0.8}{2.06\,\tau},\
        \frac{2\pi}{10\,T_s},\ \sqrt{\alpha_i / e_{lin}}\Big),
    \qquad \alpha_i = M_{max,i} / J_{ii},

the delay bound, a tenth of the sampling frequency, and the authority bound
(the moment clamp is reached at an attitude error of ``e_lin`` = 0.075 rad,
so small errors stay linear; a stiffer loop on a vehicle with little authority
turns a large tilt command into bang-bang moments: measured, from
``paper-circle-platform``'s 10 m start with gains designed for no latency, the
horizontal error then grew by 1.1 m at 0.05 rad against 0.41 m at 0.075 rad).
The position loop sits ``CASCADE_RATIO`` = 3 below the slower roll/pitch
axis: :math:`\omega_p = \min(\omega_{a,1}, \omega_{a,2}) / 3`.  Each
controller maps the two frequencies onto its own gains (:func:`pd`; damping 1
unless its source says otherwise).

With latency compensation
-------------------------

A controller with ``latency_compensation`` predicts the measured state forward
over its assumed latency ``L`` (:mod:`psta.controllers.predictor`: the
commands already sent replayed on the nominal model, ``n = round(L / T_s)``
periods).  The known part of the delay is then gone from the loop, and the
budget counts only what the predictor leaves
(:func:`uncompensated_latency`):

.. math::

    \tau_{lat} = \max(\tau_{budget} - n T_s,\ 0) + \rho\, n T_s,

the part of the budget beyond the prediction horizon, plus a share
``rho`` = ``RESIDUAL_SHARE`` = 0.2 of the horizon for what the predictor
cannot know: jitter, a real delay other than the assumed one, and the model
error over the horizon while its estimate (time constant ``T_e``) catches up.
``tau`` and the three bounds above follow as before; the motor lag and the
zero-order hold stay in ``tau`` (they delay what the command does, not what
the controller sees).  ``rho`` comes from the latency mismatch study
(``benchmarks/latency_compensation.py``, docs/results/latency-compensation.md):
the share at which PSTA at 100 Hz still settles after a force step at twice
the assumed latency in every direction tried (at 1 kHz not in every one, and
PSTA-obs at neither rate: docs/results/disturbance.md); a smaller share let
PSTA-obs's peak grow far more.
The hummingbird at
100 Hz with a 20 ms budget compensated: tau = 21.5 ms, omega_a = 18.1 rad/s,
omega_p = 6.0 rad/s.

With a motor lead
-----------------

A controller that leads its rotor-speed command over the nominal motor lag
(:mod:`psta.controllers.motor_lead`: PSTA, PSMC and PSTA-obs, ``motor_lead``)
makes the rotors follow its demand with the residual time constant

.. math::

    \tau_r = \tau_{up} / N_{lead}, \qquad N_{lead} = 4,

(``LEAD_RATIO``), and ``tau`` counts ``tau_r`` in place of ``tau_up`` (not behind a
predictor: :func:`psta.controllers.base.design_context`).  A first-order lag
inverted this way is gone from the loop up to the lead's ratio: the led
command of a demand step starts at about ``N_lead`` times the step (the usual
upper end of a lead network's ratio, 37 deg of lead at its centre), and the
rotor-speed limits clip it.  The Crazyflie 2.1 (70 ms lag) at 1 kHz with a
2 ms budget: tau = 72.5 ms, omega_a = 5.4 rad/s without the lead; 20 ms,
19.4 rad/s with it.

Examples (``python -m psta.controllers.design``): the RotorS hummingbird at
100 Hz with 20 ms of latency: tau = 37.5 ms, omega_a = 10.4 rad/s,
omega_p = 3.5 rad/s; without latency 22 and 7.4 rad/s.  The paper's vehicle
(no motor model, 20 rad/s^2 of authority) without latency: omega_a = 16.3
(authority bound), omega_p = 5.4 rad/s.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from psta.controllers import control_math as cm
from psta.core.constants import LATENCY_BUDGET_S  # the default latency budget, s

PHASE_BUDGET_RAD = 0.8  #: phase the delay may take at the attitude crossover, rad
CROSSOVER_PER_OMEGA = 2.058  #: crossover / natural frequency of a PD with damping 1
RATE_FRACTION = 0.1  #: attitude natural frequency at most this share of 2 pi / T_s
LINEAR_ATTITUDE_RAD = 0.075  #: attitude error at which the moment clamp is reached
CASCADE_RATIO = 3.0  #: attitude / position natural frequency
#: share of the compensated latency the gains still budget for (mismatch, jitter, model error)
RESIDUAL_SHARE = 0.2
LEAD_RATIO = 4.0  #: tau_up / tau_r of the motor lead (psta.controllers.motor_lead)


class DesignPoint(NamedTuple):
    """What the gain rules read, SI units (NumPy floats)."""

    mass: float  #: nominal mass, kg
    J: np.ndarray  #: (3,) nominal principal inertia, kg m^2
    g: float  #: m/s^2
    thrust_max: float  #: N (the rotors' if smaller)
    moment_max: np.ndarray  #: (3,) moment authority per body axis, N m
    rotors: bool  #: rotor model (motor lag, rotor-speed limits)
    dt: float  #: control period, s
    delay: float  #: effective delay tau, s
    omega_att: np.ndarray  #: (3,) attitude natural frequency per body axis, rad/s
    omega_pos: float  #: position natural frequency, rad/s
    tilt_deg: float  #: derived tilt limit, deg
    lateral: float  #: horizontal acceleration available at hover, m/s^2

    @property
    def thrust_to_weight(self) -> float:
        return self.thrust_max / (self.mass * self.g)

    @property
    def alpha_max(self) -> np.ndarray:
        """(3,) angular-acceleration authority, rad/s^2."""
        return self.moment_max / self.J


def moment_authority(model) -> np.ndarray:
    """Largest moment about each body axis, N m: the clamp, or the rotors' if smaller.

    With rotors: half the sum of ``|A_ij| Omega_max^2`` over the rotors of
    each moment row (every rotor on one side at full speed, the others
    stopped).
    """
    mmax = np.asarray(model.moment_max, dtype=float)
    if float(model.rotors) > 0.5:
        A = np.asarray(model.allocation)
        w2 = float(model.rotor_speed_max) ** 2
        mmax = np.minimum(mmax, 0.5 * np.abs(A[1:]).sum(axis=1) * w2)
    return mmax


def thrust_authority(model) -> float:
    """Largest collective thrust, N: the clamp, or all rotors at full speed if smaller."""
    tmax = float(model.thrust_max)
    if float(model.rotors) > 0.5:
        tmax = min(tmax, float(np.asarray(model.allocation)[0].sum())
                   * float(model.rotor_speed_max) ** 2)
    return tmax


def has_motor_lag(model) -> bool:
    """Whether ``model`` has rotors with a motor lag (what :mod:`~psta.controllers.motor_lead`
    inverts)."""
    return (float(model.rotors) > 0.5 and float(model.tau_up) > 0.0
            and float(model.tau_down) > 0.0)


def lead_pays(model) -> bool:
    r"""Whether the default gains lead ``model``'s motor lag (the module's "With a motor
    lead"): a lag longer than the default latency budget,

    .. math::

        \tau_{up} > \tau_{budget} = 20\ \mathrm{ms}\ (\texttt{LATENCY\_BUDGET\_S}),

    the delay the loops are built around is then the motor's (the Crazyflie 2.1: 70 ms).
    A shorter lag (the hummingbird's 12.5 ms) is not led by default: there the lead's
    high-frequency gain ``LEAD_RATIO`` costs more (moment total variation under sensor
    noise, float32 rounding, margin behind a predictor) than the bandwidth it buys
    (docs/controllers.md, *With a motor lead*).
    """
    return has_motor_lag(model) and float(model.tau_up) > LATENCY_BUDGET_S


def residual_motor_lag(model) -> float:
    """``tau_r = tau_up / LEAD_RATIO``: the lag a motor lead leaves (module docstring), s."""
    return float(model.tau_up) / LEAD_RATIO


def effective_delay(model, dt: float, latency_s: float, motor_lead: bool = False) -> float:
    """``tau = latency + T_s / 2 + tau_motor``, s: ``tau_motor`` the motor's speed-up
    constant, or with ``motor_lead`` (on a lagging motor) the residual lag ``tau_r``."""
    motor = float(model.tau_up) if float(model.rotors) > 0.5 else 0.0
    if motor_lead and has_motor_lag(model):
        motor = residual_motor_lag(model)
    return float(latency_s) + 0.5 * float(dt) + motor


def delay_steps(latency_s: float, dt: float) -> int:
    """Whole control periods a predictor over ``latency_s`` covers: ``round(L / T_s)``."""
    return int(np.floor(float(latency_s) / float(dt) + 0.5))


def uncompensated_latency(budget_s: float, assumed_s: float, dt: float) -> float:
    r"""The latency budget left behind a predictor over ``assumed_s`` (module docstring), s.

    .. math::

        \tau_{lat} = \max(\tau_{budget} - n T_s,\ 0) + \rho\, n T_s,
        \qquad n = \mathrm{round}(L / T_s),

    with ``rho`` = ``RESIDUAL_SHARE``.
    """
    compensated = delay_steps(assumed_s, dt) * float(dt)
    return max(float(budget_s) - compensated, 0.0) + RESIDUAL_SHARE * compensated


def design_point(model, dt: float, latency_s: float = LATENCY_BUDGET_S,
                 tilt_cap_deg: float = cm.TILT_CAP_DEG,
                 motor_lead: bool = False) -> DesignPoint:
    """The design point of the module docstring for a nominal model and control period
    (``motor_lead``: for a controller that leads its command over the motor lag)."""
    mass, g = float(model.mass), float(model.g)
    J = np.diagonal(np.asarray(model.J, dtype=float)).copy()
    mmax = moment_authority(model)
    tmax = thrust_authority(model)
    tau = effective_delay(model, dt, latency_s, motor_lead)
    alpha = mmax / J
    bounds = [PHASE_BUDGET_RAD / (CROSSOVER_PER_OMEGA * max(tau, 1e-9)),
              RATE_FRACTION * 2.0 * np.pi / float(dt)]
    w_att = np.minimum(min(bounds), np.sqrt(np.where(np.isfinite(alpha), alpha, np.inf)
                                            / LINEAR_ATTITUDE_RAD))
    w_pos = float(min(w_att[0], w_att[1])) / CASCADE_RATIO
    tilt = cm.tilt_limit_deg(tmax / (mass * g), tilt_cap_deg)
    a_top = tmax / mass
    lateral = float(cm.lateral_budget(a_top, g, np.tan(np.radians(tilt)), np))
    return DesignPoint(mass=mass, J=J, g=g, thrust_max=tmax, moment_max=mmax,
                       rotors=float(model.rotors) > 0.5, dt=float(dt), delay=tau,
                       omega_att=w_att, omega_pos=w_pos, tilt_deg=tilt, lateral=lateral)


def pd(omega, zeta: float = 1.0) -> tuple:
    """``(K, B, H)`` per unit mass: ``K = omega^2``, ``B = 2 zeta omega``, ``H = B / K``."""
    w = np.asarray(omega, dtype=float)
    K, B = w * w, 2.0 * zeta * w
    return K, B, B / K


def sta_gains(slew, B) -> tuple:
    r"""``(F1, F2)`` of a PSTA loop that must follow a PD demand slewing at ``slew``.

    With ``H = B/K`` the unsaturated PSTA is the PD ``u = K sigma`` whenever
    ``F2 > |d(K sigma)/dt|`` (finite-time reaching of the sliding manifold;
    docs/architecture.md, "PSTA against PSMC"), and the super-twisting
    gains follow the classical sufficient condition of Levant / Moreno and
    Osorio (2012), ``k1 = 1.5 sqrt(L)``, ``k2 = 1.1 L``, written for the
    proxy (``k1 = F1/B``, ``k2 = F2/B``, ``L = slew/B``):

    .. math::

        F_2 = 1.1\,\Lambda, \qquad F_1 = 1.5 \sqrt{\Lambda B}.
    """
    lam = np.asarray(slew, dtype=float)
    return 1.5 * np.sqrt(lam * np.asarray(B, dtype=float)), 1.1 * lam


def is_vehicle(model, reference, rtol: float = 1e-6) -> bool:
    """Whether ``model`` has the physical parameters of ``reference`` (mass, inertia, limits).

    Published gains were tuned for one vehicle; a preset's name with any
    overridden mass, inertia or limit is another vehicle.
    """
    pairs = [(model.mass, reference.mass), (model.J, reference.J),
             (model.thrust_max, reference.thrust_max),
             (moment_authority(model), moment_authority(reference)),
             (model.rotors, reference.rotors)]
    return all(np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=rtol, atol=0.0)
               for a, b in pairs)


def _main() -> None:  # pragma: no cover - documentation helper
    from psta.vehicles.presets import preset

    for name in ("paper", "hummingbird"):
        for lat in (0.0, LATENCY_BUDGET_S):
            d = design_point(preset(name), 0.01, lat)
            print(f"{name:12s} latency {lat * 1e3:4.0f} ms: tau {d.delay * 1e3:5.1f} ms, "
                  f"omega_att {np.round(d.omega_att, 1)}, omega_pos {d.omega_pos:.2f}, "
                  f"tilt {d.tilt_deg:.1f} deg, lateral {d.lateral:.2f} m/s^2")


if __name__ == "__main__":  # pragma: no cover
    _main()
