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
# # 7 · Prioritised inverse kinematics and the $\varepsilon \to 0$ limit
#
# > **What you will learn:** strict task priorities: the recursion (93)–(94), the hierarchical QP with joint limits, and the $\varepsilon$-limit of the regularised law.
# >
# > **What to notice:** the pseudo-inverse must be $W$-weighted (E19); the notes' schedule converges to a damped last task, the corrected one to the hierarchy (E22, E23). Sliders: $\varepsilon$, the exponent of $W$, the schedule.
# > Each notebook ends with exercises that check your answers.
#
# Section 3.6 of the notes: instead of weighting several tasks against each other (notebook 6, eq. 89), impose a
# **strict hierarchy** — task 1 as well as possible, task 2 as well as possible *given* task 1, and so on. The
# classical recursion (93)–(94) projects each task into the null space of the tasks above it. The notes then claim
# that the hierarchy is the limit of the regularised law (89) with task covariances $C_i = \varepsilon^{m-i}I$,
# $\varepsilon \to 0$.
#
# This notebook computes the hierarchy three ways — the recursion (`prioritized_ik`), a sequence of QPs through the
# DSL (`solve_hierarchical`, which can also take joint limits), and a brute-force lexicographic solve written here
# with `scipy` null spaces — and then tests the limit claim, which holds only with a corrected schedule.

# %%
from fractions import Fraction

import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg as sla

from qpcontrol import (
    QP, HierarchyLevel, JointLimits, Status, between, eps_limit, eps_regularized_ik,
    eps_schedule, prioritized_ik, solve_hierarchical, solver_tolerance, sqnorm,
)
from qpcontrol.teaching import close, fast_mode, interactive
from qpcontrol.tolerances import EXACT, MID

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: fewer values of eps
EPS = 2.0 ** -np.arange(4, 27, 2 if FAST else 1)  # 2^-4 ... 2^-26, powers of two: exact in rational arithmetic
rng = np.random.default_rng(7)



def integer(*shape):
    """Small integers: rows built from them are exactly dependent in floating point, too."""
    return rng.integers(-3, 4, size=shape).astype(float)


def lexicographic(Js, ys, W, h):
    """Brute-force ground truth, written independently of the library.

    Level i: the minimum-norm least-squares correction in the null space Z of the tasks above (scipy's pinv with an
    absolute cut 1e-10 ||J_i||, so that a task that depends on higher ones is not "inverted" on round-off); then
    Z <- null_space of all Jacobians so far (scipy); last, min ||x - h||_W over what is left, by a dense solve.
    """
    n = W.shape[0]
    x, Z = np.zeros(n), np.eye(n)
    for i, (J, y) in enumerate(zip(Js, ys)):
        if Z.shape[1]:
            x = x + Z @ (sla.pinv(J @ Z, atol=EXACT.rtol * np.linalg.norm(J, 2), rtol=0.0) @ (y - J @ x))
        Z = sla.null_space(np.vstack(Js[: i + 1]))
    if Z.shape[1]:
        x = x + Z @ np.linalg.solve(Z.T @ W @ Z, Z.T @ W @ (h - x))
    return x


# %% [markdown]
# ## 7.1 The recursive projection (93)–(94)
#
# With $N_0 = I$, $\dot q_0 = 0$ and for $i = 1,\dots,m$:
#
# $$\bar J_i = J_iN_{i-1},\qquad \dot q_i = \dot q_{i-1} + \bar J_i^\sharp(\dot y_i - J_i\dot q_{i-1}),\qquad
#   N_i = N_{i-1} - \bar J_i^\sharp\bar J_i, \tag{93}$$
#
# $$\dot q^* = \dot q_m + N_mh. \tag{94}$$
#
# Three tasks on a 7-joint robot, written as Jacobians with small integer entries so that the **conflicts are exact**:
# one row of task 2 is a combination of rows of task 1 (with an inconsistent target), and one row of task 3 a
# combination of rows of tasks 1 and 2. Task 1 has full row rank. The metric $W$ is not the identity.
#
# > **Corrections to the notes — errata E19, E20, E21** ([docs/errata.md](../docs/errata.md#e19)). The notes leave
# > $\bar J_i^\sharp$ unspecified. The recursion gives the lexicographic optimum, with $\|\dot q^* - h\|_W$ minimal as (94)
# > intends, only with the **$W$-weighted Moore–Penrose** inverse $\bar J^{\sharp W} = W^{-1/2}(\bar JW^{-1/2})^+$; then $N_i$ is a
# > $W$-orthogonal projector ($N_i^2 = N_i$, $WN_i = N_i^\top W$), not a symmetric one (E19). Under conflict $\bar J_i$
# > loses rank, so (11), $W^{-1}\bar J^\top(\bar JW^{-1}\bar J^\top)^{-1}$, does not exist, and the rank cut must be taken relative
# > to the unprojected $J_i$ (E20). "The first task is fulfilled exactly" needs $J_1$ of full row rank; the text's
# > $\dot x_i$ are the task variables $\dot y_i$ (E21).

# %%
n = 7
J1 = integer(3, n)
J2 = integer(3, n)
J2[0] = J1[0] - 2 * J1[2]  # conflicts with task 1
J3 = integer(2, n)
J3[1] = J1[1] + J2[2]      # conflicts with tasks 1 and 2
Js = [J1, J2, J3]
ys = [rng.standard_normal(3), rng.standard_normal(3), rng.standard_normal(2)]
B = rng.standard_normal((n, n))
W = B @ B.T / n + np.eye(n)
h = rng.standard_normal(n)

sol = prioritized_ik(Js, ys, W, h)
ref = lexicographic(Js, ys, W, h)
close(sol.dq, ref, scale=10)
assert sol.ranks == (3, 2, 1), sol.ranks  # each conflict costs its task one direction
close(J1 @ sol.dq, ys[0])  # task 1 exactly (full row rank)
res2 = J2 @ sol.dq - ys[1]
assert np.linalg.norm(res2) > 0.1, "task 2 cannot be met: it conflicts with task 1"
# ... but as well as possible given task 1: no velocity that keeps task 1 exact does better
Z1 = sla.null_space(J1)
best2 = np.linalg.lstsq(J2 @ Z1, ys[1] - J2 @ sol.dq, rcond=None)[0]
close(np.linalg.norm(J2 @ (sol.dq + Z1 @ best2) - ys[1]), np.linalg.norm(res2), scale=10)

# the projectors: idempotent, W-orthogonal, annihilating the tasks above
for i, N in enumerate(sol.N[1:], start=1):
    close(N @ N, N, scale=10)
    close(W @ N, N.T @ W, scale=10)
    for J in Js[:i]:
        close(J @ N, np.zeros_like(J), scale=10)
print("task errors |J_i dq - y_i|:", [f"{np.linalg.norm(J @ sol.dq - y):.3f}" for J, y in zip(Js, ys)],
      "| ranks of J̄_i:", sol.ranks, "| null space left:", sol.nullity)

# %% [markdown]
# **E19 in numbers.** Run the recursion with numpy's Euclidean `pinv` instead: the tasks get the same values (each
# level's least-squares set is the same), but the final point is not the $W$-closest to $h$. **E20 in numbers.**
# $\bar J_2 W^{-1}\bar J_2^\top$, the matrix (11) would invert, is singular; and for a task that lies *entirely* in the row
# space of the tasks above, $\bar J_i$ is pure round-off ($\sim 10^{-16}$): numpy's `pinv`, which cuts relative to the
# largest singular value of $\bar J_i$ itself, inverts that noise.

# %%
def recursion(Js, ys, pinv):
    N, dq = np.eye(n), np.zeros(n)
    for J, y in zip(Js, ys):
        P = pinv(J @ N)
        dq, N = dq + P @ (y - J @ dq), N - P @ (J @ N)
    return dq, N


dq_eu, N_eu = recursion(Js, ys, lambda M: np.linalg.pinv(M, rcond=EXACT.rtol))
euclid = dq_eu + N_eu @ h
for J in Js:
    close(J @ euclid, J @ ref, scale=10)  # same task values ...
cost = lambda x: (x - h) @ W @ (x - h)  # noqa: E731
assert cost(euclid) > cost(ref) * (1 + MID.rtol), "... but a worse ||dq - h||_W"

Jbar2 = J2 @ sol.N[1]
gram = Jbar2 @ np.linalg.solve(W, Jbar2.T)
ev = np.linalg.eigvalsh(gram)
assert ev[0] < EXACT.rtol * ev[-1], "(11) would invert a singular matrix"

J_dep = integer(2, 3) @ J1  # task 2' lies in the row space of task 1: no freedom left for it
dq_np, _ = recursion([J1, J_dep, J3], ys[:1] + [rng.standard_normal(2), ys[2]], np.linalg.pinv)
good = prioritized_ik([J1, J_dep, J3], ys[:1] + [np.zeros(2), ys[2]], W).dq
print(f"||dq - h||_W^2: W-weighted {cost(ref):.4f}, Euclidean pinv {cost(euclid):.4f}; eigenvalues of J̄_2 W^-1 J̄_2': "
      f"{ev[0]:.1e} ... {ev[-1]:.1e}; dependent task with numpy's pinv: |dq| = {np.linalg.norm(dq_np):.1e} "
      f"(with the relative cut: {np.linalg.norm(good):.2f})")
assert np.linalg.norm(dq_np) > 1e6 * np.linalg.norm(good), "numpy's relative cut should invert round-off here"

# %% [markdown]
# **How much E19 matters depends on $W$.** With the mild metric above the Euclidean inverse costs a fraction of a
# percent in $\|\dot q - h\|_W^2$. With a strongly anisotropic metric — joint weights spread over four decades, as
# between a heavy shoulder and a light wrist — the same recursion with numpy's `pinv` lands several times further
# from $h$, while the task values are again identical. The simplest statement of the fix (E19): use (11) with the
# Moore–Penrose $^+$ in place of $^{-1}$, $\bar J^{\sharp W} = W^{-1}\bar J^\top(\bar JW^{-1}\bar J^\top)^+$, which equals
# $W^{-1/2}(\bar JW^{-1/2})^+$ and exists under conflict too.

# %%
# diagonal joint weights from 1e-2 to 1e2 in a shuffled order (own generator: the later cells' data stay as they were)
W_aniso = np.diag(np.random.default_rng(0).permutation(np.geomspace(1e-2, 1e2, n)))
ref_a = lexicographic(Js, ys, W_aniso, h)
dq_eu_a, N_eu_a = recursion(Js, ys, lambda M: np.linalg.pinv(M, rcond=EXACT.rtol))
euclid_a = dq_eu_a + N_eu_a @ h
cost_a = lambda x: (x - h) @ W_aniso @ (x - h)  # noqa: E731
for J in Js:
    close(J @ euclid_a, J @ ref_a, scale=1e3)  # the same task values
close(prioritized_ik(Js, ys, W_aniso, h).dq, ref_a, scale=1e4)
Wi = np.linalg.inv(W_aniso)
plus_form = lambda M: Wi @ M.T @ np.linalg.pinv(M @ Wi @ M.T, rcond=EXACT.rtol)  # noqa: E731  (11) with + for -1
dq_p, N_p = recursion(Js, ys, plus_form)
close(dq_p + N_p @ h, ref_a, scale=1e4)
ratio_a = cost_a(euclid_a) / cost_a(ref_a)
assert ratio_a > 5.0, ratio_a  # measured 5.6 on this data
print(f"anisotropic W (joint weights 1e-2 ... 1e2): ||dq - h||_W^2 W-weighted {cost_a(ref_a):.4f}, Euclidean pinv "
      f"{cost_a(euclid_a):.4f}: {ratio_a:.1f} times larger; (11) with + reproduces the W-weighted answer")

# %% [markdown]
# ## 7.2 The hierarchical QP: the same hierarchy, with joint limits
#
# `solve_hierarchical` solves one QP per level through the DSL: level $k$ minimises $\|J_k\dot q - \dot y_k\|^2$ over
# the optimal set of the levels above (parametrised by a null-space basis, so no rank-deficient equality is ever
# handed to a solver), and a last level minimises $\|\dot q - h\|_W$. Without inequalities it is (93)–(94), on any
# solver:

# %%
levels = [HierarchyLevel(J, y, name=f"task {i + 1}") for i, (J, y) in enumerate(zip(Js, ys))]
for name in ("osqp", "clarabel", "daqp", "piqp", "quadprog", "kkt"):
    res = solve_hierarchical(levels, name, W=W, h=h)
    tol = solver_tolerance(name)
    close(res.dq, ref, tol, scale=10)
    assert res.ranks == (3, 2, 1) and res.final.status == "optimal"
    print(f"{name:9s} max |dq - brute force| = {np.abs(res.dq - ref).max():.1e}  (tier {tol.name})")

# %% [markdown]
# **With joint limits** the closed form has nothing to offer; the hierarchical QP takes a hard box
# $\mathrm{lo}\le\dot q\le\mathrm{hi}$ at every level (`limits=JointLimits(...)`; here a velocity box of $\pm 1$ and two joints
# close to their position limits). The independent check certifies the answer level by level, as a lexicographic
# optimum is defined: level $k$'s optimal value over $\{\text{box}\} \cap \{J_j\dot q = J_j\dot q^*,\ j < k\}$ — a separate
# QP written here with the DSL on a `scipy` null-space basis and solved by Clarabel — must equal the value at
# $\dot q^*$; and the last level's unique minimiser over that set must be $\dot q^*$ itself.

# %%
Jf = [rng.standard_normal((2, 6)), rng.standard_normal((2, 6)), rng.standard_normal((1, 6))]
yf = [3.0 * rng.standard_normal(2), 3.0 * rng.standard_normal(2), 3.0 * rng.standard_normal(1)]
q_now = np.array([1.3, -1.35, 0.2, -0.4, 0.5, 0.0])
box = JointLimits(dq_min=-np.ones(6), dq_max=np.ones(6), q_min=np.full(6, -1.5), q_max=np.full(6, 1.5), dt=0.5)
Wf, hf = np.eye(6) + 0.2 * np.ones((6, 6)), rng.standard_normal(6)
lo, hi = box.box(6, q_now)
closed = prioritized_ik(Jf, yf, Wf, hf).dq
assert np.any(closed > hi + 0.1) or np.any(closed < lo - 0.1), "the closed form breaks the limits"
levels_f = [HierarchyLevel(J, y) for J, y in zip(Jf, yf)]


def certify(dq, tol):
    """Each level's optimum over box ∩ {J_j x = J_j dq, j < k} (DSL + Clarabel), then the final argmin."""
    values = []
    for k in range(len(Jf) + 1):
        Z = sla.null_space(np.vstack(Jf[:k])) if k else np.eye(6)
        p = QP()
        u = p.variable("u", Z.shape[1])
        x = dq + Z @ u
        p.minimize(sqnorm(Jf[k] @ x - yf[k]) if k < len(Jf) else sqnorm(x - hf, Wf))
        p.subject_to(between(lo, x, hi))
        s = p.solve("clarabel")
        assert s.status == Status.OPTIMAL, s.message
        if k < len(Jf):
            at_dq = float(np.sum((Jf[k] @ dq - yf[k]) ** 2))
            np.testing.assert_allclose(at_dq, s.objective, rtol=tol.rtol * 10, atol=tol.atol * 10, err_msg=f"level {k + 1}")
            values.append(at_dq)
        else:
            close(dq + Z @ s[u], dq, tol, scale=100)  # dq is the final level's minimiser
    return values


for name in ("clarabel", "osqp", "piqp"):
    res = solve_hierarchical(levels_f, name, limits=box, q=q_now, W=Wf, h=hf)
    tol = solver_tolerance(name)
    assert np.all(res.dq <= hi + tol.atol * 10) and np.all(res.dq >= lo - tol.atol * 10)
    values = certify(res.dq, tol)
    for lv, v in zip(res.levels, values):
        np.testing.assert_allclose(lv.objective, v, rtol=tol.rtol * 10, atol=tol.atol * 10)
    print(f"{name:9s} task errors^2 with limits: {np.round(values, 5)}; without: "
          f"{np.round([np.sum((J @ closed - y) ** 2) for J, y in zip(Jf, yf)], 5)}")
limited = res.dq

fig, ax = plt.subplots(figsize=(8, 3.6))
idx = np.arange(6)
ax.bar(idx - 0.2, closed, 0.4, label="closed form (93)–(94)")
ax.bar(idx + 0.2, limited, 0.4, label="hierarchical QP with limits")
ax.step(np.r_[idx - 0.5, 5.5], np.r_[hi, hi[-1]], "k", where="post", lw=1, label="box")
ax.step(np.r_[idx - 0.5, 5.5], np.r_[lo, lo[-1]], "k", where="post", lw=1)
ax.set(xlabel="joint", ylabel=r"$\dot q_j$", title="prioritised IK with joint limits: only the QP form keeps the box")
ax.set_ylim(-3.3, 2.0)
ax.legend(fontsize=8, loc="lower center", ncol=3)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 7.3 The limit $\varepsilon\to 0$ of the regularised law
#
# The notes: the hierarchy "can also be derived by starting with the regularised task variables as in (88) and then
# iteratively taking the limit $C_i\to 0$ … More formally, the iterative limit corresponds to $C_i = \varepsilon^{m-i}I_{d_i}$
# and $\varepsilon\to 0$", numerically confirmed "for up to $m = 4$".
#
# > **Corrections to the notes — errata E22, E23, E24** ([docs/errata.md](../docs/errata.md#e22)). With the printed
# > exponents the *last* task has $C_m = \varepsilon^0 I = I$ — the same weight as the regulariser $\|\dot q - h\|_W$ — so the limit
# > is a **damped last task**, $\operatorname{argmin}_{S_{m-1}}\|J_m\dot q - \dot y_m\|^2 + \|\dot q - h\|_W$ over the optimal set of tasks
# > $1..m-1$, not (93)–(94) (E22). The limit is (93)–(94) iff the exponents are strictly separated with the regulariser
# > last; e.g. $C_i = \varepsilon^{m-i+1}I$ (`schedule="corrected"`) — the printed $C_i$ with $W$ replaced by $\varepsilon W$ —
# > converging at order 1 (E23). And (89) through its normal equations is *not* numerically robust for small
# > $\varepsilon$: their condition grows like $\varepsilon^{-p_1}$ (E24).
#
# For $m = 2\dots5$ tasks of two rows each on $n = m + 4$ joints, every task after the first conflicting exactly with
# the ones above: $\dot q_\varepsilon$ (`eps_limit`, solved in the coordinates of the task hierarchy) against the
# brute-force hierarchy, and against the brute-force damped last task. Two claims are checked for each $m$: with the
# corrected schedule $\|\dot q_\varepsilon - \dot q^*\| = A\varepsilon(1 + O(\varepsilon))$ — the ratio to $\varepsilon$ settles; with
# the notes' schedule the distance to the damped last task falls like $\varepsilon$ in the same sense, so the distance to
# (93)–(94) tends to the (positive) distance between the two points. The $\dot q_\varepsilon$ themselves are checked against **exact rational arithmetic** (`fractions`) at the
# largest and the smallest $\varepsilon$.

# %%
def conflicting_stack(m):
    n = m + 4
    Js = [integer(2, n)]
    for _ in range(1, m):
        J = integer(2, n)
        J[0] = Js[-1][1] - Js[0][0]
        Js.append(J)
    Bi = integer(n, n)
    return Js, [integer(2) for _ in Js], Bi @ Bi.T + 4 * np.eye(n), integer(n)  # integer data: exact rationals


def damped_last_task(Js, ys, W, h):
    """Brute force of what the notes' schedule tends to: tasks 1..m-1 lexicographically, then
    min ||J_m x - y_m||^2 + ||x - h||_W over their optimal set (dense solve on a scipy null-space basis)."""
    x = lexicographic(Js[:-1], ys[:-1], np.eye(W.shape[0]), np.zeros(W.shape[0]))
    Z = sla.null_space(np.vstack(Js[:-1]))
    return x + Z @ np.linalg.solve(Z.T @ (Js[-1].T @ Js[-1] + W) @ Z, Z.T @ (Js[-1].T @ (ys[-1] - Js[-1] @ x) + W @ (h - x)))


def exact_regularized(Js, ys, W, h, p, pW, eps):
    """(89) with C_i = eps^p_i I, W_eps = eps^pW W in exact rational arithmetic (Gauss-Jordan on fractions)."""
    nn, e = W.shape[0], Fraction(eps)
    A = [[e ** int(pW) * Fraction(W[a, b]) for b in range(nn)] + [e ** int(pW) * Fraction(W[a] @ h)] for a in range(nn)]
    for J, y, pi in zip(Js, ys, p):
        w = e ** -int(pi)
        for a in range(nn):
            for b in range(nn):
                A[a][b] += w * Fraction(J[:, a] @ J[:, b])
            A[a][nn] += w * Fraction(J[:, a] @ y)
    for c in range(nn):
        piv = next(r for r in range(c, nn) if A[r][c] != 0)
        A[c], A[piv] = A[piv], A[c]
        for r in range(nn):
            if r != c and A[r][c] != 0:
                f = A[r][c] / A[c][c]
                A[r] = [x - f * y for x, y in zip(A[r], A[c])]
    return np.array([float(A[i][nn] / A[i][i]) for i in range(nn)])


curves, stacks = {}, {}
for m in (2, 3, 4, 5):
    Jm, ym, Wm, hm = stacks[m] = conflicting_stack(m)
    target = lexicographic(Jm, ym, Wm, hm)
    damped = damped_last_task(Jm, ym, Wm, hm)
    for schedule in ("notes", "corrected"):
        r = eps_limit(Jm, ym, Wm, hm, eps=EPS, schedule=schedule)
        close(r.limit, target, scale=10)
        p, pW = eps_schedule(schedule, m)
        for k in (0, -1):
            close(r.solutions[k], exact_regularized(Jm, ym, Wm, hm, p, pW, EPS[k]))
        dist = np.linalg.norm(r.solutions - target, axis=1)
        to_damped = np.linalg.norm(r.solutions - damped, axis=1)
        if schedule == "corrected":
            np.testing.assert_allclose(dist[-1] / EPS[-1], dist[-2] / EPS[-2], rtol=MID.rtol)  # A eps (1 + O(eps))
        else:  # converges (like eps) to the damped last task, so its distance to (93)-(94) tends to |damped - target|
            np.testing.assert_allclose(to_damped[-1] / EPS[-1], to_damped[-2] / EPS[-2], rtol=MID.rtol)
            gap = np.linalg.norm(damped - target)
            assert abs(dist[-1] - gap) <= to_damped[-1] * (1 + EXACT.rtol)  # the triangle inequality
            assert gap > MID.atol, "the damped last task is not (93)-(94)"
        curves[m, schedule] = (dist, to_damped, r.order)
print("fitted orders (slope of log distance against log eps):",
      {f"m={m} {s}": round(curves[m, s][2], 3) for m in (2, 3, 4, 5) for s in ("notes", "corrected")})

# %% [markdown]
# **The notes' $m = 2$ claim, by Woodbury.** "For $m = 2$ task variables one can prove the equivalence … exactly (by
# directly applying the Woodbury identity)." Write (89) for two tasks with $\tilde W = J_2^\top C_2^{-1}J_2 + W$ and
# $\tilde h = \tilde W^{-1}(J_2^\top C_2^{-1}\dot y_2 + Wh)$; Woodbury (section 1) turns it into the dual form in task 1,
#
# $$\dot q = \tilde h + \tilde W^{-1}J_1^\top\big(J_1\tilde W^{-1}J_1^\top + C_1\big)^{-1}(\dot y_1 - J_1\tilde h),$$
#
# whose limit $C_1 \to 0$ can be *read off*: (75) in the metric $\tilde W$, i.e. task 1 exact and
# $\|J_2\dot q - \dot y_2\|^2_{C_2^{-1}} + \|\dot q - h\|_W$ minimal over it. That is what Woodbury proves — and it is the damped
# last task of E22 as long as $C_2$ stays fixed ($C_2 = \varepsilon^0 I$ in the notes' schedule). Only the *iterated* limit, $C_2 \to 0$
# afterwards, gives (93)–(94). The cell checks the dual form at $C_1 = 10^{-6}$, its $C_1 = 0$ value against the brute-force
# damped last task, and the iterated limit against the hierarchy (on the $m = 2$ stack above).

# %%
J_a, J_b = stacks[2][0]
y_a, y_b = stacks[2][1]
W2s, h2s = stacks[2][2], stacks[2][3]


def woodbury_two_tasks(C1, C2):
    Wt = J_b.T @ np.linalg.solve(C2, J_b) + W2s
    ht = np.linalg.solve(Wt, J_b.T @ np.linalg.solve(C2, y_b) + W2s @ h2s)
    G = J_a @ np.linalg.solve(Wt, J_a.T) + C1
    return ht + np.linalg.solve(Wt, J_a.T) @ np.linalg.solve(G, y_a - J_a @ ht)


c1 = 1e-6
primal = np.linalg.solve(J_a.T @ J_a / c1 + J_b.T @ J_b + W2s, J_a.T @ y_a / c1 + J_b.T @ y_b + W2s @ h2s)  # (89)
close(woodbury_two_tasks(c1 * np.eye(2), np.eye(2)), primal, scale=1e4)
close(woodbury_two_tasks(np.zeros((2, 2)), np.eye(2)), damped_last_task([J_a, J_b], [y_a, y_b], W2s, h2s), scale=10)
iterated = [woodbury_two_tasks(np.zeros((2, 2)), c2 * np.eye(2)) for c2 in (1e-4, 1e-6)]
target2 = lexicographic([J_a, J_b], [y_a, y_b], W2s, h2s)
d_it = [np.linalg.norm(x - target2) for x in iterated]
np.testing.assert_allclose(d_it[1] / d_it[0], 1e-2, rtol=0.05)  # C_2 -> 0 after C_1 = 0: order 1 to (93)-(94)
print(f"m = 2: Woodbury's C_1 -> 0 limit = the damped last task; then C_2 -> 0: distance to (93)-(94) "
      f"{d_it[0]:.1e} at C_2 = 1e-4, {d_it[1]:.1e} at 1e-6")

fig, axs = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
colors = dict(zip((2, 3, 4, 5), ("tab:blue", "tab:orange", "tab:green", "tab:red")))
markers = dict(zip((2, 3, 4, 5), ("o", "s", "^", "D")))


def label_end(ax, x, y, m):
    """Direct label at the line's left end (small eps), so that lines lying on each other stay identifiable."""
    ax.annotate(f"m={m}", (x, y), textcoords="offset points", xytext=(-28, 4 * (m - 3.5)), fontsize=7, color=colors[m])


for m in (5, 4, 3, 2):  # m = 2 drawn last: on top where lines coincide
    dist, to_damped, _ = curves[m, "notes"]
    axs[0].loglog(EPS, dist, "-", marker=markers[m], ms=4 if m == 2 else 3, color=colors[m], label=f"m = {m}", zorder=6 - m)
    axs[0].loglog(EPS, to_damped, ":", marker=markers[m], ms=3, color=colors[m], zorder=6 - m)
    axs[1].loglog(EPS, curves[m, "corrected"][0], "-", marker=markers[m], ms=4 if m == 2 else 3, color=colors[m],
                  label=f"m = {m}", zorder=6 - m)
    label_end(axs[0], EPS[-1], dist[-1], m)
    label_end(axs[1], EPS[-1], curves[m, "corrected"][0][-1], m)
for ax in axs:
    ax.loglog(EPS, EPS, "k--", lw=1, label=r"slope 1")
    ax.set(xlabel=r"$\varepsilon$")
axs[0].set(ylabel="distance", title="notes: $C_i = \\varepsilon^{m-i}I$; solid: to (93)–(94), dotted: to the damped last task")
axs[1].set(title=r"corrected: $C_i = \varepsilon^{m-i+1}I$ — converges to (93)–(94)")
axs[0].legend(fontsize=8)
axs[1].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# Lines that lie on each other are named at their left end: with the notes' schedule $m = 2$ and $m = 5$ stay at about
# the same distance from (93)–(94), with the corrected one $m = 2$ and $m = 4$ fall together.
#
# **Try it: $\varepsilon$, the exponent of $W$, and the schedule.** Three controls on the same kind of data.
#
# 1. **$\varepsilon$** ($m = 3$ tasks, $n = 7$ joints): the seven components of $\dot q_\varepsilon$ under both schedules, with the
#    hierarchy (93)–(94) and the damped last task marked. What to notice: as $\varepsilon$ shrinks the corrected bars settle
#    on the hierarchy's diamonds, the notes' bars on the damped last task's circles — two different points.
# 2. **The exponent $p_W$ of the regulariser**, $W_\varepsilon = \varepsilon^{p_W}W$, with the notes' task exponents
#    $p_i = m - i$: the distance to (93)–(94) against $\varepsilon$. What to notice: for $p_W \le 0$ it levels off (the last
#    task stays damped); for $p_W > 0$ — the last task's exponent $0$ is then above $-p_W$ — it falls, at order $\min(p_W, 1)$.
# 3. **The schedule**, for $m = 2 \dots 5$: the figure above, one schedule at a time.

# %%
Jd, yd, Wd, hd = stacks[3]
target_d, damped_d = lexicographic(Jd, yd, Wd, hd), damped_last_task(Jd, yd, Wd, hd)
EPS_SLIDER = tuple(2.0 ** -np.arange(2, 24, 3))


bar_lim = 1.1 * max(np.abs(np.concatenate([target_d, damped_d] + [
    eps_regularized_ik(Jd, yd, e, Wd, hd, schedule=s) for e in EPS_SLIDER for s in ("notes", "corrected")])).max(), 1.0)


def draw_eps(fig, e):
    ax = fig.subplots()
    idx = np.arange(Wd.shape[0])
    for k, (schedule, color) in enumerate((("notes", "tab:red"), ("corrected", "tab:blue"))):
        x = eps_regularized_ik(Jd, yd, e, Wd, hd, schedule=schedule)
        ax.bar(idx + (k - 0.5) * 0.38, x, 0.38, color=color, alpha=0.7, label=f"$\\dot q_\\varepsilon$, {schedule} schedule")
    ax.plot(idx, target_d, "D", color="k", ms=7, label="hierarchy (93)–(94)")
    ax.plot(idx, damped_d, "o", mfc="none", mec="tab:red", ms=10, mew=2, label="damped last task")
    ax.set(xlabel="joint", ylabel=r"$\dot q_j$", ylim=(-bar_lim, bar_lim),
           title=f"m = 3, ε = 2^{np.log2(e):.0f}: distance to (93)–(94): notes "
                 f"{np.linalg.norm(eps_regularized_ik(Jd, yd, e, Wd, hd, schedule='notes') - target_d):.1e}, corrected "
                 f"{np.linalg.norm(eps_regularized_ik(Jd, yd, e, Wd, hd, schedule='corrected') - target_d):.1e}")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7, loc="lower left", ncol=2)


P_W = (-1.0, 0.0, 0.5, 1.0, 2.0)
by_pW = {pW: eps_limit(Jd, yd, Wd, hd, eps=EPS, schedule=[2.0, 1.0, 0.0, pW]) for pW in P_W}
gap_d = np.linalg.norm(damped_d - target_d)
for pW, r in by_pW.items():
    dist = np.linalg.norm(r.solutions - target_d, axis=1)
    if pW <= 0:
        assert dist[-1] > 0.5 * gap_d, pW  # no convergence to the hierarchy
    else:
        np.testing.assert_allclose(dist[-1] / dist[-2], (EPS[-1] / EPS[-2]) ** min(pW, 1.0), rtol=0.05)


def draw_pW(fig, pW):
    ax = fig.subplots()
    dist = np.linalg.norm(by_pW[pW].solutions - target_d, axis=1)
    ax.loglog(EPS, dist, "o-", ms=4, color="tab:purple", label="$\\|\\dot q_\\varepsilon - \\dot q^*\\|$")
    ax.loglog(EPS, EPS, "k--", lw=1, label="slope 1")
    ax.loglog(EPS, np.sqrt(EPS), "k:", lw=1, label="slope 1/2")
    ax.axhline(gap_d, color="tab:red", lw=0.8, label="distance damped last task – hierarchy")
    ax.set(xlabel=r"$\varepsilon$", ylabel="distance to (93)–(94)", ylim=(1e-9, 10),
           title=f"$C_i = \\varepsilon^{{m-i}}I$, $W_\\varepsilon = \\varepsilon^{{{pW:g}}}W$: fitted order {by_pW[pW].order:.2f}")
    ax.legend(fontsize=7, loc="lower right")


def draw_schedule(fig, schedule):
    ax = fig.subplots()
    for m in (5, 4, 3, 2):
        dist, to_damped, order = curves[m, schedule]
        ax.loglog(EPS, dist, "-", marker=markers[m], ms=3, color=colors[m], zorder=6 - m,
                  label=f"m = {m}: to (93)–(94), order {order:.2f}")
        label_end(ax, EPS[-1], dist[-1], m)
        if schedule == "notes":
            ax.loglog(EPS, to_damped, ":", marker=markers[m], ms=3, color=colors[m], zorder=6 - m)
    ax.loglog(EPS, EPS, "k--", lw=1, label="slope 1")
    ax.set(xlabel=r"$\varepsilon$", ylabel="distance", ylim=(1e-9, 10),
           title=("notes: $C_i = \\varepsilon^{m-i}I$ (dotted: to the damped last task)" if schedule == "notes"
                  else "corrected: $C_i = \\varepsilon^{m-i+1}I$"))
    ax.legend(fontsize=7, loc="lower right")


display(interactive(draw_eps, EPS_SLIDER, name="ε", default=EPS_SLIDER[3], fmt=lambda e: f"2^{np.log2(e):.0f}",
                    figsize=(7.5, 3.8), alt="the components of the regularised solution for both schedules"))
display(interactive(draw_pW, P_W, name="p_W (W_ε = ε^p_W W)", default=0.0, figsize=(6.0, 3.8),
                    alt="distance to the hierarchy against epsilon for the chosen exponent of W"))
interactive(draw_schedule, ("notes", "corrected"), name="schedule", default="notes", figsize=(6.0, 3.8),
            alt="distance to the hierarchy against epsilon for the chosen schedule")

# %% [markdown]
# **Numerics (E24).** The notes close with "for non-zero regularizations $C_i$ the computations in equation (92) are
# numerically robust". Through the normal equations $\sum_i J_i^\top C_i^{-1}J_i + W$ they are not: with the corrected
# schedule for $m = 4$ their condition grows like $\varepsilon^{-4}$. Against exact rational arithmetic: the normal equations
# (one `numpy.linalg.solve`), the scaled stacked least-squares problem (column-pivoted Householder QR,
# `method="stacked"`), and the same problem in the coordinates of the task hierarchy (`method="structured"`, the
# default).

# %%
Jm, ym, Wm, hm = conflicting_stack(4)
p, pW = eps_schedule("corrected", 4)
eps_fine = 2.0 ** -np.arange(4, 41, 3)
errs = {"normal equations": [], "stacked QR": [], "structured": []}
for e in eps_fine:
    ex = exact_regularized(Jm, ym, Wm, hm, p, pW, e)
    H = sum(e ** -pi * J.T @ J for J, pi in zip(Jm, p)) + e**pW * Wm
    g = sum(e ** -pi * J.T @ y for J, y, pi in zip(Jm, ym, p)) + e**pW * Wm @ hm
    try:
        ne = np.linalg.solve(H, g)
    except np.linalg.LinAlgError:
        ne = np.full_like(ex, np.nan)  # singular to working precision
    for key, x in (("normal equations", ne), ("stacked QR", eps_regularized_ik(Jm, ym, e, Wm, hm, method="stacked")),
                   ("structured", eps_regularized_ik(Jm, ym, e, Wm, hm))):
        errs[key].append(np.linalg.norm(x - ex) / np.linalg.norm(ex))
errs = {k: np.array(v) for k, v in errs.items()}
close(errs["structured"], np.zeros(eps_fine.size))  # round-off all the way down to eps = 2^-40
lost = ~(errs["normal equations"] < EXACT.rtol)  # NaN (singular) counts as lost
assert lost[-1] and not lost[0], "the normal equations are fine at moderate eps and lose every digit at small eps"
print("relative error against exact arithmetic at eps = 2^-4 ... 2^-40:")
for k, v in errs.items():
    print(f"  {k:17s}", " ".join("  sing." if np.isnan(x) else f"{x:7.0e}" for x in v))

fig, ax = plt.subplots(figsize=(7, 4))
TOP = 10.0  # errors above the top of the axes (the stacked form reaches 1e8) are drawn on its edge, open markers
for k, style in (("normal equations", "o-"), ("stacked QR", "s-"), ("structured", "^-")):
    e = np.maximum(np.nan_to_num(errs[k], nan=1.0), 1e-17)
    line, = ax.loglog(eps_fine, np.minimum(e, TOP), style, ms=4, label=k)
    if np.any(e > TOP):
        ax.loglog(eps_fine[e > TOP], np.full(np.sum(e > TOP), TOP), "^", mfc="white", mec=line.get_color(), ms=8,
                  label=f"{k}: error > {TOP:g} (max {e.max():.0e}), drawn at the top")
ax.loglog(eps_fine, np.finfo(float).eps * eps_fine ** -4.0, "k--", lw=1, label=r"$u\,\varepsilon^{-4}$")
ax.set(xlabel=r"$\varepsilon$", ylabel="relative error vs exact arithmetic", ylim=(1e-17, 10),
       title="(89) for m = 4, corrected schedule: how to compute it")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# (A "singular" normal-equation solve is plotted at 1; errors above 10 sit on the top edge, as open triangles.) The
# stacked QR form is exact until the exact conflicts make
# the problem itself ill-conditioned for unstructured perturbations; only the structured form, where an exact
# dependency is a block of exact zeros, stays at round-off.
#
# **Summary.** The recursion (93)–(94) is the lexicographic optimum with the $W$-weighted Moore–Penrose inverse (E19),
# whose rank cut is relative to the unprojected task (E20); task 1 is exact because $J_1$ has full row rank (E21). The
# hierarchical QP gives the same on every solver and, with joint limits, a certified lexicographic optimum inside the
# box. The $\varepsilon$-limit of (89) with the notes' $C_i = \varepsilon^{m-i}I$ is a damped last task, not the hierarchy (E22);
# with $C_i = \varepsilon^{m-i+1}I$ it is the hierarchy, at order 1 (E23), and computing it needs more care than the normal
# equations (E24).

# %% [markdown]
# ## Exercises
#
# Each exercise is checked by `qpcontrol.teaching.checkers.check`, which computes the truth with its own code (test data
# from a fixed seed). Replace `None` by your answer and run the cell; `None` prints what is asked.
#
# **Exercise 7.1 (derive and check).** Write `weighted_pinv(J, W)`, the $W$-weighted Moore–Penrose inverse of E19 (it must work for a
# rank-deficient $J$). Does numpy's `pinv` pass?

# %%
from qpcontrol.teaching.checkers import check

check("7.1", None)

# %% [markdown]
# **Exercise 7.2 (change this and predict).** Keep the notes' task exponents $p_i = m - i$ and scale the regulariser, $W_\varepsilon = \varepsilon^{p_W}W$.
# What is the smallest integer $p_W$ for which $\dot q_\varepsilon$ converges to (93)–(94) at order 1? (Try the second slider.)

# %%
check("7.2", None)

# %% [markdown]
# **Exercise 7.3 (change this and predict).** Without conflicting tasks (the stacked Jacobian of full row rank), do equal exponents
# $C_i = \varepsilon I$ converge to (93)–(94)? Answer `True` or `False` (E22).

# %%
check("7.3", None)
