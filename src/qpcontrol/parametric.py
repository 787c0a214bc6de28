r"""The lowered parametric QP: one record a control loop is built from, beside the standard forms.

A parametric problem of the modelling DSL, lowered once (:func:`qpcontrol.qp.lowering.lower`), is the family

.. math::
    \min_x \ \tfrac12 x^\top P(z) x + q(z)^\top x + r(z)
    \quad \text{s.t.} \quad l(z) \le C(z) x \le u(z), \qquad lb(z) \le x \le ub(z),

of :class:`~qpcontrol.program.QuadraticProgram` records over one vector :math:`z` holding the
parameters' values (each parameter a slice of it, row-major), with the sparsity pattern fixed at
the lowering.  Its numbers are functions of :math:`z`, affine but for products and quotients of parameters and the
parametric task terms :math:`2sM(z)^\top W M(z)` of eq. 88; a bound side belongs to the first
constraint attaining it.

It carries one definition of the numbers, the replay's CasADi function of :math:`z`
(:mod:`qpcontrol.qp.replay`), used twice: :attr:`ParametricProgram.program` evaluates it into a
:class:`~qpcontrol.program.QuadraticProgram` (its affine entries as one sparse product, the others by the
function), the reference (the general path's numbers, checked against ``assemble``), and :attr:`ParametricProgram.symbols` is the same function called on CasADi ``SX``
symbols, dense as DAQP takes them, for the loop; the lowering checks that the two agree at
:attr:`ParametricProgram.z0`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .program import QuadraticProgram

__all__ = ["ParametricProgram", "DenseSymbols"]


@dataclass(frozen=True)
class DenseSymbols:
    """A dense program as CasADi ``SX`` expressions of :attr:`ParametricProgram.z_sym`.

    ``H`` is the dense ``(n, n)`` ``P``, ``At`` the dense ``(n, m)`` transpose of ``C``; ``check`` is a
    scalar, 0 where the numbers may be used (finite ``P``, ``q``, ``r``, ``C``; no side NaN, no lower side
    ``+inf``, no upper side ``-inf``), NaN otherwise, and 4 where a parameter value is beyond
    :data:`qpcontrol.qp.replay.HUGE` (the general path reads such values).
    """

    H: Any
    At: Any
    q: Any
    l: Any
    u: Any
    lb: Any
    ub: Any
    r: Any
    check: Any


@dataclass(frozen=True)
class ParametricProgram:
    """A family of QPs over one parameter vector ``z`` (module docstring).

    Attributes
    ----------
    names, shapes : tuple
        The parameters, in the order of ``z``, and their shapes.
    slices : tuple of (int, int)
        Where each parameter's value sits in ``z`` (first and end entry, row-major).
    width : int
        The leading entries of ``z`` the numbers read; parameters after them enter no number (only
        the evaluation of expressions at an answer).
    z0 : ndarray
        ``z`` at the lowering (read-only).
    n, m : int
        Variables and rows.
    equalities : ndarray of bool
        The rows with ``l = u`` at ``z0`` (a solver's equality sense).
    program : callable
        ``program(z) -> QuadraticProgram``: the reference.
    symbols : DenseSymbols
        The same numbers on CasADi symbols of :attr:`z_sym` (the first :attr:`width` entries of ``z``).
    z_sym : casadi.SX
    evaluator : callable
        ``evaluator(z)``: the :attr:`~qpcontrol.solution.Solution.evaluator` of an answer at ``z``
        (values of expressions at that answer, with the parameter values of ``z``).
    changed : callable or None
        ``changed()``: True once the problem this was lowered from has changed its structure (a
        variable, constraint or objective added or replaced), so this family is no longer that problem's;
        ``None`` where no source is tracked.
    started : float or None
        ``time.perf_counter()`` when the build of this family began (:meth:`QP.loop <qpcontrol.QP.loop>`:
        before the problem's assembly and lowering), so a loop's ``build_time`` counts them.
    """

    names: tuple[str, ...]
    shapes: tuple[tuple[int, ...], ...]
    slices: tuple[tuple[int, int], ...]
    width: int
    z0: np.ndarray
    n: int
    m: int
    equalities: np.ndarray
    program: Callable[[np.ndarray], QuadraticProgram]
    symbols: DenseSymbols
    z_sym: Any
    evaluator: Callable[[np.ndarray], Any]
    changed: Callable[[], bool] | None = None
    started: float | None = None
