"""Missing optional dependencies are named with their extra, on import and on the command line.

Absence is simulated in a fresh interpreter with ``sys.modules[name] = None``
(Python then refuses the import as it would for a module that is not
installed); nothing is uninstalled.
"""

import subprocess
import sys
import textwrap

import pytest

from psta._extras import MissingExtraError, extra_imports, missing_extra_message, require_all

ROOT_SPEC = """
name = "no-dask"
scenario = "paper-circle"
overrides = ["duration_s=2", "metrics_window_s=[1, 2]"]
controllers = ["psta"]
samples = 2
seed = 1
"""

TUNE_SPEC = """
name = "no-optuna"
controller = "psta"
trials = 2
samples = 1

[[scenarios]]
source = "paper-circle"
overrides = ["duration_s=2", "metrics_window_s=[1, 2]"]

[search]
"position.K" = { low = 15.0, high = 40.0 }
"""


def _without(modules, code, cwd=None):
    """Run ``code`` in a fresh interpreter in which ``modules`` cannot be imported."""
    prelude = "import sys\n" + "".join(f"sys.modules[{m!r}] = None\n" for m in modules)
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=180, cwd=cwd)


def _cli_without(modules, argv, cwd):
    return _without(modules, f"from psta.cli import main\nsys.exit(main({argv!r}))", cwd)


def test_message_names_every_module_and_each_extra_once():
    # GIVEN modules of two extras, one given twice and one as a submodule
    msg = missing_extra_message(["distributed", "matplotlib.pyplot", "pyarrow", "distributed"],
                                "psta sweep")
    # THEN one line: each top-level module once, both extras in one pip command
    assert msg == ("psta sweep needs 'distributed', 'matplotlib', 'pyarrow', from the extras "
                   "'sweep', 'plots': pip install 'psta[sweep,plots]'")
    assert missing_extra_message("osqp") == \
        "this needs 'osqp', from the 'mpc' extra: pip install 'psta[mpc]'"


def test_extra_imports_leaves_other_missing_modules_alone():
    # a module that no extra brings is a bug or a broken install, not a missing extra
    with pytest.raises(ModuleNotFoundError) as info, extra_imports("x"):
        import psta_no_such_module  # noqa: F401
    assert not isinstance(info.value, MissingExtraError)
    with pytest.raises(ModuleNotFoundError) as info:
        require_all(("json", "psta_no_such_module"), "x")
    assert not isinstance(info.value, MissingExtraError)


def _one_line_error(res, *needles):
    assert res.returncode == 2, (res.stdout, res.stderr[-3000:])
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr[-3000:]
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_sweep_without_dask_names_the_extra_and_no_folder(tmp_path):
    # GIVEN a valid sweep spec and no Dask
    (tmp_path / "spec.toml").write_text(ROOT_SPEC)
    # WHEN psta sweep runs
    res = _cli_without(["distributed", "dask"], ["sweep", "spec.toml", "--out", "res"],
                       tmp_path)
    # THEN exit 2, one line naming the module and `psta[sweep]`, no folder mentioned or made
    line = _one_line_error(res, "psta sweep", "'distributed'", "pip install 'psta[sweep]'")
    assert "res" not in line.replace("pip install", "") and "--resume" not in line
    assert not (tmp_path / "res").exists()


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_sweep_without_dask_and_matplotlib_names_both_extras(tmp_path):
    (tmp_path / "spec.toml").write_text(ROOT_SPEC)
    res = _cli_without(["distributed", "matplotlib"], ["sweep", "spec.toml", "--out", "res"],
                       tmp_path)
    _one_line_error(res, "'distributed'", "'matplotlib'", "pip install 'psta[sweep,plots]'")
    assert not (tmp_path / "res").exists()


@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_tune_without_optuna_names_the_extra(tmp_path):
    (tmp_path / "tune.toml").write_text(TUNE_SPEC)
    res = _cli_without(["optuna"], ["tune", "tune.toml", "--out", "res"], tmp_path)
    _one_line_error(res, "psta tune", "'optuna'", "pip install 'psta[sweep]'")
    assert not (tmp_path / "res").exists()


@pytest.mark.parametrize(("module", "missing", "needles"), [
    ("psta.integrations.mujoco", "mujoco", ("psta.integrations.mujoco", "psta[sim3d]")),
    ("psta.vehicles.render", "mujoco", ("rendering", "psta[sim3d]")),
    ("psta.analysis.figures", "matplotlib", ("figures", "psta[plots]")),
    ("psta.analysis.runs", "evo", ("psta run", "psta[plots]")),
    ("psta.sweep.engine", "pyarrow", ("psta sweep", "psta[sweep]")),
    ("psta.sweep.tune", "optuna", ("psta tune", "psta[sweep]")),
])
@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_import_without_the_extra_says_which(module, missing, needles):
    # WHEN a psta module that needs an optional dependency is imported without it
    res = _without([missing], f"""
        from psta._extras import MissingExtraError
        try:
            import {module}
        except MissingExtraError as exc:
            print(exc)
        else:
            print("imported")
        """)
    # THEN a MissingExtraError names the feature, the module and the pip command
    assert res.returncode == 0, res.stderr[-3000:]
    msg = res.stdout.strip()
    assert f"'{missing}'" in msg, msg
    for needle in needles:
        assert needle in msg, msg


def test_an_installed_module_failing_on_import_is_one_clear_error(tmp_path, monkeypatch):
    """GIVEN an installed module that refuses to import (as MuJoCo refuses a ``MUJOCO_GL`` it
    does not know) WHEN psta requires it THEN a BrokenDependencyError (a ValueError: the
    command line's one line) names the feature, the module and the module's own reason."""
    from psta._extras import BrokenDependencyError, require

    (tmp_path / "psta_test_refusing.py").write_text(
        "raise RuntimeError('invalid value for environment variable MUJOCO_GL: bogus')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(BrokenDependencyError) as err:
        require("psta_test_refusing", "the MuJoCo manipulator")
    assert isinstance(err.value, ValueError)
    assert str(err.value) == ("the MuJoCo manipulator: 'import psta_test_refusing' failed: "
                              "invalid value for environment variable MUJOCO_GL: bogus")
