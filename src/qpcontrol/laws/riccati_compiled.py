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

import casadi as ca
import numpy as np

from ..exceptions import SolverFailed
from .lqg import LQProblem, RiccatiResult, Rollout

__all__ = ["compiled_available", "riccati_compiled", "riccati_rollout_compiled"]

_VERSION = "1"
_LIBS: dict[tuple[int, int], ctypes.CDLL] = {}

_DRIVER = r"""
#include <stdlib.h>
#include <string.h>
int riccati_horizon(int T, int n, int m, const double* At, const double* a, const double* Bt,
                    const double* R, const double* r, const double* H, const double* Q,
                    double* V, double* v, double* c, double* Kt, double* k)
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

/* closed loop u_t = -K_t x_t + k_t, x_{t+1} = A_t x_t + a_t + B_t u_t; matrices column-major */
void rollout(int T, int n, int m, const double* At, const double* a, const double* Bt,
             const double* Kt, const double* k, double* x, double* u)
{
    for (int t = 0; t < T; ++t) {
        const double* A = At + (size_t)t * n * n; const double* B = Bt + (size_t)t * n * m;
        const double* K = Kt + (size_t)t * n * m;
        const double* xt = x + (size_t)t * n; double* ut = u + (size_t)t * m; double* xn = x + (size_t)(t + 1) * n;
        for (int i = 0; i < m; ++i) ut[i] = k[(size_t)t * m + i];
        for (int j = 0; j < n; ++j) for (int i = 0; i < m; ++i) ut[i] -= K[j * m + i] * xt[j];
        for (int i = 0; i < n; ++i) xn[i] = a[(size_t)t * n + i];
        for (int j = 0; j < n; ++j) for (int i = 0; i < n; ++i) xn[i] += A[j * n + i] * xt[j];
        for (int j = 0; j < m; ++j) for (int i = 0; i < n; ++i) xn[i] += B[j * n + i] * ut[j];
    }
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
        y = []
        for i in range(m):
            y.append((rhs[i, c] - sum((L[i][p] * y[p] for p in range(i)), ca.SX(0))) / L[i][i])
        xs = [None] * m
        for i in range(m - 1, -1, -1):
            xs[i] = (y[i] - sum((L[p][i] * xs[p] for p in range(i + 1, m)), ca.SX(0))) / L[i][i]
        cols.append(ca.vertcat(*xs))
    return ca.horzcat(*cols)


def _step_function(n: int, m: int) -> ca.Function:
    Vn, vn = ca.SX.sym("Vn", n, n), ca.SX.sym("vn", n)
    A, a, B = ca.SX.sym("A", n, n), ca.SX.sym("a", n), ca.SX.sym("B", n, m)
    R, r, H, Q = ca.SX.sym("R", n, n), ca.SX.sym("r", n), ca.SX.sym("H", m, m), ca.SX.sym("Q", n, n)
    VA, VB = ca.mtimes(Vn, A), ca.mtimes(Vn, B)
    w = ca.mtimes(Vn, a) - vn
    S = H + ca.mtimes(B.T, VB)
    sol = _chol_solve(S, ca.horzcat(ca.mtimes(B.T, VA), -ca.mtimes(B.T, w)))
    K, k = sol[:, :n], sol[:, n]
    V = R + ca.mtimes(A.T, VA - ca.mtimes(VB, K))
    V = 0.5 * (V + V.T)
    Sk = ca.mtimes(S, k)
    v = r - ca.mtimes(A.T, w) - ca.mtimes(K.T, Sk)
    c = ca.sum1(ca.sum2(Vn * Q)) + ca.dot(a, ca.mtimes(Vn, a)) - 2 * ca.dot(vn, a) - ca.dot(k, Sk)
    return ca.Function("riccati_step", [Vn, vn, A, a, B, R, r, H, Q], [V, v, c, K, k])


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
    tag = hashlib.sha1(f"{_VERSION}-{n}-{m}-{ca.__version__}-{cc}".encode()).hexdigest()[:12]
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
            cmd = [cc, "-O3", "-march=native", "-shared", "-fPIC", str(src), "-o", str(out), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise SolverFailed(f"compiling the Riccati kernel failed: {proc.stderr[:500]}", status="solver_error")
            os.replace(out, so)  # atomic: concurrent builders never see a partial file
    lib = ctypes.CDLL(str(so))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.riccati_horizon.argtypes = [ctypes.c_int] * 3 + [dp] * 12
    lib.riccati_horizon.restype = ctypes.c_int
    lib.rollout.argtypes = [ctypes.c_int] * 3 + [dp] * 7
    lib.rollout.restype = None
    _LIBS[key] = lib
    return lib


def _ptr(a: np.ndarray) -> ctypes._Pointer:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _column_major(p: LQProblem) -> tuple[np.ndarray, np.ndarray]:
    return (np.ascontiguousarray(p.A.transpose(0, 2, 1)), np.ascontiguousarray(p.B.transpose(0, 2, 1)))


def _backward(p: LQProblem, lib: ctypes.CDLL, At: np.ndarray, Bt: np.ndarray) -> RiccatiResult:
    T, n, m = p.T, p.n, p.m
    V, v, c = np.empty((T + 1, n, n)), np.empty((T + 1, n)), np.empty(T + 1)
    Kt, k = np.empty((T, n, m)), np.empty((T, m))  # Kt[t] holds K_t column-major, i.e. K_t^T row-major
    arrays = [np.ascontiguousarray(x) for x in (p.a, p.R, p.r, p.H, p.Q)]
    status = lib.riccati_horizon(T, n, m, _ptr(At), _ptr(arrays[0]), _ptr(Bt), _ptr(arrays[1]), _ptr(arrays[2]),
                                 _ptr(arrays[3]), _ptr(arrays[4]), _ptr(V), _ptr(v), _ptr(c), _ptr(Kt), _ptr(k))
    if status != 0 or not np.all(np.isfinite(V)):
        raise SolverFailed("the compiled Riccati step failed (S not positive definite?)", status="solver_error")
    return RiccatiResult(V, v, c, Kt.transpose(0, 2, 1), k)


def riccati_compiled(problem: LQProblem) -> RiccatiResult:
    """The backward recursion through the compiled kernel (same result as the numpy path).

    Raises
    ------
    SolverFailed
        If no compiler is available or compilation fails.
    """
    lib = _library(problem.n, problem.m)
    At, Bt = _column_major(problem)
    return _backward(problem, lib, At, Bt)


def riccati_rollout_compiled(problem: LQProblem, x0: np.ndarray) -> tuple[RiccatiResult, Rollout]:
    """Backward pass and noise-free closed-loop rollout, both in compiled code."""
    lib = _library(problem.n, problem.m)
    At, Bt = _column_major(problem)
    res = _backward(problem, lib, At, Bt)
    T, n, m = problem.T, problem.n, problem.m
    x, u = np.empty((T + 1, n)), np.empty((T, m))
    x[0] = np.asarray(x0, dtype=np.float64)
    Kt = np.ascontiguousarray(res.K.transpose(0, 2, 1))
    lib.rollout(T, n, m, _ptr(At), _ptr(np.ascontiguousarray(problem.a)), _ptr(Bt), _ptr(Kt), _ptr(res.k), _ptr(x), _ptr(u))
    cost = float(np.einsum("ti,tij,tj->", x, problem.R, x) - 2 * np.einsum("ti,ti->", problem.r, x)
                 + np.einsum("ti,tij,tj->", u, problem.H, u))
    return res, Rollout(x, u, cost)
