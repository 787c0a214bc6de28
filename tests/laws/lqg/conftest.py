"""The LQG tests run on a kernel cache of their own, never the developer's.

``QPCONTROL_CACHE`` points at a session temporary directory, and the generic compiled kernel is built there
once, explicitly (``build_riccati_kernel``), so that the default ``riccati(p)`` of these tests answers through
the compiled kernel whatever the developer's own cache holds.  Tests of the build and cache rules point
``QPCONTROL_CACHE`` at their own ``tmp_path`` and start from an empty process state (``fresh_kernels``).
"""

from __future__ import annotations

import pytest

from qpcontrol.laws.lqg import _compiled
from qpcontrol.laws.lqg._compiled import build_riccati_kernel, compiler


@pytest.fixture(scope="session", autouse=True)
def session_kernel_cache(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("QPCONTROL_CACHE", str(tmp_path_factory.mktemp("qpcontrol-cache")))
        for memo in (_compiled._CHOSEN, _compiled._LIBS, _compiled._FAILED):
            memo.clear()
        if compiler() is not None:
            build_riccati_kernel()
        yield


@pytest.fixture
def fresh_kernels(monkeypatch, tmp_path):
    """An empty cache in ``tmp_path / "cache"`` and no kernel loaded or chosen in this process."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("QPCONTROL_CACHE", str(cache))
    for name in ("_CHOSEN", "_LIBS", "_FAILED"):
        monkeypatch.setattr(_compiled, name, {})
    return cache
