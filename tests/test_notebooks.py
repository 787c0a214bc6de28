"""The teaching notebooks (``notebooks/``): each jupytext pair is in sync and stripped, its errata links
resolve, and it runs top to bottom in a fresh IPython kernel without errors, warnings or stderr output.

The ``.py`` (jupytext ``py:percent``) file is the source of truth; the paired ``.ipynb`` is what a student
opens, so it is the one executed (after the sync check has shown both hold the same cells). The kernel runs
with ``QPCONTROL_FAST=1`` (set in ``conftest.py``), the worktree's ``qpcontrol`` first on its path, every warning
shown (``PYTHONWARNINGS=default``) and matplotlib's default inline backend. Any warning a cell raises reaches the
cell's stderr stream, and any stderr output fails the test with its text: the notebooks leak no warnings.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import pytest

import qpcontrol

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK_DIR = ROOT / "notebooks"
ERRATA = ROOT / "docs" / "errata.md"
NOTEBOOKS = sorted(p.stem for p in NOTEBOOK_DIR.glob("[0-9][0-9]_*.py"))

#: seconds allowed for one cell and for one whole notebook (each runs in well under 10 s in fast mode here).
CELL_TIMEOUT = 60
NOTEBOOK_BUDGET = 60.0
#: notebooks too slow for the default run, by name, with the reason; they then carry the ``slow`` mark.
SLOW: dict[str, str] = {}

jupytext = pytest.importorskip("jupytext", reason="the notebook tests need the notebooks extra: "
                               "pip install -e '.[dev,notebooks]'")
nbformat = pytest.importorskip("nbformat", reason="pip install -e '.[dev,notebooks]'")


def _params():
    return [pytest.param(nb, id=nb, marks=[pytest.mark.slow] if nb in SLOW else []) for nb in NOTEBOOKS]


def _cells(nb):
    return [(c.cell_type, c.source.strip()) for c in nb.cells]


def test_notebooks_exist_and_are_paired():
    assert NOTEBOOKS, f"no notebooks found in {NOTEBOOK_DIR}"
    py = {p.stem for p in NOTEBOOK_DIR.glob("*.py")}
    ipynb = {p.stem for p in NOTEBOOK_DIR.glob("*.ipynb")}
    assert py == ipynb, f"unpaired: .py only {sorted(py - ipynb)}, .ipynb only {sorted(ipynb - py)}"


@pytest.mark.parametrize("name", _params())
def test_pair_in_sync(name):
    """The .py and the .ipynb hold the same cells (type and source); both declare the pairing."""
    py = jupytext.read(NOTEBOOK_DIR / f"{name}.py")
    ipynb = jupytext.read(NOTEBOOK_DIR / f"{name}.ipynb")
    assert _cells(py) == _cells(ipynb), f"{name}: run `jupytext --sync notebooks/{name}.py`"
    for nb in (py, ipynb):
        assert nb.metadata.get("jupytext", {}).get("formats") == "ipynb,py:percent"
        assert nb.metadata.get("kernelspec", {}).get("name") == "python3"


@pytest.mark.parametrize("name", _params())
def test_ipynb_is_stripped(name):
    """Committed without outputs or execution counts, so diffs stay reviewable."""
    nb = nbformat.read(NOTEBOOK_DIR / f"{name}.ipynb", as_version=4)
    dirty = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count)]
    assert not dirty, f"{name}: cells {dirty} have outputs; strip them (jupytext --sync regenerates a clean pair)"


def _github_anchors(markdown: str) -> set[str]:
    """Anchors GitHub gives the headings of a markdown file (lower case, punctuation dropped, spaces to '-')."""
    anchors = set()
    for heading in re.findall(r"^#{1,6}\s+(.+?)\s*#*\s*$", markdown, flags=re.M):
        anchors.add(re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-"))
    anchors.update(re.findall(r"<a\s+(?:id|name)=\"([^\"]+)\"", markdown))
    return anchors


@pytest.mark.parametrize("name", _params())
def test_errata_references_resolve(name):
    """Every link into docs/errata.md hits an anchor, and every erratum named (E7, ...) is an entry there."""
    errata = ERRATA.read_text(encoding="utf-8")
    anchors = _github_anchors(errata)
    entries = set(re.findall(r"^\*\*(E\d+)\b", errata, flags=re.M))
    source = (NOTEBOOK_DIR / f"{name}.py").read_text(encoding="utf-8")
    links = re.findall(r"\]\((\.\./docs/errata\.md)(?:#([^)\s]*))?\)", source)
    assert links or "errata" not in source.lower(), f"{name} mentions errata but links none"
    for target, anchor in links:
        assert (NOTEBOOK_DIR / target).resolve() == ERRATA.resolve()
        assert not anchor or anchor in anchors, f"{name}: no heading gives #{anchor}; anchors: {sorted(anchors)}"
    prose = "\n".join(c.source for c in jupytext.read(NOTEBOOK_DIR / f"{name}.py").cells if c.cell_type == "markdown")
    named = set(re.findall(r"\b(E\d+)\b", prose))
    assert named <= entries, f"{name} cites {sorted(named - entries)}, which docs/errata.md does not have"


@pytest.mark.parametrize("name", _params())
def test_notebook_runs(name, tmp_path):
    """Execute the .ipynb top to bottom in a fresh kernel: no error, no stderr, a figure, within the budget.

    Where the docs extra is installed the book build executes every notebook once and ``tests/test_book.py``
    checks the same (no error, no stderr, a figure, an interactive figure, the budget) on its pages; executing
    each notebook a second time here would only double the suite's longest part, so this test then defers.
    """
    import importlib.util

    if all(importlib.util.find_spec(m) is not None for m in ("sphinx", "myst_nb")):
        pytest.skip("executed once, by the book build (tests/test_book.py checks the run)")
    nbclient = pytest.importorskip("nbclient", reason="pip install -e '.[dev,notebooks]'")
    from traitlets.config import Config

    nb = nbformat.read(NOTEBOOK_DIR / f"{name}.ipynb", as_version=4)
    env = dict(os.environ, PYTHONWARNINGS="default")
    env.pop("MPLBACKEND", None)  # the kernel's inline backend; a non-interactive one would warn on plt.show()
    src = str(Path(qpcontrol.__file__).resolve().parents[1])  # the qpcontrol this test session imports
    env["PYTHONPATH"] = os.pathsep.join([src] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    # IPC sockets in a temporary directory: no TCP ports, and the kernel's unencrypted-TCP notice is not logged
    config = Config({"KernelManager": {"transport": "ipc", "ip": str(tmp_path / "kernel")}})
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3", config=config)
    start = time.perf_counter()
    client.execute(env=env, cwd=str(NOTEBOOK_DIR))
    elapsed = time.perf_counter() - start
    stderr = [(i, o.get("text", "")) for i, c in enumerate(nb.cells) if c.cell_type == "code"
              for o in c.outputs if o.output_type == "stream" and o.name == "stderr"]
    assert not stderr, f"{name} wrote to stderr (warnings included): {stderr}"
    figures = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
               if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    assert figures, f"{name} drew no figure"
    if not name.startswith("10_"):  # every chapter (not the QA appendix) has an interactive figure on its parameter
        html = [o["data"]["text/html"] for c in nb.cells if c.cell_type == "code" for o in c.outputs
                if o.output_type in ("display_data", "execute_result") and "text/html" in o.get("data", {})]
        assert any('<div class="qpc-interactive"' in h for h in html), f"{name} has no interactive figure"
    assert elapsed < NOTEBOOK_BUDGET, f"{name} took {elapsed:.1f} s (budget {NOTEBOOK_BUDGET} s)"
