"""Section 1 (eqs. 1-9): every identity against an independent ground truth (pointwise densities, quadrature, sampling)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import integrate, stats

from qpcontrol.exceptions import DimensionError, InputError, NonConvexError
from qpcontrol.gaussian import CanonicalGaussian, Gaussian, condition, joint, linear_transform, marginal, product
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH, ROUNDOFF

RT = 1e-9  # relative agreement of log-densities computed two ways (round-off only)


def _g(r, n, cond=10.0):
    return Gaussian(r.standard_normal(n), random_spd(r, n, cond))


def test_moment_logpdf_matches_scipy(rng):
    g = _g(rng, 3)
    X = rng.standard_normal((5, 3))
    np.testing.assert_allclose(g.logpdf(X), stats.multivariate_normal(g.mean, g.cov).logpdf(X), rtol=RT)


def test_canonical_form_eq2_and_round_trip(rng):
    g = _g(rng, 4)
    c = g.to_canonical()
    X = rng.standard_normal((6, 4))
    np.testing.assert_allclose(c.logpdf(X), g.logpdf(X), rtol=RT)
    back = c.to_moment()
    np.testing.assert_allclose(back.mean, g.mean, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(back.cov, g.cov, rtol=EXACT.rtol, atol=EXACT.atol)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(n=st.integers(1, 5), seed=st.integers(0, 10_000), forms=st.sampled_from(["mm", "cc", "mc", "cm"]))
def test_products_eqs_3_to_5_pointwise(n, seed, forms):
    r = np.random.default_rng(seed)
    g1, g2 = _g(r, n), _g(r, n)
    f1 = g1 if forms[0] == "m" else g1.to_canonical()
    f2 = g2 if forms[1] == "m" else g2.to_canonical()
    prod, logc = product(f1, f2)
    X = r.standard_normal((7, n))
    np.testing.assert_allclose(prod.logpdf(X) + logc, g1.logpdf(X) + g2.logpdf(X), rtol=RT, atol=10 * EXACT.atol)


def test_product_normaliser_by_quadrature_1d_and_2d(rng):
    g1, g2 = Gaussian([0.3], [[0.5]]), Gaussian([-0.4], [[1.3]])
    _, logc = product(g1, g2)
    val, _ = integrate.quad(lambda x: g1.pdf(np.array([x])) * g2.pdf(np.array([x])), -20, 20)
    assert np.log(val) == pytest.approx(logc, rel=10 * EXACT.rtol)
    h1, h2 = _g(rng, 2, 3.0), _g(rng, 2, 3.0)
    _, logc2 = product(h1, h2)
    val2, _ = integrate.dblquad(lambda y, x: h1.pdf(np.array([x, y])) * h2.pdf(np.array([x, y])), -12, 12, -12, 12,
                                epsabs=1e-12, epsrel=1e-10)
    assert np.log(val2) == pytest.approx(logc2, rel=HIGH.rtol)


def test_product_is_commutative_and_associative(rng):
    a, b, c = _g(rng, 3), _g(rng, 3), _g(rng, 3)
    ab, lab = product(a, b)
    ba, lba = product(b, a)
    np.testing.assert_allclose(ab.Lambda, ba.Lambda, rtol=EXACT.rtol)
    assert lab == pytest.approx(lba, rel=100 * ROUNDOFF.rtol)
    (abc, l1), (bc, l2) = product(ab, c), product(b, c)
    a_bc, l3 = product(a, bc)
    np.testing.assert_allclose(abc.h, a_bc.h, rtol=10 * EXACT.rtol)
    assert lab + l1 == pytest.approx(l2 + l3, rel=10 * EXACT.rtol)


@pytest.mark.parametrize("canonical", [False, True])
def test_linear_transforms_eqs_6_to_8(rng, canonical):
    g = _g(rng, 3)
    F = rng.standard_normal((3, 3)) + 2 * np.eye(3)
    f = rng.standard_normal(3)
    src = g.to_canonical() if canonical else g
    out, logk = linear_transform(src, F, f)
    X = rng.standard_normal((5, 3))
    np.testing.assert_allclose(out.logpdf(X) + logk, g.logpdf(X @ F.T + f), rtol=RT, atol=10 * EXACT.atol)
    assert logk == pytest.approx(-np.log(abs(np.linalg.det(F))), rel=100 * ROUNDOFF.rtol)


def test_transform_against_sampling(rng):
    g = _g(rng, 2)
    F = np.array([[2.0, 0.3], [0.0, -1.5]])
    f = np.array([0.5, -1.0])
    out, _ = linear_transform(g, F, f)
    # if y = F x + f ~ g then x = F^-1 (y - f): its sample moments must match `out`
    Y = g.sample(rng, 200_000)
    Xs = np.linalg.solve(F, (Y - f).T).T
    np.testing.assert_allclose(Xs.mean(0), out.mean, atol=5 * np.sqrt(np.diag(out.cov).max() / 200_000) * 3)
    np.testing.assert_allclose(np.cov(Xs.T), out.cov, rtol=0.02, atol=0.02)


def test_joint_eq9_against_pointwise_product(rng):
    gx = _g(rng, 2)
    F = rng.standard_normal((3, 2))
    b = rng.standard_normal(3)
    B = random_spd(rng, 3)
    j = joint(gx, F, b, B)
    X, Y = rng.standard_normal((4, 2)), rng.standard_normal((4, 3))
    lhs = gx.logpdf(X) + np.array([Gaussian(b + F @ x, B).logpdf(y) for x, y in zip(X, Y)])
    np.testing.assert_allclose(j.logpdf(np.hstack([X, Y])), lhs, rtol=RT)


def test_marginal_and_condition_against_joint(rng):
    g = _g(rng, 4)
    m = marginal(g, [1, 3])
    c = condition(g, [1, 3], [0.2, -0.7])
    # p(x0, x2 | x1, x3) * p(x1, x3) = p(x)
    x = np.array([0.4, 0.2, -0.1, -0.7])
    assert c.logpdf(x[[0, 2]]) + m.logpdf(x[[1, 3]]) == pytest.approx(g.logpdf(x), rel=EXACT.rtol)


def test_bad_input_named():
    with pytest.raises(InputError, match="cov.*symmetric"):
        Gaussian([0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(NonConvexError, match="cov.*positive definite"):
        Gaussian([0.0, 0.0], [[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(InputError, match="NaN"):
        CanonicalGaussian([np.nan, 0.0], np.eye(2))
    with pytest.raises(DimensionError, match="dimensions 2 and 3"):
        product(Gaussian(np.zeros(2), np.eye(2)), Gaussian(np.zeros(3), np.eye(3)))
    with pytest.raises(InputError, match="invertible"):
        linear_transform(Gaussian(np.zeros(2), np.eye(2)), np.ones((2, 2)))


def test_immutable_and_inputs_copied():
    mean = np.zeros(2)
    g = Gaussian(mean, np.eye(2))
    mean[0] = 5.0
    assert g.mean[0] == 0.0
    with pytest.raises(ValueError):
        g.mean[0] = 1.0


@pytest.mark.parametrize("cond", [1e6, 1e10])
def test_ill_conditioned_round_trip_and_product(rng, cond):
    g = Gaussian(rng.standard_normal(4), random_spd(rng, 4, cond))
    back = g.to_canonical().to_moment()
    np.testing.assert_allclose(back.cov, g.cov, rtol=0.1 * ROUNDOFF.rtol * cond * 100, atol=0.1 * ROUNDOFF.atol * cond * 100)
    assert np.allclose(back.cov, back.cov.T, rtol=0, atol=0)  # kept exactly symmetric
    prod, logc = product(g, g)
    x = g.mean + 1e-3
    assert prod.logpdf(x) + logc == pytest.approx(2 * g.logpdf(x), rel=10 * HIGH.rtol)


def test_sample_needs_a_generator_and_a_count(rng):
    g = _g(rng, 2)
    before = (g.mean.copy(), g.cov.copy())
    for obj in (g, g.to_canonical()):
        with pytest.raises(InputError, match=r"`rng` must be a numpy.random.Generator.*got int"):
            obj.sample(42)
        for size in (0, 2.5, "3"):
            with pytest.raises(InputError, match=r"`size` must be an integer >= 1"):
                obj.sample(rng, size)
    assert g.sample(rng, np.int64(3)).shape == (3, 2)
    np.testing.assert_array_equal(g.mean, before[0])
    np.testing.assert_array_equal(g.cov, before[1])


def test_non_gaussian_arguments_named(rng):
    g = _g(rng, 2)
    with pytest.raises(InputError, match=r"`g2` must be a Gaussian or CanonicalGaussian; got str"):
        product(g, "x")
    with pytest.raises(InputError, match=r"`g1` must be a Gaussian"):
        product(None, g)
    with pytest.raises(InputError, match=r"`g` must be a Gaussian"):
        marginal([0.0, 1.0], [0])
    with pytest.raises(InputError, match=r"`g` must be a Gaussian"):
        condition("g", [0], [0.0])
    with pytest.raises(InputError, match=r"`g` must be a Gaussian"):
        linear_transform(np.eye(2), np.eye(2))
    with pytest.raises(InputError, match=r"`gx` must be a Gaussian"):
        joint(3.0, np.eye(2), np.zeros(2), np.eye(2))


def test_marginal_indices_and_masks(rng):
    g = _g(rng, 3)
    # ground truth: plain numpy indexing of the moments
    m = marginal(g, [True, False, True])
    np.testing.assert_array_equal(m.mean, g.mean[[0, 2]])
    np.testing.assert_array_equal(m.cov, g.cov[np.ix_([0, 2], [0, 2])])
    r = marginal(g, np.array([2, 0], dtype=np.int32))  # indices keep the order given
    np.testing.assert_array_equal(r.mean, g.mean[[2, 0]])
    np.testing.assert_array_equal(r.cov, g.cov[np.ix_([2, 0], [2, 0])])
    c = condition(g, np.array([False, True, False]), [0.3])
    c_idx = condition(g, [1], [0.3])
    np.testing.assert_array_equal(c.mean, c_idx.mean)
    before = (g.mean.copy(), g.cov.copy())
    for bad, pattern in (([1.9], r"integer indices or a boolean mask; got \[1.9\]"), ([1.0], "integer indices"),
                         ([0, 0], "distinct indices"), ([3], r"distinct indices in \[0, 3\)"),
                         ([[0, 1]], "one-dimensional"), ([False, False, False], "selects no coordinate")):
        with pytest.raises(InputError, match=pattern):
            marginal(g, bad)
    with pytest.raises(DimensionError, match=r"boolean mask must have 3 entries; got 2"):
        marginal(g, [True, False])
    np.testing.assert_array_equal(g.mean, before[0])
    np.testing.assert_array_equal(g.cov, before[1])


def test_vector_message_reads_well():
    with pytest.raises(DimensionError, match=r"^`mean` must be a vector; got shape \(2, 2\)$"):
        Gaussian(np.zeros((2, 2)), np.eye(2))
    with pytest.raises(DimensionError, match=r"^`f` must be a vector of shape \(2,\); got shape \(2, 2\)$"):
        linear_transform(Gaussian(np.zeros(2), np.eye(2)), np.eye(2), np.zeros((2, 2)))


@pytest.mark.parametrize("x, exc, pattern", [
    ([np.nan, 0.0], InputError, r"`x\[0\]` is NaN"),  # was scipy's ValueError (moment) or a silent NaN (canonical)
    ([np.inf, 0.0], InputError, r"`x\[0\]` is infinite"),
    (np.zeros((2, 2, 2)), DimensionError, r"`x` must have shape \(2,\) or \(k, 2\); got shape \(2, 2, 2\)"),
    ([[0.0, 0.0], [1.0]], DimensionError, r"`x` must be a numeric array with rows of equal length"),
])
@pytest.mark.parametrize("form", ["moment", "canonical"])
def test_logpdf_refuses_points_without_a_density_by_name(x, exc, pattern, form):
    g = Gaussian(np.zeros(2), np.eye(2))
    g = g if form == "moment" else g.to_canonical()
    with pytest.raises(exc, match=pattern):
        g.logpdf(x)
    np.testing.assert_allclose(g.logpdf([0.5, -1.0]), stats.multivariate_normal(np.zeros(2), np.eye(2)).logpdf(
        [0.5, -1.0]), rtol=EXACT.rtol)  # a valid point still agrees with scipy


def test_logpdf_of_three_dimensional_points_is_refused_not_reduced():
    """A (2, 2, 2) input to a 2-D Gaussian used to return a (2, 2) array without a word."""
    with pytest.raises(DimensionError, match=r"got shape \(2, 2, 2\)"):
        Gaussian(np.zeros(2), np.eye(2)).logpdf(np.zeros((2, 2, 2)))


def test_ragged_mean_is_a_dimension_error_naming_it():
    with pytest.raises(DimensionError, match=r"`mean` must be a numeric array with rows of equal length; got rows "
                       r"of lengths \[2, 1\]"):
        Gaussian([[0.0, 0.0], [1.0]], np.eye(2))


def test_linear_transform_names_an_ill_conditioned_F_not_an_internal_nan():
    """F = diag(1, 1e-200) is invertible but F^-1 A F^-T overflows: the message blamed `cov[0, 1]` is NaN."""
    g = Gaussian(np.zeros(2), np.eye(2))
    with pytest.raises(InputError, match=r"`F` is too ill-conditioned .*cond\(F\) = 1e\+200"):
        linear_transform(g, np.diag([1.0, 1e-200]))
    h, logdet = linear_transform(g, np.diag([1.0, 1e-100]))  # still representable: eq. (6)-(7) by hand
    np.testing.assert_allclose(np.diag(h.cov), [1.0, 1e200], rtol=EXACT.rtol)
    assert logdet == pytest.approx(100 * np.log(10.0), rel=EXACT.rtol)
