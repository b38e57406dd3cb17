"""Titration: the lowest inspired O2 whose forecast holds a target band at steady state.

The levels are those a clinician can set (``LEVELS``: air, the Venturi masks 24, 28, 31, 35,
40 and 60 %, 50 % between; a nasal cannula's 1-4 L/min give about 24-36 %, see
``model.scenario.cannula_fio2``). The steady state is the mean over the last ``STEADY_S`` of
the horizon. SpO2 rises with the inspired O2, so the lowest level that reaches the band's
lower edge is found by bisection (air, then 3 of the 7 other levels: 4 forecasts, not 8); if it
overshoots the upper edge no level holds the band, which is said. The PaCO2 it costs is its steady PaCO2 against
the one on the lowest level (air unless the levels say otherwise).
"""

from __future__ import annotations

import dataclasses

from . import forecast as fc_mod
from .request import Target

LEVELS = (0.21, 0.24, 0.28, 0.31, 0.35, 0.40, 0.50, 0.60)
STEADY_S = 300.0


@dataclasses.dataclass
class Titration:
    target: Target
    chosen: float | None            # the lowest level reaching the lower edge (None: none)
    holds: bool                     # its steady value also within the upper edge
    tried: dict                     # level -> Forecast (the ones run)
    baseline: float                 # the lowest level (the PaCO2 cost is against it)

    @property
    def note(self) -> str:
        """What the search found, in words."""
        if self.chosen is None:
            return f"no level reaches {self.target.signal} {self.target.lo:g}"
        if self.holds:
            return "in the band"
        if self.chosen == self.baseline:
            return f"above the band at FiO2 {self.baseline:g} already: no oxygen indicated"
        return (f"FiO2 {self.chosen:g} overshoots {self.target.hi:g} and the level below falls "
                f"short of {self.target.lo:g}: no level holds the band")

    def steady(self, level: float, signal: str) -> float:
        return self.tried[level].end(signal, STEADY_S)

    def to_dict(self) -> dict:
        s = self.target.signal
        out = {"target": str(self.target), "vary": "fio2", "chosen_fio2": self.chosen,
               "holds_band": self.holds, "note": self.note,
               "tried": {f"{lv:g}": {s: self.steady(lv, s),
                                     "paco2": self.steady(lv, "paco2"),
                                     "pao2": self.steady(lv, "pao2")}
                         for lv in sorted(self.tried)}}
        if self.chosen is not None:
            out.update({f"steady_{s}": self.steady(self.chosen, s),
                        "steady_paco2": self.steady(self.chosen, "paco2"),
                        "paco2_cost_mmhg": (self.steady(self.chosen, "paco2") -
                                            self.steady(self.baseline, "paco2"))})
        return out


def titrate(fork, scenario, target: Target, intervention, horizon: float, rules=(),
            levels=LEVELS) -> Titration:
    """The lowest of ``levels`` (ascending) whose steady ``target.signal`` is >= target.lo,
    each forecast under ``intervention`` with its FiO2 replaced by the level from the fork."""
    tried = {}                         # level -> forecast; levels[0] is run first (the baseline)

    def steady(i: int) -> float:
        lv = levels[i]
        if lv not in tried:
            tried[lv] = fc_mod.run(fork, scenario, intervention.with_steps(fio2=((0.0, lv),)),
                                   horizon, rules)
        return tried[lv].end(target.signal, STEADY_S)

    # the answer's index lies in [lo, hi], hi = len(levels) meaning none: after the baseline,
    # a bisection over the other levels, the top one run only if every level below falls short
    lo, hi = 1, len(levels)
    if steady(0) >= target.lo:
        hi = 0
    while lo < hi:
        mid = (lo + hi) // 2
        if steady(mid) >= target.lo:
            hi = mid
        else:
            lo = mid + 1
    chosen = levels[hi] if hi < len(levels) else None
    holds = chosen is not None and steady(levels.index(chosen)) <= target.hi
    return Titration(target, chosen, holds, tried, levels[0])
