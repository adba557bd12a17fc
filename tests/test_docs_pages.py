"""The README and the documentation pages tell the truth about where their numbers come from.

* ``benchmarks/docs_page.splice`` replaces exactly what stands between a page's markers;
* every benchmark that writes into the docs (``--docs``) names a page and markers that exist,
  and every marked table of the docs has a script that writes it;
* no page dates a measurement relative to a session or a release, and none states a test
  count (no test keeps one current);
* the README stays short, and its headline table repeats the results page's numbers.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import benchmark_scripts

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
RESULTS = DOCS / "results"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
HAND_COPIED = {"speed"}  # `psta bench speed` prints it; psta.experiments.speed does not write it


def _docs_page():
    return benchmark_scripts.load("docs_page")


def test_splice_replaces_only_what_stands_between_the_markers():
    dp = _docs_page()
    page = "# T\n\nbefore\n<!-- t -->\nold\ntable\n<!-- /t -->\nafter <!-- other -->\n"
    assert dp.splice(page, "t", "\nnew | row\n\n") == (
        "# T\n\nbefore\n<!-- t -->\nnew | row\n<!-- /t -->\nafter <!-- other -->\n")
    assert dp.splice(dp.splice(page, "t", "x"), "t", "x") == dp.splice(page, "t", "x")


@pytest.mark.parametrize("page", [
    "no markers\n", "<!-- t -->\nonly the start\n", "<!-- /t -->\n<!-- t -->\nreversed\n",
    "<!-- t -->\n<!-- /t -->\n<!-- t -->\n<!-- /t -->\ntwice\n"])
def test_splice_refuses_a_page_without_one_pair_of_markers_in_order(page):
    with pytest.raises(ValueError, match="<!-- t -->"):
        _docs_page().splice(page, "t", "x")


def test_publish_writes_the_page_and_nothing_without_docs(tmp_path):
    dp = _docs_page()
    (tmp_path / "p.md").write_text("a\n<!-- m -->\nold\n<!-- /m -->\nb\n")
    dp.publish(None, "ignored", root=tmp_path)
    assert (tmp_path / "p.md").read_text() == "a\n<!-- m -->\nold\n<!-- /m -->\nb\n"
    dp.publish(("p.md", "m"), "| new |", root=tmp_path)
    assert (tmp_path / "p.md").read_text() == "a\n<!-- m -->\n| new |\n<!-- /m -->\nb\n"
    assert [p.name for p in tmp_path.iterdir()] == ["p.md"]  # no temporary file left


def _writers() -> dict[str, tuple[str, str]]:
    """marker -> (page, script) from each benchmark's ``docs_page.add_argument`` call."""
    out = {}
    for script in sorted((ROOT / "benchmarks").glob("*.py")):
        for page, marker in re.findall(r'docs_page\.add_argument\(ap, "([^"]+)", "([^"]+)"\)',
                                       script.read_text()):
            assert marker not in out, f"{marker} written by two scripts"
            out[marker] = (page, script.name)
    return out


def _markers(text: str) -> list[str]:
    return re.findall(r"^<!-- ([a-z0-9-]+) -->$", text, flags=re.M)  # a line of its own


def test_each_benchmark_writes_into_a_page_that_has_its_markers():
    writers = _writers()
    assert len(writers) >= 10
    for marker, (page, script) in writers.items():
        text = (DOCS / page).read_text()
        assert text.count(f"<!-- {marker} -->") == 1, (script, page, marker)
        assert text.count(f"<!-- /{marker} -->") == 1, (script, page, marker)
        _docs_page().splice(text, marker, "x")  # in order


def test_every_marked_table_of_the_docs_has_its_script():
    """A marked table is written by ``docs_page`` (``--docs``) or by a benchmark that names its
    markers itself, or it is the one table copied by hand."""
    scripts = "\n".join(s.read_text() for s in (ROOT / "benchmarks").glob("*.py"))
    for page in DOCS.rglob("*.md"):
        for marker in _markers(page.read_text()):
            writer = _writers().get(marker, (None,))[0]
            assert (writer == str(page.relative_to(DOCS)) or f"<!-- {marker} -->" in scripts
                    or (marker in HAND_COPIED and RESULTS in page.parents)), (page, marker)
    assert {m for p in RESULTS.glob("*.md") for m in _markers(p.read_text())} >= HAND_COPIED


RELATIVE = re.compile(r"this session|previous (release|session)|this release|last session"
                      r"|this (2-core )?machine", re.IGNORECASE)
COUNT = re.compile(r"\b\d+ (tests|passed)\b")


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_no_page_dates_by_session_or_states_a_test_count(page):
    text = page.read_text()
    assert not RELATIVE.search(text), RELATIVE.search(text).group(0)
    assert not COUNT.search(text), COUNT.search(text).group(0)


def test_the_readme_is_short_and_says_where_psta_installs_from():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    assert "pip install -e" in text and "not published on PyPI" in text
    assert not re.search(r"pip install psta\b", text)


def test_the_readme_headline_numbers_are_the_results_pages():
    """Each number of the README's headline table stands in the same row of the results page."""
    readme = (ROOT / "README.md").read_text()
    head = readme[readme.index("## Headline results"):].split("\n## ", 1)[0]
    rows = [r for r in head.splitlines() if r.startswith("| Section")]
    assert len(rows) == 3
    paper = (RESULTS / "paper.md").read_text().splitlines()
    names = ["psta", "psta-obs", "smc", "mpc"]
    for row in rows:
        scenario = re.search(r"`([a-z-]+)`", row).group(1)
        for name, cell in zip(names, row.strip("|").split("|")[1:], strict=True):
            if cell.strip() == "-":
                continue
            line = next(x for x in paper if x.startswith(f"| {scenario} | 100 Hz | {name} |"))
            cols = [c.strip() for c in line.strip("|").split("|")]
            for number in cell.split("/"):
                assert number.strip() in cols, (scenario, name, number, line)


def test_docs_with_smoke_is_refused():
    """A page shows a full run: ``--docs --smoke`` exits with argparse's code 2."""
    import argparse

    dp = _docs_page()
    ap = argparse.ArgumentParser()
    ap.add_argument("--smoke", action="store_true")
    dp.add_argument(ap, "results/laws.md", "laws-bench")
    assert ap.parse_args(["--docs"]).docs == ("results/laws.md", "laws-bench")
    dp.check(ap, ap.parse_args(["--docs"]))  # a full run may write
    with pytest.raises(SystemExit) as e:
        dp.check(ap, ap.parse_args(["--docs", "--smoke"]))
    assert e.value.code == 2


def test_the_scenarios_page_names_every_key_of_the_schema():
    """A key the loader accepts is documented on the scenarios page (in code: `key`,
    `key = ...` or `[table.key]`)."""
    from psta.scenarios import schema

    text = (DOCS / "scenarios.md").read_text()
    tables = [schema.TOP, schema.VEHICLE, schema.INITIAL, schema.START, schema.FAULTS,
              schema.MANIPULATOR, *schema.TRAJECTORY_KINDS.values(),
              *schema.DISTURBANCE_KINDS.values()]
    keys = {k for table in tables for k in table} | set(schema.TRAJECTORY_KINDS) \
        | set(schema.DISTURBANCE_KINDS) | set(schema.PRESETS)
    keys |= {k for v in schema.FAULTS.values() if isinstance(v, dict) for k in v}
    prose = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)  # code spans, not blocks
    code = " ".join(re.findall(r"`([^`]+)`", prose))
    missing = sorted(k for k in keys
                     if not re.search(rf"(?<![\w-]){re.escape(k)}(?![\w-])", code))
    assert not missing, missing


def test_the_controllers_page_names_every_registered_controller():
    from psta.controllers.base import controller_names

    text = (DOCS / "controllers.md").read_text()
    assert not [n for n in controller_names() if f"`{n}`" not in text]


def test_the_install_layers_table_lists_every_extra():
    """Each optional-dependency group of pyproject.toml has its row in Getting started (the
    development and benchmark-peer groups are not install layers)."""
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    text = (DOCS / "getting-started.md").read_text()
    rows = set(re.findall(r"^\| `([a-z0-9-]+)` \|", text, flags=re.M))
    assert rows == set(extras) - {"dev", "peers"}, (rows, set(extras))


def test_the_pages_are_not_git_ignored_and_the_built_site_is():
    """A page a .gitignore pattern swallows is missing from a fresh clone (and from its site)."""
    import shutil
    import subprocess

    if not shutil.which("git") or not (ROOT / ".git").exists():
        pytest.skip("not a git work tree")
    pages = [str(p.relative_to(ROOT)) for p in PAGES] + ["mkdocs.yml"]
    res = subprocess.run(["git", "check-ignore", "--no-index", *pages], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.stdout.split() == [], res.stdout
    site = subprocess.run(["git", "check-ignore", "--no-index", "site/index.html"], cwd=ROOT,
                          capture_output=True, text=True)
    assert site.stdout.strip() == "site/index.html"
