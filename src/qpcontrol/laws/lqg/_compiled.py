r"""A compiled Riccati path: the step of :func:`qpcontrol.laws.lqg.riccati` generated as C by CasADi.

The Riccati step (module docstring of :mod:`qpcontrol.laws.lqg.riccati`) is written
once as a CasADi SX function of fixed sizes ``(n, m)``: :math:`S^{-1}` through
a symbolic Cholesky factor of the ``m x m`` matrix :math:`S`.  CasADi
generates straight-line C for it; a small C driver loops over the horizon
(backward pass, then the closed-loop rollout) so that no Python runs per
step; it lives in ``riccati_kernel.c`` beside this module (package data).  The
result is compiled once per ``(n, m)`` with the system C compiler
(``cc -O3 -march=native``) into a cache directory keyed by the kernel source,
the compiler, its version and flags and the CPU's instruction-set features
(:func:`kernel_key`), and loaded with ctypes.

Why this and not numba: measured in ``benchmarks/bench_lqg.py``, the
generated code keeps the per-step cost near the arithmetic itself, needs no
new dependency, and its derivation is the same symbolic expression the tests
compare with the numpy path.  Where no C compiler exists, or the build or the
load fails, :func:`qpcontrol.laws.lqg.riccati` answers through the lean numpy
path with a :class:`CompiledKernelWarning`.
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
from importlib import resources
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ...exceptions import SolverFailed, SolverNotAvailable
from .problem import LQProblem, RiccatiResult, Rollout, check_rollout, stage_failure

__all__ = ["compiled_available", "riccati_compiled", "riccati_rollout_compiled", "CompiledKernelWarning", "compiler",
           "cpu_features", "kernel_key", "cache_dir"]

_VERSION = "6"
#: the horizon loop and the rollout, shipped as package data beside this module
_DRIVER_FILE = "riccati_kernel.c"
#: ``-O3 -march=native`` plus the value-safe part of fast-math: no errno, no signed zeros, no
#: traps, finite values (a failed step is caught afterwards by checking the outputs are finite).
#: Measured 1.25 ms instead of 1.78 ms for T = 1000, n = 12, m = 4, results within 2e-15.
#: Not -ffast-math itself: it would also reorder sums and, through crtfastmath, switch the
#: whole process to flush-to-zero when the library is loaded.
_CFLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fno-signed-zeros", "-fno-trapping-math",
           "-ffinite-math-only")
_LIBS: dict[str, ctypes.CDLL] = {}  # loaded libraries by path



class CompiledKernelWarning(RuntimeWarning):
    """The compiled Riccati kernel could not be found, built or loaded: the numpy path answered instead."""


def compiler() -> str | None:
    """The C compiler: ``$QPCONTROL_CC``, else ``$CC``, else ``cc`` or ``gcc`` on the PATH; ``None`` if absent.

    A name set in ``$QPCONTROL_CC`` or ``$CC`` that does not resolve to an executable gives ``None``
    (no fallback to another compiler: the user asked for that one).
    """
    for var in ("QPCONTROL_CC", "CC"):
        name = os.environ.get(var)
        if name:
            return shutil.which(name)
    return shutil.which("cc") or shutil.which("gcc")


def compiled_available() -> bool:
    """True if a C compiler is found (see :func:`compiler`)."""
    return compiler() is not None


@functools.lru_cache(maxsize=8)
def _compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (out.stdout or out.stderr).strip().splitlines()[0] if (out.stdout or out.stderr).strip() else "unknown"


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


def _flags() -> tuple[str, ...]:
    return _CFLAGS if cpu_features() is not None else tuple(f for f in _CFLAGS if f != "-march=native")


def kernel_key(n: int, m: int, cc: str) -> str:
    """The cache key of the kernel for sizes ``(n, m)``: kernel source and version, compiler, its flags, CPU."""
    parts = [_VERSION, str(n), str(m), getattr(ca, "__version__", ""), _driver_source(), cc, _compiler_version(cc),
             " ".join(_flags()), cpu_features() or "portable", platform.machine()]
    return hashlib.sha1("\0".join(parts).encode()).hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def _driver_source() -> str:
    return resources.files(__package__).joinpath(_DRIVER_FILE).read_text()


def _chol_solve(S: ca.SX, rhs: ca.SX) -> ca.SX:
    """Symbolic Cholesky solve ``S^{-1} rhs`` for a small SPD ``S``."""
    m = S.shape[0]
    L = [[ca.SX(0) for _ in range(m)] for _ in range(m)]
    for j in range(m):
        s = S[j, j] - sum((L[j][p] * L[j][p] for p in range(j)), ca.SX(0))
        L[j][j] = ca.sqrt(s)
        for i in range(j + 1, m):
            L[i][j] = (S[i, j] - sum((L[i][p] * L[j][p] for p in range(j)), ca.SX(0))) / L[j][j]
    cols = []
    for c in range(rhs.shape[1]):
        y: list[Any] = []
        for i in range(m):
            y.append((rhs[i, c] - sum((L[i][p] * y[p] for p in range(i)), ca.SX(0))) / L[i][i])
        xs: list[Any] = [None] * m
        for i in range(m - 1, -1, -1):
            xs[i] = (y[i] - sum((L[p][i] * xs[p] for p in range(i + 1, m)), ca.SX(0))) / L[i][i]
        cols.append(ca.vertcat(*xs))
    return ca.horzcat(*cols)


def _symmetric(entry, n: int) -> ca.SX:  # noqa: ANN001
    """An ``n x n`` SX matrix whose entry ``(i, j)`` is computed once for ``i <= j`` and mirrored."""
    M = ca.SX(n, n)
    for i in range(n):
        for j in range(i, n):
            e = entry(i, j)
            M[i, j] = e
            M[j, i] = e
    return M


def _step_function(n: int, m: int) -> ca.Function:
    """One Riccati step, exploiting symmetry: only the upper triangles of V_{t+1}, S and V_t are formed.

    ``V_t = R + A'(VA) - G'K`` with ``G = B'VA`` (so that ``A'VB K = G'K``), ``S = H + B'VB``,
    ``[K, -k] = S^{-1}[G, B'w]``, ``v_t = r - A'w + K'B'w``, ``c = tr(VQ) + a'Va - 2v'a + k'B'w``.
    """
    Vn, vn = ca.SX.sym("Vn", n, n), ca.SX.sym("vn", n)
    # A and B arrive row-major (numpy's layout), i.e. as column-major A' and B'
    At, a, Bt = ca.SX.sym("At", n, n), ca.SX.sym("a", n), ca.SX.sym("Bt", m, n)
    A, B = At.T, Bt.T
    R, r, H, Q = ca.SX.sym("R", n, n), ca.SX.sym("r", n), ca.SX.sym("H", m, m), ca.SX.sym("Q", n, n)
    Vs = _symmetric(lambda i, j: Vn[i, j], n)  # reads the upper triangle only
    VA, VB = ca.mtimes(Vs, A), ca.mtimes(Vs, B)
    w = ca.mtimes(Vs, a) - vn
    G = ca.mtimes(B.T, VA)
    S = H + _symmetric(lambda i, j: ca.dot(B[:, i], VB[:, j]), m)
    Btw = ca.mtimes(B.T, w)
    sol = _chol_solve(S, ca.horzcat(G, -Btw))
    K, k = sol[:, :n], sol[:, n]
    V = _symmetric(lambda i, j: R[i, j] + ca.dot(A[:, i], VA[:, j]) - ca.dot(G[:, i], K[:, j]), n)
    v = r - ca.mtimes(A.T, w) + ca.mtimes(K.T, Btw)
    c = ca.sum1(ca.sum2(Vs * Q)) + ca.dot(a, w + vn) - 2 * ca.dot(vn, a) + ca.dot(k, Btw)
    # K leaves as column-major K' = row-major K
    return ca.Function("riccati_step", [Vn, vn, At, a, Bt, R, r, H, Q], [V, v, c, K.T, k])


def cache_dir() -> Path:
    """``$QPCONTROL_CACHE``, or ``qpcontrol-cache-<uid>`` in the system's temporary directory."""
    base = os.environ.get("QPCONTROL_CACHE") or os.path.join(tempfile.gettempdir(), f"qpcontrol-cache-{os.getuid()}")
    return Path(base)


def _library(n: int, m: int) -> ctypes.CDLL:
    """Build (once per key, see :func:`kernel_key`) and load the kernel for sizes ``(n, m)``.

    Raises
    ------
    SolverNotAvailable
        If no compiler is found, the build fails or the library does not load.
    """
    cc = compiler()
    if cc is None:
        raise SolverNotAvailable("no C compiler found ($QPCONTROL_CC, $CC, cc, gcc) for the compiled Riccati kernel")
    d = cache_dir()
    so = d / f"riccati_{n}x{m}_{kernel_key(n, m, cc)}.so"
    if str(so) in _LIBS:
        return _LIBS[str(so)]
    try:
        d.mkdir(parents=True, exist_ok=True)
        if not so.exists():
            _build(n, m, cc, d, so)
        lib = ctypes.CDLL(str(so))
    except OSError as exc:
        raise SolverNotAvailable(f"the compiled Riccati kernel {so} could not be built or loaded: {exc}") from None
    dp = ctypes.POINTER(ctypes.c_double)
    lib.riccati_horizon.argtypes = [ctypes.c_int] * 3 + [dp] * 12
    lib.riccati_horizon.restype = ctypes.c_int
    lib.rollout.argtypes = [ctypes.c_int] * 3 + [dp] * 10
    lib.rollout.restype = ctypes.c_double
    _LIBS[str(so)] = lib
    return lib


def _build(n: int, m: int, cc: str, d: Path, so: Path) -> None:
    with tempfile.TemporaryDirectory(dir=d) as tmp:
        cg = ca.CodeGenerator("step.c", {"with_header": False})
        cg.add(_step_function(n, m))
        cg.generate(tmp + os.sep)
        src = Path(tmp) / "kernel.c"
        src.write_text((Path(tmp) / "step.c").read_text() + _driver_source())
        out = Path(tmp) / so.name
        cmd = [cc, *_flags(), "-shared", "-fPIC", str(src), "-o", str(out), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True)
        except (OSError, subprocess.SubprocessError) as exc:
            raise SolverNotAvailable(f"running the C compiler {cc} failed: {exc}") from None
        if proc.returncode != 0:
            raise SolverNotAvailable(f"compiling the Riccati kernel with {cc} failed: {proc.stderr.strip()[:500]}")
        os.replace(out, so)  # atomic: concurrent builders never see a partial file


def _ptr(a: np.ndarray) -> ctypes._Pointer:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _data(p: LQProblem) -> list[np.ndarray]:
    """The problem's arrays as C-contiguous float64 (no copy: LQProblem already stores them so)."""
    return [np.ascontiguousarray(x) for x in (p.A, p.a, p.B, p.R, p.r, p.H, p.Q)]


def _backward(p: LQProblem, lib: ctypes.CDLL, data: list[np.ndarray]) -> RiccatiResult:
    T, n, m = p.T, p.n, p.m
    V, v, c = np.empty((T + 1, n, n)), np.empty((T + 1, n)), np.empty(T + 1)
    K, k = np.empty((T, m, n)), np.empty((T, m))
    status = lib.riccati_horizon(T, n, m, *[_ptr(x) for x in data], _ptr(V), _ptr(v), _ptr(c), _ptr(K), _ptr(k))
    if status < 0:
        raise SolverFailed("the compiled Riccati step reported an internal error", status="solver_error")
    if status > 0:
        raise stage_failure(p, V, status - 1, "compiled")
    return RiccatiResult(V, v, c, K, k)


def riccati_compiled(problem: LQProblem) -> RiccatiResult:
    """The backward recursion through the compiled kernel (same result as the numpy path).

    Raises
    ------
    SolverNotAvailable
        If no compiler is found, or the kernel cannot be built or loaded.
    SolverFailed
        If the recursion overflows; the message names the stage.
    NonConvexError
        If some :math:`S_t` is not positive definite.
    """
    return _backward(problem, _library(problem.n, problem.m), _data(problem))


def riccati_rollout_compiled(problem: LQProblem, x0: np.ndarray) -> tuple[RiccatiResult, Rollout]:
    """Backward pass and noise-free closed-loop rollout, both in compiled code.

    Raises
    ------
    SolverNotAvailable, SolverFailed, NonConvexError
        As :func:`riccati_compiled`.
    """
    lib = _library(problem.n, problem.m)
    data = _data(problem)
    res = _backward(problem, lib, data)
    T, n, m = problem.T, problem.n, problem.m
    x, u = np.empty((T + 1, n)), np.empty((T, m))
    x[0] = np.asarray(x0, dtype=np.float64)
    A, a, B, R, r, H, _ = data
    cost = lib.rollout(T, n, m, _ptr(A), _ptr(a), _ptr(B), _ptr(res.K), _ptr(res.k), _ptr(R), _ptr(r), _ptr(H),
                       _ptr(x), _ptr(u))
    check_rollout(x, float(cost), "compiled")
    return res, Rollout(x, u, float(cost))
