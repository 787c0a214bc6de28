"""What every backend provides: its description (:class:`SolverInfo`) and a raw result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..exceptions import InputError
from ..tolerances import Tolerance

__all__ = ["SolverInfo", "RawResult", "CAPABILITIES", "check_setting_values"]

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
    #: the objective at ``x`` when computed with ``residuals`` (:func:`qpcontrol.solution.certificate`)
    objective: float | None = None


#: words in a setting's name that make it a tolerance or a count, which a negative value makes meaningless
_NONNEGATIVE_WORDS = ("tol", "eps", "iter", "limit")
#: the largest integer a backend's C ``int`` setting holds
_C_INT_MAX = 2**31 - 1


def check_setting_values(solver: str, settings: dict[str, Any], *, signed: frozenset[str] = frozenset()) -> None:
    """Refuse numeric settings no backend can mean: NaN, a negative tolerance or count, an integer beyond C's ``int``.

    The backends take such values without a word (DAQP answered with ``primal_tol = -1``; PIQP reported a solver
    error for ``eps_abs = -1``; ProxQP ran to its iteration limit with ``eps_abs = nan``) or raise a bare
    ``OverflowError`` (DAQP's ``iter_limit = 2**40``).

    Parameters
    ----------
    solver : str
        The backend's name, for the message.
    settings : dict
        The caller's settings (merged with the defaults).
    signed : frozenset of str
        Names whose negative values mean something to the backend (DAQP's ``eps_prox < 0``: automatic).

    Raises
    ------
    InputError
        Naming the setting, what was expected and the value received.
    """
    for name, value in settings.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            continue
        if value != value:  # NaN
            raise InputError(f"{solver} setting {name!r} must be a number; got NaN")
        if value < 0 and name not in signed and any(w in name for w in _NONNEGATIVE_WORDS):
            raise InputError(f"{solver} setting {name!r} is a tolerance or a count and must be >= 0; got {value!r}")
        if isinstance(value, (int, np.integer)) and abs(int(value)) > _C_INT_MAX:
            raise InputError(f"{solver} setting {name!r} must fit a C int (|value| <= {_C_INT_MAX}); got {value!r}")
