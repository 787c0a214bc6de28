r"""A solver's own certificate of infeasibility or unboundedness, checked by us (a few sparse products, any size).

For the program ``l <= C x <= u``, ``lb <= x <= ub`` of :mod:`qpcontrol.program`:

* **infeasible** (Farkas): a row vector ``y`` with its bound part :math:`z = -C^\top y` (so that
  :math:`C^\top y + z = 0` holds by construction where the bound it needs is finite) and the support value

  .. math::
      σ(y, z) = \sum_i (u_i y_i^+ + l_i y_i^-) + \sum_j (ub_j z_j^+ + lb_j z_j^-) < 0

  (:math:`y^+ = \max(y, 0)`, :math:`y^- = \min(y, 0)`).  Any feasible ``x`` gives
  :math:`y^\top C x + z^\top x \le σ`, while the left side is :math:`r^\top x` with the residual ``r`` of the
  coordinates whose needed bound is infinite: with ``r = 0`` no feasible ``x`` exists, and with a small
  ``r`` none within :math:`\|x\|_\infty < |σ| / \|r\|_1`.  A sign a side cannot carry (``y_i > 0`` with
  ``u_i = +\infty``) is dropped first, which only makes the check stricter.
* **unbounded**: a ray ``d`` that :func:`qpcontrol.solvers.classify.is_ray` accepts, together with a
  feasible point (a ray alone proves only that the dual is infeasible): the backend's ``x`` or the origin,
  clipped into the bounds (:func:`feasible_point`), or else the caller's LP.

Where the vectors come from does not matter to the proof, so every candidate a backend leaves is tried, in
both signs: OSQP's ``prim_inf_cert`` (its rows ``[C; E]``, of which the first ``m`` are ``C``'s) and
``dual_inf_cert`` in ``extras["certificate"]``, and the row multipliers ``y`` (Clarabel, PIQP, DAQP through
CasADi give their Farkas vector there) or the point ``x`` (Clarabel, PIQP, SCS, qpOASES give their ray
there) otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..program import QuadraticProgram
from ..tolerances import CERTIFICATE_RTOL
from .base import RawResult
from .classify import data_scale, is_ray

__all__ = ["Farkas", "farkas", "infeasibility_certificate", "ray_certificate", "feasible_point"]


@dataclass(frozen=True)
class Farkas:
    r"""A verified Farkas certificate: the support value ``sigma < 0``, the residual's 1-norm ``r1``, its source.

    Attributes
    ----------
    sigma : float
        :math:`σ(y, z)` of the module docstring.
    r1 : float
        :math:`\|r\|_1`, the part of :math:`C^\top y` no finite bound carries.
    source : str
        Which of the backend's vectors it is, in words (for the message).
    """

    sigma: float
    r1: float
    source: str

    @property
    def radius(self) -> float:
        r"""No feasible point lies within :math:`\|x\|_\infty < |σ| / \|r\|_1` (``inf``: none at all)."""
        return np.inf if self.r1 == 0.0 else -self.sigma / self.r1


def _support(y: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """``sum(hi y+ + lo y-)`` over the entries where ``y`` is non-zero (their sides are finite)."""
    pos, neg = y > 0, y < 0
    return float(hi[pos] @ y[pos] + lo[neg] @ y[neg])


#: iterations of LSQR that refine a backend's Farkas vector (each: one product with ``C`` and one with ``C'``)
REFINE_ITERATIONS = 50


def _parts(prog: QuadraticProgram, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``y`` with the signs its sides cannot carry dropped, the bound part ``z`` and the residual ``r``."""
    y = np.where((y > 0) & ~np.isfinite(prog.u) | (y < 0) & ~np.isfinite(prog.l), 0.0, y)
    z = -(prog.C.T @ y)
    carried = (z > 0) & np.isfinite(prog.ub) | (z < 0) & np.isfinite(prog.lb)
    return y, np.where(carried, z, 0.0), np.where(carried, 0.0, -z)  # r = C'y + z


def _refined(prog: QuadraticProgram, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``y + δ``, ``δ`` on the support of ``y`` the least-squares solution of ``C_{S F}^T δ = -r_F`` by LSQR.

    ``F``: the columns whose residual no finite bound carries.  A backend's certificate holds only to its own
    tolerance (OSQP's on ``x_1 + x_2 >= 1``, ``<= 0``: ``C'y`` = 7e-7); the check is of the refined vector.
    """
    from scipy.sparse.linalg import lsqr

    S, F = np.flatnonzero(y), np.flatnonzero(r)
    if S.size == 0 or F.size == 0:
        return y
    block = prog.C.tocsc()[:, F].tocsr()[S].T  # (|F|, |S|)
    delta = lsqr(block, -r[F], atol=0.0, btol=0.0, conlim=0.0, iter_lim=REFINE_ITERATIONS)[0]
    out = y.copy()
    out[S] += delta
    return out


def farkas(prog: QuadraticProgram, y: np.ndarray, source: str = "") -> Farkas | None:
    r"""The certificate ``y`` (one entry per row of ``C``) if it, or its refinement, proves ``prog`` infeasible.

    Accepted if :math:`σ < -τ \|y\|_\infty s`, ``s`` the largest finite side or bound (at least 1), and each
    residual entry is below a relative ``τ`` of the terms that make it, :math:`|r_j| \le τ (|C|^\top |y|)_j`
    (``τ`` = :data:`~qpcontrol.tolerances.CERTIFICATE_RTOL`, ``|·|`` entrywise): ``y`` is then exact for a
    ``C + ΔC`` with :math:`|ΔC| \le τ |C|`.  Rows ``(1, 0)``, ``(1, 1e-12)`` with sides ``0`` and ``1``
    are feasible (at ``x_2 = 1e12``), and their ``y = (1, -1)`` fails: its residual ``1e-12`` is the whole
    of its only term.  A ``y`` that fails is refined once (:func:`_refined`) and checked again.
    """
    y = np.asarray(y, dtype=np.float64)
    if y.shape != (prog.m,) or not np.isfinite(y).all():
        return None
    y, z, r = _parts(prog, y)
    found = _proof(prog, y, z, r, source)
    if found is None and r.any():
        y, z, r = _parts(prog, _refined(prog, y, r))
        found = _proof(prog, y, z, r, source + " (refined by least squares)")
    return found


def _proof(prog: QuadraticProgram, y: np.ndarray, z: np.ndarray, r: np.ndarray, source: str) -> Farkas | None:
    yn = float(np.max(np.abs(y), initial=0.0))
    if yn == 0.0 or not np.isfinite(y).all():
        return None
    sigma = _support(y, prog.l, prog.u) + _support(z, prog.lb, prog.ub)
    scale = data_scale(prog.l, prog.u, prog.lb, prog.ub)
    terms = abs(prog.C).T @ np.abs(y)
    if sigma < -CERTIFICATE_RTOL * yn * scale and bool(np.all(np.abs(r) <= CERTIFICATE_RTOL * terms)):
        return Farkas(sigma=sigma, r1=float(np.sum(np.abs(r))), source=source)
    return None


def _candidates(raw: RawResult, claim: str, length: int, name: str) -> list[tuple[str, np.ndarray]]:
    """The backend's vectors that may be a certificate of ``claim``: OSQP's (when it made that claim), then ``name``."""
    out = []
    cert = raw.extras.get("certificate")
    if raw.status == claim and cert is not None and np.ndim(cert) == 1 and len(cert) >= length:
        out.append(("the solver's certificate", np.asarray(cert, dtype=np.float64)[:length]))
    v = getattr(raw, name)
    if v is not None and np.ndim(v) == 1 and len(v) == length:
        out.append((f"the solver's {name}", np.asarray(v, dtype=np.float64)))
    return out


def infeasibility_certificate(prog: QuadraticProgram, raw: RawResult) -> Farkas | None:
    """The first of the backend's vectors (module docstring), in either sign, that :func:`farkas` accepts."""
    if prog.m == 0:
        return None
    for source, y in _candidates(raw, "infeasible", prog.m, "y"):
        for sign in (1.0, -1.0):
            found = farkas(prog, sign * y, source)
            if found is not None:
                return found
    return None


def ray_certificate(prog: QuadraticProgram, raw: RawResult) -> str | None:
    r"""Where the backend's ray came from if one of its vectors, in either sign, passes ``is_ray``; else ``None``.

    Each vector is also tried with its entries on the columns ``P`` touches set to zero: a backend's ray often
    has a round-off part there (OSQP's: 2e-7), and ``is_ray`` refuses any curvature above round-off of its own
    terms, while on that vector :math:`d^\top P d = 0` exactly.
    """
    touched = np.diff(sp.csc_matrix(prog.P).indptr) > 0
    for source, d in _candidates(raw, "unbounded", prog.n, "x"):
        for v in (d, np.where(touched, 0.0, d)):
            for sign in (1.0, -1.0):
                if is_ray(prog, sign * v):
                    return source
    return None


def _is_feasible_point(prog: QuadraticProgram, x: np.ndarray) -> bool:
    """``l <= C x <= u`` with each side missed by at most a relative ``τ`` of its terms, :math:`|C| |x| + |l_i|`."""
    if x.shape != (prog.n,) or not np.isfinite(x).all():
        return False
    Cx = prog.C @ x
    terms = abs(prog.C) @ np.abs(x)
    with np.errstate(invalid="ignore"):
        low = np.isfinite(prog.l) & (Cx < prog.l - CERTIFICATE_RTOL * (terms + np.abs(prog.l)))
        high = np.isfinite(prog.u) & (Cx > prog.u + CERTIFICATE_RTOL * (terms + np.abs(prog.u)))
    return not (low.any() or high.any())


def feasible_point(prog: QuadraticProgram, raw: RawResult) -> str | None:
    """Which of the backend's point ``x`` and the origin, each clipped into the bounds, satisfies the rows.

    A cheap feasibility proof that needs no LP (a ray proves unboundedness only beside a feasible point); the
    rows are held to the relative ``τ`` = :data:`~qpcontrol.tolerances.CERTIFICATE_RTOL` of their terms.
    """
    tries = [("the solver's x", raw.x)] if raw.x is not None and np.ndim(raw.x) == 1 else []
    for source, x in tries + [("the origin", np.zeros(prog.n))]:
        x = np.clip(np.asarray(x, dtype=np.float64), prog.lb, prog.ub)
        if _is_feasible_point(prog, x):
            return f"{source} clipped into the bounds"
    return None
