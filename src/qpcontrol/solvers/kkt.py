r"""The in-house ground truth for equality-constrained QPs: one sparse KKT solve.

.. math::
    \begin{pmatrix} P & C^\top \\ C & 0 \end{pmatrix}
    \begin{pmatrix} x \\ y \end{pmatrix} = \begin{pmatrix} -q \\ b \end{pmatrix}

solved by sparse LU.  Only for problems whose rows are all equalities and
which have no bounds; a singular KKT matrix (rank-deficient constraints or a
P singular on the null space of C) is reported as a solver error.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..exceptions import InputError
from ..program import QuadraticProgram
from .base import RawResult


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve the KKT system of an equality-only QP (it has no settings: any given is refused).

    Raises
    ------
    InputError
        If ``settings`` is not empty.
    """
    import scipy

    if settings:
        raise InputError(f"the kkt solver takes no settings; got {sorted(settings)}")
    t0 = time.perf_counter()
    K = sp.bmat([[prog.P, prog.C.T], [prog.C, None]], format="csc")
    rhs = np.concatenate([-prog.q, prog.l])
    t1 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", spla.MatrixRankWarning)
            sol = spla.splu(K).solve(rhs)
    except (RuntimeError, spla.MatrixRankWarning) as exc:
        return RawResult("failed", None, None, None, raw_status=f"singular KKT matrix: {exc}",
                         setup_time=t1 - t0, solve_time=time.perf_counter() - t1,
                         message="the KKT matrix is singular", version=scipy.__version__)
    t2 = time.perf_counter()
    if not np.all(np.isfinite(sol)):
        return RawResult("failed", None, None, None, raw_status="non-finite KKT solution",
                         setup_time=t1 - t0, solve_time=t2 - t1, version=scipy.__version__)
    x, y = sol[: prog.n], sol[prog.n :]
    return RawResult("optimal", x, y, np.zeros(prog.n), raw_status="solved", iterations=1,
                     setup_time=t1 - t0, solve_time=t2 - t1, version=scipy.__version__)
