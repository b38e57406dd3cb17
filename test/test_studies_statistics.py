"""The factorial design matrix and the main-effects t-tests (copd_twin.studies.statistics).

Checked on synthetic responses with known effects, against a direct least-squares computation
and the closed-form Student t distribution with 4 degrees of freedom (and statsmodels OLS
when it is installed).
"""

import numpy as np
import pytest
from scipy import stats

from copd_twin.studies.statistics import design_matrix, full_factorial, main_effects, ols


def t4_cdf(t):
    """Closed-form CDF of Student's t with 4 degrees of freedom."""
    x = t / np.sqrt(1.0 + t * t / 4.0)
    return 0.5 + 3.0 / 8.0 * x * (1.0 - t * t / (12.0 * (1.0 + t * t / 4.0)))


def test_full_factorial_standard_order_and_orthogonal():
    X = full_factorial(3)
    assert X.shape == (8, 3)
    assert X[:, 0].tolist() == [-1, 1, -1, 1, -1, 1, -1, 1]      # first factor fastest
    assert X[:, 1].tolist() == [-1, -1, 1, 1, -1, -1, 1, 1]
    assert X[:, 2].tolist() == [-1, -1, -1, -1, 1, 1, 1, 1]
    assert len({tuple(r) for r in X}) == 8                        # every combination once
    M = design_matrix(X)
    assert M.shape == (8, 4) and np.all(M[:, 0] == 1)
    np.testing.assert_array_equal(M.T @ M, 8 * np.eye(4))         # orthogonal, balanced
    assert full_factorial(1).tolist() == [[-1], [1]]
    with pytest.raises(ValueError):
        full_factorial(0)


def test_known_effects_exact_residual():
    """y = 10 + 2 x1 - 0.5 x2 + 0 x3 + 0.3 x1 x2 x3: the interaction is the whole residual."""
    X = full_factorial(3)
    x1, x2, x3 = X.T
    y = 10 + 2 * x1 - 0.5 * x2 + 0.0 * x3 + 0.3 * x1 * x2 * x3
    fit = main_effects(X, y, ["a", "b", "c"])
    np.testing.assert_allclose(fit.coef, [10, 2, -0.5, 0], atol=1e-12)
    np.testing.assert_allclose(fit.effect[1:], [4, -1, 0], atol=1e-12)  # high - low means
    assert fit.df_resid == 4
    # SSE = 8 * 0.3^2, sigma^2 = SSE / 4, se(b) = sqrt(sigma^2 / 8) = 0.15
    np.testing.assert_allclose(fit.se, 0.15, rtol=1e-12)
    t = np.array([10, 2, -0.5, 0]) / 0.15
    np.testing.assert_allclose(fit.t, t, rtol=1e-10, atol=1e-10)
    p = 2.0 * (1.0 - t4_cdf(np.abs(t)))
    np.testing.assert_allclose(fit.p, p, rtol=1e-8, atol=1e-14)
    rows = fit.rows(0.1)
    assert [r["factor"] for r in rows] == ["a", "b", "c"]
    assert [r["significant"] for r in rows] == [True, True, False]
    assert rows[2]["p"] == pytest.approx(1.0)


def test_effect_is_difference_of_level_means():
    rng = np.random.default_rng(1)
    X = full_factorial(3)
    y = rng.normal(size=8)
    fit = main_effects(X, y, ["a", "b", "c"])
    for j in range(3):
        diff = y[X[:, j] > 0].mean() - y[X[:, j] < 0].mean()
        assert fit.effect[j + 1] == pytest.approx(diff, abs=1e-12)


def test_against_direct_least_squares_and_scipy():
    rng = np.random.default_rng(7)
    X = full_factorial(3)
    M = design_matrix(X)
    beta = np.array([64.0, 3.0, -0.4, 1.1])
    y = M @ beta + rng.normal(scale=0.3, size=8)
    fit = ols(M, y)
    coef, res, rank, _ = np.linalg.lstsq(M, y, rcond=None)
    assert rank == 4
    s2 = float(res[0]) / (8 - 4)
    se = np.sqrt(s2 * np.diag(np.linalg.inv(M.T @ M)))
    t = coef / se
    p = 2 * stats.t.sf(np.abs(t), 4)
    np.testing.assert_allclose(fit.coef, coef, rtol=1e-12)
    np.testing.assert_allclose(fit.se, se, rtol=1e-10)
    np.testing.assert_allclose(fit.t, t, rtol=1e-10)
    np.testing.assert_allclose(fit.p, p, rtol=1e-8)
    np.testing.assert_allclose(fit.p, 2 * (1 - t4_cdf(np.abs(t))), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(fit.sigma, np.sqrt(s2), rtol=1e-12)


def test_against_statsmodels():
    import statsmodels.api as sm          # locked in requirements.txt: an independent OLS
    rng = np.random.default_rng(3)
    M = design_matrix(full_factorial(3))
    y = M @ np.array([5.0, -1.0, 0.2, 0.0]) + rng.normal(scale=0.5, size=8)
    ref = sm.OLS(y, M).fit()
    fit = ols(M, y)
    np.testing.assert_allclose(fit.coef, ref.params, rtol=1e-10)
    np.testing.assert_allclose(fit.t, ref.tvalues, rtol=1e-8)
    np.testing.assert_allclose(fit.p, ref.pvalues, rtol=1e-6)


def test_exact_fit_and_bad_designs():
    X = full_factorial(3)
    y = 1.0 + 0.5 * X[:, 0]                                  # no residual at all
    fit = main_effects(X, y, ["a", "b", "c"])
    assert np.isinf(fit.t[1]) and fit.p[1] == 0.0
    assert np.isnan(fit.t[2]) and fit.p[2] == 1.0
    with pytest.raises(ValueError, match="degree of freedom"):
        ols(np.ones((3, 3)) + np.eye(3), np.ones(3))
    with pytest.raises(ValueError, match="rank"):
        ols(np.column_stack([np.ones(8), X[:, 0], X[:, 0]]), np.arange(8.0))
    with pytest.raises(ValueError, match="shape"):
        ols(design_matrix(X), np.ones(7))
