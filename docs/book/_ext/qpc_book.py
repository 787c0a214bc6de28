"""Sphinx extension of the qpcontrol book: the API pages, the errata anchors and the notebooks' source links.

- **API reference.** At ``builder-inited`` one page is written for every public name: the names of
  ``qpcontrol.__all__``, of every public subpackage's ``__all__`` and of the building-block modules the
  top-level docstring sends readers to (``API_MODULES``), read at build time.  A name exported from several
  namespaces (``qpcontrol.QP`` and ``qpcontrol.qp.QP``) gets one page, under the first namespace that exports
  it; cross-references to its other names are resolved to that page.  Each namespace page lists its
  ``__all__``; each defining module gets a page with its docstring (where the derivations and the equation
  numbers are).  The generated sources go to ``api/ns/``, ``api/module/`` and ``api/name/`` (not committed).
- **Errata anchors.** ``docs/errata.md`` marks its entries with ``<a id="e7"></a>`` (GitHub's anchors);
  they become MyST targets, so the notebooks' links ``../docs/errata.md#e7`` resolve in the book as on GitHub.
- **Source links.** Each notebook page starts with links to its ``.ipynb`` (the committed notebook, as a student
  opens it in Jupyter) and its jupytext ``.py``; both are copied beside the page.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from sphinx.application import Sphinx
from sphinx.util import logging

logger = logging.getLogger(__name__)

#: top-level modules whose ``__all__`` the API reference documents besides the packages (the building blocks
#: that ``qpcontrol``'s docstring says are read from their modules).
API_MODULES = ("qpcontrol.gaussian", "qpcontrol.linalg", "qpcontrol.tolerances")
GENERATED = ("api/ns", "api/module", "api/name")


def api_namespaces() -> list[str]:
    """``qpcontrol``, its public subpackages that declare ``__all__`` (depth first), then ``API_MODULES``."""
    import qpcontrol

    names = ["qpcontrol"]
    for info in pkgutil.walk_packages(qpcontrol.__path__, "qpcontrol."):
        if info.ispkg and not any(part.startswith("_") for part in info.name.split(".")):
            if hasattr(importlib.import_module(info.name), "__all__"):
                names.append(info.name)
    return names + [m for m in API_MODULES if m not in names]


@dataclass
class _Entry:
    canonical: str  # the dotted name the page documents
    namespace: str
    name: str
    obj: object
    aliases: list[str] = field(default_factory=list)

    @property
    def directive(self) -> str:
        if inspect.isclass(self.obj):
            return "autoexception" if issubclass(self.obj, BaseException) else "autoclass"
        return "autofunction" if inspect.isroutine(self.obj) else "autodata"

    @property
    def module(self) -> str:
        """The module that defines the object (its namespace for data such as ``__version__``)."""
        mod = getattr(self.obj, "__module__", None) if self.directive != "autodata" else None
        return mod or self.namespace


def collect() -> tuple[list[str], dict[str, list[_Entry]], dict[str, str]]:
    """The namespaces, each namespace's entries (aliases included, in ``__all__`` order), alias → canonical."""
    namespaces = api_namespaces()
    by_identity: dict[object, _Entry] = {}
    listing: dict[str, list[_Entry]] = {}
    aliases: dict[str, str] = {}
    for ns in namespaces:
        module = importlib.import_module(ns)
        listing[ns] = []
        for name in module.__all__:
            obj = getattr(module, name)
            shared = inspect.isclass(obj) or inspect.isroutine(obj)
            key = id(obj) if shared else (ns, name)
            entry = by_identity.get(key)
            if entry is None:
                entry = by_identity[key] = _Entry(f"{ns}.{name}", ns, name, obj)
            else:
                entry.aliases.append(f"{ns}.{name}")
                aliases[f"{ns}.{name}"] = entry.canonical
            listing[ns].append(entry)
    return namespaces, listing, aliases


def _summary(obj: object) -> str:
    doc = inspect.getdoc(obj) if (inspect.isclass(obj) or inspect.isroutine(obj)) else None
    return doc.strip().split("\n\n")[0].replace("\n", " ") if doc else ""


def _title(text: str) -> str:
    return f"{text}\n{'=' * len(text)}\n"


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text(encoding="utf-8") != text:  # unchanged pages are not re-read
        path.write_text(text, encoding="utf-8")


def write_api_pages(srcdir: Path) -> dict[str, str]:
    """Write the API sources under ``srcdir/api``; return the alias map for cross-references."""
    namespaces, listing, aliases = collect()
    wanted: set[Path] = set()

    def emit(rel: str, text: str) -> None:
        path = srcdir / f"{rel}.rst"
        wanted.add(path)
        _write(path, text)

    entries = {e.canonical: e for ns in namespaces for e in listing[ns] if e.namespace == ns}
    modules: dict[str, list[_Entry]] = {}
    for entry in entries.values():
        modules.setdefault(entry.module, []).append(entry)

    for ns in namespaces:
        own = list({e.canonical: e for e in listing[ns] if e.namespace == ns}.values())
        lines = [_title(ns), f".. automodule:: {ns}\n   :no-members:\n", "Public names (``__all__``)",
                 "--------------------------\n"]
        for e in listing[ns]:
            summary = _summary(e.obj)
            lines.append(f"- :py:obj:`{e.name} <{e.canonical}>`" + (f" — {summary}" if summary else ""))
        lines.append("\n.. toctree::\n   :hidden:\n")
        lines += [f"   ../name/{e.canonical}" for e in own]
        if ns in modules and any(e.namespace != ns for e in modules[ns]):
            lines.append("\nAlso defined here: " + ", ".join(f":py:obj:`{e.canonical}`" for e in modules[ns]))
        emit(f"api/ns/{ns}", "\n".join(lines) + "\n")

    for mod, defined in sorted(modules.items()):
        if mod in namespaces:
            continue  # its docstring is on the namespace page
        lines = [_title(mod), f".. automodule:: {mod}\n   :no-members:\n", "Public names defined here",
                 "-------------------------\n"]
        lines += [f"- :py:obj:`{e.canonical}`" + (f" — {_summary(e.obj)}" if _summary(e.obj) else "") for e in defined]
        emit(f"api/module/{mod}", "\n".join(lines) + "\n")

    for entry in entries.values():
        where = (f":doc:`../ns/{entry.module}`" if entry.module in namespaces else f":doc:`../module/{entry.module}`")
        lines = [_title(entry.canonical), f".. currentmodule:: {entry.namespace}\n",
                 f".. {entry.directive}:: {entry.name}\n",
                 f"Defined in ``{entry.module}`` ({where}: the module's notes hold the derivation and the "
                 "equations of the notes it follows)."]
        if entry.aliases:
            lines.append("Also exported as " + ", ".join(f"``{a}``" for a in entry.aliases) + ".")
        emit(f"api/name/{entry.canonical}", "\n\n".join(lines) + "\n")

    for rel in GENERATED:  # drop the pages of names that are no longer public
        for stale in set((srcdir / rel).glob("*.rst")) - wanted:
            stale.unlink()
    return aliases


def _builder_inited(app: Sphinx) -> None:
    app.env.qpc_aliases = write_api_pages(Path(app.srcdir))  # type: ignore[attr-defined]


def _resolve_alias(app: Sphinx, env, node, contnode):
    """A reference to ``qpcontrol.qp.QP`` (an alias) resolves to the page of ``qpcontrol.QP``."""
    if node.get("refdomain") != "py":
        return None
    aliases: dict[str, str] = getattr(env, "qpc_aliases", {})
    target = node.get("reftarget", "")
    candidates = [target] + [f"{m}.{target}" for m in (node.get("py:module"),) if m]
    for name in candidates:
        if name in aliases:
            domain = env.domains["py"]
            return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], aliases[name], node,
                                       contnode)
    return None


_TYPE_OPTION = re.compile(r"^(\s+):type: (.+)$")


def _plain_attribute_types(app: Sphinx, what, name, obj, options, lines: list[str]) -> None:
    """Napoleon's ``.. attribute:: x`` / ``:type: ndarray, shape (n, n)``: the type as text, not parsed.

    Sphinx parses an attribute's ``:type:`` as a Python annotation and looks every word up (``shape``, ``n``,
    ``T`` are attributes of many classes, so the links would be ambiguous or wrong); the docstrings' types are
    prose ("ndarray, shape (n, m)"), so they are shown as written, in italics, in the attribute's description.
    """
    out: list[str] = []
    directive = ""
    for line in lines:
        if line.lstrip().startswith(".. "):
            directive = line.strip()
        match = _TYPE_OPTION.match(line)
        if match and directive.startswith(".. attribute::"):
            line = f"{match.group(1)}*{match.group(2).strip()}*"
        out.append(line)
    lines[:] = out


_ANCHOR = re.compile(r'^<a\s+(?:id|name)="([^"]+)"\s*></a>\s*$', flags=re.M)


def _errata_targets(app: Sphinx, docname: str, source: list[str]) -> None:
    """GitHub-style ``<a id="e7"></a>`` lines of the errata become MyST targets ``(e7)=``."""
    if docname == "docs/errata":
        source[0] = _ANCHOR.sub(r"(\1)=", source[0])


def _notebook_sources(app: Sphinx) -> list[Path]:
    return [Path(app.srcdir, f"{doc}.py") for doc in app.env.found_docs if doc.startswith("notebooks/")]


def _source_links(app: Sphinx, pagename: str, templatename: str, context: dict, doctree) -> None:
    if not pagename.startswith("notebooks/") or "body" not in context:
        return
    stem = pagename.split("/", 1)[1]
    links = (f'<p class="qpc-source">Run it yourself: <a href="{stem}.ipynb" download>{stem}.ipynb</a> '
             f'(the notebook for Jupyter, without outputs) · <a href="{stem}.py">{stem}.py</a> '
             '(its jupytext source).</p>\n')
    context["body"] = links + context["body"]


def _copy_sources(app: Sphinx, exception: Exception | None) -> None:
    if exception is not None or app.builder.format != "html":
        return
    out = Path(app.outdir, "notebooks")
    out.mkdir(parents=True, exist_ok=True)
    for py in _notebook_sources(app):
        for src in (py, py.with_suffix(".ipynb")):
            if src.exists():
                shutil.copyfile(src, out / src.name)
            else:
                logger.warning("qpc_book: %s is missing, its page links it", src)


def setup(app: Sphinx) -> dict:
    """Register the handlers (Sphinx's extension entry point)."""
    # MathJax on every page, not only on pages with equations: the navigation's chapter titles carry math
    # ("the ε → 0 limit") on every page.
    app.set_html_assets_policy("always")
    app.connect("builder-inited", _builder_inited)
    app.connect("missing-reference", _resolve_alias)
    app.connect("autodoc-process-docstring", _plain_attribute_types, priority=600)  # after napoleon (500)
    app.connect("source-read", _errata_targets)
    app.connect("html-page-context", _source_links)
    app.connect("build-finished", _copy_sources)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


__all__ = ["api_namespaces", "collect", "setup", "write_api_pages"]
