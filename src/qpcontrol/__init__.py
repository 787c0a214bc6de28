"""qpcontrol: classical (stochastic) optimal-control laws as explicit quadratic programs."""

from .exceptions import (
    DimensionError, InfeasibleProblem, InputError, NonConvexError, ProblemFileError, QPControlError,
    SolveError, SolverCapabilityError, SolverFailed, SolverNotAvailable, UnboundedProblem,
)
from .qp import (
    QP, CompiledQP, Constraint, Expr, NonlinearExpr, Parameter, QuadExpr, Solution, Status, Variable, apply,
    batch_matmul, between, concatenate, expr_sum, hstack, quad, sqnorm, stack, stagewise_layout, vstack,
)
from .gaussian import CanonicalGaussian, Gaussian, condition, joint, linear_transform, marginal, product
from .linalg import (
    nullspace_projector, regularized_pinv, regularized_pinv_dual, weighted_pinv_left, weighted_pinv_right,
    woodbury_dual, woodbury_primal, woodbury_special,
)
from .laws.lqg import (
    BackwardMessages, CompiledKernelWarning, DareResult, DynamicTask, ForwardMessages, KinematicTask, LQProblem,
    ProcessModel, RiccatiResult, Rollout, StatePosterior, TaskSolution, backward_messages, build_lq_qp, dare,
    dynamic_process, dynamic_task_costs, forward_messages, kinematic_process, kinematic_task_costs,
    pseudo_dynamic_process, riccati, riccati_structured, rollout, solve_kinematic_tasks, state_posterior,
    transition_covariance,
)
from .robots import PlanarArm
from .solvers import available_solvers, get_solver, solver_tolerance

__version__ = "0.1.0"

__all__ = [
    "QP", "CompiledQP", "Constraint", "Expr", "NonlinearExpr", "Parameter", "QuadExpr", "Solution",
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
    "DynamicTask", "kinematic_task_costs", "dynamic_task_costs", "solve_kinematic_tasks", "PlanarArm",
    "TaskSolution", "ForwardMessages", "BackwardMessages", "StatePosterior", "CompiledKernelWarning",
]
