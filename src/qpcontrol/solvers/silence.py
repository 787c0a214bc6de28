"""Keep the process's own output streams clean while a backend runs.

Some backends print from C (qpOASES' licence banner, HiGHS' banner, OSQP's
settings errors) whatever their verbosity options say, and CasADi routes its
plugins' messages through Python's ``sys.stdout``.  :func:`captured_output`
redirects both: the file descriptors 1 and 2 themselves, and Python's
``sys.stdout``/``sys.stderr``; it hands back what was printed.
"""

from __future__ import annotations

import ctypes
import io
import os
import sys
import tempfile
import threading
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from typing import Any, Iterator

__all__ = ["captured_output"]

_LIBC = ctypes.CDLL(None)


@contextmanager
def captured_output() -> Iterator[list[str]]:
    """Redirect fds 1 and 2 to a temporary file; the yielded list receives the captured text on exit."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError):
            pass
    saved = (os.dup(1), os.dup(2))
    box: list[str] = []
    text = io.StringIO()
    tmp = _take()
    try:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        with redirect_stdout(text), redirect_stderr(text):
            yield box
    finally:
        _LIBC.fflush(None)  # C stdio buffers go to the file, not to the restored stream
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
        tmp.seek(0)
        box.append(tmp.read().decode(errors="replace") + text.getvalue())
        _give(tmp)


#: temporary files ready for reuse (creating one per solve costs more than a small solve)
_POOL: list[Any] = []
_POOL_LOCK = threading.Lock()


def _take() -> Any:
    with _POOL_LOCK:
        if _POOL:
            return _POOL.pop()
    return tempfile.TemporaryFile()


def _give(tmp: Any) -> None:
    tmp.seek(0)
    tmp.truncate()
    with _POOL_LOCK:
        _POOL.append(tmp)
