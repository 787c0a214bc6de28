r"""A compiled Riccati path: the step of :func:`qpcontrol.laws.lqg.riccati` generated as C by CasADi.

The Riccati step (module docstring of :mod:`qpcontrol.laws.lqg`) is written
once as a CasADi SX function of fixed sizes ``(n, m)``: :math:`S^{-1}` through
a symbolic Cholesky factor of the ``m x m`` matrix :math:`S`.  CasADi
generates straight-line C for it; a small C driver loops over the horizon
(backward pass, then the closed-loop rollout) so that no Python runs per
step.  The result is compiled once per ``(n, m)`` with the system C compiler
(``cc -O3 -march=native``) into a cache directory and loaded with ctypes.

Why this and not numba: measured in ``benchmarks/bench_lqg.py``, the
generated code keeps the per-step cost near the arithmetic itself, needs no
new dependency, and its derivation is the same symbolic expression the tests
compare with the numpy path.  Where no C compiler exists,
:func:`compiled_available` is false and :func:`qpcontrol.laws.lqg.riccati`
keeps using the lean numpy path.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..exceptions import SolverFailed
from .lqg import LQProblem, RiccatiResult, Rollout

__all__ = ["compiled_available", "riccati_compiled", "riccati_rollout_compiled"]

_VERSION = "5"
#: ``-O3 -march=native`` plus the value-safe part of fast-math: no errno, no signed zeros, no
#: traps, finite values (a failed step is caught afterwards by checking the outputs are finite).
#: Measured 1.25 ms instead of 1.78 ms for T = 1000, n = 12, m = 4, results within 2e-15.
#: Not -ffast-math itself: it would also reorder sums and, through crtfastmath, switch the
#: whole process to flush-to-zero when the library is loaded.
_CFLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fno-signed-zeros", "-fno-trapping-math",
           "-ffinite-math-only")
_LIBS: dict[tuple[int, int], ctypes.CDLL] = {}

_DRIVER = r"""
#include <stdlib.h>
#include <string.h>
int riccati_horizon(int T, int n, int m, const double* At, const double* a, const double* Bt,
                    const double* R, const double* r, const double* H, const double* Q,
                    double* V, double* v, double* c, double* Kt, double* k)  /* At, Bt: A, B row-major */
{
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    riccati_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const double** arg = malloc(sizeof(double*) * (sz_arg > 9 ? sz_arg : 9));
    double** res = malloc(sizeof(double*) * (sz_res > 5 ? sz_res : 5));
    casadi_int* iw = malloc(sizeof(casadi_int) * (sz_iw > 1 ? sz_iw : 1));
    double* w = malloc(sizeof(double) * (sz_w > 1 ? sz_w : 1));
    const int nn = n * n, nm = n * m, mm = m * m;
    double ci;
    memcpy(V + (size_t)T * nn, R + (size_t)T * nn, sizeof(double) * nn);
    memcpy(v + (size_t)T * n, r + (size_t)T * n, sizeof(double) * n);
    c[T] = 0.0;
    for (int t = T - 1; t >= 0; --t) {
        arg[0] = V + (size_t)(t + 1) * nn; arg[1] = v + (size_t)(t + 1) * n;
        arg[2] = At + (size_t)t * nn; arg[3] = a + (size_t)t * n; arg[4] = Bt + (size_t)t * nm;
        arg[5] = R + (size_t)t * nn; arg[6] = r + (size_t)t * n; arg[7] = H + (size_t)t * mm;
        arg[8] = Q + (size_t)t * nn;
        res[0] = V + (size_t)t * nn; res[1] = v + (size_t)t * n; res[2] = &ci;
        res[3] = Kt + (size_t)t * nm; res[4] = k + (size_t)t * m;
        if (riccati_step(arg, res, iw, w, 0)) { free(arg); free(res); free(iw); free(w); return 1; }
        c[t] = c[t + 1] + ci;
    }
    free(arg); free(res); free(iw); free(w);
    return 0;
}

/* closed loop u_t = -K_t x_t + k_t, x_{t+1} = A_t x_t + a_t + B_t u_t (matrices row-major);
   returns the realised cost sum_t x'R x - 2 r'x + u'H u (R, H symmetric) */
double rollout(int T, int n, int m, const double* At, const double* a, const double* Bt,
               const double* Kt, const double* k, const double* R, const double* r, const double* H,
               double* x, double* u)
{
    double cost = 0.0;
    for (int t = 0; t < T; ++t) {
        const double* A = At + (size_t)t * n * n; const double* B = Bt + (size_t)t * n * m;
        const double* K = Kt + (size_t)t * n * m;
        const double* xt = x + (size_t)t * n; double* ut = u + (size_t)t * m; double* xn = x + (size_t)(t + 1) * n;
        for (int i = 0; i < m; ++i) {
            double s = k[(size_t)t * m + i];
            for (int j = 0; j < n; ++j) s -= K[i * n + j] * xt[j];
            ut[i] = s;
        }
        for (int i = 0; i < n; ++i) {
            double s = a[(size_t)t * n + i];
            for (int j = 0; j < n; ++j) s += A[i * n + j] * xt[j];
            for (int j = 0; j < m; ++j) s += B[i * m + j] * ut[j];
            xn[i] = s;
        }
    }
    for (int t = 0; t <= T; ++t) {
        const double* xt = x + (size_t)t * n; const double* Rt = R + (size_t)t * n * n;
        for (int i = 0; i < n; ++i) {
            double s = 0.0;
            for (int j = 0; j < n; ++j) s += Rt[i * n + j] * xt[j];
            cost += xt[i] * s - 2.0 * r[(size_t)t * n + i] * xt[i];
        }
        if (t < T) {
            const double* ut = u + (size_t)t * m; const double* Ht = H + (size_t)t * m * m;
            for (int i = 0; i < m; ++i) {
                double s = 0.0;
                for (int j = 0; j < m; ++j) s += Ht[i * m + j] * ut[j];
                cost += ut[i] * s;
            }
        }
    }
    return cost;
}
"""


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def compiled_available() -> bool:
    """True if a C compiler is on the PATH (``$CC``, ``cc`` or ``gcc``)."""
    return _compiler() is not None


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


def _cache_dir() -> Path:
    base = os.environ.get("QPCONTROL_CACHE") or os.path.join(tempfile.gettempdir(), f"qpcontrol-cache-{os.getuid()}")
    p = Path(base)
    p.mkdir(parents=True, exist_ok=True)
    return p


def _library(n: int, m: int) -> ctypes.CDLL:
    key = (n, m)
    if key in _LIBS:
        return _LIBS[key]
    cc = _compiler()
    if cc is None:
        raise SolverFailed("no C compiler found for the compiled Riccati path; use the numpy path", status="solver_error")
    tag = hashlib.sha1(f"{_VERSION}-{n}-{m}-{getattr(ca, '__version__', '')}-{cc}".encode()).hexdigest()[:12]
    d = _cache_dir()
    so = d / f"riccati_{n}x{m}_{tag}.so"
    if not so.exists():
        with tempfile.TemporaryDirectory(dir=d) as tmp:
            cg = ca.CodeGenerator("step.c", {"with_header": False})
            cg.add(_step_function(n, m))
            cg.generate(tmp + os.sep)
            src = Path(tmp) / "kernel.c"
            src.write_text((Path(tmp) / "step.c").read_text() + _DRIVER)
            out = Path(tmp) / so.name
            cmd = [cc, *_CFLAGS, "-shared", "-fPIC", str(src), "-o", str(out), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise SolverFailed(f"compiling the Riccati kernel failed: {proc.stderr[:500]}", status="solver_error")
            os.replace(out, so)  # atomic: concurrent builders never see a partial file
    lib = ctypes.CDLL(str(so))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.riccati_horizon.argtypes = [ctypes.c_int] * 3 + [dp] * 12
    lib.riccati_horizon.restype = ctypes.c_int
    lib.rollout.argtypes = [ctypes.c_int] * 3 + [dp] * 10
    lib.rollout.restype = ctypes.c_double
    _LIBS[key] = lib
    return lib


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
    if status != 0 or not np.all(np.isfinite(c)):
        raise SolverFailed("the compiled Riccati step failed (S not positive definite?)", status="solver_error")
    return RiccatiResult(V, v, c, K, k)


def riccati_compiled(problem: LQProblem) -> RiccatiResult:
    """The backward recursion through the compiled kernel (same result as the numpy path).

    Raises
    ------
    SolverFailed
        If no compiler is available or compilation fails.
    """
    return _backward(problem, _library(problem.n, problem.m), _data(problem))


def riccati_rollout_compiled(problem: LQProblem, x0: np.ndarray) -> tuple[RiccatiResult, Rollout]:
    """Backward pass and noise-free closed-loop rollout, both in compiled code."""
    lib = _library(problem.n, problem.m)
    data = _data(problem)
    res = _backward(problem, lib, data)
    T, n, m = problem.T, problem.n, problem.m
    x, u = np.empty((T + 1, n)), np.empty((T, m))
    x[0] = np.asarray(x0, dtype=np.float64)
    A, a, B, R, r, H, _ = data
    cost = lib.rollout(T, n, m, _ptr(A), _ptr(a), _ptr(B), _ptr(res.K), _ptr(res.k), _ptr(R), _ptr(r), _ptr(H),
                       _ptr(x), _ptr(u))
    return res, Rollout(x, u, float(cost))
