"""The book (``docs/book``): it builds warning-free with every notebook executed, every public name has an API
page, every notebook page links its sources, every internal link and anchor resolves, and nothing is fetched
from outside the site (checked statically here; ``test_book_browser.py`` checks the same pages in Chromium).

Ground truth is independent of the book's own extension: the public names are read from the package's
``__all__`` at test time, the pages' ids and links from the built HTML, the sources from ``notebooks/``.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

import qpcontrol

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted(p.stem for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.py"))
#: building-block modules documented besides the packages (qpcontrol's docstring sends readers to them)
API_MODULES = ("qpcontrol.gaussian", "qpcontrol.linalg", "qpcontrol.tolerances")
#: seconds one notebook may take to execute (the issue's target; tests/test_notebooks.py uses the same)
NOTEBOOK_BUDGET = 60.0


class _Page(HTMLParser):
    """The ids, links and loaded resources of one HTML page."""

    RESOURCE = {"script": "src", "img": "src", "iframe": "src", "source": "src", "audio": "src", "video": "src",
                "embed": "src", "object": "data"}

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.ids: set[str] = set()
        self.links: list[str] = []
        self.resources: list[str] = []
        self.api_objects: set[str] = set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and "name" in a:
            self.ids.add(a["name"])
        if tag == "a" and a.get("href"):
            self.links.append(a["href"])
        if tag in self.RESOURCE and a.get(self.RESOURCE[tag]):
            self.resources.append(a[self.RESOURCE[tag]])
        if tag == "link" and a.get("href") and set((a.get("rel") or "").split()) & {"stylesheet", "icon", "preload",
                                                                                    "modulepreload", "manifest"}:
            self.resources.append(a["href"])
        if tag == "dt" and "sig-object" in (a.get("class") or "").split() and "id" in a:
            self.api_objects.add(a["id"])


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


@pytest.fixture(scope="module")
def site(built_book) -> Path:
    return built_book.require()


@pytest.fixture(scope="module")
def pages(site) -> dict[Path, _Page]:
    return {p: _parse(p) for p in sorted(site.rglob("*.html"))}


def test_book_builds_warning_free(built_book):
    """``sphinx -W``: any warning, cell error or stderr output of a cell would have failed the build."""
    built_book.require()
    assert not built_book.warnings.strip(), built_book.warnings[-4000:]


def test_every_notebook_executed_at_build_time(site):
    """The build's execution table lists every notebook as executed afresh (method "force"), succeeded, and
    within the issue's per-notebook budget: with the build's own failure on errors and stderr, and the figure
    check below, this covers what ``tests/test_notebooks.py::test_notebook_runs`` checks (a second execution)."""
    page = (site / "build-report.html").read_text(encoding="utf-8")
    report = page[page.index("<tbody"):page.index("</tbody>")]  # the execution table, not the navigation
    rows = re.findall(r'href="notebooks/([^"#]+)\.html".*?</tr>', report, flags=re.S)
    assert sorted(rows) == NOTEBOOKS
    for name in NOTEBOOKS:
        row = re.search(rf'href="notebooks/{re.escape(name)}\.html".*?</tr>', report, flags=re.S).group(0)
        modified, method, runtime, status = re.findall(r"<td><p>(.*?)</p></td>", row, flags=re.S)  # after the link
        assert method == "force" and status == "✅", f"{name}: {method}, {status} ({modified})"
        assert float(runtime) < NOTEBOOK_BUDGET, f"{name} ran {runtime} s (budget {NOTEBOOK_BUDGET} s)"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_page_links_its_sources_and_shows_figures(site, pages, name):
    html = site / "notebooks" / f"{name}.html"
    page = pages[html]
    for suffix in (".ipynb", ".py"):
        assert f"{name}{suffix}" in page.links, f"{name}.html does not link {name}{suffix}"
        copied = site / "notebooks" / f"{name}{suffix}"
        assert copied.read_bytes() == (ROOT / "notebooks" / f"{name}{suffix}").read_bytes()
    images = [r for r in page.resources if re.search(r"\.(png|svg|jpe?g)$|^data:image/", r)]
    assert images, f"{name}.html shows no figure"
    if not name.startswith("10_"):  # every chapter (not the QA appendix) has an interactive figure on its parameter
        assert '<div class="qpc-interactive"' in html.read_text(encoding="utf-8"), f"{name} has no interactive figure"


def _internal(page_path: Path, href: str, site: Path) -> tuple[Path, str] | None:
    parts = urlsplit(href)
    if parts.scheme or parts.netloc or href.startswith("mailto:"):
        return None
    target = page_path if not parts.path else (page_path.parent / unquote(parts.path)).resolve()
    if target.is_dir():
        target = target / "index.html"
    return target, unquote(parts.fragment)


def test_every_internal_link_and_anchor_resolves(site, pages):
    """Every relative link names a file of the site; a link with a fragment names an id on the target page.

    This covers the notebooks' errata links (``../docs/errata.md#e13`` becomes ``docs/errata.html#e13``).
    """
    broken = []
    for path, page in pages.items():
        for href in page.links:
            internal = _internal(path, href, site)
            if internal is None:
                continue
            target, fragment = internal
            if not target.is_file() or site.resolve() not in target.resolve().parents:
                broken.append(f"{path.relative_to(site)}: {href} (no such file)")
            elif fragment and target.suffix == ".html":
                ids = pages[target].ids if target in pages else _parse(target).ids
                if fragment not in ids:
                    broken.append(f"{path.relative_to(site)}: {href} (no id {fragment!r})")
    assert not broken, "\n".join(broken[:40])


def test_errata_page_has_every_entry_anchor(site, pages):
    errata = (ROOT / "docs" / "errata.md").read_text(encoding="utf-8")
    anchors = set(re.findall(r'<a\s+(?:id|name)="([^"]+)"', errata))
    assert anchors, "docs/errata.md has no entry anchors"
    missing = anchors - pages[site / "docs" / "errata.html"].ids
    assert not missing, f"docs/errata.html lacks the anchors {sorted(missing)}"


_REMOTE = re.compile(r"^(?:[a-z][a-z0-9+.-]*:)?//", re.I)


def test_site_loads_nothing_from_outside(site, pages):
    """No page loads a script, style, image or frame by URL, and no style sheet imports or loads one."""
    remote = [f"{p.relative_to(site)}: {r}" for p, page in pages.items() for r in page.resources if _REMOTE.match(r)]
    for css in site.rglob("*.css"):
        for ref in re.findall(r"""(?:url\(\s*['"]?|@import\s+['"])([^'")\s]+)""", css.read_text(encoding="utf-8")):
            if _REMOTE.match(ref):
                remote.append(f"{css.relative_to(site)}: {ref}")
    assert not remote, "\n".join(remote[:40])
    mathjax = site / "_static" / "mathjax"
    assert (mathjax / "tex-chtml.js").is_file(), "MathJax is not shipped inside the site"
    assert list(mathjax.rglob("*.woff*")), "MathJax's fonts are not shipped inside the site"
    loads = {r.split("?")[0] for page in pages.values() for r in page.resources}
    assert any(r.endswith("_static/mathjax/tex-chtml.js") for r in loads), "no page loads the bundled MathJax"


def public_namespaces() -> list[str]:
    """``qpcontrol``, each public subpackage with an ``__all__``, and ``API_MODULES``: read now, not copied."""
    names = ["qpcontrol"]
    for info in pkgutil.walk_packages(qpcontrol.__path__, "qpcontrol."):
        if info.ispkg and not any(part.startswith("_") for part in info.name.split(".")):
            if hasattr(importlib.import_module(info.name), "__all__"):
                names.append(info.name)
    return names + [m for m in API_MODULES if m not in names]


def _resolve(dotted: str):
    module, _, attr = dotted.rpartition(".")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError):
        return None


def names_without_page(documented: set[str], namespaces: list[str]) -> list[str]:
    """The public names (``ns.name`` for each name of each namespace's ``__all__``) that no API page documents.

    A name counts as documented if its dotted name has a page, or (for a class or function exported from
    several places) if the same object has a page under another of its names.
    """
    by_object = {}
    for dotted in documented:
        obj = _resolve(dotted)
        if inspect.isclass(obj) or inspect.isroutine(obj):
            by_object.setdefault(id(obj), dotted)
    missing = []
    for ns in namespaces:
        module = importlib.import_module(ns)
        for name in module.__all__:
            obj = getattr(module, name)
            shared = inspect.isclass(obj) or inspect.isroutine(obj)
            if f"{ns}.{name}" not in documented and not (shared and id(obj) in by_object):
                missing.append(f"{ns}.{name}")
    return missing


def _documented(site: Path, pages: dict[Path, _Page]) -> set[str]:
    return {obj for path, page in pages.items() if path.is_relative_to(site / "api") for obj in page.api_objects}


def test_every_public_name_has_an_api_page(site, pages):
    namespaces = public_namespaces()
    assert namespaces[0] == "qpcontrol" and "qpcontrol.qp" in namespaces
    documented = _documented(site, pages)
    missing = names_without_page(documented, namespaces)
    assert not missing, f"public names without an API page: {missing}"


def test_api_check_rejects_a_name_without_page(site, pages):
    """The coverage check is not vacuous: drop one page's object and it reports exactly that name."""
    documented = _documented(site, pages)
    assert "qpcontrol.riccati" in documented
    assert names_without_page(documented - {"qpcontrol.riccati"}, ["qpcontrol"]) == ["qpcontrol.riccati"]


def test_api_pages_show_the_docstrings_equations(site):
    """A docstring's ``.. math::`` block and :math: roles reach the page as MathJax input, with their numbers."""
    page = (site / "api" / "name" / "qpcontrol.riccati.html").read_text(encoding="utf-8")
    assert "eqs. 19-27" in page and 'class="math notranslate nohighlight"' in page
    module = (site / "api" / "module" / "qpcontrol.laws.lqg.riccati.html").read_text(encoding="utf-8")
    assert '<div class="math notranslate nohighlight">' in module  # the recursion's display block
    assert r"K_t &amp;= S_t^{-1} B_t^\top V_{t+1} A_t" in module and "(eq. 24)" in module
