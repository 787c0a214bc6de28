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
# `qpcontrol` command's start-up) does not load numpy, scipy and casadi; the block below says what comes
# from where for type checkers, and the table _ORIGINS (checked against it by the tests) for __getattr__.
if TYPE_CHECKING:
    from .exceptions import (
        DimensionError, InfeasibleProblem, InputError, NonConvexError, ProblemFileError, QPControlError,
        SolveError, SolverCapabilityError, SolverFailed, SolverNotAvailable, UnboundedProblem, UsageError,
    )
    from .program import ConstraintMap, NonlinearProgram, QuadraticProgram
    from .solution import Solution, Status
    from .loop import ControlLoop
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
    from .laws.ik.hierarchical_loop import HierarchicalLoop, hierarchical_loop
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
    "QuadraticProgram", "NonlinearProgram", "ConstraintMap", "Solution", "Status", "ControlLoop",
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
    "HierarchyLevel", "LevelOutcome", "HierarchicalSolution", "hierarchical_loop", "HierarchicalLoop", "eps_limit", "EpsLimitResult", "eps_regularized_ik",
    "eps_schedule", "operational_space", "operational_space_parameters", "build_operational_space_qp",
    # robots
    "PlanarArm", "Panda",
    # constrained LQ and receding-horizon control (issue 12)
    "LQLimits", "mpc", "MPCResult",
]

#: public name -> the submodule it comes from: the TYPE_CHECKING block above, as a table read at run time
#: (tests/test_public_names.py checks that the two agree)
_ORIGINS: dict[str, str] = {
    "DimensionError": ".exceptions", "InfeasibleProblem": ".exceptions", "InputError": ".exceptions",
    "NonConvexError": ".exceptions", "ProblemFileError": ".exceptions", "QPControlError": ".exceptions",
    "SolveError": ".exceptions", "SolverCapabilityError": ".exceptions", "SolverFailed": ".exceptions",
    "SolverNotAvailable": ".exceptions", "UnboundedProblem": ".exceptions", "UsageError": ".exceptions",
    "ConstraintMap": ".program", "NonlinearProgram": ".program", "QuadraticProgram": ".program",
    "Solution": ".solution", "Status": ".solution", "ControlLoop": ".loop", "QP": ".qp", "Constraint": ".qp",
    "Expr": ".qp", "NonlinearExpr": ".qp", "Parameter": ".qp", "QuadExpr": ".qp", "Variable": ".qp",
    "between": ".qp", "quad": ".qp", "sqnorm": ".qp", "SolverInfo": ".solvers", "available_solvers": ".solvers",
    "get_solver": ".solvers", "solve": ".solvers", "solver_tolerance": ".solvers", "CanonicalGaussian": ".gaussian",
    "Gaussian": ".gaussian", "BackwardMessages": ".laws.lqg", "CompiledKernelWarning": ".laws.lqg",
    "DareResult": ".laws.lqg", "DynamicTask": ".laws.lqg", "ForwardMessages": ".laws.lqg",
    "KinematicTask": ".laws.lqg", "LQProblem": ".laws.lqg", "ProcessModel": ".laws.lqg",
    "RiccatiResult": ".laws.lqg", "Rollout": ".laws.lqg", "StatePosterior": ".laws.lqg", "TaskSolution": ".laws.lqg",
    "backward_messages": ".laws.lqg", "build_lq_qp": ".laws.lqg", "dare": ".laws.lqg",
    "dynamic_process": ".laws.lqg", "dynamic_task_costs": ".laws.lqg", "forward_messages": ".laws.lqg",
    "kinematic_process": ".laws.lqg", "kinematic_task_costs": ".laws.lqg", "pseudo_dynamic_process": ".laws.lqg",
    "riccati": ".laws.lqg", "riccati_structured": ".laws.lqg", "rollout": ".laws.lqg",
    "solve_kinematic_tasks": ".laws.lqg", "state_posterior": ".laws.lqg", "transition_covariance": ".laws.lqg",
    "QuadraticLossForms": ".laws.quadratic_loss", "build_hard_constraint_qp": ".laws.quadratic_loss",
    "build_quadratic_loss_qp": ".laws.quadratic_loss", "build_ridge_regression_qp": ".laws.quadratic_loss",
    "hard_constraint_minimizer": ".laws.quadratic_loss", "quadratic_loss_forms": ".laws.quadratic_loss",
    "quadratic_loss_minimizer": ".laws.quadratic_loss", "ridge_regression": ".laws.quadratic_loss",
    "JointLimits": ".laws.ik.limits", "build_motion_rate_qp": ".laws.ik.motion_rate",
    "build_motion_rate_step_qp": ".laws.ik.motion_rate", "motion_rate": ".laws.ik.motion_rate",
    "motion_rate_step": ".laws.ik.motion_rate", "build_regularized_ik_qp": ".laws.ik.regularized",
    "build_regularized_ik_step_qp": ".laws.ik.regularized", "regularized_ik": ".laws.ik.regularized",
    "regularized_ik_step": ".laws.ik.regularized", "StackedTasks": ".laws.ik.multitask",
    "build_multitask_ik_qp": ".laws.ik.multitask", "multitask_ik": ".laws.ik.multitask",
    "multitask_ik_step": ".laws.ik.multitask", "stack_tasks": ".laws.ik.multitask",
    "PrioritizedSolution": ".laws.ik.prioritized", "prioritized_ik": ".laws.ik.prioritized",
    "weighted_pinv": ".laws.ik.prioritized", "HierarchicalSolution": ".laws.ik.hierarchical",
    "HierarchyLevel": ".laws.ik.hierarchical", "LevelOutcome": ".laws.ik.hierarchical",
    "build_prioritized_ik_qp": ".laws.ik.hierarchical", "solve_hierarchical": ".laws.ik.hierarchical",
    "hierarchical_loop": ".laws.ik.hierarchical_loop", "HierarchicalLoop": ".laws.ik.hierarchical_loop",
    "EpsLimitResult": ".laws.ik.eps_limit", "eps_limit": ".laws.ik.eps_limit",
    "eps_regularized_ik": ".laws.ik.eps_limit", "eps_schedule": ".laws.ik.eps_limit",
    "build_operational_space_qp": ".laws.osc", "operational_space": ".laws.osc",
    "operational_space_parameters": ".laws.osc", "Panda": ".models", "PlanarArm": ".models", "LQLimits": ".laws.lqg",
    "MPCResult": ".laws.lqg", "mpc": ".laws.lqg", "KernelBuild": ".laws.lqg", "build_riccati_kernel": ".laws.lqg",
}


def __getattr__(name: str) -> Any:
    if name not in _ORIGINS:
        raise AttributeError(f"module 'qpcontrol' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_ORIGINS[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
