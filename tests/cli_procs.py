"""Stopping a ``psta`` subprocess part-way, for tests."""

from __future__ import annotations

import os
import subprocess
import sys


def started_flying(proc: subprocess.Popen) -> bytes:
    """Read ``proc``'s stderr (bytes) until its progress bar shows a step count: the flight
    is under way.  Returns what was read, so that the caller can join it to the rest."""
    seen = b""
    while b"step/s" not in seen:
        chunk = os.read(proc.stderr.fileno(), 4096)
        assert chunk, f"psta ended before it flew: {seen.decode(errors='replace')}"
        seen += chunk
    return seen


def stopped_while_flying(args: list[str], sig: int, env: dict) -> tuple[int, str]:
    """``python -m psta.cli ARGS`` sent ``sig`` once its first flight is under way (its output
    folders held by then, whatever the caches make of its start-up): its exit code and its
    whole stderr."""
    proc = subprocess.Popen([sys.executable, "-m", "psta.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env)
    seen = started_flying(proc)
    proc.send_signal(sig)
    _, rest = proc.communicate(timeout=120)
    return proc.returncode, (seen + rest).decode(errors="replace")
