# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 6 · Inverse-kinematics control laws as quadratic programs
#
# > **What you will learn:** motion rate control, singularity-robust IK, several regularised tasks, the time-discrete step (91)–(92) and its reading as a message product (50)–(51), joint limits in the QP form.
# >
# > **What to notice:** near a singularity the hard law's joint speed grows like $1/\sigma_{\min}$ and the soft one stays below $1/(2\sqrt c)$. Sliders: the distance to the singularity and $C$.
# > Each notebook ends with exercises that check your answers.
#
# Sections 3.3–3.5 of the notes derive the classical velocity-level IK laws from the loss of notebook 5:
# **motion rate control** (pseudo-inverse kinematics) is its hard-constraint limit (75), **singularity-robust
# IK** is the loss itself with a finite task covariance $C$, and **several regularised tasks** are the same loss
# with the tasks stacked. Each law is a closed form *and* a QP built with the project's DSL. The QP form can take
# what no closed form can: **joint limits** — the last section runs an arm in a closed loop where the closed form
# drives a joint through its limit and the QP does not.
#
# The robot is a planar arm of uniform rods (`PlanarArm`, kinematics by CasADi). Every law is checked against
# something independent: a dense KKT solve, `numpy.linalg.lstsq`, the SVD, or IPOPT on the exact nonlinear
# problem.

# %%
import itertools

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg as sla

from qpcontrol import (
    InputError, JointLimits, PlanarArm, Status, build_motion_rate_qp, build_motion_rate_step_qp,
    build_multitask_ik_qp, build_regularized_ik_qp, motion_rate, motion_rate_step, multitask_ik, multitask_ik_step, regularized_ik,
    regularized_ik_step, solver_tolerance, stack_tasks,
)
from qpcontrol.teaching import close, draw_arm, fast_mode, interactive, joint_positions, kkt_solve
from qpcontrol.tolerances import EXACT, MID

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: a shorter closed-loop run
STEPS = 150 if FAST else 420  # 420 steps of 0.01 s: one turn of the circle
rng = np.random.default_rng(6)
IPOPT = solver_tolerance("casadi:ipopt")



arm = PlanarArm([0.5, 0.4, 0.3])
n = arm.dof


def fk(q):
    return arm.evaluate("fk", q)


def jac(q):
    return arm.evaluate("jacobian", q)


close(joint_positions(np.array([0.3, 0.8, 0.6]), arm.lengths)[-1], fk([0.3, 0.8, 0.6]))  # the drawing matches the CasADi model

# %% [markdown]
# ## 6.1 Motion rate control, eqs. (78)–(79)
#
# A task Jacobian $J$ ($d = 2$ hand coordinates, $n = 3$ joints) and a desired hand velocity $\dot y$: find the
# smallest joint velocity that realises it, while descending a joint-space potential $H(q)$:
#
# $$\dot q^* = \operatorname*{argmin}_{\dot q}\ \|\dot q\|_W + 2\nabla H(q)^\top\dot q \quad\text{such that}\quad J\dot q = \dot y \tag{78}$$
#
# $$\dot q^* = J_W^\sharp\dot y - (I_n - J_W^\sharp J)W^{-1}\nabla H(q),\qquad J_W^\sharp = W^{-1}J^\top(JW^{-1}J^\top)^{-1}. \tag{79}$$
#
# This is (75) with $h = -W^{-1}\nabla H$ — a substitution the notes' text leaves out ([E35](../docs/errata.md#e35)). The potential here keeps the joints near a comfortable posture $q_c$:
# $H(q) = \frac12\|q - q_c\|^2_K$. The ground truth is the KKT system of (78),
# $\begin{pmatrix}2W & J^\top\\ J & 0\end{pmatrix}\begin{pmatrix}\dot q\\ \mu\end{pmatrix} = \begin{pmatrix}-2\nabla H\\ \dot y\end{pmatrix}$.

# %%
W = np.diag([1.0, 2.0, 3.0])
K_pot, q_c = np.diag([1.0, 1.0, 2.0]), np.array([0.9, 0.3, -0.3])


def grad_H(q):
    return K_pot @ (q - q_c)


q = np.array([0.3, 0.8, 0.6])
J, ydot = jac(q), np.array([0.2, -0.1])
dq = motion_rate(J, ydot, W, grad_H(q))
close(dq, kkt_solve(2 * W, 2 * grad_H(q), J, ydot))
close(J @ dq, ydot)  # the task is met exactly

qp78 = build_motion_rate_qp(J, ydot, W, grad_H(q))
for name in ("osqp", "daqp", "clarabel"):
    sol = qp78.solve(name)
    tol = solver_tolerance(name)
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(sol[qp78.variables["dq"]], dq, rtol=tol.rtol, atol=tol.atol)
print("motion rate (79):", dq.round(5), "= the KKT solution of (78) and the QP on osqp, daqp, clarabel")

# %% [markdown]
# **Self-motion.** With $\dot y = 0$ the hand must stay where it is, and (79) is the pure nullspace motion
# $-(I - J_W^\sharp J)W^{-1}\nabla H$: since $I - J_W^\sharp J$ is a $W$-orthogonal projector, $\nabla H^\top\dot q^* \le 0$ —
# the arm slides along its self-motion manifold and the potential decreases. Integrated in small steps (with a
# little task feedback against drift), the hand stays put and $H$ falls monotonically.

# %%
q0 = np.array([0.3, 0.8, 0.6])
dq_null = motion_rate(jac(q0), np.zeros(2), W, grad_H(q0))
# ground truth: with W = L L', the nullspace motion is -L^-T P L^-1 grad H, P the orthogonal projector onto
# null(J L^-T) (an orthonormal basis from scipy's SVD-based null_space)
L = np.linalg.cholesky(W)
LinvT = np.linalg.inv(L).T
Z = sla.null_space(jac(q0) @ LinvT)
close(dq_null, -LinvT @ Z @ Z.T @ LinvT.T @ grad_H(q0))
assert grad_H(q0) @ dq_null < 0  # = -|Z' L^-1 grad H|^2

dt_self = 0.02
q_self = [q0]
hand0 = fk(q0)
for _ in range(200):
    qk = q_self[-1]
    q_self.append(qk + dt_self * motion_rate(jac(qk), 5.0 * (hand0 - fk(qk)), W, grad_H(qk)))
q_self = np.array(q_self)
potential = np.array([0.5 * (qk - q_c) @ K_pot @ (qk - q_c) for qk in q_self])
hand_drift = np.abs(np.array([fk(qk) for qk in q_self]) - hand0).max()
assert np.all(np.diff(potential) < 0), "the nullspace motion must descend H"
print(f"self-motion: H from {potential[0]:.4f} to {potential[-1]:.4f}; the hand moved at most {hand_drift:.1e}")

fig, axs = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [1.3, 1]})
draw_arm(axs[0], q_self, arm.lengths, "tab:blue", every=25)
draw_arm(axs[0], [q_c], arm.lengths, "tab:green", label="$q_c$ (minimum of $H$)")
axs[0].plot(*hand0, "rx", ms=10, mew=2, label="hand (held fixed)")
axs[0].set(xlim=(-0.4, 1.0), ylim=(-0.1, 1.1), title="self-motion: (79) with $\\dot y = 0$")
axs[0].legend(fontsize=8, loc="lower left")
axs[1].plot(dt_self * np.arange(len(potential)), potential)
axs[1].set(xlabel="time [s]", ylabel="$H(q)$", title="the potential decreases")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 6.2 Discrete time: one linearised step (81)–(82) and the exact problem (80)
#
# In discrete time the task is a target posture of the hand, $\phi(q_t) = y_t$, reached from $q_{t-1}$:
#
# $$q_t^* = \operatorname*{argmin}_{q_t}\ \|q_t - q_{t-1}\|_W - 2h^\top Wq_t \quad\text{such that}\quad \phi(q_t) = y_t. \tag{80}$$
#
# The constraint is nonlinear; linearising it at $q_{t-1}$, $J(q_t - q_{t-1}) = y_t - \phi(q_{t-1})$ (81), gives the step
#
# $$q_t = q_{t-1} + J_W^\sharp[y_t - \phi(q_{t-1})] + (I_n - J_W^\sharp J)h. \tag{82}$$
#
# (82) solves (81) exactly (checked against the KKT system of (81)), but not (80). The exact (80) goes through the
# DSL as a nonlinear program (`build_motion_rate_step_qp(..., exact=True)`, the constraint `apply(phi, q) == y`),
# solved by IPOPT and checked by its own first-order conditions: $\phi(q^*) = y_t$ and
# $2W(q^* - q_{t-1} - h) \in \operatorname{range} J(q^*)^\top$.
#
# > **Correction to the notes — errata E16** ([docs/errata.md](../docs/errata.md#e16)). (82) is one linearised
# > step, not the solution of (80): $\phi(q_t) \ne y_t$ after it. Two ways to iterate it behave differently:
# > **re-linearising** (81) at the latest iterate $a$ with the objective still anchored at $q_{t-1}$,
# > $q \leftarrow q_{t-1} + h + J(a)_W^\sharp[y_t - \phi(a) - J(a)(q_{t-1} - a) - J(a)h]$ (`motion_rate_step(..., at=a)`),
# > converges to the solution of (80), **linearly** — it is SQP without the constraint curvature — at the rate
# > $\rho\big((Z^\top 2WZ)^{-1}Z^\top(\sum_i\mu_i\nabla^2\phi_i)Z\big)$ ($Z$ spanning the null space of $J(q^*)$, $\mu$ the
# > multipliers of (80)). **Repeating** (82) from each new posture ($q_{t-1} \leftarrow q_t$) is Newton's method with
# > minimum-norm steps: it reaches $\phi(q) = y_t$ quadratically, at a different point.
#
# Both iterations below use $h = 0$ (with $h \ne 0$ the repeated step would add the nullspace motion $h$ at every
# repetition and never settle).

# %%
q_prev, y_t = np.array([0.3, 0.6, 0.4]), np.array([0.55, 0.75])
h_step = np.array([0.1, -0.2, 0.05])
J_prev = jac(q_prev)
q82 = motion_rate_step(arm.fk, arm.jacobian, q_prev, y_t, W, h_step)
close(q82, kkt_solve(2 * W, -2 * W @ (q_prev + h_step), J_prev, y_t - fk(q_prev) + J_prev @ q_prev))  # (82) solves (81)
miss = np.linalg.norm(fk(q82) - y_t)
assert miss > 1e-3, "one linearised step should not reach the nonlinear target"


def exact_80(h):
    qp = build_motion_rate_step_qp(arm.fk, arm.jacobian, q_prev, y_t, W, h, exact=True)
    sol = qp.solve("casadi:ipopt", initial={"q": q_prev})
    assert sol.status == Status.OPTIMAL, sol.message
    q = sol[qp.variables["q"]]
    close(fk(q), y_t, IPOPT)  # feasible ...
    g = 2 * W @ (q - q_prev - h)
    mu = np.linalg.lstsq(jac(q).T, -g, rcond=None)[0]
    close(jac(q).T @ mu + g, np.zeros(n), IPOPT)  # ... and stationary: the KKT conditions of (80)
    return q, mu


q80, _ = exact_80(h_step)
print(f"one step (82): |phi(q) - y| = {miss:.2e}; exact (80) by IPOPT: q* = {q80.round(6)}")

# the two iterations, h = 0
q80_0, mu = exact_80(np.zeros(n))
relin, newton = [q_prev.copy()], [q_prev.copy()]
for _ in range(25):
    relin.append(motion_rate_step(arm.fk, arm.jacobian, q_prev, y_t, W, at=relin[-1]))
for _ in range(6):
    newton.append(motion_rate_step(arm.fk, arm.jacobian, newton[-1], y_t, W))
relin, newton = np.array(relin), np.array(newton)
close(relin[-1], q80_0, IPOPT)  # the re-linearised iteration reaches the solution of (80)

# its predicted linear rate, from the multipliers of (80) and the Hessians of phi (CasADi) at q*
z = ca.SX.sym("z", n)
hess = [np.asarray(ca.Function("hessian_phi", [z], [ca.hessian(arm.fk(z)[i], z)[0]])(q80_0)) for i in range(2)]
Zs = sla.null_space(jac(q80_0))
S = Zs.T @ (mu[0] * hess[0] + mu[1] * hess[1]) @ Zs
rho = np.max(np.abs(np.linalg.eigvals(np.linalg.solve(Zs.T @ (2 * W) @ Zs, S))))
steps = np.linalg.norm(np.diff(relin, axis=0), axis=1)
k = int(np.argmax(steps < 1e-6))  # a ratio of successive steps well inside the linear regime
np.testing.assert_allclose(steps[k + 1] / steps[k], rho, rtol=MID.rtol)

# repeated (82): quadratic convergence of the task residual, to another point of phi(q) = y
res_newton = np.array([np.linalg.norm(fk(qk) - y_t) for qk in newton])
order = np.log(res_newton[4] / res_newton[3]) / np.log(res_newton[3] / res_newton[2])
assert order > 1.9 and res_newton[-1] < EXACT.atol, (order, res_newton)
dist_newton = np.sqrt((newton[-1] - q80_0) @ W @ (newton[-1] - q80_0))
assert dist_newton > 1e-2, "repeated (82) should end at a different point of the constraint manifold"
print(f"re-linearised (81): linear rate {steps[k + 1] / steps[k]:.6f}, predicted {rho:.6f}; repeated (82): order "
      f"{order:.2f}, ends {dist_newton:.3f} (W-norm) from the solution of (80)")

fig, axs = plt.subplots(1, 2, figsize=(11, 3.8))
it = np.arange(len(relin))
axs[0].semilogy(it, np.maximum(np.linalg.norm(relin - q80_0, axis=1), 1e-17), "o-", ms=3,
                label="re-linearised (81): $\\|a_k - q^*_{80}\\|$")
axs[0].semilogy(it, np.linalg.norm(relin[0] - q80_0) * rho**it, "k--", lw=1, label=f"predicted rate $\\rho^k$, $\\rho$ = {rho:.3f}")
axs[0].semilogy(np.arange(len(newton)), np.linalg.norm(newton - q80_0, axis=1), "s-", ms=4,
                label="repeated (82): $\\|q_k - q^*_{80}\\|$")
axs[0].semilogy(np.arange(len(newton)), np.maximum(res_newton, 1e-17), "^:", ms=4, label="repeated (82): $|\\phi(q_k) - y_t|$")
axs[0].set(xlabel="iteration $k$", ylim=(1e-17, 10), title="iterating the linearised step")
axs[0].legend(fontsize=7)
gap_q = np.linalg.norm(q80_0 - newton[-1])
zoom = axs[1].inset_axes([0.04, 0.5, 0.42, 0.46])  # the two postures differ by a few cm at the wrist: zoom in there
for ax_ in (axs[1], zoom):
    draw_arm(ax_, [q_prev], arm.lengths, "grey", label="$q_{t-1}$")
    draw_arm(ax_, [q80_0], arm.lengths, "tab:blue", label="solution of (80)")
    ax_.plot(*joint_positions(newton[-1], arm.lengths).T, "--o", color="tab:orange", ms=3, lw=1.5, label="repeated (82)")
    ax_.plot(*y_t, "rx", ms=10, mew=2, label="$y_t$")
wrist = joint_positions(q80_0, arm.lengths)[-2]
zoom.set(xlim=(wrist[0] - 0.06, wrist[0] + 0.06), ylim=(wrist[1] - 0.06, wrist[1] + 0.06), xticks=[], yticks=[],
         xlabel="", ylabel="")
zoom.set_title("wrist, zoomed ×7", fontsize=7)
axs[1].indicate_inset_zoom(zoom, edgecolor="k")
axs[1].set(xlim=(-0.05, 0.9), ylim=(-0.05, 0.85),
           title=f"two points of $\\phi(q) = y_t$, $|q_{{80}} - q_{{82}}| = {gap_q:.3f}$ rad")
axs[1].legend(fontsize=8, loc="lower right")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 6.3 Near a singularity: singularity-robust IK, eqs. (83)–(87)
#
# At a singular configuration $J$ loses rank and $J_W^\sharp$ does not exist; *near* one, motion rate control
# asks for enormous joint velocities. Not taking the limit $C \to 0$ keeps the task soft:
#
# $$\dot q^* = \operatorname*{argmin}_{\dot q}\ \|\dot q\|_W + \|\dot y - J\dot q\|_{C^{-1}} - 2h^\top W\dot q \tag{83}$$
#
# $$\dot q^* = J_{WC}^\sharp\dot y + (I_n - J_{WC}^\sharp J)h,\qquad
#   J_{WC}^\sharp = (J^\top C^{-1}J + W)^{-1}J^\top C^{-1} = W^{-1}J^\top(JW^{-1}J^\top + C)^{-1}. \tag{84–85}$$
#
# A two-link arm almost stretched out, $q = (0, \varepsilon)$, asked to move its hand radially outward
# ($\dot y = (1, 0)$, beyond its reach): the smallest singular value of $J$ is $\sigma_{\min} \approx 0.20\,\varepsilon$.
# With $W = I$ the hard law has $\|\dot q^*\|^2 = \sum_i (u_i^\top\dot y)^2/\sigma_i^2$ (from the SVD $J = U\Sigma V^\top$), so it
# grows like $1/\sigma_{\min}$; the regularised law is bounded for every $J$, singular or not:
# $\|\dot q^* - h\|_2 \le \|\dot y - Jh\|_2 / (2\sqrt{\lambda_{\min}(W)\lambda_{\min}(C)})$. The ground truths: the SVD
# formula for (79), and (83) as a least-squares problem solved by `lstsq` for (84).
#
# > **The condition again — errata E15** ([docs/errata.md](../docs/errata.md#e15)): (79) needs $J$ of full row
# > rank; exactly at the singularity the library refuses it and points to `regularized_ik`.

# %%
arm2 = PlanarArm([0.5, 0.4])
ydot_out = np.array([1.0, 0.0])
eps_q = np.geomspace(1e-1, 1e-7, 13)
cs_reg = (1e-2, 1e-4)
hard, soft, smin = [], {c: [] for c in cs_reg}, []
for e in eps_q:
    Je = arm2.evaluate("jacobian", [0.0, e])
    U, s, _ = np.linalg.svd(Je)
    dq_hard = motion_rate(Je, ydot_out, np.eye(2))
    np.testing.assert_allclose(np.linalg.norm(dq_hard), np.sqrt(np.sum((U.T @ ydot_out) ** 2 / s**2)),
                               rtol=EXACT.rtol * s[0] / s[-1])  # round-off grows with the condition number
    hard.append(np.linalg.norm(dq_hard))
    smin.append(s[-1])
    for c in cs_reg:
        dq_soft = regularized_ik(Je, ydot_out, np.eye(2), c * np.eye(2))
        ls = np.linalg.lstsq(np.vstack([Je / np.sqrt(c), np.eye(2)]), np.concatenate([ydot_out / np.sqrt(c), np.zeros(2)]),
                             rcond=None)[0]
        close(dq_soft, ls)
        assert np.linalg.norm(dq_soft) <= np.linalg.norm(ydot_out) / (2 * np.sqrt(c)) * (1 + EXACT.rtol)
        soft[c].append(np.linalg.norm(dq_soft))
hard, smin = np.array(hard), np.array(smin)
slopes = np.diff(np.log(hard)) / np.diff(np.log(smin))
np.testing.assert_allclose(slopes[4:], -1.0, rtol=MID.rtol)  # ||dq|| ~ 1 / sigma_min

J_sing = arm2.evaluate("jacobian", [0.0, 0.0])  # exactly stretched: the first row of J is 0
try:
    motion_rate(J_sing, ydot_out, np.eye(2))
except InputError as exc:
    assert "regularized_ik" in str(exc), exc
else:
    raise AssertionError("(79) must refuse the singular configuration")
dq_at = regularized_ik(J_sing, ydot_out, np.eye(2), 1e-2 * np.eye(2))
close(dq_at, np.zeros(2))  # radially outward is impossible: the soft law does nothing rather than blow up

# (85): the two forms of J_WC^# agree (here at a regular posture of the 3-link arm), and (84) is the KKT point of (83)
C_reg = np.diag([0.05, 0.02])
Jr, Winv = jac(q0), np.linalg.inv(W)
primal = np.linalg.solve(Jr.T @ np.linalg.solve(C_reg, Jr) + W, Jr.T @ np.linalg.inv(C_reg))
dual = Winv @ Jr.T @ np.linalg.inv(Jr @ Winv @ Jr.T + C_reg)
close(primal, dual)
h_reg = np.array([0.1, -0.2, 0.05])
Ci = np.linalg.inv(C_reg)
close(regularized_ik(Jr, ydot, W, C_reg, h_reg), primal @ ydot + (np.eye(n) - primal @ Jr) @ h_reg)
close(regularized_ik(Jr, ydot, W, C_reg, h_reg),
      np.linalg.solve(2 * (W + Jr.T @ Ci @ Jr), 2 * (Jr.T @ Ci @ ydot + W @ h_reg)))
# (86)-(87): the discrete step is (84) with y -> y_t - phi(q_{t-1}); ground truth: the KKT point of the linearised (86)
q87 = regularized_ik_step(arm.fk, arm.jacobian, q_prev, y_t, W, C_reg, h_reg)
close(q87, np.linalg.solve(2 * (W + J_prev.T @ Ci @ J_prev),
                           2 * (W @ (q_prev + h_reg) + J_prev.T @ Ci @ (y_t - fk(q_prev) + J_prev @ q_prev))))
print(f"at eps = {eps_q[-1]:.0e}: |dq| hard {hard[-1]:.2e}, regularised (C = 1e-2 I) {soft[1e-2][-1]:.2f}; "
      f"fitted slope of the hard law against sigma_min {slopes[-1]:.4f}")

fig, ax = plt.subplots(figsize=(7, 4.2))
ax.loglog(eps_q, hard, "o-", label="motion rate (79)")
for c in cs_reg:
    ax.loglog(eps_q, soft[c], "s-", ms=4, label=f"regularised (84), $C = {c:g}\\,I$")
    ax.axhline(np.linalg.norm(ydot_out) / (2 * np.sqrt(c)), color="grey", lw=0.8, ls=":")
ax.loglog(eps_q, np.abs(np.linalg.svd(arm2.evaluate("jacobian", [0.0, 1e-7]))[0][:, -1] @ ydot_out) / smin, "k--", lw=1,
          label=r"$|u_{\min}^\top\dot y| / \sigma_{\min}(J)$")
ax.set(xlabel=r"distance to the singularity: elbow angle $\varepsilon$ [rad]", ylabel=r"$\|\dot q^*\|$",
       title="joint speed near a singularity (dotted: the bound $1/(2\\sqrt{c})$)")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# The regularised speed never exceeds its bound; it comes close to it where $\sigma_{\min} \approx \sqrt c$ (inside the
# plotted range for $c = 10^{-4}$, at $\varepsilon \approx 0.05$), and then *falls*: as the arm stretches, the outward
# direction is lost, and the soft law stops asking for it instead of spinning the joints. The hard law grows
# without bound and is undefined at $\varepsilon = 0$.

# %% [markdown]
# **Try it: the distance to the singularity, and $C$.** The first slider moves the elbow angle $\varepsilon$ of the two-link
# arm (with $C = 10^{-2}I$), the second the task covariance $C = cI$ (at $\varepsilon = 0.02$). The arrows: the commanded
# hand velocity $\dot y$ (black) and the one each law produces, $J\dot q^*$ (the hard law's always equals $\dot y$); the bars
# on the right, the joint speeds. What to notice: the hard law keeps the task at any price — its joint speed grows like
# $1/\varepsilon$; the soft law gives up the impossible part of the task, and the smaller $c$, the closer it follows the
# hard law, until $\sigma_{\min}(J) \approx \sqrt c$. Every frame's soft step is the `lstsq` solution of (83).

# %%
EPS_Q = (0.5, 0.1, 0.05, 0.02, 0.005, 0.002)
C_SOFT = (1.0, 1e-1, 1e-2, 1e-3, 1e-5)


def soft_lstsq(Je, c):
    return np.linalg.lstsq(np.vstack([Je / np.sqrt(c), np.eye(2)]), np.concatenate([ydot_out / np.sqrt(c), np.zeros(2)]),
                           rcond=None)[0]


def draw_singular(fig, e, c):
    qe = np.array([0.0, e])
    Je = arm2.evaluate("jacobian", qe)
    dq_h, dq_s = motion_rate(Je, ydot_out, np.eye(2)), regularized_ik(Je, ydot_out, np.eye(2), c * np.eye(2))
    close(dq_s, soft_lstsq(Je, c))
    ax_arm, ax_bar = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.6, 1]})
    draw_arm(ax_arm, qe, arm2.lengths, "tab:grey", label=f"posture q = (0, {e:g})")
    hand = joint_positions(qe, arm2.lengths)[-1]
    for v, color, lw, label in ((ydot_out, "0.75", 7, r"commanded $\dot y$ (wide, under the others)"),
                                (Je @ dq_h, "tab:blue", 2, r"hard law: $J\dot q^*$"),
                                (Je @ dq_s, "tab:orange", 2, r"soft law: $J\dot q^*$")):
        ax_arm.annotate("", hand + 0.3 * v, hand, arrowprops={"arrowstyle": "->", "color": color, "lw": lw})
        ax_arm.plot([], [], color=color, lw=lw, label=label)
    ax_arm.set(xlim=(-0.1, 1.3), ylim=(-0.35, 0.35), title="hand velocities (arrows ×0.3 s)")
    ax_arm.legend(fontsize=7, loc="lower left")
    ax_bar.bar([0, 1], [np.linalg.norm(dq_h), np.linalg.norm(dq_s)], color=["tab:blue", "tab:orange"])
    ax_bar.axhline(np.linalg.norm(ydot_out) / (2 * np.sqrt(c)), color="tab:orange", ls=":", lw=1, label=r"bound $1/(2\sqrt{c})$")
    ax_bar.set(xticks=[0, 1], xticklabels=["hard (79)", "soft (84)"], yscale="log", ylim=(1e-2, 1e4),
               ylabel=r"joint speed $\|\dot q^*\|$ [rad/s]", title=f"c = {c:g}")
    ax_bar.legend(fontsize=7, loc="upper right")


display(interactive(lambda fig, e: draw_singular(fig, e, 1e-2), EPS_Q, name="ε (elbow angle, rad)", default=0.05,
                    figsize=(8.0, 3.4), alt="hand velocities and joint speeds near the singularity"))
interactive(lambda fig, c: draw_singular(fig, 0.02, c), C_SOFT, name="c (C = c I)", default=1e-2, figsize=(8.0, 3.4),
            alt="hand velocities and joint speeds of the regularised law for the chosen task covariance")
#
# ## 6.4 Several regularised tasks, eqs. (88)–(90)
#
# Tasks $i = 1\dots m$ with Jacobians $J_i$ ($d_i\times n$), targets $\dot y_i$ and covariances $C_i$:
#
# $$\dot q^* = \operatorname*{argmin}_{\dot q}\ \|\dot q\|_W + \sum_i\|\dot y_i - J_i\dot q\|_{C_i^{-1}} - 2h^\top W\dot q
#   = \Big[\sum_i J_i^\top C_i^{-1}J_i + W\Big]^{-1}\Big[\sum_i J_i^\top C_i^{-1}\dot y_i + Wh\Big]. \tag{88–89}$$
#
# Stacking $y = (y_1;\dots;y_m)$, $J = (J_1;\dots;J_m)$, $C = \operatorname{blockdiag}(C_i)$ (90) makes it the single loss (69).
# Here three tasks of different sizes on the three-link arm: the hand position ($d_1 = 2$, precise), the hand
# orientation $\theta = q_1 + q_2 + q_3$ ($d_2 = 1$, $J_2 = (1\ 1\ 1)$) and a posture task ($d_3 = 3$, $J_3 = I$, loose).
# The ground truth is the whitened stack $\big(C_i^{-1/2}J_i;\ W^{1/2}\big)$ solved by `lstsq`.
#
# > **Correction to the notes — errata E17** ([docs/errata.md](../docs/errata.md#e17)). (88) and (89) print $J$ inside
# > the sums where $J_i$ is meant: with tasks of different sizes no single $J$ fits every $C_i$ (the cell shows the
# > shape error), and (90) has "one bit task vector" for "one big task vector".

# %%
Js = [jac(q0), np.ones((1, n)), np.eye(n)]
ydots = [np.array([0.2, -0.1]), np.array([0.5]), 0.5 * (q_c - q0)]
Cs = [1e-3 * np.eye(2), 1e-2 * np.eye(1), np.eye(n)]
W_mt = 1e-2 * np.eye(n)


def multitask_lstsq(Js, ydots, Cs, W):
    rows = [np.linalg.cholesky(np.linalg.inv(C)).T @ J for J, C in zip(Js, Cs)] + [np.linalg.cholesky(W).T]
    rhs = [np.linalg.cholesky(np.linalg.inv(C)).T @ y for y, C in zip(ydots, Cs)] + [np.zeros(W.shape[0])]
    return np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]


ref_mt = multitask_lstsq(Js, ydots, Cs, W_mt)
for form in ("sum", "stacked", "auto"):
    close(multitask_ik(Js, ydots, Cs, W_mt, form=form), ref_mt)
st = stack_tasks(Js, ydots, Cs)
assert st.J.shape == (6, 3) and st.C.shape == (6, 6)
close(st.J.T @ np.linalg.solve(st.C, st.J), sum(J.T @ np.linalg.solve(C, J) for J, C in zip(Js, Cs)))  # (90)
qp_mt = build_multitask_ik_qp(Js, ydots, Cs, W_mt)
sol = qp_mt.solve("osqp")
np.testing.assert_allclose(sol[qp_mt.variables["dq"]], ref_mt, rtol=solver_tolerance("osqp").rtol,
                           atol=solver_tolerance("osqp").atol)

# (89) as printed, with one J in every term: J_1' C_2^-1 J_1 does not exist
try:
    Js[0].T @ np.linalg.inv(Cs[1]) @ Js[0]
except ValueError:
    print(f"(89) with J = J_1 in the orientation term: J_1' is {Js[0].T.shape}, C_2^-1 is {Cs[1].shape}: no product")
else:
    raise AssertionError("the printed (89) should not type-check for tasks of different sizes")

# the trade-off: loosen the orientation task and watch the errors of the three tasks
c2s = np.geomspace(1e-6, 1e2, 17)
errors = []
for c2 in c2s:
    Cs_k = [Cs[0], c2 * np.eye(1), Cs[2]]
    dq_k = multitask_ik(Js, ydots, Cs_k, W_mt)
    close(dq_k, multitask_lstsq(Js, ydots, Cs_k, W_mt))
    errors.append([np.linalg.norm(J @ dq_k - y) for J, y in zip(Js, ydots)])
errors = np.array(errors)
assert np.all(np.diff(errors[:, 1]) >= 0) and np.all(np.diff(errors[:, 2]) <= 0), "a looser task gives way to the others"

fig, ax = plt.subplots(figsize=(7, 4))
for i, label in enumerate(["hand position ($C_1 = 10^{-3} I$)", "hand orientation ($C_2 = c_2$)", "posture ($C_3 = I$)"]):
    ax.loglog(c2s, errors[:, i], "o-", ms=3, label=label)
ax.set(xlabel="$c_2$, the covariance of the orientation task", ylabel=r"task error $\|J_i\dot q^* - \dot y_i\|$",
       title="three regularised tasks (89): the weights set the compromise")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# **The time-discrete step (91)–(92), run on the arm.** The notes' discrete version: at every step, linearise each task
# map at the last posture, $\hat\phi_i(q_t) = \phi_i(q_{t-1}) + J_i(q_t - q_{t-1})$, and solve
#
# $$q_t^* = \operatorname*{argmin}_{q_t}\ \|q_t - q_{t-1}\|_W + \sum_i\|y_{i,t} - \hat\phi_i(q_t)\|_{C_i^{-1}} - 2h^\top W(q_t - q_{t-1}), \tag{91}$$
# $$q_t^* = q_{t-1} + \Big[\sum_i J_i^\top C_i^{-1}J_i + W\Big]^{-1}\Big[\sum_i J_i^\top C_i^{-1}\big(y_{i,t} - \phi_i(q_{t-1})\big) + Wh\Big] \tag{92}$$
#
# (with $J_i$ for the printed $J$, E17/E18). Two tasks on the three-link arm: the hand follows a circle (precise,
# $C_1 = 10^{-4}I$) and the posture stays near $q_c$ (loose, $C_2 = I$); $W = 10\,I$ makes the steps small. Every step
# is checked against the linearised (91) as a whitened least-squares problem.
#
# **The message-passing view (50)–(51).** The notes' bridge from section 2 to section 3: the product of a forward
# message and a task message,
#
# $$\mathcal N(q_t\,|\,s_t, S_t)\;\mathcal N[q_t\,|\,r_t, R_t] \propto \mathcal N(q_t\,|\,b, B),\qquad
#   b = [R_t + S_t^{-1}]^{-1}[r_t + S_t^{-1}s_t],\quad B = [R_t + S_t^{-1}]^{-1}, \tag{50–51}$$
#
# *is* the step (92) — under three identifications the notes leave implicit: the forward message of the kinematic
# process centred at the last posture, $s_t = q_{t-1}$ (the linearisation point $\hat q_t = q_{t-1}$), with precision
# $S_t^{-1} = W$; the task message of (48)–(49) linearised there, $R_t = \sum_i J_i^\top C_i^{-1}J_i$,
# $r_t = \sum_i J_i^\top C_i^{-1}(y_{i,t} - \phi_i(q_{t-1}) + J_iq_{t-1})$; and $h = 0$. The cell checks the product
# pointwise (three densities, the log-ratio constant in $q$) and $b$ against (92) at every step.

# %%
STEPS_92 = 40 if FAST else 80
W_92, C_92 = 10.0 * np.eye(n), [1e-4 * np.eye(2), np.eye(n)]
centre_92 = fk(q0) + np.array([-0.1, 0.0])
qs_ = ca.SX.sym("q", n)
posture_map, posture_jac = ca.Function("posture", [qs_], [qs_ - q_c]), ca.Function("posture_J", [qs_], [ca.SX.eye(n)])


def circle_92(t):
    return centre_92 + 0.1 * np.array([np.cos(2 * np.pi * t / STEPS_92), np.sin(2 * np.pi * t / STEPS_92)])


def log_canonical(x, r_, R_):
    """log N[x | r, R] typed in from eq. (2) (with its normalisation), for a positive definite R."""
    Ri = np.linalg.inv(R_)
    return (-0.5 * r_ @ Ri @ r_ - 0.5 * np.log(np.linalg.det(2 * np.pi * Ri)) - 0.5 * np.einsum("ki,ij,kj->k", x, R_, x)
            + x @ r_)


q_92, path_92 = q0.copy(), [q0]
for t in range(1, STEPS_92 + 1):
    y_t = [circle_92(t), np.zeros(n)]
    q_new = multitask_ik_step([arm.fk, posture_map], [arm.jacobian, posture_jac], q_92, y_t, C_92, W_92)
    Jh = jac(q_92)
    e_t = [y_t[0] - fk(q_92), y_t[1] - (q_92 - q_c)]
    close(q_new, q_92 + multitask_lstsq([Jh, np.eye(n)], e_t, C_92, W_92))  # (92) solves the linearised (91)
    # (50)-(51): forward message N(q | q_{t-1}, W^-1) times task message N[q | r, R] of (48)-(49), h = 0
    R_t = Jh.T @ np.linalg.solve(C_92[0], Jh) + np.linalg.inv(C_92[1])
    r_t = Jh.T @ np.linalg.solve(C_92[0], e_t[0] + Jh @ q_92) + np.linalg.solve(C_92[1], e_t[1] + q_92)
    Bq = np.linalg.inv(R_t + W_92)
    b = Bq @ (r_t + W_92 @ q_92)
    close(b, q_new)
    pts = q_92 + 0.3 * rng.standard_normal((5, n))
    log_ratio = (np.array([-0.5 * (p - q_92) @ W_92 @ (p - q_92) for p in pts]) + log_canonical(pts, r_t, R_t)
                 - np.array([-0.5 * (p - b) @ (R_t + W_92) @ (p - b) for p in pts]))  # Gaussians up to constants
    close(log_ratio - log_ratio[0], np.zeros(5), scale=1e3)  # the product is N(q | b, B) up to a constant factor
    q_92 = q_new
    path_92.append(q_92)
path_92 = np.array(path_92)
hand_92 = np.array([fk(q) for q in path_92])
err_92 = np.array([np.linalg.norm(hand_92[t] - circle_92(t)) for t in range(1, STEPS_92 + 1)])
print(f"(92) on the arm, {STEPS_92} steps: hand error max {err_92.max() * 1e3:.2f} mm, last {err_92[-1] * 1e3:.2f} mm; "
      "every step = the linearised (91) = forward x task message (50)-(51)")

fig, axs = plt.subplots(1, 2, figsize=(11, 4.0), gridspec_kw={"width_ratios": [1.2, 1]})
draw_arm(axs[0], path_92, arm.lengths, "tab:blue", every=max(1, STEPS_92 // 10))
target_path = np.array([circle_92(t) for t in range(STEPS_92 + 1)])
axs[0].plot(*target_path.T, "k--", lw=1, label="target circle $y_{1,t}$")
axs[0].plot(*hand_92.T, "tab:red", lw=1.5, label="hand, (92) step by step")
axs[0].set(xlim=(-0.3, 1.2), ylim=(-0.2, 1.0), title="the time-discrete multitask step (92) on the arm")
axs[0].legend(fontsize=8, loc="lower left")
axs[1].semilogy(np.arange(1, STEPS_92 + 1), 1e3 * err_92)
axs[1].set(xlabel="step t", ylabel="hand error [mm]", title="tracking error: the price of the soft tasks")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 6.5 Joint limits: what only the QP form can honour
#
# A velocity-level step $\dot q$ taken for $\tau$ seconds must respect velocity limits and keep the posture inside
# its position limits: $\max(\dot q_{\min}, (q_{\min} - q)/\tau) \le \dot q \le \min(\dot q_{\max}, (q_{\max} - q)/\tau)$ — one
# box on $\dot q$ (`JointLimits.box`). No closed form (79), (84), (89) can take it; the QP form takes it as
# `limits=JointLimits(...)` and stays a small box-constrained QP.
#
# The three-link arm's hand tracks a circle with the regularised law (84) and task feedback,
# $\dot y = \dot y^*(t) + 5\,(y^*(t) - \phi(q))$, for $\tau = 0.01$ s steps. The elbow and the wrist are limited to
# $q_2 \le 1.2$, $q_3 \le 1.0$ rad; unlimited, the closed form bends them further. The QP is built once and updated in
# place at every step (`qp.update(J=..., ydot=..., q=...)`, solved by the active-set solver DAQP, warm-started).
# Each step's QP solution is checked against a brute-force solve of the same box QP: all $3^n$ assignments of the
# joints to {free, at the lower bound, at the upper bound}, each a small linear solve, keeping the one that
# satisfies the KKT conditions (a strictly convex QP has exactly one).

# %%
def box_qp_brute_force(P, c, lo, hi):
    """Minimiser of 1/2 x'Px + c'x on lo <= x <= hi (P positive definite) by enumerating the active sets."""
    tol = EXACT.atol * (1.0 + np.abs(P).max() + np.abs(c).max())
    for state in itertools.product((0, -1, 1), repeat=len(c)):
        s = np.array(state)
        x = np.where(s == -1, lo, np.where(s == 1, hi, 0.0))
        if not np.all(np.isfinite(x)):
            continue
        free = s == 0
        if free.any():
            x[free] = np.linalg.solve(P[np.ix_(free, free)], -(c[free] + P[np.ix_(free, ~free)] @ x[~free]))
        g = P @ x + c  # the bound multipliers: g >= 0 at a lower bound, g <= 0 at an upper one
        if (np.all(x >= lo - tol) and np.all(x <= hi + tol) and np.all(g[s == -1] >= -tol)
                and np.all(g[s == 1] <= tol)):
            return x, int((~free).sum())
    raise AssertionError("no active set satisfies the KKT conditions")


DT, GAIN = 0.01, 5.0
W_cl, C_cl = np.eye(n), 1e-3 * np.eye(2)
q_max = np.array([np.inf, 1.2, 1.0])
limits = JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n), q_min=np.full(n, -np.pi), q_max=q_max, dt=DT)


def target(t):
    w = 1.5
    return (np.array([0.6, 0.4]) + 0.15 * np.array([np.cos(w * t), np.sin(w * t)]),
            0.15 * w * np.array([-np.sin(w * t), np.cos(w * t)]))


def run(use_qp):
    q = np.array([0.2, 0.9, 0.6])
    qp = build_regularized_ik_qp(jac(q), np.zeros(2), W_cl, C_cl, limits=limits, q=q) if use_qp else None
    qs, errs, active = [q], [], 0
    for k in range(STEPS):
        y_star, yd_star = target(k * DT)
        Jk = jac(q)
        ydot_k = yd_star + GAIN * (y_star - fk(q))
        if use_qp:
            qp.update(J=Jk, ydot=ydot_k, q=q)
            sol = qp.solve("daqp")
            assert sol.status == Status.OPTIMAL, f"step {k}: {sol.message}"
            dq = sol[qp.variables["dq"]]
            lo, hi = limits.box(n, q)
            Ci = np.linalg.inv(C_cl)
            ref, n_active = box_qp_brute_force(2 * (W_cl + Jk.T @ Ci @ Jk), -2 * Jk.T @ Ci @ ydot_k, lo, hi)
            np.testing.assert_allclose(dq, ref, rtol=solver_tolerance("daqp").rtol, atol=solver_tolerance("daqp").atol,
                                       err_msg=f"step {k}")
            active += n_active > 0
        else:
            dq = regularized_ik(Jk, ydot_k, W_cl, C_cl)
        q = q + DT * dq
        qs.append(q)
        errs.append(np.linalg.norm(target((k + 1) * DT)[0] - fk(q)))
    return np.array(qs), np.array(errs), active


q_closed, err_closed, _ = run(use_qp=False)
q_qp, err_qp, active_steps = run(use_qp=True)
tol_daqp = solver_tolerance("daqp")
assert np.any(q_closed[:, 1] > q_max[1] + 0.1), "the closed form should break the elbow limit"
assert np.all(q_qp <= q_max + tol_daqp.atol) and np.all(q_qp >= -np.pi - tol_daqp.atol), "the QP must keep the limits"
assert np.all(np.abs(np.diff(q_qp, axis=0)) <= DT * (1 + tol_daqp.rtol)), "... and the velocity limits"
assert active_steps >= STEPS // 4, "the limits really bind"
print(f"closed form: elbow up to {q_closed[:, 1].max():.3f}, wrist up to {q_closed[:, 2].max():.3f} rad; "
      f"QP: {q_qp[:, 1].max():.6f} and {q_qp[:, 2].max():.6f} (limits 1.2, 1.0), bounds active in {active_steps} "
      f"of {STEPS} steps; final hand error {err_closed[-1]:.1e} (closed form) vs {err_qp[-1]:.1e} (QP)")

fig, axs = plt.subplots(1, 3, figsize=(14, 4.2), gridspec_kw={"width_ratios": [1, 1, 1.2]})
circle = np.array([target(t)[0] for t in np.linspace(0, 2 * np.pi / 1.5, 100)])
for ax, qs, title in ((axs[0], q_closed, "closed form (84): no limits"), (axs[1], q_qp, "QP form with JointLimits")):
    draw_arm(ax, qs, arm.lengths, "tab:red" if ax is axs[0] else "tab:blue", every=max(1, STEPS // 10))
    ax.plot(circle[:, 0], circle[:, 1], "k:", lw=1)
    hand = np.array([fk(qk) for qk in qs])
    ax.plot(hand[:, 0], hand[:, 1], "-", color="k", lw=0.8)
    ax.set(xlim=(-0.1, 1.0), ylim=(-0.25, 0.9), title=title)  # every posture inside the axes
t_axis = DT * np.arange(STEPS + 1)
for j, style in ((1, "-"), (2, "--")):
    axs[2].plot(t_axis, q_closed[:, j], style, color="tab:red", label=f"$q_{j + 1}$, closed form")
    axs[2].plot(t_axis, q_qp[:, j], style, color="tab:blue", label=f"$q_{j + 1}$, QP")
    axs[2].axhline(q_max[j], color="k", lw=0.8, ls=style)
axs[2].set(xlabel="time [s]", ylabel="joint angle [rad]", title="elbow and wrist against their limits (black)")
axs[2].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# The QP gives up tracking accuracy where a limit binds — the hand falls behind the target, since the arm cannot
# bend further — and never moves a joint past its limit; where no bound is active its step is the closed form's.
#
# **Summary.** Motion rate control (79) is the KKT solution of (78) and descends the potential in the null space;
# one linearised step (82) solves (81) but not (80), whose solution IPOPT finds and the re-linearised step reaches
# at the predicted linear rate (E16). Near a singularity (79) grows like $1/\sigma_{\min}$ and does not exist at it
# (E15), while (84) stays bounded. Several regularised tasks (89) — with $J_i$ (E17) — are one stacked least-squares
# problem, their weights setting the compromise. Joint limits are one box on $\dot q$, which only the QP form honours.

# %% [markdown]
# ## Exercises
#
# Each exercise is checked by `qpcontrol.teaching.checkers.check`, which computes the truth with its own code (test data
# from a fixed seed). Replace `None` by your answer and run the cell; `None` prints what is asked.
#
# **Exercise 6.1 (derive and check).** Write `my_motion_rate(J, ydot, W, gradH)`, the motion rate control law (79) (your own: the library's `motion_rate` is imported above).

# %%
from qpcontrol.teaching.checkers import check

check("6.1", None)

# %% [markdown]
# **Exercise 6.2 (change this and predict).** On the two-link arm of 6.3 (links 0.5 and 0.4, $\dot y = (1, 0)$), by what factor does the hard
# law's joint speed grow when the elbow angle $\varepsilon$ shrinks from $10^{-3}$ to $10^{-4}$?

# %%
check("6.2", None)

# %% [markdown]
# **Exercise 6.3 (change this and predict).** For $W = I$, $C = 10^{-4}I$ and $\|\dot y\| = 1$, what is the largest joint speed the regularised
# law (84) can produce, over every $J$?

# %%
check("6.3", None)
