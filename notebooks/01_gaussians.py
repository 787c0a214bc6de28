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
# # 1 · Gaussians in moment and canonical form
#
# > **What you will learn:** the two forms of a Gaussian and how to multiply, transform, join and condition Gaussians; the Woodbury identity and the pseudo-inverses as limits of a regularised one.
# >
# > **What to notice:** products are sums in canonical form, but carry a factor (the overlap) that message passing later drops; $|F|$ in (6) is $|\det F|$; near $C = 0$ only the $d\times d$ Woodbury form stays accurate (1.6). Slider: the transform's $F$.
# > Each notebook ends with exercises that check your answers.
#
# Section 1 of the notes collects the Gaussian identities that the rest of the notes use all the time:
# the two ways of writing a Gaussian, products of Gaussians (with their normalisation factor), linear changes
# of variables, joint Gaussians and conditioning, and the matrix identities (Woodbury, pseudo-inverses).
#
# This notebook states each identity, computes it with `qpcontrol`, and **checks it against something
# independent**: direct evaluation with `scipy.stats`, numerical integration, or sampling. Each check is an
# `assert`; if an identity were wrong, the notebook would stop with an `AssertionError` at that cell.
# Where the notes print a formula that is wrong, a box says so and links the entry in
# [`docs/errata.md`](../docs/errata.md).

# %%
import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from qpcontrol import CanonicalGaussian, Gaussian, InputError
from qpcontrol.gaussian import condition, joint, linear_transform, marginal, product
from qpcontrol.linalg import regularized_pinv, regularized_pinv_dual, weighted_pinv_left, weighted_pinv_right, woodbury_dual, woodbury_primal, woodbury_special
from qpcontrol.teaching import close, ellipse, fast_mode, interactive, mc_check, mc_moments, spd
from qpcontrol.tolerances import EXACT

FAST = fast_mode()  # QPCONTROL_FAST=1, set by the test suite: fewer samples, same checks
N_SAMPLES = 20_000 if FAST else 400_000
rng = np.random.default_rng(1)


# %% [markdown]
# ## 1.1 Moment and canonical form, eqs. (1)–(2)
#
# $$\mathcal N(x\,|\,a, A) = \frac{1}{|2\pi A|^{1/2}}\exp\Big\{-\tfrac12 (x-a)^\top A^{-1}(x-a)\Big\} \tag{1}$$
#
# $$\mathcal N[x\,|\,a, A] = \frac{\exp\{-\tfrac12 a^\top A^{-1}a\}}{|2\pi A^{-1}|^{1/2}}
#   \exp\Big\{-\tfrac12 x^\top A x + x^\top a\Big\},\qquad
#   \mathcal N[x\,|\,a, A] = \mathcal N(x\,|\,A^{-1}a, A^{-1}). \tag{2}$$
#
# In the canonical form the second argument is a *precision* (inverse covariance) and the first a
# "precision-weighted mean". `Gaussian(mean, cov)` is the moment form, `CanonicalGaussian(h, Lambda)` the
# canonical one. Below, eq. (1) is compared with `scipy.stats` and eq. (2) is typed in literally.

# %%
a = np.array([0.5, -1.0])
A = np.array([[1.0, 0.6], [0.6, 0.8]])
g = Gaussian(a, A)
c = g.to_canonical()
X = 2.0 * rng.standard_normal((7, 2))  # a few test points


def canonical_density_eq2(x, h, L):
    """Eq. (2), typed in as printed."""
    Linv = np.linalg.inv(L)
    quad = np.einsum("ki,ij,kj->k", x, L, x)
    return np.exp(-0.5 * h @ Linv @ h) / np.sqrt(np.linalg.det(2 * np.pi * Linv)) * np.exp(-0.5 * quad + x @ h)


close(g.logpdf(X), stats.multivariate_normal(a, A).logpdf(X))  # eq. (1)
close(c.pdf(X), canonical_density_eq2(X, c.h, c.Lambda))       # eq. (2)
close(c.pdf(X), g.pdf(X))                                      # the same density
close(c.h, np.linalg.solve(A, a))                              # N(x|a,A) = N[x|A^-1 a, A^-1]
close(c.Lambda, np.linalg.inv(A))
print("canonical parameters: h =", c.h.round(4), " Lambda =", c.Lambda.round(4).tolist())

# %% [markdown]
# ## 1.2 Products of Gaussians and their normalisation factor, eqs. (3)–(5)
#
# The product of two Gaussian densities in the same variable is again Gaussian, **times a scalar factor**
# that does not depend on $x$:
#
# $$\mathcal N[x|a,A]\,\mathcal N[x|b,B] = \mathcal N[x|a+b, A+B]\;\mathcal N(A^{-1}a\,|\,B^{-1}b, A^{-1}+B^{-1}) \tag{3}$$
# $$\mathcal N(x|a,A)\,\mathcal N(x|b,B) = \mathcal N[x|A^{-1}a+B^{-1}b, A^{-1}+B^{-1}]\;\mathcal N(a\,|\,b, A+B) \tag{4}$$
# $$\mathcal N(x|a,A)\,\mathcal N[x|b,B] = \mathcal N[x|A^{-1}a+b, A^{-1}+B]\;\mathcal N(a\,|\,B^{-1}b, A+B^{-1}) \tag{5}$$
#
# In canonical form a product is just a sum of the parameters; the factor is the integral of the product,
# $\int \mathcal N(x|a,A)\,\mathcal N(x|b,B)\,dx = \mathcal N(a|b, A+B)$ — the "overlap" of the two densities.
# It is exactly the quantity that message passing (notebook 3) throws away as a normalisation constant.
#
# `product(g1, g2)` takes any mix of forms and returns the canonical product and the log of the factor.

# %%
g1 = Gaussian([0.0, 0.0], [[1.0, 0.3], [0.3, 0.5]])
g2 = Gaussian([1.5, 0.5], [[0.4, -0.2], [-0.2, 0.6]])
c1, c2 = g1.to_canonical(), g2.to_canonical()
prod, log_factor = product(g1, g2)

# pointwise: g1(x) g2(x) = factor * N[x | ...], with g1, g2 evaluated by scipy
X = 1.5 * rng.standard_normal((9, 2))
s1, s2 = stats.multivariate_normal(g1.mean, g1.cov), stats.multivariate_normal(g2.mean, g2.cov)
close(s1.logpdf(X) + s2.logpdf(X), log_factor + prod.logpdf(X))

# the factor as printed in each of (3), (4), (5), evaluated with scipy; and the product in each mix of forms
factor_eq4 = stats.multivariate_normal(g2.mean, g1.cov + g2.cov).logpdf(g1.mean)
factor_eq3 = stats.multivariate_normal(np.linalg.solve(c2.Lambda, c2.h),
                                       np.linalg.inv(c1.Lambda) + np.linalg.inv(c2.Lambda)).logpdf(
    np.linalg.solve(c1.Lambda, c1.h))
factor_eq5 = stats.multivariate_normal(np.linalg.solve(c2.Lambda, c2.h),
                                       g1.cov + np.linalg.inv(c2.Lambda)).logpdf(g1.mean)
for (u, v), printed in (((c1, c2), factor_eq3), ((g1, g2), factor_eq4), ((g1, c2), factor_eq5)):
    pr, lf = product(u, v)
    close(lf, printed)
    close(pr.h, c1.h + c2.h)             # canonical parameters add
    close(pr.Lambda, c1.Lambda + c2.Lambda)
print(f"log factor = {log_factor:.6f}; the three printed forms agree")

# %% [markdown]
# **The factor is an integral — check it twice.** First by quadrature on a fine grid (for a smooth,
# fast-decaying integrand the trapezoidal rule is accurate to round-off), then by sampling:
# draw $x \sim g_1$ and average $g_2(x)$ — an unbiased estimate of $\int g_1 g_2\,dx$. The same samples,
# weighted by $g_2(x)$, are (importance) samples of the normalised product, so their weighted mean and
# covariance must match the product's moments.

# %%
h = 0.02
grid = np.arange(-7.0, 7.0 + h / 2, h)
G1, G2 = np.meshgrid(grid, grid, indexing="ij")
pts = np.column_stack([G1.ravel(), G2.ravel()])
integral = np.sum(s1.pdf(pts) * s2.pdf(pts)) * h * h
close(integral, np.exp(log_factor))

Xs = rng.multivariate_normal(g1.mean, g1.cov, size=N_SAMPLES)  # numpy's sampler, not ours
w = s2.pdf(Xs)
mc_check(w, np.exp(log_factor), "factor by sampling")
pm = prod.to_moment()
mc_moments(Xs, pm.mean, pm.cov, "product by importance sampling", weights=w)
print(f"factor: formula {np.exp(log_factor):.6f}, quadrature {integral:.6f}, sampling {w.mean():.6f}")

# %%
fig, ax = plt.subplots(figsize=(5.5, 4.5))
show = Xs[:3000]
ax.scatter(*show.T, c=s2.pdf(show), s=4, cmap="Greys", alpha=0.6, label="samples of $g_1$, shade = weight $g_2(x)$")
ellipse(ax, g1, "tab:blue", "$g_1$ (2σ)")
ellipse(ax, g2, "tab:orange", "$g_2$ (2σ)")
ellipse(ax, prod, "tab:red", "normalised product (2σ)")
ax.set(xlim=(-3, 3.5), ylim=(-2.5, 2.5), aspect="equal", xlabel="$x_1$", ylabel="$x_2$",
       title="Product of two Gaussians, eq. (4)")
ax.legend(loc="lower left", fontsize=8)
plt.show()

# %% [markdown]
# ## 1.3 Linear transformations, eqs. (6)–(8)
#
# $$\mathcal N(Fx+f\,|\,a, A) = \tfrac{1}{|F|}\,\mathcal N(x\,|\,F^{-1}(a-f), F^{-1}AF^{-\top}) \tag{6}$$
# $$\phantom{\mathcal N(Fx+f\,|\,a, A)} = \tfrac{1}{|F|}\,\mathcal N[x\,|\,F^\top A^{-1}(a-f), F^\top A^{-1}F] \tag{7}$$
# $$\mathcal N[Fx+f\,|\,a, A] = \tfrac{1}{|F|}\,\mathcal N[x\,|\,F^\top(a-Af), F^\top AF] \tag{8}$$
#
# > **Correction to the notes — errata E1** ([docs/errata.md, section 1](../docs/errata.md#section-1)).
# > $|F|$ must be read as $|\det F|$, the absolute value of the determinant of the square, invertible $F$
# > (the Jacobian of the change of variables), not as a norm. The cell below shows that the identity holds
# > with $1/|\det F|$ and fails with $1/\|F\|_2$.

# %%
F = np.array([[2.0, 0.5], [-0.3, 1.2]])
f = np.array([0.2, -0.4])
gx, log_abs = linear_transform(g, F, f)  # eq. (6): a Gaussian in x and log(1/|det F|)
X = rng.standard_normal((8, 2))
lhs = stats.multivariate_normal(a, A).logpdf(X @ F.T + f)  # N(Fx + f | a, A), by scipy
close(lhs, log_abs + gx.logpdf(X))
close(log_abs, -np.log(abs(np.linalg.det(F))))
assert not np.allclose(lhs, -np.log(np.linalg.norm(F, 2)) + gx.logpdf(X)), "with a norm, (6) would hold too"

# eq. (7): the same density in canonical form, typed in as printed
Ai = np.linalg.inv(A)
close(gx.to_canonical().h, F.T @ Ai @ (a - f))
close(gx.to_canonical().Lambda, F.T @ Ai @ F)

# eq. (8): a canonical Gaussian of Fx + f, against eq. (2) typed in above
cg = CanonicalGaussian([0.3, -0.2], [[2.0, -0.5], [-0.5, 1.0]])
cx, log_abs8 = linear_transform(cg, F, f)
close(np.log(canonical_density_eq2(X @ F.T + f, cg.h, cg.Lambda)), log_abs8 + cx.logpdf(X))
close(cx.h, F.T @ (cg.h - cg.Lambda @ f))
close(cx.Lambda, F.T @ cg.Lambda @ F)

# %% [markdown]
# The sampling view of (6): if $y \sim \mathcal N(a, A)$ then $x = F^{-1}(y - f)$ has exactly the
# distribution on the right-hand side. Samples drawn with numpy's own generator, mapped through $F^{-1}$:

# %%
Y = rng.multivariate_normal(a, A, size=N_SAMPLES)
Xmapped = np.linalg.solve(F, (Y - f).T).T
mc_moments(Xmapped, gx.mean, gx.cov, "x = F^-1 (y - f)")
print("mean of F^-1(y - f):", Xmapped.mean(axis=0).round(3), " claimed:", gx.mean.round(3))

# %% [markdown]
# **Try it: change $F$.** The slider sets the entry $k$ of $F = \begin{pmatrix}2 & 0.5\\ -0.3 & k\end{pmatrix}$, so that
# $\det F = 2k + 0.15$. Left: samples of $y \sim \mathcal N(a, A)$; right: the same samples mapped to $x = F^{-1}(y - f)$
# with the 2σ ellipse of the right-hand side of (6). What to notice: the smaller $|\det F|$, the more $F^{-1}$ stretches
# the cloud, and the density of $x$ is the density of $y$ times $|\det F|$ — a negative $k$ flips the orientation but
# only the absolute value of the determinant enters (E1).

# %%
F_KS = (-1.0, -0.5, -0.25, 0.25, 0.5, 1.2, 2.0)
Y_show = Y[:1500]


def F_of(k):
    return np.array([[2.0, 0.5], [-0.3, k]])


mapped = {k: np.linalg.solve(F_of(k), (Y_show - f).T).T for k in F_KS}
lim = np.percentile(np.abs(np.vstack(list(mapped.values()))), 99.5)
lim_y = np.percentile(np.abs(Y_show), 99.5)
for k in F_KS:  # each frame's ellipse is (6)'s right-hand side: check it against the matrices typed in
    Fk = F_of(k)
    close(linear_transform(g, Fk, f)[0].cov, np.linalg.inv(Fk) @ A @ np.linalg.inv(Fk).T)


def draw_transform(fig, k):
    Fk = F_of(k)
    gk, log_abs_k = linear_transform(g, Fk, f)
    ax_y, ax_x = fig.subplots(1, 2)
    ax_y.scatter(*Y_show.T, s=3, color="tab:grey", alpha=0.4, label="samples of $y$")
    ellipse(ax_y, g, "tab:blue", r"$\mathcal{N}(a, A)$ (2σ)")
    ax_x.scatter(*mapped[k].T, s=3, color="tab:grey", alpha=0.4, label="$F^{-1}(y - f)$")
    ellipse(ax_x, gk, "tab:red", "right-hand side of (6) (2σ)")
    for ax, v, r in ((ax_y, "y", lim_y), (ax_x, "x", lim)):
        ax.set(xlim=(-r, r), ylim=(-r, r), aspect="equal", xlabel=f"${v}_1$", ylabel=f"${v}_2$")
        ax.legend(loc="lower left", fontsize=7)
    ax_y.set_title("$y$-space", fontsize=10)
    ax_x.set_title(rf"$x$-space: $\det F = {np.linalg.det(Fk):.2f}$, $1/|\det F| = {np.exp(log_abs_k):.2f}$", fontsize=10)


interactive(draw_transform, F_KS, name="F₂₂", default=1.2, figsize=(8.0, 4.0),
            alt="samples of y and of x = F^-1 (y - f) with their 2-sigma ellipses")

# %% [markdown]
# ## 1.4 Joint Gaussians, marginals and conditioning, eq. (9)
#
# A variable $x \sim \mathcal N(a, A)$ and a linear-Gaussian observation $y \,|\, x \sim \mathcal N(b + Fx, B)$
# are jointly Gaussian:
#
# $$\mathcal N(x|a,A)\,\mathcal N(y|b+Fx,B) = \mathcal N\left(\begin{pmatrix}x\\y\end{pmatrix}\middle|
#   \begin{pmatrix}a\\ b+Fa\end{pmatrix},
#   \begin{pmatrix}A & AF^\top\\ FA & B+FAF^\top\end{pmatrix}\right) \tag{9}$$
#
# > **Correction to the notes — errata E4** ([docs/errata.md, section 1](../docs/errata.md#section-1)).
# > The notes print $A^\top F^\top$ and $FA^\top F^\top$; $A$ is a covariance, hence symmetric, so these
# > are $AF^\top$ and $FAF^\top$ as written above.
#
# Here $x \in \mathbb R^2$ and we observe the scalar $y = x_1 + x_2 + \text{noise}$, so $F$ is $1 \times 2$
# (not square: eqs. (6)–(8) do not apply, (9) does).

# %%
ax_ = np.array([0.5, -0.2])
Ax_ = np.array([[0.6, 0.25], [0.25, 0.4]])
prior = Gaussian(ax_, Ax_)
Fy, by, By = np.array([[1.0, 1.0]]), np.array([0.1]), np.array([[0.05]])
jnt = joint(prior, Fy, by, By)  # over (x1, x2, y)

# pointwise: the joint density is the product of the two factors on the left of (9)
P = rng.standard_normal((6, 3))
lhs = (stats.multivariate_normal(ax_, Ax_).logpdf(P[:, :2])
       + stats.norm(by[0] + P[:, :2] @ Fy[0], np.sqrt(By[0, 0])).logpdf(P[:, 2]))
close(jnt.logpdf(P), lhs)

# by ancestral sampling: x from the prior, then y given x
Xa = rng.multivariate_normal(ax_, Ax_, size=N_SAMPLES)
Ya = by + Xa @ Fy.T + np.sqrt(By[0, 0]) * rng.standard_normal((N_SAMPLES, 1))
mc_moments(np.hstack([Xa, Ya]), jnt.mean, jnt.cov, "joint (9) by ancestral sampling")

# marginals: x keeps its prior; y ~ N(b + F a, B + F A F')
close(marginal(jnt, [0, 1]).cov, Ax_)
close(marginal(jnt, [2]).mean, by + Fy @ ax_)
close(marginal(jnt, [2]).cov, By + Fy @ Ax_ @ Fy.T)

# %% [markdown]
# **Conditioning** on an observed value $y = \hat y$ gives the posterior $p(x\,|\,\hat y)$. `condition` uses
# the block formulas $\mu_{1|2} = \mu_1 + \Sigma_{12}\Sigma_{22}^{-1}(\hat y - \mu_2)$,
# $\Sigma_{1|2} = \Sigma_{11} - \Sigma_{12}\Sigma_{22}^{-1}\Sigma_{21}$. Two independent checks:
#
# * **Bayes' rule in canonical form.** As a function of $x$, the likelihood is
#   $\mathcal N(\hat y|b+Fx,B) \propto \exp\{-\tfrac12 x^\top F^\top B^{-1}F x + x^\top F^\top B^{-1}(\hat y-b)\}$,
#   so the posterior is the product (eq. 5) $\mathcal N[x\,|\,A^{-1}a + F^\top B^{-1}(\hat y - b),\ A^{-1} + F^\top B^{-1}F]$;
# * **Bayes' rule by sampling.** Prior samples weighted by the likelihood $\mathcal N(\hat y|b+Fx, B)$.

# %%
y_obs = np.array([1.2])
post = condition(jnt, [2], y_obs)

Bi = np.linalg.inv(By)
Lam_post = np.linalg.inv(Ax_) + Fy.T @ Bi @ Fy
h_post = np.linalg.solve(Ax_, ax_) + Fy.T @ Bi @ (y_obs - by)
close(post.mean, np.linalg.solve(Lam_post, h_post))
close(post.cov, np.linalg.inv(Lam_post))

lik = stats.norm(by[0] + Xa @ Fy[0], np.sqrt(By[0, 0])).pdf(y_obs[0])
mc_moments(Xa, post.mean, post.cov, "posterior by importance sampling", weights=lik)
print("posterior mean", post.mean.round(4), " posterior cov", post.cov.round(4).tolist())

# %%
fig, ax = plt.subplots(figsize=(5.5, 4.5))
show = slice(0, 4000)
ax.scatter(*Xa[show].T, c=lik[show], s=4, cmap="Greys", label=r"prior samples, shade = likelihood of $\hat y$")
xx = np.linspace(-2, 3, 2)
ax.plot(xx, y_obs[0] - by[0] - xx, "k--", lw=1, label=r"$x_1 + x_2 = \hat y - b$")
ellipse(ax, prior, "tab:blue", "prior (2σ)")
ellipse(ax, post, "tab:red", r"posterior given $\hat y$ (2σ)")
ax.set(xlim=(-1.5, 2.5), ylim=(-2, 2), aspect="equal", xlabel="$x_1$", ylabel="$x_2$",
       title="Conditioning on a scalar observation")
ax.legend(loc="lower left", fontsize=8)
plt.show()

# %% [markdown]
# ## 1.5 The Woodbury identity and eqs. (10), (38)
#
# For positive definite $W$ ($n\times n$) and $C$ ($d\times d$) and any $J$ ($d\times n$):
#
# $$(J^\top C^{-1}J + W)^{-1}J^\top C^{-1} = W^{-1}J^\top(JW^{-1}J^\top + C)^{-1} \qquad\text{(Woodbury)}$$
# $$I_n - (J^\top C^{-1}J + W)^{-1}J^\top C^{-1}J = (J^\top C^{-1}J + W)^{-1}W \tag{10}$$
# $$(A^{-1} + B)^{-1} = A - A(A + B^{-1})^{-1}A \tag{38}$$
#
# The left side of Woodbury solves an $n\times n$ system, the right side a $d \times d$ one — that is why
# both exist (`woodbury_primal`, `woodbury_dual`). The matrix is the *regularised pseudo-inverse*
# $J^\sharp_{WC}$: $J^\sharp_{WC}\,y$ is the posterior mean of $q$ under the prior $\mathcal N(0, W^{-1})$ and
# the observation $y \sim \mathcal N(Jq, C)$ — conditioning again, which the last line checks.

# %%
inv = np.linalg.inv
n, d = 5, 3
J = rng.standard_normal((d, n))
W, C = spd(n, rng), spd(d, rng)
primal = inv(J.T @ inv(C) @ J + W) @ J.T @ inv(C)
dual = inv(W) @ J.T @ inv(J @ inv(W) @ J.T + C)
close(primal, dual)                                      # Woodbury, with explicit inverses
close(woodbury_primal(J, W, C), primal)
close(woodbury_dual(J, W, C), dual)
close(np.eye(n) - primal @ J, inv(J.T @ inv(C) @ J + W) @ W)  # (10)
A5, B5 = spd(n, rng), spd(n, rng)
close(woodbury_special(A5, B5), inv(inv(A5) + B5))            # (38)

y = rng.standard_normal(d)
q_post = condition(joint(Gaussian(np.zeros(n), inv(W)), J, np.zeros(d), C), np.arange(n, n + d), y)
close(q_post.mean, regularized_pinv(J, W, C) @ y)

# %% [markdown]
# ## 1.6 The pseudo-inverses as limits, eqs. (11)–(12)
#
# Letting the observation noise vanish, $C \to 0$, leaves the **right inverse** (for $J$ of full row rank, $d \le n$)
#
# $$J^\sharp_W = W^{-1}J^\top(JW^{-1}J^\top)^{-1},\qquad J J^\sharp_W = I_d, \tag{11}$$
#
# the minimiser of $\|q\|_W = q^\top W q$ subject to $Jq = y$. Letting the prior vanish, $W \to 0$, leaves the
# **left inverse** (for $J$ of full column rank, $d \ge n$)
#
# $$J^\sharp_C = (J^\top C^{-1}J)^{-1}J^\top C^{-1},\qquad J^\sharp_C J = I_n, \tag{12, corrected}$$
#
# the weighted least-squares solution of $Jq \approx y$.
#
# > **Correction to the notes — errata E2 and E3** ([docs/errata.md, section 1](../docs/errata.md#section-1)).
# > (12) is printed as $(JC^{-1}J^\top)^{-1}J^\top C^{-1}$, whose shapes do not agree unless $d = n$
# > ($C$ is $d\times d$, so $JC^{-1}$ is undefined); the correct form is the $W\to 0$ limit above (E2).
# > (11) exists only for $J$ of full row rank; the notes state no condition (E3).

# %%
# (11): right inverse, minimum-W-norm solution of J q = y (ground truth: the KKT system of that problem)
JW = weighted_pinv_right(J, W)
close(J @ JW, np.eye(d))
KKT = np.block([[2 * W, J.T], [J, np.zeros((d, d))]])
close(JW @ y, np.linalg.solve(KKT, np.concatenate([np.zeros(n), y]))[:n])

# (12), corrected: left inverse of a tall J, weighted least squares (ground truth: numpy lstsq on whitened data)
Jt = rng.standard_normal((6, 3))
Ct = spd(6, rng)
JC = weighted_pinv_left(Jt, Ct)
close(JC @ Jt, np.eye(3))
Lc = np.linalg.cholesky(Ct)
yt = rng.standard_normal(6)
close(JC @ yt, np.linalg.lstsq(np.linalg.solve(Lc, Jt), np.linalg.solve(Lc, yt), rcond=None)[0])

# E2: (12) as printed cannot even be formed for d != n
try:
    (inv(Jt @ inv(Ct) @ Jt.T)) @ Jt.T @ inv(Ct)
except ValueError as exc:
    print("(12) as printed:", exc)
else:
    raise AssertionError("(12) as printed should be ill-shaped for d != n")

# E3: a rank-deficient J has no right inverse (the regularised one still exists)
J_def = np.vstack([J[:2], J[0] + J[1]])  # rank 2 < d = 3
try:
    weighted_pinv_right(J_def, W)
except InputError as exc:
    print("rank-deficient J:", exc)
else:
    raise AssertionError("weighted_pinv_right should refuse a rank-deficient J")
assert np.all(np.isfinite(regularized_pinv(J_def, W, C)))

# %% [markdown]
# **How fast are the limits reached?** With $C = \varepsilon I$ and $M = JW^{-1}J^\top$ the resolvent identity
# gives exactly $J^\sharp_{W,\varepsilon I} - J^\sharp_W = -\varepsilon\, W^{-1}J^\top (M + \varepsilon I)^{-1}M^{-1}$,
# so the error is at most $\varepsilon\,\|W^{-1}J^\top\|\,\|M^{-1}\|^2$: first order in $\varepsilon$. The same
# holds for $W = \varepsilon I$ with $N = J^\top C^{-1} J$. The plot also shows a numerical lesson: the two
# Woodbury forms are the same matrix, but near $C = 0$ only the dual ($d\times d$) form stays accurate, and near
# $W = 0$ only the primal one.

# %%
def nrm(M):
    return np.linalg.norm(M, 2)


eps = np.geomspace(1e-1, 1e-9, 17)
M = J @ inv(W) @ J.T
N = Jt.T @ inv(Ct) @ Jt
bound_C = eps * nrm(inv(W) @ J.T) * nrm(inv(M)) ** 2
bound_W = eps * nrm(Jt.T @ inv(Ct)) * nrm(inv(N)) ** 2
err_C = {form: np.array([nrm(fn(J, W, e * np.eye(d)) - JW) for e in eps])
         for form, fn in (("dual", regularized_pinv_dual), ("primal", regularized_pinv))}
err_W = {form: np.array([nrm(fn(Jt, e * np.eye(3), Ct) - JC) for e in eps])
         for form, fn in (("primal", regularized_pinv), ("dual", regularized_pinv_dual))}
assert np.all(err_C["dual"] <= bound_C + EXACT.atol), "C -> 0: first-order bound violated"
assert np.all(err_W["primal"] <= bound_W + EXACT.atol), "W -> 0: first-order bound violated"

fig, axs = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
for ax, errs, bound, title in ((axs[0], err_C, bound_C, r"$C = \varepsilon I \to 0$: limit $J^\sharp_W$ (11)"),
                               (axs[1], err_W, bound_W, r"$W = \varepsilon I \to 0$: limit $J^\sharp_C$ (12)")):
    for form, e in errs.items():
        ax.loglog(eps, np.maximum(e, 1e-17), "o-", ms=3, label=f"{form} form",
                  color={"dual": "tab:blue", "primal": "tab:orange"}[form])
    ax.loglog(eps, bound, "k--", lw=1, label="first-order bound")
    ax.set(xlabel=r"$\varepsilon$", title=title)
    ax.invert_xaxis()
    ax.legend(fontsize=8)
axs[0].set_ylabel(r"$\|J^\sharp_{WC} - \mathrm{limit}\|_2$")
plt.tight_layout()
plt.show()

# %% [markdown]
# **Summary.** Eqs. (1)–(5), (10), (38) and the Woodbury identity hold as printed; (6)–(8) with
# $|F| = |\det F|$ (E1); (9) with $A$ for $A^\top$ (E4); (11) for $J$ of full row rank (E3); (12) only in the
# corrected form (E2). Every statement above was checked in this run.

# %% [markdown]
# ## Exercises
#
# Each exercise is checked by `qpcontrol.teaching.checkers.check`, which computes the truth with its own code (test data
# from a fixed seed). Replace `None` by your answer and run the cell; `None` prints what is asked.
#
# **Exercise 1.1 (derive and check).** Write `log_factor(a, A, b, B)`, the logarithm of the normalisation factor $\int\mathcal N(x|a,A)\,\mathcal N(x|b,B)\,dx$
# of (4), for vectors `a`, `b` and covariances `A`, `B` (1-D arrays and 2-D arrays). The checker integrates the product
# on a grid in one and two dimensions.

# %%
from qpcontrol.teaching.checkers import check

def log_factor(a, A, b, B):
    ...  # your code; then pass log_factor instead of None


check("1.1", None)

# %% [markdown]
# **Exercise 1.2 (change this and predict).** In the slider of 1.3, set $k = 0.25$. Before you look: what is the factor $1/|\det F|$ of (6)?

# %%
check("1.2", None)

# %% [markdown]
# **Exercise 1.3 (derive and check).** Write `left_inverse(J, C)`, the left inverse $J^\sharp_C$ of (12) in its corrected form, for a tall $J$
# ($d \ge n$, full column rank) and a covariance $C$. (The form printed in the notes fails the check — try it.)

# %%
check("1.3", None)
