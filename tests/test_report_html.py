"""The HTML reports: what their sections say (from the files they were made from) and, in a
real browser (headless Chromium, Debian's package, network off), that each section renders.

The browser test loads a page into an iframe of a harness page written here and
measures it from there (``--allow-file-access-from-files`` lets the harness read the
frame); the measures come back in the harness's DOM that Chromium dumps.  The report
itself must be self-contained (nothing to fetch) and run its script without a console
error (the script marks ``<body data-ready="yes">``).
"""

import json
import math
import re
import shutil
import subprocess
import sys
import tomllib
from html import unescape

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psta.analysis import html
from psta.analysis.toml_out import toml_document

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9",
         "--enable-logging=stderr", "--v=0"]

# --- TOML text -------------------------------------------------------------------------------

_keys = st.text("abcxyz_-", min_size=1, max_size=6) | st.text(min_size=1, max_size=4)
_floats = st.floats(allow_nan=False, width=64)
_leaf = st.none() | st.booleans() | st.integers(-10**6, 10**6) | _floats | st.text(max_size=8)
_value = _leaf | st.lists(st.integers(-9, 9) | _floats, max_size=4)
_tables = st.recursive(st.dictionaries(_keys, _value, max_size=4),
                       lambda inner: st.dictionaries(
                           _keys, _value | inner | st.lists(inner, min_size=1, max_size=2),
                           max_size=4), max_leaves=12)


def _without_none(d):
    if isinstance(d, dict):
        return {k: _without_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, list):
        return [_without_none(v) for v in d]
    return d


@settings(max_examples=150, deadline=None)
@given(_tables)
def test_toml_document_loads_back_exactly(d):
    # GIVEN any nested table of TOML values; WHEN written exactly and parsed by tomllib
    # THEN the same data, the None entries left out
    assert tomllib.loads(toml_document(d)) == _without_none(d)


@settings(max_examples=100, deadline=None)
@given(st.lists(_floats, min_size=1, max_size=5))
def test_toml_document_rounds_to_four_significant_figures(xs):
    back = tomllib.loads(toml_document({"v": xs, "t": {"x": xs[0]}}, digits=4))
    assert back["v"] == [float(f"{x:.4g}") for x in xs]
    assert back["t"]["x"] == float(f"{xs[0]:.4g}")
    assert all(isinstance(v, float) for v in back["v"])  # a float stays a float


def test_toml_document_layout():
    text = toml_document({"name": "x", "d": [{"kind": "step"}, {"kind": "sin"}], "e": [],
                          "v": {"K": [0.38587499999999994] * 3}}, digits=4)
    assert text == ('name = "x"\ne = []\n\n[[d]]\nkind = "step"\n\n[[d]]\nkind = "sin"\n\n'
                    "[v]\nK = [0.3859, 0.3859, 0.3859]\n")


# --- the page pieces -------------------------------------------------------------------------

PSTA_GAINS = {"position": {"K": [26.8637, 26.8637, 26.8637], "B": [10.366] * 3, "L": [0.0] * 3},
              "attitude": {"K": [241.77] * 3, "B": [31.098] * 3, "L": 0.0},
              "scheme": "implicit", "tilt_max_deg": None, "braking": {"vertical": 0.8}}


def _cells(fragment):
    return [re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", row)
            for row in re.findall(r"<tr>(.*?)</tr>", fragment)]


def test_gains_are_tables_with_four_significant_figures():
    # GIVEN the psta cascade's gains: two laws with the same keys, settings, a nested block
    out = html.gains_html(PSTA_GAINS)
    rows = _cells(out)
    # THEN one law table (a vector with equal entries shown once) ...
    assert rows[0] == ["law", "K", "B", "L"]
    assert rows[1] == ["position", "26.86", "10.37", "0"]
    assert rows[2] == ["attitude", "241.8", "31.1", "0"]
    # ... and the other settings by their dotted names, None as "default"
    settings_cells = [c for r in rows[3:] for c in r]
    for name, shown in (("scheme", "implicit"), ("tilt_max_deg", "default"),
                        ("braking.vertical", "0.8")):
        i = settings_cells.index(name)
        assert settings_cells[i + 1] == shown
    assert "{" not in out and "0.3858749" not in out  # no JSON, no 17 digits


def test_unequal_vector_shows_every_entry():
    rows = _cells(html.gains_html({"inner": {"K1": [2.0, 5.0, 5.0, 1.0]}, "m": 3.81}))
    flat = [c for r in rows for c in r]
    assert flat[flat.index("inner.K1") + 1] == "2, 5, 5, 1"


def _metrics(statuses):
    return {"scenario": "s", "window_s": [1.0, 2.0], "control_rate_hz": 100.0,
            "controllers": {n: {"status": s, "pos_rmse_m": 0.0123456 * (i + 1),
                                "pos_max_m": 0.05, "tv_moment_Nm_per_s": 1.5,
                                "tilt_max_deg": 12.0, "gains": {"k": 1.0}}
                            for i, (n, s) in enumerate(statuses.items())}}


def test_index_shows_every_run_and_links_every_folder(tmp_path):
    # GIVEN two runs, a law study folder and a tuning folder under a results root
    (tmp_path / "run-a").mkdir()
    (tmp_path / "run-a" / "metrics.json").write_text(json.dumps(
        _metrics({"psta": "ok", "smc": "lost-track"})))
    (tmp_path / "run-b").mkdir()
    (tmp_path / "run-b" / "metrics.json").write_text(json.dumps(_metrics({"mpc": "ok"})))
    (tmp_path / "laws").mkdir()
    (tmp_path / "laws" / "schemes.png").write_bytes(b"png")
    (tmp_path / "laws" / "chattering.md").write_text("| a |\n")
    (tmp_path / "laws" / ".psta").write_text("{}")  # psta's marker: no link for the reader
    (tmp_path / "tune").mkdir()
    (tmp_path / "tune" / "report.html").write_text("x")
    (tmp_path / "tune" / "tune.json").write_text(json.dumps(
        {"controller": "psta", "trials": {"complete": 7}, "best": {"value": 0.58712}}))
    # WHEN the index is written (the runs named first, the rest found)
    page = html.index(tmp_path, ["run-b", "run-a"]).read_text()
    # THEN a row per (run, controller) with its status and RMSE in mm, 4 significant figures
    rows = _cells(page.split("<h2>Runs</h2>")[1].split("<h2>")[0])
    body = [[re.sub("<[^>]+>", "", c) for c in r] for r in rows[1:]]
    assert [r[:4] for r in body] == [["run-b", "mpc", "ok", "12.35"],
                                     ["run-a", "psta", "ok", "12.35"],
                                     ["run-a", "smc", "lost-track", "24.69"]]
    # AND every folder is linked: the runs' reports, the laws folder and its files, the tune
    for href in ("run-a/report.html", "run-b/report.html", "laws/", "laws/schemes.png",
                 "laws/chattering.md", "tune/report.html"):
        assert f'href="{href}"' in page, href
    assert "7 complete trials" in page and "0.5871" in page
    assert ".psta" not in page


def test_summary_report_shows_dicts_as_tables_and_text_as_is(tmp_path):
    toml_text = '[controllers.psta]\nK = 3.430624024474065\n'
    page = html.summary_report(tmp_path, "t", "| a | b |\n|---|---|\n| 1 | 2 |\n",
                               {"Best gains": toml_text, "Study": {"trials": {"fail": 2}}}
                               ).read_text()
    assert "<pre>[controllers.psta]\nK = 3.430624024474065\n</pre>" in page
    assert ["trials.fail", "2"] in _cells(page)


# --- a real run's report in Chromium ---------------------------------------------------------

RUN_SECTIONS = ("Flight status and metrics", "Figures", "Gains", "Scenario as run")

HARNESS = """<!DOCTYPE html><html><body>
<iframe id="f" src="PAGE" style="width:1200px;height:30000px"></iframe><pre id="out"></pre>
<script>
document.getElementById('f').addEventListener('load', function () {
  var d = this.contentDocument, res = {ready: d.body.getAttribute('data-ready'), sections: []};
  d.querySelectorAll('h2').forEach(function (h) {
    var s = {heading: h.textContent, height: 0, images: [], rows: 0, text: ''};
    for (var el = h.nextElementSibling; el && el.tagName !== 'H2'; el = el.nextElementSibling) {
      s.height += el.getBoundingClientRect().height;
      el.querySelectorAll('img').forEach(function (i) { s.images.push(i.naturalWidth); });
      if (el.tagName === 'IMG') { s.images.push(el.naturalWidth); }
      s.rows += el.tagName === 'TABLE' ? el.rows.length : el.querySelectorAll('tr').length;
      if (el.tagName === 'PRE') { s.text += el.textContent; }
    }
    res.sections.push(s);
  });
  document.getElementById('out').textContent = JSON.stringify(res);
});
</script></body></html>"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "pc"
    res = subprocess.run([sys.executable, "-m", "psta.cli", "run", "paper-circle",
                          "--controller", "psta", "--controller", "smc",
                          "--set", "duration_s=2", "--set", "metrics_window_s=[1, 2]",
                          "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out


def _chromium(args, tmp_path, timeout=120):
    assert CHROMIUM, "headless Chromium is missing: scripts/setup-system.sh installs 'chromium'"
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *args],
                          capture_output=True, text=True, timeout=timeout)


def _measure(page, tmp_path) -> dict:
    harness = page.parent / f"harness-{page.stem}.html"
    harness.write_text(HARNESS.replace("PAGE", page.name))
    try:
        dom = _chromium(["--allow-file-access-from-files", "--dump-dom",
                         "--virtual-time-budget=10000", harness.as_uri()], tmp_path)
    finally:
        harness.unlink()
    found = re.search(r'<pre id="out">(.*?)</pre>', dom.stdout, re.S)
    assert found and found.group(1), dom.stderr[-2000:]
    return json.loads(unescape(found.group(1)))


@pytest.mark.slow
def test_report_is_self_contained(run_dir):
    text = (run_dir / "report.html").read_text()
    for needle in ("http://", "https://", "<link", "src=\"//"):
        assert needle not in text
    assert text.count("data:image/png;base64,") == 3  # Figs. 4-6


@pytest.mark.slow
def test_every_section_of_the_run_report_renders(run_dir, tmp_path):
    metrics = json.loads((run_dir / "metrics.json").read_text())
    res = _measure(run_dir / "report.html", tmp_path)
    assert res["ready"] == "yes"  # the page's script ran
    sections = {s["heading"]: s for s in res["sections"]}
    assert list(sections) == list(RUN_SECTIONS)
    for s in sections.values():
        assert s["height"] > 30, s["heading"]  # laid out, not empty
    assert sections["Flight status and metrics"]["rows"] == 1 + len(metrics["controllers"])
    assert [w > 500 for w in sections["Figures"]["images"]] == [True] * 3  # decoded PNGs
    assert sections["Gains"]["rows"] >= 2 * len(metrics["controllers"])
    # the scenario as shown is TOML that loads, with what the run used, rounded
    shown = tomllib.loads(sections["Scenario as run"]["text"])
    assert shown["duration_s"] == 2.0 and shown["metrics_window_s"] == [1.0, 2.0]
    assert shown["name"] == "paper-circle"
    # the status column says what metrics.json says
    page = (run_dir / "report.html").read_text()
    table = _cells(page.split("<h2>Flight status and metrics</h2>")[1].split("<h2>")[0])
    assert {r[0]: r[1] for r in table[1:]} == {
        n: m["status"] for n, m in metrics["controllers"].items()}
    for r in table[1:]:
        rmse = metrics["controllers"][r[0]]["pos_rmse_m"] * 1e3
        assert math.isclose(float(r[2]), rmse, rel_tol=5e-4)


@pytest.mark.slow
def test_report_screenshot_is_drawn_without_console_errors(run_dir, tmp_path):
    shot = tmp_path / "shot.png"
    res = _chromium([f"--screenshot={shot}", "--window-size=1200,1600",
                     "--virtual-time-budget=5000", (run_dir / "report.html").as_uri()],
                    tmp_path)
    assert shot.exists(), res.stderr[-2000:]
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)
    assert img.std() > 0.05  # not a blank page
    assert (img[..., :3] < 0.5).mean() > 0.005  # text and plots drawn in dark ink
    errors = [line for line in res.stderr.splitlines()
              if "CONSOLE" in line and ("Uncaught" in line or "Error" in line)]
    assert not errors, errors


@pytest.mark.slow
def test_index_of_a_results_root_renders(run_dir, tmp_path):
    laws = run_dir.parent / "laws"
    laws.mkdir(exist_ok=True)
    (laws / "chattering.md").write_text("| law | x |\n")
    res = _measure(html.index(run_dir.parent, [run_dir.name]), tmp_path)
    sections = {s["heading"]: s for s in res["sections"]}
    assert set(sections) == {"Runs", "Other folders"}
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert sections["Runs"]["rows"] == 1 + len(metrics["controllers"])
    assert all(s["height"] > 10 for s in sections.values())
