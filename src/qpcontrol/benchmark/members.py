r"""One member of the control-QP test set: a program, its reference solution and where it came from.

The reference comes from the family's closed form (a Riccati rollout, an IK law, a planted KKT
point) or, where limits are active, from the certified active-set solve of
:mod:`qpcontrol.problem_files.active_set` (the KKT conditions verified in exact-arithmetic
spirit: stationarity, primal and dual feasibility below :data:`~qpcontrol.tolerances.EXACT`).
Every optimal member is also certified independently of its closed form; a member whose two
references differ by more than ``C_FACTOR * EXACT`` is refused when the set is built.

Errors against the reference (the metrics qpbenchmark lacks) are scaled like ``qpcontrol check``:

.. math::
    e_x = \frac{\|x_R - x^*_R\|_\infty}{\max(1, \|x^*_R\|_\infty)}, \qquad
    e_f = \frac{|f - f^*|}{\max(1, |f^*|)},

over the entries :math:`R` the reference fixes (none where the minimiser is not unique: then
only :math:`e_f` is defined).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..check import C_FACTOR
from ..tolerances import EXACT

__all__ = ["Member", "Planned", "from_case", "infeasible_or_raise", "x_error", "f_error", "ReferenceMismatch"]

class ReferenceMismatch(ValueError):
    """A member's closed form and its certified active-set solve disagree (a defect of the family)."""


@dataclass(frozen=True)
class Member:
    r"""A test-set member.

    Attributes
    ----------
    name : str
        Stable, unique, ``family/parameters`` (a file name in qpbenchmark's reports).
    program : QuadraticProgram
    expected : str
        ``optimal``, ``infeasible`` or ``unbounded``.
    x_ref : ndarray or None
        The reference point over ``mask`` (None: not unique, or not optimal).
    mask : ndarray of int or None
        Entries of the flat ``x`` the reference fixes.
    f_ref : float or None
        The reference objective :math:`\tfrac12 x^\top P x + q^\top x + r`.
    reference : str
        How the reference was obtained ("closed form: ...", "certified active set").
    provenance : dict
        ``family``, ``parameters``, ``seed``, ``equations`` and the certificate's residual.
    """

    name: str
    program: Any
    expected: str
    x_ref: np.ndarray | None
    mask: np.ndarray | None
    f_ref: float | None
    reference: str
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def path(self) -> str:
        """The member's name (the executors group tasks by ``spec.path``)."""
        return self.name


@dataclass(frozen=True)
class Planned:
    """A member before it is built: its name, family and parameters (cheap to list), and how to build it.

    ``make()`` does the work (the program, its closed form, the certificate) and returns the
    :class:`Member` of that name; it raises rather than return nothing, so the planned count is
    the built count.
    """

    name: str
    family: str
    parameters: dict[str, Any]
    make: Callable[[], Member]


def x_error(member: Member, x: np.ndarray | None) -> float:
    """:math:`e_x` of the module docstring (NaN without a point or a unique reference)."""
    if x is None or member.x_ref is None or member.mask is None:
        return float("nan")
    ref = member.x_ref
    d = float(np.max(np.abs(np.asarray(x, dtype=float)[member.mask] - ref), initial=0.0))
    return d / max(1.0, float(np.max(np.abs(ref), initial=0.0)))


def f_error(member: Member, f: float | None) -> float:
    """:math:`e_f` of the module docstring (NaN without an objective or a reference)."""
    if f is None or member.f_ref is None or not np.isfinite(f):
        return float("nan")
    return abs(float(f) - member.f_ref) / max(1.0, abs(member.f_ref))


def from_case(name: str, case: Any, expected: str, provenance: dict[str, Any], *, certify: bool = True) -> Member:
    """The member of a built problem-file case (``Case`` of :mod:`qpcontrol.problem_files.kinds`).

    Where the case has a closed-form reference it is kept and cross-checked by the certified
    active-set solve; where it has none (active limits, the solvers' median) the certified solve
    is the reference.

    Raises
    ------
    ReferenceMismatch
        If the closed form and the certificate disagree.
    CertificationFailed
        If no reference can be certified for an optimal member without a closed form.
    """
    from ..problem_files.active_set import certified_solve

    prog = case.program
    if expected != "optimal":
        return Member(name, prog, expected, None, None, None, f"by construction: {expected}", dict(provenance))
    mask_parts, ref_parts = [], []
    for var, value in case.reference.items():
        mask_parts.append(np.asarray(prog.variables[var]).ravel())
        ref_parts.append(np.asarray(value, dtype=float).ravel())
    prov = dict(provenance)
    closed = bool(ref_parts) or case.objective is not None
    cert = certified_solve(prog) if (certify or not closed) else None
    if cert is not None:
        prov["certificate_residual"] = cert.residual
        prov["active_limits"] = len(cert.active)
    if closed:
        mask = np.concatenate(mask_parts) if mask_parts else None
        x_ref = np.concatenate(ref_parts) if ref_parts else None
        f_ref = None if case.objective is None else float(case.objective)
        if cert is not None:
            _agree(name, cert, mask, x_ref, f_ref)
        return Member(name, prog, expected, x_ref, mask, f_ref, f"closed form: {case.closed_form}", prov)
    assert cert is not None
    mask = np.arange(prog.n) if cert.unique else None
    return Member(name, prog, expected, cert.x.copy() if cert.unique else None, mask, float(cert.objective),
                  "certified active set" + ("" if cert.unique else " (objective only: the minimiser is not unique)"),
                  prov)


def _agree(name: str, cert: Any, mask: np.ndarray | None, x_ref: np.ndarray | None, f_ref: float | None) -> None:
    bound = C_FACTOR * EXACT.rtol
    if f_ref is not None:
        e = abs(cert.objective - f_ref) / max(1.0, abs(f_ref))
        if e > bound:
            raise ReferenceMismatch(f"{name}: closed-form objective {f_ref!r} and certified {cert.objective!r} differ "
                                    f"by {e:.3g} (scaled)")
    if x_ref is not None and mask is not None and cert.unique:
        e = float(np.max(np.abs(cert.x[mask] - x_ref), initial=0.0)) / max(1.0, float(np.max(np.abs(x_ref))))
        if e > bound:
            raise ReferenceMismatch(f"{name}: closed-form point and certified point differ by {e:.3g} (scaled)")


def infeasible_or_raise(name: str, prog: Any, provenance: dict[str, Any], why: Exception) -> Member:
    """A member whose certification failed: ``infeasible`` if the LP feasibility check proves it.

    Raises
    ------
    Exception
        ``why`` itself if the LP does not prove infeasibility (a defect of the family: a member
        is never silently left out).
    """
    from ..solvers.classify import is_feasible

    if is_feasible(prog) is False:
        return Member(name, prog, "infeasible", None, None, None,
                      "LP feasibility check: no point satisfies the constraints", dict(provenance))
    raise why
