"""Section 2 of the seed notes: LQG as a Riccati recursion, a QP and message passing (eqs. 15-68).

``problem`` (data and result records), ``riccati`` (the recursion, numpy and compiled kernels behind
one dispatcher), ``dare`` (infinite horizon), ``qp`` (the whole-horizon QP), ``limits`` and ``mpc``
(constrained LQ and receding-horizon control), ``messages`` (message passing), ``processes`` (the
special-case processes), ``task_costs`` and ``iterated`` (task-space costs and their iterated
linearisation).
"""

from ._compiled import CompiledKernelWarning, KernelBuild, build_riccati_kernel
from .dare import DareResult, dare
from .iterated import TaskSolution, solve_kinematic_tasks
from .messages import (
    BackwardMessages, ForwardMessages, StatePosterior, backward_messages, forward_messages, state_posterior,
    transition_covariance,
)
from .problem import LQProblem, RiccatiResult, Rollout
from .processes import ProcessModel, dynamic_process, kinematic_process, pseudo_dynamic_process, riccati_structured
from .qp import build_lq_qp
from .limits import LQLimits
from .mpc import MPCResult, mpc
from .riccati import riccati, riccati_reference, rollout
from .task_costs import DynamicTask, KinematicTask, dynamic_task_costs, kinematic_task_costs, task_cost

__all__ = [
    "LQProblem", "RiccatiResult", "Rollout", "riccati", "riccati_reference", "rollout", "dare", "DareResult",
    "build_lq_qp", "forward_messages", "backward_messages", "state_posterior", "transition_covariance",
    "ForwardMessages", "BackwardMessages", "StatePosterior", "ProcessModel", "kinematic_process",
    "pseudo_dynamic_process", "dynamic_process", "riccati_structured", "KinematicTask", "DynamicTask",
    "kinematic_task_costs", "dynamic_task_costs", "task_cost", "solve_kinematic_tasks", "TaskSolution",
    "CompiledKernelWarning", "KernelBuild", "build_riccati_kernel", "LQLimits", "mpc", "MPCResult",
]
