"""Keep a backend's unasked-for output off the caller's streams, without touching the process's file descriptors.

Every backend is silenced through its own settings (the defaults in
:mod:`qpcontrol.solvers.registry`: OSQP and Clarabel ``verbose=False``, HiGHS
``output_flag``/``log_to_console``, qpOASES ``printLevel="none"``, IPOPT
``print_level``/``sb``, CasADi's ``print_time``/``print_*`` options).  Measured
on this machine (casadi 3.8.2, osqp 1.1.3, highspy 1.16.1, clarabel 0.11.1,
daqp 0.11.0), two things still print whatever the settings say, and both
print through Python's ``sys.stdout``/``sys.stderr`` (CasADi's and OSQP's
extension modules write with ``PySys_WriteStdout``/``PySys_WriteStderr``), not
from C onto file descriptors 1 and 2:

* qpOASES' licence banner, each time CasADi creates a qpOASES memory: at
  ``casadi.conic(..., "qpoases", ...)`` and at ``Function.buffer()``, never
  in a solve;
* OSQP: its reasons for refusing its settings at ``setup`` ("ERROR in
  validate_settings: eps_abs must be nonnegative"), which the adapter turns
  into the message of an :class:`~qpcontrol.exceptions.InputError`, and
  "Polishing not needed - no active set detected at optimal point" from a
  solve with polishing on.

HiGHS' banner is not printed with ``output_flag=False`` (neither by
``highspy.Highs()`` nor by a solve), so HiGHS needs no capture.

One backend prints from C onto file descriptor 1 itself: the OSQP inside CasADi
(1.0.0, ``printf`` in ``polish.c``) writes "Polishing not needed - no active
set detected at optimal point" when a solve with polishing on finds no active
constraint, whatever ``verbose`` says.  No setting turns it off; the adapter
(:mod:`qpcontrol.solvers.casadi_conic`) gives such a solve one empty row with
``l = u = 0``, which OSQP counts as active, so it never prints.  Nothing here
touches a file descriptor.

:func:`captured_output` captures around such a call only, and only what the
*calling thread* writes: for its duration ``sys.stdout`` and ``sys.stderr``
are a router that keeps the calling thread's text and passes every other
thread's writes straight through to the stream that was there before.  The
file descriptors are never redirected, so nothing another thread (or C code)
writes is lost or misdirected, and the streams are put back as they were.
One process-wide lock guards the routing table and the installation.  What
the backend printed that is not its known banner goes to
``logging.getLogger("qpcontrol")`` at debug level; nothing is printed.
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
#: (routers, streams they replaced, number of captures open) while any capture is open
_STATE: dict[str, Any] = {"routers": (), "saved": (), "open": 0}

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


def _unwrapped(stream: Any) -> Any:
    """The stream beneath any routers of ours (a router left in place by someone who saved and restored it)."""
    while isinstance(stream, _Router):
        stream = stream._original
    return stream


#: every router ever made, by the stream it stands for: never freed (see :func:`_router_for`)
_ROUTERS: list[_Router] = []


def _router_for(stream: Any) -> _Router:
    """The one router of ``stream``, made on first use and kept for the life of the process.

    CPython before 3.13 ``print()``s through a *borrowed* reference to ``sys.stdout``: a thread that replaces
    ``sys.stdout`` while another thread is inside ``print`` can free the object being printed to, and the
    printing thread then crashes (a segmentation fault in tests/solvers/test_silence_threads.py, 2 to 6 runs in
    6, when every capture made a new router and dropped it at its end).  A router that is never freed, and the
    stream it keeps a reference to, stay valid for such a print.
    """
    for r in _ROUTERS:
        if r._original is stream:
            r._live = True
            return r
    r = _Router(stream)
    _ROUTERS.append(r)
    return r


def _install() -> None:
    # never a router over a router (a chain recursed in __getattr__)
    saved = (_unwrapped(sys.stdout), _unwrapped(sys.stderr))
    routers = tuple(None if s is None else _router_for(s) for s in saved)
    if routers[0] is not None:
        sys.stdout = routers[0]
    if routers[1] is not None:
        sys.stderr = routers[1]
    _STATE.update(routers=routers, saved=saved)


def _remove() -> None:
    (out, err), (saved_out, saved_err) = _STATE["routers"], _STATE["saved"]
    # put back only what is still ours: a stream replaced meanwhile by someone else stays theirs (a router
    # still referenced there passes everything through)
    if out is not None and sys.stdout is out:
        sys.stdout = saved_out
    if err is not None and sys.stderr is err:
        sys.stderr = saved_err
    for r in (out, err):
        if r is not None:
            r._live = False
    _STATE.update(routers=(), saved=())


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
            _install()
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
                _remove()
        text = "".join(parts)
        box.append(text)
        rest = _BANNER.sub("", text).strip()
        if rest:
            _LOG.debug("backend output captured: %s", rest)
