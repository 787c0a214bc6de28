"""docs/errata.md stays honest: what it cites exists, and every equation (1)-(96) of the notes is accounted for.

The document names tests as ``path::test_name`` (``::test_name`` continues with the file named last in the same
entry or table row; ``path::test_name[id]`` names one parametrisation) and notebook assertions as
``notebooks/<file>.py`` §<section>.  These tests check that

* every named test is a test function pytest collects from that file (with an id: that parametrisation is
  collected, by ``pytest --collect-only`` in a subprocess);
* every named notebook exists and has the named section heading (``tests/test_notebooks.py`` executes it);
* every equation number 1-96 appears in an entry's title or in the table of equations checked as printed;
* the entries are E1 ... EN without gaps or duplicates, each with its anchor ``<a id="eN">`` and at least one
  test or notebook named; every table row names at least one.

The named tests are not run again here: they run in the suite anyway, so a named test that fails fails the suite.

One claim of the document has no library code behind it (E28, the canonical forward message in the proof of
eq. 33); its numerical check is the last test of this file.
"""

from __future__ import annotations

import importlib
import inspect
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

ROOT = Path(__file__).resolve().parents[1]
ERRATA = ROOT / "docs" / "errata.md"
N_EQUATIONS = 96

_ENTRY = re.compile(r"^\*\*(E\d+) — (.+?)\*\*", re.M | re.S)
_HEADING = re.compile(r"^#{1,6} ", re.M)
_TEST_REF = re.compile(r"`((?:tests/[\w/]+\.py)?)::(\w+)(\[[^\]`]+\])?`")
_NOTEBOOK_REF = re.compile(r"`(notebooks/\w+\.py)`([^`]*)")
_EQ_RANGE = re.compile(r"\((\d+)\)\s*[–-]\s*\((\d+)\)")
_EQ_SINGLE = re.compile(r"\((\d+)\)")
TABLE_HEADING = "## Checked and correct as printed"


@dataclass
class Block:
    """An entry (``label`` = "E13") or a row of the table (``label`` = its first cell)."""

    label: str
    title: str  # the text whose equation numbers the block accounts for
    body: str
    tests: list[tuple[str, str, str]] = field(default_factory=list)  # (path, name, "[id]" or "")
    notebooks: list[tuple[str, str]] = field(default_factory=list)  # (path, section)


def equations(text: str) -> set[int]:
    """Equation numbers written as ``(n)`` or ranges ``(a)–(b)`` in ``text``."""
    found = set()
    for a, b in _EQ_RANGE.findall(text):
        found.update(range(int(a), int(b) + 1))
    found.update(int(k) for k in _EQ_SINGLE.findall(text))
    return found


def references(block: Block) -> Block:
    """Fill ``block.tests`` and ``block.notebooks`` from its body, resolving ``::name`` to the last file named."""
    current = ""
    for path, name, ident in _TEST_REF.findall(block.body):
        if path:
            current = path
        if not current:
            raise ValueError(f"{block.label}: `::{name}` before any test file is named")
        block.tests.append((current, name, ident))
    for path, tail in _NOTEBOOK_REF.findall(block.body):
        for section in re.findall(r"§\s*(\d+\.\d+)", tail):
            block.notebooks.append((path, section))
    return block


def _cells(row: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", row.strip().strip("|"))]


def parse(markdown: str) -> tuple[list[Block], list[Block]]:
    """The entries and the table rows of an errata document."""
    table_at = markdown.find(TABLE_HEADING)
    entry_part = markdown if table_at < 0 else markdown[:table_at]
    starts = [m.start() for m in _ENTRY.finditer(entry_part)] + [len(entry_part)]
    entries = []
    for m, end in zip(_ENTRY.finditer(entry_part), starts[1:]):
        body = entry_part[m.start():end]
        heading = _HEADING.search(body)
        if heading:
            body = body[: heading.start()]
        entries.append(references(Block(m.group(1), m.group(2), body)))
    rows = []
    if table_at >= 0:
        for line in markdown[table_at:].splitlines()[1:]:
            if line.startswith("#"):
                break
            if not line.startswith("|"):
                continue
            cells = _cells(line)
            if len(cells) < 2 or set(cells[0]) <= set("- :") or cells[0] == "Eqs.":
                continue
            rows.append(references(Block(cells[0], cells[0], cells[1])))
    return entries, rows


def accounted(entries: list[Block], rows: list[Block]) -> set[int]:
    covered = set()
    for block in entries + rows:
        covered |= equations(block.title)
    return covered


def missing_tests(blocks: list[Block], root: Path = ROOT) -> list[str]:
    """Named tests that do not exist (plain names by import, parametrisations by pytest's collection)."""
    missing, with_ids = [], []
    for block in blocks:
        for path, name, ident in block.tests:
            if not (root / path).is_file():
                missing.append(f"{block.label}: {path} (no such file)")
                continue
            module = importlib.import_module(path[:-3].replace("/", "."))
            fn = getattr(module, name, None)
            if not (name.startswith("test") and inspect.isfunction(fn)):
                missing.append(f"{block.label}: {path}::{name}")
            elif ident:
                with_ids.append((block.label, f"{path}::{name}{ident}"))
    if with_ids:
        files = sorted({node.split("::")[0] for _, node in with_ids})
        out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *files],
                             cwd=root, capture_output=True, text=True, check=False).stdout
        collected = {line.strip() for line in out.splitlines()}
        missing += [f"{label}: {node} (not collected)" for label, node in with_ids if node not in collected]
    return missing


def missing_sections(blocks: list[Block], root: Path = ROOT) -> list[str]:
    missing = []
    for block in blocks:
        for path, section in block.notebooks:
            nb = root / path
            if not nb.is_file():
                missing.append(f"{block.label}: {path} (no such notebook)")
            elif not re.search(rf"^# #+ {re.escape(section)}\b", nb.read_text(encoding="utf-8"), flags=re.M):
                missing.append(f"{block.label}: {path} §{section}")
    return missing


@pytest.fixture(scope="module")
def document():
    text = ERRATA.read_text(encoding="utf-8")
    entries, rows = parse(text)
    return text, entries, rows


def test_every_named_test_exists(document):
    _, entries, rows = document
    assert sum(len(b.tests) for b in entries + rows) > 50, "the parser found too few test names"
    assert not missing_tests(entries + rows), missing_tests(entries + rows)


def test_every_named_notebook_section_exists(document):
    _, entries, rows = document
    assert sum(len(b.notebooks) for b in entries + rows) >= 10
    assert not missing_sections(entries + rows), missing_sections(entries + rows)


def test_every_equation_is_accounted_for(document):
    _, entries, rows = document
    missing = sorted(set(range(1, N_EQUATIONS + 1)) - accounted(entries, rows))
    assert not missing, f"equations in no entry title and not in the table: {missing}"


def test_entries_are_numbered_anchored_and_cite_a_check(document):
    text, entries, _ = document
    numbers = [int(b.label[1:]) for b in entries]
    assert len(set(numbers)) == len(numbers), f"duplicates: {sorted(numbers)}"
    # numbers are handed out in blocks (E1-E34, then one block per helper of issues 18-22): contiguous from each
    # block's start, so that a gap means a lost entry
    for lo, hi in ((1, 34), (35, 44), (45, 49), (50, 54)):
        block = sorted(k for k in numbers if lo <= k <= hi)
        assert block == list(range(lo, lo + len(block))), f"gaps in E{lo}-E{hi}: {block}"
    assert all(k <= 54 for k in numbers), f"numbers outside the allocated blocks: {sorted(numbers)}"
    for block in entries:
        assert f'<a id="{block.label.lower()}"></a>\n{"**" + block.label} —' in text, f"{block.label}: no anchor"
        assert block.tests or block.notebooks, f"{block.label} names no test and no notebook"


def test_every_table_row_cites_a_check(document):
    _, _, rows = document
    assert len(rows) >= 20
    for row in rows:
        assert row.tests or row.notebooks, f"row {row.label!r} names no test and no notebook"
        assert equations(row.title) or "ridge" in row.title, f"row {row.label!r} names no equation"


# ---------------------------------------------------------------- the checker itself can fail
SYNTHETIC = """## Section
<a id="e1"></a>
**E1 — eqs. (1)–(3): something.** Text. Tests: `tests/test_errata.py::test_every_equation_is_accounted_for`,
`::test_this_does_not_exist`; `notebooks/05_quadratic_loss.py` §5.1, §9.9.

## Checked and correct as printed

| Eqs. | Checked by |
| --- | --- |
| (5), (7)–(8) | `tests/nowhere.py::test_x` |
"""


def test_checker_reports_what_is_missing():
    entries, rows = parse(SYNTHETIC)
    assert [b.label for b in entries] == ["E1"] and [r.label for r in rows] == ["(5), (7)–(8)"]
    assert entries[0].tests == [("tests/test_errata.py", "test_every_equation_is_accounted_for", ""),
                                ("tests/test_errata.py", "test_this_does_not_exist", "")]
    assert missing_tests(entries + rows) == ["E1: tests/test_errata.py::test_this_does_not_exist",
                                             "(5), (7)–(8): tests/nowhere.py (no such file)"]
    assert missing_sections(entries) == ["E1: notebooks/05_quadratic_loss.py §9.9"]
    assert accounted(entries, rows) == {1, 2, 3, 5, 7, 8}


def test_checker_resolves_parametrised_ids():
    """One collection in a subprocess: an id that pytest collects passes, one it does not is reported."""
    block = references(Block("E0", "", "`tests/test_notebooks.py::test_pair_in_sync[05_quadratic_loss]`, "
                                       "`::test_pair_in_sync[no_such_notebook]`"))
    assert missing_tests([block]) == ["E0: tests/test_notebooks.py::test_pair_in_sync[no_such_notebook] (not collected)"]


# ---------------------------------------------------------------- E28: a claim with no library code behind it
def test_e28_canonical_forward_message_of_the_proof(rng):
    """The proof of (33) in canonical form, as printed and as corrected in E28, against (33) itself."""
    n = 3
    inv = np.linalg.inv
    A = rng.standard_normal((n, n)) + 2 * np.eye(n)
    a, s, r = rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(n)
    Sig, S, R = random_spd(rng, n), random_spd(rng, n), random_spd(rng, n)  # Sig = Q + B H^-1 B'
    Sbar, sbar = inv(S) + R, inv(S) @ s + r
    S_t, s_t = Sig + A @ inv(Sbar) @ A.T, a + A @ inv(Sbar) @ sbar  # (33)
    Ai, K = inv(A), inv(Sbar + A.T @ inv(Sig) @ A)
    x = sbar + Sbar @ Ai @ a
    corrected = {
        "S_t": A @ (Ai @ Sig @ Ai.T + inv(Sbar)) @ A.T,
        "S_t^-1": Ai.T @ (Sbar - Sbar @ K @ Sbar) @ Ai,
        "S_t^-1 s_t": Ai.T @ x - Ai.T @ Sbar @ K @ x,
    }
    printed = {
        "S_t": A @ (A.T @ Sig @ A.T + Sbar) @ A.T,
        "S_t^-1": A.T @ (Sbar - Sbar @ (Sbar + A.T @ inv(Sig) @ A) @ Sbar) @ A,
        "S_t^-1 s_t": A.T @ x - A.T @ Sbar @ K @ x,  # even with the bracket read as an inverse
    }
    truth = {"S_t": S_t, "S_t^-1": inv(S_t), "S_t^-1 s_t": inv(S_t) @ s_t}
    for key, value in truth.items():
        np.testing.assert_allclose(corrected[key], value, rtol=EXACT.rtol, atol=EXACT.atol, err_msg=key)
        assert not np.allclose(printed[key], value, rtol=EXACT.rtol, atol=EXACT.atol), key
    assert not np.allclose(Sig + A @ Sbar @ A.T, S_t, rtol=EXACT.rtol, atol=EXACT.atol)  # the first printed line
