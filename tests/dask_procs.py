"""Real ``dask scheduler`` / ``dask worker`` processes on the loopback interface, for tests."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

DASK = str(Path(sys.executable).with_name("dask"))


def free_port() -> int:
    """A TCP port of 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaskProcesses:
    """A scheduler and workers started as subprocesses; :meth:`close` ends them all."""

    def __init__(self, logs: Path):
        self.logs = Path(logs)
        self.logs.mkdir(parents=True, exist_ok=True)
        self.procs: list[subprocess.Popen] = []
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        log = open(self.logs / f"{name}.log", "wb")  # noqa: SIM115 - closed with the process
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        p = subprocess.Popen([DASK, *args], stdout=log, stderr=subprocess.STDOUT, env=env,
                             start_new_session=True)
        p.log = log  # type: ignore[attr-defined]
        self.procs.append(p)
        return p

    def start_scheduler(self, timeout: float = 60.0) -> None:
        self._spawn("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                  "--no-dashboard", "--dashboard-address", "127.0.0.1:0"])
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            with contextlib.suppress(OSError), socket.create_connection(
                    ("127.0.0.1", self.port), timeout=1.0):
                return
            time.sleep(0.2)
        raise RuntimeError(f"dask scheduler did not listen on {self.address}")

    def start_worker(self, name: str, nanny: bool = True) -> subprocess.Popen:
        args = ["worker", self.address, "--nworkers", "1", "--nthreads", "1", "--name", name,
                "--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
        if not nanny:
            args.append("--no-nanny")
        return self._spawn(name, args)

    def wait_for_workers(self, n: int, timeout: float = 120.0) -> None:
        from distributed import Client

        with Client(self.address, timeout="30s") as c:
            c.wait_for_workers(n, timeout=timeout)

    def close(self) -> None:
        """SIGTERM every process (its session), then SIGKILL what is left after 15 s."""
        for p in self.procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
        t_end = time.monotonic() + 15.0
        for p in self.procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(t_end - time.monotonic(), 0.1))
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
            p.log.close()


@contextlib.contextmanager
def dask_processes(logs: Path, workers: int = 2):
    """A started scheduler with ``workers`` workers (nannies), closed on exit."""
    procs = DaskProcesses(logs)
    try:
        procs.start_scheduler()
        for i in range(workers):
            procs.start_worker(f"w{i}")
        procs.wait_for_workers(workers)
        yield procs
    finally:
        procs.close()


def jax_cache(tmp_path_factory) -> str:
    """A compilation cache shared by the test processes of this session."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if base.name.startswith("popen-") else base
    path = root / "psta-jax-cache"
    path.mkdir(exist_ok=True)
    return str(path)
