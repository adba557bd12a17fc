"""Optional dependencies: which ``pip install 'psta[EXTRA]'`` brings a module.

``pip install psta`` gives the laws, the controllers and the rigid-body
simulator with NumPy, SciPy and JAX only; the rest comes in extras
(``pyproject.toml``).  A module or command whose extra is missing fails on
import, before it writes or names any folder, with one line naming every
missing module and the extras that bring them (:func:`require`,
:func:`require_all`, :func:`extra_imports`; the command line maps any other
missing module the same way, :func:`missing_extra_message`).
"""

from __future__ import annotations

import contextlib
import importlib

#: top-level module -> the extra that installs it
EXTRA_OF = {"mujoco": "sim3d", "imageio": "sim3d", "imageio_ffmpeg": "sim3d",
            "dask": "sweep", "distributed": "sweep", "optuna": "sweep", "pyarrow": "sweep",
            "matplotlib": "plots", "evo": "plots", "tqdm": "plots", "osqp": "mpc",
            "rotorpy": "integrations"}


class MissingExtraError(ModuleNotFoundError):
    """An optional dependency is not installed; the message names the extra."""


class BrokenDependencyError(ValueError):
    """An installed dependency fails on import (its own message: a setting it refuses, a
    library it cannot load)."""


def missing_extra_message(modules: str | list[str], feature: str = "") -> str:
    """One line: what ``feature`` needs and the ``pip install`` that brings it.

    ``modules`` are module names (dotted names are reduced to their top level);
    a module of no extra is attributed to ``all``.
    """
    tops = list(dict.fromkeys(m.split(".")[0] for m in (
        [modules] if isinstance(modules, str) else modules)))
    extras = list(dict.fromkeys(EXTRA_OF.get(t, "all") for t in tops))
    what = f"{feature} needs" if feature else "this needs"
    names = ", ".join(f"'{t}'" for t in tops)
    source = (f"the '{extras[0]}' extra" if len(extras) == 1 else
              "the extras " + ", ".join(f"'{e}'" for e in extras))
    return f"{what} {names}, from {source}: pip install 'psta[{','.join(extras)}]'"


def _optional(exc: ModuleNotFoundError) -> bool:
    return (exc.name or "").split(".")[0] in EXTRA_OF


def require(module: str, feature: str = ""):
    """Import ``module`` or raise :class:`MissingExtraError` with one line naming the extra
    (:class:`BrokenDependencyError` with the module's own message when it is installed but
    fails on import, e.g. MuJoCo refusing its ``MUJOCO_GL``)."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise MissingExtraError(missing_extra_message(exc.name or module, feature)) from None
    except (ImportError, OSError, RuntimeError) as exc:
        raise BrokenDependencyError(f"{feature or module}: 'import {module}' failed: "
                                    f"{exc}") from exc


def require_all(modules: tuple[str, ...], feature: str, find_only: bool = False) -> None:
    """Import every one of ``modules``; one :class:`MissingExtraError` names all the missing.

    A command calls it before it touches its output folder, so that a user
    learns every extra to install at once.  ``find_only``: look the top-level
    modules up without importing them (``importlib.util.find_spec``), for a
    command that imports some of them on some paths only.
    """
    import importlib.util

    missing = []
    for module in modules:
        if find_only:
            if importlib.util.find_spec(module) is None:
                missing.append(module)
            continue
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if not _optional(exc):
                raise
            missing.append(exc.name)
    if missing:
        raise MissingExtraError(missing_extra_message(missing, feature))


@contextlib.contextmanager
def extra_imports(feature: str):
    """Module-level imports of optional modules: a missing one raises
    :class:`MissingExtraError` naming ``feature`` and its extra (any other
    ``ModuleNotFoundError`` propagates unchanged)::

        with extra_imports("psta.analysis.figures"):
            import matplotlib.pyplot as plt
    """
    try:
        yield
    except MissingExtraError:
        raise
    except ModuleNotFoundError as exc:
        if not _optional(exc):
            raise
        raise MissingExtraError(missing_extra_message(exc.name, feature)) from None
