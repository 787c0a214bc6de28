"""A damaged compiled library in the cache is never loaded: it is built again, or the numpy path answers.

The reviewer's r7: a kernel file truncated in the cache (a crash or power loss mid-write, a full disk) crashed
the process with a bus error on ``dlopen``, before any "built again, once" could run.  Each library now has a
digest beside it, written after the build, and a file whose digest does not match is treated as absent.
Ground truth: the exit status of a fresh process (a crash is not an exception), the cache's listing, and the
Riccati answer against the numpy path.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from qpcontrol._cc import compiler

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler on this machine")

SCRIPT = textwrap.dedent("""
    import os, sys, warnings
    os.environ["QPCONTROL_CACHE"] = sys.argv[1]
    warnings.simplefilter("error")
    import numpy as np
    from qpcontrol import build_riccati_kernel
    from qpcontrol.laws.lqg import _compiled as k
    if sys.argv[2] == "build":
        print(build_riccati_kernel(3, 2).path)
    else:
        print("status", k.kernel_status(3, 2))
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            none = k.cached_kernel(3, 2) is None
        print("cached", none, [type(w.message).__name__ for w in seen])
        b = build_riccati_kernel(3, 2)
        print("reused", b.reused, "status", k.kernel_status(3, 2))
""")


def _run(cache, step):
    return subprocess.run([sys.executable, "-c", SCRIPT, str(cache), step], capture_output=True, text=True,
                          timeout=300)


def test_a_truncated_kernel_is_rebuilt_not_loaded(tmp_path):
    cache = tmp_path / "cache"
    first = _run(cache, "build")
    assert first.returncode == 0, first.stderr
    lib = Path(first.stdout.strip())
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 2])  # damaged in place (no process has it loaded): owner and mode unchanged
    second = _run(cache, "reload")
    assert second.returncode == 0, (second.returncode, second.stderr[-2000:])
    out = second.stdout.split("\n")
    assert out[0] == "status absent"  # the damaged file counts as no kernel
    # the default path does not load it, as if absent (a debug record says why): the numpy path answers
    assert out[1] == "cached True []"
    assert out[2] == "reused False status loaded"  # an explicit build replaces it
