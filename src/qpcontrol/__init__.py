"""qpcontrol: classical (stochastic) optimal-control laws as explicit quadratic programs."""

from typing import TYPE_CHECKING, Any

# The public names are imported on first use (PEP 562), so that `import qpcontrol` (and the
# `qpcontrol` command's start-up) does not load numpy, scipy and casadi; the block below is the one
# list of what comes from where, read by __getattr__ at run time and by type checkers statically.
if TYPE_CHECKING:
    from .exceptions import (
        DimensionError, InfeasibleProblem, InputError, NonConvexError, ProblemFileError, QPControlError,
        SolveError, SolverCapabilityError, SolverFailed, SolverNotAvailable, UnboundedProblem, UsageError,
    )
    from .program import ConstraintMap, NonlinearProgram, QuadraticProgram
    from .solution import Solution, Status
    from .qp import (
        QP, Constraint, Expr, NonlinearExpr, Parameter, QuadExpr, Variable, apply,
        batch_matmul, between, concatenate, expr_sum, hstack, quad, sqnorm, stack, stagewise_layout, vstack,
    )
    from .gaussian import CanonicalGaussian, Gaussian, condition, joint, linear_transform, marginal, product
    from .linalg import (
        nullspace_projector, regularized_pinv, regularized_pinv_dual, weighted_pinv_left, weighted_pinv_right,
        woodbury_dual, woodbury_primal, woodbury_special,
    )
    from .laws.dare import DareResult, dare
    from .laws.lqg import LQProblem, RiccatiResult, Rollout, riccati, rollout
    from .laws.lqg_qp import build_lq_qp
    from .laws.messages import backward_messages, forward_messages, state_posterior, transition_covariance
    from .laws.processes import (
        ProcessModel, dynamic_process, kinematic_process, pseudo_dynamic_process, riccati_structured,
    )
    from .laws.tasks import (
        DynamicTask, KinematicTask, dynamic_task_costs, kinematic_task_costs, solve_kinematic_tasks,
    )
    from .models import Panda, PlanarArm
    from .solvers import SolverInfo, available_solvers, get_solver, solve, solver_tolerance
    from .laws.ik.limits import JointLimits

__version__ = "0.1.0"

__all__ = [
    "QP", "QuadraticProgram", "NonlinearProgram", "ConstraintMap", "SolverInfo", "solve", "UsageError",
    "JointLimits", "Constraint", "Expr", "NonlinearExpr", "Parameter", "QuadExpr", "Solution",
    "Status", "Variable", "apply", "batch_matmul", "between", "concatenate", "expr_sum", "hstack", "quad",
    "sqnorm", "stack", "stagewise_layout", "vstack", "available_solvers", "get_solver", "solver_tolerance",
    "QPControlError", "InputError", "DimensionError", "NonConvexError", "ProblemFileError",
    "SolverNotAvailable", "SolverCapabilityError", "SolveError", "InfeasibleProblem", "UnboundedProblem",
    "SolverFailed", "__version__", "Gaussian", "CanonicalGaussian", "product", "linear_transform", "joint",
    "marginal", "condition", "regularized_pinv", "regularized_pinv_dual", "weighted_pinv_left",
    "weighted_pinv_right", "woodbury_special", "woodbury_primal", "woodbury_dual", "nullspace_projector",
    "LQProblem", "RiccatiResult", "Rollout", "riccati", "rollout", "build_lq_qp", "dare", "DareResult",
    "forward_messages", "backward_messages", "state_posterior", "transition_covariance", "ProcessModel",
    "kinematic_process", "pseudo_dynamic_process", "dynamic_process", "riccati_structured", "KinematicTask",
    "DynamicTask", "kinematic_task_costs", "dynamic_task_costs", "solve_kinematic_tasks", "PlanarArm", "Panda",
]


def _origins() -> dict[str, str]:
    """Public name -> submodule, read from the TYPE_CHECKING imports of this file."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(__file__).read_text(encoding="utf-8"))
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    return {a.asname or a.name: "." * n.level + (n.module or "") for n in block.body
            if isinstance(n, ast.ImportFrom) for a in n.names}


_ORIGINS: dict[str, str] | None = None


def __getattr__(name: str) -> Any:
    global _ORIGINS
    if _ORIGINS is None:
        _ORIGINS = _origins()
    if name not in _ORIGINS:
        raise AttributeError(f"module 'qpcontrol' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_ORIGINS[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
