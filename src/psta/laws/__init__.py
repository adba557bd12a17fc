"""1-D control laws, plant-agnostic: PSTA, PSMC, STA (pure steps + stateful wrappers)."""

from psta.laws.inclusion import solve_sta_inclusion, spow
from psta.laws.psmc import PSMCParams, PSMCState, psmc_init, psmc_params, psmc_step
from psta.laws.psta import PSTAParams, PSTAState, psta_init, psta_params, psta_step
from psta.laws.sta import STAParams, STAState, sta_init, sta_params, sta_step
from psta.laws.stateful import PSMC, PSTA, STA

__all__ = [
    "PSMC",
    "PSTA",
    "STA",
    "PSMCParams",
    "PSMCState",
    "PSTAParams",
    "PSTAState",
    "STAParams",
    "STAState",
    "psmc_init",
    "psmc_params",
    "psmc_step",
    "psta_init",
    "psta_params",
    "psta_step",
    "solve_sta_inclusion",
    "spow",
    "sta_init",
    "sta_params",
    "sta_step",
]
