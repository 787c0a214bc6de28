r"""The compiled Riccati path: one C kernel for every size, built once per machine, never waited on for long.

``riccati_kernel.c`` (package data beside this module) holds the backward pass
of :func:`qpcontrol.laws.lqg.riccati` over the whole horizon and the
closed-loop rollout, for any ``n, m`` given at run time: a register-tiled
product kernel over zero-padded work arrays, a Cholesky factorisation of the
``m x m`` matrix :math:`S_t` and its triangular solves (see the file's
header).  Its size does not depend on the problem, so it is compiled once per
machine (about a second) with the system C compiler, into a cache directory,
under a key made of the kernel source, the compiler's path and
binary (its identity stands for its version) and flags and a hash of the
CPU's instruction-set features (:func:`kernel_key`):
code built with ``-march=native`` is never loaded on a CPU that may not run
it.  Where the features are unknown the kernel is built without
``-march=native``.

A call never waits on the compiler for longer than :func:`build_wait`
seconds (``$QPCONTROL_BUILD_WAIT``, default :data:`BUILD_WAIT`): past it the
caller gets :class:`~qpcontrol.exceptions.SolverNotAvailable` (and
:func:`qpcontrol.laws.lqg.riccati` the numpy path, with a
:class:`CompiledKernelWarning`), while the build finishes in a background
thread and later calls load it.  Without a compiler, or when the build or the
load fails, the same fallback applies.

Why a hand-written kernel and not generated code: the previous route (the step
unrolled by CasADi code generation, size about ``n^3``) took 0.36 s to build at
``n = 3``, 107 s at ``n = 20`` and over 15 minutes at ``n = 30``; this kernel
builds in 0.6-1.1 s for every size and, with the rollout, runs at 0.02-0.05 of
the straightforward numpy recursion at ``n = 12`` and 0.28-0.38 at ``n = 40``
(``benchmarks/bench_lqg.py``, ``docs/benchmarks.md``).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
from importlib import resources
from pathlib import Path

import numpy as np

from ..._cc import compiler
from ...exceptions import InputError, SolverFailed, SolverNotAvailable
from .problem import LQProblem, RiccatiResult, Rollout, check_rollout, stage_failure

__all__ = ["compiled_available", "riccati_compiled", "riccati_rollout_compiled", "rollout_compiled",
           "CompiledKernelWarning", "compiler", "cpu_features", "kernel_key", "cache_dir", "build_wait",
           "kernel_status", "BUILD_WAIT"]

#: the kernel source, package data beside this module
KERNEL_FILE = "riccati_kernel.c"
#: seconds a call waits for a build in progress before the numpy path answers (``$QPCONTROL_BUILD_WAIT``)
BUILD_WAIT = 5.0
#: ``-O3 -march=native`` plus the value-safe part of fast-math: no errno, no signed zeros, no traps.
#: Not -ffast-math: it would reorder sums and, through crtfastmath, switch the whole process to
#: flush-to-zero when the library is loaded; not -ffinite-math-only: a failed stage must stay visible.
#: The kernel's defaults (6 x 8 tiles, 8-lane vectors: one AVX-512 or two AVX2 registers per row) measured
#: best of 4/6/8/12 rows x 8/16 columns x 4/8 lanes here (n = 12, 40, 64; docs/benchmarks.md).
_FLAGS_NATIVE = ("-O3", "-march=native", "-fno-math-errno", "-fno-signed-zeros", "-fno-trapping-math")
#: x86 only: let the compiler's own vectorisation of the short loops use 512-bit registers too
_FLAGS_X86 = ("-mprefer-vector-width=512",)
#: unknown CPU features: baseline instruction set, two-lane vectors (SSE2, NEON), 4 x 8 tiles
_FLAGS_PORTABLE = ("-O2", "-DQPC_TR=4", "-DQPC_VL=2", "-fno-math-errno", "-fno-signed-zeros", "-fno-trapping-math")

_LOCK = threading.Lock()
_LIBS: dict[str, ctypes.CDLL] = {}  # loaded kernels by path
_FAILED: dict[str, str] = {}  # builds or loads that failed in this process, by path: the reason
_BUILDS: dict[str, _Build] = {}  # builds started by this process, by path


class CompiledKernelWarning(RuntimeWarning):
    """The compiled Riccati kernel could not be found, built in time or loaded: the numpy path answered."""


def compiled_available() -> bool:
    """True if a C compiler is found (see :func:`compiler`)."""
    return compiler() is not None


def build_wait() -> float:
    """Seconds a call waits for the kernel's build: ``$QPCONTROL_BUILD_WAIT`` or :data:`BUILD_WAIT`.

    Raises
    ------
    InputError
        If ``$QPCONTROL_BUILD_WAIT`` is not a number >= 0.
    """
    raw = os.environ.get("QPCONTROL_BUILD_WAIT")
    if raw is None or raw == "":
        return BUILD_WAIT
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not value >= 0:
        raise InputError(f"$QPCONTROL_BUILD_WAIT must be a number of seconds >= 0; got {raw!r}")
    return value


@functools.lru_cache(maxsize=16)
def _compiler_id(cc: str) -> str:
    """The compiler binary's identity (resolved path, size, modification time): a new version is a new binary.

    Not ``cc --version``: asking the compiler would make a call wait on it.
    """
    real = os.path.realpath(cc)
    try:
        st = os.stat(real)
    except OSError:
        return real
    return f"{real} {st.st_size} {st.st_mtime_ns}"


@functools.lru_cache(maxsize=1)
def cpu_features() -> str | None:
    """A hash of the CPU's instruction-set features (``/proc/cpuinfo`` flags), or ``None`` if unknown.

    Code built with ``-march=native`` runs only on CPUs with the same features, so the kernel cache is
    keyed by this; where it is unknown the kernel is built without ``-march=native``.
    """
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            flags = " ".join(sorted(set(value.split())))
            return hashlib.sha1(f"{platform.machine()} {flags}".encode()).hexdigest()[:16]
    return None


def _flags(features: str | None) -> tuple[str, ...]:
    if features is None:
        return _FLAGS_PORTABLE
    x86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")
    return _FLAGS_NATIVE + (_FLAGS_X86 if x86 else ())


@functools.lru_cache(maxsize=1)
def _source() -> str:
    return resources.files(__package__).joinpath(KERNEL_FILE).read_text()


def kernel_key(cc: str) -> str:
    """The cache key of the kernel: its source, the compiler (path and binary), its flags, the CPU's features."""
    return _kernel_key(cc, cpu_features())


@functools.lru_cache(maxsize=16)
def _kernel_key(cc: str, features: str | None) -> str:
    parts = [_source(), cc, _compiler_id(cc), " ".join(_flags(features)), features or "portable", platform.machine()]
    return hashlib.sha1("\0".join(parts).encode()).hexdigest()[:16]


def cache_dir() -> Path:
    """``$QPCONTROL_CACHE``, or ``qpcontrol-cache-<uid>`` in the system's temporary directory."""
    base = os.environ.get("QPCONTROL_CACHE") or os.path.join(tempfile.gettempdir(), f"qpcontrol-cache-{os.getuid()}")
    return Path(base)


class _Build:
    """One compiler run in the background: it writes a temporary file, renamed into place when it succeeds."""

    def __init__(self, cc: str, so: Path):
        self.so, self.cc, self.started, self.error = so, cc, time.monotonic(), ""
        self.done = threading.Event()
        so.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix="build-", dir=so.parent))
        src = self.tmp / KERNEL_FILE
        src.write_text(_source())
        cmd = [cc, *_flags(cpu_features()), "-shared", "-fPIC", str(src), "-o", str(self.tmp / so.name), "-lm"]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        threading.Thread(target=self._finish, name=f"qpcontrol-build-{so.name}", daemon=True).start()

    def _finish(self) -> None:
        try:
            _, err = self.proc.communicate()
            if self.proc.returncode == 0:
                os.replace(self.tmp / self.so.name, self.so)  # atomic: no reader sees a partial file
            else:
                self.error = f"compiling the Riccati kernel with {self.cc} failed: {err.strip()[:500]}"
        except OSError as exc:
            self.error = f"installing the built Riccati kernel at {self.so} failed: {exc}"
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.done.set()


def kernel_status() -> str:
    """``"loaded"``, ``"built"`` (in the cache, not loaded yet), ``"building"``, ``"failed"`` or ``"absent"``."""
    cc = compiler()
    if cc is None:
        return "absent"
    so = str(cache_dir() / f"riccati_kernel_{kernel_key(cc)}.so")
    with _LOCK:
        if so in _LIBS:
            return "loaded"
        if so in _FAILED:
            return "failed"
        build = _BUILDS.get(so)
        if build is not None and not build.done.is_set():
            return "building"
    return "built" if os.path.exists(so) else "absent"


def _library() -> ctypes.CDLL:
    """The loaded kernel, building it first if needed (waiting at most :func:`build_wait` seconds).

    A build or load that failed is remembered for the life of the process (not retried at every call).

    Raises
    ------
    SolverNotAvailable
        If no compiler is found, the build fails or is still running past the bound, or the library does
        not load; the message says which.
    """
    cc = compiler()
    if cc is None:
        raise SolverNotAvailable("no C compiler found ($QPCONTROL_CC, $CC, cc, gcc) for the compiled Riccati kernel")
    so = cache_dir() / f"riccati_kernel_{kernel_key(cc)}.so"
    key = str(so)
    with _LOCK:
        if key in _LIBS:
            return _LIBS[key]
        if key in _FAILED:
            raise SolverNotAvailable(_FAILED[key])
        build = _BUILDS.get(key)
        if build is None and not so.exists():
            try:
                build = _BUILDS[key] = _Build(cc, so)
            except OSError as exc:  # an unwritable cache directory, a compiler that cannot be executed
                _FAILED[key] = f"could not start building the Riccati kernel in {so.parent} with {cc}: {exc}"
                raise SolverNotAvailable(_FAILED[key]) from None
    if build is not None:
        wait = build_wait()
        if not build.done.wait(max(0.0, build.started + wait - time.monotonic())):
            raise SolverNotAvailable(f"the compiled Riccati kernel is still being built (more than {wait:g} s; "
                                     "$QPCONTROL_BUILD_WAIT); it finishes in the background")
        if build.error:
            with _LOCK:
                _FAILED[key] = build.error
            raise SolverNotAvailable(build.error)
    with _LOCK:
        if key in _LIBS:
            return _LIBS[key]
        try:
            lib = ctypes.CDLL(key)
            lib.riccati_horizon.argtypes = [ctypes.c_int] * 3 + [ctypes.c_void_p] * 12
            lib.riccati_horizon.restype = ctypes.c_int
            lib.rollout.argtypes = [ctypes.c_int] * 3 + [ctypes.c_void_p] * 10
            lib.rollout.restype = ctypes.c_double
        except (OSError, AttributeError) as exc:
            _FAILED[key] = f"the compiled Riccati kernel {so} could not be loaded: {exc}"
            raise SolverNotAvailable(_FAILED[key]) from None
        _LIBS[key] = lib
        return lib


def _ptr(a: np.ndarray) -> int:
    """The address of a C-contiguous float64 array (``ctypes.c_void_p`` arguments take it as an int)."""
    assert a.dtype == np.float64 and a.flags.c_contiguous
    return a.ctypes.data


def _backward(p: LQProblem, lib: ctypes.CDLL) -> RiccatiResult:
    T, n, m = p.T, p.n, p.m
    V, v, c = np.empty((T + 1, n, n)), np.empty((T + 1, n)), np.empty(T + 1)
    K, k = np.empty((T, m, n)), np.empty((T, m))
    data = [np.ascontiguousarray(x) for x in (p.A, p.a, p.B, p.R, p.r, p.H, p.Q)]  # no copy: stored so
    status = lib.riccati_horizon(T, n, m, *[_ptr(x) for x in data], _ptr(V), _ptr(v), _ptr(c), _ptr(K), _ptr(k))
    if status < 0:
        raise SolverFailed("the compiled Riccati kernel could not allocate its work arrays", status="solver_error")
    if status > 0:
        raise stage_failure(p, V, status - 1, "compiled")
    return RiccatiResult(V, v, c, K, k)


def riccati_compiled(problem: LQProblem) -> RiccatiResult:
    """The backward recursion through the compiled kernel (the numpy path's result to round-off).

    Raises
    ------
    SolverNotAvailable
        If no compiler is found, or the kernel cannot be built (in time) or loaded.
    SolverFailed
        If the recursion overflows; the message names the stage.
    NonConvexError
        If some :math:`S_t` is not positive definite.
    """
    return _backward(problem, _library())


def rollout_compiled(problem: LQProblem, x0: np.ndarray, policy: RiccatiResult,
                     drift: np.ndarray | None = None) -> Rollout:
    """The closed loop ``u_t = -K_t x_t + k_t`` in compiled code, from validated arguments.

    ``drift`` (T, n) replaces ``problem.a`` (the noise of a sampled rollout added to it).

    Raises
    ------
    SolverNotAvailable
        As :func:`riccati_compiled`.
    SolverFailed
        If the state overflows; the message names the step.
    """
    lib = _library()
    T, n, m = problem.T, problem.n, problem.m
    x, u = np.empty((T + 1, n)), np.empty((T, m))
    x[0] = x0
    a = problem.a if drift is None else drift
    A, a, B, R, r, H, K, k = (np.ascontiguousarray(z, dtype=np.float64) for z in
                              (problem.A, a, problem.B, problem.R, problem.r, problem.H, policy.K, policy.k))
    cost = lib.rollout(T, n, m, _ptr(A), _ptr(a), _ptr(B), _ptr(K), _ptr(k), _ptr(R), _ptr(r), _ptr(H),
                       _ptr(x), _ptr(u))
    check_rollout(x, float(cost), "compiled")
    return Rollout(x, u, float(cost))


def riccati_rollout_compiled(problem: LQProblem, x0: np.ndarray) -> tuple[RiccatiResult, Rollout]:
    """Backward pass and noise-free closed-loop rollout, both in compiled code.

    Raises
    ------
    SolverNotAvailable, SolverFailed, NonConvexError
        As :func:`riccati_compiled`.
    """
    res = riccati_compiled(problem)
    return res, rollout_compiled(problem, np.asarray(x0, dtype=np.float64), res)
