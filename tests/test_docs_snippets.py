"""Every code block of the README and the documentation runs as printed, or says it does not.

GIVEN a fenced block in ``README.md`` or ``docs/**/*.md``
THEN it names its language, and
* a ``python`` block runs with this interpreter and exits 0;
* a ``sh`` block runs in ``bash -eu`` and exits 0;
* a ``console`` block runs each ``$ command`` and prints exactly the lines below it;
* a ``toml`` block parses; a ``text`` block (diagrams, formulas) is not code;
unless the line before it is an ``<!-- illustrative ... -->`` comment saying why it is not run.

Blocks run from a scratch folder that looks like the clone's root to them (``.venv``,
``examples`` and ``src`` link to the repository's), so ``--out results/...`` writes there and
the repository is left alone. The same block printed on two pages runs once.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN = {"python", "sh", "console"}
NOT_CODE = {"text", "toml"}
ILLUSTRATIVE = "<!-- illustrative"
FENCE = re.compile(r"^(\s*)```(.*)$")


class Block(NamedTuple):
    page: str  # path relative to the repository
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    illustrative: bool


def pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def blocks(path: Path, root: Path = ROOT) -> list[Block]:
    """The fenced blocks of one markdown file, with the comment line before each."""
    lines = path.read_text().splitlines()
    out, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, lang = m.group(1), m.group(2).strip()
        end = next((j for j in range(i + 1, len(lines)) if lines[j].strip() == "```"), None)
        assert end is not None, f"{path.relative_to(root)}:{i + 1}: unclosed code block"
        before = next((lines[j].strip() for j in range(i - 1, -1, -1) if lines[j].strip()), "")
        code = "\n".join(ln[len(indent):] for ln in lines[i + 1:end]) + "\n"
        out.append(Block(str(path.relative_to(root)), i + 1, lang, code,
                         before.startswith(ILLUSTRATIVE)))
        i = end + 1
    return out


ALL = [b for p in pages() for b in blocks(p)]


def runnable() -> list[pytest.param]:
    """One test per distinct code that runs; long ones (a flight from the CLI) are slow."""
    seen: dict[tuple[str, str], list[Block]] = {}
    for b in ALL:
        if b.lang in RUN and not b.illustrative:
            seen.setdefault((b.lang, b.code), []).append(b)
    params = []
    for (lang, code), where in seen.items():
        slow = "psta run" in code or "rotorpy" in code or "mujoco" in code
        marks = [pytest.mark.slow] if slow else []
        params.append(pytest.param(lang, code, where, marks=marks,
                                   id=f"{where[0].page}:{where[0].line}"))
    return params


@pytest.fixture
def clone_root(tmp_path) -> Path:
    """A scratch folder the snippets see as the clone's root."""
    for name in (".venv", "examples", "src"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


#: what the suite's own process set-up (conftest: psta._jax.configure_process) put into the
#: environment; a reader's shell has none of it
SUITE_ONLY = ("XLA_FLAGS", "TF_CPP_MIN_LOG_LEVEL", "TPU_SKIP_MDS_QUERY")


def _env() -> dict:
    # a user's shell: no test-suite settings; JAX on the CPU as on the machines psta targets
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("PYTEST") and k not in SUITE_ONLY}
    env.update(JAX_PLATFORMS="cpu", MUJOCO_GL=env.get("MUJOCO_GL", "egl"))
    return env


def test_the_pages_have_code_blocks_and_the_readme_has_runnable_ones():
    assert len({b.page for b in ALL}) >= 5
    readme = [b for b in ALL if b.page == "README.md" and b.lang in RUN and not b.illustrative]
    assert {b.lang for b in readme} >= {"python", "sh"}


@pytest.mark.parametrize("b", ALL, ids=[f"{b.page}:{b.line}" for b in ALL])
def test_every_block_says_what_it_is(b):
    """A block names its language; one that is neither run nor plain text says why not."""
    assert b.lang, f"{b.page}:{b.line}: a code block without a language"
    if b.lang not in RUN | NOT_CODE:
        assert b.illustrative, (f"{b.page}:{b.line}: a '{b.lang}' block is not run: mark it "
                                f"'{ILLUSTRATIVE}: why -->' or make it python/sh/console")
    if b.lang == "toml":
        tomllib.loads(b.code)


@pytest.mark.parametrize("lang,code,where", runnable())
def test_block_runs_as_printed(lang, code, where, clone_root):
    at = ", ".join(f"{b.page}:{b.line}" for b in where)
    if lang == "python":
        res = subprocess.run([sys.executable, "-c", code], cwd=clone_root, env=_env(),
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, f"{at}\n{res.stderr[-3000:]}"
    elif lang == "sh":
        res = subprocess.run(["bash", "-eu", "-c", code], cwd=clone_root, env=_env(),
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, f"{at}\n{res.stdout[-1500:]}\n{res.stderr[-3000:]}"
    else:
        for command, expected in _console(code):
            res = subprocess.run(["bash", "-c", command], cwd=clone_root, env=_env(),
                                 capture_output=True, text=True, timeout=600)
            got = (res.stdout + res.stderr).strip().splitlines()
            assert got == expected, f"{at}: $ {command}\nprinted: {expected}\ngot: {got}"


def _console(code: str) -> list[tuple[str, list[str]]]:
    """``$ command`` lines and the output lines printed under each."""
    runs = []
    for line in code.strip().splitlines():
        if line.startswith("$ "):
            runs.append((line[2:], []))
        else:
            assert runs, f"console output before any '$ ' command: {line!r}"
            runs[-1][1].append(line)
    return runs


def test_console_parser_pairs_commands_with_their_output():
    code = "$ echo a\na\n$ true\n$ printf 'x\\ny\\n'\nx\ny\n"
    assert _console(code) == [("echo a", ["a"]), ("true", []), ("printf 'x\\ny\\n'", ["x", "y"])]


def test_the_block_reader_sees_markers_languages_and_indented_fences(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("text\n\n<!-- illustrative: long -->\n```sh\nmake demo\n```\n\n"
                    "* item\n\n  ```python\n  print(1)\n  ```\n```\nbare\n```\n")
    got = blocks(page, root=tmp_path)
    assert [(b.lang, b.code, b.illustrative) for b in got] == [
        ("sh", "make demo\n", True), ("python", "print(1)\n", False), ("", "bare\n", False)]

