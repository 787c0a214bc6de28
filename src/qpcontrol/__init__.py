"""qpcontrol: classical (stochastic) optimal-control laws as explicit quadratic programs."""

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
from .laws.quadratic_loss import (
    QuadraticLossForms, build_hard_constraint_qp, build_quadratic_loss_qp, build_ridge_regression_qp,
    hard_constraint_minimizer, quadratic_loss_forms, quadratic_loss_minimizer, ridge_regression,
)
from .laws.ik.motion_rate import build_motion_rate_qp, build_motion_rate_step_qp, motion_rate, motion_rate_step
from .laws.ik.regularized import (
    build_regularized_ik_qp, build_regularized_ik_step_qp, regularized_ik, regularized_ik_step,
)
from .laws.ik.multitask import StackedTasks, build_multitask_ik_qp, multitask_ik, multitask_ik_step, stack_tasks
from .laws.osc import build_operational_space_qp, operational_space, operational_space_parameters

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
    "QuadraticLossForms", "quadratic_loss_minimizer", "quadratic_loss_forms", "hard_constraint_minimizer",
    "ridge_regression", "build_quadratic_loss_qp", "build_hard_constraint_qp", "build_ridge_regression_qp",
    "motion_rate", "motion_rate_step", "build_motion_rate_qp", "build_motion_rate_step_qp",
    "regularized_ik", "regularized_ik_step", "build_regularized_ik_qp", "build_regularized_ik_step_qp",
    "StackedTasks", "stack_tasks", "multitask_ik", "multitask_ik_step", "build_multitask_ik_qp",
    "operational_space", "operational_space_parameters", "build_operational_space_qp",
]

# section 3.6: prioritised IK (93)-(94), the hierarchical QP, and the eps -> 0 limit of (88)-(89)
from .laws.ik.eps_limit import EpsLimitResult, eps_limit, eps_regularized_ik, eps_schedule
from .laws.ik.hierarchical import (
    HierarchicalSolution, HierarchyLevel, LevelOutcome, build_prioritized_ik_qp, solve_hierarchical,
)
from .laws.ik.prioritized import PrioritizedSolution, prioritized_ik, weighted_pinv

__all__ += [
    "prioritized_ik", "PrioritizedSolution", "weighted_pinv", "solve_hierarchical", "build_prioritized_ik_qp",
    "HierarchyLevel", "LevelOutcome", "HierarchicalSolution", "eps_limit", "EpsLimitResult", "eps_regularized_ik",
    "eps_schedule",
]
