"""Decision variables: named blocks of the stacked decision vector."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .columns import new_columns
from .expressions import Expr

__all__ = ["Variable"]


class Variable(Expr):
    """A named decision variable of shape ``(n,)`` or ``(T, n)``.

    A variable is an :class:`~qpcontrol.qp.expressions.Expr` with identity
    coefficients, so it takes part in every affine operation; ``x[t]`` and
    ``x[1:]`` select rows (row-major order).

    Attributes
    ----------
    name : str
        Name, unique within its problem.
    base : int
        First virtual column id; the variable owns ``base .. base + size - 1``.
    """

    __slots__ = ("name", "base")

    def __init__(self, name: str, shape: tuple[int, ...]):
        size = int(np.prod(shape, dtype=np.int64))
        base = new_columns(size)
        super().__init__(
            shape,
            np.arange(base, base + size, dtype=np.int64),
            sp.identity(size, format="csr", dtype=np.float64),
            np.zeros(size),
        )
        self.name = name
        self.base = base
        self.identity = True

    def __repr__(self) -> str:
        return f"Variable({self.name!r}, shape={self.shape})"
