"""Scenarios as data: what the environment and the protocol do to the twin over time.

- ``fio2``: inspired O2 fraction f_O2,m as steps [(t_start [s], fraction), ...] (hypoxia);
- ``metabolism``: scale of the body O2 use / CO2 production as steps [(t_start, factor), ...];
- ``spirometry``: the forced manoeuvre of MODEL_SPEC §13, overriding R_p (None = none).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np


class Spirometry(NamedTuple):
    """Forced vital-capacity manoeuvre by R_p override (MODEL_SPEC §13)."""
    enabled: float = 1.0
    t_request: float = 50.0      # s, the manoeuvre starts at the first breath onset after this
    boost: float = 6.0           # 1, added to the controller's R_p during the deep inspiration
    boost_duration: float = 2.0  # s
    forced: float = -20.0        # 1, R_p of the forced expiration, held until x_m <= 0
    residual: float = -1.6       # 1, R_p afterwards, to the end (controller disabled)


NO_SPIROMETRY = Spirometry(enabled=0.0)


# The one plausible range of an inspired O2 fraction, wherever one enters the twin (scenario
# steps, --fio2, the driven setting, a measured stream, a patient file): below 5 % O2 no one is
# ventilated or monitored, above 100 % is not a fraction.
FIO2_RANGE = (0.05, 1.0)


def check_fio2(v: float, what: str = "fio2") -> float:
    """``v`` as an inspired O2 fraction, or ValueError naming ``what`` and the range."""
    lo, hi = FIO2_RANGE
    if not (np.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{what} {v!r}: an inspired O2 fraction in [{lo:g}, {hi:g}] "
                         f"(0.21 is room air)")
    return float(v)


def _check_steps(name: str, steps, lo: float, hi: float) -> tuple:
    out = []
    last = -np.inf
    for item in steps:
        try:
            t, v = float(item[0]), float(item[1])
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"scenario.{name}: each step is [t_start, value], got {item!r}")
        if not (np.isfinite(t) and np.isfinite(v)):
            raise ValueError(f"scenario.{name}: step {item!r} is not finite")
        if t < last:
            raise ValueError(f"scenario.{name}: steps must be in time order ({t} after {last})")
        if not lo <= v <= hi:
            raise ValueError(f"scenario.{name}: value {v} outside [{lo}, {hi}]")
        out.append((t, v))
        last = t
    if not out:
        raise ValueError(f"scenario.{name}: needs at least one step")
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str = "rest"
    duration: float = 700.0
    fio2: tuple = ((0.0, 0.21),)
    metabolism: tuple = ((0.0, 1.0),)
    spirometry: Spirometry = NO_SPIROMETRY

    def __post_init__(self):
        object.__setattr__(self, "fio2", _check_steps("fio2", self.fio2, *FIO2_RANGE))
        object.__setattr__(self, "metabolism",
                           _check_steps("metabolism", self.metabolism, 0.0, 20.0))
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"scenario.duration must be positive, got {self.duration}")

    @staticmethod
    def _at(steps: tuple, t: np.ndarray) -> np.ndarray:
        starts = np.array([s[0] for s in steps])
        values = np.array([s[1] for s in steps])
        idx = np.searchsorted(starts, t, side="right") - 1
        return values[np.clip(idx, 0, None)]

    def fio2_at(self, t: np.ndarray) -> np.ndarray:
        """f_O2,m [1] at times t [s] (the first step also holds before its start)."""
        return self._at(self.fio2, np.asarray(t, dtype=float))

    def metabolism_at(self, t: np.ndarray) -> np.ndarray:
        return self._at(self.metabolism, np.asarray(t, dtype=float))

    @classmethod
    def from_dict(cls, d: dict) -> "Scenario":
        d = dict(d)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"scenario: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
        if "spirometry" in d:
            sp = d["spirometry"]
            if sp in (None, False):
                d["spirometry"] = NO_SPIROMETRY
            else:
                sp = {} if sp is True else dict(sp)
                bad = set(sp) - set(Spirometry._fields)
                if bad:
                    raise ValueError(f"scenario.spirometry: unknown key(s) {sorted(bad)}")
                d["spirometry"] = Spirometry(**{k: float(v) for k, v in sp.items()})
        for key in ("fio2", "metabolism"):
            if key in d and isinstance(d[key], (int, float)):
                d[key] = ((0.0, float(d[key])),)
        return cls(**d)

    def to_dict(self) -> dict:
        return {"name": self.name, "duration": self.duration,
                "fio2": [list(s) for s in self.fio2],
                "metabolism": [list(s) for s in self.metabolism],
                "spirometry": (dict(self.spirometry._asdict())
                               if self.spirometry.enabled else None)}


def hypoxia_steps(levels=(0.21, 0.18, 0.16, 0.14, 0.12, 0.10), step: float = 300.0) -> Scenario:
    """The Dripps hypoxia protocol of MODEL_SPEC §13: each level held ``step`` seconds."""
    return Scenario(name="hypoxia", duration=step * len(levels),
                    fio2=tuple((i * step, f) for i, f in enumerate(levels)))


def spirometry_test(duration: float = 70.0, **kw) -> Scenario:
    return Scenario(name="spirometry", duration=duration, spirometry=Spirometry(**kw))
