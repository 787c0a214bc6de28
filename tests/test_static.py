"""Static checks of the package: ruff (pyflakes + numpy docstrings) and mypy, as configured in pyproject.toml."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True)


@pytest.mark.skipif(shutil.which("ruff") is None and not (Path(sys.executable).parent / "ruff").exists(),
                    reason="ruff is in the dev extra: pip install -e '.[dev]'")
def test_ruff_clean():
    out = _run("ruff", "check", "src", "tests", "benchmarks")
    assert out.returncode == 0, out.stdout + out.stderr


def test_mypy_clean():
    pytest.importorskip("mypy", reason="mypy is in the dev extra: pip install -e '.[dev]'")
    out = _run("mypy", "src/qpcontrol")
    assert out.returncode == 0, out.stdout + out.stderr


def test_public_api_documented():
    """Every public callable has a docstring; the law modules cite the seed's equations."""
    import inspect

    import qpcontrol

    missing = [n for n in qpcontrol.__all__ if callable(getattr(qpcontrol, n)) and not inspect.getdoc(getattr(qpcontrol, n))]
    assert not missing, missing
    import re

    import pkgutil

    import qpcontrol.laws

    # every public module of the laws (sections 2 and 3), and the section-1 modules
    laws = [m.name for m in pkgutil.walk_packages(qpcontrol.laws.__path__, "qpcontrol.laws.")
            if not m.ispkg and not m.name.rsplit(".", 1)[1].startswith("_")]
    assert len(laws) >= 15, laws
    for mod in ["qpcontrol.gaussian", "qpcontrol.linalg", *laws]:
        doc = inspect.getdoc(__import__(mod, fromlist=["_"])) or ""
        assert re.search(r"eqs?\. \(?\d+|\(\d+\)", doc), f"{mod} must cite the seed's equations"
