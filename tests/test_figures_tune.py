"""The tune report: its trial history (figure and the trials in it), the best gains as the
TOML file is, and the exported TOML loading back exactly.

A study in memory, its trials told by hand (no cluster: the report only reads a study).
"""

import re
import tomllib
from types import SimpleNamespace

import pytest

optuna = pytest.importorskip("optuna")

from optuna.distributions import FloatDistribution  # noqa: E402
from optuna.trial import TrialState  # noqa: E402

from psta.sweep import tune  # noqa: E402

GAINS = {"scheme": "implicit", "position": {"K": 26.863754278918606, "B": [10.1, 10.2, 10.3]},
         "attitude": {"H": 0.12862499999999996}}


def test_best_gains_toml_loads_back_exactly():
    text = tune.gains_toml("psta", GAINS, "header line")
    assert tomllib.loads(text) == {"controllers": {"psta": GAINS}}
    assert text.startswith("# header line\n# as psta run options: --set ")


def _study():
    """Trials 0-4: values 5, 2, (failed on the cluster), 1000 (penalised), (driver stopped)."""
    study = optuna.create_study(direction="minimize")
    dist = {"position.K": FloatDistribution(1.0, 100.0)}
    for value, state, attrs in ((5.0, TrialState.COMPLETE, {}), (2.0, TrialState.COMPLETE, {}),
                                (None, TrialState.FAIL, {"error": "RuntimeError()"}),
                                (1000.0, TrialState.COMPLETE, {}),
                                (None, TrialState.FAIL, {})):
        trial = study.ask(dist)
        for k, v in attrs.items():
            trial.set_user_attr(k, v)
        if value is None:
            study.tell(trial, state=state)
        else:
            study.tell(trial, value, state=state)
    return study


def test_trial_history_keeps_complete_and_cluster_failures():
    assert tune.trial_history(_study()) == [(0, 5.0), (1, 2.0), (2, None), (3, 1000.0)]


def test_tune_report_has_the_history_and_the_toml_as_is(tmp_path):
    study = _study()
    spec = SimpleNamespace(name="t", controller="psta", samples=2,
                           objective={"penalty": 1000.0})
    best = tune.gains_toml("psta", GAINS, "best trial 1")
    (tmp_path / "best_gains.toml").write_text(best)
    report = {"study": "t", "storage": "memory", "controller": "psta",
              "trials": {"complete": 3, "fail": 2, "running": 0, "waiting": 0},
              "told_this_run": 5, "requeued_at_start": 0, "wall_s": 1.5, "trials_per_s": 3.3,
              "best": {"number": 1, "value": 2.0, "params": {"position.K": 26.863754278918606},
                       "gains": GAINS, "scenarios": []}}
    page = tune.write_tune_report(study, spec, tmp_path, report).read_text()
    # THEN the trial-history figure is written and embedded
    assert (tmp_path / "trials.png").stat().st_size > 10_000
    assert page.count("data:image/png;base64,") == 1
    # AND best_gains.toml is shown as it is: one line per line, nothing escaped but HTML
    shown = re.search(r"<h2>Best gains \(best_gains.toml\)</h2>\s*<pre>(.*?)</pre>", page, re.S)
    assert shown and tomllib.loads(shown.group(1).replace("&quot;", '"')) == tomllib.loads(best)
    assert "\\n" not in shown.group(1)
    # AND the best trial's row: its number, objective and parameter with 4 significant figures
    assert "<td>1</td><td>2</td><td>26.86</td>" in page
