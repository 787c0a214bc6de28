"""The problem-builder DSL: variables, affine/quadratic/nonlinear expressions, constraints, compile."""

from .builder import QP, stagewise_layout
from .constraints import Constraint, between
from .expressions import Expr, Parameter, batch_matmul, concatenate, expr_sum, hstack, stack, vstack
from .nonlinear import NonlinearExpr, apply
from .program import CompiledQP
from .quadratic import QuadExpr, quad, sqnorm
from .solution import Solution, Status
from .variables import Variable

__all__ = [
    "QP", "Variable", "Parameter", "Expr", "QuadExpr", "NonlinearExpr", "Constraint", "CompiledQP",
    "Solution", "Status", "sqnorm", "quad", "apply", "between", "concatenate", "vstack", "hstack",
    "stack", "expr_sum", "batch_matmul", "stagewise_layout",
]
