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
# # 9 · The same laws on any arm: a UR5 from its URDF
#
# Notebooks 6 and 8 ran the singularity-robust IK (83)–(85) and operational space control (95)–(96) on a planar arm
# and on the Panda. Nothing in those laws is specific to a robot: they need $\phi(q)$, $J(q)$, $\dot J(q, \dot q)$,
# $M(q)$ and $F(q, \dot q)$. `qpcontrol.models.from_urdf` builds all five, as CasADi functions, from a robot's URDF — the
# file format every robot maker ships — for the serial chain from a base link to a tip link.
#
# What you will learn: how to load an arm (and what happens to its branches and fixed joints), how to check a model
# against an independent library, and that the laws of notebooks 6 and 8 carry over unchanged — including the
# bounded step of the regularised IK at a singularity and the exact task-error dynamics of OSC.
#
# The arm is Universal Robots' UR5 from the `example-robot-data` package (installed with the `dev` extra; it is a test
# dependency, not a runtime one). The independent reference is **Pinocchio**, which reads the same file with its own
# parser and computes with its own algorithms.

# %%
import importlib.metadata
import os

import matplotlib.pyplot as plt
import numpy as np
import pinocchio as pin

from qpcontrol import Status, build_regularized_ik_qp, operational_space, regularized_ik
from qpcontrol.models import from_urdf
from qpcontrol.tolerances import EXACT, HIGH, KINEMATICS, MID

FAST = os.environ.get("QPCONTROL_FAST") == "1"  # set by the test suite: shorter runs
rng = np.random.default_rng(9)
ERD = importlib.metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots")
UR5 = ERD / "ur_description" / "urdf" / "ur5_robot.urdf"


def close(actual, desired, tol=EXACT, scale=1.0):
    np.testing.assert_allclose(actual, desired, rtol=tol.rtol * scale, atol=tol.atol * scale)


# %% [markdown]
# ## 9.1 Loading the arm
#
# The UR5's URDF has three leaf links (`base`, `ee_link`, `tool0`), so `from_urdf` needs to be told which one is the
# end effector; without `tip=` it says so and lists them. Fixed joints on the chain fold into the next joint's
# placement; links fixed to a moving link are lumped into it as rigid payload (their mass, centre of mass and
# inertia combined exactly); meshes are never opened.

# %%
try:
    from_urdf(UR5)
except ValueError as exc:  # URDFError is an InputError, a ValueError
    print("without tip:", exc)

ur5 = from_urdf(UR5, tip="tool0")
n = ur5.n
print(f"{ur5.description.robot}: {n} joints {ur5.joint_names}")
print("base", ur5.base, "-> tip", ur5.tip, "; lumped into the last link:", ur5.description.lumped[-1])
print("effort limits [N m]:", ur5.tau_max, "; speed limits [rad/s]:", ur5.dq_max)

# %% [markdown]
# **The check against Pinocchio.** At random configurations and velocities: the tool's pose, the geometric Jacobian
# (linear rows first, base frame — Pinocchio's `LOCAL_WORLD_ALIGNED`), $\dot J$ and the classical acceleration
# $\dot J\dot q$, the mass matrix (CRBA) and the bias $F = -(C\dot q + g)$ (Pinocchio's `nonLinearEffects` is $C\dot q + g$).

# %%
model = pin.buildModelFromUrdf(str(UR5))
data = model.createData()
frame = model.getFrameId("tool0")


def pinocchio(q, qd):
    """Pinocchio's pose, J, Jdot, Jdot qd, M, F of the tool at (q, qd)."""
    pin.framesForwardKinematics(model, data, q)
    T = data.oMf[frame].homogeneous.copy()
    J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
    pin.computeJointJacobiansTimeVariation(model, data, q, qd)
    pin.updateFramePlacements(model, data)
    Jdot = pin.getFrameJacobianTimeVariation(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
    pin.forwardKinematics(model, data, q, qd, np.zeros(n))
    acc = pin.getFrameClassicalAcceleration(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
    M = np.triu(pin.crba(model, data, q))
    return T, J, Jdot, np.r_[acc.linear, acc.angular], M + np.triu(M, 1).T, -pin.nonLinearEffects(model, data, q, qd)


worst = np.zeros(6)
for _ in range(5 if FAST else 20):
    q, qd = rng.uniform(ur5.q_min, ur5.q_max), rng.uniform(-ur5.dq_max, ur5.dq_max)
    want = pinocchio(q, qd)
    got = (ur5.evaluate("pose", q), ur5.evaluate("jacobian", q), ur5.evaluate("jacobian_dot", q, qd),
           ur5.evaluate("jacobian_dot", q, qd) @ qd, ur5.evaluate("mass_matrix", q), ur5.evaluate("bias", q, qd))
    for i, (a, b) in enumerate(zip(got, want)):
        tol = KINEMATICS if i < 4 else EXACT
        scale = max(1.0, np.abs(b).max())
        close(a, b, tol, scale)
        worst[i] = max(worst[i], np.abs(a - b).max() / scale)
print("largest relative deviation from Pinocchio: pose, J, Jdot, Jdot qd, M, F =", [f"{w:.0e}" for w in worst])

# %% [markdown]
# ## 9.2 Singularity-robust IK, eqs. (83)–(85)
#
# The tool's position should reach a target **beyond the arm's reach**, so the arm stretches out towards its elbow
# singularity (the upper arm and forearm aligned), where $J$ loses rank. Each step solves (83),
#
# $$\dot q^* = \operatorname*{argmin}_{\dot q}\ \|\dot y - J\dot q\|^2_{C^{-1}} + \|\dot q\|^2_W, \qquad \dot y = k\,(y^* - \phi(q)),$$
#
# whose closed form (84) is $\dot q^* = (J^\top C^{-1}J + W)^{-1}J^\top C^{-1}\dot y$. With $C = cI$, $W = wI$ and the singular values
# $\sigma_i$ of $J$, each component is scaled by $\sigma_i/(\sigma_i^2 + cw) \le 1/(2\sqrt{cw})$: **the step is bounded by
# $\|\dot y\|/(2\sqrt{cw})$ whatever $J$ does**, while the pseudo-inverse step (79) scales by $1/\sigma_i$ and blows up. Each step
# is checked against an independent solve (numpy's `lstsq` of the whitened stack $[C^{-1/2}J;\ W^{1/2}]$), and some
# against the QP of (83) on DAQP.

# %%
q_ik0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
y0 = ur5.evaluate("fk", q_ik0)
y_target = y0 + np.array([0.8, 0.6, 0.3])
c_, w_, k_gain = 1.0, 0.01, 0.2
C, W = c_ * np.eye(3), w_ * np.eye(n)
steps = 40 if FAST else 120

q = q_ik0.copy()
hist = {"dist": [], "step": [], "pinv_step": [], "sigma_min": []}
for k in range(steps):
    y, J = ur5.evaluate("fk", q), ur5.evaluate("jacobian", q)[:3]
    ydot = k_gain * (y_target - y)
    dq = regularized_ik(J, ydot, W, C)
    stack = np.vstack([J / np.sqrt(c_), np.sqrt(w_) * np.eye(n)])
    close(dq, np.linalg.lstsq(stack, np.r_[ydot / np.sqrt(c_), np.zeros(n)], rcond=None)[0], scale=np.linalg.cond(stack))
    assert np.linalg.norm(dq) <= np.linalg.norm(ydot) / (2 * np.sqrt(c_ * w_)) * (1 + EXACT.rtol)
    if k % 20 == 0:
        qp = build_regularized_ik_qp(J, ydot, W, C)
        sol = qp.solve("daqp")
        assert sol.status == Status.OPTIMAL
        close(sol[qp.variables["dq"]], dq, HIGH, scale=np.linalg.cond(stack))
    hist["dist"].append(np.linalg.norm(y_target - y))
    hist["step"].append(np.linalg.norm(dq))
    hist["pinv_step"].append(np.linalg.norm(np.linalg.pinv(J) @ ydot))
    hist["sigma_min"].append(np.linalg.svd(J, compute_uv=False)[-1])
    q = q + dq
hist = {key: np.array(v) for key, v in hist.items()}

# the arm ends stretched towards the target, J near its elbow singularity, where the pseudo-inverse step (79)
# would be several times larger than the regularised one (84)
assert hist["dist"][-1] < hist["dist"][0] and hist["sigma_min"][-1] < 0.5 * hist["sigma_min"][0]
assert hist["pinv_step"].max() > 3 * hist["step"].max()
print(f"distance to the target {hist['dist'][0]:.3f} -> {hist['dist'][-1]:.3f} m; sigma_min(J) "
      f"{hist['sigma_min'][0]:.3f} -> {hist['sigma_min'][-1]:.2e}; largest step {hist['step'].max():.3f} rad "
      f"(bound {np.linalg.norm(k_gain * (y_target - y0)) / (2 * np.sqrt(c_ * w_)):.1f}), pseudo-inverse "
      f"{hist['pinv_step'].max():.1f} rad")

# %% [markdown]
# **Try it: the damping.** The metric $W = wI$ bounds every step by $\|\dot y\|/(2\sqrt{cw})$ (the dashed line, at each
# step's own $\dot y$). Move $w$ and predict before you look: a smaller $w$ lets the arm reach further towards the
# target, at the price of larger joint steps as $J$ loses rank; a larger $w$ keeps the steps small and stops short.

# %%
from qpcontrol.teaching import interactive

W_DAMPING = (1e-3, 3e-3, 1e-2, 3e-2, 1e-1)


def damped_run(w, steps):
    """The loop above with W = w I: each step's norm, its bound and the distance to the target."""
    q, out = q_ik0.copy(), []
    for _ in range(steps):
        y, J = ur5.evaluate("fk", q), ur5.evaluate("jacobian", q)[:3]
        ydot = k_gain * (y_target - y)
        dq = regularized_ik(J, ydot, w * np.eye(n), C)
        bound = np.linalg.norm(ydot) / (2 * np.sqrt(c_ * w))
        assert np.linalg.norm(dq) <= bound * (1 + EXACT.rtol)  # the bound of (84), independent of J
        out.append((np.linalg.norm(dq), bound, np.linalg.norm(y_target - y)))
        q = q + dq
    return np.array(out)


def draw_damping(fig, w):
    run = damped_run(w, steps)
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(run[:, 0], label=r"$\|\dot q^*\|$ of (84)")
    ax1.plot(run[:, 1], "k--", lw=1, label=r"bound $\|\dot y\|/(2\sqrt{cw})$")
    ax1.set(xlabel="step", ylabel="joint step [rad]", yscale="log", title=f"w = {w:g}")
    ax1.legend(fontsize="small")
    ax2.plot(run[:, 2])
    ax2.set(xlabel="step", ylabel="distance to the target [m]", ylim=(0, 1.05 * hist["dist"][0]))


interactive(draw_damping, W_DAMPING, name="w (W = w I)", default=1e-2, figsize=(8.0, 3.2))

# %% [markdown]
# ## 9.3 Operational space control, eqs. (95)–(96)
#
# As in notebook 8, the tool follows a circle (radius 5 cm, in the base's $x$–$z$ plane, once every 2 s) from rest, with a
# PD task acceleration $\ddot y = \ddot y^* + K_d(\dot y^* - J\dot q) + K_p(y^* - \phi(q))$ ($K_p = 100$, $K_d = 20$), the metric
# $H = M^{-1}$, and a desired torque $h = -F + M(K_n(q_0 - q) - D_n\dot q)$ holding the posture near $q_0$ in the three null-space
# directions. Since (95) imposes $\ddot y$ exactly, the task error obeys $\ddot e = -K_d\dot e - K_pe$, critically damped, so
# from $e(0) = 0$ it is $e(t) = \dot y^*(0)\,t\,e^{-10t}$ — an exact check of the whole chain: model, law and simulation
# (RK4, 5 ms). At some states the torque is recomputed with Pinocchio's $J$, $\dot J$, $M$ and $F$ by Khatib's formula
# $u = J^\top\Lambda(\ddot y - \dot J\dot q - JM^{-1}F) + (I - J^\top\bar J^\top)h$, $\Lambda = (JM^{-1}J^\top)^{-1}$, $\bar J = M^{-1}J^\top\Lambda$.

# %%
q0 = np.array([0.3, -1.3, 1.6, -1.8, -1.5, 0.2])
y_start = ur5.evaluate("fk", q0)
RADIUS, OMEGA = 0.05, 2 * np.pi / 2.0
KP, KD, KN, DN = 100.0, 20.0, 25.0, 10.0
DT, T_SIM = 0.005, (0.5 if FAST else 2.0)


def target(t):
    """Position, velocity and acceleration of the circle in the x-z plane through the start position."""
    c, s = np.cos(OMEGA * t), np.sin(OMEGA * t)
    return (y_start + RADIUS * np.array([s, 0.0, 1.0 - c]), RADIUS * OMEGA * np.array([c, 0.0, s]),
            RADIUS * OMEGA**2 * np.array([-s, 0.0, c]))


def control(q, qd, t):
    """The law (96) with H = M^-1, the PD task acceleration and the posture torque h; returns qdd, u, yddot, h."""
    y, J = ur5.evaluate("fk", q), ur5.evaluate("jacobian", q)[:3]
    Jdot, M, F = ur5.evaluate("jacobian_dot", q, qd)[:3], ur5.evaluate("mass_matrix", q), ur5.evaluate("bias", q, qd)
    ys, yds, ydds = target(t)
    yddot = ydds + KD * (yds - J @ qd) + KP * (ys - y)
    h = -F + M @ (KN * (q0 - q) - DN * qd)
    u = operational_space(J, Jdot, qd, yddot, M, F, np.linalg.inv(M), h)
    return np.linalg.solve(M, u + F), u, yddot, h


def khatib_with_pinocchio(q, qd, yddot, h):
    """Khatib's OSC torque from Pinocchio's J, Jdot, M and F (independent of the model and of the law's code)."""
    _, Jp, Jdp, _, Mp, Fp = pinocchio(q, qd)
    J, Jd, Minv = Jp[:3], Jdp[:3], np.linalg.inv(Mp)
    Lam = np.linalg.inv(J @ Minv @ J.T)
    Jbar = Minv @ J.T @ Lam
    return J.T @ Lam @ (yddot - Jd @ qd - J @ Minv @ Fp) + (np.eye(n) - J.T @ Jbar.T) @ h, np.linalg.cond(Mp)


x = np.r_[q0, np.zeros(n)]
f = lambda x, t: np.r_[x[n:], control(x[:n], x[n:], t)[0]]  # noqa: E731
ts, errors, torques = [], [], []
for k in range(int(round(T_SIM / DT)) + 1):
    t = k * DT
    qdd, u, yddot, h = control(x[:n], x[n:], t)
    if k % 25 == 0:
        u_pin, cond = khatib_with_pinocchio(x[:n], x[n:], yddot, h)
        close(u, u_pin, EXACT, scale=cond * max(1.0, np.abs(u_pin).max()))
    assert np.all(np.abs(u) <= ur5.tau_max)  # within the URDF's effort limits
    ts.append(t)
    errors.append(target(t)[0] - ur5.evaluate("fk", x[:n]))
    torques.append(u)
    k1 = np.r_[x[n:], qdd]
    k2 = f(x + 0.5 * DT * k1, t + 0.5 * DT)
    k3 = f(x + 0.5 * DT * k2, t + 0.5 * DT)
    k4 = f(x + DT * k3, t + DT)
    x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
ts, errors, torques = np.array(ts), np.array(errors), np.array(torques)
e_exact = np.outer(ts * np.exp(-10.0 * ts), target(0.0)[1])
close(errors, e_exact, MID)
print(f"OSC: max task error {1e3 * np.abs(errors).max():.2f} mm; max deviation from the exact error dynamics "
      f"{np.abs(errors - e_exact).max():.1e} m; largest torque {np.abs(torques).max():.1f} N m")

# %%
fig, axs = plt.subplots(1, 3, figsize=(14, 3.8))
axs[0].semilogy(hist["sigma_min"], "tab:red", label=r"$\sigma_{\min}(J)$")
axs[0].semilogy(hist["step"], "tab:blue", label=r"$\|\dot q\|$, regularised (84)")
axs[0].semilogy(hist["pinv_step"], "k:", label=r"$\|J^+\dot y\|$, pseudo-inverse (79)")
axs[0].set(xlabel="IK step", ylabel="[rad] / [m]", title="9.2: towards the elbow singularity")
axs[0].legend(fontsize=8)
axs[1].plot(hist["dist"], "tab:blue")
axs[1].set(xlabel="IK step", ylabel="distance to the target [m]", title="9.2: the tool as far as it reaches")
axs[2].plot(ts, 1e3 * np.linalg.norm(errors, axis=1), "tab:blue", lw=2, label="simulated UR5")
axs[2].plot(ts, 1e3 * np.linalg.norm(e_exact, axis=1), "k--", label=r"exact: $|\dot y^*(0)|\,t\,e^{-10t}$")
axs[2].set(xlabel="time [s]", ylabel="task error [mm]", title="9.3: OSC, the error dynamics of (95)")
axs[2].legend(fontsize=8)
plt.tight_layout()
plt.show()

# %% [markdown]
# **What to notice.** The laws did not change: `regularized_ik` and `operational_space` took the UR5's $J$, $\dot J$, $M$ and
# $F$ exactly as they took the Panda's. The model agrees with Pinocchio to round-off, the regularised step stayed
# within its bound $\|\dot y\|/(2\sqrt{cw})$ while the pseudo-inverse step grew as $1/\sigma_{\min}$, and the OSC loop reproduced the
# exact error dynamics. In a problem file the same arm is `robot = {urdf = "ur5_robot.urdf", tip = "tool0"}` (the URDF in the
# problem file's folder); `problems/robots/` has two small arms of our own written that way.
