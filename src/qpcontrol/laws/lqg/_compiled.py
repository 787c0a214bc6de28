r"""The compiled Riccati path: one C kernel, built only when asked, loaded only from the user's own cache.

``riccati_kernel.c`` (package data beside this module) holds the backward pass
of :func:`qpcontrol.laws.lqg.riccati` over the whole horizon and the
closed-loop rollout (see the file's header).  One source serves every size:
built as is, it takes ``n, m`` at run time (the *generic* kernel); built with
``-DQPC_N=n -DQPC_M=m`` it is *specialised* to those sizes (compile-time loop
bounds the compiler unrolls and vectorises; same flags otherwise, same
arithmetic up to the order of a few sums).  A specialised kernel pays for
small states (:data:`SPECIALISE_MAX_N`); the generic kernel answers for every
size no specialised kernel was built for.

**Building is an explicit step**: :func:`build_riccati_kernel` runs the system C compiler in the calling
thread (about a second) and returns a :class:`KernelBuild`; ``riccati(p, backend="compiled")`` builds
where the cache holds no kernel for its sizes (:func:`compiled_kernel`), since the caller asked for
compiled code.  Nothing else starts a compiler: the default ``riccati(p)`` uses a kernel already in the
cache, else the numpy path (:func:`cached_kernel`), saying which at debug level on
``logging.getLogger("qpcontrol")``.  No thread, no atexit hook, no file outside the cache.

**The cache** is ``checked_dir("riccati")`` of :mod:`qpcontrol._cache`, and a build follows
:func:`qpcontrol._cc.built` (temporary name, ``0700``, rename, under a lock a forked child replaces).  A
refused directory or file gives an :class:`~qpcontrol._cache.UnsafeCacheWarning` and the numpy path
(``backend="compiled"`` raises :class:`~qpcontrol.exceptions.SolverNotAvailable` with the reason).  The
file name is a key of the kernel source, the compiler's path and binary, the flags, the CPU's
instruction-set features and the sizes (:func:`kernel_key`): code built with ``-march=native`` is never
loaded on a CPU that may not run it; where the features are unknown the kernel is built without
``-march=native``.

Why a hand-written kernel and not generated code: the previous route (the step
unrolled by CasADi code generation, size about ``n^3``) took 0.36 s to build at
``n = 3``, 107 s at ``n = 20`` and over 15 minutes at ``n = 30``; this kernel
builds in about a second at every size (``benchmarks/bench_lqg.py``,
``docs/benchmarks.md``).
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import platform
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..._cache import UnsafeCache, checked_dir, checked_file
from ..._cc import BuildError, built, compiler, compiler_id, intact
from ...exceptions import InputError, SolverFailed, SolverNotAvailable
from .problem import LQProblem, RiccatiResult, Rollout, check_rollout, stage_failure

__all__ = ["KernelBuild", "build_riccati_kernel", "cached_kernel", "compiled_kernel", "compiled_available", "compiler",
           "cpu_features", "kernel_key", "kernel_status", "riccati_compiled", "rollout_compiled",
           "CompiledKernelWarning"]

_LOG = logging.getLogger("qpcontrol")

#: the kernel source, package data beside this module
KERNEL_FILE = "riccati_kernel.c"
#: the cache sub-directory of the kernels
CACHE_SUB = "riccati"
#: seconds a compiler run may take before it is stopped (a build takes about one)
BUILD_TIMEOUT = 60.0
#: the largest state dimension for which a first build is specialised to the sizes: there the constant loop
#: bounds pay (backward pass 2.4x faster than the generic kernel at n = 4, 2x at n = 8, 1.2-1.6x at n = 12),
#: above it they gain 0-15 %, within the noise (docs/benchmarks.md); the build takes the same time either way
SPECIALISE_MAX_N = 12
#: ``-O3 -march=native`` plus the value-safe part of fast-math: no errno, no signed zeros, no traps.
#: Not -ffast-math: it would reorder sums and, through crtfastmath, switch the whole process to
#: flush-to-zero when the library is loaded; not -ffinite-math-only: a failed stage must stay visible.
#: The kernel's vectors are one register of the target (8 lanes with AVX-512, 4 with AVX2, 2 otherwise; chosen
#: in the source from the compiler's target macros): 8 lanes on this AVX2 machine ran 2.4x (n = 12) and 5.7x
#: (n = 40) slower than 4 (docs/benchmarks.md).
_FLAGS_NATIVE = ("-O3", "-march=native", "-fno-math-errno", "-fno-signed-zeros", "-fno-trapping-math")
#: x86 only: let the compiler's own vectorisation of the short loops use 512-bit registers too
_FLAGS_X86 = ("-mprefer-vector-width=512",)
#: unknown CPU features: baseline instruction set, two-lane vectors (SSE2, NEON), 4 x 8 tiles
_FLAGS_PORTABLE = ("-O2", "-DQPC_TR=4", "-DQPC_VL=2", "-fno-math-errno", "-fno-signed-zeros", "-fno-trapping-math")

_LIBS: dict[str, ctypes.CDLL] = {}  # loaded kernels by path (dict operations are atomic under the GIL)
_FAILED: dict[str, str] = {}  # files that failed to load in this process, by path: the reason (not retried)
_CHOSEN: dict[tuple[int, int], ctypes.CDLL] = {}  # the kernel used for (n, m) in this process, once loaded


class CompiledKernelWarning(RuntimeWarning):
    """A kernel in the cache passed the checks but could not be loaded: the numpy path answered."""


@dataclass(frozen=True)
class KernelBuild:
    """The result of :func:`build_riccati_kernel`.

    Attributes
    ----------
    path : pathlib.Path
        The shared library in the user's cache.
    seconds : float
        Wall time of the compiler run; ``0.0`` where a kernel already in the cache was reused.
    sizes : tuple of int or None
        ``(n, m)`` the kernel is specialised to, ``None`` for the generic kernel (any size).
    reused : bool
        True if the cache already held the kernel (nothing was compiled).
    compiler : str
        The compiler used (or that would have been used).
    flags : tuple of str
        Its flags.
    """

    path: Path
    seconds: float
    sizes: tuple[int, int] | None
    reused: bool
    compiler: str
    flags: tuple[str, ...]


def compiled_available() -> bool:
    """True if a C compiler is found (see :func:`compiler`)."""
    return compiler() is not None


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


def _flags(features: str | None, sizes: tuple[int, int] | None) -> tuple[str, ...]:
    base: tuple[str, ...]
    if features is None:
        base = _FLAGS_PORTABLE
    else:
        x86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")
        base = _FLAGS_NATIVE + (_FLAGS_X86 if x86 else ())
    return base if sizes is None else base + (f"-DQPC_N={sizes[0]}", f"-DQPC_M={sizes[1]}")


@functools.lru_cache(maxsize=1)
def _source() -> str:
    return resources.files(__package__).joinpath(KERNEL_FILE).read_text()


def kernel_key(cc: str, sizes: tuple[int, int] | None = None) -> str:
    """The cache key of a kernel: its source, the compiler (path and binary), flags, CPU features and sizes."""
    return _kernel_key(cc, cpu_features(), sizes)


@functools.lru_cache(maxsize=64)
def _kernel_key(cc: str, features: str | None, sizes: tuple[int, int] | None) -> str:
    parts = [_source(), cc, compiler_id(cc), " ".join(_flags(features, sizes)), features or "portable",
             platform.machine(), "generic" if sizes is None else f"{sizes[0]}x{sizes[1]}"]
    return hashlib.sha1("\0".join(parts).encode()).hexdigest()[:16]


def _file_name(cc: str, sizes: tuple[int, int] | None) -> str:
    tag = "generic" if sizes is None else f"n{sizes[0]}_m{sizes[1]}"
    return f"riccati_kernel_{tag}_{kernel_key(cc, sizes)}.so"


def _check_sizes(n: int | None, m: int | None) -> tuple[int, int] | None:
    if n is None and m is None:
        return None
    for name, v in (("n", n), ("m", m)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InputError(f"build_riccati_kernel: `{name}` must be a positive integer (or both None for the "
                             f"generic kernel); got {v!r}")
    return int(n), int(m)  # type: ignore[arg-type]


def _load(path: Path) -> ctypes.CDLL:
    """Load a checked kernel file (remembered); a failure is remembered too and raised as SolverNotAvailable."""
    key = str(path)
    lib = _LIBS.get(key)
    if lib is not None:
        return lib
    if key in _FAILED:
        raise SolverNotAvailable(_FAILED[key])
    if not intact(path):  # mapping a damaged library (truncated by a crash) would crash the process
        _FAILED[key] = (f"the compiled Riccati kernel {path} could not be loaded: it is damaged or not one "
                        "qpcontrol built (the digest its build appended does not match)")
        raise SolverNotAvailable(_FAILED[key])
    try:
        lib = ctypes.CDLL(key)
        lib.riccati_horizon.argtypes = [ctypes.c_int] * 3 + [ctypes.c_void_p] * 12
        lib.riccati_horizon.restype = ctypes.c_int
        lib.rollout.argtypes = [ctypes.c_int] * 3 + [ctypes.c_void_p] * 10
        lib.rollout.restype = ctypes.c_double
    except (OSError, AttributeError) as exc:
        _FAILED[key] = f"the compiled Riccati kernel {path} could not be loaded: {exc}"
        raise SolverNotAvailable(_FAILED[key]) from None
    _LIBS[key] = lib
    _LOG.debug("riccati: loaded the compiled kernel %s", path)
    return lib


def _reload(path: Path) -> ctypes.CDLL:
    """:func:`_load`, trying again a file that failed before (an explicit build: it may have been replaced)."""
    _FAILED.pop(str(path), None)
    return _load(path)


def cached_kernel(n: int, m: int) -> ctypes.CDLL | None:
    """The kernel the default path uses for sizes ``(n, m)``, or ``None``; nothing is built.

    The specialised one if it is in the cache, else the generic one if it is.  A refused directory or file warns
    (:class:`~qpcontrol._cache.UnsafeCacheWarning`), a kernel that fails to load warns once
    (:class:`CompiledKernelWarning`); both give ``None``.
    """
    lib = _CHOSEN.get((n, m))
    if lib is not None:
        return lib
    cc = compiler()
    if cc is None:
        _LOG.debug("riccati: no C compiler, so no compiled kernel; the numpy path answers")
        return None
    d = checked_dir(CACHE_SUB, create=False)  # checked once: a refused directory warns once per call
    for sizes in ((n, m), None):
        path = None if d is None else d / _file_name(cc, sizes)
        if path is None or (str(path) not in _LIBS and not checked_file(path)):
            continue
        if str(path) not in _LIBS and not intact(path):  # damaged, or built before libraries carried a digest
            _LOG.debug("riccati: %s does not end with its build's digest: not loaded (build_riccati_kernel() "
                       "replaces it)", path)
            continue
        failed_before = str(path) in _FAILED
        try:
            lib = _CHOSEN[(n, m)] = _load(path)
            _LOG.debug("riccati: n=%d, m=%d answer through the compiled kernel %s", n, m, path)
            return lib
        except SolverNotAvailable as exc:
            if not failed_before:  # said once per file
                warnings.warn(f"{exc}; the numpy path answers (build_riccati_kernel() replaces it)",
                              CompiledKernelWarning, stacklevel=3)
    _LOG.debug("riccati: no compiled kernel for n=%d, m=%d in the cache; the numpy path answers "
               "(qpcontrol.build_riccati_kernel builds one)", n, m)
    return None


def build_riccati_kernel(n: int | None = None, m: int | None = None) -> KernelBuild:
    """Build the compiled Riccati kernel into the user's cache, in the calling thread, and load it.

    Parameters
    ----------
    n, m : int, optional
        Sizes to specialise the kernel to (state and input dimensions as compile-time constants); both
        omitted: the generic kernel, for every size.

    Returns
    -------
    KernelBuild
        Where it is, how long the compiler ran (``0.0`` and ``reused=True`` where the cache held it already).

    Raises
    ------
    SolverNotAvailable
        If no compiler is found, the cache directory is refused (owner, mode, link) or cannot be created,
        the compiler fails or runs longer than :data:`BUILD_TIMEOUT`, or the built library does not load;
        the message says which.
    InputError
        If ``n`` or ``m`` is not a positive integer, or only one of them is given.
    """
    return _build(_check_sizes(n, m))[0]


def _build(sizes: tuple[int, int] | None) -> tuple[KernelBuild, ctypes.CDLL]:
    """:func:`build_riccati_kernel` of checked sizes, and the loaded kernel."""
    cc = compiler()
    if cc is None:
        raise SolverNotAvailable("no C compiler found ($QPCONTROL_CC, $CC, cc, gcc) for the compiled Riccati kernel")
    try:
        d = checked_dir(CACHE_SUB, warn=False)
    except UnsafeCache as exc:
        raise SolverNotAvailable(f"the compiled Riccati kernel is not built or loaded: {exc}") from None
    if d is None:
        raise SolverNotAvailable("the cache directory for the compiled Riccati kernel cannot be created "
                                 "($QPCONTROL_CACHE, $XDG_CACHE_HOME, ~/.cache)")
    path, flags = d / _file_name(cc, sizes), _flags(cpu_features(), sizes)
    try:
        lib, seconds = built(path, _source(), cc, flags, _reload, (SolverNotAvailable,), what="the Riccati kernel",
                             timeout=BUILD_TIMEOUT)
    except BuildError as exc:
        raise SolverNotAvailable(str(exc)) from None
    if sizes is not None:
        _CHOSEN[sizes] = lib  # from now on the default path of these sizes runs it
    return KernelBuild(path, seconds or 0.0, sizes, seconds is None, cc, flags), lib


def kernel_status(n: int | None = None, m: int | None = None) -> str:
    """The state of the kernel of sizes ``(n, m)`` (generic if omitted); builds nothing.

    ``"loaded"``, ``"built"`` (in the checked cache, not loaded yet), ``"failed"`` (did not load in this
    process), ``"absent"`` or ``"no compiler"``.
    """
    sizes = _check_sizes(n, m)
    cc = compiler()
    if cc is None:
        return "no compiler"
    d = checked_dir(CACHE_SUB, create=False)
    if d is None:
        return "absent"
    path = str(d / _file_name(cc, sizes))
    if path in _LIBS:
        return "loaded"
    if path in _FAILED:
        return "failed"
    return "built" if checked_file(Path(path)) and intact(Path(path)) else "absent"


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
    if status == -2:
        raise SolverFailed(f"the compiled Riccati kernel was built for other sizes than n={n}, m={m}",
                           status="solver_error")
    if status < 0:
        raise SolverFailed("the compiled Riccati kernel could not allocate its work arrays", status="solver_error")
    if status > 0:
        raise stage_failure(p, V, status - 1, "compiled")
    return RiccatiResult(V, v, c, K, k)


def compiled_kernel(n: int, m: int) -> ctypes.CDLL:
    """The kernel ``backend="compiled"`` runs for sizes ``(n, m)``, built now (in this thread) if needed.

    The kernel specialised to ``(n, m)`` if the cache holds it, else the generic kernel if the cache holds
    it, else a new build: specialised up to :data:`SPECIALISE_MAX_N`, generic above.  A kernel in the cache
    is never rebuilt into another (a specialised kernel next to a generic one is the caller's explicit
    :func:`build_riccati_kernel` ``(n, m)``).

    Raises
    ------
    SolverNotAvailable
        As :func:`build_riccati_kernel`.
    """
    lib = _CHOSEN.get((n, m))
    if lib is None:
        held = [s for s in ((n, m), None) if _held(s)]
        sizes = held[0] if held else (n, m) if n <= SPECIALISE_MAX_N else None
        lib = _CHOSEN[(n, m)] = _build(sizes)[1]
    return lib


def _held(sizes: tuple[int, int] | None) -> bool:
    """True if the checked cache holds the kernel of ``sizes`` (quietly: a refusal is reported by the build)."""
    cc = compiler()
    try:
        d = checked_dir(CACHE_SUB, create=False, warn=False)
        return cc is not None and d is not None and checked_file(d / _file_name(cc, sizes), warn=False) \
            and intact(d / _file_name(cc, sizes))
    except UnsafeCache:
        return False


def riccati_compiled(problem: LQProblem, lib: ctypes.CDLL | None = None) -> RiccatiResult:
    """The backward recursion through the compiled kernel (the numpy path's result to round-off).

    ``lib`` is a loaded kernel (from :func:`cached_kernel`); without it the kernel is built if needed.

    Raises
    ------
    SolverNotAvailable
        If no compiler is found, the cache is refused, or the kernel cannot be built or loaded.
    SolverFailed
        If the recursion overflows, or some :math:`S_t` loses its positive definiteness to round-off;
        the message names the stage.
    """
    return _backward(problem, compiled_kernel(problem.n, problem.m) if lib is None else lib)


def rollout_compiled(problem: LQProblem, x0: np.ndarray, policy: RiccatiResult,
                     drift: np.ndarray | None = None, lib: ctypes.CDLL | None = None) -> Rollout:
    """The closed loop ``u_t = -K_t x_t + k_t`` in compiled code, from validated arguments.

    ``drift`` (T, n) replaces ``problem.a`` (the noise of a sampled rollout added to it); ``lib`` as for
    :func:`riccati_compiled`.

    Raises
    ------
    SolverNotAvailable
        As :func:`riccati_compiled`.
    SolverFailed
        If the state overflows; the message names the step.
    """
    lib = compiled_kernel(problem.n, problem.m) if lib is None else lib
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
