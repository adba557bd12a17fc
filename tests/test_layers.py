"""The layers of docs/architecture.md hold: no module imports a layer above its own.

Every ``import psta...`` and ``from psta... import`` of every module under
``src/psta`` counts, at module level or inside a function (a lazy import is a
dependency too).
"""

import ast
from functools import cache
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "psta"

#: bottom to top; the packages of one row are siblings: neither imports the other
LAYERS = (
    ("core",),  # below everything, the neutral modules too: the validation error, constants, types
    ("laws",),
    ("geometry",),
    ("vehicles",),
    ("controllers",),
    ("firmware", "crazyflie"),  # beside the controllers: controllers of their own
    ("sim", "scenarios"),  # the engine never reads a scenario, the config never runs one
    ("experiments",),
    ("analysis",),
    ("sweep",),
    ("api", "integrations"),
    ("cli",),
)
CORE = 0  #: the row of psta.core
#: usable by every layer (docs/architecture.md, first paragraph)
NEUTRAL = {"psta", "psta.schema", "psta._jax", "psta._extras", "psta._native", "psta._cgen",
           "psta._cgen_prelude", "psta.atomic", "psta.outdir", "psta.cache_limits",
           "psta.crazyflie.params"}
#: modules above their folder's layer: tools that build runs from scenarios (the cli's layer)
TOOLS = {"psta.firmware.generate", "psta.firmware.replay", "psta.crazyflie.oot"}
#: sibling packages that share their layer's job and may import each other
PARTNERS = {frozenset({"firmware", "crazyflie"})}
#: (importer, imported) allowed across layers, each with its reason
EXCEPTIONS = {
    ("psta.crazyflie.controllers", "psta.crazyflie.oot"):
        "the cf-oot-* controllers load the out-of-tree app's host library, which oot builds",
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The psta names ``path`` imports: ``from a.b import c`` gives the module ``a.b.c`` when
    there is one (its package ``a.b`` only runs on the way), else ``a.b``."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            subs = {f"{node.module}.{a.name}" for a in node.names} & modules
            found |= subs if len(subs) == len(node.names) else {node.module, *subs}
    return {n for n in found if n == "psta" or n.startswith("psta.")}


def _known(name: str, modules: set[str]) -> str | None:
    """The longest prefix of ``name`` that is a module (``a.b.c`` names c in a.b: a.b)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in modules:
            return ".".join(parts[:n])
    return None


def _row(module: str) -> int | None:
    """The row of LAYERS of ``module``'s package (None: not placed)."""
    package = module.split(".")[1]
    return next((i for i, names in enumerate(LAYERS) if package in names), None)


def _level(module: str) -> tuple[int, str] | None:
    """``(row of LAYERS, package)``; None for a neutral module (or one not placed, which
    :func:`test_every_module_has_a_layer` reports)."""
    row = None if module in NEUTRAL else _row(module)
    if row is None:
        return None
    return (len(LAYERS) - 1 if module in TOOLS else row), module.split(".")[1]


def _violations(graph: dict[str, set[str]]) -> list[str]:
    bad = []
    for importer, targets in sorted(graph.items()):
        if importer == "psta":  # the package's lazy public exports (psta.Vehicle, ...)
            continue
        src = _level(importer)
        for target in sorted(targets):
            dst = _level(target)
            if dst is None:
                continue
            if src is None:
                if dst[0] != CORE:  # a neutral module may use the core only
                    bad.append(f"{importer} (neutral) imports {target}")
                continue
            (row, pkg), (trow, tpkg) = src, dst
            allowed = (importer, target) in EXCEPTIONS
            if pkg == tpkg:  # within a package: only a tool's importer must be a tool
                ok = importer in TOOLS or target not in TOOLS or allowed
            elif trow == row:
                ok = frozenset({pkg, tpkg}) in PARTNERS
            else:
                ok = trow < row or allowed
            if not ok:
                bad.append(f"{importer} imports {target}")
    return bad


def _graph() -> dict[str, set[str]]:
    """The import graph of src/psta, a fresh copy per call (parsed once per process)."""
    return {name: set(targets) for name, targets in _parsed_graph().items()}


@cache
def _parsed_graph() -> dict[str, frozenset[str]]:
    files = {_module_name(p): p for p in SRC.rglob("*.py")}
    modules = set(files)
    graph = {}
    for name, path in files.items():
        graph[name] = frozenset(m for m in (_known(i, modules) for i in _imports(path, modules))
                                if m is not None and m != name)
    return graph


def test_no_module_imports_a_layer_above_its_own():
    """GIVEN every module under src/psta
    WHEN its psta imports are placed on the layers of docs/architecture.md
    THEN none reaches a higher layer or an unrelated sibling (sim <-> scenarios)."""
    assert _violations(_graph()) == []


def test_every_module_has_a_layer():
    """GIVEN the modules under src/psta
    THEN each is neutral or in a package on a row of LAYERS (a new one needs its place)."""
    unplaced = {m for m in _graph() if m != "psta" and m not in NEUTRAL and _row(m) is None}
    assert unplaced == set()


@pytest.mark.parametrize(("importer", "target"), [
    ("psta.sim.runner", "psta.scenarios.loader"),  # the engine reading a scenario
    ("psta.scenarios.loader", "psta.sim.runner"),  # the config running a flight
    ("psta.sim.batch", "psta.experiments.batches"),  # the engine reaching its assembly
    ("psta.experiments.assembly", "psta.analysis.metrics"),
    ("psta.controllers.cascade", "psta.firmware.generate"),  # a tool from a lower layer
    ("psta._jax", "psta.sim.runner"),  # a neutral module depending on a layer
    ("psta.core.errors", "psta.laws.validation"),  # the core depending on a layer
    ("psta.core.types", "psta.vehicles.quadrotor"),
])
def test_an_upward_import_is_reported(importer, target):
    """GIVEN the real import graph with one upward edge added
    THEN that edge, and only it, is reported."""
    graph = _graph()
    graph.setdefault(importer, set()).add(target)
    assert len(_violations(graph)) == 1 and target in _violations(graph)[0]
