"""The C core's parameter struct from a built Python controller: one design rule for both.

:func:`c_params` reads the :class:`~psta.controllers.cascade.CascadeParams` (and, for
PSTA-obs, :class:`~psta.controllers.observer.ObserverParams`) that psta's own factories built
from the design rule (:mod:`psta.controllers.design`) and any gain overrides, and the
nominal model of the :class:`~psta.controllers.base.ControllerContext`, and writes them into
``psta_params_t``, each value rounded to float32 (as :func:`psta.sim.runner.rollout_float32`
rounds them).  Nothing is derived here: every number is the Python controller's.
"""

from __future__ import annotations

import numpy as np

from psta.controllers import motor_lead
from psta.controllers.base import ControllerContext, ControllerFns
from psta.controllers.motor_lead import LeadParams
from psta.core.errors import ValidationError
from psta.firmware.core import MAX_ROTORS, LawParams, Params

KINDS = {"psta": 0, "psmc": 1, "psta-obs": 2}  #: psta_kind of each Python controller
SCHEMES = {"implicit": 0, "printed": 1, "explicit": 2}  #: psta_scheme


def _law(p, i: int) -> LawParams:
    """Channel ``i`` of a PSTAParams / PSMCParams (scalars broadcast)."""
    get = lambda k: float(np.broadcast_to(np.asarray(getattr(p, k, 0.0), float), (3,))[i])  # noqa: E731
    return LawParams(**{k: get(k) for k in ("K", "B", "H", "F1", "F2", "F", "h", "L")})


def _fill(array, values) -> None:
    for i, x in enumerate(np.asarray(values, float).ravel()):
        array[i] = float(x)


def c_params(ctrl: ControllerFns, ctx: ControllerContext) -> Params:
    """``psta_params_t`` of a built ``psta``, ``psmc`` or ``psta-obs`` controller.

    Parameters
    ----------
    ctrl : ControllerFns
        As :func:`psta.controllers.base.build_controller` built it (not guarded).
    ctx : ControllerContext
        Its context: the nominal model's allocation, clamps and the guard's hover thrust.
    """
    if ctrl.name not in KINDS:
        raise ValidationError("c_params", "controller", ctrl.name,
                              f"a controller with a C core, one of {sorted(KINDS)}")
    obs = ctrl.name == "psta-obs"
    lead = ctrl.params if isinstance(ctrl.params, LeadParams) else None
    own = lead.inner if lead is not None else ctrl.params
    c = own.cascade if obs else own
    m = ctx.model
    f = lambda x: float(np.asarray(x, float))  # noqa: E731
    out = Params()
    out.kind = KINDS[ctrl.name]
    out.scheme = SCHEMES[ctrl.gains.get("scheme", "implicit")]
    for i in range(3):
        out.pos[i], out.att[i] = _law(c.pos, i), _law(c.att, i)
    out.mass, out.g, out.dt = f(c.mass), f(c.g), f(c.dt)
    _fill(out.J, c.J)
    out.thrust_min, out.thrust_max = f(c.thrust_min), f(c.thrust_max)
    _fill(out.moment_max, np.broadcast_to(np.asarray(c.moment_max, float), (3,)))
    out.hover_thrust = f(m.mass) * f(m.g)  # psta.controllers.safety.guarded's hover command
    A, A_inv = np.asarray(m.allocation, float), np.asarray(c.mixer_inv, float)
    n = A_inv.shape[0]
    if n > MAX_ROTORS:
        raise ValidationError("c_params", "vehicle rotors", n,
                              f"at most {MAX_ROTORS} (PSTA_MAX_ROTORS)")
    out.rotors, out.n_rotors = int(f(c.rotors) > 0.5), n
    for k in range(4):
        for r in range(n):
            out.allocation[MAX_ROTORS * k + r] = float(A[k, r])
            out.allocation_inv[4 * r + k] = float(A_inv[r, k])
    out.rotor_sq_max = f(c.rotor_sq_max)
    out.model_thrust_min, out.model_thrust_max = f(m.thrust_min), f(m.thrust_max)
    _fill(out.model_moment_max, np.broadcast_to(np.asarray(m.moment_max, float), (3,)))
    out.tan_tilt_max = f(c.tan_tilt_max)
    _fill(out.braking, c.braking)
    out.horizontal_reserve, out.approach_ratio = f(c.horizontal_reserve), f(c.approach_ratio)
    out.omega_d_max, out.omega_d_alpha = f(c.omega_d_max), f(c.omega_d_alpha)
    src = np.asarray(c.omega_d_source, float)
    out.omega_d_from_reference = int(src[0] > 0.5)
    out.omega_d_include_estimate = int(src[1] > 0.5)
    out.omega_d_analytic = int(f(c.omega_d_analytic) > 0.5)
    out.angular_ff = int(f(c.angular_ff) > 0.5)
    if obs:
        out.K_f, out.K_M = f(own.K_f), f(own.K_M)
    if lead is not None:  # psta.controllers.motor_lead
        out.motor_lead = 1
        a_up, a_down, a_r = motor_lead.alphas(lead, np)
        out.motor_alpha_up, out.motor_alpha_down, out.motor_alpha_lead = f(a_up), f(a_down), f(a_r)
        out.rotor_speed_max = f(lead.speed_max)
        _fill(out.rotor_speed_hover, ctrl.state.speed)
    return out
