"""The compiled kernel is built once per session before the LQG tests, waiting as long as the build takes.

Tests call ``riccati`` on its default backend; a cold cache on a loaded machine must not turn the first of
them into a fallback (a CompiledKernelWarning, an error under ``filterwarnings = error``) by accident.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import LQProblem
from qpcontrol.laws.lqg._compiled import compiler
from qpcontrol.laws.lqg.riccati import riccati


@pytest.fixture(scope="session", autouse=True)
def compiled_kernel_built():
    if compiler() is None:
        return
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("QPCONTROL_BUILD_WAIT", "600")
        riccati(LQProblem(np.eye(1), np.zeros(1), np.ones((1, 1)), np.eye(1), np.zeros(1), np.eye(1), T=1),
                backend="compiled")


def pytest_collection_modifyitems(config, items):
    """Without a C compiler every default call answers through numpy with a CompiledKernelWarning, by design;
    here that is expected, so it is not an error (the fallback tests still assert it with pytest.warns)."""
    if compiler() is not None:
        return
    mark = pytest.mark.filterwarnings("ignore::qpcontrol.CompiledKernelWarning")
    for item in items:
        if "laws/lqg" in str(item.fspath).replace("\\", "/"):
            item.add_marker(mark)
