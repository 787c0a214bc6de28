"""The system C compiler, found once by one rule for every part of the package that compiles code."""

from __future__ import annotations

import functools
import os
import shutil

__all__ = ["compiler"]


def compiler() -> str | None:
    """The C compiler: ``$QPCONTROL_CC``, else ``$CC``, else ``cc`` or ``gcc`` on the PATH; ``None`` if absent.

    A name set in ``$QPCONTROL_CC`` or ``$CC`` that does not resolve to an executable gives ``None``
    (no fallback to another compiler: the user asked for that one).
    """
    env = os.environ
    return _find_compiler(env.get("QPCONTROL_CC"), env.get("CC"), env.get("PATH"))


@functools.lru_cache(maxsize=16)
def _find_compiler(qpc_cc: str | None, cc: str | None, path: str | None) -> str | None:
    for name in (qpc_cc, cc):
        if name:
            found = shutil.which(name, path=path)
            return found if found is None or os.access(found, os.X_OK) else None
    return shutil.which("cc", path=path) or shutil.which("gcc", path=path)
