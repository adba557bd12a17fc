"""The Crazyflie firmware's own controllers as psta controllers (``cf-*``, not jittable).

Each step calls the firmware's C code through its Python bindings
(:func:`psta.crazyflie.firmware.bindings`) exactly as its stabilizer loop
does (``stabilizer.c``): once per ``RATE_MAIN_LOOP`` tick (1000 Hz) with the
tick count, the controller itself running its parts at ``ATTITUDE_RATE``
(500 Hz) and ``POSITION_RATE`` (100 Hz) by ``RATE_DO_EXECUTE`` and leaving
``control_t`` untouched in between; then the firmware's power distribution
turns ``control_t`` into motor thrusts, and those into psta's
:class:`~psta.core.types.Wrench` (:mod:`psta.crazyflie.interface`).  The
gains are the firmware's defaults (its ``*Init``); the scenario's control rate
must be the firmware's 1000 Hz.  The vehicle mass of ``cf-lee`` and
``cf-mellinger`` is their firmware parameter (``ctrlLee.mass``,
``ctrlMel.mass``, default ``CF_MASS`` = 29 g), set to the model's mass as a user
sets it from cfclient (gain ``mass_kg``); ``cf-pid`` has no mass (its thrust
integrator finds the hover thrust) and ``cf-brescianini`` a compile-time one
(``CF_MASS``), kept.

``cf-pid`` and ``cf-brescianini`` keep their state in the firmware's static
variables: one such controller per process at a time (building one
re-initialises it).  ``cf-mellinger`` and ``cf-lee`` own a struct each.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from psta.controllers.base import ControllerContext, ControllerFns, register
from psta.core.errors import ValidationError
from psta.core.types import Wrench
from psta.crazyflie import interface
from psta.schema import Field


class FirmwareState(NamedTuple):
    tick: int  #: stabilizer ticks done (the firmware's ``stabilizerStep_t``)


class FirmwareLoop(NamedTuple):
    """The firmware's structs of one controller and its call (mutable C memory)."""

    fw: Any  #: the ``cffirmware`` module
    call: Any  #: ``call(control, setpoint, sensors, state, tick)``
    control: Any
    setpoint: Any
    sensors: Any
    state: Any
    uncapped: Any
    pwm: Any


def firmware_step(loop: FirmwareLoop, state: FirmwareState, meas, ref):
    """One stabilizer tick: psta records in, the firmware's controller, a Wrench out."""
    interface.fill_state(loop.fw, loop.state, loop.sensors, meas)
    interface.fill_setpoint(loop.fw, loop.setpoint, ref)
    loop.call(loop.control, loop.setpoint, loop.sensors, loop.state, state.tick)
    f = interface.motor_thrusts(loop.fw, loop.control, loop.uncapped, loop.pwm)
    thrust, moment = interface.wrench_of_thrusts(f)
    return FirmwareState(tick=state.tick + 1), Wrench(thrust=np.asarray(thrust),
                                                      moment=np.asarray(moment))


def check_rate(name: str, ctx: ControllerContext, fw) -> None:
    """``ValidationError`` unless the control period is the firmware's main-loop period."""
    rate = 1.0 / float(ctx.dt)
    if abs(rate - fw.RATE_MAIN_LOOP) > 1e-6 * fw.RATE_MAIN_LOOP:
        raise ValidationError(f"controller '{name}'", "control_rate_hz", rate,
                              f"the firmware's RATE_MAIN_LOOP, {fw.RATE_MAIN_LOOP} Hz")


def firmware_controller(name: str, ctx: ControllerContext, call_of, gains: dict | None = None
                        ) -> ControllerFns:
    """A :class:`ControllerFns` around the firmware's controller ``call_of(fw)`` returns."""
    from psta.crazyflie.firmware import bindings

    fw = bindings()
    check_rate(name, ctx, fw)
    loop = FirmwareLoop(fw, call_of(fw), fw.control_t(), fw.setpoint_t(), fw.sensorData_t(),
                        fw.state_t(), fw.motors_thrust_uncapped_t(), fw.motors_thrust_pwm_t())
    return ControllerFns(name=name, params=loop, state=FirmwareState(tick=0), step=firmware_step,
                      jittable=False, gains=gains or {})


def _with_self(fw, struct: str, init: str, run: str, mass_kg: float):
    """``call`` of a controller that owns a struct (Mellinger, Lee), its ``mass`` set."""
    self = getattr(fw, struct)()
    getattr(fw, init)(self)
    self.mass = mass_kg
    fn = getattr(fw, run)
    return lambda *args: fn(self, *args)


def _static(fw, init: str, run: str):
    """``call`` of a controller whose state is the firmware's statics (PID, Brescianini)."""
    getattr(fw, init)()
    return getattr(fw, run)


CRAZYFLIE = ("crazyflie",)  #: the vehicle presets the firmware's controllers fly


def _none(ctx: ControllerContext) -> dict:
    return {}


MASS_SCHEMA = {"mass_kg": Field("float", None, low=1e-3, high=10.0,
                                doc="the firmware's mass parameter, kg (default: the model's)")}


def _model_mass(ctx: ControllerContext) -> dict:
    return {"mass_kg": float(ctx.model.mass)}


@register("cf-pid", "Crazyflie firmware PID cascade (controller_pid.c), its C code and "
          "default gains", {}, _none, vehicles=CRAZYFLIE)
def make_cf_pid(ctx: ControllerContext, gains: dict) -> ControllerFns:
    return firmware_controller("cf-pid", ctx, lambda fw: _static(fw, "controllerPidInit",
                                                                 "controllerPid"))


@register("cf-mellinger", "Crazyflie firmware Mellinger controller (controller_mellinger.c)",
          MASS_SCHEMA, _model_mass, vehicles=CRAZYFLIE)
def make_cf_mellinger(ctx: ControllerContext, gains: dict) -> ControllerFns:
    return firmware_controller("cf-mellinger", ctx, lambda fw: _with_self(
        fw, "controllerMellinger_t", "controllerMellingerInit", "controllerMellinger",
        gains["mass_kg"]), gains)


@register("cf-lee", "Crazyflie firmware Lee geometric controller (controller_lee.c)",
          MASS_SCHEMA, _model_mass, vehicles=CRAZYFLIE)
def make_cf_lee(ctx: ControllerContext, gains: dict) -> ControllerFns:
    return firmware_controller("cf-lee", ctx, lambda fw: _with_self(
        fw, "controllerLee_t", "controllerLeeInit", "controllerLee", gains["mass_kg"]), gains)


@register("cf-brescianini", "Crazyflie firmware Brescianini controller "
          "(controller_brescianini.c)", {}, _none, vehicles=CRAZYFLIE)
def make_cf_brescianini(ctx: ControllerContext, gains: dict) -> ControllerFns:
    return firmware_controller("cf-brescianini", ctx, lambda fw: _static(
        fw, "controllerBrescianiniInit", "controllerBrescianini"))


def _oot(fw, kind: int, latency_ms: int):
    """``call`` of psta's out-of-tree app (firmware/crazyflie) built for the host."""
    import ctypes

    from psta.crazyflie.oot import host_library

    lib = ctypes.CDLL(str(host_library()))
    ptr = ctypes.c_void_p
    lib.controllerOutOfTree.argtypes = [ptr, ptr, ptr, ptr, ctypes.c_uint32]
    lib.controllerOutOfTree.restype = None
    lib.psta_oot_host_set.argtypes = [ctypes.c_int32, ctypes.c_int32]
    lib.controllerOutOfTreeTest.restype = ctypes.c_bool
    lib.psta_oot_host_set(kind, latency_ms)
    lib.controllerOutOfTreeInit()
    if not lib.controllerOutOfTreeTest():
        raise ValueError("controllerOutOfTreeTest failed: the app's parameters were refused")

    def call(control, setpoint, sensors, state, tick):
        lib.controllerOutOfTree(int(control.this), int(setpoint.this), int(sensors.this),
                                int(state.this), tick)

    return call


OOT_SCHEMA = {"latency_ms": Field("int", 2, low=0, high=255,
                                  doc="the app's parameter psta.latencyMs (a designed set)")}


def _oot_defaults(ctx: ControllerContext) -> dict:
    return {}


def _register_oot(name: str, kind: int, what: str) -> None:
    @register(name, f"{what} through psta's out-of-tree Crazyflie app (firmware/crazyflie), "
              "host build, at the firmware's rates", OOT_SCHEMA, _oot_defaults,
              vehicles=CRAZYFLIE)
    def factory(ctx: ControllerContext, gains: dict) -> ControllerFns:
        return firmware_controller(name, ctx, lambda fw: _oot(fw, kind, gains["latency_ms"]),
                                   gains)


_register_oot("cf-oot-psta", 0, "PSTA cascade")
_register_oot("cf-oot-psta-obs", 1, "PSTA cascade + wrench observer")
