"""Keep a backend's unasked-for output off the caller's streams, without touching the process's file descriptors.

Every backend is silenced through its own settings (the defaults in :mod:`qpcontrol.solvers.registry`).
Measured on this machine (casadi 3.8.2, osqp 1.1.3, highspy 1.16.1, clarabel 0.11.1, daqp 0.11.0), two
things print whatever the settings say, both through Python's ``sys.stdout``/``sys.stderr``
(``PySys_WriteStdout``/``PySys_WriteStderr`` in CasADi's and OSQP's extension modules), not onto file
descriptors 1 and 2:

* qpOASES' licence banner, each time CasADi creates a qpOASES memory: at ``casadi.conic(..., "qpoases",
  ...)`` and at ``Function.buffer()``, never in a solve;
* OSQP: its reasons for refusing its settings at ``setup`` ("ERROR in validate_settings: eps_abs must be
  nonnegative"), which the adapter turns into the message of an
  :class:`~qpcontrol.exceptions.InputError`, and "Polishing not needed - no active set detected at
  optimal point" from a solve with polishing on.

HiGHS prints no banner with ``output_flag=False``.  The OSQP inside CasADi (1.0.0) prints that polishing
line from C onto file descriptor 1 when a polished solve has no active constraint; no setting stops it, so
the adapter (:mod:`qpcontrol.solvers.casadi_conic`) adds one empty row with ``l = u = 0``, which OSQP counts
as active.

:func:`captured_output` captures around such a call only, and only what the *calling thread* writes: for
its duration ``sys.stdout`` and ``sys.stderr`` are a router that keeps the calling thread's text and passes
every other thread's writes straight through to the stream that was there before, which is put back at the
end.  One process-wide lock guards the routing table and the installation.  What the backend printed that
is not its known banner goes to ``logging.getLogger("qpcontrol")`` at debug level; nothing is printed.
"""

from __future__ import annotations

import logging
import re
import sys
import threading
from contextlib import contextmanager
from typing import Any, Iterator

__all__ = ["captured_output"]

_LOG = logging.getLogger("qpcontrol")

#: guards the routing table and the installation of the routers on sys.stdout / sys.stderr
_LOCK = threading.Lock()
#: thread id -> the list its captured text goes to (the innermost capture of that thread)
_BOXES: dict[int, list[str]] = {}
#: the routers on (sys.stdout, sys.stderr) while any capture is open, and the number of captures open
_STATE: dict[str, Any] = {"routers": (), "open": 0}

#: the licence notice qpOASES prints on every new memory (anything else a backend prints is logged)
_BANNER = re.compile(r"\s*qpOASES -- An Implementation of the Online Active Set Strategy\..*?"
                     r"for more details\.\s*", re.DOTALL)


class _Router:
    """A text stream standing in for ``sys.stdout``/``sys.stderr`` while captures are open.

    A capturing thread's writes go to its box, every other thread's to the stream it replaced (attributes
    such as ``fileno`` and ``encoding`` are the original's).  Once removed it passes everything through.
    """

    def __init__(self, original: Any):
        self._original = original
        self._live = True

    def _box(self) -> list[str] | None:
        return _BOXES.get(threading.get_ident()) if self._live else None

    def write(self, text: str) -> int:
        box = self._box()
        if box is not None:
            box.append(text)
            return len(text)
        return self._original.write(text)

    def flush(self) -> None:
        if self._box() is None:
            self._original.flush()

    def __getattr__(self, name: str) -> Any:
        if name in ("_original", "_live"):  # not yet set (a copy, a half-built object): never recurse
            raise AttributeError(name)
        return getattr(self._original, name)


#: every router ever made, by the stream it stands for: never freed (see :func:`_router_for`)
_ROUTERS: list[_Router] = []


def _router_for(stream: Any) -> _Router:
    """The one router of ``stream`` (beneath any router of ours), made on first use and kept for the process's life.

    CPython before 3.13 ``print()``s through a *borrowed* reference to ``sys.stdout``: a thread that replaces
    ``sys.stdout`` while another thread is inside ``print`` can free the object being printed to, and the
    printing thread then crashes (a segmentation fault in tests/solvers/test_silence_threads.py, 2 to 6 runs in
    6, when every capture made a new router and dropped it at its end).  A router that is never freed, and the
    stream it keeps a reference to, stay valid for such a print.  Never a router over a router (someone saved
    and restored one): a chain recursed in ``__getattr__``.
    """
    while isinstance(stream, _Router):
        stream = stream._original
    for r in _ROUTERS:
        if r._original is stream:
            r._live = True
            return r
    r = _Router(stream)
    _ROUTERS.append(r)
    return r


@contextmanager
def captured_output() -> Iterator[list[str]]:
    """Capture what the calling thread prints through ``sys.stdout``/``sys.stderr`` inside the block.

    The yielded list receives one string on exit: everything captured, banner included (the OSQP adapter
    reads its refusal reasons from it).  Other threads' output is untouched and captures in several threads
    may be open at once; file descriptors are never redirected.
    """
    ident = threading.get_ident()
    box: list[str] = []
    parts: list[str] = []
    with _LOCK:
        outer = _BOXES.get(ident)
        _BOXES[ident] = parts
        if _STATE["open"] == 0:
            streams = (sys.stdout, sys.stderr)
            out, err = _STATE["routers"] = tuple(None if s is None else _router_for(s) for s in streams)
            if out is not None:
                sys.stdout = out
            if err is not None:
                sys.stderr = err
        _STATE["open"] += 1
    try:
        yield box
    finally:
        with _LOCK:
            if outer is None:
                del _BOXES[ident]
            else:
                _BOXES[ident] = outer
            _STATE["open"] -= 1
            if _STATE["open"] == 0:
                # put back only what is still ours: a stream replaced meanwhile by someone else stays theirs
                # (a router still referenced there passes everything through)
                for router, name in zip(_STATE["routers"], ("stdout", "stderr")):
                    if router is not None:
                        router._live = False
                        if getattr(sys, name) is router:
                            setattr(sys, name, router._original)
                _STATE["routers"] = ()
        text = "".join(parts)
        box.append(text)
        rest = _BANNER.sub("", text).strip()
        if rest:
            _LOG.debug("backend output captured: %s", rest)
