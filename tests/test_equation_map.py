"""Every equation (1)-(96) of the seed notes is shown in a notebook (its number beside the code that types it in and
checks it) or checked by a named test that docs/errata.md's table lists as "checked by test X only".

The map below is the table; the tests verify that no number is missing and that each mapped place really mentions its
equation -- a reference ``(n)``, ``\\tag{n}``, ``eq. n`` or a range such as ``(21)–(25)`` in the notebook's source or the
test's file -- and, for a test, that the function exists and the errata table names it for that equation.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ERRATA = ROOT / "docs" / "errata.md"

NB = {k: f"notebooks/{name}.py" for k, name in {
    1: "01_gaussians", 2: "02_lqg_riccati", 3: "03_message_passing", 4: "04_processes_tasks", 5: "05_quadratic_loss",
    6: "06_ik_control_laws", 7: "07_prioritized_eps_limit", 8: "08_operational_space"}.items()}


def _notebook_of(eq: int) -> str:
    for last, nb in ((12, 1), (27, 2), (44, 3), (68, 4), (77, 5), (92, 6), (94, 7), (96, 8)):
        if eq <= last:
            return NB[nb]
    raise ValueError(eq)


#: equation -> where it is shown (a notebook) or checked (``tests/...py::test_name``); section 1.5's (38) is shown
#: with Woodbury in notebook 1, and (50)-(51), the bridge from section 2 to section 3, beside the IK step (92).
EQUATION_MAP: dict[int, tuple[str, ...]] = {eq: (_notebook_of(eq),) for eq in range(1, 97)}
EQUATION_MAP[38] = (NB[1],)
EQUATION_MAP[50] = EQUATION_MAP[51] = (NB[6],)
EQUATION_MAP[88] = EQUATION_MAP[89] = (NB[6], NB[7])  # the regularised multitask law, and its eps-limit

_RANGE = r"(\d{1,2})(?:\)?\s*(?:–|—|-)\s*\(?(\d{1,2}))?"
_REF = re.compile(r"\(" + _RANGE + r"(?:,\s*corrected)?\)|\\tag\{" + _RANGE + r"|eqs?\.\s*\(?" + _RANGE)


def mentioned(text: str) -> set[int]:
    """Equation numbers the text refers to, ranges expanded (at most 12 wide, so that "(1, 2)" tuples do not count)."""
    found = set()
    for m in _REF.finditer(text):
        g = m.groups()
        for a, b in ((g[0], g[1]), (g[2], g[3]), (g[4], g[5])):
            if a:
                lo, hi = int(a), int(b) if b else int(a)
                if 1 <= lo <= hi <= 96 and hi - lo <= 12:
                    found.update(range(lo, hi + 1))
    return found


def test_every_equation_is_mapped():
    assert sorted(EQUATION_MAP) == list(range(1, 97))
    assert all(EQUATION_MAP[eq] for eq in EQUATION_MAP)


@pytest.mark.parametrize("eq", range(1, 97))
def test_mapped_place_mentions_the_equation(eq):
    for place in EQUATION_MAP[eq]:
        path, _, test_name = place.partition("::")
        text = (ROOT / path).read_text(encoding="utf-8")
        assert eq in mentioned(text), f"({eq}) is mapped to {place}, which does not mention it"
        if test_name:
            assert re.search(rf"^def {re.escape(test_name)}\(", text, flags=re.M), f"{place}: no such test"
            rows = [line for line in ERRATA.read_text(encoding="utf-8").splitlines() if line.startswith("|")
                    and eq in mentioned(line.split("|")[1])]
            assert any(test_name in row and "only" in row for row in rows), (
                f"({eq}) is checked by {place} only: docs/errata.md's table must say so")


def test_mention_scanner():
    assert mentioned(r"eqs. (21)–(25) and \tag{57–58, corrected} and (12, corrected), eq. 69") == \
        set(range(21, 26)) | {57, 58, 12, 69}
    assert mentioned("the tuple (3, 2, 1) and the year (2005)") == set()
