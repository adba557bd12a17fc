"""Gain tuning with Optuna, trials evaluated as batched rollouts on the Dask cluster.

Objective of a trial (minimised).  For scenario ``s`` (weight ``w_s``) and
its ``samples`` sampled disturbances ``i`` (the same for every trial, drawn
from ``(seed, s, i)``), one rollout each with the trial's gains:

.. math::

    c_{s,i} = \\begin{cases}
        w_p \\, \\mathrm{RMSE}_{s,i} + w_{tv} \\, \\mathrm{TV}_{M,s,i}
            & \\text{status ok} \\\\
        P & \\text{failed or diverged}
    \\end{cases}, \\qquad
    J = \\frac{\\sum_s w_s \\, \\mathrm{mean}_i \\, c_{s,i}}{\\sum_s w_s}

with ``RMSE`` the position RMSE over the scenario's metrics window (m),
``TV_M`` the total variation of the commanded moment per second (N m/s,
``tv_moment_Nm_per_s``), ``w_p = position_rmse_weight`` (1/m), ``w_tv =
moment_tv_weight`` (s/(N m)) and ``P = penalty``: a failed run (an
exception) or any flight status but ``ok`` (diverged: non-finite, or window
max ``|p - p_d|`` above ``diverged_error_m``; lost-track beyond the scenario's
``tracking_bound_m``; tilt-exceeded; flipped) costs ``P``, a large finite number, so such trials
rank last but stay in the study (Optuna's sampler learns from them).

Driver (:func:`run_tune`): ask-and-tell, ``parallel`` trials at a time.  In its own
process (:func:`psta.sweep.engine.in_driver`) it asks a generation of ``parallel``
trials, evaluates them together, the trials' rollouts one batch per scenario
(:func:`psta.sweep.worker.evaluate_trials`), and tells them; on a cluster (the one
the sweeps use; by default an embedded one when rollouts compile a program each) it
keeps ``parallel`` trials in flight, each a Dask task
(:func:`psta.sweep.worker.evaluate_trial`), and tells each result as it arrives.
``trials`` is the number of COMPLETE trials the study should reach, so a restarted tuning
continues where it stopped: the study lives in ``sqlite:///OUT/study.db``
(or any Optuna storage URL, e.g. a PostgreSQL server shared by several
drivers).  Trials in flight when a driver stops are marked FAIL and their
parameters queued again (also on restart, for trials left RUNNING by a
dead driver process of this host).  After every improvement the best gains
are written to ``OUT/best_gains.toml`` as ``[controllers.NAME]`` tables
(a scenario file accepts them as they are; the header lists the same as
``psta run --set`` options).
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import time
import uuid
from pathlib import Path

from psta._extras import require_all
from psta.outdir import owned_folder

#: the optional modules a tuning imports (the study, the Dask engine of the sweeps with its
#: Parquet writer, the progress bar, the plot); checked first, so that one line names every
#: missing extra before any folder is named (found, not imported: the Dask client only on a
#: cluster)
TUNE_MODULES = ("optuna", "distributed", "pyarrow", "tqdm", "matplotlib")
require_all(TUNE_MODULES, "psta tune", find_only=True)

from psta._jax import enable_compilation_cache  # noqa: E402
from psta.analysis.html import summary_report  # noqa: E402
from psta.analysis.toml_out import toml_document, toml_value  # noqa: E402
from psta.atomic import write_json, write_text  # noqa: E402
from psta.core.errors import ValidationError  # noqa: E402
from psta.schema import merge  # noqa: E402
from psta.sweep.engine import (  # noqa: E402
    _client_or,
    check_scheduler,
    chosen_backend,
    driver_threads,
    in_driver,
    jax_cache_dir,
)
from psta.sweep.spec import TuneSpec, nested  # noqa: E402
from psta.sweep.summary import paths_line  # noqa: E402
from psta.sweep.worker import (  # noqa: E402
    compiled_per_sample,
    evaluate_trial,
    evaluate_trials,
)

DIGEST_ATTR = "psta_digest"


def distributions(spec: TuneSpec) -> dict:
    """Optuna distributions of the spec's ``[search]`` space (gain path -> distribution)."""
    from optuna.distributions import (
        CategoricalDistribution,
        FloatDistribution,
        IntDistribution,
    )

    out = {}
    for path, d in spec.search.items():
        if "choices" in d:
            out[path] = CategoricalDistribution(d["choices"])
        elif d["int"]:
            out[path] = IntDistribution(d["low"], d["high"], log=d["log"], step=d["step"] or 1)
        else:
            out[path] = FloatDistribution(d["low"], d["high"], log=d["log"], step=d["step"])
    return out


def trial_gains(spec: TuneSpec, params: dict) -> dict:
    """The fixed ``[gains]`` of the spec with a trial's values (nested gain dict)."""
    gains = dict(spec.gains)
    for path, val in params.items():
        gains = merge(gains, nested(path, val))
    return gains


def _leaves(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def gains_toml(controller: str, gains: dict, header: str = "") -> str:
    """A ``[controllers.NAME]`` TOML fragment of ``gains`` (scenario-file form)."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    sets = " ".join(f"--set controllers.{controller}.{p}={toml_value(v)}"
                    for p, v in _leaves(gains))
    lines += [f"# as psta run options: {sets}", ""]
    return "\n".join(lines) + "\n" + toml_document(gains, f"controllers.{controller}")


def export_best(study, spec: TuneSpec, out) -> Path | None:
    """Write ``OUT/best_gains.toml`` from the study's best trial (None without one)."""
    try:
        best = study.best_trial
    except ValueError:
        return None
    n = len(study.trials)
    header = (f"psta tune: study '{spec.name}', best trial {best.number} of {n}, "
              f"objective {best.value:.6g}\n(weighted position RMSE and moment total "
              "variation, failed or diverged runs penalised; see psta.sweep.tune)")
    path = Path(out) / "best_gains.toml"
    write_text(path, gains_toml(spec.controller, trial_gains(spec, best.params), header))
    return path


def study_db(path: Path):
    """The Optuna storage of the default study file ``path`` (``OUT/study.db``).

    SQLite in write-ahead-log mode with ``synchronous = NORMAL``: a commit (several per
    trial) appends to the log without waiting for the disk, where the default rollback
    journal waits for several ``fsync`` calls.  A finished commit survives the driver's
    crash or kill; only the operating system's crash may lose the last ones (the trials
    are then asked again), never the database.  The folder has one driver at a time
    (:func:`psta.outdir.owned_folder`), and other processes may read the study while
    it runs.
    """
    import sqlite3

    import optuna

    def connect():
        conn = sqlite3.connect(str(path), check_same_thread=False)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")
        return conn

    try:
        return optuna.storages.RDBStorage(f"sqlite:///{path}",
                                          engine_kwargs={"creator": connect})
    except Exception as exc:
        raise ValueError(f"--out: cannot open the study file {path} "
                         f"({exc.__class__.__name__}: {exc})") from exc


def _open_study(spec: TuneSpec, storage):
    """The study of ``spec`` in ``storage`` (an Optuna storage URL, or a storage such as
    :func:`study_db`'s), created when missing; ``ValueError`` when it cannot be opened or
    was made from another spec."""
    import optuna

    sampler = (optuna.samplers.RandomSampler(seed=spec.seed) if spec.sampler == "random" else
               optuna.samplers.TPESampler(seed=spec.seed, n_startup_trials=spec.startup_trials,
                                          constant_liar=True))
    try:
        study = optuna.create_study(study_name=spec.name, storage=storage, sampler=sampler,
                                    direction="minimize", load_if_exists=True)
    except Exception as exc:
        raise ValueError(f"--storage {getattr(storage, 'url', storage)!r}: cannot open the "
                         f"study ({exc.__class__.__name__}: {exc})") from exc
    known = study.user_attrs.get(DIGEST_ATTR)
    if known is None:
        study.set_user_attr(DIGEST_ATTR, spec.digest)
    elif known != spec.digest:
        raise ValueError(f"study '{spec.name}' in {getattr(storage, 'url', storage)} was "
                         "made from another spec "
                         f"(digest {known[:12]} != {spec.digest[:12]}); allowed: the same "
                         "spec, another name or another --storage")
    return study


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _requeue(study, number: int, params: dict, reason: str) -> None:
    """Mark trial ``number`` FAIL and queue its parameters again."""
    from optuna.trial import TrialState

    study.tell(number, state=TrialState.FAIL, skip_if_finished=True)
    study.enqueue_trial(dict(params), user_attrs={"requeued_from": number,
                                                  "requeue_reason": reason})


def recover_stale(study) -> int:
    """Requeue trials left RUNNING by a dead driver process of this host; their count."""
    from optuna.trial import TrialState

    host = socket.gethostname()
    n = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        driver = t.user_attrs.get("driver", "")
        h, _, pid = driver.rpartition(":")
        if h == host and pid.isdigit() and not _alive(int(pid)):
            _requeue(study, t.number, t.params, "driver died")
            n += 1
    return n


def run_tune(spec: TuneSpec, out, *, scheduler: str | None = None, workers: int | None = None,
             storage: str | None = None, trials: int | None = None, progress: bool = True,
             client=None, jax_cache: str | None = None, on_trial=None,
             backend: str | None = None) -> dict:
    """Tune the spec's controller until the study holds ``trials`` COMPLETE trials.

    Parameters
    ----------
    spec : TuneSpec
        The validated spec (:func:`psta.sweep.spec.load_tune_spec`).
    out : path
        Output directory (``study.db``, ``best_gains.toml``, ``tune.json``).
    scheduler, workers, client
        The cluster (:func:`psta.sweep.engine.dask_client`); none of the three: the
        driver process (:func:`psta.sweep.engine.in_driver`).
    storage : str, optional
        Optuna storage URL (default ``sqlite:///OUT/study.db``).
    trials : int, optional
        COMPLETE trials to reach (default: the spec's ``trials``).
    progress : bool
        Progress bar on stderr.
    jax_cache : str, optional
        Persistent compilation cache of the workers; in the driver process, its cache
        unless it has one.
    on_trial : callable, optional
        ``on_trial(frozen_trial)`` after each trial is told.
    backend : {"auto", "native", "xla"}, optional
        Loop of the trials' batches (default: the spec's ``backend``;
        :func:`psta.sim.batch.batch_rollout`).

    Returns
    -------
    dict
        The report also written to ``OUT/tune.json``: trial counts, the best
        trial, wall time and throughput of this run, the ``backend`` asked
        for, the rollouts of this run per loop path (``paths``) and why
        batches ran XLA's program instead of the native loop (``fallbacks``).
    """
    import optuna

    optuna.logging.set_verbosity(logging.WARNING)
    check_scheduler(scheduler)
    backend = chosen_backend(spec.backend, backend)
    target = spec.trials if trials is None else int(trials)
    if target < 1:
        raise ValidationError("command line", "--trials", trials, "an integer >= 1")
    folder = owned_folder(out, "tune")
    own = None
    try:
        own = None if storage else study_db((folder.path / "study.db").resolve())
        return _tune(spec, folder.path, scheduler, workers, storage or own, target, progress,
                     client, jax_cache, on_trial, backend)
    finally:
        if own is not None:
            own.engine.dispose()  # closed: SQLite folds its write-ahead log into study.db
        folder.close()


def _tune(spec, out: Path, scheduler, workers, storage, target, progress, client, jax_cache,
          on_trial, backend) -> dict:
    from optuna.trial import TrialState
    from tqdm import tqdm

    study = _open_study(spec, storage)
    storage = getattr(storage, "url", storage)  # the report's
    requeued = recover_stale(study)
    dists = distributions(spec)
    cache = jax_cache_dir() if jax_cache is None else jax_cache
    driver = f"{socket.gethostname()}:{os.getpid()}"

    def complete() -> int:
        return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

    def ask():
        trial = study.ask(dists)
        trial.set_user_attr("driver", driver)
        return trial

    told = failed = 0
    paths: dict = {}
    fallbacks: set = set()
    t0 = time.perf_counter()
    start = complete()
    bar = tqdm(total=target, initial=min(start, target), unit="trial", desc=spec.name,
               disable=not progress, leave=False)
    best_value = None
    try:
        with _trial_results(spec, study, ask, complete, target, scheduler, workers, client,
                            cache, backend) as results:
            for trial, res, error in results:
                if error is None:
                    for p, n in res.get("paths", {}).items():
                        paths[p] = paths.get(p, 0) + n
                    fallbacks.update(res.get("fallbacks", ()))
                    for k in ("scenarios", "worker", "wall_s"):
                        trial.set_user_attr(k, res[k])
                    frozen = study.tell(trial, res["value"])
                    bar.update(1)
                else:
                    trial.set_user_attr("error", repr(error)[:500])
                    frozen = study.tell(trial, state=TrialState.FAIL)
                    failed += 1
                    if failed > target:
                        raise RuntimeError(f"tune: {failed} trials failed; last: "
                                           f"{error!r}")
                told += 1
                if frozen.state == TrialState.COMPLETE and (
                        best_value is None or frozen.value < best_value):
                    best_value = frozen.value
                    export_best(study, spec, out)
                if on_trial is not None:
                    on_trial(frozen)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    export_best(study, spec, out)
    report = _report(study, spec, storage, wall, told, requeued)
    report.update(backend=backend, paths=paths, fallbacks=sorted(fallbacks))
    write_json(out / "tune.json", report)
    write_tune_report(study, spec, out, report)
    return report


@contextlib.contextmanager
def _trial_results(spec: TuneSpec, study, ask, complete, target: int, scheduler, workers,
                   client, cache: str, backend: str):
    """An iterator of ``(trial, result, error)`` (:func:`psta.sweep.worker.evaluate_trials`;
    ``error`` the exception of a trial that failed, else None) until the study holds
    ``target`` COMPLETE trials, ``parallel`` trials asked (``ask()``) at a time.

    In the driver process (:func:`psta.sweep.engine.in_driver`) each generation of
    ``parallel`` trials is one evaluation, the trials' rollouts one batch per scenario;
    on a cluster each trial is a Dask task, a new one asked as each result arrives.  On
    the way out every trial asked but not yet yielded is marked FAIL and queued again
    (its Dask task cancelled).
    """
    in_flight: dict = {}  # a Dask future, or a trial number in the driver -> the trial

    def room(parallel: int) -> int:
        return min(parallel - len(in_flight), target - complete() - len(in_flight))

    def in_process():
        enable_compilation_cache(cache)  # unless this process has its cache already
        parallel = spec.parallel or max(2, int(os.cpu_count() or 1))
        threads = driver_threads(backend)
        while (n := room(parallel)) > 0:
            trials = [ask() for _ in range(n)]
            in_flight.update((t.number, t) for t in trials)
            try:
                results = [(r, None) for r in evaluate_trials(
                    spec.plan, [dict(t.params) for t in trials], None, backend, threads,
                    pad_to=parallel)]
            except Exception as exc:  # as a Dask task that raised: each trial FAIL
                results = [(None, exc)] * n
            for t, (res, error) in zip(trials, results, strict=True):
                del in_flight[t.number]
                yield t, res, error

    def on_cluster(cl):
        from distributed import wait

        parallel = spec.parallel or max(2, sum(cl.nthreads().values()))
        run_id = uuid.uuid4().hex[:8]
        while True:
            for _ in range(max(room(parallel), 0)):
                trial = ask()
                fut = cl.submit(evaluate_trial, spec.plan, dict(trial.params), cache, backend,
                                pure=False, retries=1,
                                key=f"psta-tune-{run_id}-{trial.number:06d}")
                in_flight[fut] = trial
            if not in_flight:
                return
            for fut in wait(list(in_flight), return_when="FIRST_COMPLETED").done:
                trial = in_flight.pop(fut)
                if fut.status == "finished":
                    yield trial, fut.result(), None
                else:
                    yield trial, None, fut.exception()

    plan = spec.plan
    per_sample = any(compiled_per_sample(e["scenario"], [plan["controller"]], e["parameters"],
                                         plan["gains"]) for e in plan["scenarios"])
    try:
        if in_driver(scheduler, workers, client, per_sample):
            yield in_process()
        else:
            with _client_or(client, scheduler, workers) as cl:
                try:
                    yield on_cluster(cl)
                finally:
                    for fut in in_flight:
                        fut.cancel()
    finally:
        for trial in in_flight.values():
            _requeue(study, trial.number, trial.params, "driver stopped")


def trial_history(study) -> list[tuple[int, float | None]]:
    """``(trial number, objective)`` of every COMPLETE trial and ``(number, None)`` of every
    trial that failed on the cluster (trials requeued by a stopped driver are left out)."""
    from optuna.trial import TrialState

    out = []
    for t in study.get_trials(deepcopy=False):
        if t.state == TrialState.COMPLETE:
            out.append((t.number, float(t.value)))
        elif t.state == TrialState.FAIL and "error" in t.user_attrs:
            out.append((t.number, None))
    return out


def history_figure(history: list[tuple[int, float | None]], path, penalty: float,
                   title: str = "") -> None:
    """The objective of every trial against its number, the best so far as a step line and
    the penalty as a dashed line; failed trials (no objective) shown apart, along the top.
    Log scale when the objectives span more than a factor of 100."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.ticker import MaxNLocator

    from psta.analysis.figures import plain_log_y
    from psta.atomic import atomic_path

    done = np.array([(n, v) for n, v in history if v is not None], float).reshape(-1, 2)
    failed = [n for n, v in history if v is None]
    fig, ax = plt.subplots(figsize=(8, 4.2))
    if done.size:
        order = np.argsort(done[:, 0])
        n, v = done[order, 0], done[order, 1]
        ax.plot(n, v, "o", ms=4, color="tab:blue", label="trial objective")
        ax.step(n, np.minimum.accumulate(v), where="post", color="tab:red", lw=1.4,
                label="best so far")
        positive = v[v > 0]
        if positive.size and positive.max() / positive.min() > 100:
            plain_log_y(ax)
        if v.max() >= 0.5 * penalty:
            ax.axhline(penalty, color="0.4", ls="--", lw=1.0,
                       label=f"penalty {penalty:g}: a trial whose every rollout failed or diverged")
    if failed:
        ax.plot(failed, np.ones(len(failed)), "x", color="tab:gray", ms=6,
                transform=ax.get_xaxis_transform(), clip_on=False,
                label=f"failed on the cluster ({len(failed)}, no objective)")
    ax.set(xlabel="trial number", ylabel="objective J (minimised)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "Trial history", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _summary_markdown(report: dict) -> str:
    t = report["trials"]
    lines = ["| complete | failed | running | waiting | told this run | wall [s] |",
             "|---:|---:|---:|---:|---:|---:|",
             f"| {t['complete']} | {t['fail']} | {t['running']} | {t['waiting']} | "
             f"{report['told_this_run']} | {report['wall_s']:.4g} |"]
    best = report.get("best")
    if best:
        params = list(best["params"])
        lines += ["", "| best trial | objective | " + " | ".join(params) + " |",
                  "|---:|---:|" + "---:|" * len(params),
                  f"| {best['number']} | {best['value']:.4g} | "
                  + " | ".join(f"{best['params'][p]:.4g}" if isinstance(best["params"][p], float)
                               else str(best["params"][p]) for p in params) + " |"]
        for s in best.get("scenarios") or []:
            rmse = s.get("pos_rmse_m")
            lines.append(f"Best trial on {s['label']}: cost {s['cost']:.4g}, "
                         f"mean position RMSE {'-' if rmse is None else f'{rmse * 1e3:.4g} mm'}"
                         f", failed {s['failed']}, diverged {s['diverged']}")
    else:
        lines += ["", "No complete trial yet."]
    if report.get("paths") is not None:
        lines += ["", paths_line(report)]
    return "\n".join(lines) + "\n"


def write_tune_report(study, spec: TuneSpec, out, report: dict) -> Path:
    """``OUT/trials.png`` (:func:`history_figure`) and ``OUT/report.html``: the trial counts,
    the best trial, the trial history and ``best_gains.toml`` as it is."""
    out = Path(out)
    history_figure(trial_history(study), out / "trials.png", spec.objective["penalty"],
                   f"psta tune {spec.name}: {spec.controller}, {spec.samples} samples per "
                   "scenario")
    best = out / "best_gains.toml"
    study_fields = {k: v for k, v in report.items()
                    if k not in ("best", "trials", "told_this_run", "wall_s")}
    return summary_report(out, f"psta tune: {spec.name}", _summary_markdown(report),
                          {"Best gains (best_gains.toml)":
                           best.read_text() if best.exists() else "no complete trial",
                           "Study": study_fields})


def _report(study, spec: TuneSpec, storage: str, wall: float, told: int, requeued: int) -> dict:
    from optuna.trial import TrialState

    states = {s.name.lower(): len(study.get_trials(deepcopy=False, states=(s,)))
              for s in (TrialState.COMPLETE, TrialState.FAIL, TrialState.RUNNING,
                        TrialState.WAITING)}
    report = {"study": spec.name, "storage": storage, "controller": spec.controller,
              "trials": states, "told_this_run": told, "requeued_at_start": requeued,
              "wall_s": wall, "trials_per_s": told / wall if wall > 0 else None}
    with contextlib.suppress(ValueError):
        best = study.best_trial
        report["best"] = {"number": best.number, "value": best.value, "params": best.params,
                          "gains": trial_gains(spec, best.params),
                          "scenarios": best.user_attrs.get("scenarios")}
    return report
