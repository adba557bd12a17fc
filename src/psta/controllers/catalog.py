"""The registered controllers' names and one-line summaries, readable without JAX.

``psta list``, ``psta run --help`` and :func:`psta.make_controller`'s name
check answer from this table before anything heavy is imported.  It states
what the controller modules register (:func:`psta.controllers.base.register`);
``tests/test_startup.py`` checks that it equals the live registry, so a
controller added, renamed or re-described there fails until it is stated here.
"""

from __future__ import annotations

#: name -> summary, as registered
CONTROLLERS = {
    "cf-brescianini": "Crazyflie firmware Brescianini controller (controller_brescianini.c)",
    "cf-lee": "Crazyflie firmware Lee geometric controller (controller_lee.c)",
    "cf-mellinger": "Crazyflie firmware Mellinger controller (controller_mellinger.c)",
    "cf-oot-psta": "PSTA cascade through psta's out-of-tree Crazyflie app (firmware/crazyflie), "
                   "host build, at the firmware's rates",
    "cf-oot-psta-obs": "PSTA cascade + wrench observer through psta's out-of-tree Crazyflie app "
                       "(firmware/crazyflie), host build, at the firmware's rates",
    "cf-pid": "Crazyflie firmware PID cascade (controller_pid.c), its C code and default gains",
    "geometric": "Lee-Leok-McClamroch 2010 SE(3) tracking control (RotorS gains)",
    "indi": "incremental nonlinear dynamic inversion (Tal & Karaman 2021), a baseline",
    "mpc": "linear MPC + Kalman disturbance observer (mav_control_rw, Hentzen et al. 2019), "
           "OSQP",
    "pid": "cascaded PID, PX4 style, anti-windup (presets: px4, platform)",
    "psmc": "PSMC cascade (Kikuuwe 2010 law in the Section III-C cascade)",
    "psmc-c": "PSMC cascade -- the float32 C core (firmware/core), software in the loop",
    "psta": "PSTA cascade (paper Section III-C, errata 6-8 fixed)",
    "psta-c": "PSTA cascade -- the float32 C core (firmware/core), software in the loop",
    "psta-indi": "PSTA cascade + acceleration-level wrench estimate (accelerometer, INDI)",
    "psta-obs": "PSTA cascade + momentum-based external wrench observer (Ruggiero 2014)",
    "psta-obs-c": "PSTA cascade + wrench observer -- the float32 C core (firmware/core), "
                  "software in the loop",
    "smc": "conventional SMC (L'Afflitto et al. 2018), nonlinearquad's port, NED adapter",
}


def controller_names() -> list[str]:
    """The registered controllers' names, sorted (as :func:`psta.controllers.base.controller_names`
    without a vehicle)."""
    return sorted(CONTROLLERS)

