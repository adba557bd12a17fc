"""A benchmark's table into its page of the documentation, between the page's markers.

A page under ``docs/`` (the results pages, ``docs/results/*.md``, and any other) holds a
script's table between ``<!-- name -->`` and ``<!-- /name -->``; ``--docs`` replaces what
is between them (atomically, :func:`psta.atomic.write_text`) and leaves the rest of the page
alone.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
from pathlib import Path

from psta.atomic import write_text

DOCS = Path(__file__).resolve().parents[1] / "docs"


def add_argument(ap: argparse.ArgumentParser, page: str, marker: str) -> None:
    """``--docs``: also write the table into ``docs/PAGE`` between its markers."""
    ap.add_argument("--docs", action="store_const", const=(page, marker), default=None,
                    help=f"also write the table into docs/{page} between "
                         f"<!-- {marker} --> and <!-- /{marker} -->")


def check(ap: argparse.ArgumentParser, args) -> None:
    """Refuse ``--docs`` with ``--smoke``: a page shows full runs only."""
    if getattr(args, "docs", None) and getattr(args, "smoke", False):
        ap.error("--docs writes a full run's table into the documentation: not with --smoke")


def splice(text: str, marker: str, body: str) -> str:
    """``text`` with what stands between the ``marker`` comments replaced by ``body``."""
    start, end = f"<!-- {marker} -->", f"<!-- /{marker} -->"
    if text.count(start) != 1 or text.count(end) != 1 or text.index(start) > text.index(end):
        raise ValueError(f"the page needs one {start} followed by one {end}")
    head, rest = text.split(start)
    return f"{head}{start}\n{body.strip()}\n{end}{rest.split(end)[1]}"


def publish(docs, body: str, root: Path = DOCS) -> None:
    """Write ``body`` into the page and between the markers that ``--docs`` names (if given)."""
    if docs:
        page, marker = docs
        path = root / page
        write_text(path, splice(path.read_text(), marker, body))
        print(f"wrote {path} (<!-- {marker} -->)")


def machine() -> str:
    """Where and when a figure was measured: UTC date and time, CPU model, widest vector
    extension (AVX-512, AVX2 or neither), cores and the load averages (as ``uptime``)."""
    cpu, flags = platform.processor() or platform.machine(), ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and cpu in (platform.processor(),
                                                         platform.machine()):
                cpu = line.split(":", 1)[1].strip()
            elif line.startswith("flags") and not flags:
                flags = f"{line} "
    except OSError:  # pragma: no cover - not Linux
        pass
    vectors = ("AVX-512" if " avx512f " in flags else "AVX2" if " avx2 " in flags
               else "no AVX2")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; {cpu}, {vectors}, "
            f"{os.cpu_count()} cores; load average {load}")
