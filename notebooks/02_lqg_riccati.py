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
# # 2 · LQG and the Riccati recursion
#
# > **What you will learn:** the Riccati recursion step by step (20)–(27), why the optimal policy is a feedback law (16), what noise costs.
# >
# > **What to notice:** the policy ignores $Q$ while the value pays $\sum_t\operatorname{tr}(V_{t+1}Q)$; a replayed open-loop plan pays far more; the costs of (18) are negative because a constant is dropped (2.1). Sliders: the control cost $H$ and the noise.
# > Each notebook ends with exercises that check your answers.
#
# Section 2.1 of the notes: a linear system with Gaussian noise and a quadratic cost has a value function
# that stays quadratic, computed backwards in time by the **Riccati recursion**, and an optimal policy that
# is linear in the state. This notebook builds one such problem — a chain of three masses and springs, pushed
# at both ends — and checks every claim of the section:
#
# 1. the recursion (typed in here from the derivation) against `qpcontrol.riccati`;
# 2. the policy does not depend on the noise, the value does;
# 3. the value $J_0(x_0)$ is the expected cost of the closed loop (Monte-Carlo rollouts with noise);
# 4. the same problem written as **one QP** over the whole horizon, solved by several generic solvers, gives
#    the Riccati trajectory.

# %%
import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg as sla

from qpcontrol import LQProblem, Status, build_lq_qp, riccati, rollout, solver_tolerance
from qpcontrol.teaching import close, fast_mode, interactive, mc_check, mc_moments
from qpcontrol.tolerances import EXACT

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: shorter horizon, fewer rollouts
T = 40 if FAST else 100
N_ROLLOUTS = 400 if FAST else 4000
rng = np.random.default_rng(2)
Z = 4.0  # Monte-Carlo checks: within four standard errors (false alarm ~6e-5; the seed makes runs identical)


# %% [markdown]
# ## 2.1 The problem: a mass–spring chain, eqs. (17)–(18)
#
# Three unit masses in a row, joined to a wall and to each other by springs (stiffness 4, light damping);
# a force acts on the first and on the last mass ($m = 2$ controls for $n = 6$ states: positions, then
# velocities), and a constant push of 0.5 on the last mass is the drift $a$. The continuous dynamics
# $\dot x = A_c x + B_c u + d_c$ are discretised exactly (zero-order hold, $\tau = 0.05$ s) with one matrix
# exponential. With the notes' notation, time-invariant here:
#
# $$P(x_{t+1}\,|\,x_t, u_t) = \mathcal N(x_{t+1}\,|\,A x_t + a + B u_t,\ Q), \tag{17}$$
# $$c_t(x_t, u_t) = x_t^\top R_t x_t - 2 r_t^\top x_t + u_t^\top H u_t. \tag{18}$$
#
# The task: the last mass follows a sine, $x^*_t$, the others stay near 0; tracking
# $(x_t - x^*_t)^\top R\,(x_t - x^*_t)$ is (18) with $r_t = R x^*_t$ and the constant $x^{*\top}_t R\,x^*_t$ dropped. The
# noise $Q$ acts on the velocities.
#
# **Why the costs below are negative.** (18) has no constant term, so every cost and value $J_t$ in this notebook is
# the tracking cost *minus* $\sum_t x^{*\top}_t R_t x^*_t$ (`TRACK_CONST`, about 160 here): a perfect tracker would score
# $-$`TRACK_CONST`. Adding it back gives the non-negative tracking cost; where a cost is shown, both are given.
#
# > **Convention (errata E5, [docs/errata.md, section 2](../docs/errata.md#section-2)).** States
# > $x_0\dots x_T$, controls $u_0 \dots u_{T-1}$, terminal cost $x_T^\top R_T x_T - 2r_T^\top x_T$;
# > (15) prints the sum "to ⊤" and controls $u_{0:T}$.

# %%
k_masses, tau, stiffness, damping = 3, 0.05, 4.0, 0.1
n, m = 2 * k_masses, 2
Lap = stiffness * (2 * np.eye(k_masses) - np.eye(k_masses, k=1) - np.eye(k_masses, k=-1))
Lap[-1, -1] = stiffness  # the last mass has a spring on one side only
Ac = np.block([[np.zeros((k_masses, k_masses)), np.eye(k_masses)], [-Lap, -damping * np.eye(k_masses)]])
Bc = np.zeros((n, m))
Bc[k_masses, 0] = Bc[n - 1, 1] = 1.0  # forces on the first and last mass
dc = np.zeros(n)
dc[n - 1] = 0.5  # constant push on the last mass

# exact zero-order hold of [x; u; 1]: one matrix exponential gives A, B and the drift a
Mc = np.zeros((n + m + 1, n + m + 1))
Mc[:n, :n], Mc[:n, n:n + m], Mc[:n, -1] = Ac, Bc, dc
E = sla.expm(Mc * tau)
A, B, a = E[:n, :n], E[:n, n:n + m], E[:n, -1]

time_s = np.arange(T + 1) * tau
x_ref = np.zeros((T + 1, n))
x_ref[:, k_masses - 1] = 0.5 * np.sin(2 * np.pi * time_s / 2.5)
Rw = np.diag([1.0] * (k_masses - 1) + [20.0] + [0.1] * k_masses)
R = np.array([Rw] * T + [10 * Rw])          # R_0..R_T, heavier at the end
r = np.einsum("tij,tj->ti", R, x_ref)        # r_t = R_t x*_t
H = 0.01 * np.eye(m)
Q = np.diag([0.0] * k_masses + [0.3**2] * k_masses)
x0 = np.zeros(n)

problem = LQProblem(A, a, B, R, r, H, Q=Q, T=T)
TRACK_CONST = float(np.einsum("ti,tij,tj->", x_ref, R, x_ref))  # the constant (18) drops
print(f"n = {problem.n} states, m = {problem.m} controls, horizon T = {problem.T}; sum_t x*'R x* = {TRACK_CONST:.2f}")

# %% [markdown]
# The general process of the notes is $x_{t+1} = f_t(x_t, u_t) + \xi_t$, $\xi_t \sim \mathcal N(0, Q_t)$ (13), or in
# distribution form $P(x_{t+1}|u_t, x_t) = \mathcal N(x_{t+1}\,|\,f_t(x_t, u_t), Q_t)$ (14); (17) is its linear case
# $f_t(x, u) = Ax + a + Bu$. The two forms say the same: samples of (13) have the mean and covariance of (14).

# %%
x_s, u_s = rng.standard_normal(n), rng.standard_normal(m)
f_s = A @ x_s + a + B @ u_s                                                     # f_t(x, u) of (17)
samples_13 = f_s + rng.multivariate_normal(np.zeros(n), Q, size=N_ROLLOUTS)    # (13), noise drawn by numpy
close(samples_13[:, :k_masses], np.broadcast_to(f_s[:k_masses], (N_ROLLOUTS, k_masses)))  # no noise on positions
mc_moments(samples_13[:, k_masses:], f_s[k_masses:], Q[k_masses:, k_masses:], "(13) against (14)")

# %% [markdown]
# ## 2.2 The Riccati recursion, eqs. (19)–(27)
#
# Assume $J_{t+1}(x) = x^\top V_{t+1}x - 2v_{t+1}^\top x + c_{t+1}$. Taking the expectation over the noise
# ($E\{y^\top V y\} = \bar y^\top V \bar y + \operatorname{tr}(VQ)$) and minimising (22) over $u$ gives, with
# $S = H + B^\top V_{t+1} B$ and $w = V_{t+1}a - v_{t+1}$,
#
# $$u_t^*(x) = -S^{-1}B^\top\big(V_{t+1}(Ax+a) - v_{t+1}\big) = -K_t x + k_t,\quad K_t = S^{-1}B^\top V_{t+1}A,\ k_t = -S^{-1}B^\top w \tag{24}$$
# $$V_t = R_t + A^\top V_{t+1}A - A^\top V_{t+1}B\,S^{-1}B^\top V_{t+1}A \tag{26, corrected}$$
# $$v_t = r_t - A^\top w + A^\top V_{t+1}B\,S^{-1}B^\top w \tag{27, corrected}$$
# $$c_t = c_{t+1} + \operatorname{tr}(V_{t+1}Q) + a^\top V_{t+1}a - 2v_{t+1}^\top a - w^\top B S^{-1}B^\top w,$$
#
# started at $V_T = R_T$, $v_T = r_T$, $c_T = 0$.
#
# > **Correction to the notes — errata E5, E6** ([docs/errata.md, section 2](../docs/errata.md#section-2)).
# > (19) drops the constant $c_{t+1}$, which carries the noise terms $\operatorname{tr}(V_{t+1}Q)$ (E5). The
# > notes write (26)–(27) with the gain $K := A^\top V(V + (BH^{-1}B^\top)^{-1})^{-1}$, which needs
# > $BH^{-1}B^\top$ invertible — impossible when $m < n$, as here (E6). The forms above need only $S$
# > invertible, which it always is ($H$ is positive definite).
#
# The cell types in this recursion with plain `numpy.linalg.solve` and compares it with `riccati`, which runs
# a compiled kernel (or a lean numpy path) — two independent implementations of the same equations.

# %%
def riccati_by_hand(p):
    """Eqs. (24)-(27) as derived above, one time step at a time."""
    V, v, c = [None] * (p.T + 1), [None] * (p.T + 1), np.zeros(p.T + 1)
    K, kff = [None] * p.T, [None] * p.T
    V[p.T], v[p.T] = p.R[p.T], p.r[p.T]
    for t in range(p.T - 1, -1, -1):
        At, at, Bt, Vn, vn = p.A[t], p.a[t], p.B[t], V[t + 1], v[t + 1]
        S = p.H[t] + Bt.T @ Vn @ Bt
        w = Vn @ at - vn
        K[t] = np.linalg.solve(S, Bt.T @ Vn @ At)
        kff[t] = -np.linalg.solve(S, Bt.T @ w)
        V[t] = p.R[t] + At.T @ Vn @ At - At.T @ Vn @ Bt @ K[t]
        v[t] = p.r[t] - At.T @ w - At.T @ Vn @ Bt @ kff[t]
        c[t] = c[t + 1] + np.trace(Vn @ p.Q[t]) + at @ Vn @ at - 2 * vn @ at + w @ Bt @ kff[t]
    return np.array(V), np.array(v), c, np.array(K), np.array(kff)


res = riccati(problem)
V_h, v_h, c_h, K_h, k_h = riccati_by_hand(problem)
for name, mine in (("V", V_h), ("v", v_h), ("c", c_h), ("K", K_h), ("k", k_h)):
    close(getattr(res, name), mine)

# %% [markdown]
# **The derivation, step by step (20)–(23)**, at one time step $t$ with $V = V_{t+1}$, $v = v_{t+1}$ of the recursion:
#
# $$J_t(x) = \min_u\Big[x^\top Rx - 2r^\top x + u^\top Hu + \int_y \mathcal N(y\,|\,Ax + a + Bu, Q)\,(y^\top Vy - 2v^\top y)\,dy\Big] \tag{20}$$
# $$= \min_u\big[x^\top Rx - 2r^\top x + u^\top Hu + (Ax + a + Bu)^\top V(Ax + a + Bu) - 2v^\top(Ax + a + Bu) + \operatorname{tr}(VQ)\big] \tag{21}$$
# $$= \min_u\big[x^\top(R + A^\top VA)x - 2(r + A^\top(v - Va))^\top x + u^\top(H + B^\top VB)u + 2u^\top B^\top(V(Ax + a) - v) + a^\top Va - 2v^\top a + \operatorname{tr}(VQ)\big] \tag{22}$$
# $$0 = 2(H + B^\top VB)u^* + 2B^\top(V(Ax + a) - v). \tag{23}$$
#
# Substituting $u^*$ of (24) back, with $w = V(Ax + a) - v$ and $S = H + B^\top VB$,
#
# $$J_t(x) = x^\top(R + A^\top VA)x - 2(r + A^\top(v - Va))^\top x + w^\top BS^{-1}B^\top w - 2w^\top BS^{-1}B^\top w + a^\top Va - 2v^\top a + \operatorname{tr}(VQ) \tag{25}$$
#
# (the notes keep the two $w$-terms apart; together they are $-w^\top BS^{-1}B^\top w$).
#
# (20) integrates over $y$ (the notes write $dx$); each step is checked separately: the integral of (20) by sampling
# against the closed form (21), (21) against its expansion (22) at random $x, u$, and (23) — the gradient of (22) by
# central differences (exact for a quadratic, up to round-off) vanishes at the policy's $u^* = -K_tx + k_t$, which
# also beats every perturbed $u$.

# %%
t_s = T // 2
Vn, vn = res.V[t_s + 1], res.v[t_s + 1]
x_s, u_s = rng.standard_normal(n), rng.standard_normal(m)


def eq21(x, u):
    y = A @ x + a + B @ u
    return x @ R[t_s] @ x - 2 * r[t_s] @ x + u @ H @ u + y @ Vn @ y - 2 * vn @ y + np.trace(Vn @ Q)


def eq22(x, u):
    return (x @ (R[t_s] + A.T @ Vn @ A) @ x - 2 * (r[t_s] + A.T @ (vn - Vn @ a)) @ x + u @ (H + B.T @ Vn @ B) @ u
            + 2 * u @ B.T @ (Vn @ (A @ x + a) - vn) + a @ Vn @ a - 2 * vn @ a + np.trace(Vn @ Q))


ys = (A @ x_s + a + B @ u_s) + rng.multivariate_normal(np.zeros(n), Q, size=N_ROLLOUTS)
integrand = np.einsum("ki,ij,kj->k", ys, Vn, ys) - 2 * ys @ vn                       # (20), by sampling y
mc_check(integrand + x_s @ R[t_s] @ x_s - 2 * r[t_s] @ x_s + u_s @ H @ u_s, eq21(x_s, u_s), "(20) against (21)")
for _ in range(3):                                                                   # (21) = (22)
    xx, uu = rng.standard_normal(n), rng.standard_normal(m)
    close(eq21(xx, uu), eq22(xx, uu))
u_star = -res.K[t_s] @ x_s + res.k[t_s]
step = 1e-3
grad = np.array([(eq22(x_s, u_star + step * e) - eq22(x_s, u_star - step * e)) / (2 * step) for e in np.eye(m)])
close(grad, np.zeros(m), scale=1e4)                                                  # (23): stationary at u*
assert all(eq22(x_s, u_star + 0.1 * d) > eq22(x_s, u_star) for d in rng.standard_normal((5, m)))
# the minimum plus the constant c_{t+1} carried from the step before is J_t(x) = x'V_t x - 2 v_t'x + c_t (19, with E5)
close(eq22(x_s, u_star) + res.c[t_s + 1], x_s @ res.V[t_s] @ x_s - 2 * res.v[t_s] @ x_s + res.c[t_s], scale=1e3)
w_s = Vn @ (A @ x_s + a) - vn
G_s = B @ np.linalg.solve(H + B.T @ Vn @ B, B.T)
eq25 = (x_s @ (R[t_s] + A.T @ Vn @ A) @ x_s - 2 * (r[t_s] + A.T @ (vn - Vn @ a)) @ x_s + w_s @ G_s @ w_s
        - 2 * w_s @ G_s @ w_s + a @ Vn @ a - 2 * vn @ a + np.trace(Vn @ Q))
close(eq25, eq22(x_s, u_star), scale=1e3)                                           # (25) as printed
print("(20)-(25): sampling, expansion, stationarity and the minimum value checked at t =", t_s)

G = B @ np.linalg.solve(H, B.T)  # B H^-1 B', the matrix the notes' gain inverts
print(f"rank of B H^-1 B' = {np.linalg.matrix_rank(G)} < n = {n}: the notes' K cannot be formed (E6)")
assert np.linalg.matrix_rank(G) < n

# %% [markdown]
# When the system is **fully actuated** ($m = n$, $B$ invertible) the notes' form is right: by the Woodbury
# identity $V B S^{-1}B^\top V = V(V + (BH^{-1}B^\top)^{-1})^{-1}V$. A check on a fully actuated variant of
# the chain (a force on every state):

# %%
B_full, H_full = tau * np.eye(n) + 0.01 * rng.standard_normal((n, n)), 0.01 * np.eye(n)
p_full = LQProblem(A, a, B_full, R, r, H_full, T=T)
res_full = riccati(p_full)
Gf = B_full @ np.linalg.solve(H_full, B_full.T)  # invertible now
for t in range(T):  # one step of (26)-(27) exactly as printed, with the notes' K, from V_{t+1}, v_{t+1}
    Vn, vn = res_full.V[t + 1], res_full.v[t + 1]
    K_notes = A.T @ Vn.T @ np.linalg.inv(Vn + np.linalg.inv(Gf))
    close(R[t] + A.T @ Vn @ A - K_notes @ Vn @ A, res_full.V[t])
    close(r[t] + A.T @ (vn - Vn @ a) - K_notes @ (vn - Vn @ a), res_full.v[t])
print("(26)-(27) as printed agree with the recursion when B H^-1 B' is invertible")

# %% [markdown]
# **The policy.** The optimal control is linear in the state, $u_t^* = -K_t x + k_t$ (24). Far from the end of
# the horizon the gains settle to constants (the infinite-horizon gains); close to $T$ they change, because
# the terminal cost takes over. The feed-forward $k_t$ carries the reference and cancels the push $a$.

# %%
fig, axs = plt.subplots(1, 2, figsize=(10, 3.5))
state_names = [f"$p_{i + 1}$" for i in range(k_masses)] + [f"$v_{i + 1}$" for i in range(k_masses)]
for j in range(n):
    axs[0].plot(time_s[:-1], res.K[:, 1, j], label=f"gain on {state_names[j]}")
axs[0].set(xlabel="time [s]", title="feedback gains of the force on the last mass")
axs[0].legend(fontsize=7, ncol=2)
axs[1].plot(time_s[:-1], res.k[:, 0], label="$k_t$, first mass")
axs[1].plot(time_s[:-1], res.k[:, 1], label="$k_t$, last mass")
axs[1].set(xlabel="time [s]", title="feed-forward")
axs[1].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# **Try it: the control cost $H$.** The slider sets $H = \eta I$. What to notice: a cheap control (small $\eta$) tracks
# the reference closely with large forces; an expensive one lets the last mass lag and shrink its swing, and the
# drift $a$ pushes it off. The check below the slider: over these $\eta$ the tracking cost never falls and the control
# energy never rises as $\eta$ grows — the trade-off every weighted-sum problem has (the optimum for $\eta_1$ is
# feasible for $\eta_2$, and comparing the two optimal values both ways gives both inequalities).

# %%
ETAS = (1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)


def nominal_for(eta):
    p = LQProblem(A, a, B, R, r, eta * np.eye(m), T=T)
    return rollout(p, x0, riccati(p))


def tracking_and_energy(run):
    e = run.x - x_ref
    return float(np.einsum("ti,tij,tj->", e, R, e)), float(np.sum(run.u**2))


by_eta = {eta: nominal_for(eta) for eta in ETAS}
track, energy = np.array([tracking_and_energy(by_eta[eta]) for eta in ETAS]).T
assert np.all(np.diff(track) >= -EXACT.atol * track[1:]) and np.all(np.diff(energy) <= EXACT.atol * energy[:-1])


def draw_H(fig, eta):
    run = by_eta[eta]
    ax_x, ax_u = fig.subplots(1, 2)
    ax_x.plot(time_s, x_ref[:, k_masses - 1], "k--", lw=1, label="reference $x^*_t$")
    ax_x.plot(time_s, run.x[:, k_masses - 1], color="tab:blue", lw=2, label="last mass, closed loop")
    ax_x.set(xlabel="time [s]", ylabel="position [m]", ylim=(-0.8, 1.0),
             title=f"tracking cost {tracking_and_energy(run)[0]:.1f}")
    ax_x.legend(fontsize=7, loc="upper right")
    ax_u.plot(time_s[:-1], run.u[:, 0], label="force on the first mass")
    ax_u.plot(time_s[:-1], run.u[:, 1], label="force on the last mass")
    ax_u.set(xlabel="time [s]", ylabel="force [N]", ylim=(-40, 40), title=rf"$\sum_t \|u_t\|^2$ = {np.sum(run.u**2):.0f}")
    ax_u.legend(fontsize=7, loc="upper right")


interactive(draw_H, ETAS, name="η (H = η I)", default=1e-2, figsize=(9.0, 3.4),
            alt="the last mass's position and the two forces for the chosen control cost")

# %% [markdown]
# ## 2.3 The policy does not depend on the noise; the value does
#
# "Note that the optimal control and path is independent of the process noise $Q$": $Q$ enters only the
# constant $c_t$, through $\sum_t \operatorname{tr}(V_{t+1}Q)$ — the price of the noise that no control can avoid.

# %%
res0 = riccati(problem.with_noise(np.zeros((n, n))))
for name in ("K", "k", "V", "v"):
    close(getattr(res0, name), getattr(res, name))
noise_price = sum(np.trace(res.V[t + 1] @ Q) for t in range(T))
close(res.c[0] - res0.c[0], noise_price)
print(f"J_0(x0): noise-free {res0.value(0, x0):.4f}, with noise {res.value(0, x0):.4f} "
      f"(difference {noise_price:.4f} = sum of tr(V Q)); with the constant x*'Rx* added, the expected tracking cost: "
      f"{res0.value(0, x0) + TRACK_CONST:.4f} and {res.value(0, x0) + TRACK_CONST:.4f}")

# %% [markdown]
# ## 2.4 Closed-loop rollouts with noise: the value is the expected cost
#
# $J_0(x_0)$ claims to be the **expected** cost of running the policy from $x_0$ under the noise. The check
# below simulates the closed loop many times — its own loop, vectorised over rollouts, with noise drawn by
# numpy — and compares the mean realised cost with $J_0(x_0)$ within four standard errors. It also confirms
# that the noise-free value is outside that interval, so the check could fail.

# %%
Lq = np.linalg.cholesky(Q[k_masses:, k_masses:])  # noise acts on the velocities only
X = np.tile(x0, (N_ROLLOUTS, 1))
cost = np.zeros(N_ROLLOUTS)
paths = np.empty((T + 1, N_ROLLOUTS, n))
paths[0] = X
for t in range(T):
    U = -X @ res.K[t].T + res.k[t]                     # the policy (24)
    cost += np.einsum("ki,ij,kj->k", X, R[t], X) - 2 * X @ r[t] + np.einsum("ki,ij,kj->k", U, H, U)
    X = X @ A.T + a + U @ B.T
    X[:, k_masses:] += rng.standard_normal((N_ROLLOUTS, k_masses)) @ Lq.T
    paths[t + 1] = X
cost += np.einsum("ki,ij,kj->k", X, R[T], X) - 2 * X @ r[T]

mean, se = cost.mean(), cost.std(ddof=1) / np.sqrt(N_ROLLOUTS)
print(f"Monte-Carlo cost {mean:.4f} ± {se:.4f} (1 s.e., {N_ROLLOUTS} rollouts); J_0(x0) = {res.value(0, x0):.4f}")
assert abs(mean - res.value(0, x0)) <= Z * se, "the value is not the expected cost"
assert abs(mean - res0.value(0, x0)) > Z * se, "the noise-free value should be outside the interval"

# %%
nominal = rollout(problem, x0, res)  # noise-free closed loop
fig, axs = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [2, 1]})
last = k_masses - 1
axs[0].plot(time_s, paths[:, :60, last], color="tab:blue", alpha=0.15, lw=0.8)
band = paths[:, :, last].std(axis=1)
axs[0].fill_between(time_s, nominal.x[:, last] - 2 * band, nominal.x[:, last] + 2 * band, color="tab:blue",
                    alpha=0.15, label="±2σ of the rollouts")
axs[0].plot(time_s, nominal.x[:, last], color="tab:blue", lw=2, label="noise-free closed loop")
axs[0].plot(time_s, x_ref[:, last], "k--", lw=1, label="reference $x^*_t$")
axs[0].set(xlabel="time [s]", ylabel="position of the last mass", title="closed-loop rollouts with noise")
axs[0].legend(fontsize=8, loc="lower left")
axs[1].hist(cost, bins=40, color="tab:blue", alpha=0.6)
axs[1].axvline(res.value(0, x0), color="k", lw=2, label="$J_0(x_0)$ (with noise)")
axs[1].axvline(res0.value(0, x0), color="tab:red", ls="--", label="noise-free value")
axs[1].axvline(mean, color="tab:green", ls=":", lw=2, label="Monte-Carlo mean")
axs[1].set(xlabel="realised cost (18), i.e. tracking cost − Σ x*ᵀRx*", title="cost of each rollout")
axs[1].secondary_xaxis("top", functions=(lambda c: c + TRACK_CONST, lambda c: c - TRACK_CONST)).set_xlabel(
    "tracking cost (constant added back)", fontsize=8)
axs[1].legend(fontsize=7)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 2.5 Open loop versus closed loop under noise, eq. (16)
#
# The Bellman equation the recursion solves,
#
# $$J_t(x) = \min_u\Big[c_t(x, u) + \int_{x'} P(x'\,|\,u, x)\,J_{t+1}(x')\Big], \tag{16}$$
#
# minimises **inside** the expectation, once for every state $x$: its answer is a policy $u_t^*(x)$, a feedback law.
# An *open-loop* plan — the controls $\bar u_0,\dots,\bar u_{T-1}$ of the noise-free closed loop, replayed whatever
# happens — has the same cost without noise, and is worse with it. Both expected costs are exact here: with
# $e_t = x_t - \bar x_t$ the deviation from the nominal path, the open loop has $e_{t+1} = Ae_t + \xi_t$, so
# $E\,C = \bar C + \sum_{t=1}^{T}\operatorname{tr}(R_t\Sigma_t)$ with $\Sigma_{t+1} = A\Sigma_tA^\top + Q$; the closed loop has
# $E\,C = J_0(x_0) = \bar C + \sum_t \operatorname{tr}(V_{t+1}Q)$ (section 2.3). Both are checked by simulation (the same
# noise for both, so the difference is estimated precisely).

# %%
def open_loop_expected(Qn):
    """Nominal cost + sum_t tr(R_t Sigma_t), Sigma_{t+1} = A Sigma_t A' + Q: the open loop's expected cost."""
    S, extra = np.zeros((n, n)), 0.0
    for t in range(T):
        S = A @ S @ A.T + Qn
        extra += np.trace(R[t + 1] @ S)
    return res0.value(0, x0) + extra


def simulate_both(Qn, k, rng):
    """k rollouts of the policy and of the open-loop replay of the nominal controls, with the same noise."""
    Ln = np.linalg.cholesky(Qn[k_masses:, k_masses:]) if Qn.any() else np.zeros((k_masses, k_masses))
    Xc, Xo = np.tile(x0, (k, 1)), np.tile(x0, (k, 1))
    cost_c, cost_o = np.zeros(k), np.zeros(k)
    pc, po = np.empty((T + 1, k)), np.empty((T + 1, k))
    pc[0] = po[0] = x0[k_masses - 1]
    for t in range(T):
        Uc, Uo = -Xc @ res.K[t].T + res.k[t], np.tile(nominal.u[t], (k, 1))
        for X, U, c in ((Xc, Uc, cost_c), (Xo, Uo, cost_o)):
            c += np.einsum("ki,ij,kj->k", X, R[t], X) - 2 * X @ r[t] + np.einsum("ki,ij,kj->k", U, H, U)
        xi = rng.standard_normal((k, k_masses)) @ Ln.T
        Xc, Xo = Xc @ A.T + a + Uc @ B.T, Xo @ A.T + a + Uo @ B.T
        Xc[:, k_masses:] += xi
        Xo[:, k_masses:] += xi
        pc[t + 1], po[t + 1] = Xc[:, k_masses - 1], Xo[:, k_masses - 1]
    for X, c in ((Xc, cost_c), (Xo, cost_o)):
        c += np.einsum("ki,ij,kj->k", X, R[T], X) - 2 * X @ r[T]
    return cost_c, cost_o, pc, po


# `nominal` (above): the noise-free closed loop; its controls are the open-loop plan
cost_c, cost_o, _, _ = simulate_both(Q, N_ROLLOUTS, rng)
diff = cost_o - cost_c
for costs, claim, what in ((cost_c, res.value(0, x0), "closed loop"), (cost_o, open_loop_expected(Q), "open loop")):
    assert abs(costs.mean() - claim) <= Z * costs.std(ddof=1) / np.sqrt(N_ROLLOUTS), what
assert diff.mean() > Z * diff.std(ddof=1) / np.sqrt(N_ROLLOUTS), "the policy should beat the open-loop plan"
print(f"expected cost with the noise Q of 2.1: closed loop {res.value(0, x0):.2f}, open loop {open_loop_expected(Q):.2f} "
      f"(simulated: {cost_c.mean():.2f} and {cost_o.mean():.2f})")

# %% [markdown]
# **Try it: the process noise.** The slider sets the standard deviation $\sigma$ of the velocity noise, $Q = \sigma^2$ on
# the velocities. What to notice: the closed loop's mean path does not move with $\sigma$ (the policy does not depend
# on $Q$, section 2.3), its band widens only a little; the open-loop replay's band grows along the horizon, because
# nothing corrects the deviations. The bands are the exact ±2σ of each loop, the thin lines a few simulated rollouts.

# %%
SIGMAS = (0.0, 0.1, 0.2, 0.3, 0.5)


def bands(Qn):
    """Exact standard deviation of the last mass's position: closed loop and open loop."""
    Sc, So, sc, so = np.zeros((n, n)), np.zeros((n, n)), [0.0], [0.0]
    for t in range(T):
        Acl = A - B @ res.K[t]
        Sc, So = Acl @ Sc @ Acl.T + Qn, A @ So @ A.T + Qn
        sc.append(np.sqrt(Sc[k_masses - 1, k_masses - 1]))
        so.append(np.sqrt(So[k_masses - 1, k_masses - 1]))
    return np.array(sc), np.array(so)


def Q_of(sigma):
    return np.diag([0.0] * k_masses + [sigma**2] * k_masses)


def draw_noise(fig, sigma):
    Qn = Q_of(sigma)
    _, _, pc, po = simulate_both(Qn, 20, np.random.default_rng(0))
    sc, so = bands(Qn)
    axs = fig.subplots(1, 2, sharey=True)
    for ax, paths, sd, color, what, cost in (
            (axs[0], pc, sc, "tab:blue", "closed loop (the policy)", riccati(problem.with_noise(Qn)).value(0, x0)),
            (axs[1], po, so, "tab:red", "open loop (the nominal controls replayed)", open_loop_expected(Qn))):
        ax.plot(time_s, paths, color=color, alpha=0.2, lw=0.7)
        ax.fill_between(time_s, nominal.x[:, k_masses - 1] - 2 * sd, nominal.x[:, k_masses - 1] + 2 * sd,
                        color=color, alpha=0.15, label="exact ±2σ")
        ax.plot(time_s, nominal.x[:, k_masses - 1], color=color, lw=2, label="mean path")
        ax.plot(time_s, x_ref[:, k_masses - 1], "k--", lw=1, label="reference")
        ax.set(xlabel="time [s]", ylim=(-2.5, 2.5),
               title=f"{what}\nexpected tracking cost {cost + TRACK_CONST:.1f} (as (18): {cost:.1f})")
        ax.title.set_fontsize(9)
        ax.legend(fontsize=7, loc="lower left", ncol=3)
    axs[0].set_ylabel("position of the last mass [m]")


interactive(draw_noise, SIGMAS, name="σ (velocity noise)", default=0.3, figsize=(9.0, 3.6),
            alt="rollouts of the closed loop and of the open loop for the chosen noise level")

# %% [markdown]
# ## 2.6 The same problem as one QP
#
# Without noise, the optimal trajectory is the solution of one quadratic program over the whole horizon:
#
# $$\min_{x_{0:T},\,u_{0:T-1}}\ \sum_{t=0}^{T}\big(x_t^\top R_t x_t - 2r_t^\top x_t\big) + \sum_{t=0}^{T-1}u_t^\top H u_t
#   \quad\text{s.t.}\quad x_{t+1} = Ax_t + a + Bu_t,\ \ x_0 = \hat x_0 .$$
#
# `build_lq_qp` writes it through the project's DSL; any QP solver can then solve it (here OSQP and Clarabel; every
# installed solver, with timings, is in the appendix notebook `10_appendix_solver_checks`). The Riccati recursion is a
# specialised solver for exactly this structure, so it is the ground truth: each solver's trajectory and objective must
# match the noise-free closed loop and $J_0(\hat x_0)$ at that solver's tolerance tier.

# %%
qp = build_lq_qp(problem, x0)
xv, uv = qp.variables["x"], qp.variables["u"]
ref = rollout(problem, x0, riccati(problem))
for name in ("osqp", "clarabel"):
    sol = qp.solve(name)
    tol = solver_tolerance(name)
    assert sol.status == Status.OPTIMAL, f"{name}: {sol.status} {sol.message}"
    np.testing.assert_allclose(sol[uv], ref.u, rtol=tol.rtol, atol=tol.atol, err_msg=name)
    np.testing.assert_allclose(sol[xv], ref.x, rtol=tol.rtol, atol=tol.atol, err_msg=name)
    np.testing.assert_allclose(sol.objective, res0.value(0, x0), rtol=tol.rtol, atol=tol.atol, err_msg=name)
print("the whole-horizon QP gives the Riccati trajectory on osqp and clarabel")

# %% [markdown]
# **The QP gives one trajectory, the Riccati recursion a policy for every state.** Changing the initial state
# and re-solving the QP in place (`qp.update`) reproduces the policy's closed loop from the new state:

# %%
x0_b = x0.copy()
x0_b[k_masses - 1] = 0.3
qp.update(x0=x0_b)
sol_b = qp.solve("osqp")
tol = solver_tolerance("osqp")
np.testing.assert_allclose(sol_b[xv], rollout(problem, x0_b, res).x, rtol=tol.rtol, atol=tol.atol)

fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(time_s, ref.x[:, k_masses - 1], lw=2, label=r"Riccati, $\hat x_0 = 0$")
ax.plot(time_s, sol[xv][:, k_masses - 1], "o", ms=3, label="QP (clarabel)")
ax.plot(time_s, sol_b[xv][:, k_masses - 1], "s", ms=3, label="QP re-solved from a new $\\hat x_0$")
ax.plot(time_s, rollout(problem, x0_b, res).x[:, k_masses - 1], lw=1, color="k", label="Riccati policy from it")
ax.set(xlabel="time [s]", ylabel="position of the last mass [m]", title="one trajectory (QP) or a policy (Riccati)")
ax.legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# **Summary.** The Riccati recursion of (24) with (26)–(27) in the corrected form (E6) was reproduced by an
# independent transcription; the notes' form holds when $BH^{-1}B^\top$ is invertible. The policy is
# independent of $Q$, the value is not (E5: the constant carries $\sum\operatorname{tr}(V_{t+1}Q)$), and the
# value is the Monte-Carlo expected cost. The whole-horizon QP gives the same trajectory (on every solver: appendix).

# %% [markdown]
# ## Exercises
#
# Each exercise is checked by `qpcontrol.teaching.checkers.check`, which computes the truth with its own code (test data
# from a fixed seed). Replace `None` by your answer and run the cell; `None` prints what is asked.
#
# **Exercise 2.1 (derive and check).** Write `gain(V, A, B, H)`, the feedback gain $K$ of (24) ($u^* = -Kx$ when $a = 0$, $v_{t+1} = 0$), from
# $V = V_{t+1}$. Derive it from (23); the checker minimises $u^\top Hu + (Ax + Bu)^\top V(Ax + Bu)$ by least squares.

# %%
from qpcontrol.teaching.checkers import check

check("2.1", None)

# %% [markdown]
# **Exercise 2.2 (change this and predict).** If the process noise $Q$ is doubled, by what factor does the noise price $J_0^{Q}(x_0) - J_0^{0}(x_0)$
# grow? (Think about what depends on $Q$ in the recursion of 2.2.)

# %%
check("2.2", None)

# %% [markdown]
# **Exercise 2.3 (change this and predict).** In the slider of 2.5, double the noise's standard deviation $\sigma$. By what factor does the
# open-loop penalty — open-loop minus closed-loop expected cost — grow?

# %%
check("2.3", None)
