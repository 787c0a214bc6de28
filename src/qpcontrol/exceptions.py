"""Every exception qpcontrol raises; ``except QPControlError`` catches them all."""

from __future__ import annotations

from typing import Any

__all__ = [
    "QPControlError",
    "InputError",
    "DimensionError",
    "UsageError",
    "UnknownNameError",
    "NonConvexError",
    "ProblemFileError",
    "SolverNotAvailable",
    "SolverCapabilityError",
    "SolveError",
    "InfeasibleProblem",
    "UnboundedProblem",
    "SolverFailed",
]


class QPControlError(Exception):
    """Base class of every error raised by qpcontrol."""


class InputError(QPControlError, ValueError):
    """An argument has a bad value (NaN, non-symmetric, ``lo > hi``, ...)."""


class DimensionError(InputError):
    """Shapes do not match; the message names both shapes and the operation."""


class UsageError(QPControlError, TypeError):
    """An operation the modelling DSL does not define (a constraint's truth value, ``<``, iterating an expression)."""


class UnknownNameError(InputError, KeyError):
    """A name that is not one of the choices (a tolerance tier, a form's key); the message lists them."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class NonConvexError(InputError):
    """A weight or quadratic form is not positive semidefinite."""


class ProblemFileError(QPControlError, ValueError):
    """A declarative problem file is malformed; the message has ``file:key``."""


class SolverNotAvailable(QPControlError, ImportError):
    """Unknown or uninstalled solver; the message lists the installed ones."""


class SolverCapabilityError(InputError):
    """The solver cannot handle this problem class (e.g. an NLP given to a QP solver)."""


class SolveError(QPControlError, RuntimeError):
    """A solve did not end at a verified optimum.

    Attributes
    ----------
    status : str
        Our status (``"infeasible"``, ``"unbounded"``, ``"max_iter"``, ``"time_limit"``, ...).
    raw : Any
        The solver's own status, unchanged.
    solution : Any
        The :class:`~qpcontrol.qp.solution.Solution` that carried the failure.
    """

    def __init__(self, message: str, *, status: str = "", raw: Any = None, solution: Any = None):
        super().__init__(message)
        self.status = status
        self.raw = raw
        self.solution = solution


class InfeasibleProblem(SolveError):
    """The constraints admit no point."""


class UnboundedProblem(SolveError):
    """The objective is unbounded below on the feasible set."""


class SolverFailed(SolveError):
    """Iteration or time limit, numerical failure, or an answer our residual check rejected."""
