"""A control loop's CasADi functions as machine code, built when the caller asks, in the per-user cache.

CasADi evaluates an ``SX`` function by interpreting its instruction list, about
2 ns per instruction; the same function generated as C and compiled runs
about ten times faster (measured: 0.40 against 4.2 us for the 2280
instructions of an IK step's numbers).  :func:`compiled` is called by
:meth:`QP.loop(..., jit=True) <qpcontrol.QP.loop>` only, synchronously:

1. the C source of the function (``casadi.CodeGenerator``) names the
   artefact: ``<sha256 of source, compiler and flags>.so`` in the cache
   directory ``checked_dir("loop")`` (:mod:`qpcontrol._cache`: owned by the
   user, mode 0700, not a link);
2. a library already there is loaded only if :func:`~qpcontrol._cache.checked_file`
   accepts it; otherwise the source is compiled from the compiler's standard input
   by the system compiler (:func:`qpcontrol._cc.compiler`) to a temporary name in
   the same directory, renamed into place, checked, and loaded with ``casadi.external``;
3. nothing else is written anywhere: no temporary directory, no thread, no exit hook.

The code is compiled without contraction to fused multiply-adds
(``-ffp-contract=off``) or any fast-math flag, so it rounds as the interpreter does;
the loop still compares each compiled function with its interpreted original
before it uses it.  Where no machine code can be had, :func:`compiled` says why
(no compiler, ``QPCONTROL_JIT=0``, a refused cache, a compiler error) and the loop
stays interpreted, with that reason in its ``info``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import subprocess
import threading
import warnings
from pathlib import Path
from typing import Any

from .._cache import UnsafeCache, UnsafeCacheWarning, checked_dir, checked_file
from .._cc import compiler

__all__ = ["compiled", "FLAGS"]

FLAGS = ("-O2", "-ffp-contract=off", "-fPIC", "-shared")
#: seconds a compiler run may take before the build is given up
COMPILE_TIMEOUT = 300.0

_LOG = logging.getLogger("qpcontrol")


def _source(f: Any, name: str) -> str:
    import casadi as ca

    cg = ca.CodeGenerator(name, {"with_header": False})
    cg.add(f)
    return cg.dump()


def compiled(f: Any) -> tuple[Any | None, str]:
    """``(the compiled twin of the SX function f, "")`` or ``(None, why not)`` (module docstring)."""
    if os.environ.get("QPCONTROL_JIT", "1") == "0":
        return None, "machine code disabled by QPCONTROL_JIT=0"
    cc = compiler()
    if cc is None:
        return None, "no C compiler ($QPCONTROL_CC, $CC, cc, gcc)"
    try:
        directory = checked_dir("loop", warn=False)
    except UnsafeCache as exc:
        warnings.warn(f"{exc}: nothing is loaded from it (the loop stays interpreted)", UnsafeCacheWarning,
                      stacklevel=3)
        return None, f"unsafe cache: {exc}"
    if directory is None:
        return None, "the cache directory cannot be created"
    src = _source(f, f.name())
    key = hashlib.sha256("\0".join((src, cc, *FLAGS)).encode()).hexdigest()[:32]
    lib = directory / f"{f.name()}_{key}.so"
    import casadi as ca

    for attempt in range(2):  # a library of ours that does not load (damaged) is built again, once
        try:
            if not checked_file(lib, warn=False):
                _build(src, cc, lib)
                if not checked_file(lib, warn=False):
                    return None, f"the compiled library {lib} is missing after the build"
        except UnsafeCache as exc:
            warnings.warn(f"{exc}: not loaded (the loop stays interpreted)", UnsafeCacheWarning, stacklevel=3)
            return None, f"unsafe cache: {exc}"
        except (OSError, subprocess.SubprocessError) as exc:
            return None, f"compiler failed: {type(exc).__name__}: {exc}"[:300]
        try:
            g = ca.external(f.name(), str(lib))
        except RuntimeError as exc:  # CasADi could not load it: rebuild, then keep the interpreter
            if attempt:
                return None, f"loading {lib} failed: {exc}"[:300]
            _LOG.debug("loop: %s does not load (%s); building it again", lib, str(exc)[:200])
            lib.unlink(missing_ok=True)
            continue
        _LOG.debug("loop: loaded machine code of %s from %s", f.name(), lib)
        return g, ""
    raise AssertionError("unreachable")


def _build(src: str, cc: str, lib: Path) -> None:
    """Compile ``src`` (on the compiler's stdin) into ``lib``: to this build's own temporary name, renamed at the end."""
    tmp = lib.with_name(f".{lib.name}.{os.getpid()}.{threading.get_ident()}.tmp")  # per build: two threads too
    try:
        _LOG.debug("loop: compiling %s with %s", lib.name, cc)
        done = subprocess.run([cc, *FLAGS, "-o", str(tmp), "-x", "c", "-"], input=src, capture_output=True,
                              text=True, timeout=COMPILE_TIMEOUT, check=False)
        if done.returncode != 0:
            raise OSError(f"{cc} exited with {done.returncode}: {done.stderr.strip()[:200]}")
        os.chmod(tmp, 0o700)
        os.replace(tmp, lib)
    finally:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
