"""Optional dependencies: which ``pip install 'psta[EXTRA]'`` brings a module.

``pip install psta`` gives the laws, the controllers and the rigid-body
simulator with NumPy, SciPy and JAX only; the rest comes in extras
(``pyproject.toml``).  A feature whose extra is missing fails with one line
naming it (:func:`require`; the command line maps any missing module the same
way, :func:`missing_extra_message`).
"""

from __future__ import annotations

import importlib

#: top-level module -> the extra that installs it
EXTRA_OF = {"mujoco": "sim3d", "imageio": "sim3d", "imageio_ffmpeg": "sim3d",
            "dask": "sweep", "distributed": "sweep", "optuna": "sweep", "pyarrow": "sweep",
            "matplotlib": "plots", "evo": "plots", "tqdm": "plots", "osqp": "mpc",
            "rotorpy": "integrations"}


class MissingExtraError(ModuleNotFoundError):
    """An optional dependency is not installed; the message names the extra."""


def missing_extra_message(module: str, feature: str = "") -> str:
    top = module.split(".")[0]
    extra = EXTRA_OF.get(top, "all")
    what = f"{feature} needs" if feature else "this needs"
    return f"{what} '{top}', from the '{extra}' extra: pip install 'psta[{extra}]'"


def require(module: str, feature: str = ""):
    """Import ``module`` or raise :class:`MissingExtraError` with one line naming the extra."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise MissingExtraError(missing_extra_message(exc.name or module, feature)) from None
