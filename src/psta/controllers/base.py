"""Controller interface and registry.

A controller is a record of pure pieces: its gains ``params`` (a pytree),
an initial ``state`` and ``step(params, state, meas, ref) -> (state, cmd)``.
``step`` sees only the :class:`~psta.core.types.Measurement` of the base
and the :class:`~psta.core.types.Reference` (never the disturbance),
and returns the commanded :class:`~psta.core.types.Wrench`.

``jittable`` controllers are pure JAX; others (an OSQP-based MPC) run from
the runner's Python loop with the same calls.

Factories are registered by name and build a controller from a
:class:`ControllerContext` (what the controller may know of the vehicle)
and a dict of gain overrides, validated with :mod:`psta.schema`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

from psta._jax import in_x64
from psta.controllers.design import LATENCY_BUDGET_S, lead_pays, uncompensated_latency
from psta.core.errors import ValidationError, closest
from psta.schema import merge, validate
from psta.vehicles.quadrotor import QuadParams


class ControllerContext(NamedTuple):
    """What a controller may know: the nominal model, the control period, the latency budget.

    Default gains follow from these by the rules of :mod:`psta.controllers.design`;
    ``vehicle`` only names the preset the model was built from, and a published
    gain set for that preset applies only while the model still has that
    preset's physical parameters (:func:`psta.controllers.design.is_vehicle`).
    """

    model: QuadParams  #: nominal vehicle: total mass, nominal inertia, actuator limits
    dt: float  #: control period, s
    vehicle: str | None = None  #: preset name the model was built from (None: a user's vehicle)
    latency_s: float = LATENCY_BUDGET_S  #: latency the default gains must tolerate, s
    #: a controller with ``motor_lead`` designs for the lag its lead leaves (off: for the
    #: motor's; None: by :func:`psta.controllers.design.lead_pays`)
    motor_lead: bool | None = None


class ControllerFns(NamedTuple):
    """A built controller (see module docstring)."""

    name: str
    params: Any
    state: Any
    step: Callable
    jittable: bool
    gains: dict  #: the resolved gains, for reports


class Entry(NamedTuple):
    factory: Callable[[ControllerContext, dict], ControllerFns]
    summary: str
    schema: dict
    defaults: Callable[[ControllerContext], dict]
    #: a registered name whose ``[controllers.NAME]`` scenario table applies first (the C
    #: core's ``psta-c`` takes ``psta``'s gains: :mod:`psta.firmware.sil`)
    inherits: str | None = None
    #: the vehicle presets the controller can fly (None: any vehicle); the firmware's own
    #: controllers (``cf-*``) fly only the ``crazyflie``
    vehicles: tuple | None = None


REGISTRY: dict[str, Entry] = {}


def register(name: str, summary: str, schema: dict, defaults: Callable[[ControllerContext], dict],
             inherits: str | None = None, vehicles: tuple | None = None):
    """Decorator registering ``factory(ctx, gains) -> ControllerFns`` under ``name``.

    ``schema`` validates the gains (``psta.schema``); ``defaults(ctx)`` gives
    the default gains for a vehicle, which user overrides are merged onto;
    ``inherits`` names a controller whose scenario gains apply first
    (:func:`scenario_gains`); ``vehicles`` restricts it to those presets.
    """

    def deco(factory):
        REGISTRY[name] = Entry(factory, summary, schema, defaults, inherits, vehicles)
        return factory

    return deco


def scenario_gains(name: str, tables: dict) -> dict:
    """The ``[controllers.*]`` gains of a scenario for ``name``: its own table merged onto the
    table of the controller it inherits from, if any."""
    _load_all()
    base = REGISTRY[name].inherits if name in REGISTRY else None
    own = tables.get(name, {})
    return merge(tables.get(base, {}), own) if base else own


def resolve_gains(name: str, ctx: ControllerContext, overrides: dict | None = None) -> dict:
    """Default gains for ``ctx`` merged with ``overrides`` and validated.

    ``motor_lead`` unset follows :func:`motor_lead_of` (off with ``latency_compensation``).

    With ``latency_compensation`` on (psta, psmc, psta-obs) the defaults are designed
    for :func:`design_context` (the part of the budget the predictor leaves), and
    ``assumed_latency_s`` defaults to the context's latency budget.
    """
    entry = _entry(name)
    where, over = f"controller '{name}' gains", overrides or {}
    gains = validate(entry.schema, merge(entry.defaults(ctx), over), where, "")
    if "motor_lead" in gains:  # as asked for, else by the rule (off behind a predictor)
        lead = gains["motor_lead"]
        if lead is None:
            lead = motor_lead_of(ctx) and not gains.get("latency_compensation")
        over = merge(over, {"motor_lead": lead})
        if lead != motor_lead_of(ctx):
            ctx = ctx._replace(motor_lead=lead)
        gains = validate(entry.schema, merge(entry.defaults(ctx), over), where, "")
    if not gains.get("latency_compensation"):
        return gains
    assumed = ctx.latency_s if gains["assumed_latency_s"] is None else gains["assumed_latency_s"]
    over = merge(over, {"assumed_latency_s": assumed})
    gains = {**gains, "assumed_latency_s": assumed}
    return validate(entry.schema, merge(entry.defaults(design_context(ctx, gains)), over),
                    where, "")


def motor_lead_of(ctx: ControllerContext) -> bool:
    """Whether the default gains for ``ctx`` lead the motor lag: ``ctx.motor_lead``, or by
    :func:`psta.controllers.design.lead_pays` when it is None."""
    if ctx.motor_lead is None:
        return lead_pays(ctx.model)
    return bool(ctx.motor_lead)


def design_context(ctx: ControllerContext, gains: dict) -> ControllerContext:
    """The context the gains are designed for: with ``latency_compensation``, the latency
    budget is what the predictor leaves (:func:`psta.controllers.design.uncompensated_latency`);
    with ``motor_lead`` off, or with a predictor (its ``RESIDUAL_SHARE`` holds with the motor's
    lag in the delay: with the lead's residual lag instead, the hummingbird at 100 Hz left a
    40 % force step by 1.35 m), the motor's own lag counts (``ControllerContext.motor_lead``)."""
    ctx = ctx._replace(motor_lead=bool(gains.get("motor_lead"))
                       and not gains.get("latency_compensation"))
    if not gains.get("latency_compensation"):
        return ctx
    return ctx._replace(latency_s=uncompensated_latency(ctx.latency_s,
                                                        gains["assumed_latency_s"], ctx.dt))


def check_gains(name: str, table: dict, where: str, prefix: str = "") -> dict:
    """Check a ``[controllers.NAME]`` table before any vehicle is known: the controller
    name and every key and value present (``SchemaError`` with a suggestion otherwise)."""
    _load_all()
    if name not in REGISTRY:
        raise ValidationError(where, f"{prefix}{name}", table,
                              f"a registered controller, one of {sorted(REGISTRY)}",
                              closest(name, REGISTRY))
    return validate(REGISTRY[name].schema, table, where, f"{prefix}{name}.", partial=True)


@in_x64
def build_controller(name: str, ctx: ControllerContext,
                     overrides: dict | None = None) -> ControllerFns:
    """Build the registered controller ``name`` (``ValidationError`` for a vehicle it cannot
    fly)."""
    entry = _entry(name)
    if entry.vehicles is not None and ctx.vehicle not in entry.vehicles:
        raise ValidationError(f"controller '{name}'", "vehicle", ctx.vehicle or "not a preset",
                              f"it flies only vehicle preset(s) {list(entry.vehicles)}")
    gains = resolve_gains(name, ctx, overrides)
    return entry.factory(design_context(ctx, gains), gains)


def controller_names(vehicle: str | None = None) -> list[str]:
    """Registered controller names, sorted; with ``vehicle``, those that can fly it."""
    _load_all()
    return sorted(n for n, e in REGISTRY.items()
                  if vehicle is None or e.vehicles is None or vehicle in e.vehicles)


def _entry(name: str) -> Entry:
    _load_all()
    if name not in REGISTRY:
        raise ValidationError("controller", "name", name, f"a registered controller, one of "
                              f"{sorted(REGISTRY)}", closest(name, REGISTRY))
    return REGISTRY[name]


@functools.cache
def _load_all() -> None:
    """Import every module of :mod:`psta.controllers` and :mod:`psta.crazyflie.controllers`
    (each registers its controllers); once per process."""
    import importlib
    import pkgutil

    import psta.controllers as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        importlib.import_module(f"{pkg.__name__}.{info.name}")
    importlib.import_module("psta.firmware.sil")  # the C core's controllers (psta-c, ...)
    importlib.import_module("psta.crazyflie.controllers")  # the firmware's own (cf-*)
