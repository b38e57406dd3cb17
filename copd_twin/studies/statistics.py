"""Two-level factorial designs and their main-effects analysis.

The design is coded -1 (low, "healthy") / +1 (high, "COPD"). A 2^k full factorial in standard
(Yates) order has the first factor alternating fastest. The main-effects model

    y = b0 + b1 x1 + ... + bk xk + e

is fitted by ordinary least squares; each coefficient gets a standardized t statistic
t = b / se(b) with se from the residual variance on n - k - 1 degrees of freedom (8 runs,
3 factors + intercept: 4), and a two-sided p-value from Student's t distribution
(``scipy.stats.t``). A factor's *effect* is the difference between the mean response at its
high and at its low level, which for a coded orthogonal design is 2 b.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
from scipy import stats

SIGNIFICANCE = 0.1


def full_factorial(k: int) -> np.ndarray:
    """The 2^k runs in standard order, coded -1/+1: shape (2^k, k), factor 0 fastest."""
    if k < 1:
        raise ValueError("a factorial design needs at least one factor")
    rows = [tuple(reversed(r)) for r in itertools.product((-1.0, 1.0), repeat=k)]
    return np.array(rows, dtype=float)


def design_matrix(coded: np.ndarray) -> np.ndarray:
    """Main-effects model matrix: an intercept column of ones, then the coded factors."""
    coded = np.asarray(coded, dtype=float)
    if coded.ndim != 2:
        raise ValueError("coded design must be 2-D (runs x factors)")
    return np.column_stack([np.ones(coded.shape[0]), coded])


@dataclasses.dataclass
class OLSResult:
    """Least-squares fit of one response; arrays are per model column (intercept first)."""
    names: list
    coef: np.ndarray
    se: np.ndarray
    t: np.ndarray
    p: np.ndarray
    df_resid: int
    sigma: float          # residual standard deviation
    r2: float

    @property
    def effect(self) -> np.ndarray:
        """High-minus-low mean difference of each factor (2 b for coded -1/+1 columns)."""
        return 2.0 * self.coef

    def rows(self, alpha: float = SIGNIFICANCE) -> list:
        """One dict per factor (intercept left out), ready for a table."""
        return [{"factor": n, "effect": float(2.0 * b), "coef": float(b), "se": float(s),
                 "t": float(t), "p": float(p), "significant": bool(p < alpha)}
                for n, b, s, t, p in zip(self.names[1:], self.coef[1:], self.se[1:],
                                         self.t[1:], self.p[1:])]


def ols(X: np.ndarray, y: np.ndarray, names=None) -> OLSResult:
    """OLS fit with standardized t-tests of every coefficient (two-sided, scipy.stats.t).

    A response the model fits exactly (zero residual) gets t = +-inf and p = 0 for a
    non-zero coefficient, t = nan and p = 1 for a zero one.
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    n, m = X.shape
    if y.shape != (n,):
        raise ValueError(f"response has shape {y.shape}, expected ({n},)")
    df = n - m
    if df < 1:
        raise ValueError(f"{n} runs and {m} model terms leave no residual degree of freedom")
    if np.linalg.matrix_rank(X) < m:
        raise ValueError("design matrix is rank deficient")
    xtx_inv = np.linalg.inv(X.T @ X)
    coef = xtx_inv @ X.T @ y
    resid = y - X @ coef
    sse = float(resid @ resid)
    scale = max(float(np.max(np.abs(y))), 1.0)
    if sse <= (1e-12 * scale) ** 2 * n:      # numerically exact fit
        sse = 0.0
    sigma2 = sse / df
    se = np.sqrt(sigma2 * np.diag(xtx_inv))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = coef / se
    if sse == 0.0:
        small = np.abs(coef) <= 1e-12 * scale
        t = np.where(small, np.nan, np.where(coef > 0, np.inf, -np.inf))
        p = np.where(small, 1.0, 0.0)
    else:
        p = 2.0 * stats.t.sf(np.abs(t), df)
    sst = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - sse / sst if sst > 0 else 1.0
    names = list(names) if names is not None else [f"x{i}" for i in range(m)]
    return OLSResult(names, coef, se, t, p, df, float(np.sqrt(sigma2)), r2)


def main_effects(coded: np.ndarray, y, factor_names) -> OLSResult:
    """Main-effects OLS of ``y`` on the coded design (intercept + one column per factor)."""
    return ols(design_matrix(coded), y, ["intercept", *factor_names])
