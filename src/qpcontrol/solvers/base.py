"""What every backend provides: its description (:class:`SolverInfo`) and a raw result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..tolerances import Tolerance

__all__ = ["SolverInfo", "RawResult", "CAPABILITIES"]

#: capability names used in :attr:`SolverInfo.capabilities`.
#: ``semidefinite``: accepts a P that is only positive semidefinite (a singular Hessian).
CAPABILITIES = ("equality", "inequality", "nlp", "structure", "warm_start", "infeasibility_detection", "semidefinite")


@dataclass(frozen=True)
class SolverInfo:
    """One backend: its name, family, what it can do, and the settings we start it with.

    Attributes
    ----------
    name : str
        Name passed to ``solve`` (``"osqp"``, ``"clarabel"``, ``"casadi:hpipm"``, ...).
    family : str
        ``"osqp"``, ``"qpsolvers"``, ``"casadi-conic"``, ``"casadi-nlp"`` or ``"kkt"``.
    capabilities : frozenset of str
        Subset of :data:`CAPABILITIES`.
    tolerance : Tolerance
        Tier at which its answers are compared with closed forms.
    defaults : dict
        Tight default settings (overridden by the caller's options).
    """

    name: str
    family: str
    capabilities: frozenset[str]
    tolerance: Tolerance
    defaults: dict[str, Any] = field(default_factory=dict)
    module: str = ""

    def can(self, capability: str) -> bool:
        """True if the backend has ``capability``."""
        return capability in self.capabilities


@dataclass
class RawResult:
    """What a backend returns before we check it.

    ``status`` is the backend's reading mapped onto our vocabulary
    (``optimal``, ``infeasible``, ``unbounded``, ``max_iter``, ``solver_error``,
    or ``failed`` when the solver does not say why); duals follow the program
    convention of :mod:`qpcontrol.qp.program`.
    """

    status: str
    x: np.ndarray | None
    y: np.ndarray | None
    z: np.ndarray | None
    raw_status: Any
    iterations: int | None = None
    setup_time: float = 0.0
    solve_time: float = 0.0
    session: Any = None
    extras: dict[str, Any] = field(default_factory=dict)
    message: str = ""
    version: str = ""
    #: the session's dense form of the program (:class:`~qpcontrol.solvers.dense.DenseForm`, small programs):
    #: the certificate then uses its dense matrices. Valid only until the next solve: never kept in the Solution.
    dense: Any = None
    #: our certificate (:func:`qpcontrol.solution.residuals`) if the backend already computed it at ``x, y, z``
    residuals: dict[str, float] | None = None
