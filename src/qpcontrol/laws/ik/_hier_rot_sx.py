r"""The equal-norm rotation of the tasks' rows (``_hier_daqp.equal_norm_rows``) as one CasADi SX function.

DAQP weighs a level's rows by their normalised distances, so a loop hands each equality task
:math:`\|Bx - b\|` over as :math:`(QB, Qb)` with :math:`Q` orthogonal and the rows of :math:`QB` of equal
:math:`W^{-1}`-norm (:mod:`qpcontrol.laws.ik._hier_daqp`).  :func:`equal_norm_rows` picks its plane
rotations by the data (the constructive Schur–Horn step, in Python floats: 15–40 µs a level here).  For
two and three rows a fixed sequence does the same, which one CasADi SX function can hold: with
:math:`S = BW^{-1}B^\top` and :math:`\mu = \operatorname{tr}S/d`,

* :math:`d = 2`: rotate the plane (1, 2) so that :math:`S_{11}` becomes the mean of :math:`S_{11}, S_{22}`;
* :math:`d = 3`: the same in the plane (1, 2), giving diagonal :math:`(a, a, c)`; then the plane (1, 3) to
  :math:`S_{11} = \mu = (2a + c)/3`, which lies between :math:`a` and :math:`c`; then :math:`S_{22} = a`
  and :math:`S_{33} = a + c - \mu`, whose mean is :math:`\mu`: the plane (2, 3) to their mean.

A rotation in the plane :math:`(i, j)` reaches any value of :math:`S_{ii}` between the two eigenvalues of the
:math:`2 \times 2` block, which contain :math:`S_{ii}` and :math:`S_{jj}`, so every step exists.  The angle is
the root :math:`t = \tan\theta` of :math:`(S_{jj} - \tau)t^2 - 2S_{ij}t + (S_{ii} - \tau) = 0` taken in the
cancellation-free form :math:`t = \gamma / q`.  Levels of one row are copied; levels of four rows or more are
copied too and left to :func:`equal_norm_rows` (:attr:`SxRotation.python`) where their rows' norms differ
(:attr:`SxRotation.unequal`: the same test, evaluated in the function).  The function writes straight into
DAQP's arrays (bound once); nothing is compiled unless the loop is built with ``jit=True``.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from ._hier_sxfn import BoundSx

__all__ = ["SxRotation", "rotate_rows"]

F64 = NDArray[np.float64]


def _plane(S: Any, Q: Any, i: int, j: int, tau: Any) -> tuple[Any, Any]:
    """``(G S G', G Q)`` for the rotation ``G`` in the plane ``(i, j)`` that makes ``S[i, i]`` equal ``tau``."""
    import casadi as ca

    a, c, s = S[i, i], S[j, j], S[i, j]
    alpha, beta, gamma = c - tau, -2.0 * s, a - tau
    disc = ca.fmax(beta * beta - 4.0 * alpha * gamma, 0.0)  # >= beta^2 where tau lies between a and c
    q = -0.5 * (beta + ca.if_else(beta >= 0, 1.0, -1.0) * ca.sqrt(disc))
    zero = q == 0  # then gamma = 0 (tau = a): no rotation
    t = ca.if_else(zero, 0.0, gamma / ca.if_else(zero, 1.0, q))
    cs = 1.0 / ca.sqrt(1.0 + t * t)
    sn = t * cs
    d = S.shape[0]
    G = ca.SX.eye(d)
    G[i, i], G[i, j], G[j, i], G[j, j] = cs, -sn, sn, cs
    return G @ S @ G.T, G @ Q


def rotate_rows(Bt: Any, b: Any, Wi: Any) -> tuple[Any, Any, Any]:
    """``(Bt Q', Q b, spread)`` for the task ``B = Bt'`` (d rows; module docstring); ``Wi``: the DM of W^-1 or None.

    Two and three rows: rotated (``spread`` is ``None``); one row: as given; four rows or more: as given, with
    ``spread`` > 0 where :func:`~qpcontrol.laws.ik._hier_daqp.equal_norm_rows` must rotate them.
    """
    import casadi as ca

    d = b.shape[0]
    B = Bt.T
    if 2 <= d <= 3:
        S = B @ B.T if Wi is None else B @ Wi @ B.T
        Q = ca.SX.eye(d)
        S, Q = _plane(S, Q, 0, 1, 0.5 * (S[0, 0] + S[1, 1]))
        if d == 3:
            S, Q = _plane(S, Q, 0, 2, (S[0, 0] + S[1, 1] + S[2, 2]) / 3.0)
            S, Q = _plane(S, Q, 1, 2, 0.5 * (S[1, 1] + S[2, 2]))
        return Bt @ Q.T, Q @ b, None
    if d < 2:
        return Bt, b, None
    D = [B[i, :] @ B[i, :].T if Wi is None else B[i, :] @ Wi @ B[i, :].T for i in range(d)]
    hi_, lo_ = D[0], D[0]
    for v in D[1:]:
        hi_, lo_ = ca.fmax(hi_, v), ca.fmin(lo_, v)
    return Bt, b, hi_ - lo_ - 1e-15 * sum(D) / d


class SxRotation(BoundSx):
    """The rotation of every task of ``sizes`` rows on ``n`` joints, written into DAQP's arrays.

    The metric ``W`` enters as ``Winv``, its inverse (``None`` for the identity); the arrays are those of a
    :class:`~qpcontrol.laws.ik._hier_daqp.DaqpHierarchy`.  ``targets``: for each level, the row-major ``(d, n)`` view of DAQP's ``A`` and the two ``(d,)`` views of its
    upper and lower sides the level's rows go to (C-contiguous, alive as long as this object).
    """

    def __init__(self, n: int, sizes: Sequence[int], Winv: F64 | None,
                 targets: Sequence[tuple[F64, F64, F64]]):
        import casadi as ca

        self.n, self.sizes = n, tuple(sizes)
        #: levels of four rows or more: copied here, rotated by ``equal_norm_rows`` afterwards
        self.python = [k for k, d in enumerate(sizes) if d > 3]
        Wi = None if Winv is None else ca.DM(np.asarray(Winv, dtype=np.float64))
        ins, outs, self.B, self.b, dst, spread = [], [], [], [], [], []
        for k, d in enumerate(sizes):
            if d == 0:
                continue
            # a row-major (d, n) array bound to a buffer is the column-major (n, d) matrix B'
            Bt, b = ca.SX.sym(f"Bt{k}", n, d), ca.SX.sym(f"b{k}", d)
            ins += [Bt, b]
            Bt, b, gap = rotate_rows(Bt, b, Wi)
            if gap is not None:
                spread.append(gap)
            outs += [Bt, b, b]
            self.B.append(np.zeros((d, n)))
            self.b.append(np.zeros(d))
            dst += list(targets[k])
        #: per level of :attr:`python`: > 0 where its rows' norms differ (``equal_norm_rows`` must rotate it)
        self.unequal = np.zeros(max(1, len(spread)))
        outs.append(ca.vertcat(*spread) if spread else ca.SX.zeros(1))
        self._fn = ca.Function("hier_rotation", ins, [ca.densify(o) for o in outs])
        self._args = [a for pair in zip(self.B, self.b) for a in pair]
        self._outs = [*dst, self.unequal]
        self._levels = [k for k, d in enumerate(sizes) if d]
        self.bind(self._fn)

    def run(self, Bs: Sequence[F64], bs: Sequence[F64]) -> None:
        """Rotate the tasks ``Bs[k]``, ``bs[k]`` (every level, in order) into DAQP's arrays."""
        for j, k in enumerate(self._levels):
            np.copyto(self.B[j], Bs[k])
            np.copyto(self.b[j], bs[k])
        self._run()
