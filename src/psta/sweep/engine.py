"""The engine of sweeps and tunings (the driver process, or Dask), and the sweep driver.

Where the work runs: without ``scheduler``, ``workers`` or ``client`` in the
driver process itself (:func:`in_driver`: one process set-up, each compiled
program and native library loaded once per command, the native batch's
vehicles on every CPU), unless samples compile a program each (a rotor loss or payload
step, a controller that is not jittable: :func:`psta.sweep.worker.compiled_per_sample`),
which then compile in parallel on an embedded cluster of one worker per CPU;
with ``workers`` (:func:`dask_client`) an embedded ``LocalCluster`` of that many
processes with one thread each, or an existing cluster at ``scheduler``
(``tcp://HOST:PORT``, started with ``dask scheduler`` and ``dask worker``).
Workers need the same ``psta`` installed; they need no shared file system
(results come back to the driver).

Sweep output directory ``OUT``::

    sweep.json                 the spec's plan, its SHA-256 and the chunk count
    chunks/chunk-000000.parquet  one file per chunk: one row per rollout
    results.parquet            every row, in sample order (written at the end)
    summary.md, summary.png    per-controller statistics and distributions
    summary.json               the same statistics, counts and timings

Each chunk is one call of :func:`psta.sweep.worker.run_chunk` (a Dask task on a
cluster), a pure function of the plan and the chunk id.  The driver writes each chunk's file
atomically (temporary file, fsync, rename) as its result arrives, keyed by
chunk id, with the plan's digest in the Parquet metadata.  ``resume``
keeps every chunk file whose digest and row count match and submits only
the others; a chunk whose worker died is retried by Dask (it recomputes the
same rows, and the file of a chunk is only ever written whole, once per
completed task), so every sample appears exactly once.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import time
import uuid
from collections import Counter
from pathlib import Path

from psta._extras import require_all

#: the optional modules a sweep imports (the Dask client, Parquet, the progress bar, the figure);
#: checked first, so that one line names every missing extra before any folder is named
#: (found, not imported: the Dask client only on a cluster)
SWEEP_MODULES = ("distributed", "pyarrow", "tqdm", "matplotlib")
require_all(SWEEP_MODULES, "psta sweep", find_only=True)

from psta._jax import enable_compilation_cache  # noqa: E402
from psta.atomic import atomic_path, write_json  # noqa: E402
from psta.cache_limits import jax_cache_dir  # noqa: E402
from psta.core.errors import ValidationError, closest  # noqa: E402
from psta.outdir import owned_folder  # noqa: E402
from psta.sim.batch import BACKENDS  # noqa: E402
from psta.sweep.samples import chunk_bounds, n_chunks, value_kind  # noqa: E402
from psta.sweep.spec import SweepSpec  # noqa: E402
from psta.sweep.worker import (  # noqa: E402
    METRICS,
    PATHS,
    compiled_per_sample,
    counted_path,
    run_chunk,
)

META_KEY = b"psta.sweep"
SCHEDULER_URL = re.compile(r"(tcp|tls|ws|wss|inproc|ucx)://[^\s]+")


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None):
    """A ``distributed.Client`` of an existing cluster or of an embedded ``LocalCluster``.

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running ``dask scheduler``.
    workers : int, optional
        Worker processes of the embedded cluster (one thread each); default:
        the CPU count.  Ignored with ``scheduler``.
    """
    from distributed import Client, LocalCluster

    if scheduler:
        check_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler {scheduler!r}: cannot connect ({exc})") from exc
        try:
            yield client
        finally:
            client.close()
        return
    n = int(os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1 or n > 256:
        raise ValidationError("command line", "--workers", workers, "an integer from 1 to 256")
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


@contextlib.contextmanager
def _client_or(client, scheduler, workers):
    if client is not None:
        yield client
        return
    with dask_client(scheduler, workers) as c:
        yield c


# --- Parquet chunk files -------------------------------------------------------------------

def chunk_path(out, chunk: int) -> Path:
    """``OUT/chunks/chunk-NNNNNN.parquet``."""
    return Path(out) / "chunks" / f"chunk-{chunk:06d}.parquet"


def arrow_schema(spec: SweepSpec):
    """The Parquet schema of a sweep's rows (parameters typed by their distributions)."""
    import pyarrow as pa

    types = {"float": pa.float64(), "int": pa.int64(), "str": pa.string(), "bool": pa.bool_()}
    fields = [("sample", pa.int64()), ("chunk", pa.int64()), ("controller", pa.string()),
              ("path", pa.string()), ("status", pa.string()), ("error", pa.string())]
    fields += [(f"param.{k}", types[value_kind(d)]) for k, d in spec.parameters.items()]
    fields += [(m, pa.float64()) for m in METRICS] + [("wall_s", pa.float64())]
    return pa.schema(fields)


def write_chunk(spec: SweepSpec, out, result: dict) -> Path:
    """Write one chunk's rows atomically (metadata: digest, chunk, samples, worker)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    chunk = result["chunk"]
    lo, hi = chunk_bounds(spec.samples, spec.chunk_size, chunk)
    meta = {"digest": spec.digest, "chunk": chunk, "samples": [lo, hi],
            "controllers": spec.controllers, "worker": result.get("worker"),
            "wall_s": result.get("wall_s")}
    schema = arrow_schema(spec).with_metadata({META_KEY: json.dumps(meta).encode()})
    table = pa.Table.from_pylist(result["rows"], schema=schema)
    path = chunk_path(out, chunk)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def chunk_done(spec: SweepSpec, out, chunk: int) -> bool:
    """Whether the chunk's file exists, is readable and holds this spec's rows."""
    import pyarrow.parquet as pq

    path = chunk_path(out, chunk)
    if not path.is_file():
        return False
    try:
        md = pq.read_metadata(path)
        meta = json.loads((md.schema.to_arrow_schema().metadata or {})[META_KEY])
    except Exception:  # unreadable: recompute it
        return False
    lo, hi = chunk_bounds(spec.samples, spec.chunk_size, chunk)
    return (meta.get("digest") == spec.digest and meta.get("chunk") == chunk
            and md.num_rows == (hi - lo) * len(spec.controllers))


def read_rows(spec: SweepSpec, out):
    """Every chunk file of ``out`` as one ``pyarrow.Table`` (chunk order)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = arrow_schema(spec)
    tables = [pq.read_table(chunk_path(out, c)).cast(schema)
              for c in range(n_chunks(spec.samples, spec.chunk_size))
              if chunk_path(out, c).is_file()]
    return pa.concat_tables(tables) if tables else schema.empty_table()


# --- the sweep -----------------------------------------------------------------------------

def _check_out(spec: SweepSpec, out: Path, resume: bool) -> None:
    """Refuse to mix sweeps: chunk files in ``out`` need ``resume`` and the same spec."""
    files = sorted((out / "chunks").glob("chunk-*.parquet")) if (out / "chunks").is_dir() \
        else []
    if not files:
        return  # nothing computed yet: (re)start
    if not resume:
        raise ValueError(f"--out {out}: holds a sweep already ({len(files)} chunk files); "
                         "allowed: --resume to continue it, or a new directory")
    try:
        old = json.loads((out / "sweep.json").read_text())
    except (OSError, ValueError):
        old = {}
    if old.get("digest") != spec.digest:
        before = old.get("plan", {})
        changed = sorted(k for k in set(before) | set(spec.plan)
                         if before.get(k) != spec.plan.get(k))
        raise ValueError(f"--resume: {out} was written by another spec (fields {changed} "
                         "differ); allowed: the same spec, or a new --out directory")


def check_scheduler(scheduler) -> None:
    """Raise ``ValueError`` unless ``scheduler`` is None or looks like ``tcp://HOST:PORT``."""
    if scheduler is not None and (not isinstance(scheduler, str)
                                  or not SCHEDULER_URL.fullmatch(scheduler)):
        raise ValidationError("command line", "--scheduler", scheduler,
                              "a scheduler address such as tcp://127.0.0.1:8786")


def chosen_backend(spec_backend: str, backend: str | None) -> str:
    """The loop a sweep or tuning run asks for: ``--backend`` when given, else the spec's
    ``backend`` (``ValidationError`` unless one of :data:`psta.sim.batch.BACKENDS`)."""
    backend = spec_backend if backend is None else backend
    if backend not in BACKENDS:
        raise ValidationError("command line", "--backend", backend, f"one of {list(BACKENDS)}",
                              closest(backend, BACKENDS))
    return backend


def _size(spec: SweepSpec, chunk: int) -> int:
    lo, hi = chunk_bounds(spec.samples, spec.chunk_size, chunk)
    return hi - lo


def run_sweep(spec: SweepSpec, out, *, scheduler: str | None = None, workers: int | None = None,
              resume: bool = False, progress: bool = True, client=None,
              jax_cache: str | None = None, on_chunk=None, backend: str | None = None) -> dict:
    """Run (or resume) a sweep into ``out`` (module docstring); the run's report.

    Parameters
    ----------
    spec : SweepSpec
        The validated spec (:func:`psta.sweep.spec.load_sweep_spec`).
    out : path
        Output directory.
    scheduler, workers
        The cluster (:func:`dask_client`); ``client``: an open client instead; none of
        the three: the driver process (:func:`in_driver`, module docstring).
    resume : bool
        Continue a sweep in ``out``, keeping its finished chunks.
    progress : bool
        Show a progress bar (rollouts) on stderr.
    jax_cache : str, optional
        Persistent compilation cache of the workers (default :func:`jax_cache_dir`); in
        the driver process, its cache unless it has one.
    on_chunk : callable, optional
        ``on_chunk(chunk, path)`` after each chunk file is written.
    backend : {"auto", "native", "xla"}, optional
        Loop of the batched samples (default: the spec's ``backend``;
        :func:`psta.sim.batch.batch_rollout`).

    Returns
    -------
    dict
        ``chunks``, ``chunks_skipped``, ``chunks_computed``, ``rollouts``,
        ``wall_s``, ``samples_per_s`` (computed samples per second of wall
        time, cluster start included), ``workers`` (host:pid -> chunks),
        ``backend`` (asked for), ``paths`` (rollouts per loop path of every
        row: ``native``, ``xla``, ``rollout``, ``none``) and ``fallbacks``
        (why batches of this run ran XLA's program instead of the native loop).
    """
    check_scheduler(scheduler)
    backend = chosen_backend(spec.backend, backend)
    folder = owned_folder(out, "sweep")
    try:
        return _sweep(spec, folder.path, scheduler, workers, resume, progress, client, jax_cache,
                      on_chunk, backend)
    finally:
        folder.close()


def path_counts(table) -> dict:
    """Rollouts per loop path (``path`` column) of a sweep's rows, in a fixed order; the
    rows that did not fly under ``failed`` (:func:`~psta.sweep.worker.counted_path`)."""
    if not table.num_rows:
        return {}
    counts = Counter(counted_path(p, s) for p, s in zip(
        table.column("path").to_pylist(), table.column("status").to_pylist(), strict=True))
    order = (*PATHS, "failed")
    return {p: counts[p] for p in (*order, *sorted(set(counts) - set(order))) if counts[p]}


def in_driver(scheduler, workers, client, per_sample: bool = False) -> bool:
    """Whether a sweep or tuning runs in the driver process: no ``scheduler``, ``workers``
    or ``client`` given, and no sample compiled on its own (``per_sample``:
    :func:`psta.sweep.worker.compiled_per_sample`; those compile in parallel on an embedded
    cluster of one worker per CPU instead)."""
    return scheduler is None and workers is None and client is None and not per_sample


def driver_threads(backend: str) -> int:
    """Threads of a chunk in the driver process (:func:`in_driver`): every CPU for the
    native loop (shared among the controllers, :func:`psta.sweep.worker.run_samples`), one
    for XLA's program (more gain it nothing)."""
    return 1 if backend == "xla" else int(os.cpu_count() or 1)


@contextlib.contextmanager
def _chunk_results(spec: SweepSpec, pending: list[int], scheduler, workers, client, cache: str,
                   backend: str):
    """An iterator of the ``pending`` chunks' results (:func:`run_chunk`): computed one by
    one in this process (:func:`in_driver`: one set-up, the compiled programs and native
    libraries loaded once, the native batch on every CPU), or as Dask tasks in completion
    order (tasks not done are cancelled on the way out)."""
    plan = spec.plan
    if in_driver(scheduler, workers, client, compiled_per_sample(
            plan["scenario"], plan["controllers"], plan["parameters"])):
        enable_compilation_cache(cache)  # unless this process has its cache already
        threads = driver_threads(backend)
        yield (run_chunk(spec.plan, c, None, backend, threads) for c in pending)
        return
    from distributed import as_completed

    with _client_or(client, scheduler, workers) as cl:
        run = uuid.uuid4().hex[:8]  # fresh keys: nothing of an interrupted run is reused
        futures = [cl.submit(run_chunk, spec.plan, c, cache, backend, pure=False, retries=1,
                             key=f"psta-sweep-{spec.digest[:12]}-{run}-{c:06d}")
                   for c in pending]
        try:
            yield (fut.result() for fut in as_completed(futures))
        finally:
            for f in futures:
                if not f.done():
                    f.cancel()


def _sweep(spec, out: Path, scheduler, workers, resume, progress, client, jax_cache,
           on_chunk, backend) -> dict:
    from tqdm import tqdm

    _check_out(spec, out, resume)
    total = n_chunks(spec.samples, spec.chunk_size)
    write_json(out / "sweep.json", {"name": spec.name, "digest": spec.digest, "chunks": total,
                                    "samples": spec.samples, "plan": spec.plan})
    for stale in (out / "chunks").glob(".chunk-*") if (out / "chunks").is_dir() else []:
        with contextlib.suppress(OSError):
            stale.unlink()
    done = [c for c in range(total) if chunk_done(spec, out, c)]
    finished = set(done)
    pending = [c for c in range(total) if c not in finished]
    per_chunk = len(spec.controllers)
    done_rows = sum(_size(spec, c) for c in done) * per_chunk
    cache = jax_cache_dir() if jax_cache is None else jax_cache
    t0 = time.perf_counter()
    bar = tqdm(total=spec.samples * per_chunk, initial=done_rows, unit="run", desc=spec.name,
               disable=not progress, leave=False)
    workers_seen: dict = {}
    fallbacks: set = set()
    computed = 0
    try:
        if pending:
            with _chunk_results(spec, pending, scheduler, workers, client, cache,
                                backend) as results:
                for res in results:
                    fallbacks.update(res.get("fallbacks", ()))
                    path = write_chunk(spec, out, res)
                    computed += 1
                    workers_seen[res["worker"]] = workers_seen.get(res["worker"], 0) + 1
                    bar.update(len(res["rows"]))
                    if on_chunk is not None:
                        on_chunk(res["chunk"], path)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    from psta.sweep import summary

    table = read_rows(spec, out)
    report = {"name": spec.name, "digest": spec.digest, "chunks": total,
              "chunks_skipped": len(done), "chunks_computed": computed,
              "rollouts": table.num_rows, "wall_s": wall,
              "samples_per_s": (sum(_size(spec, c) for c in pending) / wall
                                if pending else None),
              "workers": workers_seen, "backend": backend, "paths": path_counts(table),
              "fallbacks": sorted(fallbacks)}
    summary.write_summary(spec, table, out, report)
    return report
