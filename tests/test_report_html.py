"""The HTML report in a real browser: headless Chromium (Debian's package), network off.

The page must be self-contained (nothing to fetch), render to a screenshot that
is not blank, and run its script without a console error (the script marks
``<body data-ready="yes">``, read back from the DOM Chromium dumps).
"""

import shutil
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # outside `make test-fast`

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9",
         "--enable-logging=stderr", "--v=0"]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "pc"
    res = subprocess.run([sys.executable, "-m", "psta.cli", "run", "paper-circle",
                          "--controller", "psta", "--controller", "smc",
                          "--set", "duration_s=2", "--set", "metrics_window_s=[1, 2]",
                          "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out / "report.html"


def _chromium(args, tmp_path, timeout=120):
    assert CHROMIUM, "headless Chromium is missing: scripts/setup-system.sh installs 'chromium'"
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_report_is_self_contained(report):
    text = report.read_text()
    for needle in ("http://", "https://", "<link", "src=\"//"):
        assert needle not in text
    assert text.count("data:image/png;base64,") == 3  # Figs. 4-6
    assert "lost-track" in text or "ok" in text
    assert "Scenario as run" in text and "Gains" in text


def test_report_renders_in_headless_chromium(report, tmp_path):
    shot = tmp_path / "shot.png"
    res = _chromium([f"--screenshot={shot}", "--window-size=1200,1600",
                     "--virtual-time-budget=5000", report.as_uri()], tmp_path)
    assert shot.exists(), res.stderr[-2000:]
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)
    assert img.std() > 0.05  # not a blank page
    assert (img[..., :3] < 0.5).mean() > 0.005  # text and plots drawn in dark ink
    errors = [line for line in res.stderr.splitlines()
              if "CONSOLE" in line and ("Uncaught" in line or "Error" in line)]
    assert not errors, errors
    dom = _chromium(["--dump-dom", "--virtual-time-budget=5000", report.as_uri()], tmp_path)
    assert 'data-ready="yes"' in dom.stdout, dom.stderr[-2000:]
