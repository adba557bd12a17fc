"""The host build of the C core and its structs (``firmware/core/psta_core.h``) in ctypes.

The core's sources are compiled as one translation unit with the machine's C compiler and
the warnings the firmware build uses (``-std=c99 -Wall -Wextra -Wdouble-promotion
-Wfloat-conversion -Werror``), ``-O2 -ffp-contract=off`` (no FMA contraction, as psta's
JAX), into psta's native cache (:func:`psta._native.build_shared`: one library per source
text, flags and compiler).  The sources are found in ``firmware/core`` of the repository,
or in ``$PSTA_FIRMWARE_CORE``.

The ctypes structures below mirror the header field for field; :func:`load` checks their
sizes and a few offsets against the compiled library, so a header change that the mirror
misses fails at load time, not as wrong numbers.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
from pathlib import Path

from psta._native import build_shared

SOURCES = ("psta_law.c", "psta_control_math.c", "psta_cascade.c", "psta_observer.c",
           "psta_core.c", "psta_params_presets.c")
HEADERS = ("psta_core.h", "psta_internal.h", "psta_params_presets.h")
WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Wdouble-promotion", "-Wfloat-conversion",
            "-Wshadow", "-Werror"]
OPTIMISE = ["-O2", "-ffp-contract=off"]
MAX_ROTORS = 8  #: PSTA_MAX_ROTORS

f32 = ctypes.c_float
i32 = ctypes.c_int32
u32 = ctypes.c_uint32


def core_dir() -> Path:
    """The folder of the C core's sources (``$PSTA_FIRMWARE_CORE`` or the repository's)."""
    env = os.environ.get("PSTA_FIRMWARE_CORE")
    return Path(env) if env else Path(__file__).resolve().parents[3] / "firmware" / "core"


class LawParams(ctypes.Structure):
    """``psta_law_params_t``: gains of one channel (units of the channel)."""

    _fields_ = [(k, f32) for k in ("K", "B", "H", "F1", "F2", "F", "h", "L")]


class LawState(ctypes.Structure):
    """``psta_law_state_t``: proxy offset ``a``, integrator ``v``, output ``u``, ``a1``."""

    _fields_ = [(k, f32) for k in ("a", "v", "u", "a1")]


class Params(ctypes.Structure):
    """``psta_params_t`` (field comments: the header)."""

    _fields_ = [
        ("kind", i32), ("scheme", i32), ("pos", LawParams * 3), ("att", LawParams * 3),
        ("mass", f32), ("J", f32 * 9), ("g", f32), ("thrust_min", f32), ("thrust_max", f32),
        ("moment_max", f32 * 3), ("hover_thrust", f32),
        ("rotors", i32), ("n_rotors", i32), ("allocation", f32 * (4 * MAX_ROTORS)),
        ("allocation_inv", f32 * (4 * MAX_ROTORS)), ("rotor_sq_max", f32),
        ("model_thrust_min", f32), ("model_thrust_max", f32), ("model_moment_max", f32 * 3),
        ("tan_tilt_max", f32), ("braking", f32 * 4), ("horizontal_reserve", f32),
        ("approach_ratio", f32), ("omega_d_max", f32), ("omega_d_alpha", f32),
        ("omega_d_from_reference", i32), ("omega_d_include_estimate", i32),
        ("omega_d_analytic", i32), ("angular_ff", i32), ("dt", f32), ("K_f", f32),
        ("K_M", f32), ("motor_lead", i32), ("motor_alpha_up", f32), ("motor_alpha_down", f32),
        ("motor_alpha_lead", f32), ("rotor_speed_max", f32),
        ("rotor_speed_hover", f32 * MAX_ROTORS),
    ]


class Measurement(ctypes.Structure):
    """``psta_measurement_t``: p m, v m/s (world), R body -> world row-major, w rad/s body."""

    _fields_ = [("p", f32 * 3), ("v", f32 * 3), ("R", f32 * 9), ("w", f32 * 3)]


class Reference(ctypes.Structure):
    """``psta_reference_t``: p, v, a, j (world), yaw rad, yaw_rate rad/s."""

    _fields_ = [("p", f32 * 3), ("v", f32 * 3), ("a", f32 * 3), ("j", f32 * 3), ("yaw", f32),
                ("yaw_rate", f32)]


class Output(ctypes.Structure):
    """``psta_output_t``: thrust N, moment N m (body FLU), flags."""

    _fields_ = [("thrust", f32), ("moment", f32 * 3), ("flags", u32)]


class State(ctypes.Structure):
    """``psta_state_t`` (opaque to the caller; named for logging)."""

    _fields_ = [
        ("pos", LawState * 3), ("att", LawState * 3), ("R_d", f32 * 9), ("w_d", f32 * 3),
        ("wdot_d", f32 * 3), ("started", i32), ("f_hat", f32 * 3), ("M_hat", f32 * 3),
        ("sum_f", f32 * 3), ("sum_m", f32 * 3), ("p0", f32 * 3), ("q0", f32 * 3),
        ("prev_thrust", f32), ("prev_moment", f32 * 3), ("R_prev", f32 * 9), ("w_prev", f32 * 3),
        ("obs_started", i32), ("last_thrust", f32), ("last_moment", f32 * 3), ("faults", u32),
        ("params_ok", i32), ("rotor_speed", f32 * MAX_ROTORS),
    ]


#: compiled beside the core: sizes and offsets of the structs as the C compiler lays them out
_LAYOUT_C = """
#include <stddef.h>
#include "psta_core.h"
long psta_layout(int which)
{
    switch (which) {
    case 0: return (long)sizeof(psta_params_t);
    case 1: return (long)sizeof(psta_state_t);
    case 2: return (long)sizeof(psta_measurement_t);
    case 3: return (long)sizeof(psta_reference_t);
    case 4: return (long)sizeof(psta_output_t);
    case 5: return (long)offsetof(psta_params_t, allocation_inv);
    case 6: return (long)offsetof(psta_params_t, K_M);
    case 7: return (long)offsetof(psta_state_t, params_ok);
    default: return -1;
    }
}
"""
_LAYOUT_PY = (Params, State, Measurement, Reference, Output,
              lambda: Params.allocation_inv.offset, lambda: Params.K_M.offset,
              lambda: State.params_ok.offset)


def source_text() -> str:
    """The core as one translation unit (the sources in order, then the layout probe)."""
    root = core_dir()
    parts = [f'#line 1 "{name}"\n' + (root / name).read_text() for name in SOURCES]
    return "\n".join([*parts, _LAYOUT_C])


def header_digest() -> str:
    """Hash of the headers the translation unit includes (part of the library's cache key)."""
    root = core_dir()
    return hashlib.sha256(b"".join((root / h).read_bytes() for h in HEADERS)).hexdigest()


def build() -> Path:
    """The host library, built once per source text, headers and flags (psta's cache)."""
    flags = [*WARNINGS, *OPTIMISE, "-fPIC", "-shared", f"-I{core_dir()}", "-lm"]
    return build_shared("psta_core", source_text(), flags, key=header_digest(), lang="c")


@functools.cache
def _load(path: str) -> ctypes.CDLL:
    lib = ctypes.CDLL(path)
    P, S = ctypes.POINTER(Params), ctypes.POINTER(State)
    lib.psta_init.argtypes, lib.psta_init.restype = [S, P], i32
    lib.psta_reset.argtypes, lib.psta_reset.restype = [S, P], None
    lib.psta_step.argtypes = [P, S, ctypes.POINTER(Measurement), ctypes.POINTER(Reference),
                              ctypes.POINTER(Output)]
    lib.psta_step.restype = u32
    law = [ctypes.POINTER(LawParams), ctypes.POINTER(LawState)]
    lib.psta_law1d_step.argtypes = [*law, i32, f32, f32, f32]
    lib.psta_law1d_step.restype = f32
    lib.psmc_law1d_step.argtypes = [*law, f32, f32, f32]
    lib.psmc_law1d_step.restype = f32
    lib.psta_law1d_init.argtypes, lib.psta_law1d_init.restype = [ctypes.POINTER(LawState)], None
    lib.psta_quat_to_rotation.argtypes = [ctypes.POINTER(f32), ctypes.POINTER(f32)]
    lib.psta_quat_to_rotation.restype = None
    lib.psta_error_name.argtypes, lib.psta_error_name.restype = [i32], ctypes.c_char_p
    lib.psta_params_preset.argtypes = [ctypes.c_char_p]
    lib.psta_params_preset.restype = ctypes.POINTER(Params)
    lib.psta_layout.argtypes, lib.psta_layout.restype = [ctypes.c_int], ctypes.c_long
    for i, mirror in enumerate(_LAYOUT_PY):
        py = ctypes.sizeof(mirror) if isinstance(mirror, type) else mirror()
        c = lib.psta_layout(i)
        if py != c:
            raise RuntimeError(f"psta.firmware.core: ctypes mirror of psta_core.h is stale "
                               f"(layout item {i}: {py} bytes in Python, {c} in C)")
    return lib


def load() -> ctypes.CDLL:
    """The host library, built if needed, with its functions' signatures set."""
    return _load(str(build()))
