"""A cohort file (``copd-twin cohort COHORT.yaml``): who the virtual patients are, what they do.

::

    name: flight                # free text, in the report
    n: 200                      # patients
    seed: 20261217              # the draw is reproducible from it
    sampling: lhs               # lhs (Latin hypercube, scipy.stats.qmc) | random
    base: healthy               # preset name or parameter YAML the drawn values override
    parameters:                 # group.field of copd_twin.model.params: a marginal
      lungs.alpha:      {dist: truncnormal, mean: 0.15, sd: 0.08, low: 0.0, high: 0.4}
      lungs.E_T:        {dist: normal, mean: 2.65, sd: 0.12}
      lungs.V_0:        {dist: uniform, low: 0.0, high: 1.2}
      circulation.R_pa: {dist: lognormal, median: 0.26, sigma: 0.25}
    correlations:               # optional, a Gaussian copula: [parameter, parameter, rho]
      - [lungs.E_T, lungs.V_0, 0.7]
    scenario: flight            # rest | flight | home | {kind: flight, fio2: 0.15, ...} |
                                # a scenario of config/scenarios/ or a scenario YAML file
    duration: 1800              # s per patient
    last: 200                   # s: TPSS statistics over the last seconds
    warmup: 120                 # s: alerts and patient-hours counted from here on

Marginals (scipy.stats): ``normal`` (mean, sd), ``lognormal`` (median, sigma of the log),
``uniform`` (low, high), ``truncnormal`` (mean, sd, low, high). Every error names the file and
the key; a drawn value the model does not admit names the patient and the parameter's range.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from ..model.config import ConfigError, _read_yaml, finite_number, load_params, load_scenario
from ..model.params import GROUPS, Params
from ..model.scenario import FIO2_RANGE, Scenario, Spirometry

MARGINALS = {"normal": ("mean", "sd"), "lognormal": ("median", "sigma"),
             "uniform": ("low", "high"), "truncnormal": ("mean", "sd", "low", "high")}
SAMPLING = ("lhs", "random")
KINDS = {"rest": {}, "flight": {"fio2": 0.15, "start": 60.0, "ramp": 1200.0},
         "home": {"manoeuvre_before_end": 20.0}}
KEYS = {"name", "n", "seed", "sampling", "base", "parameters", "correlations", "scenario",
        "duration", "last", "warmup"}
MAX_N = 1_000_000


@dataclasses.dataclass(frozen=True)
class Marginal:
    dist: str
    args: tuple               # the values of MARGINALS[dist], in order

    def frozen(self):
        """The scipy.stats distribution."""
        from scipy import stats
        a = dict(zip(MARGINALS[self.dist], self.args))
        if self.dist == "normal":
            return stats.norm(a["mean"], a["sd"])
        if self.dist == "lognormal":
            return stats.lognorm(s=a["sigma"], scale=a["median"])
        if self.dist == "uniform":
            return stats.uniform(a["low"], a["high"] - a["low"])
        return stats.truncnorm((a["low"] - a["mean"]) / a["sd"], (a["high"] - a["mean"]) / a["sd"],
                               loc=a["mean"], scale=a["sd"])

    def to_dict(self) -> dict:
        return {"dist": self.dist, **dict(zip(MARGINALS[self.dist], self.args))}


@dataclasses.dataclass(frozen=True)
class Cohort:
    name: str
    n: int
    seed: int
    sampling: str
    base: str
    base_params: Params
    parameters: dict          # "group.field" -> Marginal (file order)
    correlations: tuple       # ((a, b, rho), ...)
    scenario: Scenario
    last: float
    warmup: float
    source: str = ""

    def to_dict(self) -> dict:
        return {"name": self.name, "n": self.n, "seed": self.seed, "sampling": self.sampling,
                "base": self.base,
                "parameters": {k: m.to_dict() for k, m in self.parameters.items()},
                "correlations": [list(c) for c in self.correlations],
                "scenario": self.scenario.to_dict(), "last": self.last, "warmup": self.warmup}


def _num(v, where: str, positive: bool = False, integer: bool = False) -> float:
    finite_number(v, where)
    if integer and v != int(v):
        raise ConfigError(f"{where}: expected a whole number, got {v!r}")
    if positive and v <= 0:
        raise ConfigError(f"{where}: must be positive, got {v!r}")
    return int(v) if integer else float(v)


def _marginal(path: str, spec, where: str) -> Marginal:
    w = f"{where}: parameters.{path}"
    group, _, field = path.partition(".")
    if group not in GROUPS or group == "numerics":
        raise ConfigError(f"{w}: not a parameter path 'group.field' (groups: "
                          f"{', '.join(g for g in GROUPS if g != 'numerics')})")
    if field not in GROUPS[group]._fields:
        raise ConfigError(f"{w}: '{field}' is not a parameter of {group} (known: "
                          f"{', '.join(GROUPS[group]._fields)})")
    if isinstance(getattr(GROUPS[group](), field), tuple):
        raise ConfigError(f"{w}: a table, not a number: it cannot be drawn")
    if not isinstance(spec, dict) or spec.get("dist") not in MARGINALS:
        raise ConfigError(f"{w}: a mapping with dist: one of {', '.join(MARGINALS)}, got "
                          f"{spec!r}")
    names = MARGINALS[spec["dist"]]
    extra = set(spec) - {"dist", *names}
    missing = [k for k in names if k not in spec]
    if extra or missing:
        raise ConfigError(f"{w}: {spec['dist']} takes {', '.join(names)}"
                          + (f"; missing {', '.join(missing)}" if missing else "")
                          + (f"; unknown {', '.join(sorted(extra))}" if extra else ""))
    args = tuple(_num(spec[k], f"{w}.{k}", positive=k in ("sd", "sigma", "median"))
                 for k in names)
    a = dict(zip(names, args))
    if "low" in a and not a["low"] < a["high"]:
        raise ConfigError(f"{w}: low ({a['low']:g}) must be below high ({a['high']:g})")
    return Marginal(spec["dist"], args)


def _scenario(spec, duration, where: str) -> Scenario:
    if isinstance(spec, str) and spec not in KINDS:
        try:
            sc = load_scenario(spec)
        except ConfigError as e:
            raise ConfigError(f"{where}: scenario: {e} (or one of {', '.join(KINDS)})") from None
        return sc if duration is None else dataclasses.replace(sc, duration=duration)
    opts = {"kind": spec} if isinstance(spec, str) else spec
    if not isinstance(opts, dict) or opts.get("kind") not in KINDS:
        raise ConfigError(f"{where}: scenario: one of {', '.join(KINDS)}, a mapping with kind: "
                          f"one of them, or a scenario name/file; got {spec!r}")
    kind = opts["kind"]
    bad = set(opts) - {"kind", *KINDS[kind]}
    if bad:
        raise ConfigError(f"{where}: scenario ({kind}): unknown key(s) {sorted(bad)}; known: "
                          f"{sorted(KINDS[kind]) or 'none'}")
    o = {k: _num(opts.get(k, v), f"{where}: scenario.{k}") for k, v in KINDS[kind].items()}
    duration = 1800.0 if duration is None else duration
    try:
        if kind == "rest":
            return Scenario(name="rest", duration=duration)
        if kind == "flight":          # cabin altitude: inspired O2 down to ``fio2`` over ``ramp``
            if not FIO2_RANGE[0] <= o["fio2"] <= FIO2_RANGE[1]:
                raise ValueError(f"scenario.fio2 {o['fio2']:g} outside {FIO2_RANGE}")
            return Scenario(name="flight", duration=duration,
                            fio2=((0.0, 0.21), (o["start"], o["fio2"], o["ramp"])))
        before = o["manoeuvre_before_end"]
        if not 0 < before < duration:
            raise ValueError(f"scenario.manoeuvre_before_end must be in (0, duration), "
                             f"got {before:g}")
        return Scenario(name="home", duration=duration,
                        spirometry=Spirometry(t_request=duration - before))
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None


def load_cohort(path: str | Path, n: int | None = None, seed: int | None = None) -> Cohort:
    """The cohort of a YAML file (``n``, ``seed``: overrides); ConfigError on anything wrong."""
    where = str(path)
    data = _read_yaml(Path(path))
    bad = set(data) - KEYS
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {sorted(bad)}; known: {sorted(KEYS)}")
    for key in ("n", "parameters"):
        if key not in data:
            raise ConfigError(f"{where}: '{key}' is required")
    n = _num(data["n"] if n is None else n, f"{where}: n", positive=True, integer=True)
    if n > MAX_N:
        raise ConfigError(f"{where}: n = {n} is more than {MAX_N}")
    seed = _num(data.get("seed", 0) if seed is None else seed, f"{where}: seed", integer=True)
    if seed < 0:
        raise ConfigError(f"{where}: seed must be >= 0")
    sampling = data.get("sampling", "lhs")
    if sampling not in SAMPLING:
        raise ConfigError(f"{where}: sampling: one of {', '.join(SAMPLING)}, got {sampling!r}")
    base = data.get("base", "healthy")
    if not isinstance(base, str):
        raise ConfigError(f"{where}: base: a preset name or parameter file")
    base_params = load_params(base)
    params = data["parameters"]
    if not isinstance(params, dict) or not params:
        raise ConfigError(f"{where}: parameters: a mapping of group.field to a distribution")
    marginals = {str(k): _marginal(str(k), v, where) for k, v in params.items()}
    corr = []
    for i, c in enumerate(data.get("correlations") or []):
        w = f"{where}: correlations[{i}]"
        if not (isinstance(c, (list, tuple)) and len(c) == 3):
            raise ConfigError(f"{w}: [parameter, parameter, rho], got {c!r}")
        a, b, rho = c
        for x in (a, b):
            if x not in marginals:
                raise ConfigError(f"{w}: {x!r} is not one of the drawn parameters")
        rho = _num(rho, f"{w} rho")
        if a == b or not -1 < rho < 1:
            raise ConfigError(f"{w}: two different parameters and -1 < rho < 1")
        corr.append((a, b, rho))
    duration = data.get("duration")
    if duration is not None:
        duration = _num(duration, f"{where}: duration", positive=True)
    scenario = _scenario(data.get("scenario", "rest"), duration, where)
    last = _num(data.get("last", min(200.0, scenario.duration / 2)), f"{where}: last",
                positive=True)
    warmup = _num(data.get("warmup", min(120.0, scenario.duration / 4)), f"{where}: warmup")
    end = scenario.duration if not scenario.spirometry.enabled else \
        math.floor(scenario.spirometry.t_request)
    if last > end or not 0 <= warmup < end:
        raise ConfigError(f"{where}: last ({last:g} s) and warmup ({warmup:g} s) must fit in "
                          f"the observed {end:g} s of the scenario")
    cohort = Cohort(str(data.get("name", Path(path).stem)), n, seed, sampling, base,
                    base_params, marginals, tuple(corr), scenario, last, warmup, where)
    correlation_matrix(cohort)          # checked here: positive definite
    return cohort


def correlation_matrix(cohort: Cohort):
    """The copula's correlation matrix (ConfigError if it is not positive definite)."""
    import numpy as np
    names = list(cohort.parameters)
    c = np.eye(len(names))
    for a, b, rho in cohort.correlations:
        i, j = names.index(a), names.index(b)
        c[i, j] = c[j, i] = rho
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise ConfigError(f"{cohort.source}: correlations: the matrix is not positive "
                          f"definite (no joint distribution has these correlations)") from None
    return c
