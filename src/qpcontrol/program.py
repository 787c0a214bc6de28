r"""The standard forms every solver takes, stated once, as plain records.

A :class:`QuadraticProgram` is

.. math::
    \min_x \ \tfrac12 x^\top P x + q^\top x + r
    \quad \text{s.t.} \quad l \le C x \le u, \qquad lb \le x \le ub,

with ``P`` symmetric (both triangles stored), ``l = u`` on equality rows and
``±inf`` for absent sides.  A :class:`NonlinearProgram` is

.. math::
    \min_x \ f(x) \quad \text{s.t.} \quad lbg \le g(x) \le ubg, \qquad lb \le x \le ub,

with ``f`` and ``g`` CasADi Functions of the flat vector ``x``.

Multipliers: ``y`` for the rows (of ``C``, or of ``g``) and ``z`` for the
bounds, with the KKT stationarity :math:`\nabla f + C^\top y + z = 0`;
``y_i > 0`` where the upper side is active and ``y_i < 0`` where the lower
side is active (OSQP's and qpsolvers' ``z_box`` convention).

Both records hold only arrays, sparse matrices, CasADi Functions and names:
no object of the modelling DSL.  They pickle, so a program can be solved in
another process or on another machine (:func:`qpcontrol.solvers.solve`).
Each solver adapter derives its own form from these and nothing else does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ._arith import vdot
from ._norms import freeze, immutable
from .exceptions import DimensionError, InputError
from .tolerances import SYMMETRY_RTOL

__all__ = ["QuadraticProgram", "NonlinearProgram", "ConstraintMap", "check_numbers"]


@dataclass(frozen=True)
class ConstraintMap:
    """Where one named constraint landed: rows of ``C`` (or ``g``) or entries of the bounds.

    Attributes
    ----------
    kind : {"rows", "bounds", "nonlinear"}
    index : ndarray of int
        Row indices of ``C`` (``rows``), column indices of ``x`` (``bounds``),
        or rows of ``g`` (``nonlinear``), one per entry of the constraint's
        expression (row-major).
    shape : tuple of int
        Shape of the constraint's expression.
    owns_lower, owns_upper : ndarray of float or None
        For ``bounds``: 1 where this constraint's entry is the binding lower
        (upper) bound of its column, so that a bound multiplier is attributed
        to one constraint only.
    """

    kind: str
    index: np.ndarray
    shape: tuple[int, ...]
    owns_lower: np.ndarray | None = None
    owns_upper: np.ndarray | None = None


def _entry_name(variables: dict[str, np.ndarray], column: int) -> str:
    for name, pos in variables.items():
        hit = np.argwhere(pos == column)
        if hit.size:
            idx = ", ".join(str(int(i)) for i in hit[0])
            return f"{name}[{idx}]" if pos.ndim else name
    return f"x[{column}]"


@dataclass(frozen=True, kw_only=True)
class _Named:
    """Names shared by both program kinds: variable blocks and named constraints."""

    variables: dict[str, np.ndarray]
    constraints: dict[str, ConstraintMap]

    def entry_name(self, column: int) -> str:
        """The user's name of entry ``column`` of ``x``, e.g. ``"dq[3]"``."""
        return _entry_name(self.variables, int(column))

    def row_name(self, row: int) -> str:
        """The user's name of constraint row ``row`` (of ``C`` or ``g``), e.g. ``"velocity[2]"``."""
        for name, cm in self.constraints.items():
            if cm.kind in ("rows", "nonlinear"):
                hit = np.flatnonzero(cm.index == row)
                if hit.size:
                    return f"{name}[{int(hit[0])}]" if cm.index.size > 1 else name
        return f"row {row}"

    def contradictions(self) -> list[str]:
        """Descriptions of the entries whose lower side exceeds their upper side (``lb > ub`` or ``l > u``)."""
        out = []
        lb, ub = self.lb, self.ub  # type: ignore[attr-defined]
        for i in np.flatnonzero(lb > ub)[:5]:
            out.append(f"{self.entry_name(i)}: lower bound {lb[i]:.6g} > upper bound {ub[i]:.6g}")
        lo, hi = self.row_bounds()  # type: ignore[attr-defined]
        for i in np.flatnonzero(lo > hi)[:5]:
            out.append(f"{self.row_name(i)}: lower side {lo[i]:.6g} > upper side {hi[i]:.6g}")
        return out


def check_numbers(fields: dict[str, Any]) -> None:
    """Refuse non-finite numbers of a QP record, naming the first: ``P``, ``C`` (sparse), ``q``, ``r``, the sides.

    Only the fields present are checked (the replay checks the numbers it recomputed).  A side may be
    infinite away from its feasible direction (``l = -inf``, ``u = +inf``), never NaN.

    Raises
    ------
    InputError
    """
    for name in ("P", "C"):
        if name in fields and not np.all(np.isfinite(fields[name].data)):
            raise InputError(f"`{name}` has non-finite entries")
    if not (np.all(np.isfinite(fields["q"])) and np.isfinite(fields["r"])):
        raise InputError("`q` and `r` must be finite (a constant of the objective may have overflowed)")
    for name, bad, what in (("l", np.inf, "+inf"), ("u", -np.inf, "-inf"), ("lb", np.inf, "+inf"),
                            ("ub", -np.inf, "-inf")):
        v = fields.get(name)
        if v is not None and np.isnan(v).any():
            raise InputError(f"`{name}[{int(np.flatnonzero(np.isnan(v))[0])}]` is NaN")
        if v is not None and (v == bad).any():
            raise InputError(f"`{name}[{int(np.flatnonzero(v == bad)[0])}]` is {what}: no point satisfies it")


@dataclass(frozen=True, kw_only=True)
class QuadraticProgram(_Named):
    """A QP in the standard form of the module docstring.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (n, n)
    q : ndarray, shape (n,)
    r : float
        Constant of the objective.
    C : scipy.sparse.csc_matrix, shape (m, n)
    l, u : ndarray, shape (m,)
    lb, ub : ndarray, shape (n,)
    variables : dict[str, ndarray]
        For each variable block, the positions of its entries in ``x`` (in the variable's shape).
    constraints : dict[str, ConstraintMap]
        For each named constraint, where it landed.
    structure : dict or None
        Stage structure (``N``, ``nx``, ``nu``, ``ng``) for structure-exploiting solvers.
    convexity : {"check", "trust"}
        ``"check"`` (the default for a record built by hand) verifies that ``P`` is symmetric and
        positive semidefinite, and refuses ``lb > ub`` or ``l > u``; ``"trust"`` skips both, as the
        modelling DSL does (it verified each term, and a contradiction of two of its constraints is
        reported ``infeasible`` by the solver layer, naming the entries).

    The record holds read-only arrays: a program is a value, safe to cache and to share.  A writeable
    input is copied before it is frozen (the caller's arrays are never changed); a read-only one is shared.

    Raises
    ------
    DimensionError
        Shapes that do not match, ``n = 0``, or positions in ``variables``/``constraints`` outside ``x`` or the rows.
    InputError
        Non-finite or non-numeric data, an impossible infinite side, ``lb > ub`` or ``l > u`` (``"check"``),
        a non-symmetric or indefinite ``P`` (``"check"``).
    """

    P: sp.csc_matrix
    q: np.ndarray
    r: float = 0.0
    C: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    structure: dict[str, Any] | None = None
    convexity: str = "check"

    is_nonlinear = False

    def __post_init__(self) -> None:
        n = self.q.shape[0] if isinstance(self.q, np.ndarray) and self.q.ndim == 1 else -1
        if n < 0:
            raise DimensionError(f"`q` must be a vector; got {type(self.q).__name__}")
        m = self.l.shape[0] if isinstance(self.l, np.ndarray) and self.l.ndim == 1 else -1
        for name, want in (("P", (n, n)), ("C", (m, n))):
            M = getattr(self, name)
            if not sp.issparse(M) or M.shape != want:
                raise DimensionError(f"`{name}` must be a sparse {want} matrix; got {getattr(M, 'shape', type(M))}")
        for name, size in (("u", m), ("lb", n), ("ub", n)):
            v = getattr(self, name)
            if not isinstance(v, np.ndarray) or v.shape != (size,):
                raise DimensionError(f"`{name}` must have shape ({size},); got {getattr(v, 'shape', None)}")
        for name in ("q", "l", "u", "lb", "ub", "P", "C"):
            data = getattr(self, name)
            data = data.data if sp.issparse(data) else data
            if data.dtype.kind not in "fiu":
                raise InputError(f"`{name}` must be real numeric data; got dtype {data.dtype}")
        check_numbers(self.__dict__)
        if self.convexity not in ("check", "trust"):
            raise InputError(f"`convexity` must be 'check' or 'trust'; got {self.convexity!r}")
        self._check_layout(n, m)
        if self.convexity == "check":
            from ._validation import require_psd

            scale = float(np.max(np.abs(self.P.data), initial=0.0))
            asym = float(abs(self.P - self.P.T).max()) if self.P.nnz else 0.0
            if asym > SYMMETRY_RTOL * max(scale, 1e-300):
                raise InputError(f"`P` must be symmetric (both triangles stored); max |P - P'| = {asym:.3g}")
            require_psd(self.P, "`P`")
        # freeze a float64 copy of what could still change (the caller's own arrays stay writeable); an array that
        # is read-only all the way down its bases is shared (the DSL hands its own arrays over so)
        for name in ("q", "l", "u", "lb", "ub"):
            v = getattr(self, name)
            if not immutable(v) or v.dtype != np.float64:
                v = v.astype(np.float64)  # a fresh copy
                v.setflags(write=False)
                object.__setattr__(self, name, v)
        for name in ("P", "C"):
            M = getattr(self, name)
            if M.dtype != np.float64 or not all(immutable(getattr(M, part)) for part in ("data", "indices", "indptr")):
                M = M.astype(np.float64)  # a fresh copy (indices and indptr too), frozen down to its buffers
                for part in ("data", "indices", "indptr"):
                    freeze(getattr(M, part))
                object.__setattr__(self, name, M)

    def _check_layout(self, n: int, m: int) -> None:
        """Refuse ``n = 0``, positions outside ``x`` or the rows, and (hand-built records) sides in the wrong order."""
        if n == 0:
            raise DimensionError("`q` must have at least one entry (a program needs a variable); got shape (0,)")
        for vname, pos in self.variables.items():
            pos = np.asarray(pos)
            if pos.size and (pos.dtype.kind not in "iu" or pos.min() < 0 or pos.max() >= n):
                raise DimensionError(f"`variables[{vname!r}]` must hold integer positions in [0, {n}); "
                                     f"got {pos.dtype} values in [{pos.min()}, {pos.max()}]")
        for cname, cm in self.constraints.items():
            size = m if cm.kind == "rows" else n
            if cm.index.size and (cm.index.min() < 0 or cm.index.max() >= size):
                raise DimensionError(f"`constraints[{cname!r}].index` must lie in [0, {size}); "
                                     f"got values in [{cm.index.min()}, {cm.index.max()}]")
        if self.convexity == "trust":  # the DSL's records: contradictory sides are reported infeasible by name
            return
        for lo_name, hi_name in (("lb", "ub"), ("l", "u")):
            lo, hi = getattr(self, lo_name), getattr(self, hi_name)
            bad = np.flatnonzero(lo > hi)
            if bad.size:
                i = int(bad[0])
                raise InputError(f"`{lo_name}` must not exceed `{hi_name}`: {lo_name}[{i}] = {lo[i]:.6g} > "
                                 f"{hi_name}[{i}] = {hi[i]:.6g} ({bad.size} such entr{'y' if bad.size == 1 else 'ies'})")

    @property
    def n(self) -> int:
        """Number of scalar decision variables."""
        return int(self.q.size)

    @property
    def m(self) -> int:
        """Number of general constraint rows."""
        return int(self.l.size)

    def row_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The two sides ``(l, u)`` of the rows."""
        return self.l, self.u

    @property
    def has_inequalities(self) -> bool:
        """True if some row or bound is an inequality."""
        eq = self.l == self.u
        return bool((~eq).any() or np.isfinite(self.lb).any() or np.isfinite(self.ub).any())

    def objective(self, x: np.ndarray) -> float:
        """The objective ``1/2 x'Px + q'x + r`` at ``x`` (the user's expression, constants included)."""
        x = np.asarray(x, dtype=np.float64)
        return 0.5 * vdot(x, self.P @ x) + vdot(self.q, x) + self.r

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """The objective's gradient ``P x + q``."""
        return np.asarray(self.P @ x + self.q, dtype=np.float64)

    def bounded_columns(self) -> np.ndarray:
        """Columns with a finite lower or upper bound."""
        return np.flatnonzero(np.isfinite(self.lb) | np.isfinite(self.ub))

    def row_split(self) -> dict[str, np.ndarray]:
        """Row indices of ``C`` that are equalities, finite upper sides and finite lower sides."""
        eq = self.l == self.u
        return {
            "eq": np.flatnonzero(eq),
            "upper": np.flatnonzero(~eq & np.isfinite(self.u)),
            "lower": np.flatnonzero(~eq & np.isfinite(self.l)),
        }


@dataclass(frozen=True, kw_only=True)
class NonlinearProgram(_Named):
    """An NLP in the form of the module docstring (solved by CasADi's ``nlpsol`` plugins).

    Attributes
    ----------
    f : casadi.Function
        ``x -> objective`` (scalar, constants included).
    g : casadi.Function
        ``x -> constraint values``: the affine rows first (``m_affine`` of them), then the nonlinear ones.
    lbg, ubg : ndarray, shape (len(g),)
    lb, ub : ndarray, shape (n,)
    m_affine : int
        Number of affine rows at the top of ``g`` (their multipliers are ``Solution.y``).
    x0 : ndarray or None
        Default starting point.
    variables, constraints : see :class:`QuadraticProgram`.
    """

    f: Any
    g: Any
    lbg: np.ndarray
    ubg: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    m_affine: int = 0
    x0: np.ndarray | None = None
    structure: dict[str, Any] | None = None

    is_nonlinear = True
    has_inequalities = True

    @property
    def n(self) -> int:
        """Number of scalar decision variables."""
        return int(self.lb.size)

    @property
    def m(self) -> int:
        """Number of affine constraint rows."""
        return int(self.m_affine)

    def row_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The two sides ``(lbg, ubg)`` of the rows of ``g``."""
        return self.lbg, self.ubg

    def objective(self, x: np.ndarray) -> float:
        """The objective ``f(x)``."""
        return float(self.f(x))
