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
# # 5 · The general quadratic loss and its limits
#
# > **What you will learn:** the one loss (69) behind every law of section 3, its five solution forms and its two limits ($C \to 0$: a hard constraint; $W \to 0$: least squares).
# >
# > **What to notice:** where the limits go and what survives of $h$ in each (E14). Sliders: $C$ and $W$ towards their limits.
# > Each notebook ends with exercises that check your answers.
#
# Section 3 of the notes rewrites the classical control laws — pseudo-inverse kinematics, singularity-robust
# IK, prioritised IK, operational space control — as minimisers of **one** loss function. This notebook is
# about that loss (sections 3.1–3.2): its five closed-form solutions, the limits that turn a soft constraint
# into a hard one (or drop the regulariser), ridge regression as a special case, and the hard-constraint
# problem (77) as an explicit QP solved by generic solvers.
#
# Every closed form is checked against an **independent** computation: the loss written as a linear
# least-squares problem and solved by `numpy.linalg.lstsq`, or a dense solve of the KKT system. A failed
# check stops the notebook with an `AssertionError`.

# %%

import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg as sla

from qpcontrol import (
    InputError, Status, build_hard_constraint_qp, build_quadratic_loss_qp,
    build_ridge_regression_qp, hard_constraint_minimizer, quadratic_loss_forms, quadratic_loss_minimizer,
    ridge_regression, solver_tolerance,
)
from qpcontrol.teaching import close, fast_mode, interactive, spd
from qpcontrol.tolerances import EXACT, MID

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: fewer points on each curve
N_POINTS = 9 if FAST else 33
rng = np.random.default_rng(5)


# %% [markdown]
# ## 5.1 The loss (69) and its five solution forms (70)–(74)
#
# For $q\in\mathbb R^n$, $y\in\mathbb R^d$, $J\in\mathbb R^{d\times n}$, symmetric positive definite $W$ and $C$,
#
# $$L(q) = \|q\|_W + \|y - Jq\|_{C^{-1}} - 2h^\top W q, \qquad \|v\|_A := v^\top A v. \tag{69}$$
#
# The regulariser $\|q\|_W$ pulls $q$ to $0$, the second term asks for $Jq \approx y$ with covariance $C$, and
# $-2h^\top Wq$ pulls $q$ towards $h$ (together, $\|q\|_W - 2h^\top Wq = \|q - h\|_W - \|h\|_W$). The gradient
# printed after (69), $\partial L/\partial q = 2q^\top W - 2(y - Jq)^\top C^{-1}J - 2h^\top W$, vanishes at
#
# $$\begin{aligned}
# q^* &= (J^\top C^{-1}J + W)^{-1}(J^\top C^{-1}y + Wh) &(70)\\
#     &= (J^\top C^{-1}J + W)^{-1}J^\top C^{-1}y + [I_n - (J^\top C^{-1}J + W)^{-1}J^\top C^{-1}J]\,h &(71)\\
#     &= (J^\top C^{-1}J + W)^{-1}J^\top C^{-1}(y - Jh) + h &(72)\\
#     &= W^{-1}J^\top(JW^{-1}J^\top + C)^{-1}y + [I_n - W^{-1}J^\top(JW^{-1}J^\top + C)^{-1}J]\,h &(73)\\
#     &= W^{-1}J^\top(JW^{-1}J^\top + C)^{-1}(y - Jh) + h. &(74)
# \end{aligned}$$
#
# (70)–(72) solve an $n\times n$ system, (73)–(74) a $d\times d$ one (the Woodbury identity of section 1 turns
# one into the other), so the cheaper form depends on whether there are more joints or more task rows.
#
# > **Correction to the notes — errata E13** ([docs/errata.md](../docs/errata.md#e13)). The "norm"
# > $\|q\|_W = q^\top Wq$ is the *squared* norm — the gradient and (70)–(74) hold only with the square, and the
# > convention runs through all of section 3 (and the DSL's `sqnorm`). The sentence after (69) also swaps the
# > terms: the constraint term $\|y - Jq\|_{C^{-1}}$ is the *second* one in (69), the regulariser the first.
#
# **The independent check.** Completing the square, $L(q) = \|C^{-1/2}(y - Jq)\|^2 + \|W^{1/2}(q - h)\|^2 - \|h\|_W$
# is an ordinary linear least-squares problem in $q$: stack the two residuals and call `numpy.linalg.lstsq`
# (an orthogonal factorisation, no normal equations, no formula of the notes).

# %%
def loss(q, J, y, W, C, h):
    """Eq. (69), written out (squared norms)."""
    e = y - J @ q
    return q @ W @ q + e @ np.linalg.solve(C, e) - 2 * h @ W @ q


def lstsq_minimizer(J, y, W, C, h):
    """Ground truth: (69) as the least-squares problem || [Lc^-1 J; Lw^T] q - [Lc^-1 y; Lw^T h] ||^2."""
    Lw, Lc = np.linalg.cholesky(W), np.linalg.cholesky(C)  # W = Lw Lw^T, C = Lc Lc^T
    A = np.vstack([sla.solve_triangular(Lc, J, lower=True), Lw.T])
    b = np.concatenate([sla.solve_triangular(Lc, y, lower=True), Lw.T @ h])
    return np.linalg.lstsq(A, b, rcond=None)[0]


for d, n in ((3, 6), (6, 3)):  # more joints than task rows, and the reverse
    J, y, W, C, h = rng.standard_normal((d, n)), rng.standard_normal(d), spd(n, rng), spd(d, rng), rng.standard_normal(n)
    ref = lstsq_minimizer(J, y, W, C, h)
    forms = quadratic_loss_forms(J, y, W, C, h)
    for key, q in forms.as_dict().items():
        close(q, ref)  # each printed form (70) ... (74)
    close(quadratic_loss_minimizer(J, y, W, C, h), ref)
    # the printed gradient against central differences (exact for a quadratic, up to round-off)
    q, step = rng.standard_normal(n), 1e-3
    grad = 2 * W @ q - 2 * J.T @ np.linalg.solve(C, y - J @ q) - 2 * W @ h
    fd = np.array([(loss(q + step * e, J, y, W, C, h) - loss(q - step * e, J, y, W, C, h)) / (2 * step)
                   for e in np.eye(n)])
    close(fd, grad)
    print(f"d = {d}, n = {n}: the five forms agree with lstsq to "
          f"{max(np.abs(v - ref).max() for v in forms.as_dict().values()):.1e}; L(q*) = {loss(ref, J, y, W, C, h):.6f}")

# %% [markdown]
# The same loss as a QP through the project's DSL (`build_quadratic_loss_qp` writes
# `sqnorm(q, W) + sqnorm(y - J @ q, inv(C)) - 2 (W h)' q`), solved by a first-order and an interior-point
# solver; the optimal value must be $L(q^*)$ itself:

# %%
qp = build_quadratic_loss_qp(J, y, W, C, h)
for name in ("osqp", "clarabel"):
    sol = qp.solve(name)
    tol = solver_tolerance(name)
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(sol[qp.variables["q"]], ref, rtol=tol.rtol, atol=tol.atol)
    np.testing.assert_allclose(sol.objective, loss(ref, J, y, W, C, h), rtol=tol.rtol, atol=tol.atol)
    print(f"{name:9s} max |q - q*| = {np.abs(sol[qp.variables['q']] - ref).max():.1e}  (its tier: {tol.name})")

# %% [markdown]
# ## 5.2 The limits: $C \to 0$ (75), $W \to 0$, and $W = \lambda I$, $C = \sigma I$ (76)
#
# **$C \to 0$: the constraint becomes hard.** With $C = cC_0$, $c\to 0$, the forms (73)–(74) tend to
#
# $$q^* = J_W^\sharp y + (I_n - J_W^\sharp J)h = J_W^\sharp(y - Jh) + h,\qquad J_W^\sharp = W^{-1}J^\top(JW^{-1}J^\top)^{-1}, \tag{75}$$
#
# the solution of the hard-constraint problem $\min_q \|q\|_W - 2h^\top Wq$ s.t. $Jq = y$ (77). The ground truth
# for (75) is a dense solve of the KKT system of (77), $\begin{pmatrix}2W & J^\top\\ J & 0\end{pmatrix}
# \begin{pmatrix}q\\ \mu\end{pmatrix} = \begin{pmatrix}2Wh\\ y\end{pmatrix}$. Expanding (74) in $c$ gives the
# first-order error $q^*(c) - q_{75} = -c\,W^{-1}J^\top G^{-1}C_0G^{-1}(y - Jh) + O(c^2)$, $G = JW^{-1}J^\top$, so the
# error must fall **linearly**, with that constant.
#
# > **A condition the notes leave out — errata E15** ([docs/errata.md](../docs/errata.md#e15)). (75) and the
# > solution of (77) need $J$ of full row rank $d \le n$: otherwise $JW^{-1}J^\top$ is singular and $Jq = y$ has no
# > solution for a generic $y$. The library refuses such a $J$ (see 5.4).

# %%
d, n = 2, 5
J, y, W, C0, h = rng.standard_normal((d, n)), rng.standard_normal(d), spd(n, rng), spd(d, rng), rng.standard_normal(n)
KKT = np.block([[2 * W, J.T], [J, np.zeros((d, d))]])
q75 = np.linalg.solve(KKT, np.concatenate([2 * W @ h, y]))[:n]
close(hard_constraint_minimizer(J, y, W, h), q75)

Winv = np.linalg.inv(W)
G = J @ Winv @ J.T
kappa_C = np.linalg.norm(Winv @ J.T @ np.linalg.solve(G, C0 @ np.linalg.solve(G, y - J @ h)))
cs = np.geomspace(1.0, 1e-8, N_POINTS)
err_C = np.array([np.linalg.norm(quadratic_loss_minimizer(J, y, W, c * C0, h) - q75) for c in cs])
assert np.all(np.diff(err_C) < 0), "the soft solution must approach (75) monotonically here"
np.testing.assert_allclose(err_C[-2:] / (cs[-2:] * kappa_C), 1.0, rtol=MID.rtol)  # linear, with the derived constant
print(f"C -> 0: error / (c * constant) at c = {cs[-1]:.0e}: {err_C[-1] / (cs[-1] * kappa_C):.8f}")

# %% [markdown]
# **$W \to 0$: no regulariser.** The notes print $q^* = J_C^\sharp y + (I_n - J_C^\sharp J)h$ and remark that "the cost
# term $h^\top Wq$ has a nullspace effect also in this limit".
#
# > **Corrections to the notes — errata E2 and E14** ([docs/errata.md](../docs/errata.md#e14)). With
# > $J\in\mathbb R^{d\times n}$ the printed $J_C^\sharp = (JC^{-1}J^\top)^{-1}J^\top C^{-1}$ (12) does not type-check; the
# > limit of (70) is $J_C^\sharp = (J^\top C^{-1}J)^{-1}J^\top C^{-1}$ (E2), which exists iff $J$ has full **column**
# > rank ($d \ge n$). Then $J_C^\sharp J = I_n$, so $(I_n - J_C^\sharp J)h = 0$: **$h$ has no effect** in the limit.
# > The nullspace effect exists only when $J$ is column-rank deficient (e.g. $d < n$), where $J_C^\sharp$ does not
# > exist and the limit is the $W_0$-weighted minimum-norm least-squares point around $h$ (E14).
#
# Both cases, with $W = wW_0$, $w \to 0$. For $d \ge n$ two different $h$ give the same limit; for $d < n$ the limit
# $h + L^{-\top}(C^{-1/2}JL^{-\top})^+C^{-1/2}(y - Jh)$ ($W_0 = LL^\top$, computed with `numpy.linalg.pinv`) moves
# with $h$ — in the null space of $J$ only.

# %%
# full column rank (d = 6 > n = 3): the corrected J_C^# y, whatever h is
Jt, yt, W0t, Ct = rng.standard_normal((6, 3)), rng.standard_normal(6), spd(3, rng), spd(6, rng)
Ci = np.linalg.inv(Ct)
JC = np.linalg.solve(Jt.T @ Ci @ Jt, Jt.T @ Ci)  # corrected (12)
close(JC @ Jt, np.eye(3))  # a left inverse: the "nullspace term" (I - J_C^# J) h vanishes identically
ws = np.geomspace(1.0, 1e-8, N_POINTS)
err_W = {}
for label, ht in (("h_1", rng.standard_normal(3)), ("h_2", 10 * rng.standard_normal(3))):
    err_W[label] = np.array([np.linalg.norm(quadratic_loss_minimizer(Jt, yt, w * W0t, Ct, ht) - JC @ yt) for w in ws])
    kappa_W = np.linalg.norm(np.linalg.solve(Jt.T @ Ci @ Jt, W0t @ (ht - JC @ yt)))  # first-order constant (E14)
    np.testing.assert_allclose(err_W[label][-2:] / (ws[-2:] * kappa_W), 1.0, rtol=MID.rtol)

# column-rank deficient (d = 2 < n = 4): the limit depends on h, in the null space of J
Jw, yw, W0w, Cw = rng.standard_normal((2, 4)), rng.standard_normal(2), spd(4, rng), spd(2, rng)
L, Lc = np.linalg.cholesky(W0w), np.linalg.cholesky(Cw)
LinvT = np.linalg.inv(L).T


def limit_rank_deficient(h):
    B = sla.solve_triangular(Lc, Jw @ LinvT, lower=True)  # C^-1/2 J W0^-1/2
    return h + LinvT @ np.linalg.pinv(B) @ sla.solve_triangular(Lc, yw - Jw @ h, lower=True)


h1, h2 = rng.standard_normal(4), rng.standard_normal(4)
lim1, lim2 = limit_rank_deficient(h1), limit_rank_deficient(h2)
err_def = np.array([np.linalg.norm(quadratic_loss_minimizer(Jw, yw, w * W0w, Cw, h1) - lim1) for w in ws])
close(quadratic_loss_minimizer(Jw, yw, ws[-1] * W0w, Cw, h2), lim2, MID)
assert np.linalg.norm(lim2 - lim1) > 0.1, "h moves the limit ..."
close(Jw @ lim2, Jw @ lim1)  # ... only in the null space of J: the task part is the same
print(f"W -> 0, d >= n: limit independent of h (errors {err_W['h_1'][-1]:.1e}, {err_W['h_2'][-1]:.1e} at w = {ws[-1]:.0e});"
      f" d < n: |limit(h_2) - limit(h_1)| = {np.linalg.norm(lim2 - lim1):.3f}, same J q")

# %% [markdown]
# **Try it: $C$ and $W$ towards their limits**, in the plane ($n = 2$) so that everything can be seen. Left slider,
# $C = cC_0$ with one task row ($d = 1$): the line is $Jq = y$, the ellipses are level sets of $\|q - h\|_W$. What to
# notice: for large $c$ the task hardly matters and $q^*$ sits near $h$; as $c \to 0$ it slides along the dashed path
# onto the line, to the point (75) where an ellipse touches it. Right slider, $W = wW_0$ with three task rows ($d = 3 > n$):
# three lines that do not meet, and the least-squares point $J_C^\sharp y$ of (12, corrected). As $w \to 0$ the minimiser
# leaves $h$ and ends at that point, for *either* $h$ — the two paths end together (E14). Every frame's point is (69)'s
# minimiser by the whitened `lstsq` of 5.1.

# %%
J1d, y1d, W2, C1d, h2d = np.array([[1.0, 2.0]]), np.array([1.5]), np.array([[2.0, 0.6], [0.6, 1.0]]), np.eye(1), np.array([-0.6, -0.4])
J3d, y3d, C3d = np.array([[1.0, 0.2], [0.3, 1.0], [1.0, -1.0]]), np.array([1.0, 1.2, -0.6]), np.diag([0.5, 1.0, 2.0])
h_pair = (np.array([-0.8, -0.6]), np.array([1.6, -0.9]))
C_VALUES = tuple(10.0 ** np.arange(1, -5, -1.0))
W_VALUES = tuple(10.0 ** np.arange(1, -5, -1.0))
q75_2d = hard_constraint_minimizer(J1d, y1d, W2, h2d)
JC_3d = np.linalg.solve(J3d.T @ np.linalg.solve(C3d, J3d), J3d.T @ np.linalg.inv(C3d))
grid_c = np.geomspace(1e2, 1e-6, 60)
grid_w = np.geomspace(1e2, 1e-6, 60)
path_c = np.array([lstsq_minimizer(J1d, y1d, W2, c * C1d, h2d) for c in grid_c])
paths_w = [np.array([lstsq_minimizer(J3d, y3d, w * W2, C3d, hp) for w in grid_w]) for hp in h_pair]
close(path_c[-1], q75_2d, MID)                       # C -> 0: the constrained point (75)
for path in paths_w:
    close(path[-1], JC_3d @ y3d, MID)                # W -> 0: the least-squares point, whatever h is
xs_, ys_ = np.meshgrid(np.linspace(-2, 2.5, 200), np.linspace(-2, 2.5, 200))


def level_sets(ax, W_, h_):
    d_ = np.stack([xs_ - h_[0], ys_ - h_[1]], axis=-1)
    ax.contour(xs_, ys_, np.einsum("...i,ij,...j->...", d_, W_, d_), levels=[0.25, 1, 2.25, 4, 6.25], colors="tab:grey",
               linewidths=0.6)


def draw_C(fig, c):
    ax = fig.subplots()
    level_sets(ax, W2, h2d)
    t = np.linspace(-2, 2.5, 2)
    ax.plot(t, (y1d[0] - J1d[0, 0] * t) / J1d[0, 1], "k", lw=1.5, label="$Jq = y$")
    ax.plot(*path_c.T, "--", color="tab:blue", lw=1, label="$q^*(c)$, all $c$")
    q = lstsq_minimizer(J1d, y1d, W2, c * C1d, h2d)
    ax.plot(*q, "o", color="tab:blue", ms=8, label=f"$q^*$ at c = {c:g}")
    ax.plot(*q75_2d, "*", color="tab:red", ms=12, label="(75): the limit $c \\to 0$")
    ax.plot(*h2d, "s", color="tab:green", ms=7, label="$h$")
    ax.set(xlim=(-2, 2.5), ylim=(-2, 2.5), aspect="equal", xlabel="$q_1$", ylabel="$q_2$",
           title=f"C = c C₀: distance to (75) {np.linalg.norm(q - q75_2d):.2e}")
    ax.legend(fontsize=7, loc="upper right")


def draw_W(fig, w):
    ax = fig.subplots()
    t = np.linspace(-2, 2.5, 2)
    for i in range(3):
        ax.plot(t, (y3d[i] - J3d[i, 0] * t) / J3d[i, 1], "k", lw=1, label="the three task rows" if i == 0 else None)
    for hp, path, color in zip(h_pair, paths_w, ("tab:blue", "tab:purple")):
        ax.plot(*path.T, "--", color=color, lw=1)
        ax.plot(*lstsq_minimizer(J3d, y3d, w * W2, C3d, hp), "o", color=color, ms=8)
        ax.plot(*hp, "s", color=color, ms=7, label=f"h = ({hp[0]:g}, {hp[1]:g}) and its $q^*(w)$")
    ax.plot(*(JC_3d @ y3d), "*", color="tab:red", ms=12, label=r"$J_C^\sharp y$ (12, corrected)")
    ax.set(xlim=(-2, 2.5), ylim=(-2, 2.5), aspect="equal", xlabel="$q_1$", ylabel="$q_2$", title=f"W = w W₀, w = {w:g}")
    ax.legend(fontsize=7, loc="upper left")


display(interactive(draw_C, C_VALUES, name="c (C = c C₀)", default=1.0, figsize=(5.0, 4.6),
                    alt="the minimiser of (69) in the plane for the chosen task covariance"))
interactive(draw_W, W_VALUES, name="w (W = w W₀)", default=1.0, figsize=(5.0, 4.6),
            alt="the minimiser of (69) in the plane for the chosen regulariser weight")

# %% [markdown]
# **$W = \lambda I_n$ and $C = \sigma I_d$** are not limits but identities at finite values (76):
#
# $$W = \lambda I_n:\ q^* = J^\top(JJ^\top + \lambda C)^{-1}y + [I_n - J^\top(JJ^\top + \lambda C)^{-1}J]h,\qquad
#   C = \sigma I_d:\ q^* = (J^\top J + \sigma W)^{-1}J^\top y + [I_n - (J^\top J + \sigma W)^{-1}J^\top J]h. \tag{76}$$

# %%
lam, sigma = 0.3, 2.5
K76 = J.T @ np.linalg.inv(J @ J.T + lam * C0)
close(K76 @ y + (np.eye(n) - K76 @ J) @ h, lstsq_minimizer(J, y, lam * np.eye(n), C0, h))
L76 = np.linalg.inv(J.T @ J + sigma * W) @ J.T
close(L76 @ y + (np.eye(n) - L76 @ J) @ h, lstsq_minimizer(J, y, W, sigma * np.eye(d), h))

fig, axs = plt.subplots(1, 3, figsize=(13, 3.6), sharey=True)
axs[0].loglog(cs, err_C, "o-", label=r"$\|q^*(c) - q_{75}\|$")
axs[0].loglog(cs, kappa_C * cs, "k--", lw=1, label="first-order prediction")
axs[0].set(xlabel="$c$  ($C = cC_0$)", ylabel="distance to the limit", title=r"$C \to 0$: eq. (75), $d < n$")
for label, style in (("h_1", "o-"), ("h_2", "s--")):
    axs[1].loglog(ws, err_W[label], style, label=f"${label}$")
axs[1].set(xlabel="$w$  ($W = wW_0$)", title=r"$W \to 0$, $d > n$: $J_C^\sharp y$ for every $h$ (E14)")
axs[2].loglog(ws, err_def, "o-", label=r"$h_1$")
axs[2].set(xlabel="$w$  ($W = wW_0$)", title=r"$W \to 0$, $d < n$: the limit moves with $h$")
for ax in axs:
    ax.loglog(cs, 1e-2 * cs, ":", color="grey", label="slope 1")
    ax.legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# All three distances fall with slope 1: the soft solution is within $O(c)$ (or $O(w)$) of its limit.
#
# ## 5.3 Ridge regression (section 3.2)
#
# Fitting $d$ samples $(x_k, y_k)$ by $y \approx X\beta$ with the ridge $\lambda\|\beta\|$,
# $L = \|y - X\beta\| + \lambda\|\beta\|$, is (69) with $q \to \beta$, $J \to X$, $C \to I_d$, $W \to \lambda I_n$, $h \to 0$, so
# (76) gives the notes' $\beta^* = X^\top(XX^\top + \lambda I_d)^{-1}y$ — equal to the primal form
# $(X^\top X + \lambda I_n)^{-1}X^\top y$ (`ridge_regression` picks the smaller system). The ground truth is `lstsq`
# on the augmented system $\begin{pmatrix}X\\ \sqrt\lambda I\end{pmatrix}\beta \approx \begin{pmatrix}y\\0\end{pmatrix}$.
#
# Here: 15 noisy samples of a smooth curve on an even grid, fitted by Legendre polynomials up to degree 13
# ($n = 14$). Along the **regularisation path** $\lambda = 10^{-7}\dots10^{5}$, $\beta(\lambda)$ goes from the
# least-squares fit ($\lambda\to 0$; $X$ has full column rank, so the limit exists — the $W \to 0$ limit above)
# to $\beta \approx X^\top y/\lambda \to 0$ ($\lambda \to \infty$). Both ends are checked with their first-order terms,
# from the series $(X^\top X + \lambda I)^{-1} = \sum_k (-\lambda)^k (X^\top X)^{-k-1}$ (and its counterpart in $1/\lambda$):
# $\beta(\lambda) - \beta_{\rm LS} = -\lambda(X^\top X)^{-1}\beta_{\rm LS} + \dots$ and
# $\lambda\beta(\lambda) - X^\top y = -X^\top XX^\top y/\lambda + \dots$, where the remainder is at most $r/(1-r)$ times the
# first-order term, $r = \lambda/\lambda_{\min}(X^\top X)$ (resp. $\lambda_{\max}(X^\top X)/\lambda$).

# %%
x_data = np.linspace(-1, 1, 15)
y_data = np.sin(2.5 * x_data) + 0.5 * x_data**2 + 0.15 * rng.standard_normal(x_data.size)
DEGREE = 13
X = np.polynomial.legendre.legvander(x_data, DEGREE)  # (15, 14)
lams = np.geomspace(1e-7, 1e5, 3 * N_POINTS)


def ridge_lstsq(X, y, lam):
    k = X.shape[1]
    return np.linalg.lstsq(np.vstack([X, np.sqrt(lam) * np.eye(k)]), np.concatenate([y, np.zeros(k)]), rcond=None)[0]


path = np.array([ridge_regression(X, y_data, lam) for lam in lams])  # primal form here (n = 14 < d = 15)
err_dual, cond_dual = [], []
for lam, beta in zip(lams, path):
    close(beta, ridge_lstsq(X, y_data, lam))
    dual = ridge_regression(X, y_data, lam, form="dual")  # the notes' form X'(XX' + lam I)^-1 y
    err_dual.append(np.linalg.norm(dual - beta) / np.linalg.norm(beta))
    cond_dual.append(np.linalg.cond(X @ X.T + lam * np.eye(X.shape[0])))
    if cond_dual[-1] * np.finfo(float).eps <= EXACT.rtol:  # where the (15, 15) system is well conditioned
        close(dual, beta)
err_dual, cond_dual = np.array(err_dual), np.array(cond_dual)

beta_ls = np.linalg.lstsq(X, y_data, rcond=None)[0]
XtX, Xty = X.T @ X, X.T @ y_data
ev = np.linalg.eigvalsh(XtX)
small = np.linalg.norm(path[0] - beta_ls) / np.linalg.norm(lams[0] * np.linalg.solve(XtX, beta_ls))
large = np.linalg.norm(lams[-1] * path[-1] - Xty) / np.linalg.norm(XtX @ Xty / lams[-1])
# the series in lam (X'X)^-1 (resp. X'X / lam) bounds the rest by r / (1 - r) of the first-order term
r_small, r_large = lams[0] / ev[0], ev[-1] / lams[-1]
assert abs(small - 1) <= r_small / (1 - r_small) and abs(large - 1) <= r_large / (1 - r_large), (small, large)
print(f"cond(X) = {np.linalg.cond(X):.1f}; first-order terms at the ends of the path: {small:.8f} "
      f"(bound on the rest {r_small:.1e}), {large:.8f} (bound {r_large:.1e})")

# the same fit as a QP, on two solvers (an interior-point and a first-order one)
lam_mid = 1e-2
qp_r = build_ridge_regression_qp(X, y_data, lam_mid)
for name in ("piqp", "osqp"):
    sol = qp_r.solve(name)
    tol = solver_tolerance(name)
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(sol[qp_r.variables["beta"]], ridge_lstsq(X, y_data, lam_mid), rtol=tol.rtol, atol=tol.atol)

# %% [markdown]
# When there are fewer samples than features ($d < n$, here 8 random samples of 20 features), $X^\top X$ is
# singular and only the notes' (dual) form stays a small well-posed system; as $\lambda\to 0$ it tends to the
# **minimum-norm interpolant** $X^+y$ — this is the $C\to 0$ limit (75) with $W = I$, $h = 0$, $J_W^\sharp = X^+$.

# %%
Xw, yw8 = rng.standard_normal((8, 20)), rng.standard_normal(8)
err_wide = []
for lam in lams[: 2 * N_POINTS]:
    beta = ridge_regression(Xw, yw8, lam)
    close(beta, ridge_lstsq(Xw, yw8, lam))
    err_wide.append(np.linalg.norm(beta - np.linalg.pinv(Xw) @ yw8))
assert np.all(np.diff(err_wide) > 0) and err_wide[0] < 1e-5 * np.linalg.norm(np.linalg.pinv(Xw) @ yw8)

fig, axs = plt.subplots(2, 2, figsize=(12, 7.5))
ax = axs[0, 0]
ax.semilogx(lams, path, lw=1)
ax.plot(np.full(beta_ls.size, lams[0]), beta_ls, "k.", label=r"$\beta_{\rm LS}$")
ax.set(xlabel=r"$\lambda$", ylabel=r"$\beta_j(\lambda)$", title="regularisation path (Legendre coefficients)")
ax.legend(fontsize=8)
ax = axs[0, 1]
ax.loglog(lams, np.linalg.norm(path - beta_ls, axis=1), label=r"$\|\beta(\lambda) - \beta_{\rm LS}\|$")
ax.loglog(lams, np.linalg.norm(path, axis=1), label=r"$\|\beta(\lambda)\|$")
ax.loglog(lams, np.linalg.norm(Xty) / lams, "k--", lw=1, label=r"$\|X^\top y\|/\lambda$")
ax.loglog(lams[: 2 * N_POINTS], err_wide, label=r"wide $X$: $\|\beta(\lambda) - X^+y\|$")
ax.set(xlabel=r"$\lambda$", ylim=(1e-8, 1e4), title="both ends of the path")
ax.legend(fontsize=7)
ax = axs[1, 0]
xs = np.linspace(-1, 1, 300)
ax.plot(x_data, y_data, "ko", ms=4, label="samples")
for lam in (1e-7, 1e-2, 1e1):
    ax.plot(xs, np.polynomial.legendre.legvander(xs, DEGREE) @ ridge_regression(X, y_data, lam), label=rf"$\lambda = {lam:g}$")
ax.set(ylim=(-2, 2), xlabel="$x$", title="the fitted curves")
ax.legend(fontsize=8)
ax = axs[1, 1]
ax.loglog(lams, np.maximum(err_dual, 1e-17), "o", ms=3, label="dual form (notes) vs primal, relative")
ax.loglog(lams, cond_dual * np.finfo(float).eps, "k--", lw=1, label=r"cond$(XX^\top + \lambda I)\cdot u$")
ax.axhline(EXACT.rtol, color="grey", lw=0.8, ls=":", label="EXACT tier")
ax.set(xlabel=r"$\lambda$", title=r"the $d\times d$ form when $d > n$")
ax.legend(fontsize=7)
plt.tight_layout()
plt.show()

# %% [markdown]
# With $\lambda = 10^{-7}$ the fit nearly interpolates the noise; the ridge trades that for smoothness.
#
# The notes' form $X^\top(XX^\top + \lambda I_d)^{-1}y$ is exact algebra, but with more samples than features
# ($d > n$) its $d\times d$ matrix $XX^\top$ has rank $n < d$, so $XX^\top + \lambda I$ has a condition number that grows
# like $1/\lambda$, and the computed $\beta$ loses digits as $\lambda\to 0$ — up to cond$\cdot u$ ($u$ the unit round-off;
# bottom right, where it is compared with the primal form at the `EXACT` tier only where cond$\cdot u \le 10^{-10}$). Pick the form with the smaller system, as `ridge_regression` does — the same choice
# as between (72) and (74). In the
# Bayesian reading of the notes, $\lambda\|\beta\|$ is the prior $\propto\exp\{-\frac12\lambda\|\beta\|\}$ and
# $\beta^*$ the MAP estimate under the likelihood $\exp\{-\frac12\|y - X\beta\|\}$.
#
# ## 5.4 The hard-constraint problem (77) as a QP
#
# $$\operatorname*{argmin}_q\ \|q\|_W - 2h^\top Wq \quad\text{such that}\quad y = Jq \tag{77}$$
#
# `build_hard_constraint_qp` writes (77) with the DSL (an equality-constrained QP); any solver that takes equality
# constraints solves it — here an interior-point QP solver, an ADMM one and the NLP solver IPOPT — and each answer
# must match the dense KKT solve at that solver's tolerance tier. (Every installed solver, with the errors against
# their tiers, is in the appendix notebook `10_appendix_solver_checks`.)

# %%
qp77 = build_hard_constraint_qp(J, y, W, h)
qv = qp77.variables["q"]
for name in ("clarabel", "osqp", "casadi:ipopt"):
    sol = qp77.solve(name)
    tol = solver_tolerance(name)
    assert sol.status == Status.OPTIMAL, f"{name}: {sol.status} {sol.message}"
    np.testing.assert_allclose(sol[qv], q75, rtol=tol.rtol, atol=tol.atol, err_msg=name)
    close(J @ sol[qv], y, tol)  # the hard constraint holds
    print(f"{name:13s} max |q - q75| = {np.abs(sol[qv] - q75).max():.1e} (tier {tol.name})")

# %% [markdown]
# And the condition of E15: a rank-deficient $J$ (two parallel task rows) has no hard-constraint solution for a
# generic $y$; the library says so and points to the soft law (69) with a small $C$ instead.

# %%
J_bad = np.vstack([J[0], 2 * J[0]])
try:
    hard_constraint_minimizer(J_bad, y, W, h)
except InputError as exc:
    message = str(exc)
else:
    raise AssertionError("a rank-deficient J must be refused")
assert "rank 1 < 2" in message and "quadratic_loss_minimizer" in message, message
print(message)

# %% [markdown]
# **Summary.** The five printed forms (70)–(74) are one minimiser of (69), with squared norms (E13); the
# $C\to 0$ limit is (75) at rate $c$ when $J$ has full row rank (E15), the $W\to 0$ limit is the corrected
# $J_C^\sharp y$ (E2) and ignores $h$ unless $J$ is column-rank deficient (E14); (76) holds at finite
# $\lambda,\sigma$; ridge regression is (76) with $C = I$, and its path runs from least squares to $X^\top y/\lambda$.
# The hard-constraint problem (77) gives (75) as a QP (on every installed solver: appendix).

# %% [markdown]
# ## Exercises
#
# Each exercise is checked by `qpcontrol.teaching.checkers.check`, which computes the truth with its own code (test data
# from a fixed seed). Replace `None` by your answer and run the cell; `None` prints what is asked.
#
# **Exercise 5.1 (derive and check).** Write `q_star(J, y, W, C, h)`, the minimiser of (69) in the form (74) (one $d\times d$ solve).

# %%
from qpcontrol.teaching.checkers import check

check("5.1", None)

# %% [markdown]
# **Exercise 5.2 (change this and predict).** For small $c$, the soft solution approaches (75) at first order. If $c$ shrinks tenfold, by what
# factor does the error shrink?

# %%
check("5.2", None)

# %% [markdown]
# **Exercise 5.3 (change this and predict).** With $J$ of full column rank ($d \ge n$), how far does the $W \to 0$ limit move when $h$ changes
# (E14)? Answer with a number.

# %%
check("5.3", None)
