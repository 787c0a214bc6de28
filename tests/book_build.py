"""Build the book (``docs/book``) once for the test session: the README's command, into a temporary directory.

The build is the one a user runs (``python -m sphinx -W --keep-going -b html docs/book OUT``) in a subprocess,
with the worktree's ``qpcontrol`` first on the path (the kernels inherit it) and every notebook executed afresh
(``QPCONTROL_BOOK_EXECUTION=force``; the suite's ``QPCONTROL_FAST=1`` from ``conftest.py`` shortens the runs).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import qpcontrol

ROOT = Path(__file__).resolve().parents[1]
BOOK_SOURCE = ROOT / "docs" / "book"
#: the whole build (eight notebooks executed, ~200 API pages) must fit well inside the 5-minute target.
BUILD_TIMEOUT = 600


@dataclass(frozen=True)
class BookBuild:
    """The outcome of one build: where the pages are, the exit code, the log and the wall time."""

    html: Path
    returncode: int
    log: str
    warnings: str  # what Sphinx wrote to its warning file (-w): empty for a clean build
    seconds: float

    def require(self) -> Path:
        """The site's directory, or the test fails with the end of the build's log."""
        if self.returncode != 0:
            import pytest

            pytest.fail(f"the book did not build (exit {self.returncode}); end of the log:\n{self.log[-6000:]}")
        return self.html


def build_book(out: Path) -> BookBuild:
    """Run the book's build into ``out/html`` (doctrees in ``out/doctrees``)."""
    src = str(Path(qpcontrol.__file__).resolve().parents[1])  # the qpcontrol this test session imports
    env = dict(os.environ, QPCONTROL_BOOK_EXECUTION="force")
    env["PYTHONPATH"] = os.pathsep.join([src] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    warnings = out / "warnings.txt"
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "-w", str(warnings),
           "-d", str(out / "doctrees"), str(BOOK_SOURCE), str(out / "html")]
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT)
    except subprocess.TimeoutExpired as exc:
        log = f"the build timed out after {BUILD_TIMEOUT} s: {exc.cmd}"
        return BookBuild(out / "html", -1, log, "", float(BUILD_TIMEOUT))
    seconds = time.perf_counter() - start
    text = warnings.read_text(encoding="utf-8") if warnings.exists() else ""
    return BookBuild(out / "html", proc.returncode, proc.stdout + proc.stderr, text, seconds)
