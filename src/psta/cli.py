"""The ``psta`` command line.

``psta list``                                   scenarios and controllers
``psta run SCENARIO [--controller NAME]... [--set key=value]... --out DIR``
``psta demo [--out results]``                    the paper's experiments (the main job)
``psta bench speed [--json FILE] [--threads N] [--backend xla|native]``  rollout and batch speed
``psta sweep SPEC.toml --out DIR [--scheduler URL] [--resume] [--workers N] [--backend B]``
    Monte Carlo (in this process unless ``--scheduler`` or ``--workers`` names a Dask cluster)
``psta tune SPEC.toml --out DIR [--scheduler URL] [--storage URL] [--trials N] [--backend B]``
    gain tuning

Exit codes: 0 success, 2 bad input (the message names the field, the value
and what is allowed), 1 any other failure.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import threading
from pathlib import Path

from psta.core.errors import ValidationError, closest  # no JAX: start-up stays light

DEFAULT_CONTROLLERS = ("psta", "smc")


def _list(args) -> int:
    """Scenarios and controllers from their files and :mod:`psta.controllers.catalog` (no JAX)."""
    from psta.controllers.catalog import CONTROLLERS
    from psta.scenarios.sources import builtin_names, read_source

    print("scenarios:")
    for name in builtin_names():
        print(f"  {name:28s} {read_source(name)[0].get('description', '')}")
    print("controllers:")
    for name in sorted(CONTROLLERS):
        print(f"  {name:28s} {CONTROLLERS[name]}")
    return 0


def _render(scenario, logs, out: Path) -> None:
    """MP4 and PNG still of each controller's flight (manipulator scenarios)."""
    from psta.experiments.plants import make_plant
    from psta.vehicles.render import render_run

    plant, _ = make_plant(scenario)
    for name, log in logs.items():
        render_run(plant, log.t, log.p, log.R, video_path=out / name / "flight.mp4",
                   still_path=out / name / "still.png",
                   still_time=scenario.config["manipulator"]["start_s"] + 1.5)


#: the signals a command stops at like Ctrl-C, and how its one line names them
STOP_SIGNALS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated (SIGTERM)",
                signal.SIGHUP: "stopped (SIGHUP)"}
BACKEND_CHOICES = ("auto", "native", "xla")  #: = psta.sim.batch.BACKENDS (no JAX to parse)
OUT_COMMANDS = ("run", "demo", "sweep", "tune")  #: commands whose --out is a folder of their kind
NO_JAX_COMMANDS = ("list",)  #: commands that answer from files and tables, without JAX


def _stop_now(signum, frame) -> None:  # pragma: no cover - exercised by subprocess tests
    """``run``/``demo`` at a stop signal: drop unfinished results, one line, exit 128 + signum.

    ``os._exit`` rather than an exception: a ``KeyboardInterrupt`` raised inside
    a JAX call or an XLA compilation does not unwind cleanly (measured: the
    process then died with SIGSEGV at shutdown).  Results folders are swapped in
    only at the very end with these signals held (:mod:`psta.outdir`), so the
    previous results are as they were.
    """
    from psta.outdir import close_active

    close_active()
    out, done = getattr(_stop_now, "out", None), getattr(_stop_now, "finished", [])
    kept = f"; {out}: earlier results are as they were" if out else ""
    if out and done:  # a demo's sections already swapped in
        kept += f" but for {', '.join(done)} (finished, replaced)"
    os.write(2, f"\npsta: {STOP_SIGNALS[signum]}{kept}\n".encode())  # a line of its own
    os._exit(128 + signum)


class Stopped(KeyboardInterrupt):
    """A stop signal in ``sweep``/``tune``: unwinds like Ctrl-C, remembers the signal."""

    def __init__(self, signum: int):
        super().__init__(STOP_SIGNALS[signum])
        self.signum = signum


def _raise_stop(signum, frame) -> None:
    _raise_stop.pending = signum  # for _stop_pending
    raise Stopped(signum)


def _stop_pending(*_args) -> None:
    """Raise :class:`Stopped` for a stop signal already received, at a sweep's chunk or a
    tuning's trial boundary: Python ignores an exception raised in a garbage collector's
    callback (JAX runs one), so the signal's first :class:`Stopped` may have been lost."""
    signum = getattr(_raise_stop, "pending", None)
    if signum is not None:
        raise Stopped(signum)


def _unraisable(hook) -> None:
    """``sys.unraisablehook``: a :class:`Stopped` raised where Python ignores exceptions (a
    garbage collector's or weak reference's callback) is silent, :func:`_stop_pending`
    raising it again; anything else to the hook it replaced."""
    if not isinstance(hook.exc_value, Stopped):
        _unraisable.previous(hook)


def _install_stop_handlers(command: str) -> None:
    _raise_stop.pending = None
    if threading.current_thread() is not threading.main_thread():
        return
    if command in ("sweep", "tune") and sys.unraisablehook is not _unraisable:
        _unraisable.previous = sys.unraisablehook
        sys.unraisablehook = _unraisable
    handler = _stop_now if command in ("run", "demo") else _raise_stop
    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)


def _check_controllers(controllers) -> list[str]:
    from psta.controllers.base import controller_names

    names = list(controllers or DEFAULT_CONTROLLERS)
    known = controller_names()
    for n in names:
        if n not in known:
            raise ValidationError("command line", "--controller", n,
                                  f"a registered controller, one of {known}", closest(n, known))
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValidationError("command line", "--controller", repeated[0],
                              "each controller once (this one is given more than once)")
    return names


def _run_one(source: str, controllers, overrides, out, quiet: bool = False,
             render: bool = False, force: bool = False) -> dict:
    """Run ``source`` with ``controllers`` into the results folder ``out`` (a path or a
    :class:`psta.outdir.OutFolder` already held)."""
    from psta.outdir import OutFolder, results_folder

    folder = out if isinstance(out, OutFolder) else OutFolder(out, "run")
    with results_folder(folder) as work:
        from psta.analysis.report import write_outputs
        from psta.analysis.runs import run_controllers
        from psta.scenarios.loader import load_scenario

        names = _check_controllers(controllers)
        if render:
            from psta._extras import require_all

            # found, not imported: psta.vehicles.render chooses MuJoCo's OpenGL back end
            # before mujoco is first imported
            require_all(("mujoco", "imageio", "imageio_ffmpeg"), "psta run --render",
                        find_only=True)
        scenario = load_scenario(source, overrides, force=force)
        if render and scenario.config["plant"] != "manipulator":
            raise ValidationError("command line", "--render", scenario.config["plant"],
                                  "a scenario with plant = 'manipulator' (the only one with a "
                                  "3D model)")
        if render:  # before any flight: a video that cannot be made is known at once
            from psta.vehicles.render import check_offscreen

            check_offscreen()
        logs, metrics = run_controllers(scenario, names, show_progress=not quiet, out=work)
        write_outputs(scenario, logs, metrics, work)
        if render:
            _render(scenario, logs, work)
            from psta.analysis.html import run_report

            run_report(work, scenario.config, json.loads((work / "metrics.json").read_text()))
    if not quiet:
        for n, m in metrics.items():
            if m["status"] == "diverged":
                print(f"{scenario.name:24s} {n:10s} diverged at t = {m['stopped_at_s']} s: "
                      f"{m['reason']}")
                continue
            why = f"   ({m['reason']})" if m["reason"] else ""
            tilt = (f"tilt_max {m['run_tilt_max_deg']:.0f} deg (whole run)"
                    if m["status"] in ("tilt-exceeded", "flipped")
                    else f"tilt_max {m['tilt_max_deg']:.0f} deg")  # the one the status is about
            print(f"{scenario.name:24s} {n:10s} {m['status']:13s} pos_rmse "
                  f"{m['pos_rmse_m'] * 1e3:8.1f} mm   pos_max {m['pos_max_m'] * 1e3:8.1f} mm   "
                  f"tv_moment {m['tv_moment_Nm_per_s']:.3f} N m/s   {tilt}"
                  + (f"   held {m['held_steps']} steps" if m["held_steps"] else "") + why)
        print(_flights_line(scenario.config["duration_s"], metrics))
        print(f"wrote {folder.label}")
    return metrics


#: how ``psta run`` names the loop paths of :func:`psta.sim.runner.loop_path`
LOOP_NAMES = {"native": "native MuJoCo loop", "host-split": "host split loop",
              "fused": "fused scan", "python": "Python loop"}


def _flights_line(duration_s: float, metrics: dict) -> str:
    """``loop: NAME PATH (PROGRAM) WALL s, FACTORx real time; ...``: each flight's loop
    path, how its compiled program was got (:mod:`psta.sim.programs`), its wall time and
    real-time factor (simulated time over wall time; up to the stop for a diverged run)."""
    parts = []
    for name, m in metrics.items():
        loop = m.get("loop", {})
        how = f" ({loop['program']})" if loop.get("program") else ""
        flown = m["stopped_at_s"] if m.get("stopped_at_s") is not None else duration_s
        parts.append(f"{name} {LOOP_NAMES.get(loop.get('path'), loop.get('path'))}{how} "
                     f"{m['wall_s']:.2f} s, {flown / m['wall_s']:.1f}x real time")
    return "loop: " + "; ".join(parts)


def _run(args) -> int:
    metrics = _run_one(args.scenario, args.controller, args.set, args.out,
                       render=args.render, force=args.force)
    bad = {n: m["status"] for n, m in metrics.items() if m["status"] != "ok"}
    if args.strict and bad:
        print(f"psta: --strict: not ok: {bad}", file=sys.stderr)
        return 1
    return 0


def _demo(args) -> int:
    from psta.outdir import OutFolder, close_active, owned_folder, results_folder

    container = owned_folder(args.out, "demo")  # every folder checked before any work
    try:
        out = container.path
        laws = OutFolder(out / "laws", "laws")
        runs = {scenario: OutFolder(out / scenario, "run") for scenario in DEMO_RUNS}
        from psta.analysis.law_study import chattering_markdown, chattering_table, law_demo_figure

        with results_folder(laws) as work:
            law_demo_figure(work / "schemes.png")
            table = chattering_markdown(chattering_table())
            (work / "chattering.md").write_text(table + "\n")
        _stop_now.finished.append("laws")
        print(table)
        for scenario, names in DEMO_RUNS.items():
            _run_one(scenario, names, [], runs[scenario])
            _stop_now.finished.append(scenario)
        from psta.analysis.html import index

        index(out, list(DEMO_RUNS))
        container.record(["index.html"])
    finally:
        close_active()
    print(f"wrote {args.out} (index.html links the runs)")
    return 0


def _engine_run(what: str, run, kept):
    """``run()`` on the Dask engine; ``(report, None)``, or ``(None, exit code)`` when a stop
    signal ended it (128 + the signal's number) or it failed (1), with ``kept()`` (what is
    kept, checked then) told on stderr.  Bad input (``ValueError``) and a missing extra
    propagate to :func:`main` (exit 2)."""
    try:
        report = run()
        _stop_pending()  # a stop signal during the last writes, its exception lost
        return report, None
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Stopped) else signal.SIGINT
        print(f"psta: {what} {STOP_SIGNALS[signum]}; {kept()}", file=sys.stderr)
        return None, 128 + signum
    except (ValueError, ModuleNotFoundError):
        raise
    except Exception as exc:
        print(f"psta: {what} failed: {exc.__class__.__name__}: {exc}; {kept()}",
              file=sys.stderr)
        return None, 1


def _sweep(args) -> int:
    from psta.sweep.engine import run_sweep
    from psta.sweep.spec import load_sweep_spec
    from psta.sweep.summary import paths_line

    spec = load_sweep_spec(args.spec)
    out = Path(args.out)

    def kept() -> str:
        chunks = out / "chunks"
        if chunks.is_dir() and any(chunks.glob("chunk-*.parquet")):
            return f"finished chunks are kept in {out}, continue with --resume"
        return "no chunk was finished"

    report, code = _engine_run(
        "sweep", lambda: run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers,
                                   resume=args.resume, progress=not args.quiet,
                                   backend=args.backend, on_chunk=_stop_pending),
        kept)
    if code is not None:
        return code
    if not args.quiet:
        print((out / "summary.md").read_text())
        rate = report["samples_per_s"]
        print(f"{report['chunks_computed']} chunks computed, {report['chunks_skipped']} kept, "
              f"{report['rollouts']} rollouts, {report['wall_s']:.1f} s"
              + (f" ({rate:.2f} samples/s)" if rate else ""))
        print(paths_line(report))
        print(f"wrote {out}")
    return 0


def _tune(args) -> int:
    from psta.sweep.spec import load_tune_spec
    from psta.sweep.summary import paths_line
    from psta.sweep.tune import run_tune

    spec = load_tune_spec(args.spec)
    out = Path(args.out)
    report, code = _engine_run(
        "tune", lambda: run_tune(spec, out, scheduler=args.scheduler, workers=args.workers,
                                 storage=args.storage, trials=args.trials,
                                 progress=not args.quiet, backend=args.backend,
                                 on_trial=_stop_pending),
        lambda: "the study is kept, run the same command to continue" if args.storage
        or (out / "study.db").is_file() else "no trial was finished")
    if code is not None:
        return code
    if not args.quiet:
        best = report.get("best")
        print(f"study {report['study']}: {report['trials']['complete']} complete trials, "
              f"{report['told_this_run']} this run in {report['wall_s']:.1f} s")
        if best:
            print(f"best trial {best['number']}: objective {best['value']:.6g}, "
                  f"params {best['params']}")
        print(paths_line(report))
        print(f"wrote {out / 'best_gains.toml'}")
    return 0


DEMO_RUNS = {
    "paper-circle": ("psta", "smc"),
    "paper-circle-platform": ("psta", "smc"),
    "manipulator-ellipse": ("psta", "smc", "mpc"),
}


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (exit 2 with the allowed range otherwise)."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r}; allowed: an integer >= 1")
    return n


def _bench_speed(args) -> int:
    from psta.atomic import write_json
    from psta.experiments.speed import measure_speed, speed_table

    result = measure_speed(smoke=args.smoke, threads=args.threads, backend=args.backend,
                           progress=lambda text: print(f"psta bench speed: {text}",
                                                       file=sys.stderr, flush=True))
    print(speed_table(result))
    if args.json:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    return 0


def _version() -> str:
    """The package's version (``psta.__version__``; ``tests/test_startup.py`` checks that the
    installed distribution says the same, without the cost of reading its metadata here)."""
    from psta import __version__

    return __version__


def _run_epilog() -> str:
    from importlib import resources

    scenarios = sorted(p.name[:-5] for p in resources.files("psta.scenarios.data").iterdir()
                       if p.name.endswith(".toml"))
    from psta.controllers.catalog import controller_names

    return (f"scenarios: {', '.join(scenarios)}\ncontrollers: {', '.join(controller_names())}"
            "\n(psta list describes them)")


class _LazyEpilog(argparse.RawDescriptionHelpFormatter):
    """Adds the scenario and controller lists to ``psta run --help`` only when it is shown
    (reading the scenarios' folder; parsing a command line should not wait for it)."""

    def format_help(self):
        self.add_text(_run_epilog())
        return super().format_help()


class _Parser(argparse.ArgumentParser):
    """argparse with "did you mean" for a mistyped subcommand or choice."""

    def error(self, message):
        import re

        from psta.schema import suggestion

        m = re.search(r"invalid choice: '(.*?)' \(choose from (.*)\)", message)
        if m:
            message += suggestion(m.group(1), re.findall(r"'([^']*)'", m.group(2)))
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="psta", description="Proxy-based super-twisting control")
    ap.add_argument("--version", action="version", version=f"psta {_version()}")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="scenarios and controllers").set_defaults(func=_list)
    run = sub.add_parser("run", help="run a scenario with one or more controllers",
                         formatter_class=_LazyEpilog)
    run.add_argument("scenario", help="built-in scenario name or TOML path")
    run.add_argument("--controller", action="append", help="controller name (repeatable); "
                     f"default: {' '.join(DEFAULT_CONTROLLERS)}")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario field, e.g. control_rate_hz=1000")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--render", action="store_true",
                     help="also write NAME/flight.mp4 and NAME/still.png (offscreen MuJoCo)")
    run.add_argument("--force", action="store_true",
                     help="run a scenario longer than the step limit (scenarios.loader."
                          "MAX_STEPS control steps)")
    run.add_argument("--strict", action="store_true",
                     help="exit code 1 when any controller's flight status is not 'ok' "
                          "(lost-track, tilt-exceeded, flipped, diverged)")
    run.set_defaults(func=_run)
    bench = sub.add_parser("bench", help="benchmarks").add_subparsers(dest="bench",
                                                                       required=True)
    speed = bench.add_parser("speed", help="compile time, rollout and batch speed, memory "
                             "(paper-circle, PSTA, 1 kHz, float64)")
    speed.add_argument("--json", help="also write the result to this JSON file")
    speed.add_argument("--smoke", action="store_true", help="tiny sizes (CI)")
    speed.add_argument("--threads", type=_positive_int, default=1,
                       help="shards of each batch run in parallel threads (default 1)")
    speed.add_argument("--backend", choices=("xla", "native"), default="xla",
                       help="compiled XLA programs (default) or native code translated from "
                            "the same step (psta._cgen)")
    speed.set_defaults(func=_bench_speed)
    demo = sub.add_parser("demo", help="the main job: law study and the paper's experiments")
    demo.add_argument("--out", default="results", help="output directory")
    demo.set_defaults(func=_demo)
    sweep = sub.add_parser("sweep", help="Monte Carlo sweep, in this process or on a Dask "
                           "cluster (Parquet per chunk)")
    sweep.add_argument("spec", help="sweep spec TOML (see examples/sweep-small.toml)")
    sweep.add_argument("--out", required=True, help="output directory")
    sweep.add_argument("--scheduler", metavar="URL",
                       help="existing Dask scheduler, e.g. tcp://127.0.0.1:8786 (default: "
                            "this process; an embedded LocalCluster with --workers, or when "
                            "samples compile one by one: faults, mpc)")
    sweep.add_argument("--resume", action="store_true",
                       help="continue the sweep in --out, keeping its finished chunks")
    sweep.add_argument("--workers", type=int, metavar="N",
                       help="worker processes of an embedded Dask LocalCluster (default: none, "
                            "the chunks run in this process; one per CPU when samples compile "
                            "one by one)")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    sweep.add_argument("--backend", choices=BACKEND_CHOICES,
                       help="loop of the batched samples: auto (the native loop where a C++ "
                       "compiler builds it, else XLA), native or xla (default: the spec's "
                       "backend, auto)")
    sweep.set_defaults(func=_sweep)
    tune = sub.add_parser("tune", help="Optuna gain tuning, in this process or on a Dask "
                          "cluster")
    tune.add_argument("spec", help="tuning spec TOML (see examples/tune-small.toml)")
    tune.add_argument("--out", required=True, help="output directory")
    tune.add_argument("--scheduler", metavar="URL", help="existing Dask scheduler (default: "
                      "this process, or an embedded LocalCluster with --workers)")
    tune.add_argument("--storage", metavar="URL",
                      help="Optuna storage URL (default: sqlite:///OUT/study.db)")
    tune.add_argument("--trials", type=int, metavar="N",
                      help="COMPLETE trials the study should reach (default: the spec's)")
    tune.add_argument("--workers", type=int, metavar="N",
                      help="worker processes of an embedded Dask LocalCluster (default: none, "
                           "each generation of trials runs in this process as one batch)")
    tune.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    tune.add_argument("--backend", choices=BACKEND_CHOICES,
                      help="loop of the trials' batches, as psta sweep --backend")
    tune.set_defaults(func=_tune)
    return ap




#: commands that, run as the ``psta`` program, end with ``os._exit`` once their results are
#: written, closed and their output flushed: the interpreter's teardown of JAX, XLA and the
#: loaded programs took 0.5-0.7 s of a 3.5 s sweep
FAST_EXIT_COMMANDS = ("sweep", "tune")


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)  # before JAX: --help, --version and usage errors answer at once
    code = _main(args)
    if argv is None and args.command in FAST_EXIT_COMMANDS:  # the program, not a caller
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe or stream
                stream.flush()
        os._exit(code)
    return code


def _main(args) -> int:
    _install_stop_handlers(args.command)
    _stop_now.out, _stop_now.finished = getattr(args, "out", None), []
    try:
        if args.command in OUT_COMMANDS:  # an output folder psta may not write: refused first
            from psta.outdir import check_out

            check_out(args.out, args.command)
        if args.command not in NO_JAX_COMMANDS:
            from psta._jax import configure_process

            configure_process()  # psta's own program: float64 and its XLA options (psta._jax)
            if os.environ.get("PSTA_NATIVE_LANES"):  # a width this CPU cannot run: at once,
                from psta._cgen import cpu_lanes  # not as every sample's error

                cpu_lanes()
        return args.func(args)
    except ValueError as exc:
        print(f"psta: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # an optional dependency: name its extra
        from psta._extras import EXTRA_OF, MissingExtraError, missing_extra_message

        top = (exc.name or "").split(".")[0]
        if not isinstance(exc, MissingExtraError) and top not in EXTRA_OF:
            raise  # not an optional dependency: a defect, shown as one
        msg = str(exc) if isinstance(exc, MissingExtraError) else missing_extra_message(
            top, f"psta {args.command}")
        print(f"psta: error: {msg}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a controller's C build or the Crazyflie firmware
        from psta._native import BuildError, NoCompilerError
        from psta.crazyflie.firmware import FirmwareBuildError, FirmwareUnavailableError

        if not isinstance(exc, BuildError | FirmwareUnavailableError | FirmwareBuildError):
            raise  # a defect, shown as one
        print(f"psta: error: {exc}", file=sys.stderr)
        # missing tools or tree: like a missing extra (2); a build that failed: 1
        return 2 if isinstance(exc, NoCompilerError | FirmwareUnavailableError) else 1
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Stopped) else signal.SIGINT
        print(f"psta: {STOP_SIGNALS[signum]}", file=sys.stderr)
        return 128 + signum
    except BrokenPipeError:  # e.g. `psta list | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
