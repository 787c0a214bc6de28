"""The system C compiler, and the one way the package builds with it: a shared library in the per-user cache.

:func:`compiler` finds the compiler by one rule.  :func:`built` gives a library of a checked cache directory
(:mod:`qpcontrol._cache`) loaded, compiling it first where the directory does not hold a loadable one:

* in the calling thread, under one process-wide lock that a forked child replaces (``qpcontrol._forks.in_child``),
  so a child never waits on its parent's build;
* the source on the compiler's standard input, the library to a temporary name in the same directory
  (:func:`~qpcontrol._cache.temporary`), made ``0700`` and renamed into place; a file the checks refuse in the
  user's own directory is replaced so, never loaded;
* the temporaries that builds killed mid-compile left behind are swept first (:func:`_sweep`);
* nothing else is written anywhere: no temporary directory, no thread, no exit hook.

Its users: the Riccati kernel (:mod:`qpcontrol.laws.lqg._compiled`) and a control loop's machine code
(:mod:`qpcontrol.loop.jit`).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import re
import shutil
import stat
import subprocess
import threading
import time
from pathlib import Path
from typing import Callable, Sequence, TypeVar

from ._cache import UnsafeCache, checked_file, temporary
from ._forks import in_child

__all__ = ["compiler", "compiler_id", "built", "BuildError", "COMPILE_TIMEOUT"]

_LOG = logging.getLogger("qpcontrol")
T = TypeVar("T")

#: the longest any build may run (seconds): a temporary file older than this belongs to no live build
COMPILE_TIMEOUT = 300.0


class BuildError(Exception):
    """The compiler failed or ran past its time bound, or the cache could not be written; the message says which."""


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


@functools.lru_cache(maxsize=16)
def compiler_id(cc: str) -> str:
    """The compiler binary's identity (resolved path, size, modification time), for cache keys.

    A new version is a new binary.  Not ``cc --version``: finding a library in the cache must not run the compiler.
    """
    real = os.path.realpath(cc)
    try:
        st = os.stat(real)
    except OSError:
        return real
    return f"{real} {st.st_size} {st.st_mtime_ns}"


_LOCK = threading.Lock()  # one build at a time in this process


@in_child
def _new_lock() -> None:
    """In a forked child: a fresh lock (a parent's thread may have held it while forking; it is not here)."""
    global _LOCK
    _LOCK = threading.Lock()



def built(path: Path, source: str, cc: str, flags: Sequence[str], load: Callable[[Path], T],
          errors: tuple[type[Exception], ...], *, what: str, timeout: float = COMPILE_TIMEOUT
          ) -> tuple[T, float | None]:
    """``(load(path), seconds)``: the library ``path`` of a checked cache directory, compiled first if needed.

    Parameters
    ----------
    path : pathlib.Path
        The library, in a directory :func:`~qpcontrol._cache.checked_dir` accepted.
    source, cc, flags :
        The C source, the compiler and its flags (``-shared -fPIC`` and ``-lm`` are added).
    load : callable
        Loads a checked file; raises one of ``errors`` where it cannot.
    errors : tuple of exception types
        The errors of ``load`` that mean "does not load": the library is then built again, once.
    what : str
        What is built, for messages (``"the Riccati kernel"``).
    timeout : float
        Seconds the compiler may run before it is stopped.

    Returns
    -------
    tuple
        The loaded library and the compiler's wall time, ``None`` where the cache held a loadable one.

    Raises
    ------
    BuildError
        If the compiler fails or runs past ``timeout``, or the directory cannot be written (no partial file
        is left behind); one of ``errors`` if the new library does not load either.
    """
    with _LOCK:
        try:
            usable = checked_file(path, warn=False)
        except UnsafeCache as exc:
            _LOG.debug("replacing a refused file: %s", exc)
            usable = False
        if usable and intact(path):
            try:
                return load(path), None
            except errors as exc:
                _LOG.debug("%s does not load (%s); building it again", path, str(exc)[:200])
        seconds = _compile(path, source, cc, flags, what, timeout)
        return load(path), seconds


def _compile(dest: Path, source: str, cc: str, flags: Sequence[str], what: str, timeout: float) -> float:
    """Compile ``source`` (on the compiler's stdin) to this build's own temporary name beside ``dest``, renamed."""
    _sweep(dest.parent)
    t0 = time.perf_counter()
    try:
        with temporary(dest) as tmp:
            out = subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", str(tmp), "-x", "c", "-", "-lm"], input=source,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=timeout,
                                 check=False)
            if out.returncode != 0:
                raise BuildError(f"compiling {what} with {cc} failed: {out.stderr.strip()[:500]}")
            with open(tmp, "r+b") as fh:  # the digest of the library, appended (the loader maps by its headers)
                fh.write(_TAG + hashlib.sha256(fh.read()).hexdigest().encode())
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o700)  # whatever the umask: the cache's files are the user's alone
    except subprocess.TimeoutExpired:
        raise BuildError(f"compiling {what} with {cc} took more than {timeout:g} s; stopped") from None
    except OSError as exc:
        raise BuildError(f"building {what} into {dest.parent} with {cc} failed: {exc}") from None
    seconds = time.perf_counter() - t0
    _LOG.debug("built %s: %s in %.2f s", what, dest, seconds)
    return seconds


#: what precedes the hexadecimal SHA-256 of a library at its end (:func:`_compile`, :func:`intact`)
_TAG = b"\nqpcontrol-sha256:"


def intact(path: Path) -> bool:
    """True if the library ``path`` ends with the digest of the rest of it, appended by its build (:func:`built`).

    A library damaged in the cache (truncated by a crash, a full disk) would crash the process when the dynamic
    loader maps it; one that fails this test is treated as absent, and an explicit build replaces it.
    """
    try:
        data = path.read_bytes()
    except OSError:
        return False
    body, tag, digest = data[:-len(_TAG) - 64], data[-len(_TAG) - 64:-64], data[-64:]
    return tag == _TAG and hashlib.sha256(body).hexdigest().encode() == digest


#: the temporary names (:func:`qpcontrol._cache.temporary`) of :func:`_compile`'s libraries
_TEMP = re.compile(r"^\.[A-Za-z0-9_]+\.so\.(\d+)\.\d+\.tmp$")


def _sweep(directory: Path) -> None:
    """Remove the temporary files of builds that died (killed mid-compile: ``kill -9``, the OOM killer).

    Only :func:`_compile`'s own temporary names, only regular files of this user, and only where the process
    that made the name no longer exists on this machine *and* the file is older than :data:`COMPILE_TIMEOUT`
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
            if stat.S_ISREG(st.st_mode) and st.st_uid == os.getuid() and now - st.st_mtime > COMPILE_TIMEOUT:
                os.unlink(path)
                _LOG.debug("removed %s, left by a build that died (pid %s)", path, m.group(1))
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
    except (OverflowError, OSError):  # another user's process (PermissionError), or no such pid value
        pass
    return True
