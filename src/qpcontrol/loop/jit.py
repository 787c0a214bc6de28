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
3. nothing else is written anywhere: no temporary directory, no thread, no exit hook; the temporary
   files of builds that were killed mid-compile are removed by a later build (:func:`_sweep`).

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
import re
import stat
import subprocess
import threading
import time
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
    _sweep(directory)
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


#: this module's temporary names (:func:`_build`): ``.<library>.<pid>.<thread>.tmp``
_TEMP = re.compile(r"^\.[A-Za-z0-9_]+\.so\.(\d+)\.\d+\.tmp$")


def _sweep(directory: Path) -> None:
    """Remove the temporary files of builds that died (killed mid-compile: ``kill -9``, the OOM killer).

    Only this module's own temporary names, only regular files of this user, and only where the process that
    made the name no longer exists on this machine *and* the file is older than :data:`COMPILE_TIMEOUT`
    (a live build anywhere, even on another host sharing the cache, finishes or gives up within it; the
    compiler a killed build left running writes nothing anyone renames).  Anything else is left alone.
    """
    now = time.time()
    try:
        names = os.listdir(directory)
    except OSError:
        return
    for name in names:
        m = _TEMP.match(name)
        if m is None or _alive(int(m.group(1))):
            continue
        path = directory / name
        try:
            st = os.lstat(path)
            if (stat.S_ISREG(st.st_mode) and st.st_uid == os.getuid() and now - st.st_mtime > COMPILE_TIMEOUT):
                os.unlink(path)
                _LOG.debug("loop: removed %s, left by a build that died (pid %s)", path, m.group(1))
        except OSError:
            continue


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this machine (one of another user counts as alive)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True
    return True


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
