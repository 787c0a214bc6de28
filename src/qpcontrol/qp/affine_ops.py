"""The affine operations on expressions: sums, scalings, selections, products, joins.

Each kernel takes current (non-parametric) operands and returns a new
:class:`~qpcontrol.qp.expressions.Expr`; the operators of ``Expr`` wrap them
in :func:`~qpcontrol.qp.expressions.apply_op`, which keeps the recipe when an
operand depends on a parameter.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import scipy.sparse as sp

from ..exceptions import DimensionError, InputError
from .expressions import Expr, apply_op, as_expr, const_array, operand
from .parameters import Parameter
from .sparse_ops import (
    identity_csr, index_dtype, make_csr, numeric, prune_columns, remap_columns, shift_columns, to_csr, union_sorted,
)

__all__ = ["concatenate", "vstack", "hstack", "stack", "expr_sum", "batch_matmul"]


def align(e1: Expr, e2: Expr) -> tuple[np.ndarray, sp.csr_matrix, sp.csr_matrix]:
    """Express two coefficient blocks over the union of their columns."""
    if e1.cols.size == e2.cols.size and np.array_equal(e1.cols, e2.cols):
        return e1.cols, e1.M, e2.M
    if e1.cols.size and e2.cols.size and (e1.cols[-1] < e2.cols[0] or e2.cols[-1] < e1.cols[0]):
        # disjoint ranges (x_t and u_t, say): the union is the two side by side, the blocks shift
        first, second = (e1, e2) if e1.cols[-1] < e2.cols[0] else (e2, e1)
        k = first.cols.size
        cols = np.concatenate([first.cols, second.cols])
        shifted = {id(first): shift_columns(first.M, 0, cols.size), id(second): shift_columns(second.M, k, cols.size)}
        return cols, shifted[id(e1)], shifted[id(e2)]
    cols = union_sorted(e1.cols, e2.cols)
    return cols, remap_columns(e1.M, np.searchsorted(cols, e1.cols), cols.size), remap_columns(
        e2.M, np.searchsorted(cols, e2.cols), cols.size
    )



def broadcast_rows(e: Expr, shape: tuple[int, ...], what: str) -> Expr:
    """Broadcast an expression to ``shape`` (numpy rules) by repeating rows."""
    if e.shape == tuple(shape):
        return e
    try:
        idx = np.broadcast_to(np.arange(e.size).reshape(e.shape), shape)
    except ValueError:
        raise DimensionError(f"cannot {what} expressions of shapes {e.shape} and {tuple(shape)}") from None
    return select(e, np.ascontiguousarray(idx))


def add(a: Any, b: Any) -> Expr:
    a, b = as_expr(a), as_expr(b)
    try:
        shape = np.broadcast_shapes(a.shape, b.shape)
    except ValueError:
        raise DimensionError(f"cannot add expressions of shapes {a.shape} and {b.shape}") from None
    a = broadcast_rows(a, shape, "add")
    b = broadcast_rows(b, shape, "add")
    if b.is_constant or a.is_constant:  # a shift: the coefficients (and whether they are the identity) stay
        e = b if a.is_constant else a
        out = Expr(shape, e.cols, e.M, a.const + b.const)
        out.identity = e.identity
        return out
    cols, Ma, Mb = align(a, b)
    return Expr(shape, cols, (Ma + Mb).tocsr(), a.const + b.const)


def scale(e: Any, s: float) -> Expr:
    e = as_expr(e)
    return Expr(e.shape, e.cols, e.M * s, e.const * s)


def divide(e: Expr, c: Any) -> Expr:
    """``e / c`` for a constant ``c``."""
    return elementwise(e, 1.0 / const_array(c))


def elementwise(e: Expr, c: Any) -> Expr:
    c = const_array(c)
    e = as_expr(e)
    if c.ndim == 0:
        return scale(e, float(c))
    try:
        shape = np.broadcast_shapes(e.shape, c.shape)
    except ValueError:
        raise DimensionError(f"cannot multiply an expression of shape {e.shape} by an array of shape {c.shape}") from None
    e = broadcast_rows(e, shape, "multiply")
    w = np.broadcast_to(c, shape).ravel()
    return Expr(shape, e.cols, (sp.diags(w) @ e.M).tocsr(), e.const * w)



def selection(shape: tuple[int, ...], picked: np.ndarray, const: np.ndarray, uniq: np.ndarray | None = None) -> Expr:
    """The expression whose entry ``k`` is the variable entry (virtual column) ``picked[k]`` plus ``const[k]``.

    ``uniq``, when known, is the sorted set of the picked columns.
    """
    k = picked.size
    if k and np.all(picked[1:] > picked[:-1]):
        out = Expr(shape, picked, identity_csr(k), const)
        out.identity = True
        return out
    if uniq is None:
        uniq, inv = np.unique(picked, return_inverse=True)
    else:
        inv = np.searchsorted(uniq, picked)
    return Expr(shape, uniq, make_csr(np.ones(k), inv.ravel(), np.arange(k + 1), (k, uniq.size), True), const)


def select(e: Expr, idx: np.ndarray) -> Expr:
    flat = idx.ravel()
    if e.identity:
        # selecting entries of a variable: no sparse indexing, the result is a selection again
        return selection(idx.shape, e.cols[flat], e.const[flat])
    M = e.M[flat]
    cols, M = prune_columns(e.cols, M)
    return Expr(idx.shape, cols, M, e.const[flat])


def sum_groups(e: Expr, groups: np.ndarray, out_shape: tuple[int, ...]) -> Expr:
    g, k = groups.shape
    S = sp.csr_matrix((np.ones(g * k), groups.ravel(), np.arange(0, g * k + 1, k)), shape=(g, e.size))
    return Expr(out_shape, e.cols, (S @ e.M).tocsr(), S @ e.const)


def lin(L: sp.csr_matrix, e: Expr, shape: tuple[int, ...]) -> Expr:
    """``L @ e`` for a constant sparse ``L`` (``L`` itself when ``e``'s block is the identity)."""
    M = L.tocsr() if e.identity else (L @ e.M).tocsr()
    return Expr(shape, e.cols, M, L @ e.const)


def matmul_operands(m: Any, e: Any) -> tuple[Any, Expr, int, tuple[int, ...]]:
    """Normalise the operands of ``@`` with a constant ``m``: ``(m, e, m.ndim, m.shape)``."""
    if isinstance(m, Expr):
        m = const_array(m)
    e = as_expr(e)
    mnd = 2 if sp.issparse(m) else np.ndim(numeric(m))
    mshape = m.shape if sp.issparse(m) else np.shape(numeric(m))
    if e.ndim == 0 or mnd == 0:
        raise DimensionError("`@` needs at least 1-D operands; use `*` for scalars")
    return m, e, mnd, tuple(mshape)


def matmul_left(m: Any, e: Expr) -> Expr:
    """``m @ e`` for a constant ``m`` (ndarray, sparse or parameter value)."""
    m, e, mnd, mshape = matmul_operands(m, e)
    if mnd > 2:
        raise DimensionError(f"`@` with a {mnd}-D array is not supported; use batch_matmul for per-stage matrices")
    inner = e.shape[0]
    if mshape[-1] != inner:
        raise DimensionError(f"cannot compute matrix {tuple(mshape)} @ expression {e.shape}: inner dimensions differ")
    L = to_csr(m)  # (k, inner) or (1, inner)
    rest = e.shape[1:]
    if rest:
        L = sp.kron(L, sp.identity(int(np.prod(rest)), format="csr"), format="csr")
    out = (mshape[0],) + rest if mnd == 2 else rest
    return lin(L, e, out)


def matmul_right(e: Expr, m: Any) -> Expr:
    """``e @ m`` for a constant ``m``."""
    m, e, mnd, mshape = matmul_operands(m, e)
    if mnd > 2 or e.ndim > 2:
        raise DimensionError("`@` supports 1-D and 2-D operands only")
    inner = e.shape[-1]
    if mshape[0] != inner:
        raise DimensionError(f"cannot compute expression {e.shape} @ matrix {tuple(mshape)}: inner dimensions differ")
    R = to_csr(m)
    Rt = (R.T if mnd == 2 else R).tocsr()  # (p, inner) or (1, inner)
    out: tuple[int, ...]
    if e.ndim == 2:
        Rt = sp.kron(sp.identity(e.shape[0], format="csr"), Rt, format="csr")
        out = (e.shape[0], mshape[1]) if mnd == 2 else (e.shape[0],)
    else:
        out = (mshape[1],) if mnd == 2 else ()
    return lin(Rt, e, out)


def stack_flat(exprs: Sequence[Expr]) -> Expr:
    """Vertically stack the flattened expressions (one block row each)."""
    cols = union_sorted(*[e.cols for e in exprs]) if exprs else np.empty(0, np.int64)
    blocks = [remap_columns(e.M, np.searchsorted(cols, e.cols), cols.size) for e in exprs]
    M = sp.vstack(blocks, format="csr") if blocks else sp.csr_matrix((0, 0))
    const = np.concatenate([e.const for e in exprs])
    return Expr((const.size,), cols, M, const)


def join(how: Callable[[list[np.ndarray]], np.ndarray], *items: Any) -> Expr:
    exprs = [as_expr(i) for i in items]
    offsets = np.cumsum([0] + [e.size for e in exprs])
    idx = [offsets[i] + np.arange(e.size).reshape(e.shape) for i, e in enumerate(exprs)]
    try:
        order = how(idx)
    except ValueError as exc:
        raise DimensionError(
            f"cannot join expressions of shapes {[e.shape for e in exprs]}: {exc}"
        ) from None
    if all(e.identity for e in exprs):
        # a join of (slices of) variables is a selection: entry k of the stack is the column cols[k]
        flat = order.ravel()  # every entry of every item, once: the picked columns are all the items' columns
        return selection(order.shape, np.concatenate([e.cols for e in exprs])[flat],
                         np.concatenate([e.const for e in exprs])[flat], union_sorted(*[e.cols for e in exprs]))
    return select(stack_flat(exprs), order)


def _joiner(items: Iterable[Any], how: Callable[[list[np.ndarray]], np.ndarray]) -> Expr:
    items = list(items)
    if not items:
        raise InputError("nothing to join: the sequence of expressions is empty")
    return apply_op(join, how, *[operand(i) for i in items])


def concatenate(items: Iterable[Any], axis: int = 0) -> Expr:
    """Concatenate expressions along an existing axis, as :func:`numpy.concatenate`."""
    return _joiner(items, functools.partial(np.concatenate, axis=axis))


def vstack(items: Iterable[Any]) -> Expr:
    """Stack expressions row-wise, as :func:`numpy.vstack`."""
    return _joiner(items, np.vstack)


def hstack(items: Iterable[Any]) -> Expr:
    """Stack expressions column-wise, as :func:`numpy.hstack`."""
    return _joiner(items, np.hstack)


def stack(items: Iterable[Any], axis: int = 0) -> Expr:
    """Stack expressions along a new axis, as :func:`numpy.stack`."""
    return _joiner(items, functools.partial(np.stack, axis=axis))


def expr_sum(items: Iterable[Any]) -> Any:
    """Sum of a sequence of expressions (affine, quadratic or nonlinear) in one pass."""
    items = list(items)
    if not items:
        return 0.0
    if all(isinstance(i, Expr) for i in items) and len({i.shape for i in items}) == 1 and not any(
        i.is_parametric for i in items
    ):
        shape = items[0].shape
        stacked = stack_flat(items)
        n, k = len(items), items[0].size
        S = sp.csr_matrix((np.ones(n * k), np.arange(n * k).reshape(n, k).T.ravel(), np.arange(0, n * k + 1, n)), shape=(k, n * k))
        return lin(S, stacked, shape)
    total = items[0]
    for i in items[1:]:
        total = total + i
    return total


def batch_matmul(mats: Any, e: Any) -> Expr:
    r"""Per-row matrix products: row ``t`` of the result is ``mats[t] @ e[t]``.

    The building block of time-varying dynamics :math:`A_t x_t` written once
    for a whole trajectory, with a block-diagonal coefficient.

    Parameters
    ----------
    mats : array_like, Parameter or constant expression, shape (T, k, n)
        One matrix per row of ``e`` (``B * s``, ``B[:]`` of a parameter ``B`` are read at each compile).
    e : Expr, shape (T, n)
        A trajectory expression.

    Returns
    -------
    Expr, shape (T, k)

    Raises
    ------
    InputError
        If ``mats`` involves a decision variable (the product would not be affine).
    DimensionError
        Unless ``mats`` is ``(T, k, n)`` and ``e`` is ``(T, n)``.
    """
    if isinstance(mats, Expr) and not mats.is_constant:
        raise InputError("batch_matmul: `mats` must be constant (numbers, a parameter or an expression of "
                         f"parameters); got an expression of decision variables of shape {mats.shape}")
    return apply_op(batch_matmul_kernel, operand(mats), as_expr(e) if not isinstance(e, Parameter) else e)


def batch_matmul_kernel(mats: Any, e: Any) -> Expr:
    mats = np.asarray(const_array(mats), dtype=np.float64)
    e = as_expr(e)
    if mats.ndim != 3 or e.ndim != 2 or mats.shape[0] != e.shape[0] or mats.shape[2] != e.shape[1]:
        raise DimensionError(
            f"batch_matmul needs matrices (T, k, n) and an expression (T, n); got {mats.shape} and {e.shape}"
        )
    T, k, n = mats.shape
    # block-diagonal CSR built directly: row (t, i) holds mats[t, i, :] in columns t*n .. t*n+n-1
    it = index_dtype(T * k * n)
    indices = np.broadcast_to(np.arange(T, dtype=it)[:, None, None] * n + np.arange(n, dtype=it), (T, k, n)).ravel()
    L = make_csr(mats.ravel().copy(), indices, np.arange(0, T * k * n + 1, n, dtype=it), (T * k, T * n), True)
    return lin(L, e, (T, k))
