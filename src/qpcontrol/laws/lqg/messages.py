r"""LQG as message passing (seed section 2.2, eqs. 28-44), with the convention made explicit.

**Convention.** The notes' likelihoods :math:`P(z_t=1|x_t) = \mathcal N[x_t|r_t, R_t]` (29)
and :math:`P(u_t) = \mathcal N(u_t|0, H_t^{-1})` (30) correspond to
:math:`P(z_t=1|x_t,u_t) \propto \exp\{-\tfrac12 c_t(x_t,u_t)\}`, not to
:math:`\exp\{-c_t\}` as (28) says (errata E7).  With that factor of two, the
control-integrated transition (32) is
:math:`\mathcal N(x_{t+1}|A_t x_t + a_t, \Sigma_t)`, :math:`\Sigma_t = Q_t + B_t H_t^{-1} B_t^\top`.

**Forms used here** (no inverse of ``S``, ``V̄``, ``A`` or :math:`\Sigma` is needed):

* forward (33), moment form, from a known :math:`x_0` (:math:`S_0 = 0`):
  :math:`s_{t+1} = a_t + A_t (I + S_t R_t)^{-1}(s_t + S_t r_t)`,
  :math:`S_{t+1} = \Sigma_t + A_t (I + S_t R_t)^{-1} S_t A_t^\top`;
* backward, canonical with the task message absorbed (36)-(37), (41)-(42):
  :math:`\bar V_T = R_T`, :math:`\bar v_T = r_T`,
  :math:`\bar V_t = R_t + A_t^\top (I + \bar V_{t+1}\Sigma_t)^{-1} \bar V_{t+1} A_t`,
  :math:`\bar v_t = r_t + A_t^\top (I + \bar V_{t+1}\Sigma_t)^{-1} (\bar v_{t+1} - \bar V_{t+1} a_t)`.
  This equals (41)-(42), whose gain :math:`K` needs :math:`\Sigma_t` invertible;
* backward, moment form (34): needs every :math:`A_t` and :math:`\bar V_{t+1}` invertible;
* posterior :math:`p(x_t) \propto \mathcal N(x_t|s_t,S_t)\,\mathcal N[x_t|\bar v_t, \bar V_t]`:
  mean :math:`(I + S_t \bar V_t)^{-1}(s_t + S_t \bar v_t)`, covariance :math:`(I + S_t\bar V_t)^{-1} S_t`.

**Relation to Riccati** (tested): :math:`\bar V_t, \bar v_t` are the Riccati
:math:`V_t, v_t` of the LQ problem whose control authority is
:math:`\Sigma_t = B_t H_t^{-1} B_t^\top + Q_t`, i.e. controls :math:`[B_t\; L_t]`
with cost :math:`\operatorname{diag}(H_t, I)`, :math:`L_t L_t^\top = Q_t`: the
noise acts as extra, free-to-use control.  With :math:`Q = 0` they are
exactly the Riccati potentials and the posterior mean is the optimal
trajectory; with :math:`Q > 0` they differ from the LQG ones, which do not
depend on ``Q`` at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_vector
from ...exceptions import InputError
from .problem import LQProblem, as_problem

__all__ = [
    "transition_covariance", "forward_messages", "backward_messages", "state_posterior",
    "ForwardMessages", "BackwardMessages", "StatePosterior",
]

F64 = NDArray[np.float64]


def _sym(M: F64) -> F64:
    return 0.5 * M + 0.5 * np.swapaxes(M, -1, -2)  # symmetrised without overflow


def _finite(what: str, **arrays: F64 | None) -> None:
    """Raise if a message overflowed (data near the float range): a message with inf or NaN is no answer."""
    for name, a in arrays.items():
        if a is not None and not np.isfinite(a).all():
            t = int(np.argwhere(~np.isfinite(a))[0][0])
            raise InputError(f"the {what} overflow at stage {t} (`{name}[{t}]` is not finite): the problem's data "
                             "are too large for float64 arithmetic; rescale them")


def transition_covariance(problem: LQProblem) -> F64:
    r"""Eq. (32): :math:`\Sigma_t = Q_t + B_t H_t^{-1} B_t^\top`, shape (T, n, n).

    Raises
    ------
    InputError
        If ``problem`` is not an :class:`LQProblem`.
    """
    as_problem(problem, "transition_covariance")
    with np.errstate(over="ignore", invalid="ignore"):
        HinvBt = np.linalg.solve(problem.H, np.swapaxes(problem.B, 1, 2))  # (T, m, n)
        Sig = _sym(problem.Q + problem.B @ HinvBt)
    _finite("transition covariances (32)", Sigma=Sig)
    return Sig


@dataclass(frozen=True)
class ForwardMessages:
    r"""Eq. (33): :math:`\mu_{x_{t-1}\to x_t} = \mathcal N(x_t|s_t, S_t)`; ``s`` (T+1, n), ``S`` (T+1, n, n), ``S[0] = 0``."""

    s: F64
    S: F64


@dataclass(frozen=True)
class BackwardMessages:
    r"""Canonical backward potentials with the task absorbed, :math:`\bar V_t, \bar v_t` (36)-(37), (41)-(42).

    ``Vbar`` (T+1, n, n), ``vbar`` (T+1, n).  In moment form (34), ``mean``
    (T, n) and ``cov`` (T, n, n) hold :math:`\mu_{x_{t+1}\to x_t} = \mathcal N(x_t|v_t, V_t)`
    for ``t < T`` (``None`` unless requested).
    """

    Vbar: F64
    vbar: F64
    mean: F64 | None = None
    cov: F64 | None = None


@dataclass(frozen=True)
class StatePosterior:
    """Posterior over each ``x_t`` given ``x_0`` and all task observations: ``mean`` (T+1, n), ``cov`` (T+1, n, n)."""

    mean: F64
    cov: F64


def forward_messages(problem: LQProblem, x0: ArrayLike) -> ForwardMessages:
    """Forward messages (33) from a known initial state, in the inverse-free form of the module docstring.

    Raises
    ------
    InputError, DimensionError
        If ``problem`` is not an :class:`LQProblem` or ``x0`` does not have ``n`` entries.
    """
    as_problem(problem, "forward_messages")
    x0 = as_vector(x0, "x0", problem.n)
    T, n = problem.T, problem.n
    Sig = transition_covariance(problem)
    s, S = np.empty((T + 1, n)), np.zeros((T + 1, n, n))
    s[0] = x0
    eye = np.eye(n)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is named below
        for t in range(T):
            G = np.linalg.solve(eye + S[t] @ problem.R[t], np.column_stack([s[t] + S[t] @ problem.r[t], S[t]]))
            A = problem.A[t]
            s[t + 1] = problem.a[t] + A @ G[:, 0]
            S[t + 1] = _sym(Sig[t] + A @ G[:, 1:] @ A.T)
    _finite("forward messages (33)", s=s, S=S)
    return ForwardMessages(s, S)


def backward_messages(problem: LQProblem, form: str = "canonical") -> BackwardMessages:
    """Backward messages: canonical (36)-(42) always; with ``form="moment"`` also (34).

    Raises
    ------
    InputError
        For ``form="moment"`` when some ``A_t`` or ``V̄_{t+1}`` is singular: (34) needs
        them invertible, the canonical form does not.
    """
    as_problem(problem, "backward_messages")
    if form not in ("canonical", "moment"):
        raise InputError(f"`form` must be 'canonical' or 'moment'; got {form!r}")
    T, n = problem.T, problem.n
    Sig = transition_covariance(problem)
    Vb, vb = np.empty((T + 1, n, n)), np.empty((T + 1, n))
    Vb[T], vb[T] = problem.R[T], problem.r[T]
    eye = np.eye(n)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is named below
        for t in range(T - 1, -1, -1):
            A = problem.A[t]
            G = np.linalg.solve(eye + Vb[t + 1] @ Sig[t],
                                np.column_stack([vb[t + 1] - Vb[t + 1] @ problem.a[t], Vb[t + 1]]))
            vb[t] = problem.r[t] + A.T @ G[:, 0]
            Vb[t] = _sym(problem.R[t] + A.T @ G[:, 1:] @ A)
    _finite("backward messages (36)-(42)", vbar=vb, Vbar=Vb)
    if form == "canonical":
        return BackwardMessages(Vb, vb)
    mean, cov = np.empty((T, n)), np.empty((T, n, n))
    for t in range(T):
        A = problem.A[t]
        if np.linalg.matrix_rank(A) < n:
            raise InputError(f"eq. (34) needs A[{t}] invertible; use the canonical form (the default)")
        if np.linalg.matrix_rank(Vb[t + 1]) < n:
            raise InputError(f"eq. (34) needs Vbar[{t + 1}] invertible (a finite covariance); use the canonical form")
        Vinv_v = np.linalg.solve(Vb[t + 1], vb[t + 1])
        mean[t] = np.linalg.solve(A, Vinv_v - problem.a[t])
        inner = Sig[t] + np.linalg.inv(Vb[t + 1])
        Ainv = np.linalg.inv(A)
        cov[t] = _sym(Ainv @ inner @ Ainv.T)
    return BackwardMessages(Vb, vb, mean, cov)


def state_posterior(problem: LQProblem, x0: ArrayLike) -> StatePosterior:
    """Posterior of each state given ``x_0`` and all task observations: forward × backward (task absorbed).

    Raises
    ------
    InputError, DimensionError
        If ``problem`` is not an :class:`LQProblem` or ``x0`` does not have ``n`` entries.
    """
    as_problem(problem, "state_posterior")
    fwd = forward_messages(problem, x0)
    bwd = backward_messages(problem)
    eye = np.eye(problem.n)
    mean, cov = np.empty_like(fwd.s), np.empty_like(fwd.S)
    for t in range(problem.T + 1):
        G = np.linalg.solve(eye + fwd.S[t] @ bwd.Vbar[t], np.column_stack([fwd.s[t] + fwd.S[t] @ bwd.vbar[t], fwd.S[t]]))
        mean[t], cov[t] = G[:, 0], _sym(G[:, 1:])
    return StatePosterior(mean, cov)
