"""CasADi ``SX`` functions compiled to machine code, where a C compiler is at hand.

CasADi evaluates an ``SX`` function by interpreting its instruction list, about
2 ns per instruction; the same function generated as C and compiled
(``"jit": True`` with the ``"shell"`` compiler and the system's C compiler,
found as for the Riccati kernel: ``$QPCONTROL_CC``, ``$CC``, ``cc`` or ``gcc``)
runs about ten times faster (measured: 0.40 against 4.2 us for the 2280
instructions of an IK step's numbers).  Compiling costs 0.1-0.4 s, so only
functions called in a loop are compiled (the callers decide when).

The compiled twin is the same arithmetic: the code is generated from the same
instruction list and compiled without contraction to fused multiply-adds
(``-ffp-contract=off``) or any fast-math flag, so it rounds as the
interpreter does; callers still check a compiled function against its
interpreted original before they use it.

Where no compiler works (none installed, or ``QPCONTROL_JIT=0`` in the
environment) :func:`compiled` returns ``None`` and callers keep the
interpreter.  Compiled functions are cached for the process by the
function's serialised form, so the same problem built twice compiles once.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
import threading
from typing import Any

from ._cc import compiler

__all__ = ["compiled", "jit_available"]

FLAGS = ["-O2", "-ffp-contract=off"]

_LOCK = threading.Lock()
_CACHE: dict[str, Any] = {}
#: build directories in use (removed by each build, or at exit if one is still running)
_BUILDING: set[str] = set()
_IDLE = threading.Condition()
#: seconds the interpreter's exit waits for a build still running in the background
EXIT_WAIT = 30.0
_STATE: dict[str, Any] = {"available": None, "reason": ""}
#: at most this many compiled functions are kept (each holds a loaded shared library)
MAX_CACHED = 256


def _compile(f: Any) -> Any:
    """Generate, compile and load ``f``'s C code in a fresh temporary directory, removed once loaded."""
    import casadi as ca

    d = tempfile.mkdtemp(prefix="qpcontrol-jit-")
    with _IDLE:
        _BUILDING.add(d)
    try:
        ins = f.sx_in()
        cc = compiler()
        opts: dict[str, Any] = {"jit": True, "compiler": "shell", "jit_cleanup": False,
                                "jit_options": {"compiler": cc, "linker": cc, "flags": FLAGS, "directory": d + os.sep,
                                                "verbose": False, "cleanup": False}}
        return ca.Function(f.name() + "_jit", ins, f.call(ins), f.name_in(), f.name_out(), opts)
    finally:  # the loaded library stays mapped; nothing is left on disk
        shutil.rmtree(d, ignore_errors=True)
        with _IDLE:
            _BUILDING.discard(d)
            _IDLE.notify_all()


def _remove_builds() -> None:
    """At exit: let a build running in a background thread finish (it removes its files), start no other."""
    _STATE["exiting"] = True
    with _IDLE:
        _IDLE.wait_for(lambda: not _BUILDING, timeout=EXIT_WAIT)
        left = list(_BUILDING)
    for d in left:  # a compiler slower than EXIT_WAIT: what it has written so far
        shutil.rmtree(d, ignore_errors=True)


def jit_available() -> bool:
    """True if CasADi functions can be compiled here (probed once per process with a tiny function)."""
    with _LOCK:
        if _STATE["available"] is None:
            if os.environ.get("QPCONTROL_JIT", "1") == "0":
                _STATE["available"], _STATE["reason"] = False, "disabled by QPCONTROL_JIT=0"
            elif compiler() is None:
                _STATE["available"], _STATE["reason"] = False, "no C compiler ($QPCONTROL_CC, $CC, cc, gcc)"
            else:
                try:
                    import casadi as ca

                    x = ca.SX.sym("x")
                    probe = _compile(ca.Function("qpcontrol_probe", [x], [2 * x]))
                    _STATE["available"] = float(probe(1.5)) == 3.0
                except Exception as exc:  # noqa: BLE001 - no compiler, or one that fails: keep the interpreter
                    _STATE["available"], _STATE["reason"] = False, f"{type(exc).__name__}: {exc}"[:300]
        return bool(_STATE["available"])


def compiled(f: Any) -> Any | None:
    """The compiled twin of the ``SX`` function ``f`` (same inputs and outputs), or ``None`` where none can be made."""
    if _STATE.get("exiting") or not jit_available():
        return None
    key = hashlib.sha256(f.serialize().encode()).hexdigest()
    with _LOCK:
        hit = _CACHE.get(key)
    if hit is not None:
        return hit
    try:
        g = _compile(f)
    except Exception:  # noqa: BLE001 - this function does not compile (too large, say): keep the interpreter
        return None
    with _LOCK:
        if len(_CACHE) >= MAX_CACHED:
            _CACHE.clear()
        _CACHE[key] = g
    return g


atexit.register(_remove_builds)
