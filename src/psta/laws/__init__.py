"""1-D control laws, plant-agnostic: PSTA, PSMC, STA (pure steps + stateful wrappers).

The names below are loaded on first use (PEP 562), so that
:mod:`psta.laws.validation` (NumPy only) is importable without JAX.
"""

import importlib

_HOME = {
    "solve_sta_inclusion": "inclusion", "spow": "inclusion",
    "PSMCParams": "psmc", "PSMCState": "psmc", "psmc_init": "psmc", "psmc_params": "psmc",
    "psmc_step": "psmc",
    "PSTAParams": "psta", "PSTAState": "psta", "psta_init": "psta", "psta_params": "psta",
    "psta_step": "psta",
    "STAParams": "sta", "STAState": "sta", "sta_init": "sta", "sta_params": "sta",
    "sta_step": "sta",
    "PSMC": "stateful", "PSTA": "stateful", "STA": "stateful",
}

__all__ = sorted(_HOME)


def __getattr__(name):
    if name in _HOME:
        return getattr(importlib.import_module(f"psta.laws.{_HOME[name]}"), name)
    raise AttributeError(f"module 'psta.laws' has no attribute {name!r}")
