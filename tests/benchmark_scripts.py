"""A script of ``benchmarks/`` imported as a module, for tests of its functions."""

import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def load(stem: str):
    """``benchmarks/STEM.py`` as a module (``benchmarks/`` on the path while it runs, for the
    scripts' own imports such as ``docs_page``)."""
    spec = importlib.util.spec_from_file_location(f"bench_{stem}", BENCH / f"{stem}.py")
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(BENCH))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCH))
    return module
