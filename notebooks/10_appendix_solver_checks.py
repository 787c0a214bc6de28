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

# %%

# %% [markdown]
# # Appendix · Solver checks
#
# > **What this is:** quality assurance, not teaching. Notebooks 2 and 5 write a control problem as one QP through the
# > project's DSL and solve it on one or two solvers; here the same two QPs go to **every installed solver**, each
# > answer is compared with the closed form at that solver's tolerance tier (`qpcontrol.solver_tolerance`), and the
# > errors and times are charted.
#
# The times include building the solver's data (first solve). They are one noisy measurement on whatever machine
# runs the notebook; compare ratios within one run, not absolute numbers.

# %%
import time

import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg as sla

from qpcontrol import (
    LQProblem, Status, available_solvers, build_hard_constraint_qp, build_lq_qp, hard_constraint_minimizer, riccati,
    rollout, solver_tolerance,
)
from qpcontrol.teaching import close, fast_mode, spd

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: a shorter horizon
T = 40 if FAST else 100
rng = np.random.default_rng(10)

# %% [markdown]
# ## A.1 The LQ problem of notebook 2 as one QP, on every solver
#
# The mass–spring chain of notebook 2 (three masses, forces on the first and the last, a push on the last, exact
# zero-order hold), noise-free, as the whole-horizon QP `build_lq_qp`; the ground truth is the Riccati recursion and
# its rollout. `casadi:hpipm` is given the stage structure; `kkt` is a sparse LU on the KKT system. (HiGHS is left out:
# its QP solver ends with a "solve error" status on this problem; qpOASES because its dense mode needs about 20 s.)

# %%
k_masses, tau, stiffness, damping = 3, 0.05, 4.0, 0.1
n, m = 2 * k_masses, 2
Lap = stiffness * (2 * np.eye(k_masses) - np.eye(k_masses, k=1) - np.eye(k_masses, k=-1))
Lap[-1, -1] = stiffness
Ac = np.block([[np.zeros((k_masses, k_masses)), np.eye(k_masses)], [-Lap, -damping * np.eye(k_masses)]])
Bc = np.zeros((n, m))
Bc[k_masses, 0] = Bc[n - 1, 1] = 1.0
dc = np.zeros(n)
dc[n - 1] = 0.5
Mc = np.zeros((n + m + 1, n + m + 1))
Mc[:n, :n], Mc[:n, n:n + m], Mc[:n, -1] = Ac, Bc, dc
E = sla.expm(Mc * tau)
A, B, a = E[:n, :n], E[:n, n:n + m], E[:n, -1]
x_ref = np.zeros((T + 1, n))
x_ref[:, k_masses - 1] = 0.5 * np.sin(2 * np.pi * np.arange(T + 1) * tau / 2.5)
Rw = np.diag([1.0] * (k_masses - 1) + [20.0] + [0.1] * k_masses)
R = np.array([Rw] * T + [10 * Rw])
r = np.einsum("tij,tj->ti", R, x_ref)
problem = LQProblem(A, a, B, R, r, 0.01 * np.eye(m), T=T)
x0 = np.zeros(n)

wanted = ["kkt", "osqp", "clarabel", "piqp", "proxqp", "daqp", "quadprog", "scs", "casadi:hpipm",
          "casadi:osqp", "casadi:proxqp", "casadi:qrqp"]
installed = {s.name for s in available_solvers("equality")}
solvers = [s for s in wanted if s in installed]
qp = build_lq_qp(problem, x0)
xv, uv = qp.variables["x"], qp.variables["u"]

t0 = time.perf_counter()
for _ in range(10):
    ric = riccati(problem)
    ref = rollout(problem, x0, ric)
t_riccati = (time.perf_counter() - t0) / 10

times, errors = {}, {}
for name in solvers:
    t0 = time.perf_counter()
    sol = qp.solve(name)
    times[name] = time.perf_counter() - t0
    tol = solver_tolerance(name)
    assert sol.status == Status.OPTIMAL, f"{name}: {sol.status} {sol.message}"
    np.testing.assert_allclose(sol[uv], ref.u, rtol=tol.rtol, atol=tol.atol, err_msg=name)
    np.testing.assert_allclose(sol[xv], ref.x, rtol=tol.rtol, atol=tol.atol, err_msg=name)
    np.testing.assert_allclose(sol.objective, ric.value(0, x0), rtol=tol.rtol, atol=tol.atol, err_msg=name)
    errors[name] = (np.abs(sol[xv] - ref.x).max(), tol)

print(f"{'method':16s} {'time [ms]':>10s} {'x Riccati':>10s} {'max |x - x_Riccati|':>20s}")
print(f"{'riccati+rollout':16s} {1e3 * t_riccati:10.2f} {1.0:10.1f}")
for name, tm in sorted(times.items(), key=lambda kv: kv[1]):
    print(f"{name:16s} {1e3 * tm:10.2f} {tm / t_riccati:10.1f} {errors[name][0]:20.1e}")

fig, axs = plt.subplots(1, 2, figsize=(11, 3.8))
names = ["riccati+rollout"] + sorted(times, key=times.get)
axs[0].barh(names, [1e3 * t_riccati] + [1e3 * times[s] for s in names[1:]], color="tab:blue")
axs[0].set(xscale="log", xlabel="time [ms] (one solve, setup included)", title=f"the LQ problem as one QP, T = {T}")
by_err = sorted(errors, key=lambda s: errors[s][0])
axs[1].barh(by_err, [max(errors[s][0], 1e-17) for s in by_err], color="tab:orange", label="max |x − x_Riccati|")
axs[1].plot([errors[s][1].atol for s in by_err], by_err, "k|", ms=14, mew=2, label="the solver's tolerance tier")
axs[1].set(xscale="log", xlabel="error against the Riccati trajectory", title="accuracy")
axs[1].legend(fontsize=8, loc="lower right")
plt.tight_layout()
plt.show()

# %% [markdown]
# ## A.2 The hard-constraint problem (77) of notebook 5, on every solver
#
# `build_hard_constraint_qp` on random data ($d = 2$, $n = 5$), every installed solver that takes equality constraints —
# QP solvers and the NLP solvers IPOPT and SQP alike — against the dense KKT solve of (77). (`casadi:hpipm` is left out:
# it solves staged optimal-control QPs; without a stage structure it stops at its iteration limit.)

# %%
d, nq = 2, 5
J, y, W, h = rng.standard_normal((d, nq)), rng.standard_normal(d), spd(nq, rng), rng.standard_normal(nq)
KKT = np.block([[2 * W, J.T], [J, np.zeros((d, d))]])
q75 = np.linalg.solve(KKT, np.concatenate([2 * W @ h, y]))[:nq]
close(hard_constraint_minimizer(J, y, W, h), q75)
qp77 = build_hard_constraint_qp(J, y, W, h)
qv = qp77.variables["q"]
results = {}
for info in available_solvers("equality"):
    if "structure" in info.capabilities:
        continue
    t0 = time.perf_counter()
    sol = qp77.solve(info.name)
    elapsed = time.perf_counter() - t0
    assert sol.status == Status.OPTIMAL, f"{info.name}: {sol.status} {sol.message}"
    np.testing.assert_allclose(sol[qv], q75, rtol=info.tolerance.rtol, atol=info.tolerance.atol, err_msg=info.name)
    close(J @ sol[qv], y, info.tolerance)  # the hard constraint holds
    results[info.name] = (np.abs(sol[qv] - q75).max(), elapsed, info.tolerance)

print(f"{'solver':16s} {'max |q - q75|':>14s} {'tier':>6s} {'time [ms]':>10s}")
for name, (err, tm, tol) in sorted(results.items(), key=lambda kv: kv[1][0]):
    print(f"{name:16s} {err:14.1e} {tol.name:>6s} {1e3 * tm:10.2f}")

names = sorted(results, key=lambda s: results[s][0])
fig, ax = plt.subplots(figsize=(8, 4))
ax.barh(names, [max(results[s][0], 1e-17) for s in names], color="tab:blue", label="max |q − q75|")
ax.plot([results[s][2].atol for s in names], names, "k|", ms=14, mew=2, label="the solver's tolerance tier")
ax.set(xscale="log", xlabel="error against the dense KKT solution of (77)",
       title="eq. (77) on every solver that takes equality constraints")
ax.legend(fontsize=8, loc="lower right")
plt.tight_layout()
plt.show()
