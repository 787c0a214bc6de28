"""Fixtures shared by the solver-layer tests."""

from __future__ import annotations

import pytest

from qpcontrol.solvers import classify


@pytest.fixture
def lp_calls(monkeypatch):
    """The names of the LP checks called (``qpcontrol.solvers.classify``), in order."""
    seen: list[str] = []
    for name in ("is_feasible", "has_descent_ray"):
        def spy(prog, _name=name, _real=getattr(classify, name), **kw):
            seen.append(_name)
            return _real(prog, **kw)
        monkeypatch.setattr(classify, name, spy)
    return seen
