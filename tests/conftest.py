"""Shared fixtures: a seeded generator, the solver parametrisation and the shared data path."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from qpcontrol import available_solvers

os.environ.setdefault("QPCONTROL_FAST", "1")

#: ../shared beside the clone (CI lays it there); tests that need it skip with a message otherwise.
SHARED = Path(__file__).resolve().parents[1].parent / "shared"

QP_SOLVERS = [s.name for s in available_solvers("inequality")]
EQ_SOLVERS = [s.name for s in available_solvers("equality")]


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded generator per test (never the global numpy state)."""
    return np.random.default_rng(20261212)


#: notebooks that need test-only packages (the dev extra), by name: the packages' distribution names.
NOTEBOOK_NEEDS = {"09_any_arm": ("pin", "example-robot-data")}


def pytest_collection_modifyitems(config, items):
    """Skip running a notebook whose test-only packages are absent, saying which and how to install them."""
    import importlib.metadata

    for item in items:
        name = getattr(item, "callspec", None) and item.callspec.params.get("name")
        if item.originalname != "test_notebook_runs" or name not in NOTEBOOK_NEEDS:
            continue
        missing = []
        for dist in NOTEBOOK_NEEDS[name]:
            try:
                importlib.metadata.distribution(dist)
            except importlib.metadata.PackageNotFoundError:
                missing.append(dist)
        if missing:
            item.add_marker(pytest.mark.skip(reason=f"{name} needs {missing} (the dev extra: pip install -e '.[dev]')"))


@pytest.fixture(scope="session")
def built_book(tmp_path_factory):
    """The book built once per session (tests/test_book*.py); skips without the `docs` extra."""
    for module in ("sphinx", "myst_nb", "furo", "jupytext", "sphinx-mathjax-offline"):
        pytest.importorskip(module, reason="the book tests need the docs extra: pip install -e '.[dev,notebooks,docs]'")
    from tests.book_build import build_book

    return build_book(tmp_path_factory.mktemp("book"))
