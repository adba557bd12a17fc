"""The documentation site: built with warnings as errors, read in headless Chromium offline.

GIVEN ``mkdocs build --strict`` of ``mkdocs.yml`` (what ``make docs`` runs)
THEN every internal link and anchor of the built HTML points at something that exists, no page
loads anything from outside the site, every page renders its heading in Chromium (Debian's
package, DNS mapped to nowhere, served from 127.0.0.1) without a script error, and Material's
client-side search finds the page that holds a term and nothing for a term that is nowhere.

Chromium is driven through the DevTools protocol over a pipe (``--remote-debugging-pipe``:
NUL-separated JSON on file descriptors 3 and 4), so no extra package is needed.
"""

from __future__ import annotations

import fcntl
import functools
import http.server
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

#: builds the site and starts a browser, once: the module runs on one worker
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("docs-site")]

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1"]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                          str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert res.returncode == 0, res.stderr[-3000:]
    return out


class _Refs(HTMLParser):
    """Links, resources and element ids of one page."""

    def __init__(self):
        super().__init__()
        self.links, self.resources, self.ids = [], [], set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if a.get("id"):
            self.ids.add(a["id"])
        if tag == "a" and a.get("href") is not None:
            self.links.append(a["href"])
        if tag in ("script", "img", "iframe", "source") and a.get("src"):
            self.resources.append(a["src"])
        if tag == "link" and a.get("href"):
            self.resources.append(a["href"])


@functools.cache
def _parse(path: Path) -> _Refs:
    p = _Refs()
    p.feed(path.read_text(errors="replace"))
    return p


def _html_pages(site: Path) -> list[Path]:
    return sorted(site.rglob("*.html"))


def _pages_of_the_nav() -> list[str]:
    """The built path of each page in mkdocs.yml's nav (use_directory_urls is off)."""
    import yaml

    class _Loader(yaml.SafeLoader):  # mkdocs.yml may hold !ENV and python tags
        pass

    _Loader.add_multi_constructor("", lambda loader, suffix, node: None)
    nav = yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=_Loader)["nav"]

    def walk(item):
        if isinstance(item, str):
            yield item
        elif isinstance(item, dict):
            for v in item.values():
                yield from walk(v)
        elif isinstance(item, list):
            for v in item:
                yield from walk(v)

    return [p[:-3] + ".html" for p in walk(nav)]


def test_every_page_of_the_docs_folder_is_in_the_nav(site):
    listed = _pages_of_the_nav()
    nav = set(listed)
    assert len(listed) == len(nav), sorted(p for p in nav if listed.count(p) > 1)  # once each
    sources = {str(p.relative_to(ROOT / "docs"))[:-3] + ".html"
               for p in (ROOT / "docs").rglob("*.md")}
    assert sources == nav, (sources - nav, nav - sources)
    assert all((site / p).is_file() for p in nav)


def broken_links(site: Path) -> tuple[int, list[str]]:
    """Every internal href and src of the built pages: (how many, those that lead nowhere)."""
    broken, checked = [], 0
    for page in _html_pages(site):
        for href in _parse(page).links + _parse(page).resources:
            url = urlsplit(href)
            if url.scheme or url.netloc or href.startswith(("mailto:", "data:")):
                continue
            base = site if url.path.startswith("/") else page.parent  # 404.html: from the root
            target = (base / unquote(url.path).lstrip("/")).resolve() if url.path else page
            if target.is_dir():
                target = target / "index.html"
            checked += 1
            if not target.is_file():
                broken.append(f"{page.relative_to(site)}: {href} (no file)")
            elif url.fragment and target.suffix == ".html" \
                    and unquote(url.fragment) not in _parse(target).ids:
                broken.append(f"{page.relative_to(site)}: {href} (no anchor)")
    return checked, broken


def test_no_internal_link_or_anchor_is_broken(site):
    checked, broken = broken_links(site)
    assert checked > 500  # the nav alone links every page from every page
    assert not broken, "\n".join(broken)


def test_the_link_checker_sees_a_missing_page_and_a_missing_anchor(tmp_path):
    (tmp_path / "a.html").write_text('<a href="b.html#here">b</a><a href="c.html">c</a>'
                                     '<a href="b.html#there">ok</a><a href="#top">ok</a>'
                                     '<img src="img/x.png"><a href="https://example.org/">x</a>')
    (tmp_path / "b.html").write_text('<h1 id="there">b</h1>')
    assert broken_links(tmp_path) == (5, ["a.html: b.html#here (no anchor)",
                                          "a.html: c.html (no file)",
                                          "a.html: #top (no anchor)",
                                          "a.html: img/x.png (no file)"])


def test_no_page_loads_anything_from_outside_the_site(site):
    outside = [(str(p.relative_to(site)), r) for p in _html_pages(site)
               for r in _parse(p).resources if urlsplit(r).scheme or r.startswith("//")]
    assert not outside


# --- in the browser -------------------------------------------------------------------------

class _Chromium:
    """Headless Chromium driven by the DevTools protocol over a pipe."""

    def __init__(self, profile: Path):
        assert CHROMIUM, "headless Chromium is missing: scripts/setup-system.sh installs it"
        r3, w3 = os.pipe()  # Chromium reads commands on its fd 3
        r4, w4 = os.pipe()  # and writes answers and events on its fd 4

        # bash puts the two ends onto 3 and 4 and closes the originals before it
        # becomes Chromium: no Python code runs in the child (JAX's threads and fork)
        a, b = fcntl.fcntl(r3, fcntl.F_DUPFD, 10), fcntl.fcntl(w4, fcntl.F_DUPFD, 10)
        redirect = f'exec "$0" "$@" 3<&{a} 4>&{b} {a}<&- {b}>&-'
        self.proc = subprocess.Popen(
            ["bash", "-c", redirect, CHROMIUM, *FLAGS, f"--user-data-dir={profile}",
             "--remote-debugging-pipe", "about:blank"], pass_fds=(a, b),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(a)
        os.close(b)
        os.close(r3)
        os.close(w4)
        self.w, self.r = os.fdopen(w3, "wb", buffering=0), os.fdopen(r4, "rb", buffering=0)
        self.buf, self.n, self.events = b"", 0, []
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.send("Target.attachToTarget",
                                 {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Network"):
            self.send(f"{domain}.enable", session=self.session)

    def send(self, method, params=None, session=None):
        self.n += 1
        msg = {"id": self.n, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self.w.write(json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self.buf:
                chunk = self.r.read(1 << 16)
                assert chunk, "Chromium closed its DevTools pipe"
                self.buf += chunk
            raw, self.buf = self.buf.split(b"\0", 1)
            answer = json.loads(raw)
            if answer.get("id") == self.n:
                assert "error" not in answer, (method, answer["error"])
                return answer["result"]
            self.events.append(answer)

    def evaluate(self, expression):
        res = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True},
                        session=self.session)
        return res["result"].get("value")

    def load(self, url, until="document.readyState === 'complete'", timeout=30.0):
        self.send("Page.navigate", {"url": url}, session=self.session)
        return self.wait(until, timeout)

    def wait(self, condition, timeout=30.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = self.evaluate(condition)
            if value:
                return value
            time.sleep(0.1)
        raise AssertionError(f"not within {timeout} s: {condition}")

    def close(self):
        self.proc.kill()
        self.proc.wait()


@pytest.fixture(scope="module")
def served(site):
    handler = functools.partial(_QuietHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    b = _Chromium(tmp_path_factory.mktemp("profile"))
    yield b
    b.close()


def test_every_page_renders_offline_without_a_script_error(served, browser):
    for page in _pages_of_the_nav():
        browser.events.clear()
        heading = browser.load(f"{served}/{page}",
                               "document.readyState === 'complete' && "
                               "(document.querySelector('article h1') || {}).textContent")
        assert heading.strip(), page
        # the article has content beyond its heading, and the nav is there
        assert browser.evaluate("document.querySelector('article').innerText.length") > 200, page
        assert browser.evaluate("document.querySelectorAll('nav a').length") > 10, page
        time.sleep(0.2)  # let late requests and errors arrive
        browser.evaluate("1")
        errors = [e["params"] for e in browser.events
                  if e.get("method") == "Runtime.exceptionThrown"]
        assert not errors, (page, errors)
        requests = [e["params"]["request"]["url"] for e in browser.events
                    if e.get("method") == "Network.requestWillBeSent"]
        assert requests and all(u.startswith((served, "data:")) for u in requests), (page, requests)


def _search(browser, served, query):
    """Material's search for ``query`` (its ``?q=`` opens the search with it): result links."""
    browser.load(f"{served}/index.html?q={query}",
                 "document.readyState === 'complete' && "
                 "!/Initializing/.test((document.querySelector('.md-search-result__meta')"
                 " || {}).textContent || 'Initializing')", timeout=60)
    meta = browser.evaluate("document.querySelector('.md-search-result__meta').textContent")
    links = browser.evaluate("[...document.querySelectorAll('.md-search-result__item a')]"
                             ".map(a => a.getAttribute('href'))")
    return meta.strip(), links


def test_search_finds_the_pages_that_hold_a_term(served, browser):
    meta, links = _search(browser, served, "latency_budget_s")
    assert "matching" in meta and links, meta
    pages = {urlsplit(h).path.rsplit("/", 1)[-1] for h in links}
    assert {"controllers.html", "scenarios.html"} <= pages, pages
    meta, links = _search(browser, served, "MujocoController")
    assert any("your-vehicle.html" in h for h in links), links


def test_search_finds_nothing_for_a_term_that_is_nowhere(served, browser):
    meta, links = _search(browser, served, "zzqxjvwk")
    assert not links and "No matching" in meta, meta
