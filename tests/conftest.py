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

