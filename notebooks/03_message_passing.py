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
# # 3 · LQG as message passing
#
# > **What you will learn:** control as inference: costs as likelihoods, forward and backward messages, the posterior over trajectories.
# >
# > **What to notice:** with $Q = 0$ the posterior mean is the optimal trajectory; with noise it is the optimum of a problem in which the noise is a free extra control (E9). Slider: the process noise $Q$.
# > Each notebook ends with exercises that check your answers.
#
# Section 2.2 of the notes turns the control problem into an inference problem: costs become likelihoods of
# an observed "success" variable $z_t$, the control becomes a Gaussian prior, and the question "which
# trajectory?" becomes "what is the posterior over trajectories given that every $z_t$ was observed?". The
# posterior is computed with forward and backward messages, exactly like a Kalman smoother.
#
# This notebook computes the messages and the posterior for a small problem, checks them against a dense
# brute-force posterior over the whole trajectory, and makes precise the notes' remark that the messages
# "correspond exactly to the Riccati equations except for the dependence on $Q$": with $Q = 0$ they *are*
# the Riccati equations, with $Q > 0$ they are the Riccati equations of a different problem.

# %%
import matplotlib.pyplot as plt
import numpy as np

from qpcontrol import (
    LQProblem, backward_messages, forward_messages, riccati, rollout, state_posterior, transition_covariance,
)
from qpcontrol.teaching import close, fast_mode, interactive
from qpcontrol.tolerances import EXACT

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: shorter horizon, fewer samples
T = 20 if FAST else 40
N_SAMPLES = 2_000 if FAST else 50_000
rng = np.random.default_rng(3)
Z = 4.0  # Monte-Carlo checks: within four standard errors (false alarm ~6e-5; the seed makes runs identical)


# %% [markdown]
# ## 3.1 Costs as likelihoods, eqs. (28)–(32)
#
# With the quadratic cost $c_t = x_t^\top R_t x_t - 2r_t^\top x_t + u_t^\top H u_t$ the notes set
#
# $$P(z_t = 1\,|\,x_t) \propto \mathcal N[x_t\,|\,r_t, R_t], \tag{29}$$
# $$P(u_t) = \mathcal N(u_t\,|\,0, H^{-1}), \tag{30}$$
#
# and integrating the control out of the dynamics leaves a plain Markov chain,
#
# $$P(x_{t+1}\,|\,x_t) = \int \mathcal N(x_{t+1}|Ax_t + a + Bu, Q)\,\mathcal N(u|0,H^{-1})\,du
#   = \mathcal N(x_{t+1}\,|\,Ax_t + a,\ \Sigma),\qquad \Sigma = Q + BH^{-1}B^\top. \tag{31–32}$$
#
# > **Correction to the notes — errata E7** ([docs/errata.md, section 2](../docs/errata.md#section-2)).
# > (29)–(30) follow from $P(z_t = 1|x_t, u_t) = \exp\{-\tfrac12 c_t\}$, not from $\exp\{-c_t\}$ as (28) prints:
# > $\mathcal N[x|r,R] \propto \exp\{-\tfrac12(x^\top Rx - 2r^\top x)\}$. With (28) as printed, the messages
# > would need $2R$, $2r$ and $(2H)^{-1}$ — section 3.3 shows what that changes.
#
# **The problem.** A unit mass on a line (state: position and velocity, $\tau = 0.1$), a force as control.
# It should pass position 1 halfway (a via-point, precision 400 on the position) and be back at rest at 0 at
# the end. The control is expensive ($H = 2$), so the optimal trajectory does not quite reach the via-point.

# %%
tau = 0.1
A = np.array([[1.0, tau], [0.0, 1.0]])
B = np.array([[tau**2 / 2], [tau]])
a = np.zeros(2)
H = np.array([[2.0]])
t_via = T // 2
R = np.zeros((T + 1, 2, 2))
r = np.zeros((T + 1, 2))
R[t_via] = np.diag([400.0, 0.0])
r[t_via] = R[t_via] @ [1.0, 0.0]   # r = R x*, x* = (1, any velocity)
R[T] = np.diag([400.0, 40.0])      # back at rest at 0: r_T = 0
x0 = np.zeros(2)
Q = np.diag([5e-3, 0.05])          # the noisy variant
p0 = LQProblem(A, a, B, R, r, H, T=T)  # Q = 0
p1 = p0.with_noise(Q)                  # Q > 0

# (32) by sampling: x' = A x + a + B u + xi, u ~ N(0, H^-1), xi ~ N(0, Q), drawn by numpy
xs = np.array([0.3, -0.2])
U = rng.normal(0.0, np.sqrt(1.0 / H[0, 0]), size=(N_SAMPLES, 1))
Xn = xs @ A.T + a + U @ B.T + rng.multivariate_normal(np.zeros(2), Q, size=N_SAMPLES)
D = Xn - (A @ xs + a)
prods = np.einsum("ki,kj->kij", D, D)
err = np.abs(prods.mean(axis=0) - transition_covariance(p1)[0])
se = prods.std(axis=0, ddof=1) / np.sqrt(N_SAMPLES)
assert np.all(err <= Z * se), (err, se)
close(transition_covariance(p1)[0], Q + B @ np.linalg.inv(H) @ B.T)
print("Sigma = Q + B H^-1 B' =", transition_covariance(p1)[0].round(5).tolist())

# %% [markdown]
# ## 3.2 A brute-force posterior, for reference
#
# Every state is an affine function of the initial state and of the latent variables — the controls
# $u_t \sim \mathcal N(0, H^{-1})$ and, with noise, $e_t \sim \mathcal N(0, I)$ with $\xi_t = L e_t$, $LL^\top = Q$:
# $x_t = G_t z + g_t$. The task likelihoods are $\exp\{-\tfrac12(x_t^\top R_t x_t - 2r_t^\top x_t)\}$, so the
# posterior over all latents is one Gaussian with precision $\mathrm{blkdiag}(H, I, \dots) + \sum_t G_t^\top R_t G_t$
# and linear term $\sum_t G_t^\top(r_t - R_t g_t)$. One dense solve over the whole trajectory, no recursion: the
# ground truth for everything below. (Tasks at times before $t$ alone give the forward message at $t$.)

# %%
def dense_posterior(p, x0, L=None, tasks_before=None):
    """Posterior over x_0..x_T from the latent controls (and noise), as one dense Gaussian."""
    n, m = p.n, p.m
    k = m + (0 if L is None else n)  # latents per step
    Gx, gx = np.zeros((p.T + 1, n, p.T * k)), np.zeros((p.T + 1, n))
    gx[0] = x0
    for t in range(p.T):
        Bt = p.B[t] if L is None else np.hstack([p.B[t], L])
        Gx[t + 1] = p.A[t] @ Gx[t]
        Gx[t + 1][:, t * k:(t + 1) * k] += Bt
        gx[t + 1] = p.A[t] @ gx[t] + p.a[t]
    prior = np.concatenate([np.concatenate([np.diag(p.H[t]), np.ones(k - m)]) for t in range(p.T)])
    last = p.T + 1 if tasks_before is None else tasks_before
    Lam = np.diag(prior) + sum(Gx[t].T @ p.R[t] @ Gx[t] for t in range(1, last))
    h = sum((Gx[t].T @ (p.r[t] - p.R[t] @ gx[t]) for t in range(1, last)), np.zeros(p.T * k))
    Sz = np.linalg.inv(Lam)
    mz = Sz @ h
    return Gx @ mz + gx, np.einsum("tij,jk,tlk->til", Gx, Sz, Gx), (Gx, gx, mz, Sz)


L_Q = np.linalg.cholesky(Q)
post0, post1 = state_posterior(p0, x0), state_posterior(p1, x0)
mean0, cov0, latent0 = dense_posterior(p0, x0)
mean1, cov1, latent1 = dense_posterior(p1, x0, L=L_Q)
for post, mean, cov in ((post0, mean0, cov0), (post1, mean1, cov1)):
    close(post.mean, mean)
    close(post.cov, cov)
print("state_posterior = dense posterior, with Q = 0 and with Q > 0")

# %% [markdown]
# ## 3.3 Forward and backward messages, eqs. (33)–(44)
#
# **Forward** (33): $\mu_{x_{t-1}\to x_t}(x_t) = \mathcal N(x_t|s_t, S_t)$ is the distribution of $x_t$ given
# $x_0$ and the tasks *before* $t$:
#
# $$s_t = a + A(S_{t-1}^{-1} + R_{t-1})^{-1}(S_{t-1}^{-1}s_{t-1} + r_{t-1}),\qquad
#   S_t = \Sigma + A(S_{t-1}^{-1} + R_{t-1})^{-1}A^\top. \tag{33}$$
#
# **Backward**, in canonical form with the task at $t$ absorbed (36)–(37), $\bar V_t = V_t^{-1} + R_t$,
# $\bar v_t = V_t^{-1}v_t + r_t$, is the likelihood of the tasks from $t$ on, as a function of $x_t$:
#
# $$\bar V_t = R_t + (A^\top - K)\bar V_{t+1}A,\qquad \bar v_t = r_t + (A^\top - K)(\bar v_{t+1} - \bar V_{t+1}a),
#   \qquad K = A^\top\bar V_{t+1}\big[\bar V_{t+1} + \Sigma^{-1}\big]^{-1}. \tag{41–42}$$
#
# The **posterior** is the product $\mathcal N(x_t|s_t,S_t)\,\mathcal N[x_t|\bar v_t, \bar V_t]$ (eq. 5 of
# notebook 1): precision $S_t^{-1} + \bar V_t$.
#
# > **Correction to the notes — errata E8** ([docs/errata.md, section 2](../docs/errata.md#section-2)).
# > (33) as printed needs $S_t$ invertible, (41)–(42) need $\Sigma$ invertible and the moment form (34) needs
# > $A$ invertible; (39) has $V_{t+1}^{-1}$ where $V_t^{-1}$ is meant, and the proof of (40) has a spurious
# > $A^{-1}$. `qpcontrol` uses inverse-free forms, e.g. $\bar V_t = R_t + A^\top(I + \bar V_{t+1}\Sigma)^{-1}\bar V_{t+1}A$,
# > which need none of these — and $\Sigma$ *is* singular here when $Q = 0$ ($m = 1 < n = 2$).
#
# With $Q > 0$ everything is invertible, so the printed forms can be typed in and compared:

# %%
fwd1, bwd1 = forward_messages(p1, x0), backward_messages(p1)
Sig = transition_covariance(p1)[0]
inv = np.linalg.inv

# (33) as printed, from t = 1 (S_0 = 0: x_0 is known, so the first step is s_1 = A x0 + a, S_1 = Sigma)
close(fwd1.s[1], A @ x0 + a)
close(fwd1.S[1], Sig)
for t in range(2, T + 1):
    Si = inv(fwd1.S[t - 1])
    M = inv(Si + R[t - 1])
    close(fwd1.s[t], a + A @ M @ (Si @ fwd1.s[t - 1] + r[t - 1]))
    close(fwd1.S[t], Sig + A @ M @ A.T)
# ... and against the dense posterior with only the tasks before t
for t in range(1, T + 1):
    m_t, c_t, _ = dense_posterior(p1, x0, L=L_Q, tasks_before=t)
    close(fwd1.s[t], m_t[t])
    close(fwd1.S[t], c_t[t])

# (41)-(42) as printed (and (43)-(44), the same written without K)
Vb, vb = R[T], r[T]
for t in range(T - 1, -1, -1):
    K = A.T @ Vb @ inv(Vb + inv(Sig))
    Vb_43 = R[t] + A.T @ (np.eye(2) - Vb @ inv(Vb + inv(Sig))) @ Vb @ A
    Vb, vb = R[t] + (A.T - K) @ Vb @ A, r[t] + (A.T - K) @ (vb - Vb @ a)
    close(Vb, bwd1.Vbar[t])
    close(vb, bwd1.vbar[t])
    close(Vb_43, bwd1.Vbar[t])

# the backward message is the posterior divided by the forward message (precisions subtract)
for t in range(1, T + 1):
    close(inv(cov1[t]) - inv(fwd1.S[t]), bwd1.Vbar[t])
    close(inv(cov1[t]) @ mean1[t] - inv(fwd1.S[t]) @ fwd1.s[t], bwd1.vbar[t])

# (34), the moment form of the backward message (needs A invertible; it is here)
bm = backward_messages(p1, form="moment")
for t in range(T):
    Vbar_next_inv = inv(bwd1.Vbar[t + 1])
    close(bm.mean[t], -inv(A) @ a + inv(A) @ Vbar_next_inv @ bwd1.vbar[t + 1])
    close(bm.cov[t], inv(A) @ (Sig + Vbar_next_inv) @ inv(A).T)
print("(33), (34), (41)-(44) as printed agree with the messages when Q > 0")

# %% [markdown]
# **The task message (35).** The cost at $t$ sends $x_t$ the message
#
# $$\mu_{\hat c_t\to x_t}(x_t) = \mathcal N[x_t\,|\,r_t, R_t] \tag{35}$$
#
# — the likelihood $\exp\{-\tfrac12(x_t^\top R_tx_t - 2r_t^\top x_t)\}$ of (29) up to a constant factor. At the final time
# ($R_T$ invertible) it is checked pointwise: $\log\mathcal N[x|r_T, R_T]$, evaluated as the moment form
# $\mathcal N(x\,|\,R_T^{-1}r_T, R_T^{-1})$ by hand, minus $-\tfrac12(x^\top R_Tx - 2r_T^\top x)$ is the same number at every $x$.
# It is also the term by which the backward message with the task absorbed differs from the one without, (36):
# $\bar V_t - R_t$ is the precision of the backward message from the future alone.

# %%
Xp = rng.standard_normal((6, 2))
mean_T, cov_T = np.linalg.solve(R[T], r[T]), np.linalg.inv(R[T])
D_T = Xp - mean_T
log_msg = -0.5 * np.einsum("ki,ij,kj->k", D_T, R[T], D_T) - 0.5 * np.log(np.linalg.det(2 * np.pi * cov_T))
log_lik = -0.5 * (np.einsum("ki,ij,kj->k", Xp, R[T], Xp) - 2 * Xp @ r[T])
close(log_msg - log_lik, np.full(6, (log_msg - log_lik)[0]))                         # (35): proportional
close(bwd1.Vbar[T], R[T])                                                              # nothing after T: only (35)

# %% [markdown]
# The picture of the three Gaussians for the position: the forward message knows only the tasks *before* $t$ —
# it is the prior (spreading from the known $x_0$) until the via-point, then jumps; the backward message knows only
# the tasks *from* $t$ on — it is pinned at the via-point and at the goal and spreads away from them. Their product,
# the posterior, is narrow where either is.

# %%
time_s = np.arange(T + 1) * tau
bwd_mean = np.array([np.linalg.solve(bwd1.Vbar[t], bwd1.vbar[t]) for t in range(T + 1)])
bwd_sd = np.array([np.sqrt(inv(bwd1.Vbar[t])[0, 0]) for t in range(T + 1)])
fwd_sd = np.sqrt(fwd1.S[:, 0, 0])
post_sd = np.sqrt(post1.cov[:, 0, 0])
fig, ax = plt.subplots(figsize=(10, 3.8))
ax.fill_between(time_s, fwd1.s[:, 0] - 2 * fwd_sd, fwd1.s[:, 0] + 2 * fwd_sd, color="tab:blue", alpha=0.15)
ax.plot(time_s, fwd1.s[:, 0], color="tab:blue", label=r"forward $\mathcal{N}(x_t|s_t,S_t)$ ±2σ")
ax.fill_between(time_s, bwd_mean[:, 0] - 2 * bwd_sd, bwd_mean[:, 0] + 2 * bwd_sd, color="tab:orange", alpha=0.15)
ax.plot(time_s, bwd_mean[:, 0], color="tab:orange", label=r"backward $\mathcal{N}[x_t|\bar v_t,\bar V_t]$ ±2σ")
ax.fill_between(time_s, post1.mean[:, 0] - 2 * post_sd, post1.mean[:, 0] + 2 * post_sd, color="tab:red", alpha=0.3)
ax.plot(time_s, post1.mean[:, 0], color="tab:red", lw=2, label="posterior = forward × backward")
ax.plot([time_s[t_via], time_s[T]], [1.0, 0.0], "kx", ms=10, mew=2, label="task targets")
# every band fits: the limits come from the bands themselves, the legend sits beside the axes
lo_band = min((fwd1.s[:, 0] - 2 * fwd_sd).min(), (bwd_mean[:, 0] - 2 * bwd_sd).min())
hi_band = max((fwd1.s[:, 0] + 2 * fwd_sd).max(), (bwd_mean[:, 0] + 2 * bwd_sd).max())
ax.set(xlabel="time [s]", ylabel="position [m]", ylim=(lo_band - 0.1, hi_band + 0.1),
       title="messages for the position, $Q > 0$")
ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 3.4 The exact relation to Riccati: $Q = 0$ and $Q > 0$ side by side
#
# The notes: "They correspond exactly to the Riccati equations (26), (27) except for the dependence on $Q$
# which interacts directly with the control cost metric $H$."
#
# > **Made precise — errata E9** ([docs/errata.md, section 2](../docs/errata.md#section-2)).
# > The backward potentials $\bar V_t, \bar v_t$ are the Riccati $V_t, v_t$ of the LQ problem with controls
# > $[B\ \ L]$, $LL^\top = Q$, and control cost $\mathrm{diag}(H, I)$: **the noise acts as a free extra control**
# > (it costs $e^\top e$, exactly its prior). With $Q = 0$ they are the Riccati potentials of the original
# > problem and the posterior mean is its optimal trajectory. With $Q > 0$ they differ — while the LQG policy
# > and $V_t$ do not depend on $Q$ at all (notebook 2).

# %%
bwd0 = backward_messages(p0)
ric = riccati(p1)  # = riccati(p0): the LQG potentials do not depend on Q
aug = LQProblem(A, a, np.hstack([B, L_Q]), R, r, np.diag([H[0, 0], 1.0, 1.0]), T=T)  # noise as control
ric_aug = riccati(aug)

# Q = 0: the messages are the Riccati equations, the posterior mean is the optimal trajectory
close(bwd0.Vbar, riccati(p0).V)
close(bwd0.vbar, riccati(p0).v)
optimal = rollout(p0, x0).x
close(post0.mean, optimal)

# Q > 0: they are the Riccati equations of the augmented problem, not of the original one
close(bwd1.Vbar, ric_aug.V)
close(bwd1.vbar, ric_aug.v)
close(post1.mean, rollout(aug, x0).x)
close(ric.V, riccati(p0).V)
gap = np.abs(bwd1.Vbar - ric.V).max()
assert not np.allclose(bwd1.Vbar, ric.V, rtol=EXACT.rtol, atol=EXACT.atol)
print(f"Q > 0: max |Vbar - V_Riccati| = {gap:.3g}; via-point reached: posterior mean {post1.mean[t_via, 0]:.3f}, "
      f"optimal LQG trajectory {optimal[t_via, 0]:.3f}")

# %% [markdown]
# **Try it: the process noise $Q$.** The slider scales the noise, $Q = s\,Q_1$ with $Q_1 = \mathrm{diag}(5\cdot 10^{-3}, 0.05)$
# the noise above. What to notice: the optimal LQG trajectory (dashed) never moves — the policy ignores $Q$ — but the
# posterior mean does: the more noise, the more of the way to the via-point the posterior lets the *noise* do for free
# (E9), so it reaches further towards the target at 1 while its band widens. At $s = 0$ the two coincide. Each frame is
# checked: the posterior mean is the optimal trajectory of the problem with the noise as an extra control.

# %%
Q_SCALES = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


def posterior_for(s):
    p = p0.with_noise(s * Q) if s else p0
    post = state_posterior(p, x0)
    Bn = np.hstack([B, np.sqrt(s) * L_Q]) if s else B
    Hn = np.diag([H[0, 0], 1.0, 1.0]) if s else H
    close(post.mean, rollout(LQProblem(A, a, Bn, R, r, Hn, T=T), x0).x)  # E9: noise as a free extra control
    return post


posteriors = {s: posterior_for(s) for s in Q_SCALES}


def draw_Q(fig, s):
    post = posteriors[s]
    sd = np.sqrt(post.cov[:, 0, 0])
    ax = fig.subplots()
    ax.fill_between(time_s, post.mean[:, 0] - 2 * sd, post.mean[:, 0] + 2 * sd, color="tab:red", alpha=0.2,
                    label="posterior ±2σ")
    ax.plot(time_s, post.mean[:, 0], color="tab:red", lw=2, label="posterior mean")
    ax.plot(time_s, optimal[:, 0], "k--", lw=1.5, label="optimal LQG trajectory (any Q)")
    ax.plot([time_s[t_via], time_s[T]], [1.0, 0.0], "kx", ms=10, mew=2, label="task targets")
    ax.set(xlabel="time [s]", ylabel="position [m]", ylim=(-1.2, 2.2),
           title=f"posterior over the position, Q = {s:g} × Q₁: at the via-point {post.mean[t_via, 0]:.3f}")
    ax.legend(fontsize=8, loc="upper left", ncol=2)


interactive(draw_Q, Q_SCALES, name="s (Q = s Q₁)", default=1.0, figsize=(7.5, 3.8),
            alt="posterior mean and band of the position for the chosen noise scale")

# %% [markdown]
# The posterior is a distribution over whole trajectories. Samples from the dense posterior (latents drawn
# from their posterior Gaussian, then mapped to states) must have the mean and the bands of `state_posterior`:

# %%
def sample_trajectories(latent, size):
    Gx, gx, mz, Sz = latent
    zs = rng.multivariate_normal(mz, Sz, size=size)
    return np.einsum("tij,kj->kti", Gx, zs) + gx


fig, axs = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
for ax, post, latent, title in ((axs[0], post0, latent0, "$Q = 0$"), (axs[1], post1, latent1, "$Q > 0$")):
    paths = sample_trajectories(latent, N_SAMPLES)
    D = paths[:, :, 0] - post.mean[:, 0]
    err = np.abs(D.mean(axis=0))
    assert np.all(err <= Z * D.std(axis=0, ddof=1) / np.sqrt(N_SAMPLES) + EXACT.atol), title
    sd = np.sqrt(post.cov[:, 0, 0])
    ax.plot(time_s, paths[:40, :, 0].T, color="tab:red", alpha=0.12, lw=0.8)
    ax.fill_between(time_s, post.mean[:, 0] - 2 * sd, post.mean[:, 0] + 2 * sd, color="tab:red", alpha=0.2,
                    label="posterior ±2σ")
    ax.plot(time_s, post.mean[:, 0], color="tab:red", lw=2, label="posterior mean")
    ax.plot(time_s, optimal[:, 0], "k--", lw=1.5, label="optimal LQG trajectory")
    if post is post1:
        ax.plot(time_s, rollout(aug, x0).x[:, 0], ":", color="tab:green", lw=2.5,
                label="optimal, noise as extra control")
    ax.plot([time_s[t_via], time_s[T]], [1.0, 0.0], "kx", ms=10, mew=2)
    ax.set(xlabel="time [s]", title=f"posterior over trajectories, {title}")
    ax.legend(fontsize=8, loc="lower center")
axs[0].set_ylabel("position")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 3.5 What the factor of two in (28) changes
#
# With (28) as printed, $\exp\{-c_t\} = \exp\{-\tfrac12(x^\top 2R\,x - 2\cdot 2r^\top x + u^\top 2H\,u)\}$:
# the problem with $2R, 2r, 2H$. With $Q = 0$ all three scale together and the latent posterior's precision and
# linear term both double: the **mean is unchanged** (the optimal trajectory either way) and the **covariance
# halves**. With $Q > 0$ the noise prior does not scale, so the mean changes too.

# %%
p0_x2 = LQProblem(A, a, B, 2 * R, 2 * r, 2 * H, T=T)
post0_x2 = state_posterior(p0_x2, x0)
close(post0_x2.mean, post0.mean)
close(post0_x2.cov, 0.5 * post0.cov)
post1_x2 = state_posterior(p0_x2.with_noise(Q), x0)
assert not np.allclose(post1_x2.mean, post1.mean, rtol=EXACT.rtol, atol=EXACT.atol)
print(f"Q > 0, via-point: posterior mean {post1.mean[t_via, 0]:.4f} with exp(-c/2), "
      f"{post1_x2.mean[t_via, 0]:.4f} with exp(-c)")

# %% [markdown]
# **Summary.** The forward messages (33), the backward messages (34), (41)–(44) and the posterior agree with a
# dense posterior over the whole trajectory (wherever the printed forms can be evaluated, E8). The exact
# relation to Riccati (E9): with $Q = 0$ the backward messages are the Riccati potentials and the posterior
# mean is the optimal trajectory; with $Q > 0$ they are the Riccati potentials of the problem in which the
# noise is a free extra control. The likelihood convention needs $\exp\{-\tfrac12 c_t\}$ (E7).

# %% [markdown]
# ## Exercises
#
# Each exercise is checked by `qpcontrol.teaching.checkers.check`, which computes the truth with its own code (test data
# from a fixed seed). Replace `None` by your answer and run the cell; `None` prints what is asked.
#
# **Exercise 3.1 (derive and check).** Write `transition_cov(Q, B, H)`, the covariance $\Sigma$ of $x_{t+1}$ given $x_t$ once the control
# $u \sim \mathcal N(0, H^{-1})$ is integrated out (31)–(32).

# %%
from qpcontrol.teaching.checkers import check

check("3.1", None)

# %% [markdown]
# **Exercise 3.2 (change this and predict).** With $Q = 0$, use (28) as printed ($\exp\{-c_t\}$ instead of $\exp\{-\tfrac12 c_t\}$). By what factor
# does the posterior covariance change? (Section 3.5 shows it; predict it first.)

# %%
check("3.2", None)

# %% [markdown]
# **Exercise 3.3 (derive and check).** Write `forward_step(s, S, R, r, A, a, Sigma)` returning `(s_next, S_next)`, one step of the forward
# message (33): absorb the task $\mathcal N[x|r, R]$ into $\mathcal N(x|s, S)$, then push through the dynamics.

# %%
check("3.3", None)
