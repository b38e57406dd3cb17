"""Weighted nonlinear least squares with uncertainty and identifiability, shared by every fit.

A :class:`Problem` names its parameters, their units, bounds and a weak prior (mean, sd), and
maps a parameter vector to *weighted* data residuals ``(model - data) / sigma``. :func:`fit`
minimises them with ``scipy.optimize.least_squares`` (trust-region reflective, bounds), plus
the prior as extra residuals ``(theta - mean) / sd``. The prior only regularises directions the
data do not inform; it is wide (see each problem) so it hardly moves identifiable parameters.

Uncertainty (Bates & Watts 1988, ch. 2; Raue et al. 2009 for the identifiability criteria):

    s^2 = RSS_data / (n - p)                      residual variance (noise scale) estimate,
                                                  floored at Problem.s2_floor
    cov = (J^T J / s^2 + diag(1/sd^2))^-1         J: Jacobian of the weighted data residuals
    95 % interval = estimate +- 1.96 sqrt(cov_kk)

A parameter is reported *not identifiable* when the data barely narrow its prior
(posterior sd > IDENT_PRIOR_RATIO x prior sd), *poorly determined* when its interval is wider
than IDENT_REL_WIDTH of its scale, and *correlated* when |corr| > IDENT_CORR with another.
:func:`profile` gives the profile-likelihood interval (Delta chi^2 < 3.84) and says when a profile
stays flat.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import chi2

Z95 = 1.959963985          # two-sided 95 % normal quantile
IDENT_PRIOR_RATIO = 0.3    # posterior sd / prior sd above this: the data do not pin it down
IDENT_REL_WIDTH = 0.5      # 95 % half-width / scale above this: poorly determined
IDENT_CORR = 0.95          # |correlation| above this: the pair is hard to separate
PROFILE_LEVEL = chi2.ppf(0.95, 1)   # 3.84, Delta chi^2 of a 95 % profile interval


@dataclasses.dataclass
class Problem:
    """What a fit needs: named parameters, bounds, a weak prior and a residual function.

    ``residuals(theta)`` returns the weighted data residuals (model - data) / sigma, 1-D.
    ``scale`` is each parameter's natural size (finite-difference steps, x_scale, widths).
    """
    names: tuple
    units: tuple
    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray
    prior_mean: np.ndarray
    prior_sd: np.ndarray
    residuals: object               # callable theta -> ndarray
    rel_step: float = 0.01          # finite-difference step, fraction of scale
    s2_floor: float = 0.0           # intervals use max(s2, s2_floor): 1 when the sigmas were
    #                                 estimated from the data (never narrower than the noise)

    def __post_init__(self):
        for f in ("lower", "upper", "scale", "prior_mean", "prior_sd"):
            setattr(self, f, np.asarray(getattr(self, f), dtype=float))
        self.nfev = 0
        self._memo = {}

    def clip(self, theta) -> np.ndarray:
        return np.clip(np.asarray(theta, dtype=float), self.lower, self.upper)

    def data_residuals(self, theta) -> np.ndarray:
        key = tuple(np.round(np.asarray(theta, dtype=float), 12))
        if key not in self._memo:
            self.nfev += 1
            self._memo[key] = np.asarray(self.residuals(np.array(key)), dtype=float)
            if len(self._memo) > 256:
                self._memo.pop(next(iter(self._memo)))
        return self._memo[key]

    def all_residuals(self, theta) -> np.ndarray:
        prior = (np.asarray(theta) - self.prior_mean) / self.prior_sd
        return np.concatenate([self.data_residuals(theta), prior])

    def jacobian(self, theta, free=None) -> np.ndarray:
        """Forward-difference Jacobian of the data residuals (steps inward at the bounds)."""
        theta = np.asarray(theta, dtype=float)
        free = range(theta.size) if free is None else free
        r0 = self.data_residuals(theta)
        J = np.zeros((r0.size, theta.size))
        for k in free:
            h = self.rel_step * self.scale[k]
            if theta[k] + h > self.upper[k]:
                h = -h
            t = theta.copy()
            t[k] += h
            J[:, k] = (self.data_residuals(t) - r0) / h
        return J


@dataclasses.dataclass
class Estimate:
    name: str
    value: float
    unit: str
    se: float                       # standard error (posterior sd)
    lo: float                       # 95 % interval
    hi: float
    identifiable: bool
    note: str = ""
    profile: tuple | None = None    # (lo, hi) of the profile-likelihood interval, if computed

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if self.profile is not None:
            d["profile"] = list(self.profile)
        return d


@dataclasses.dataclass
class FitResult:
    estimates: dict                 # name -> Estimate
    correlation: np.ndarray
    cost: float                     # 0.5 * sum of squared weighted data residuals
    n_residuals: int
    s2: float                       # residual variance factor (1 = noise as assumed)
    nfev: int
    wall_s: float
    success: bool
    message: str
    warnings: list = dataclasses.field(default_factory=list)
    extra: dict = dataclasses.field(default_factory=dict)     # JSON-able additions
    jacobian: np.ndarray | None = dataclasses.field(default=None, repr=False)

    @property
    def theta(self) -> np.ndarray:
        return np.array([e.value for e in self.estimates.values()])

    def value(self, name: str) -> float:
        return self.estimates[name].value

    def to_dict(self) -> dict:
        names = list(self.estimates)
        return {"estimates": {k: e.to_dict() for k, e in self.estimates.items()},
                "correlation": {a: {b: float(self.correlation[i, j]) for j, b in enumerate(names)}
                                for i, a in enumerate(names)},
                "cost": self.cost, "n_residuals": self.n_residuals, "s2": self.s2,
                "nfev": self.nfev, "wall_s": self.wall_s, "success": self.success,
                "message": self.message, "warnings": list(self.warnings), **self.extra}


def fit(problem: Problem, x0, max_nfev: int = 60, ftol: float = 1e-6,
        xtol: float = 1e-6, free=None, broyden: bool = False, J0=None,
        summary: bool = True) -> FitResult:
    """Minimise data + prior residuals from x0; return estimates with intervals.

    ``free``: indices of the parameters to fit (the others stay at x0). ``broyden``: compute the
    finite-difference Jacobian once (or take ``J0``) and update it by Broyden's rank-one rule at
    each accepted step (one model run per iteration instead of p + 1; for expensive models).
    ``summary``: recompute the Jacobian at the solution for the intervals (p more runs).
    """
    start = time.perf_counter()
    nfev0 = problem.nfev
    x0 = problem.clip(x0)
    span = problem.upper - problem.lower
    x0 = np.clip(x0, problem.lower + 1e-9 * span, problem.upper - 1e-9 * span)
    free = np.arange(x0.size) if free is None else np.asarray(free, dtype=int)
    fixed = x0.copy()

    def full(z):
        t = fixed.copy()
        t[free] = z
        return t

    prior_rows = np.diag(1.0 / problem.prior_sd)[free][:, free]
    state = {}

    def residuals(z):
        t = full(z)
        prior = (t[free] - problem.prior_mean[free]) / problem.prior_sd[free]
        return np.concatenate([problem.data_residuals(t), prior])

    def jac(z):
        t = full(z)
        if not broyden or "J" not in state:
            J = J0[:, free] if (broyden and J0 is not None) else problem.jacobian(t, free)[:, free]
        else:
            dz = z - state["z"]
            dr = problem.data_residuals(t) - problem.data_residuals(full(state["z"]))
            J = state["J"]
            zs = dz / problem.scale[free]
            if zs @ zs > 0:
                J = J + np.outer(dr - J @ dz, zs / problem.scale[free]) / (zs @ zs)
        state["J"], state["z"] = J, np.array(z, dtype=float)
        return np.vstack([J, prior_rows])

    res = least_squares(residuals, x0[free], jac=jac,
                        bounds=(problem.lower[free], problem.upper[free]),
                        x_scale=problem.scale[free], method="trf", max_nfev=max_nfev,
                        ftol=ftol, xtol=xtol, gtol=1e-8)
    theta = full(res.x)
    if summary:
        result = summarize(problem, theta)
    else:
        J = np.zeros((problem.data_residuals(theta).size, theta.size))
        J[:, free] = state["J"] if "J" in state else problem.jacobian(theta, free)[:, free]
        result = summarize(problem, theta, J=J)
    result.nfev = problem.nfev - nfev0
    result.wall_s = time.perf_counter() - start
    result.success = bool(res.success)
    result.message = str(res.message)
    return result


def summarize(problem: Problem, theta, J=None, s2: float | None = None) -> FitResult:
    """Estimates, intervals, correlations and identifiability at ``theta`` (Jacobian J of the
    weighted data residuals, finite differences if not given). ``s2``: the noise scale to use
    (default: estimated from the residuals; 1 = the nominal sigmas, e.g. to screen a start)."""
    theta = np.asarray(theta, dtype=float)
    r = problem.data_residuals(theta)
    J = problem.jacobian(theta) if J is None else J
    n, p = r.size, theta.size
    s2_raw = float(r @ r / max(n - p, 1))
    if s2 is None:
        s2 = max(s2_raw, problem.s2_floor)
    info = J.T @ J / max(s2, 1e-12) + np.diag(1.0 / problem.prior_sd ** 2)
    cov = np.linalg.inv(info)
    se = np.sqrt(np.diag(cov))
    corr = cov / np.outer(se, se)
    warnings = []
    estimates = {}
    at_bound = (np.isclose(theta, problem.lower, atol=1e-6 * problem.scale)
                | np.isclose(theta, problem.upper, atol=1e-6 * problem.scale))
    for k, name in enumerate(problem.names):
        notes = []
        ratio = se[k] / problem.prior_sd[k]
        ident = ratio <= IDENT_PRIOR_RATIO
        if not ident:
            notes.append(f"not identifiable from these data: the posterior sd is "
                         f"{100 * ratio:.0f} % of the prior sd (the value stays near the prior "
                         f"{problem.prior_mean[k]:g})")
        elif Z95 * se[k] > IDENT_REL_WIDTH * max(abs(theta[k]), problem.scale[k]):
            ident = False
            notes.append(f"poorly determined: 95 % half-width {Z95 * se[k]:.3g} "
                         f"{problem.units[k]}")
        for j, other in enumerate(problem.names):
            if j != k and abs(corr[k, j]) > IDENT_CORR:
                notes.append(f"strongly correlated with {other} (r = {corr[k, j]:+.3f})")
        if at_bound[k]:
            notes.append("at a bound of its admissible range; the interval is one-sided")
        lo, hi = theta[k] - Z95 * se[k], theta[k] + Z95 * se[k]
        estimates[name] = Estimate(name, float(theta[k]), problem.units[k], float(se[k]),
                                   float(max(lo, problem.lower[k])),
                                   float(min(hi, problem.upper[k])), bool(ident), "; ".join(notes))
        if notes:
            warnings.append(f"{name}: " + "; ".join(notes))
    out = FitResult(estimates, corr, 0.5 * float(r @ r), n, s2_raw, 0, 0.0, True, "", warnings)
    out.jacobian = J
    return out


def profile(problem: Problem, result: FitResult, name: str, n_points: int = 7,
            span_se: float = 3.0, max_nfev: int = 20) -> dict:
    """Profile likelihood of one parameter: refit the others on a grid around the estimate.

    Returns the grid, Delta chi^2 = 2 Delta cost / s^2 (data + prior), the 95 % interval where it
    stays below 3.84 (None at an end the grid did not close) and whether the profile is flat.
    """
    k = problem.names.index(name)
    theta = result.theta
    s2 = max(result.s2, problem.s2_floor, 1e-12)
    half = span_se * result.estimates[name].se
    half = min(max(half, 0.02 * problem.scale[k]), 0.5 * (problem.upper[k] - problem.lower[k]))
    grid = np.clip(theta[k] + np.linspace(-half, half, n_points), problem.lower[k],
                   problem.upper[k])
    free = [j for j in range(theta.size) if j != k]

    def objective(t):
        r = problem.data_residuals(t)
        pr = (t - problem.prior_mean) / problem.prior_sd
        return float(r @ r) / s2 + float(pr @ pr)

    base = objective(theta)
    values = []
    for g in grid:
        x = theta.copy()
        x[k] = g

        def sub(z, x=x):
            t = x.copy()
            t[free] = z
            r = problem.data_residuals(t) / np.sqrt(s2)
            return np.concatenate([r, (t - problem.prior_mean) / problem.prior_sd])

        def subjac(z, x=x):
            t = x.copy()
            t[free] = z
            J = problem.jacobian(t, free)[:, free] / np.sqrt(s2)
            return np.vstack([J, np.diag(1.0 / problem.prior_sd)[:, free]])

        if free:
            lo, hi = problem.lower[free], problem.upper[free]
            z0 = np.clip(theta[free], lo + 1e-9, hi - 1e-9)
            sol = least_squares(sub, z0, jac=subjac, bounds=(lo, hi), x_scale=problem.scale[free],
                                max_nfev=max_nfev, ftol=1e-6, xtol=1e-6)
            x[free] = sol.x
        values.append(max(objective(x) - base, 0.0))
    values = np.array(values)
    inside = values < PROFILE_LEVEL
    lo = _crossing(grid, values, left=True) if not inside[0] else None
    hi = _crossing(grid, values, left=False) if not inside[-1] else None
    flat = bool(np.max(values) < 1.0)
    return {"name": name, "grid": grid.tolist(), "delta_chi2": values.tolist(),
            "interval": (lo, hi), "flat": flat}


def _crossing(grid, values, left: bool):
    """Where the profile crosses PROFILE_LEVEL on one side of its minimum (linear)."""
    i0 = int(np.argmin(values))
    idx = range(i0, -1, -1) if left else range(i0, len(grid))
    prev = i0
    for i in idx:
        if values[i] >= PROFILE_LEVEL:
            a, b = values[prev], values[i]
            w = (PROFILE_LEVEL - a) / (b - a) if b != a else 0.0
            return float(grid[prev] + w * (grid[i] - grid[prev]))
        prev = i
    return None
