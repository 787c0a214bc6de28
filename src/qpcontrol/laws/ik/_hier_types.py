"""The records of the strict-priority IK (:mod:`qpcontrol.laws.ik.hierarchical`): a level, its outcome, the result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._validation import as_matrix, as_symmetric, as_vector
from ...exceptions import InputError
from .limits import JointLimits

__all__ = ["HierarchyLevel", "LevelOutcome", "HierarchicalSolution", "record", "MAX_MAGNITUDE", "within_range"]

F64 = NDArray[np.float64]

#: the largest magnitude a value of the strict-priority IK may have: its products (J'J, |target|^2, DAQP's row
#: norms, the certificate's scales) stay finite in double precision (sqrt(1.8e308 / 1e8): rows of up to 1e8
#: entries); a finite value beyond it overflowed them (numpy RuntimeWarnings, a misleading error in the cascade)
MAX_MAGNITUDE = 1e150


def within_range(a: F64, name: str, where: str = "") -> F64:
    """``a`` if its entries are within :data:`MAX_MAGNITUDE`, else an ``InputError`` naming ``name``."""
    m = float(np.abs(a).max()) if a.size else 0.0
    if not m <= MAX_MAGNITUDE:
        raise InputError(f"{where}`{name}` has an entry of magnitude {m:.1e}, beyond {MAX_MAGNITUDE:g}: its "
                         "products (J'J, |target|^2) overflow double precision; rescale the task (its units)")
    return a


@dataclass(frozen=True, eq=False)  # array fields: identity equality, hashable
class HierarchyLevel:
    r"""One priority level: an equality task, a (soft) inequality task, or both.

    Attributes
    ----------
    J : array_like, shape (d, n), optional
        Task Jacobian; the level minimises :math:`\|J\dot q - \text{target}\|^2_{\text{weight}}`.
    target : array_like, shape (d,), optional
        Desired task velocity :math:`\dot y` (required with ``J``).
    weight : array_like, shape (d, d), optional
        Symmetric positive definite metric of the task error (default :math:`I_d`).
    G, g : array_like, shapes (k, n) and (k,), optional
        Inequality task :math:`G\dot q \le g`, met if possible, otherwise with the
        least squared violation given the levels above.
    limits : JointLimits, optional
        A joint-limit box as this level's inequality task (needs ``q`` in
        :func:`solve_hierarchical` if it has position limits).
    name : str
        Label used in results and error messages (default ``"level <k>"``).
    """

    J: Any = None
    target: Any = None
    weight: Any = None
    G: Any = None
    g: Any = None
    limits: JointLimits | None = None
    name: str = ""

    def __post_init__(self) -> None:
        label = self.name or "level"
        if (self.J is None) != (self.target is None):
            raise InputError(f"{label}: `J` and `target` must be given together")
        if (self.G is None) != (self.g is None):
            raise InputError(f"{label}: `G` and `g` must be given together")
        if self.J is None and self.G is None and self.limits is None:
            raise InputError(f"{label}: a level needs a task (`J`, `target`), an inequality (`G`, `g`) or `limits`")
        if self.limits is not None and not isinstance(self.limits, JointLimits):
            raise InputError(f"{label}: `limits` must be a JointLimits; got {type(self.limits).__name__}")
        if self.J is not None:
            J = as_matrix(self.J, f"{label}.J")
            if J.shape[0] == 0:
                raise InputError(f"`{label}.J` must have at least one row; got shape {J.shape}")
            y = as_vector(self.target, f"{label}.target", J.shape[0])
            M = np.eye(J.shape[0]) if self.weight is None else as_symmetric(self.weight, f"{label}.weight",
                                                                           J.shape[0], definite="pd")
            for k, v in (("J", J), ("target", y), ("weight", M)):
                within_range(v, f"{label}.{k}")
                v.setflags(write=False)
                object.__setattr__(self, k, v)
        elif self.weight is not None:
            raise InputError(f"{label}: `weight` needs a task `J`")
        if self.G is not None:
            G = as_matrix(self.G, f"{label}.G")
            g = as_vector(self.g, f"{label}.g", G.shape[0])
            for k, v in (("G", G), ("g", g)):
                within_range(v, f"{label}.{k}")
                v.setflags(write=False)
                object.__setattr__(self, k, v)

    @property
    def n(self) -> int | None:
        """Number of joints the level's matrices have (``None`` if it only has ``limits``)."""
        for M in (self.J, self.G):
            if M is not None:
                return int(M.shape[1])
        return None

    def inequalities(self, n: int, q: F64 | None) -> tuple[F64, F64]:
        r"""The level's soft inequality rows :math:`(G, g)`, the joint box's finite sides included."""
        Gs, gs = [], []
        if self.G is not None:
            Gs.append(self.G)
            gs.append(self.g)
        if self.limits is not None:
            lo, hi = self.limits.box(n, q)
            I = np.eye(n)
            up, dn = np.isfinite(hi), np.isfinite(lo)
            Gs += [I[up], -I[dn]]
            gs += [hi[up], -lo[dn]]
        if not Gs:
            return np.zeros((0, n)), np.zeros(0)
        return np.vstack(Gs), np.concatenate(gs)


@dataclass(frozen=True, eq=False)  # array fields: identity equality, hashable
class LevelOutcome:
    r"""What one level achieved.

    Attributes
    ----------
    name : str
    status : str
        ``"optimal"`` (its QP was solved and certified, or, on the ``"hierarchical:daqp"`` route, DAQP's
        single hierarchical call was certified at this level), or ``"no_freedom"``
        (nothing left to choose: the level's error was evaluated, no QP solved).
    objective : float
        Optimal value :math:`\|J\dot q - \dot y\|^2_M + \|w\|^2` (final level: :math:`\|\dot q - h\|_W`).
    error : ndarray or None
        Optimal task error :math:`J\dot q^* - \dot y` (``None`` without a task).
    slack : ndarray or None
        Optimal slack :math:`w^* \ge 0` of the inequality rows (``None`` without any).
    freedom : int
        Dimension of the null space the level could still move in.
    solver : str
    iterations : int or None
        On the ``"hierarchical:daqp"`` route: ``None`` per level, DAQP's total on the final level.
    """

    name: str
    status: str
    objective: float
    error: F64 | None
    slack: F64 | None
    freedom: int
    solver: str = ""
    iterations: int | None = None


@dataclass(frozen=True, eq=False)  # array fields: identity equality, hashable
class HierarchicalSolution:
    r"""The result of :func:`solve_hierarchical`.

    Attributes
    ----------
    dq : ndarray, shape (n,)
        The lexicographic optimum.
    levels : tuple of LevelOutcome
        One per level, highest priority first.
    final : LevelOutcome
        The last level, :math:`\min \|\dot q - h\|_W` over the optimal set.
    ranks : tuple of int
        Number of null-space directions each level's task controlled (0 for a task with no freedom left).
    path : str
        Which route answered: ``"hierarchical:daqp"`` (DAQP's hierarchical mode in one call, certified level by
        level), ``"hierarchical:cascade"`` (one QP per level), or ``"hierarchical:cascade(fallback: <reason>)"``
        (DAQP's answer was not certified; the cascade answered).
    """

    dq: F64
    levels: tuple[LevelOutcome, ...]
    final: LevelOutcome
    ranks: tuple[int, ...] = field(default=())
    path: str = "hierarchical:cascade"


def record(cls: type[Any], **fields: Any) -> Any:
    """An instance of the frozen record ``cls`` (:class:`LevelOutcome`, :class:`HierarchicalSolution`) from every field.

    The same object as ``cls(**fields)`` (neither has a ``__post_init__``) without the frozen dataclass's
    ``__init__``, which sets each field through ``object.__setattr__`` (3 us a record measured here, half a
    loop step's outcomes): for the loop's hot path, which passes every field.
    """
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj
