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
# # 8 · Optimal dynamic control and operational space control on a 7-joint arm
#
# > **What you will learn:** one torque-level control step (95)–(96), operational space control as the case $H = M^{-1}$, torque limits in the QP form.
# >
# > **What to notice:** every $H$ gives the same task error; the null-space motion is what $H$ decides. Slider: the choice of $H$.
# > Each notebook ends with exercises that check your answers.
#
# Section 3.7 of the notes: a robot with dynamics $\ddot q = M^{-1}(u + F)$ ($M$ the mass matrix, $F$ the bias force —
# gravity, Coriolis and centrifugal terms — and $u$ the joint torques) should realise a task acceleration
# $\ddot y = J\ddot q + \dot J\dot q$ with the least torque in a metric $H$. That is once more the hard-constraint
# problem (77), now in the torques; with $H = M^{-1}$ it is Khatib's **operational space control**.
#
# The robot is the 7-joint Franka Emika Panda (`qpcontrol.Panda`: kinematics and dynamics from its published
# parameters, evaluated by CasADi); the task is the position of its flange ($d = 3$), so four joint directions are
# left free — the null space, where the choice of $H$ shows. The checks: dense KKT solves, the dynamics simulated
# with numpy, finite differences of the forward kinematics, and the exact solution of the task-error dynamics.

# %%
import casadi as ca
import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg as sla

from qpcontrol import (
    Panda, Status, available_solvers, build_operational_space_qp, operational_space, operational_space_parameters,
    solver_tolerance,
)
from qpcontrol.teaching import close, fast_mode, interactive
from qpcontrol.tolerances import EXACT, MID

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: a shorter simulation
T_SIM = 1.0 if FAST else 3.0  # [s]
DT = 0.01                     # [s]
rng = np.random.default_rng(8)

panda = Panda()
n = panda.dof



# Everything the controller needs at a state, as one CasADi function called through preallocated buffers
# (`Function.buffer()`: about 10 times cheaper than five ordinary calls); checked once against the model's functions.
qs, qds = ca.SX.sym("q", n), ca.SX.sym("qd", n)
_all = ca.Function("panda_state", [qs, qds], [ca.densify(e) for e in (
    panda.fk(qs), panda.jacobian(qs)[:3, :], panda.jacobian_dot(qs, qds)[:3, :], panda.mass_matrix(qs), panda.bias(qs, qds))])
_buffer, _run = _all.buffer()
_q_in, _qd_in = np.zeros(n), np.zeros(n)
_outs = [np.zeros(3), np.zeros(3 * n), np.zeros(3 * n), np.zeros(n * n), np.zeros(n)]
_buffer.set_arg(0, memoryview(_q_in))
_buffer.set_arg(1, memoryview(_qd_in))
for i, o in enumerate(_outs):
    _buffer.set_res(i, memoryview(o))


def model(q, qd):
    """Flange position y, its 3 x 7 Jacobian J and Jdot, the mass matrix M and the bias force F at (q, qd)."""
    _q_in[:], _qd_in[:] = q, qd
    _run()
    y, J, Jd, M, F = _outs
    return y.copy(), J.reshape(3, n, order="F").copy(), Jd.reshape(3, n, order="F").copy(), M.reshape(n, n, order="F").copy(), F.copy()


_q, _qd = panda.q_neutral + 0.1, 0.1 * np.arange(n)
for mine, theirs in zip(model(_q, _qd), (panda.evaluate("fk", _q), panda.evaluate("jacobian", _q)[:3],
                                         panda.evaluate("jacobian_dot", _q, _qd)[:3], panda.evaluate("mass_matrix", _q),
                                         panda.evaluate("bias", _q, _qd))):
    np.testing.assert_array_equal(mine, theirs)


def kkt_95(J, Jdot, qd, yddot, M, F, H, h):
    """Ground truth: (95) as 1/2 u'(2H)u - (2Hh)'u s.t. T u = b, by one dense solve of its KKT system."""
    T = J @ np.linalg.inv(M)
    b = yddot - Jdot @ qd - T @ F
    K = np.block([[2 * H, T.T], [T, np.zeros((3, 3))]])
    return np.linalg.solve(K, np.concatenate([2 * H @ h, b]))[:n]


# %% [markdown]
# ## 8.1 One control step, eqs. (95)–(96)
#
# $$u^* = \operatorname*{argmin}_u\ \|u\|_H - 2h^\top Hu \quad\text{such that}\quad \ddot y - \dot J\dot q - JM^{-1}(u + F) = 0 \tag{95}$$
#
# $$u^* = T_H^\sharp(\ddot y - \dot J\dot q - TF) + (I_n - T_H^\sharp T)h,\qquad T = JM^{-1},\quad T_H^\sharp = H^{-1}T^\top(TH^{-1}T^\top)^{-1}. \tag{96}$$
#
# It is (75) with $q \to u$, $y \to \ddot y - \dot J\dot q - JM^{-1}F$, $J \to JM^{-1}$ and $W \to H$ (the last is missing from the
# notes' text, and $H$ here is the metric, not the potential $H(q)$ of notebook 6: [E36](../docs/errata.md#e36)). Since $\|u\|_H - 2h^\top Hu = \|u - h\|_H - \|h\|_H$,
# $h$ is a *desired* torque and $u^*$ the torque closest to it (in the metric $H$) that achieves the task acceleration.
#
# At the "ready" posture with some joint velocity: (96) against the KKT system; the task acceleration it
# produces, by simulating $\ddot q = M^{-1}(u + F)$ and — independently of the model's $J$ and $\dot J$ — by central
# differences of the forward kinematics along $q(t) = q + \dot q t + \frac12\ddot q t^2$; and for $H = M^{-1}$, Khatib's
# formula $u = J^\top\Lambda(\ddot y - \dot J\dot q) - J^\top\Lambda JM^{-1}F + (I - J^\top\bar J^\top)h$ with the task-space inertia
# $\Lambda = (JM^{-1}J^\top)^{-1}$ and $\bar J = M^{-1}J^\top\Lambda$.
#
# > **A condition the notes leave out — errata E15** ([docs/errata.md](../docs/errata.md#e15)): (96) needs
# > $T = JM^{-1}$, i.e. $J$, of full row rank; at a singular configuration the library refuses the task.

# %%
q1, qd1 = panda.q_neutral.copy(), 0.3 * rng.standard_normal(n)
y1, J1, Jd1, M1, F1 = model(q1, qd1)
yddot1, h1 = rng.standard_normal(3), rng.standard_normal(n)
Minv1 = np.linalg.inv(M1)
B = rng.standard_normal((n, n))
H_random = B @ B.T / n + np.eye(n)
for H in (H_random, Minv1, np.eye(n)):
    u = operational_space(J1, Jd1, qd1, yddot1, M1, F1, H, h1)
    close(u, kkt_95(J1, Jd1, qd1, yddot1, M1, F1, H, h1), scale=np.linalg.cond(M1))
    qdd = np.linalg.solve(M1, u + F1)  # simulate the dynamics
    close(J1 @ qdd + Jd1 @ qd1, yddot1)  # the task acceleration is achieved
    tau = 1e-4
    path = lambda t: q1 + qd1 * t + 0.5 * qdd * t**2  # noqa: E731
    fd = (model(path(tau), qd1)[0] - 2 * model(path(0.0), qd1)[0] + model(path(-tau), qd1)[0]) / tau**2
    close(fd, yddot1, MID)  # ... also by finite differences of phi: independent of J and Jdot

Lam = np.linalg.inv(J1 @ Minv1 @ J1.T)
Jbar = Minv1 @ J1.T @ Lam
khatib = J1.T @ Lam @ (yddot1 - Jd1 @ qd1) - J1.T @ Lam @ J1 @ Minv1 @ F1 + (np.eye(n) - J1.T @ Jbar.T) @ h1
u_osc = operational_space(J1, Jd1, qd1, yddot1, M1, F1, Minv1, h1)
close(u_osc, khatib, scale=np.linalg.cond(M1))
print(f"cond(M) = {np.linalg.cond(M1):.0f}; OSC torque u* = {u_osc.round(3)}")

# the same step as a QP (build_operational_space_qp) on every solver that takes equality constraints
qp = build_operational_space_qp(J1, Jd1, qd1, yddot1, M1, F1, Minv1, h1)
for info in available_solvers("equality"):
    if "structure" in info.capabilities:
        continue  # casadi:hpipm: for staged optimal-control QPs (notebook 2)
    sol = qp.solve(info.name)
    assert sol.status == Status.OPTIMAL, f"{info.name}: {sol.message}"
    np.testing.assert_allclose(sol[qp.variables["u"]], khatib, rtol=info.tolerance.rtol * np.linalg.cond(M1),
                               atol=info.tolerance.atol * np.linalg.cond(M1), err_msg=info.name)
print("the QP form agrees with Khatib's formula on", len(available_solvers("equality")) - 1, "solvers")

# %% [markdown]
# **The remark on Peters et al. (2005).** The notes: "for $h = 0$ this solution is identical to Theorem 1 in (Peters et
# al., 2005)". That theorem writes the torque minimising $u^\top Nu$ subject to a task constraint $A\ddot q = b$ of the
# dynamics $M\ddot q = u + F$ with a pseudo-inverse: $u = N^{-1/2}(AM^{-1}N^{-1/2})^+(b - AM^{-1}F)$. With $A = J$,
# $b = \ddot y - \dot J\dot q$ and $N = H$ this is (96) at $h = 0$; the cell checks it for the three metrics of this
# notebook (with numpy's Moore–Penrose `pinv` and a symmetric square root from `eigh`). For $h \ne 0$ (96) adds the
# null-space term $(I - T_H^\sharp T)h$, which Peters et al. treat separately.

# %%
def inv_sqrt(S):
    w, U = np.linalg.eigh(S)
    return U @ np.diag(w**-0.5) @ U.T


for H in (H_random, Minv1, np.eye(n)):
    Nh = inv_sqrt(H)
    peters = Nh @ np.linalg.pinv(J1 @ Minv1 @ Nh) @ (yddot1 - Jd1 @ qd1 - J1 @ Minv1 @ F1)
    close(operational_space(J1, Jd1, qd1, yddot1, M1, F1, H, np.zeros(n)), peters, scale=np.linalg.cond(M1))
    assert not np.allclose(operational_space(J1, Jd1, qd1, yddot1, M1, F1, H, h1), peters), "h != 0 differs"
print("(96) with h = 0 equals Theorem 1 of Peters et al. (2005) for H = random SPD, M^-1 and I")

# %% [markdown]
# **Why $H = M^{-1}$ is special.** With $\ddot q_h = M^{-1}(h + F)$ the acceleration the desired torque alone would give,
# $u - h = M(\ddot q - \ddot q_h)$, so $\|u - h\|_{M^{-1}} = \|\ddot q - \ddot q_h\|_M$: operational space control picks the
# acceleration closest to $\ddot q_h$ in the kinetic-energy metric (Gauss's principle of least constraint). The
# correction $M(\ddot q - \ddot q_h) = J^\top\lambda$ is then $M$-orthogonal to every null-space direction $z$ ($Jz = 0$): **the
# task does not disturb the null-space acceleration** that $h$ asks for. For another $H$ it does.

# %%
Zn = sla.null_space(J1)  # (7, 4): the joint directions that do not move the flange
qdd_h = np.linalg.solve(M1, h1 + F1)
for label, H in (("H = M⁻¹", Minv1), ("H = I", np.eye(n))):
    qdd = np.linalg.solve(M1, operational_space(J1, Jd1, qd1, yddot1, M1, F1, H, h1) + F1)
    disturbance = np.linalg.norm(Zn.T @ M1 @ (qdd - qdd_h))
    print(f"{label:8s}: null-space part of M (qdd - qdd_h) = {disturbance:.2e}")
    if label == "H = M⁻¹":
        close(Zn.T @ M1 @ (qdd - qdd_h), np.zeros(4), scale=np.linalg.cond(M1))
    else:
        assert disturbance > MID.atol

# %% [markdown]
# ## 8.2 Tracking a moving target with $H = M^{-1}$
#
# The flange should follow a circle of radius 10 cm in the vertical $y$–$z$ plane, once every 1.5 s, starting at rest
# from the ready posture. The commanded task acceleration is a PD law around the target,
#
# $$\ddot y = \ddot y^*(t) + K_d(\dot y^*(t) - J\dot q) + K_p(y^*(t) - \phi(q)),\qquad K_p = 100,\ K_d = 20,$$
#
# and the desired torque $h$ compensates the bias force and holds the posture near the ready one with a joint-space
# PD acting through $M$: $h = -F + M\,(K_n(q_{\rm ready} - q) - D_n\dot q)$, $K_n = 25$, $D_n = 10$.
#
# Since (95) imposes $\ddot y$ exactly, the task error $e = y^* - y$ obeys $\ddot e = -K_d\dot e - K_pe$ whatever the robot does
# in its null space; critically damped ($K_d^2 = 4K_p$), from $e(0) = 0$, $\dot e(0) = \dot y^*(0)$, it is
# $e(t) = \dot y^*(0)\,t\,e^{-10t}$. The closed loop $\dot x = (\dot q,\ M^{-1}(u(x, t) + F))$ is integrated by the classical
# Runge–Kutta method (RK4, $\Delta t$ = 10 ms, the control evaluated at every stage), whose error is $O(\Delta t^4)$; the
# simulated $e(t)$ must match the exact one. At every step the torque is checked against the KKT system of (95)
# and the achieved task acceleration against the simulated dynamics.

# %%
y_ready = model(panda.q_neutral, np.zeros(n))[0]
RADIUS, OMEGA = 0.1, 2 * np.pi / 1.5
KP, KD, KN, DN = 100.0, 20.0, 25.0, 10.0


def target(t):
    """Position, velocity and acceleration of the circle in the y-z plane through the ready position."""
    c, s = np.cos(OMEGA * t), np.sin(OMEGA * t)
    return (y_ready + RADIUS * np.array([0.0, s, 1.0 - c]), RADIUS * OMEGA * np.array([0.0, c, s]),
            RADIUS * OMEGA**2 * np.array([0.0, -s, c]))


def control(q, qd, t, H_of, check=False):
    """The law (96) with the PD task acceleration and the posture torque h; returns (qdd, u)."""
    y, J, Jdot, M, F = model(q, qd)
    ys, yds, ydds = target(t)
    yddot = ydds + KD * (yds - J @ qd) + KP * (ys - y)
    h = -F + M @ (KN * (panda.q_neutral - q) - DN * qd)
    H = H_of(M)
    u = operational_space(J, Jdot, qd, yddot, M, F, H, h)
    qdd = np.linalg.solve(M, u + F)
    if check:
        close(u, kkt_95(J, Jdot, qd, yddot, M, F, H, h), scale=np.linalg.cond(M))
        close(J @ qdd + Jdot @ qd, yddot, scale=np.linalg.cond(M))
    return qdd, u


def simulate(H_of, T=T_SIM, dt=DT, check=False, stop_speed=np.inf):
    """RK4 on x = (q, qd); stops early if the joint speed exceeds stop_speed. Returns times, q, qd, u, task error."""
    x = np.concatenate([panda.q_neutral, np.zeros(n)])
    f = lambda x, t: np.concatenate([x[n:], control(x[:n], x[n:], t, H_of)[0]])  # noqa: E731
    out = {"t": [], "q": [], "qd": [], "u": [], "e": []}
    for k in range(int(round(T / dt)) + 1):
        t = k * dt
        qdd, u = control(x[:n], x[n:], t, H_of, check=check)
        for key, v in (("t", t), ("q", x[:n]), ("qd", x[n:]), ("u", u), ("e", target(t)[0] - model(x[:n], x[n:])[0])):
            out[key].append(v)
        if np.linalg.norm(x[n:]) > stop_speed:
            break
        k1 = np.concatenate([x[n:], qdd])
        k2 = f(x + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = f(x + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = f(x + dt * k3, t + dt)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return {k: np.array(v) for k, v in out.items()}


osc = simulate(np.linalg.inv, check=True)
e_exact = np.outer(osc["t"] * np.exp(-10.0 * osc["t"]), target(0.0)[1])
close(osc["e"], e_exact, MID)
print(f"OSC: max task error {np.abs(osc['e']).max() * 1e3:.2f} mm; max deviation from the exact error dynamics "
      f"{np.abs(osc['e'] - e_exact).max():.1e} m (RK4, dt = {DT * 1e3:.0f} ms)")

# %%
fig, axs = plt.subplots(1, 2, figsize=(11, 3.8))
ys_path = np.array([target(t)[0] for t in osc["t"]])
flange = ys_path - osc["e"]
axs[0].plot(ys_path[:, 1], ys_path[:, 2], "k:", label="target $y^*(t)$")
axs[0].plot(flange[:, 1], flange[:, 2], "tab:blue", label="flange (simulated)")
axs[0].set(xlabel="y [m]", ylabel="z [m]", aspect="equal", title="task space: the flange on its circle")
axs[0].legend(fontsize=8)
axs[1].plot(osc["t"], 1e3 * np.linalg.norm(osc["e"], axis=1), "tab:blue", lw=2, label="simulated")
axs[1].plot(osc["t"], 1e3 * np.linalg.norm(e_exact, axis=1), "k--", label=r"exact: $|\dot y^*(0)|\,t\,e^{-10t}$")
axs[1].set(xlabel="time [s]", ylabel="task error [mm]", title="the error dynamics imposed by (95)")
axs[1].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# ## 8.3 The effect of $H$
#
# The same controller with three metrics: $H = M^{-1}$ (operational space control), $H = I$ (the smallest torque in the
# Euclidean sense) and $H = \operatorname{diag}(\tau_{\max}^{-2})$ (each torque relative to its motor's limit). Every one imposes
# the same task acceleration, so the task error is the same $e(t)$ — checked — but the four null-space directions
# behave very differently. With $H \ne M^{-1}$ the task torque disturbs the null-space acceleration (8.1), and the
# posture PD in $h$ no longer acts as designed. With $H = I$ the joint speeds grow without bound here; the run stops
# once $\|\dot q\|$ passes ten times the Panda's largest joint-speed limit, and the same happens, at the same time,
# with half the step size — it is the closed loop, not the integrator.

# %%
H_choices = {"H = M⁻¹ (OSC)": np.linalg.inv, "H = I": lambda M: np.eye(n),
             "H = diag(τ_max⁻²)": lambda M: np.diag(panda.tau_max ** -2.0)}
STOP = 10 * panda.dq_max.max()
runs = {"H = M⁻¹ (OSC)": osc}
for label in ("H = I", "H = diag(τ_max⁻²)"):
    runs[label] = simulate(H_choices[label], stop_speed=STOP)
    r = runs[label]
    close(r["e"], np.outer(r["t"] * np.exp(-10.0 * r["t"]), target(0.0)[1]), MID)  # the same task error
unstable = runs["H = I"]
t_blow = unstable["t"][-1]
assert t_blow < T_SIM and np.linalg.norm(unstable["qd"][-1]) > STOP, "H = I should run away here"
half = simulate(H_choices["H = I"], T=t_blow + 0.1, dt=DT / 2, stop_speed=STOP)
assert abs(half["t"][-1] - t_blow) <= 2 * DT, (half["t"][-1], t_blow)
assert np.linalg.norm(runs["H = diag(τ_max⁻²)"]["qd"], axis=1).max() < STOP
for label, r in runs.items():
    print(f"{label:22s} max |qd| {np.linalg.norm(r['qd'], axis=1).max():8.2f} rad/s, max |u_j| "
          f"{np.abs(r['u']).max():7.2f} N m, simulated to t = {r['t'][-1]:.2f} s")
print(f"H = I: |qd| > {STOP:.1f} rad/s at t = {t_blow:.2f} s (dt = {DT}), {half['t'][-1]:.3f} s (dt = {DT / 2})")



def null_speed(r):
    """|(I - J^+ J) qd|: the part of the joint velocity that does not move the flange (J^+ by numpy's pinv)."""
    out = []
    for q, qd in zip(r["q"], r["qd"]):
        J = model(q, qd)[1]
        out.append(np.linalg.norm(qd - np.linalg.pinv(J) @ (J @ qd)))
    return np.array(out)


null_speeds = {label: null_speed(r) for label, r in runs.items()}
for label, r in runs.items():  # the task part is the same for every H, so the speeds differ in the null space
    assert np.all(null_speeds[label] <= np.linalg.norm(r["qd"], axis=1) * (1 + EXACT.rtol))
MATH = {"H = M⁻¹ (OSC)": r"$H = M^{-1}$ (OSC)", "H = I": r"$H = I$", "H = diag(τ_max⁻²)": r"$H = \mathrm{diag}(\tau_{\max}^{-2})$"}

fig, axs = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
for ax, (label, r) in zip(axs.flat, runs.items()):
    ax.plot(r["t"], r["u"], lw=1)
    ax.set(title=f"torques, {MATH[label]}", ylabel="u [N m]")
axs[0, 0].legend([f"joint {j + 1}" for j in range(n)], fontsize=7, ncol=2)
for label, r in runs.items():
    line, = axs[1, 1].semilogy(r["t"], null_speeds[label], label=f"{MATH[label]}: null-space part")
    axs[1, 1].semilogy(r["t"], np.linalg.norm(r["qd"], axis=1), ":", color=line.get_color(), lw=1)
axs[1, 1].axhline(STOP, color="k", lw=0.8, ls="--", label="10 × the speed limit")
axs[1, 1].set(ylabel="joint speed [rad/s]",
              title=r"null-space speed $\|(I - J^+J)\dot q\|$ (dotted: total $\|\dot q\|$)")
axs[1, 1].legend(fontsize=8)
for ax in axs[1]:
    ax.set_xlabel("time [s]")
plt.tight_layout()
plt.show()

# %% [markdown]
# **Try it: the choice of $H$.** The control chooses the metric; left the seven torques, right the flange's task error
# (the same for every $H$) and the joint speed split into its null-space part and the total. What to notice: the task
# error does not move at all; what changes is everything the task does not fix — the torques and the null-space motion.
# With $H = I$ the null-space speed runs away, with $H = M^{-1}$ the posture PD keeps it small.

# %%
def draw_H_choice(fig, label):
    r = runs[label]
    ax_u, ax_v = fig.subplots(1, 2)
    ax_u.plot(r["t"], r["u"], lw=1)
    ax_u.set(xlabel="time [s]", ylabel="u [N m]", xlim=(0, T_SIM), ylim=(-90, 90), title=f"torques, {MATH[label]}")
    ax_u.legend([f"joint {j + 1}" for j in range(n)], fontsize=6, ncol=4, loc="lower left")
    ax_v.semilogy(r["t"], null_speeds[label], color="tab:purple", label=r"null-space part $\|(I - J^+J)\dot q\|$ [rad/s]")
    ax_v.semilogy(r["t"], np.linalg.norm(r["qd"], axis=1), ":", color="tab:purple", label=r"total $\|\dot q\|$ [rad/s]")
    ax_v.semilogy(r["t"], np.linalg.norm(r["e"], axis=1), color="tab:green", label="task error [m]")
    ax_v.axhline(STOP, color="k", lw=0.8, ls="--", label="10 × the speed limit")
    ax_v.set(xlabel="time [s]", xlim=(0, T_SIM), ylim=(1e-5, 1e3), title="what the task fixes, and what it does not")
    ax_v.legend(fontsize=6, loc="lower right")


interactive(draw_H_choice, tuple(runs), name="H", default="H = M⁻¹ (OSC)", figsize=(9.0, 3.6),
            alt="torques, task error and joint speeds of the operational-space controller for the chosen metric H")

# %% [markdown]
# ## 8.4 Torque limits: the QP form
#
# Suppose the elbow motor (joint 4) can give only 24 N m instead of 87. Operational space control needs up to about
# 27 N m there on this motion, and no closed form can be told otherwise. The QP form takes the limits as a box,
# $-u_{\max} \le u \le u_{\max}$ (`build_operational_space_qp(..., u_min=, u_max=)`): it keeps the task constraint and
# redistributes the torque through the null space. Here the controller runs as a digital one would, at 100 Hz: the
# QP is built once, updated in place from the state at each sample (`qp.update(**operational_space_parameters(...))`),
# and the torque is held for the 10 ms in between while RK4 integrates the dynamics.
#
# Each step's QP solution is certified independently: the joints found at a bound are fixed there, the remaining
# equality-constrained QP is solved densely, and the KKT conditions must hold — the same point, and bound multipliers
# of the right sign (for a convex QP that proves optimality).

# %%
u_max = panda.tau_max.copy()
u_max[3] = 24.0
SOLVER = "daqp"
tol_qp = solver_tolerance(SOLVER)


def certify_box_qp(P, c, A, b, lo, hi, x, tol):
    """KKT certificate of min 1/2 x'Px + c'x s.t. A x = b, lo <= x <= hi at x, with the active set read off x."""
    at_lo, at_hi = x <= lo + tol.atol * 10, x >= hi - tol.atol * 10
    fixed = at_lo | at_hi
    free = ~fixed
    xf = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
    m = A.shape[0]
    K = np.block([[P[np.ix_(free, free)], A[:, free].T], [A[:, free], np.zeros((m, m))]])
    rhs = np.concatenate([-(c[free] + P[np.ix_(free, fixed)] @ xf[fixed]), b - A[:, fixed] @ xf[fixed]])
    sol = np.linalg.solve(K, rhs)
    xf[free] = sol[: free.sum()]
    g = P @ xf + c + A.T @ sol[free.sum():]  # = z_lo - z_hi on the fixed joints
    np.testing.assert_allclose(x, xf, rtol=tol.rtol * 10, atol=tol.atol * 10)
    assert np.all(g[at_lo] >= -tol.atol * 10 * np.abs(P).max()) and np.all(g[at_hi] <= tol.atol * 10 * np.abs(P).max())
    return int(fixed.sum())


def run_digital(use_qp, T=T_SIM):
    x = np.concatenate([panda.q_neutral, np.zeros(n)])
    y, J, Jdot, M, F = model(x[:n], x[n:])
    qp = build_operational_space_qp(J, Jdot, x[n:], np.zeros(3), M, F, np.linalg.inv(M), u_min=-u_max, u_max=u_max)
    out = {"t": [], "u": [], "u_closed": [], "e": [], "active": 0}
    for k in range(int(round(T / DT)) + 1):
        t = k * DT
        q, qd = x[:n], x[n:]
        y, J, Jdot, M, F = model(q, qd)
        ys, yds, ydds = target(t)
        yddot = ydds + KD * (yds - J @ qd) + KP * (ys - y)
        h = -F + M @ (KN * (panda.q_neutral - q) - DN * qd)
        Minv = np.linalg.inv(M)
        if use_qp:
            qp.update(**operational_space_parameters(J, Jdot, qd, yddot, M, F, H=Minv, h=h))
            sol = qp.solve(SOLVER)
            assert sol.status == Status.OPTIMAL, f"t = {t:.2f}: {sol.message}"
            u = sol[qp.variables["u"]]
            assert np.all(np.abs(u) <= u_max + tol_qp.atol), f"t = {t:.2f}: a torque limit is violated"
            T_ = J @ Minv
            out["active"] += certify_box_qp(2 * Minv, -2 * Minv @ h, T_, yddot - Jdot @ qd - T_ @ F, -u_max, u_max, u,
                                            tol_qp) > 0
            close(J @ np.linalg.solve(M, u + F) + Jdot @ qd, yddot, tol_qp, scale=np.linalg.cond(M))  # task kept
        u_closed = operational_space(J, Jdot, qd, yddot, M, F, Minv, h)  # the closed form at the same state
        if not use_qp:
            u = u_closed
        out["u_closed"].append(u_closed)
        out["t"].append(t)
        out["u"].append(u)
        out["e"].append(ys - y)
        f = lambda x: np.concatenate([x[n:], np.linalg.solve(model(x[:n], x[n:])[3], u + model(x[:n], x[n:])[4])])  # noqa: E731
        k1 = f(x)
        k2 = f(x + 0.5 * DT * k1)
        k3 = f(x + 0.5 * DT * k2)
        k4 = f(x + DT * k3)
        x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return {k: np.array(v) for k, v in out.items()}


free_run = run_digital(use_qp=False)
limited = run_digital(use_qp=True)
assert np.abs(free_run["u"][:, 3]).max() > u_max[3], "the closed form should need more than the elbow can give"
assert limited["active"] > 0
print(f"elbow torque: closed form up to {np.abs(free_run['u'][:, 3]).max():.2f} N m, QP up to "
      f"{np.abs(limited['u'][:, 3]).max():.4f} N m (limit {u_max[3]:.0f}); a bound was active in {limited['active']} "
      f"of {len(limited['t'])} steps; max task error {1e3 * np.abs(free_run['e']).max():.2f} mm (closed form), "
      f"{1e3 * np.abs(limited['e']).max():.2f} mm (QP)")

fig, axs = plt.subplots(1, 2, figsize=(12, 3.8))
axs[0].plot(free_run["t"], free_run["u"][:, 3], "tab:red", label="closed form (96), H = M^-1")
axs[0].plot(limited["t"], limited["u"][:, 3], "tab:blue", label="QP with the torque box")
axs[0].axhline(u_max[3], color="k", lw=0.8, ls="--", label="elbow limit")
axs[0].set(xlabel="time [s]", ylabel="$u_4$ [N m]", title="the elbow torque")
axs[0].legend(fontsize=8)
for j in range(n):
    axs[1].plot(limited["t"], limited["u"][:, j] - limited["u_closed"][:, j], lw=1, label=f"joint {j + 1}")
axs[1].set(xlabel="time [s]", ylabel="QP $-$ closed form [N m]",
           title="where the QP puts the missing elbow torque (same state)")
axs[1].legend(fontsize=7, ncol=2)
plt.tight_layout()
plt.show()

# %% [markdown]
# The QP holds the elbow at its limit while the closed form would exceed it and shifts torque to the other joints
# (right: the difference to the closed form at the same state is zero whenever no bound is active). The task
# acceleration at every sample is still the commanded one (checked), so the task error stays about what it is without
# the limit (printed above); the posture — the null space — pays.
#
# **Summary.** (96) is the KKT solution of (95) for any $H$ and realises the task acceleration exactly (checked by
# simulation and by finite differences); with $H = M^{-1}$ it is Khatib's operational space control, whose task
# torques leave the null-space acceleration alone. In closed loop the task error follows the exact error dynamics for
# every $H$, but the null space does not: with $H = I$ it runs away on this task. Torque limits are a box the QP form
# honours while keeping the task.

# %% [markdown]
# ## Exercises
#
# Each exercise is checked by `qpcontrol.teaching.checkers.check`, which computes the truth with its own code (test data
# from a fixed seed). Replace `None` by your answer and run the cell; `None` prints what is asked.
#
# **Exercise 8.1 (derive and check).** Write `osc_torque(J, Jdot, qd, yddot, M, F, h)`, the torque (96) for $H = M^{-1}$.

# %%
from qpcontrol.teaching.checkers import check

check("8.1", None)

# %% [markdown]
# **Exercise 8.2 (change this and predict).** Does the task acceleration $J\ddot q + \dot J\dot q$ that (96) produces depend on $H$? Answer `True`
# or `False`, then compare with the slider of 8.3.

# %%
check("8.2", None)

# %% [markdown]
# **Exercise 8.3 (change this and predict).** With $K_p = 100$ and $K_d = 20$ (critically damped) and $e(0) = 0$, when does the task error of 8.2
# peak, in seconds?

# %%
check("8.3", None)
