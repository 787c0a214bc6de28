"""qpcontrol: classical (stochastic) optimal-control laws as explicit quadratic programs.

The top level holds what a user reaches for first: the modelling DSL's
``QP``, ``sqnorm``, ``quad`` and ``between``; ``solve`` and the standard forms;
the laws of sections 2 and 3 of the notes with the records they return; the
robot models; the errors.  Generic building blocks are read from their
modules: ``qpcontrol.gaussian.product``, ``qpcontrol.qp.stack``,
``qpcontrol.qp.apply``, ``qpcontrol.linalg.woodbury_primal`` and the like.
"""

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
    from .qp import QP, Constraint, Expr, NonlinearExpr, Parameter, QuadExpr, Variable, between, quad, sqnorm
    from .solvers import SolverInfo, available_solvers, get_solver, solve, solver_tolerance
    from .gaussian import CanonicalGaussian, Gaussian
    from .laws.lqg import (
        BackwardMessages, CompiledKernelWarning, DareResult, DynamicTask, ForwardMessages, KinematicTask, LQProblem,
        ProcessModel, RiccatiResult, Rollout, StatePosterior, TaskSolution, backward_messages, build_lq_qp, dare,
        dynamic_process, dynamic_task_costs, forward_messages, kinematic_process, kinematic_task_costs,
        pseudo_dynamic_process, riccati, riccati_structured, rollout, solve_kinematic_tasks, state_posterior,
        transition_covariance,
    )
    from .laws.quadratic_loss import (
        QuadraticLossForms, build_hard_constraint_qp, build_quadratic_loss_qp, build_ridge_regression_qp,
        hard_constraint_minimizer, quadratic_loss_forms, quadratic_loss_minimizer, ridge_regression,
    )
    from .laws.ik.limits import JointLimits
    from .laws.ik.motion_rate import build_motion_rate_qp, build_motion_rate_step_qp, motion_rate, motion_rate_step
    from .laws.ik.regularized import (
        build_regularized_ik_qp, build_regularized_ik_step_qp, regularized_ik, regularized_ik_step,
    )
    from .laws.ik.multitask import StackedTasks, build_multitask_ik_qp, multitask_ik, multitask_ik_step, stack_tasks
    from .laws.ik.prioritized import PrioritizedSolution, prioritized_ik, weighted_pinv
    from .laws.ik.hierarchical import (
        HierarchicalSolution, HierarchyLevel, LevelOutcome, build_prioritized_ik_qp, solve_hierarchical,
    )
    from .laws.ik.eps_limit import EpsLimitResult, eps_limit, eps_regularized_ik, eps_schedule
    from .laws.osc import build_operational_space_qp, operational_space, operational_space_parameters
    from .models import Panda, PlanarArm
    from .laws.lqg import LQLimits, MPCResult, mpc
    from .laws.lqg import KernelBuild, build_riccati_kernel

__version__ = "0.1.0"

__all__ = [
    "__version__",
    # the modelling DSL, the standard forms and the solver layer
    "QP", "Variable", "Parameter", "Expr", "QuadExpr", "NonlinearExpr", "Constraint", "sqnorm", "quad", "between",
    "QuadraticProgram", "NonlinearProgram", "ConstraintMap", "Solution", "Status",
    "solve", "available_solvers", "get_solver", "solver_tolerance", "SolverInfo",
    # errors
    "QPControlError", "InputError", "DimensionError", "UsageError", "NonConvexError", "ProblemFileError",
    "SolverNotAvailable", "SolverCapabilityError", "SolveError", "InfeasibleProblem", "UnboundedProblem",
    "SolverFailed", "CompiledKernelWarning", "KernelBuild", "build_riccati_kernel",
    # section 1
    "Gaussian", "CanonicalGaussian",
    # section 2: LQG, message passing, processes, task costs
    "LQProblem", "RiccatiResult", "Rollout", "riccati", "rollout", "build_lq_qp", "dare", "DareResult",
    "forward_messages", "backward_messages", "state_posterior", "transition_covariance", "ForwardMessages",
    "BackwardMessages", "StatePosterior", "ProcessModel", "kinematic_process", "pseudo_dynamic_process",
    "dynamic_process", "riccati_structured", "KinematicTask", "DynamicTask", "kinematic_task_costs",
    "dynamic_task_costs", "solve_kinematic_tasks", "TaskSolution",
    # section 3: classical control laws as optimisation
    "QuadraticLossForms", "quadratic_loss_minimizer", "quadratic_loss_forms", "hard_constraint_minimizer",
    "ridge_regression", "build_quadratic_loss_qp", "build_hard_constraint_qp", "build_ridge_regression_qp",
    "JointLimits", "motion_rate", "motion_rate_step", "build_motion_rate_qp", "build_motion_rate_step_qp",
    "regularized_ik", "regularized_ik_step", "build_regularized_ik_qp", "build_regularized_ik_step_qp",
    "StackedTasks", "stack_tasks", "multitask_ik", "multitask_ik_step", "build_multitask_ik_qp",
    "prioritized_ik", "PrioritizedSolution", "weighted_pinv", "solve_hierarchical", "build_prioritized_ik_qp",
    "HierarchyLevel", "LevelOutcome", "HierarchicalSolution", "eps_limit", "EpsLimitResult", "eps_regularized_ik",
    "eps_schedule", "operational_space", "operational_space_parameters", "build_operational_space_qp",
    # robots
    "PlanarArm", "Panda",
    # constrained LQ and receding-horizon control (issue 12)
    "LQLimits", "mpc", "MPCResult",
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
