r"""The special-case processes of seed sections 2.3, 2.5, 2.6 (eqs. 45-65) and their structured Riccati steps.

With :math:`\bar q = (q, \dot q)`, ``d`` degrees of freedom and step :math:`\tau`:

* kinematic (45)-(46): :math:`q_{t+1} = q_t + u_t + \xi`, so :math:`A = B = I`, :math:`a = 0`;
* pseudo-dynamic (52)-(55): :math:`\dot q_{t+1} = \dot q_t + \tau u_t + \eta_v` and
  :math:`q_{t+1} = q_t + \tau \dot q_{t+1} + \eta_q`, hence
  :math:`A = \begin{pmatrix} I & \tau I\\ 0 & I\end{pmatrix}`,
  :math:`B = \begin{pmatrix}\tau^2 I\\ \tau I\end{pmatrix}` (not :math:`(\tau^2, 1)^\top` as (55) prints, errata E10);
* dynamic (59)-(62): the same with :math:`u \to M^{-1}(u + F)`:
  :math:`B = \begin{pmatrix}\tau^2 M^{-1}\\ \tau M^{-1}\end{pmatrix}`, :math:`a = B F`.

Noise: with :math:`\eta_q \sim \mathcal N(0, W^{-1})`, :math:`\eta_v \sim \mathcal N(0, Q)`,
the state noise is :math:`(\eta_q + \tau\eta_v, \eta_v)` with covariance
:math:`\begin{pmatrix} W^{-1} + \tau^2 Q & \tau Q\\ \tau Q & Q\end{pmatrix}`, not the
block-diagonal one of (54)/(61) (errata E11).

``integrator="explicit"`` uses :math:`q_{t+1} = q_t + \tau\dot q_t` instead, i.e.
:math:`B = (0, \tau I)^\top`: the case the structured equations (56)-(58) of
the notes are written for (errata E12).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_scalar, as_symmetric
from ...exceptions import DimensionError, InputError, SolverFailed
from ._checks import as_count, stacked, stage_data
from .problem import LQProblem, RiccatiResult, stage_failure

__all__ = ["ProcessModel", "kinematic_process", "pseudo_dynamic_process", "dynamic_process", "riccati_structured"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ProcessModel:
    """Dynamics ``A`` (T, n, n), ``a`` (T, n), ``B`` (T, n, m), noise ``Q`` (T, n, n), and the block structure.

    ``tau``, ``b`` = (b1, b2) and ``G`` (T, d, m) describe ``B_t = [[b1 G_t], [b2 G_t]]`` for the
    (pseudo-)dynamic processes (``G = I`` or ``M_t^{-1}``); ``None`` for the kinematic one.
    """

    A: F64
    a: F64
    B: F64
    Q: F64
    tau: float | None = None
    b: tuple[float, float] | None = None
    G: F64 | None = None

    @property
    def T(self) -> int:
        """Horizon."""
        return self.A.shape[0]

    def problem(self, R: Any, r: Any, H: Any) -> LQProblem:
        """The :class:`LQProblem` of this process with costs ``R, r`` (T+1 entries) and ``H`` (T)."""
        return LQProblem(self.A, self.a, self.B, R, r, H, Q=self.Q, T=self.T)


def kinematic_process(d: int, T: int, Q: ArrayLike | None = None) -> ProcessModel:
    """Eqs. (45)-(46): ``q_{t+1} = q_t + u_t + xi``, ``xi ~ N(0, Q)``.

    Raises
    ------
    InputError
        If ``d`` or ``T`` is not an integer >= 1, or ``Q`` is not a PSD (d, d) matrix.
    """
    d, T = as_count(d, "d"), as_count(T, "T")
    Qm = np.zeros((d, d)) if Q is None else as_symmetric(Q, "Q", d, definite="psd")
    eye = np.broadcast_to(np.eye(d), (T, d, d)).copy()
    return ProcessModel(eye, np.zeros((T, d)), eye.copy(), np.broadcast_to(Qm, (T, d, d)).copy())


def _second_order(tau: float, G: F64, F: F64 | None, W: ArrayLike | None, Q: ArrayLike | None,
                  integrator: str) -> ProcessModel:
    tau = as_scalar(tau, "tau")
    if tau <= 0:
        raise InputError(f"`tau` must be > 0; got {tau}")
    if integrator not in ("semi-implicit", "explicit"):
        raise InputError(f"`integrator` must be 'semi-implicit' or 'explicit'; got {integrator!r}")
    T, d, m = G.shape
    b1 = tau * tau if integrator == "semi-implicit" else 0.0
    b2 = tau
    A = np.broadcast_to(np.block([[np.eye(d), tau * np.eye(d)], [np.zeros((d, d)), np.eye(d)]]), (T, 2 * d, 2 * d)).copy()
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported below, by name
        B = np.concatenate([b1 * G, b2 * G], axis=1)  # (T, 2d, m)
        a = np.zeros((T, 2 * d)) if F is None else np.einsum("tij,tj->ti", B, F)  # a = B F (eq. 62)
    if not (np.isfinite(b1) and np.all(np.isfinite(B))):
        culprit = "`tau`" if F is None or not np.isfinite(b1) else "`tau` or `M` (G = M^-1)"
        raise InputError(f"the control matrix B_t = [tau^2 G_t; tau G_t] overflows for tau = {tau:.3g}: "
                         f"{culprit} is too large")
    if not np.all(np.isfinite(a)):
        t = int(np.argwhere(~np.isfinite(a))[0][0])
        raise InputError(f"the drift a_t = B_t F_t overflows at stage {t}: `F[{t}]` or `M[{t}]` is too large "
                         f"for tau = {tau:.3g}")
    Winv = np.zeros((d, d)) if W is None else np.linalg.inv(as_symmetric(W, "W", d, definite="pd"))
    Qv = np.zeros((d, d)) if Q is None else as_symmetric(Q, "Q", d, definite="psd")
    c1 = tau if integrator == "semi-implicit" else 0.0  # how the velocity noise enters q_{t+1}
    with np.errstate(over="ignore", invalid="ignore"):
        cov = np.block([[Winv + c1 * c1 * Qv, c1 * Qv], [c1 * Qv, Qv]])
    if not np.all(np.isfinite(cov)):
        raise InputError(f"the noise covariance overflows: `Q` times tau^2 = {c1 * c1:.3g}, or `W`^-1, is not finite")
    return ProcessModel(A, a, B, np.broadcast_to(cov, (T, 2 * d, 2 * d)).copy(), tau, (b1, b2), G)


def pseudo_dynamic_process(d: int, T: int, tau: float, W: ArrayLike | None = None, Q: ArrayLike | None = None,
                           integrator: str = "semi-implicit") -> ProcessModel:
    """Eqs. (52)-(55), corrected: controls are accelerations; ``W`` is the precision of ``q``'s own noise.

    Raises
    ------
    InputError
        If ``d`` or ``T`` is not an integer >= 1, ``tau <= 0``, an unknown ``integrator``, or bad ``W``/``Q``.
    """
    d, T = as_count(d, "d"), as_count(T, "T")
    G = np.broadcast_to(np.eye(d), (T, d, d)).copy()
    return _second_order(tau, G, None, W, Q, integrator)


def dynamic_process(T: int, tau: float, M: Any, F: Any, W: ArrayLike | None = None, Q: ArrayLike | None = None,
                    integrator: str = "semi-implicit") -> ProcessModel:
    r"""Eqs. (59)-(62): torques ``u`` with :math:`\ddot q = M^{-1}(u + F)`; ``M`` (d, d) SPD and ``F`` (d,), or sequences of T.

    Raises
    ------
    InputError
        If ``T`` is not an integer >= 1, ``tau <= 0``, or bad ``M``/``F``/``W``/``Q`` (named by stage).
    DimensionError
        If ``M`` or ``F`` has the wrong shape or number of stages.
    NonConvexError
        If some ``M_t`` is not symmetric positive definite.
    """
    T = as_count(T, "T")
    Msd = stage_data(M, "M", 2)
    M0 = Msd.first()
    if M0.ndim != 2 or M0.shape[0] != M0.shape[1] or M0.shape[0] < 1:
        raise DimensionError(f"`{Msd.label(0)}` must be a square (d, d) matrix; got shape {M0.shape}")
    d = M0.shape[0]
    Ms = stacked(Msd, T, (d, d), "pd")
    Fs = stacked(stage_data(F, "F", 1), T, (d,))
    G = np.asarray(np.linalg.inv(Ms), dtype=np.float64)
    return _second_order(tau, G, Fs, W, Q, integrator)


@np.errstate(over="ignore", invalid="ignore")  # an overflow is reported below, naming the stage
def riccati_structured(problem: LQProblem, process: ProcessModel) -> RiccatiResult:
    r"""The Riccati recursion in ``d x d`` blocks for the (pseudo-)dynamic processes (eqs. 56-58, 63-65, corrected).

    With :math:`V_{t+1} = \begin{pmatrix}V^1 & V^2\\ V^{2\top} & V^4\end{pmatrix}`,
    :math:`X_1 = b_1 V^1 + b_2 V^2`, :math:`X_2 = b_1 V^{2\top} + b_2 V^4`,
    :math:`Y_1 = X_1 G`, :math:`Y_2 = (\tau X_1 + X_2) G` (so :math:`A^\top V B = (Y_1; Y_2)`) and
    :math:`S = H + G^\top(b_1 X_1 + b_2 X_2) G`:

    .. math::
        V_t^1 &= R^{11} + V^1 - Y_1 S^{-1} Y_1^\top,\quad
        V_t^2 = R^{12} + \tau V^1 + V^2 - Y_1 S^{-1} Y_2^\top,\\
        V_t^4 &= R^{22} + \tau^2 V^1 + \tau(V^2 + V^{2\top}) + V^4 - Y_2 S^{-1} Y_2^\top,

    and :math:`v_t, k_t, c_t` as in :func:`qpcontrol.laws.lqg.riccati` with
    :math:`A^\top w = (w_1, \tau w_1 + w_2)`, :math:`B^\top w = G^\top(b_1 w_1 + b_2 w_2)`.

    Raises
    ------
    InputError
        If ``process`` is kinematic or ``problem`` was not built from it.
    SolverFailed
        If the recursion overflows; the message names the stage.
    """
    if not isinstance(problem, LQProblem) or not isinstance(process, ProcessModel):
        raise InputError(f"riccati_structured() takes an LQProblem and a ProcessModel; got "
                         f"{type(problem).__name__} and {type(process).__name__}")
    if process.G is None or process.tau is None or process.b is None:
        raise InputError("riccati_structured() needs a pseudo-dynamic or dynamic process")
    if not (np.array_equal(problem.A, process.A) and np.array_equal(problem.B, process.B)
            and np.array_equal(problem.a, process.a)):
        raise DimensionError("`problem` was not built from `process` (A, B or a differ)")
    T, n, m = problem.T, problem.n, problem.m
    d = n // 2
    tau, (b1, b2), G = process.tau, process.b, process.G
    R, r, H, Q, a = problem.R, problem.r, problem.H, problem.Q, problem.a
    V, v, c = np.empty((T + 1, n, n)), np.empty((T + 1, n)), np.empty(T + 1)
    K, k = np.empty((T, m, n)), np.empty((T, m))
    V[T], v[T], c[T] = R[T], r[T], 0.0
    for t in range(T - 1, -1, -1):
        Vn = V[t + 1]
        V1, V2, V4 = Vn[:d, :d], Vn[:d, d:], Vn[d:, d:]
        X1 = b1 * V1 + b2 * V2
        X2 = b1 * V2.T + b2 * V4
        Gt = G[t]
        Y1, Y2 = X1 @ Gt, (tau * X1 + X2) @ Gt
        S = H[t] + Gt.T @ (b1 * X1 + b2 * X2) @ Gt
        w = Vn @ a[t] - v[t + 1]
        Btw = Gt.T @ (b1 * w[:d] + b2 * w[d:])
        try:
            sol = np.linalg.solve(S, np.column_stack([Y1.T, Y2.T, -Btw]))  # S^-1 [Y1' Y2' -B'w]
        except np.linalg.LinAlgError:
            raise SolverFailed(f"riccati (structured backend): the control Hessian S_t at stage t = {t} is singular "
                               "in float64 (impossible for the validated data in exact arithmetic: a loss of "
                               "precision; rescale the states or inputs)", status="solver_error") from None
        K[t], k[t] = sol[:, :n], sol[:, n]
        Vt = np.empty((n, n))
        Vt[:d, :d] = V1 - Y1 @ sol[:, :d]
        Vt[:d, d:] = tau * V1 + V2 - Y1 @ sol[:, d:n]
        Vt[d:, :d] = Vt[:d, d:].T
        Vt[d:, d:] = tau * tau * V1 + tau * (V2 + V2.T) + V4 - Y2 @ sol[:, d:n]
        Vt += R[t]
        V[t] = 0.5 * (Vt + Vt.T)
        Atw = np.concatenate([w[:d], tau * w[:d] + w[d:]])
        v[t] = r[t] - Atw + K[t].T @ Btw
        c[t] = c[t + 1] + np.sum(Vn * Q[t]) + a[t] @ (Vn @ a[t]) - 2 * v[t + 1] @ a[t] + k[t] @ Btw
    bad = ~(np.isfinite(V).all(axis=(1, 2)) & np.isfinite(v).all(axis=1) & np.isfinite(c))
    bad[:T] |= ~(np.isfinite(K).all(axis=(1, 2)) & np.isfinite(k).all(axis=1))
    if bad.any():
        raise stage_failure(problem, V, int(np.nonzero(bad)[0][-1]), "structured")
    return RiccatiResult(V, v, c, K, k)
