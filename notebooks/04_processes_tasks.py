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
# # 4 · Kinematic, pseudo-dynamic and dynamic processes with task variables
#
# > **What you will learn:** the kinematic, pseudo-dynamic and dynamic process models, the task costs in task space and their iterated linearisation, the structured Riccati block forms.
# >
# > **What to notice:** the via-point weight trades reaching against effort; the printed block forms belong to another integrator (E12). Slider: the via-point weight.
# > Each notebook ends with exercises that check your answers.
#
# Sections 2.3–2.7 of the notes specialise LQG to robots: the state is the posture $q$ (kinematic control)
# or the posture and its velocity $(q, \dot q)$ (pseudo-dynamic and dynamic control), and the cost is written
# in **task space** — where the hand should be — through a kinematic map $\phi(q)$ and its Jacobian
# $J = \partial\phi/\partial q$. Because $\phi$ is nonlinear, the costs are linearised around a guess
# $\hat q_t$ and the LQ problem is solved again and again: an **iterated linearisation** (Gauss–Newton).
#
# This notebook checks the three process models against their defining equations, then makes a planar
# three-link arm reach through via-points, and compares the iterated linearisation with the exact nonlinear
# program solved by IPOPT (through the project's DSL).

# %%
import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

from qpcontrol import (
    QP, DynamicTask, KinematicTask, PlanarArm, Status, dynamic_process, dynamic_task_costs, kinematic_process, pseudo_dynamic_process, riccati, riccati_structured, rollout, solve_kinematic_tasks, solver_tolerance, sqnorm,
)
from qpcontrol.qp import apply
from qpcontrol.teaching import close, draw_arm, fast_mode, interactive, joint_positions, spd
from qpcontrol.tolerances import EXACT

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: shorter horizons, fewer samples
N_SAMPLES = 20_000 if FAST else 400_000
rng = np.random.default_rng(4)
Z = 4.0  # Monte-Carlo checks: within four standard errors (false alarm ~6e-5; the seed makes runs identical)
IPOPT = solver_tolerance("casadi:ipopt")


# %% [markdown]
# ## 4.1 The three processes
#
# **Kinematic** (45)–(46): the control is the step of the posture, $q_{t+1} = q_t + u_t + \xi$, so
# $A = B = I$, $a = 0$.
#
# **Pseudo-dynamic** (52)–(55): the control is an acceleration,
#
# $$P(q_{t+1}|\dot q_{t+1}, q_t) = \mathcal N(q_{t+1}\,|\,q_t + \tau\dot q_{t+1}, W^{-1}),\qquad
#   P(\dot q_{t+1}|\dot q_t, u_t) = \mathcal N(\dot q_{t+1}\,|\,\dot q_t + \tau u_t, Q), \tag{52–53}$$
#
# and substituting (53) into (52) gives $A = \begin{pmatrix} I & \tau I\\ 0 & I\end{pmatrix}$,
# $B = \begin{pmatrix}\tau^2 I\\ \tau I\end{pmatrix}$ and the state noise $(\eta_q + \tau\eta_v,\ \eta_v)$.
#
# > **Corrections to the notes — errata E10, E11** ([docs/errata.md, section 2](../docs/errata.md#section-2)).
# > (55) prints $B = (\tau^2, 1)^\top$; simulating (52)–(53) gives $(\tau^2, \tau)^\top$, as (54) prints (E10).
# > (54) and (61) print the noise covariance $\mathrm{diag}(W^{-1}, Q)$; since the velocity noise also enters the
# > position, it is $\begin{pmatrix}W^{-1} + \tau^2 Q & \tau Q\\ \tau Q & Q\end{pmatrix}$ (E11).

# %%
tau, d = 0.05, 2
kin = kinematic_process(3, T=5)
assert np.array_equal(kin.A, np.broadcast_to(np.eye(3), (5, 3, 3))) and np.array_equal(kin.B, kin.A)
assert not kin.a.any()

W_q, Q_v = 20 * spd(d, rng), 0.5 * spd(d, rng)
pseudo = pseudo_dynamic_process(d, T=1, tau=tau, W=W_q, Q=Q_v)

# E10: one noise-free step of (52)-(53), simulated literally
q, qd, u = rng.standard_normal(d), rng.standard_normal(d), rng.standard_normal(d)
qd_next = qd + tau * u                 # (53)
q_next = q + tau * qd_next             # (52)
x, x_next = np.concatenate([q, qd]), np.concatenate([q_next, qd_next])
close(pseudo.A[0] @ x + pseudo.B[0] @ u, x_next)
B_55 = np.vstack([tau**2 * np.eye(d), np.eye(d)])  # (55) as printed
assert not np.allclose(pseudo.A[0] @ x + B_55 @ u, x_next), "(55) as printed should not reproduce (52)-(53)"

# E11: the state noise of one step, by sampling eta_q ~ N(0, W^-1), eta_v ~ N(0, Q) and simulating (52)-(53)
eta_q = rng.multivariate_normal(np.zeros(d), np.linalg.inv(W_q), size=N_SAMPLES)
eta_v = rng.multivariate_normal(np.zeros(d), Q_v, size=N_SAMPLES)
qd_s = qd + tau * u + eta_v
q_s = q + tau * qd_s + eta_q
xi = np.hstack([q_s, qd_s]) - x_next
prods = np.einsum("ki,kj->kij", xi, xi)
emp, se = prods.mean(axis=0), prods.std(axis=0, ddof=1) / np.sqrt(N_SAMPLES)
assert np.all(np.abs(emp - pseudo.Q[0]) <= Z * se), "noise covariance of the process"
printed = np.block([[np.linalg.inv(W_q), np.zeros((d, d))], [np.zeros((d, d)), Q_v]])  # (54) as printed
assert np.any(np.abs(emp - printed) > Z * se), "(54) as printed should be rejected by the samples"
print("sampled state noise covariance:\n", emp.round(4), "\nprocess model:\n", pseudo.Q[0].round(4))

# %% [markdown]
# **Dynamic** (59)–(62): the control is a torque, $\ddot q = M^{-1}(u + F)$, with the mass matrix $M(q)$ and the
# bias force $F(q, \dot q)$ (gravity, Coriolis) of the robot. Here they come from a planar three-link arm
# (uniform rods; `PlanarArm` derives $M$ and $F$ from the Lagrangian with CasADi), evaluated at a posture:
# $B = \begin{pmatrix}\tau^2 M^{-1}\\ \tau M^{-1}\end{pmatrix}$ and the drift $a = BF$.

# %%
arm = PlanarArm([0.5, 0.4, 0.3])
n = arm.dof
q_hat, qd_hat = np.array([0.2, 0.4, 0.3]), np.array([0.5, -0.3, 0.2])
M_hat = arm.evaluate("mass_matrix", q_hat)
F_hat = arm.evaluate("bias", q_hat, qd_hat)
dyn = dynamic_process(4, tau, M_hat, F_hat)
u = rng.standard_normal(n)
qdd = np.linalg.solve(M_hat, u + F_hat)        # (60): the equations of motion
qd_next = qd_hat + tau * qdd
q_next = q_hat + tau * qd_next                 # (59)
close(dyn.A[0] @ np.concatenate([q_hat, qd_hat]) + dyn.a[0] + dyn.B[0] @ u, np.concatenate([q_next, qd_next]))
close(dyn.a[0], dyn.B[0] @ F_hat)              # (62)
print("bias force F(q, qd) (mostly gravity):", F_hat.round(3))

# %% [markdown]
# **Structured Riccati steps** (56)–(58), (63)–(65). The notes offer block formulas "might be computationally
# more efficient". `riccati_structured` implements the block step for any $B = (b_1G, b_2G)^\top$ and is checked
# here against the general recursion on both processes.
#
# > **Correction to the notes — errata E12** ([docs/errata.md, section 2](../docs/errata.md#section-2)).
# > (56) is the Riccati step for the *explicit* integrator $q_{t+1} = q_t + \tau\dot q_t$, i.e. $B = (0, \tau)^\top$,
# > not for (54)'s $B = (\tau^2, \tau)^\top$; its column factor should be $(V^2, \tau V^2 + V^4)$, (57) should end in
# > $v^2$ and (58) lacks $B^\top$. The cell types (56) in for $d = 1$ and shows which integrator it belongs to.

# %%
T4 = 8
for proc in (pseudo_dynamic_process(n, T4, tau, W=100 * np.eye(n), Q=0.01 * np.eye(n)),
             dynamic_process(T4, tau, M_hat, F_hat, Q=0.01 * np.eye(n))):
    prob = proc.problem([spd(2 * n, rng) for _ in range(T4 + 1)], rng.standard_normal((T4 + 1, 2 * n)),
                        [spd(n, rng) for _ in range(T4)])
    general, structured = riccati(prob), riccati_structured(prob, proc)
    for name in ("V", "v", "c", "K", "k"):
        close(getattr(structured, name), getattr(general, name))

for integrator, matches in (("explicit", True), ("semi-implicit", False)):
    proc = pseudo_dynamic_process(1, 1, tau, integrator=integrator)
    prob = proc.problem([spd(2, rng), spd(2, rng)], rng.standard_normal((2, 2)), [spd(1, rng)])
    Vn = prob.R[1]
    V1, V2, V3, V4 = Vn[0, 0], Vn[0, 1], Vn[1, 0], Vn[1, 1]
    col = np.array([[V3], [tau * V3 + V4]])
    eq56 = (prob.R[0] + Vn + tau * np.array([[0, V1], [V1, V2 + V3 + tau * V1]])
            - tau**2 * col @ col.T / (prob.H[0, 0, 0] + tau**2 * V4))
    assert np.allclose(eq56, riccati(prob).V[0], rtol=EXACT.rtol, atol=EXACT.atol) == matches, integrator
print("(56) as printed is the step of the explicit integrator, not of (54)")

# %% [markdown]
# **The other block forms, typed in** (for $d = 1$, the explicit integrator they belong to, E12). With
# $S = H + \tau^2V^4$ and the column $c = (V^3,\ \tau V^3 + V^4)^\top$ of $V_{t+1}$:
#
# $$v_t = r + v_{t+1} + \tau\begin{pmatrix}0\\ v^1\end{pmatrix} - \tau^2\,c\,S^{-1}v^2,\qquad
#   u_t^*(x) = -S^{-1}\tau\,(c^\top x - v^2) \tag{57–58, corrected}$$
#
# and for the dynamic process, $B = (0, \tau M^{-1})^\top$, $a = BF$, $S = H + \tau^2M^{-\top}V^4M^{-1}$:
#
# $$V_t = R + V_{t+1} + \tau\begin{pmatrix}0 & V^1\\ V^1 & V^2 + V^3 + \tau V^1\end{pmatrix} - \tau^2\,c\,M^{-1}S^{-1}M^{-\top}c^\top,
#   \qquad u_t^*(x) = -S^{-1}\tau M^{-\top}\big(c^\top x + \tau V^4M^{-1}F - v^2\big), \tag{63, 65, corrected}$$
#
# $$v_t = r + A^\top(v_{t+1} - V_{t+1}a) + \tau^2\,c\,M^{-1}S^{-1}M^{-\top}\big(\tau V^4M^{-1}F - v^2\big),\qquad a = BF = (0,\ \tau M^{-1}F)^\top. \tag{64, corrected}$$
#
# (57) as printed ends in the vector $v_{t+1}$ where the scalar $v^2$ belongs, and (58), (65) lack the factor $B^\top$
# (they apply $S^{-1}$ to the whole $2d$-vector $V_{t+1}(Ax + a) - v_{t+1}$). The drift terms of (64) as printed
# ($2V^2F$, $2V^4F$, no $M^{-1}$) were not reproduced (E12); the form above is derived from the general recursion with
# the drift $a = BF$ of (62). Each typed-in line is checked against one step of the general recursion (`riccati`, $T = 1$).

# %%
def one_step(proc, seed):
    g = np.random.default_rng(seed)
    prob = proc.problem([spd(2, g), spd(2, g)], g.standard_normal((2, 2)), [spd(1, g)])
    return prob, riccati(prob)


prob, ric1 = one_step(pseudo_dynamic_process(1, 1, tau, integrator="explicit"), 57)
Vn, vn, Hs = prob.R[1], prob.r[1], prob.H[0, 0, 0]
c_col = np.array([Vn[1, 0], tau * Vn[1, 0] + Vn[1, 1]])
S_57 = Hs + tau**2 * Vn[1, 1]
close(ric1.v[0], prob.r[0] + vn + tau * np.array([0.0, vn[0]]) - tau**2 * c_col * vn[1] / S_57)  # (57), corrected
close(ric1.K[0][0], tau * c_col / S_57)                                                         # (58): K
close(ric1.k[0][0], tau * vn[1] / S_57)                                                         # (58): k

M1, F1 = np.array([[1.7]]), np.array([0.4])
prob, ric1 = one_step(dynamic_process(1, tau, M1, F1, integrator="explicit"), 63)
Vn, vn, Hs, Mi = prob.R[1], prob.r[1], prob.H[0, 0, 0], 1.0 / M1[0, 0]
V1, V2, V3, V4 = Vn[0, 0], Vn[0, 1], Vn[1, 0], Vn[1, 1]
c_col = np.array([V3, tau * V3 + V4])
S_63 = Hs + tau**2 * Mi * V4 * Mi
close(ric1.V[0], prob.R[0] + Vn + tau * np.array([[0, V1], [V1, V2 + V3 + tau * V1]])
      - tau**2 * np.outer(c_col, c_col) * Mi / S_63 * Mi)                                     # (63)
close(ric1.K[0][0], tau * Mi * c_col / S_63)                                                  # (65): K
close(ric1.k[0][0], -tau * Mi * (tau * V4 * Mi * F1[0] - vn[1]) / S_63)                        # (65): k
A_e, a_e = np.array([[1.0, tau], [0.0, 1.0]]), np.array([0.0, tau * Mi * F1[0]])
close(prob.A[0], A_e)
close(prob.a[0], a_e)                                                                           # a = B F (62)
close(ric1.v[0], prob.r[0] + A_e.T @ (vn - Vn @ a_e)
      + tau**2 * c_col * Mi / S_63 * Mi * (tau * V4 * Mi * F1[0] - vn[1]))                      # (64), corrected
print("(57), (58), (63), (65) in the corrected forms above equal one step of the general recursion")

# %% [markdown]
# ## 4.2 Kinematic control with task variables: reaching through via-points, eqs. (47)–(49)
#
# The arm should move its hand through two via-points and to a final target, with a weak preference for the
# zero posture. With targets $y^*_{i,t}$ and precisions $C_{i,t}^{-1}$ (zero when a task is inactive), the cost
# of the kinematic process is
#
# $$c_t = \|u_t\|_H + \sum_i \|y^*_{i,t} - \phi_i(q_t)\|_{C_i^{-1}}
#   \approx \|u_t\|_H + \sum_i \|y^*_{i,t} - \phi_i(\hat q_t) + J_i\hat q_t - J_i q_t\|_{C_i^{-1}}, \tag{47}$$
#
# i.e. (18) with $R_t = \sum_i J_i^\top C_i^{-1}J_i$ and $r_t = \sum_i J_i^\top C_i^{-1}(y^*_{i,t} - \phi_i(\hat q_t) + J_i\hat q_t)$
# (48)–(49). `solve_kinematic_tasks` repeats *linearise at $\hat q$ → Riccati → roll out → new $\hat q$* with a
# backtracking line search on the exact cost. Its fixed point satisfies the first-order conditions of the exact
# nonlinear problem, which is written below with `apply(arm.fk, q[t])` and solved by IPOPT **from the initial
# posture** — an independent solver and an independent starting point.

# %%
T = 12 if FAST else 24
q0 = np.array([0.2, 0.4, 0.3])
H = 10.0 * np.eye(n)
targets = {T // 3: [0.7, 0.6], 2 * T // 3: [0.3, 0.9], T: [-0.2, 0.8]}  # time -> hand position
y_star, prec = np.zeros((T + 1, 2)), np.zeros(T + 1)
for t, y in targets.items():
    y_star[t], prec[t] = y, 1e3
qs = ca.SX.sym("q", n)
posture = ca.Function("posture", [qs], [qs])
tasks = [KinematicTask(arm.fk, y_star, prec), KinematicTask(posture, np.zeros(n), 1e-2)]

gn = solve_kinematic_tasks(tasks, q0, H, T)
assert gn.converged, gn.costs[-3:]
assert np.all(np.diff(gn.costs) <= EXACT.atol * np.maximum(1.0, gn.costs[1:])), "the line search went uphill"

# the exact problem, through the DSL: sum_t u'Hu + sum_t sum_i ||y* - phi_i(q_t)||^2_{C^-1}
def kinematic_nlp(prec):
    """The exact nonlinear problem with hand-task precisions prec[t], solved by IPOPT from the initial posture."""
    nlp = QP()
    qv = nlp.variable("q", (T + 1, n))
    cost = sqnorm(qv[1:] - qv[:-1], np.broadcast_to(H, (T, n, n)))
    for t in range(1, T + 1):
        if prec[t] > 0:
            cost = cost + sqnorm(apply(arm.fk, qv[t]) - y_star[t], prec[t] * np.eye(2))
        cost = cost + sqnorm(qv[t], 1e-2 * np.eye(n))
    nlp.minimize(cost)
    nlp.subject_to(qv[0] == q0)
    sol = nlp.solve("casadi:ipopt", initial={"q": np.tile(q0, (T + 1, 1))})
    assert sol.status == Status.OPTIMAL, sol.message
    return sol, qv


sol, qv = kinematic_nlp(prec)
np.testing.assert_allclose(sol[qv], gn.q, rtol=IPOPT.rtol, atol=IPOPT.atol)
np.testing.assert_allclose(sol.objective, gn.costs[-1], rtol=IPOPT.rtol, atol=IPOPT.atol)
print(f"iterated linearisation: {gn.iterations} iterations, exact cost {gn.costs[-1]:.8f}; "
      f"IPOPT: {sol.objective:.8f}, max |q difference| {np.abs(sol[qv] - gn.q).max():.1e}")

# %% [markdown]
# Both are local methods. For these targets they find the same optimum; with targets further apart (for instance
# $(0.8, 0.5)$, $(0.1, 0.9)$, $(-0.5, 0.6)$) the iterated linearisation was seen to settle in a different, much
# worse local optimum than IPOPT — a good experiment to try.

# %% [markdown]
# To draw the arm we need the positions of all joints, not only of the hand; `qpcontrol.teaching.joint_positions`
# gives them (absolute link angles are the cumulative sums of the joint angles). The hand position must agree with
# the CasADi kinematics the tasks used.

# %%
close(joint_positions(gn.q[T], arm.lengths)[-1], arm.evaluate("fk", gn.q[T]))

fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1.4, 1]})
draw_arm(axs[0], gn.q, arm.lengths, every=max(1, T // 12), hand_path=True)
axs[0].set(xlim=(-1.0, 1.3), ylim=(-0.4, 1.3), title=f"kinematic control through via-points (T = {T})")
for t, y in targets.items():
    axs[0].plot(*y, "rx", ms=10, mew=2)
    axs[0].annotate(f"t = {t}", y, textcoords="offset points", xytext=(6, 6), fontsize=8)
ipopt_hand = np.array([joint_positions(qt, arm.lengths)[-1] for qt in sol[qv]])
axs[0].plot(ipopt_hand[:, 0], ipopt_hand[:, 1], "o", mfc="none", color="tab:orange", ms=6, label="IPOPT, exact NLP")
axs[0].legend(fontsize=8, loc="lower left")
axs[1].semilogy(np.maximum(np.array(gn.costs) - sol.objective, 1e-16), "o-")
axs[1].set(xlabel="iteration", ylabel="exact cost − IPOPT optimum", title="convergence of the iterated linearisation")
plt.tight_layout()
plt.show()

# %% [markdown]
# **Try it: the via-point weight.** The slider sets the precision $\varrho = C^{-1}$ of the two via-point tasks (the final
# target keeps $10^3$). What to notice: with a small $\varrho$ the hand cuts the corners — the via-points are only
# suggestions against the control cost $\|u_t\|_H$ — and as $\varrho$ grows the path is pulled through them, at the price
# of larger steps. Checked for every value: the iteration converged, and the distance to the via-points never grows
# with $\varrho$ (a larger weight on a term of a minimised sum cannot increase that term at the optimum). Each frame is
# the exact problem solved by IPOPT, certified by the iterated linearisation: started at IPOPT's answer, its
# first-order test passes at once. (Started from $q_0$ instead, the iterated linearisation does *not* reach its
# tolerance within 100 iterations for $\varrho \le 100$ — a slow, linearly converging Gauss–Newton; the via-point
# weight $10^3$ above converges in about 20.)

# %%
VIA_PRECISIONS = (1.0, 10.0, 100.0, 1e3, 1e4)
via_times = sorted(targets)[:2]


def reach_with(rho):
    prec_v = prec.copy()
    prec_v[via_times] = rho
    sol_v, qv_v = kinematic_nlp(prec_v)
    run = solve_kinematic_tasks([KinematicTask(arm.fk, y_star, prec_v), tasks[1]], q0, H, T, q_init=sol_v[qv_v])
    assert run.converged and run.iterations == 0, rho  # IPOPT's point passes the first-order test as it is
    miss = sum(np.sum((arm.evaluate("fk", run.q[t]) - y_star[t]) ** 2) for t in via_times)
    return run, miss


reaches = {rho: reach_with(rho) for rho in VIA_PRECISIONS}
misses = np.array([reaches[rho][1] for rho in VIA_PRECISIONS])
assert np.all(np.diff(misses) <= EXACT.atol * np.maximum(1.0, misses[:-1])), misses


def draw_via(fig, rho):
    run, miss = reaches[rho]
    ax = fig.subplots()
    draw_arm(ax, run.q, arm.lengths, every=max(1, T // 12), hand_path=True)
    for t, y in targets.items():
        ax.plot(*y, "rx", ms=10, mew=2)
        ax.annotate(f"t = {t}" + (" (via)" if t in via_times else " (final)"), y, textcoords="offset points",
                    xytext=(6, 6), fontsize=8)
    ax.set(xlim=(-1.0, 1.3), ylim=(-0.4, 1.3),
           title=f"via-point precision ϱ = {rho:g}: squared miss at the via-points {miss:.2e} m²")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8, loc="lower left")


interactive(draw_via, VIA_PRECISIONS, name="ϱ (via-point precision)", default=1e3, figsize=(6.0, 4.6),
            alt="the arm's motion through the via-points for the chosen via-point precision")

# %% [markdown]
# ## 4.3 (Pseudo-)dynamic control with task variables, eqs. (66)–(68)
#
# With the state $(q, \dot q)$ the tasks can also ask for hand *velocities* $\dot x^*_{i,t}$ with precision
# $\nu_{i,t}$ — here: be at rest ($\dot x^* = 0$) at the final target. The notes linearise
#
# $$c_t = \sum_i \varrho_{i,t}\|x^*_{i,t} - \phi_i(q_t)\|^2 + \nu_{i,t}\|\dot x^*_{i,t} - J_i\dot q_t\|^2 + u_t^\top H u_t \tag{66}$$
#
# into $R_t = \sum_i \mathrm{diag}(\varrho_{i,t}J_i^\top J_i,\ \nu_{i,t}J_i^\top J_i)$ and
# $r_t = \sum_i(\varrho_{i,t}J_i^\top(x^*_{i,t} - \phi_i(\hat q_t) + J_i\hat q_t),\ \nu_{i,t}J_i^\top\dot x^*_{i,t})$
# (67)–(68), with $J_i = J_i(\hat q_t)$ held fixed. Below, the same loop as in 4.2 runs on the pseudo-dynamic
# process with these costs (`dynamic_task_costs`), and IPOPT solves the exact problem with the linear dynamics as
# constraints — first without, then with the velocity task.
#
# > **A condition on (66)–(68), found while writing this notebook** (E25 in
# > [docs/errata.md](../docs/errata.md#section-2)). The position term is linearised in $q$, but the velocity term
# > $\nu\|\dot x^* - J(q)\dot q\|^2$ keeps $J$ frozen at $\hat q$ and drops its dependence on $q$. With $\nu = 0$ the
# > iteration's fixed point is the optimum of the exact problem; with $\nu > 0$ it is not — it is a stationary point
# > only where $N^\top(\dot x^* - J\dot q) = 0$, $N = \partial(J(q)\dot q)/\partial q$. Linearising $J(q)\dot q$ in both
# > $q$ and $\dot q$ (Gauss–Newton on the residual) replaces the velocity part of (67)–(68) by
# > $R_t \mathrel{+}= \nu G^\top G$, $r_t \mathrel{+}= \nu G^\top(\dot x^* + N\hat q)$ with $G = [N\ \ J]$, which couples
# > $q$ and $\dot q$; that iteration converges to the exact optimum again.

# %%
T = 16 if FAST else 20
proc = pseudo_dynamic_process(n, T, tau)
H_acc = 1e-2 * np.eye(n)
x0 = np.concatenate([q0, np.zeros(n)])
x_star, rho = np.zeros((T + 1, 2)), np.zeros(T + 1)
x_star[T // 2], rho[T // 2] = [0.8, 0.5], 1e2   # via-point
x_star[T], rho[T] = [0.3, 0.9], 1e3             # final target
qd_s = ca.SX.sym("qd", n)
hand_velocity = ca.Function("hand_velocity", [qs, qd_s], [ca.mtimes(arm.jacobian(qs), qd_s)])
N_fn = ca.Function("N", [qs, qd_s], [ca.jacobian(ca.mtimes(arm.jacobian(qs), qd_s), qs)])


def exact_cost(x, u, nu):
    c = float(np.einsum("ti,ij,tj->", u, H_acc, u))
    for t in range(1, T + 1):
        c += rho[t] * np.sum((x_star[t] - arm.evaluate("fk", x[t, :n])) ** 2)
        c += nu[t] * np.sum((arm.evaluate("jacobian", x[t, :n]) @ x[t, n:]) ** 2)
    return c


def iterate(nu, full_gauss_newton, max_iter=200, tol=1e-11):
    """The fixed-point iteration linearise -> Riccati -> roll out, as the notes describe it (full steps)."""
    task = DynamicTask(arm.fk, x_star, np.zeros(2), rho, 0.0 if full_gauss_newton else nu)
    x = np.tile(x0, (T + 1, 1))
    for it in range(max_iter):
        R, r = dynamic_task_costs([task], x[:, :n])  # (67)-(68)
        if full_gauss_newton:
            for t in np.flatnonzero(nu):
                J, N = arm.evaluate("jacobian", x[t, :n]), np.asarray(N_fn(x[t, :n], x[t, n:]))
                G = np.hstack([N, J])  # Jacobian of J(q) qd with respect to (q, qd)
                R[t] += nu[t] * G.T @ G
                r[t] += nu[t] * G.T @ (N @ x[t, :n])  # xdot* = 0
        R[0], r[0] = 0.0, 0.0
        prob = proc.problem(R, r, np.broadcast_to(H_acc, (T, n, n)))
        new = rollout(prob, x0, riccati(prob))
        step = np.abs(new.x - x).max()
        x = new.x
        if step < tol:
            return x, new.u, exact_cost(x, new.u, nu), it + 1
    raise AssertionError(f"no convergence in {max_iter} iterations (last step {step:.2e})")


def exact_nlp(nu):
    """The exact problem through the DSL, solved by IPOPT from rest at the initial posture."""
    p = QP()
    x, u = p.variable("x", (T + 1, 2 * n)), p.variable("u", (T, n))
    obj = sqnorm(u, np.broadcast_to(H_acc, (T, n, n)))
    for t in range(1, T + 1):
        if rho[t] > 0:
            obj = obj + sqnorm(apply(arm.fk, x[t, :n]) - x_star[t], rho[t] * np.eye(2))
        if nu[t] > 0:
            obj = obj + sqnorm(apply(hand_velocity, x[t, :n], x[t, n:]), nu[t] * np.eye(2))
    p.minimize(obj)
    for t in range(T):
        p.subject_to(x[t + 1] == proc.A[t] @ x[t] + proc.B[t] @ u[t] + proc.a[t])
    p.subject_to(x[0] == x0)
    s = p.solve("casadi:ipopt", initial={"x": np.tile(x0, (T + 1, 1)), "u": np.zeros((T, n))})
    assert s.status == Status.OPTIMAL, s.message
    return s[x], s.objective


results = {}
for label, nu_final in (("no velocity task", 0.0), ("at rest at the end", 50.0)):
    nu = np.zeros(T + 1)
    nu[T] = nu_final
    x_nlp, f_nlp = exact_nlp(nu)
    x_notes, _, f_notes, it_notes = iterate(nu, full_gauss_newton=False)
    x_gn, _, f_gn, it_gn = iterate(nu, full_gauss_newton=True)
    results[label] = (x_nlp, x_notes, x_gn)
    np.testing.assert_allclose(x_gn, x_nlp, rtol=IPOPT.rtol, atol=IPOPT.atol)  # full Gauss-Newton: exact optimum
    if nu_final == 0:
        np.testing.assert_allclose(x_notes, x_nlp, rtol=IPOPT.rtol, atol=IPOPT.atol)
    else:  # (67)-(68) with nu > 0: a different point, with a higher exact cost
        assert not np.allclose(x_notes, x_nlp, rtol=IPOPT.rtol, atol=IPOPT.atol)
        assert f_notes > f_nlp + IPOPT.rtol * abs(f_nlp)
    print(f"{label:20s} exact optimum (IPOPT) {f_nlp:.8f} | (67)-(68): {f_notes:.8f} after {it_notes} iterations, "
          f"max |x - x*| {np.abs(x_notes - x_nlp).max():.1e} | full Gauss-Newton: {f_gn:.8f} after {it_gn}")

# %%
fig, axs = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1, 1.2]})
x_nlp, x_notes, x_gn = results["at rest at the end"]
draw_arm(axs[0], x_nlp[:, :n], arm.lengths, every=max(1, T // 8), hand_path=True)
axs[0].set(xlim=(-1.0, 1.3), ylim=(-0.4, 1.3), title="pseudo-dynamic, at rest at the end (exact optimum)")
axs[0].plot(*x_star[T // 2], "rx", ms=10, mew=2)
axs[0].plot(*x_star[T], "rx", ms=10, mew=2)
axs[0].legend(fontsize=8, loc="lower left")
time_steps = np.arange(T + 1)
for label, style in (("no velocity task", ":"), ("at rest at the end", "-")):
    x_nlp, x_notes, x_gn = results[label]
    # without a velocity task both fixed points are the optimum: their curves coincide, so they get distinct markers
    axs[1].semilogy(time_steps, np.maximum(np.abs(x_notes - x_nlp).max(axis=1), 1e-16), style, color="tab:red",
                    marker="o", mfc="none", ms=6, markevery=2, label=f"(67)-(68), {label}")
    axs[1].semilogy(time_steps, np.maximum(np.abs(x_gn - x_nlp).max(axis=1), 1e-16), style, color="tab:green",
                    marker="x", ms=5, markevery=(1, 2), label=f"full Gauss-Newton, {label}")
axs[1].axhline(IPOPT.atol, color="k", lw=0.8, ls="--", label="IPOPT tolerance tier")
axs[1].set(xlabel="time step t", ylabel=r"$\max_j |x_{t,j} - x^*_{t,j}|$", ylim=(1e-16, 1),
           title="fixed points against the exact optimum (IPOPT)\n(dotted: the two curves lie on each other)")
axs[1].legend(fontsize=7, loc="center left")
plt.tight_layout()
plt.show()

# %% [markdown]
# **Summary.** The kinematic, pseudo-dynamic and dynamic process models reproduce their defining equations
# (with $B = (\tau^2, \tau)^\top$, E10, and the correlated noise, E11); the structured Riccati step equals the
# general one, and (56) as printed belongs to the explicit integrator (E12). The iterated linearisation of the
# kinematic task costs (47)–(49) converges to the optimum of the exact nonlinear problem found by IPOPT; so does
# the pseudo-dynamic one with position tasks (66)–(68). With a velocity task, (67)–(68) converge to a different,
# worse point, because $J$ is held fixed in the velocity term; linearising $J(q)\dot q$ in $q$ too fixes it.

# %% [markdown]
# ## Exercises
#
# Each exercise is checked by `qpcontrol.teaching.checkers.check`, which computes the truth with its own code (test data
# from a fixed seed). Replace `None` by your answer and run the cell; `None` prints what is asked.
#
# **Exercise 4.1 (derive and check).** Write `B_pseudo(tau)`, the $2\times 1$ matrix $B$ of the pseudo-dynamic process (52)–(53) for one
# joint. (The notes' (55) prints $(\tau^2, 1)^\top$: does it pass?)

# %%
from qpcontrol.teaching.checkers import check

check("4.1", None)

# %% [markdown]
# **Exercise 4.2 (derive and check).** Write `noise_cov(Winv, Q, tau)`, the covariance of the state noise of (52)–(53) (E11).

# %%
check("4.2", None)

# %% [markdown]
# **Exercise 4.3 (derive and check).** Write `task_terms(J, Cinv, y_star, phi_hat, q_hat)` returning `(R, r)` of (48)–(49) for one task
# linearised at $\hat q$ ($\phi(q) \approx \hat\phi + J(q - \hat q)$), so that the task cost is $q^\top Rq - 2r^\top q$ + const.

# %%
check("4.3", None)
