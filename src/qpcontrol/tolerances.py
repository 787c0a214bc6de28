"""Every numerical tolerance of qpcontrol, stated once.

Tests and the solver layer import these values; nothing else writes a bare
tolerance.  The tiers follow the acceptance rules of the project's
RELIABILITY notes:

* ``HIGH`` (1e-9): interior-point and active-set solvers and closed forms;
* ``MID`` (1e-6): first-order (ADMM) solvers such as OSQP, polished;
* ``LOW`` (1e-3): "still runs" checks only, never correctness claims.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "Tolerance",
    "ROUNDOFF",
    "EXACT",
    "HIGH",
    "MID",
    "LOW",
    "SOLVER_EPS",
    "SYMMETRY_RTOL",
    "PSD_RTOL",
    "ACCEPT_RTOL",
    "CERTIFICATE_RTOL",
    "STABLE_FACTOR",
    "RANK_RTOL",
    "STABILITY_MARGIN",
    "KINEMATICS",
    "tier",
    "TIER_NAMES",
]


@dataclass(frozen=True)
class Tolerance:
    """A relative/absolute tolerance pair, ``|a - b| <= atol + rtol * |b|``."""

    rtol: float
    atol: float
    name: str = ""


#: the same arithmetic in another order (an expression evaluated two ways, a product re-associated).
ROUNDOFF = Tolerance(rtol=1e-14, atol=1e-14, name="roundoff")
#: closed form against dense linear algebra (KKT solve, Cholesky): round-off only.
EXACT = Tolerance(rtol=1e-10, atol=1e-10, name="exact")
#: interior-point / active-set solvers asked for 1e-9 and their closed forms.
HIGH = Tolerance(rtol=1e-7, atol=1e-7, name="high")
#: first-order (ADMM) solvers with polishing, asked for 1e-9.
MID = Tolerance(rtol=1e-5, atol=1e-5, name="mid")
#: smoke checks only.
LOW = Tolerance(rtol=1e-3, atol=1e-3, name="low")

_TIERS = {t.name: t for t in (ROUNDOFF, EXACT, HIGH, MID, LOW)}
#: the names :func:`tier` accepts, tightest first.
TIER_NAMES = tuple(_TIERS)

#: the stopping tolerance every backend is asked for, where it takes one.
SOLVER_EPS = 1e-9

#: a matrix is symmetric if ``||M - M^T||_inf <= SYMMETRY_RTOL * max(1, ||M||_inf)``;
#: below that it is symmetrised (round-off from products such as J^T W J).
SYMMETRY_RTOL = 1e-10

#: a symmetric matrix is PSD if ``lambda_min >= -PSD_RTOL * max(1, ||M||_2)``,
#: so that PSD matrices with round-off (CVXQP1_S: -7.9e-14) are accepted.
PSD_RTOL = 1e-9

#: a solver's "optimal" is accepted only if our scaled residuals (see
#: :mod:`qpcontrol.qp.solution`) are below this; otherwise the status becomes
#: ``inaccurate``.
ACCEPT_RTOL = 1e-5

#: a certificate of infeasibility or unboundedness (a Farkas vector, a ray; ours or a solver's) proves its
#: claim only by a margin above this fraction of the data's own scale: below it is round-off, not a proof
#: (:mod:`qpcontrol.solvers.classify`, :mod:`qpcontrol.solvers.certificates`).
CERTIFICATE_RTOL = 1e-7

#: a backward-stable closed form (a QR or SVD of the whitened stack, seed section 3) is within
#: ``STABLE_FACTOR * cond * eps`` of the exact minimiser of its stored data, ``cond`` the problem's
#: condition number (for least squares Wedin's, ``kappa (1 + kappa ||r|| / (||A|| ||x||))`` of the
#: whitened stack, plus the conditions of the whitening factors).  The graded tests
#: (``tests/laws/test_graded_conditioning.py``, exact rational references) measure at most ~1;
#: the normal equations exceed this by up to the condition number itself.
STABLE_FACTOR = 16.0

#: rank tests (the PBH stabilisability/detectability tests of the DARE): a matrix is
#: rank deficient if ``sigma_min <= RANK_RTOL * max(1, sigma_max)``; above eigenvalue round-off
#: (about sqrt(eps) for a double eigenvalue such as a double integrator's).
RANK_RTOL = 1e-8

#: an eigenvalue is on or outside the unit circle if ``|lambda| >= 1 - STABILITY_MARGIN``; a
#: closed loop is stable only if its spectral radius is below ``1 - STABILITY_MARGIN``.
STABILITY_MARGIN = 1e-8

#: a robot model's kinematics (fk, pose, J, Jdot qd) against another library's (Pinocchio), relative to the
#: output's scale; its dynamics (M, the bias) are held to ``EXACT`` (issue 22's targets). Not a tier.
KINEMATICS = Tolerance(rtol=1e-12, atol=1e-12, name="kinematics")


def tier(name: str) -> Tolerance:
    """Return the tolerance tier called ``name`` (``roundoff``, ``exact``, ``high``, ``mid``, ``low``).

    Raises
    ------
    UnknownNameError
        If ``name`` is not a tier; the message lists the tiers (an :class:`~qpcontrol.exceptions.InputError`
        and a ``KeyError``).
    """
    from .exceptions import UnknownNameError

    try:
        return _TIERS[name]
    except KeyError:
        raise UnknownNameError(f"unknown tolerance tier {name!r}; expected one of {sorted(_TIERS)}") from None
