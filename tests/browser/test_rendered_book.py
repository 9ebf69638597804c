"""The rendered book, checked in a real browser (headless Chromium).

Runs after ``dynlcd book build`` (``make test`` does both). Every page is
opened from a server on localhost; a page fails on a console error, an image
that did not load, math that MathJax did not render, or an internal link to a
missing page or anchor. Screenshots of the front page and of one chapter are
saved to ``_build/screenshots`` (CI artefacts).

Needs Debian's ``chromium`` and ``chromium-driver``; without them the tests
skip, except under CI (``CI=true``), where they fail.
"""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import threading
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urldefrag, urlparse

import pytest

ROOT = Path(__file__).resolve().parents[2]
HTML = ROOT / "_build" / "html"
SHOTS = ROOT / "_build" / "screenshots"
SKIP_DIRS = {"_static", "_sources", "_images", "_sphinx_design_static"}
SKIP_PAGES = {"genindex.html", "search.html"}


def _pages() -> list[Path]:
    if not (HTML / "index.html").is_file():
        return []
    return sorted(
        p for p in HTML.rglob("*.html")
        if not (set(p.relative_to(HTML).parts) & SKIP_DIRS) and p.name not in SKIP_PAGES
    )


PAGES = _pages()


def _need(what: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"{what} (required under CI)")
    pytest.skip(what)


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.hrefs, self.ids, self.srcs = [], set(), []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and a.get("href"):
            self.hrefs.append(a["href"])
        if tag == "img" and a.get("src"):
            self.srcs.append(a["src"])


@functools.cache
def _parse(path: Path) -> _Links:
    p = _Links()
    p.feed(path.read_text(errors="replace"))
    return p


def test_book_was_built():
    if not PAGES:
        _need(f"no rendered book at {HTML}: run `dynlcd book build` first")
    assert len(PAGES) >= 3


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(HTML)))
def test_internal_links_and_images_resolve(page):
    parsed = _parse(page)
    broken = []
    for href in parsed.hrefs:
        url = urlparse(href)
        if url.scheme or href.startswith(("mailto:", "//", "javascript:")):
            continue
        target_path, anchor = urldefrag(unquote(href))
        target = (page.parent / target_path).resolve() if target_path else page
        if target.is_dir():
            target = target / "index.html"
        if not target.is_file():
            broken.append(f"{href} (no file)")
        elif anchor and target.suffix == ".html" and anchor not in _parse(target).ids:
            broken.append(f"{href} (no anchor #{anchor})")
    for src in parsed.srcs:
        if not urlparse(src).scheme and not src.startswith("data:"):
            if not (page.parent / unquote(src.split("?")[0])).is_file():
                broken.append(f"img {src} (no file)")
    assert not broken, f"{page.relative_to(HTML)}: broken internal links: {broken}"


def _serve(directory: Path):
    handler = functools.partial(_QuietHandler, directory=str(directory))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd, f"http://127.0.0.1:{httpd.server_address[1]}"


@pytest.fixture(scope="module")
def server():
    httpd, url = _serve(HTML)
    yield url
    httpd.shutdown()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_bin = shutil.which("chromedriver")
    if not chromium or not driver_bin:
        _need("headless Chromium and chromedriver not found (Debian: apt-get install chromium chromium-driver)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--window-size=1280,900", f"--user-data-dir={tmp_path_factory.mktemp('chromium')}"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_bin), options=opts)
    driver.set_page_load_timeout(300)  # local files; a loaded machine only makes it slower
    yield driver
    driver.quit()


_WAIT_MATHJAX = """
const done = arguments[arguments.length - 1];
if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
  MathJax.startup.promise.then(() => done(true), () => done(false));
} else { done(null); }
"""

_UNRENDERED_MATH = """
const bad = [];
document.querySelectorAll('.math').forEach(el => { if (!el.querySelector('mjx-container')) bad.push(el.textContent.slice(0, 60)); });
const main = document.querySelector('main') || document.body;
const clone = main.cloneNode(true);
clone.querySelectorAll('pre, code, script, style, mjx-container').forEach(el => el.remove());
const text = clone.textContent;
for (const m of text.matchAll(/(\\$\\$|\\\\\\(|\\\\\\[)/g)) { bad.push(text.slice(Math.max(0, m.index - 20), m.index + 40)); }
return bad;
"""

_BROKEN_IMAGES = "return Array.from(document.images).filter(i => !i.complete || i.naturalWidth === 0).map(i => i.src);"


def page_problems(browser, url: str) -> list[str]:
    """Console errors, images that did not load and unrendered math on one page."""
    browser.get_log("browser")  # drop messages of earlier pages
    browser.get(url)
    browser.set_script_timeout(120)
    problems = []
    if browser.execute_async_script(_WAIT_MATHJAX) is False:
        problems.append("MathJax failed to start")
    problems += [f"console: {e['message']}" for e in browser.get_log("browser")
                 if e["level"] == "SEVERE" and "favicon.ico" not in e["message"]]
    problems += [f"image not loaded: {src}" for src in browser.execute_script(_BROKEN_IMAGES)]
    problems += [f"math not rendered: {m!r}" for m in browser.execute_script(_UNRENDERED_MATH)]
    return problems


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(HTML)))
def test_page_renders_in_chromium(page, server, browser):
    rel = page.relative_to(HTML).as_posix()
    problems = page_problems(browser, f"{server}/{rel}")
    assert not problems, f"{rel}: {problems}"


def test_checker_catches_a_broken_page(browser, tmp_path):
    (tmp_path / "bad.html").write_text(
        "<html><body><main><p>Inline \\(x^2\\) left as text.</p>"
        "<span class='math'>\\(y\\)</span><img src='missing.png'>"
        "<script>console.error('boom')</script></main></body></html>"
    )
    httpd, url = _serve(tmp_path)
    try:
        problems = page_problems(browser, f"{url}/bad.html")
    finally:
        httpd.shutdown()
    text = " ".join(problems)
    assert "boom" in text and "missing.png" in text and "math not rendered" in text, problems


def test_screenshots(server, browser):
    if not PAGES:
        _need("no rendered book")
    SHOTS.mkdir(parents=True, exist_ok=True)
    chapter = next((p for p in PAGES if p.parent.name == "notebooks" and _parse(p).srcs), PAGES[0])
    for name, page in (("front", HTML / "index.html"), ("chapter", chapter)):
        browser.get(f"{server}/{page.relative_to(HTML).as_posix()}")
        browser.execute_async_script(_WAIT_MATHJAX)
        out = SHOTS / f"{name}.png"
        assert browser.save_screenshot(str(out)), f"could not save {out}"
        assert out.stat().st_size > 10_000, f"{out} looks empty"
