"""Every page of the built book in a real browser: headless Chromium (Debian's ``chromium``) through playwright.

Each page is opened from disk (``file://``, as a reader opens ``docs/_build/book/index.html`` without a server or
a network) and must: log no console error and raise no script error; make no request that leaves the machine
(every request is intercepted; anything but ``file:``/``data:``/``blob:`` and the loopback host is aborted and
fails the test) and load every resource it asks for; decode every image (``naturalWidth > 0``); typeset every
equation (each ``.math`` element holds MathJax output, and no raw ``\\(``, ``\\[`` or ``$$`` is left in the prose);
and every link into the site must name an existing file and, with a fragment, an id on that page.

Interactive figures follow one markup: a ``<div class="qpc-interactive">`` holding an ``<input type="range">``
and an ``<img>`` whose ``src`` the range switches between precomputed frames. Every one on every page is moved
with the keyboard (Home, then ArrowRight through its range, then End, as a reader would) and must show at least
two different frames, each of which decodes. Small fixture pages show that each check catches what it is for.

Without Chromium the tests skip with a message, except under CI (``CI`` set), where ``.ci/run`` installs it and
its absence is a failure.
"""

from __future__ import annotations

import base64
import os
from concurrent.futures import ThreadPoolExecutor
import shutil
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

sync_api = pytest.importorskip("playwright.sync_api", reason="the browser test needs the docs extra: "
                               "pip install -e '.[dev,notebooks,docs]'")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
LOCAL_SCHEMES = {"file", "data", "blob", "about"}
LOOPBACK = {"localhost", "127.0.0.1", "::1"}
#: milliseconds for one page to load (MathJax typesets ~100 equations on the longest pages in about a second)
PAGE_TIMEOUT = 30_000
#: a range control is stepped at most this many times between Home and End
MAX_STEPS = 60
#: browsers checking the book's pages side by side (one per core of the 2-core machines this runs on)
WORKERS = 2
LAUNCH_ARGS = ["--no-sandbox", "--disable-gpu"]


def _require_chromium() -> str:
    if Path(CHROMIUM).is_file() and os.access(CHROMIUM, os.X_OK):
        return CHROMIUM
    if os.environ.get("CI"):
        pytest.fail(f"Chromium is required under CI (.ci/run installs Debian's `chromium`); not found at {CHROMIUM}")
    pytest.skip("headless Chromium is not installed (apt-get install -y chromium); the browser test needs it")


@pytest.fixture(scope="module")
def browser():
    path = _require_chromium()
    with sync_api.sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=path, args=LAUNCH_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


def is_local(url: str) -> bool:
    parts = urlsplit(url)
    return parts.scheme in LOCAL_SCHEMES or (parts.scheme in {"http", "https", "ws", "wss"}
                                             and parts.hostname in LOOPBACK)


@dataclass
class PageReport:
    """What one page did in the browser; ``problems()`` lists every failed check."""

    url: str
    console_errors: list[str] = field(default_factory=list)
    outside_requests: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)
    broken_images: list[str] = field(default_factory=list)
    untypeset: list[str] = field(default_factory=list)
    raw_tex: list[str] = field(default_factory=list)
    interactive: list[str] = field(default_factory=list)
    widgets: int = 0
    equations: int = 0
    ids: set[str] = field(default_factory=set)
    links: list[str] = field(default_factory=list)

    def problems(self) -> list[str]:
        checks = [("console error", self.console_errors), ("request leaving the machine", self.outside_requests),
                  ("failed request", self.failed_requests), ("image that does not decode", self.broken_images),
                  ("equation not typeset", self.untypeset), ("raw TeX in the text", self.raw_tex),
                  ("interactive figure", self.interactive)]
        return [f"{what}: {item}" for what, items in checks for item in items]


_MATH_JS = r"""async () => {
  if (window.MathJax && MathJax.startup && MathJax.startup.promise) { await MathJax.startup.promise; }
  await document.fonts.ready;  // the fonts MathJax asked for: leaving the page earlier aborts their requests
  const math = [...document.querySelectorAll('span.math, div.math')];
  const untypeset = math.filter(e => !e.querySelector('mjx-container')).map(e => e.textContent.slice(0, 80));
  const raw = [];
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  while (walker.nextNode()) {
    const node = walker.currentNode;
    if (node.parentElement.closest('pre, code, script, style, textarea, mjx-container, mjx-assistive-mml')) continue;
    if (/\\\(|\\\[|\$\$/.test(node.textContent)) raw.push(node.textContent.trim().slice(0, 80));
  }
  return {count: math.length, untypeset, raw};
}"""

_IMAGES_JS = """async () => {
  const images = [...document.images];
  images.forEach(i => { i.loading = 'eager'; });
  await Promise.all(images.map(i => i.decode().catch(() => null)));
  return images.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => (i.currentSrc || i.src).slice(0, 100));
}"""

_DOM_JS = """() => ({
  ids: [...document.querySelectorAll('[id]')].map(e => e.id)
        .concat([...document.querySelectorAll('a[name]')].map(e => e.name)),
  links: [...document.querySelectorAll('a[href]')].map(a => a.href),
})"""

_FRAME_JS = "i => i.decode().then(() => [i.getAttribute('src'), i.naturalWidth]).catch(() => [i.getAttribute('src'), 0])"


def exercise_interactive(page) -> tuple[int, list[str]]:
    """Move every ``.qpc-interactive`` range through its values; return the count and the failures."""
    widgets = page.locator(".qpc-interactive")
    failures = []
    for k in range(widgets.count()):
        widget = widgets.nth(k)
        slider, image = widget.locator('input[type="range"]'), widget.locator("img")
        if slider.count() != 1 or image.count() != 1:
            failures.append(f"#{k}: needs one range input and one img, has {slider.count()} and {image.count()}")
            continue
        widget.scroll_into_view_if_needed()
        slider.focus()
        frames = [tuple(image.evaluate(_FRAME_JS))]
        page.keyboard.press("Home")
        frames.append(tuple(image.evaluate(_FRAME_JS)))
        for _ in range(MAX_STEPS):
            before = slider.input_value()
            page.keyboard.press("ArrowRight")
            if slider.input_value() == before:
                break
            frames.append(tuple(image.evaluate(_FRAME_JS)))
        page.keyboard.press("End")
        frames.append(tuple(image.evaluate(_FRAME_JS)))
        undecoded = [src[:60] for src, width in frames if not width]
        if undecoded:
            failures.append(f"#{k}: frames that do not decode: {undecoded[:3]}")
        if len({src for src, _ in frames}) < 2:
            failures.append(f"#{k}: moving the range from {slider.get_attribute('min')} to "
                            f"{slider.get_attribute('max')} never changed the image")
    return widgets.count(), failures


class PageChecker:
    """One browser context and tab, every request intercepted; ``check(url)`` opens a page and runs every check.

    The tab is reused from page to page (a fresh context per page costs more than the page itself here); the
    listeners report into the current page's ``PageReport``.
    """

    def __init__(self, browser) -> None:
        self.context = browser.new_context(viewport={"width": 1200, "height": 1600}, service_workers="block")
        self.context.route("**/*", self._guard)
        self.page = self.context.new_page()
        self.report = PageReport("")
        self.page.on("console", lambda m: m.type == "error" and self.report.console_errors.append(m.text[:300]))
        self.page.on("pageerror", lambda e: self.report.console_errors.append(f"uncaught: {e}"[:300]))
        self.page.on("request", lambda r: is_local(r.url) or self._outside(r.url))
        self.page.on("requestfailed", lambda r: is_local(r.url) and self.report.failed_requests.append(
            f"{r.url[:120]} ({r.failure})"))

    def _outside(self, url: str) -> None:
        if url not in self.report.outside_requests:
            self.report.outside_requests.append(url)

    def _guard(self, route) -> None:
        if is_local(route.request.url):
            route.continue_()
        else:
            self._outside(route.request.url)
            route.abort()

    def check(self, url: str) -> PageReport:
        report = self.report = PageReport(url)
        page = self.page
        page.goto("about:blank")
        page.goto(url, wait_until="load", timeout=PAGE_TIMEOUT)
        math = page.evaluate(_MATH_JS)
        report.equations, report.untypeset, report.raw_tex = math["count"], math["untypeset"], math["raw"]
        report.broken_images = page.evaluate(_IMAGES_JS)
        report.widgets, report.interactive = exercise_interactive(page)
        dom = page.evaluate(_DOM_JS)
        report.ids, report.links = set(dom["ids"]), dom["links"]
        page.evaluate("async () => { await document.fonts.ready; }")  # what the checks' clicks made it load
        return report

    def close(self) -> None:
        self.context.close()


@pytest.fixture(scope="module")
def checker(browser):
    checker = PageChecker(browser)
    try:
        yield checker
    finally:
        checker.close()


# ---- the checks catch what they are for (fixture pages in the interactive-figure markup) ----------------------

def _png(rgb: tuple[int, int, int], size: int = 8) -> str:
    """A solid ``size``×``size`` PNG as a data URL (written byte by byte: no imaging library involved)."""
    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    rows = b"".join(b"\x00" + bytes(rgb) * size for _ in range(size))
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", size, size, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))
    return "data:image/png;base64," + base64.b64encode(png).decode()


def _widget(frames: list[str], wired: bool) -> str:
    script = ("<script>(function(){const d=document.currentScript.parentElement;const f=" + repr(frames) +
              ";const r=d.querySelector('input');const i=d.querySelector('img');"
              "r.addEventListener('input',()=>{i.src=f[+r.value];});})();</script>") if wired else ""
    return (f'<div class="qpc-interactive"><img src="{frames[0]}" alt="frame">'
            f'<input type="range" min="0" max="{len(frames) - 1}" step="1" value="0">{script}</div>')


def _fixture(tmp_path: Path, name: str, body: str) -> str:
    path = tmp_path / f"{name}.html"
    path.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>{name}</title></head>"
                    f"<body>{body}</body></html>", encoding="utf-8")
    return path.as_uri()


def test_interactive_fixture_passes_and_dead_control_fails(checker, tmp_path):
    frames = [_png((200, 30, 30)), _png((30, 200, 30)), _png((30, 30, 200))]
    good = checker.check(_fixture(tmp_path, "good", _widget(frames, wired=True)))
    assert good.widgets == 1 and not good.problems(), good.problems()
    dead = checker.check(_fixture(tmp_path, "dead", _widget(frames, wired=False)))
    assert dead.widgets == 1 and any("never changed the image" in p for p in dead.interactive), dead.problems()
    broken = checker.check(_fixture(tmp_path, "broken", _widget([frames[0], "data:image/png;base64,AAAA"],
                                                                      wired=True)))
    assert any("do not decode" in p for p in broken.interactive), broken.problems()


def test_checks_catch_remote_requests_errors_images_and_raw_tex(checker, tmp_path):
    remote = checker.check(_fixture(tmp_path, "remote",
                                          '<script src="https://cdn.jsdelivr.net/npm/mathjax@4/tex-mml-chtml.js">'
                                          "</script><p>x</p>"))
    assert remote.outside_requests == ["https://cdn.jsdelivr.net/npm/mathjax@4/tex-mml-chtml.js"]
    bad = checker.check(_fixture(tmp_path, "bad", '<img src="missing.png" alt="x"><p>$$x^2$$</p>'
                                       '<span class="math">\\(x\\)</span><script>console.error("boom")</script>'))
    assert any("boom" in e for e in bad.console_errors)
    assert bad.broken_images and bad.failed_requests
    assert bad.untypeset == ["\\(x\\)"] and any("$$x^2$$" in t for t in bad.raw_tex)


# ---- the book ---------------------------------------------------------------------------------------------

def _target(link: str, site: Path) -> tuple[Path, str] | None:
    parts = urlsplit(link)
    if parts.scheme != "file":
        return None
    path = Path(unquote(parts.path))
    return (path / "index.html" if path.is_dir() else path), unquote(parts.fragment)


def check_pages(paths: list[Path]) -> dict[Path, PageReport]:
    """Check ``paths`` in ``WORKERS`` browsers side by side, each in its own thread with its own playwright."""
    executable = _require_chromium()

    def work(chunk: list[Path]) -> dict[Path, PageReport]:
        with sync_api.sync_playwright() as pw:
            chromium = pw.chromium.launch(executable_path=executable, args=LAUNCH_ARGS)
            try:
                checker = PageChecker(chromium)
                return {p: checker.check(p.as_uri()) for p in chunk}
            finally:
                chromium.close()

    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        futures = [pool.submit(work, paths[k::WORKERS]) for k in range(WORKERS)]
        reports = {}
        for future in futures:
            reports.update(future.result())
    return dict(sorted(reports.items()))


def test_every_page_in_chromium(built_book):
    site = built_book.require().resolve()
    reports = check_pages(sorted(site.rglob("*.html")))
    problems = [f"{p.relative_to(site)}: {msg}" for p, r in reports.items() for msg in r.problems()]
    for path, report in reports.items():
        for link in report.links:
            target = _target(link, site)
            if target is None:
                continue
            file, fragment = target
            if site not in file.parents or not file.is_file():
                problems.append(f"{path.relative_to(site)}: link to a missing file {link}")
            elif fragment and file in reports and fragment not in reports[file].ids:
                problems.append(f"{path.relative_to(site)}: link to a missing anchor {link}")
    assert not problems, f"{len(problems)} problems on {len(reports)} pages:\n" + "\n".join(problems[:60])
    notebook_pages = [r for p, r in reports.items() if p.parent.name == "notebooks"]
    assert notebook_pages and all(r.equations for r in notebook_pages), "a notebook page shows no equation"
    assert sum(r.equations for r in reports.values()) > 500
