"""One fork handler for the whole library: the steps a forked child runs before it continues.

A lock a parent's thread held at ``fork`` stays held in the child, where that thread does not exist; each
module with such a lock (or other per-process state) registers its reset here with :func:`in_child`, and
one ``os.register_at_fork`` hook runs them all, in the order registered.
"""

from __future__ import annotations

import os
from typing import Callable

__all__ = ["in_child"]

_STEPS: list[Callable[[], None]] = []


def in_child(step: Callable[[], None]) -> Callable[[], None]:
    """Run ``step()`` in every child this process forks (a decorator: returns ``step``)."""
    _STEPS.append(step)
    return step


def _after_fork_in_child() -> None:
    for step in _STEPS:
        step()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)
