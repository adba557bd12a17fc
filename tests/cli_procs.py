"""Watching a ``psta`` subprocess, for tests that stop it part-way."""

from __future__ import annotations

import os
import subprocess


def started_flying(proc: subprocess.Popen) -> bytes:
    """Read ``proc``'s stderr until its progress bar shows a step count: the flight is under way.

    Returns what was read, so that the caller can join it to the rest of stderr.
    """
    seen = b""
    while b"step/s" not in seen:
        chunk = os.read(proc.stderr.fileno(), 4096)
        assert chunk, f"psta ended before it flew: {seen.decode(errors='replace')}"
        seen += chunk
    return seen
