r"""Prioritised inverse kinematics, eqs. (93)–(94) of the seed notes, with the pseudo-inverse it needs.

With :math:`N_0 = I_n`, :math:`\dot q_0 = 0` and for :math:`i = 1, \dots, m`

.. math::
    \bar J_i = J_i N_{i-1}, \qquad
    \dot q_i = \dot q_{i-1} + \bar J_i^{\sharp}(\dot y_i - J_i \dot q_{i-1}), \qquad
    N_i = N_{i-1} - \bar J_i^{\sharp} \bar J_i,
    \qquad \dot q^* = \dot q_m + N_m h .

**Which pseudo-inverse.** The recursion is the lexicographic least-squares
solution (task 1 as well as possible, task 2 as well as possible given that,
..., then :math:`\|\dot q - h\|_W` minimal) only if :math:`\bar J_i^\sharp` is
the *W-weighted Moore–Penrose* pseudo-inverse

.. math::
    B^{\sharp W} = W^{-1/2} (B W^{-1/2})^{+} ,

i.e. :math:`x = B^{\sharp W} y` is the minimum-:math:`W`-norm point among the
least-squares solutions of :math:`Bx \approx y`.  :math:`N_i` is then a
:math:`W`-orthogonal projector (:math:`N_i^2 = N_i`, :math:`W N_i = N_i^\top W`)
onto :math:`\ker [J_1; \dots; J_i]`.  The notes' eq. (11),
:math:`W^{-1}B^\top(BW^{-1}B^\top)^{-1}`, is the same matrix when :math:`B` has
full row rank, but :math:`\bar J_i` loses rank whenever tasks conflict or the
stack is over-determined (:math:`\sum_i d_i > n`), and (11) then does not exist;
the Euclidean pseudo-inverse, used with :math:`W \ne I`, gives a point that is
lexicographically optimal for the tasks but not :math:`W`-minimal
(docs/errata.md E19–E20).

**Numerics.** The recursion is computed in the whitened coordinates
:math:`z = L^\top \dot q` (:math:`W = LL^\top`), where the weighted
pseudo-inverse is the ordinary one, and the null space of the tasks so far is
carried as an orthonormal basis :math:`Z` instead of the projector
(:math:`N_i = L^{-\top} Z_i Z_i^\top L^\top`, exactly (93) in exact arithmetic):
:math:`\bar J_i^{\sharp W} = L^{-\top} Z (A_i Z)^+` with :math:`A_i = J_i L^{-\top}`,
from an SVD of :math:`A_i Z`.  A singular value of :math:`A_i Z` counts as zero
if it is at most ``rcond`` times the largest singular value of :math:`A_i`
itself (not of the projected :math:`A_i Z`, which is pure round-off when task
:math:`i` depends on the tasks above it).  The default ``rcond`` is
:data:`qpcontrol.tolerances.EXACT` ``.rtol`` (1e-10): directions a task can
move less than that, relative to its own scale, are treated as lost.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_matrix, as_scalar, as_symmetric, as_vector
from ...exceptions import DimensionError, InputError
from ...tolerances import EXACT

__all__ = ["PrioritizedSolution", "prioritized_ik", "weighted_pinv", "validate_task_stack", "whitening"]

F64 = NDArray[np.float64]


def validate_task_stack(
    Js: Sequence[ArrayLike], ydots: Sequence[ArrayLike], W: ArrayLike | None = None, h: ArrayLike | None = None
) -> tuple[list[F64], list[F64], F64, F64]:
    """Validated float copies ``(Js, ydots, W, h)`` of a task stack (``W`` defaults to ``I``, ``h`` to 0).

    Raises
    ------
    InputError
        If the stack is empty or a Jacobian has no rows.
    DimensionError
        If the lists differ in length, a Jacobian has a different number of
        columns than ``Js[0]``, or a target does not match its Jacobian's rows.
    NonConvexError
        If ``W`` is not symmetric positive definite.
    """
    if isinstance(Js, np.ndarray) and Js.ndim == 2:
        raise InputError("`Js` must be a sequence of Jacobians (one per task); got one 2-D array")
    Js, ydots = list(Js), list(ydots)
    if not Js:
        raise InputError("`Js` must contain at least one task Jacobian; got an empty sequence")
    if len(ydots) != len(Js):
        raise DimensionError(f"`ydots` must have one target per task ({len(Js)}); got {len(ydots)}")
    J0 = as_matrix(Js[0], "Js[0]")
    n = J0.shape[1]
    if n == 0:
        raise InputError("`Js[0]` must have at least one column; got shape (d, 0)")
    mats, tgts = [], []
    for i, (J, y) in enumerate(zip(Js, ydots)):
        Jm = as_matrix(J, f"Js[{i}]", (None, n))
        if Jm.shape[0] == 0:
            raise InputError(f"`Js[{i}]` must have at least one row; got shape {Jm.shape}")
        mats.append(Jm)
        tgts.append(as_vector(y, f"ydots[{i}]", Jm.shape[0]))
    Wm = np.eye(n) if W is None else as_symmetric(W, "W", n, definite="pd")
    hv = np.zeros(n) if h is None else as_vector(h, "h", n)
    return mats, tgts, Wm, hv


def whitening(W: F64) -> F64:
    r"""The upper-triangular :math:`T = L^{-\top}` of :math:`W = LL^\top`, so that :math:`\|T z\|_W = \|z\|`."""
    L = np.linalg.cholesky(W)
    return sla.solve_triangular(L, np.eye(W.shape[0]), lower=True).T


def _rcond(rcond: float | None) -> float:
    if rcond is None:
        return EXACT.rtol
    r = as_scalar(rcond, "rcond")
    if not 0.0 <= r < 1.0:
        raise InputError(f"`rcond` must lie in [0, 1); got {r!r}")
    return r


def weighted_pinv(J: ArrayLike, W: ArrayLike | None = None, *, rcond: float | None = None) -> F64:
    r"""The :math:`W`-weighted Moore–Penrose pseudo-inverse :math:`J^{\sharp W} = W^{-1/2}(J W^{-1/2})^+`.

    :math:`x = J^{\sharp W} y` minimises :math:`\|x\|_W` among the minimisers
    of :math:`\|Jx - y\|^2`, for any rank of ``J``.  For full row rank it equals
    eq. (11), :math:`W^{-1}J^\top(JW^{-1}J^\top)^{-1}`; it is the pseudo-inverse
    that (93) needs when :math:`\bar J_i` loses rank (module docstring).

    Parameters
    ----------
    J : array_like, shape (d, n)
    W : array_like, shape (n, n), optional
        Symmetric positive definite metric (default :math:`I_n`).
    rcond : float, optional
        Singular values of :math:`J W^{-1/2}` at most ``rcond`` times the
        largest count as zero (default ``EXACT.rtol`` = 1e-10).

    Returns
    -------
    ndarray, shape (n, d)

    Raises
    ------
    DimensionError, InputError, NonConvexError
        On a bad shape, a non-finite entry, or a ``W`` that is not SPD.
    """
    Jm = as_matrix(J, "J")
    n = Jm.shape[1]
    Wm = np.eye(n) if W is None else as_symmetric(W, "W", n, definite="pd")
    r = _rcond(rcond)
    T = whitening(Wm)
    U, s, Vt = np.linalg.svd(Jm @ T, full_matrices=False)
    k = int(np.sum(s > r * s[0])) if s.size and s[0] > 0 else 0
    return T @ (Vt[:k].T / s[:k]) @ U[:, :k].T


@dataclass(frozen=True, eq=False)  # array fields: identity equality, hashable
class PrioritizedSolution:
    r"""The result of :func:`prioritized_ik`.

    Attributes
    ----------
    dq : ndarray, shape (n,)
        :math:`\dot q^* = \dot q_m + N_m h` (94).
    dq_levels : ndarray, shape (m, n)
        :math:`\dot q_1, \dots, \dot q_m` of (93).
    N : ndarray, shape (m + 1, n, n)
        :math:`N_0 = I, N_1, \dots, N_m`; each a :math:`W`-orthogonal projector.
    ranks : tuple of int
        Numerical rank of :math:`\bar J_i` (how many task directions level ``i`` controls).
    rcond : float
        The relative rank tolerance used.
    """

    dq: F64
    dq_levels: F64
    N: F64
    ranks: tuple[int, ...]
    rcond: float

    @property
    def nullity(self) -> int:
        """Dimension of the null space left after the last task (the freedom :math:`h` acts in)."""
        return int(round(np.trace(self.N[-1])))


def prioritized_ik(
    Js: Sequence[ArrayLike],
    ydots: Sequence[ArrayLike],
    W: ArrayLike | None = None,
    h: ArrayLike | None = None,
    *,
    rcond: float | None = None,
) -> PrioritizedSolution:
    r"""Prioritised inverse kinematics, eqs. (93)–(94), with the :math:`W`-weighted Moore–Penrose pseudo-inverse.

    .. math::
        \bar J_i = J_i N_{i-1}, \quad
        \dot q_i = \dot q_{i-1} + \bar J_i^{\sharp W}(\dot y_i - J_i \dot q_{i-1}), \quad
        N_i = N_{i-1} - \bar J_i^{\sharp W} \bar J_i, \qquad
        \dot q^* = \dot q_m + N_m h.

    :math:`\dot q^*` is the lexicographic optimum: :math:`\|J_1\dot q - \dot y_1\|^2`
    minimal; among those, :math:`\|J_2\dot q - \dot y_2\|^2` minimal; ...; among
    those, :math:`\|\dot q - h\|_W` minimal.  It is defined for every rank of the
    tasks (conflicting, dependent or over-determined stacks); the closed form
    cannot honour joint limits, :func:`~qpcontrol.laws.ik.hierarchical.solve_hierarchical` can.

    Parameters
    ----------
    Js : sequence of array_like, each (d_i, n)
        Task Jacobians, highest priority first.
    ydots : sequence of array_like, each (d_i,)
        Desired task velocities.
    W : array_like, shape (n, n), optional
        Symmetric positive definite joint-space metric (default :math:`I_n`).
    h : array_like, shape (n,), optional
        Null-space motion (default 0); the notes' :math:`h = -W^{-1}\nabla H`.
    rcond : float, optional
        Relative rank tolerance (module docstring; default ``EXACT.rtol``).

    Returns
    -------
    PrioritizedSolution

    Raises
    ------
    InputError
        Empty task list, a Jacobian without rows, non-finite data, ``rcond`` outside [0, 1).
    DimensionError
        Inconsistent numbers of columns, or a target that does not match its Jacobian.
    NonConvexError
        ``W`` not symmetric positive definite.

    Notes
    -----
    Implements eqs. (93)–(94) of the seed notes; see docs/errata.md E19–E21
    for the pseudo-inverse it needs and the notation of the surrounding text.
    """
    mats, tgts, Wm, hv = validate_task_stack(Js, ydots, W, h)
    r = _rcond(rcond)
    n = Wm.shape[0]
    T = whitening(Wm)  # q = T z
    Tinv = np.linalg.cholesky(Wm).T  # z = Tinv q
    z = np.zeros(n)
    Z = np.eye(n)  # orthonormal basis of the remaining null space, z coordinates
    levels, projectors, ranks = [], [np.eye(n)], []
    for J, y in zip(mats, tgts):
        A = J @ T  # (d_i, n)
        scale = float(np.linalg.norm(A, 2))
        k = 0
        if Z.shape[1] and scale > 0:
            U, s, Vt = np.linalg.svd(A @ Z, full_matrices=True)
            k = int(np.sum(s > r * scale))
            if k:
                z = z + Z @ (Vt[:k].T @ ((U[:, :k].T @ (y - A @ z)) / s[:k]))
            Z = Z @ Vt[k:].T
        ranks.append(k)
        levels.append(T @ z)
        projectors.append(T @ Z @ (Z.T @ Tinv))
    dq = levels[-1] + projectors[-1] @ hv
    return PrioritizedSolution(dq=dq, dq_levels=np.array(levels), N=np.array(projectors), ranks=tuple(ranks), rcond=r)
