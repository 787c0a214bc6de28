"""The problem-builder DSL: variables, affine/quadratic/nonlinear expressions, constraints, compile."""

from .expressions import Expr  # first: the kernels and Parameter import it
from .affine_ops import batch_matmul, concatenate, expr_sum, hstack, stack, vstack
from .builder import QP
from .constraints import Constraint, between
from .layout import stagewise_layout
from .nonlinear import NonlinearExpr, apply
from .parameters import Parameter
from .quadratic import QuadExpr, quad, sqnorm
from .variables import Variable

__all__ = [
    "QP", "Variable", "Parameter", "Expr", "QuadExpr", "NonlinearExpr", "Constraint", "sqnorm", "quad", "apply",
    "between", "concatenate", "vstack", "hstack", "stack", "expr_sum", "batch_matmul", "stagewise_layout",
]
