"""The online estimator: refit the resting parameters as measurements arrive (ROS-free).

Samples come in one by one (signal names of :mod:`copd_twin.measures.catalogue`: spo2, etco2,
respiratory_rate, heart_rate, pulse_rate, p_pa_mean, pao2, paco2, fio2) and are averaged into
1 s bins. Every ``every_s`` seconds of the data clock, :meth:`OnlineEstimator.update` fits
:func:`copd_twin.fit.resting.fit_resting` to the last ``horizon_s`` seconds, warm-started from
the previous estimate and from the model's steady state at it (the anchor), so an update costs
~10 short runs instead of a cold fit. Each update returns an :class:`Update` (estimates with
intervals and identifiability, the window, timings) that the ``fit`` node publishes, logs and
pushes to the twin's block nodes.

A patient whose parameters change mid-session is followed with a lag of about one horizon: the
update after the change fits a window that still holds some of the old patient (the resting
segment is assumed steady), the next one a clean window.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..measures.vitals import SIGNALS as VITAL_SIGNS
from ..model.params import Params
from ..model.scenario import FIO2_RANGE
from .patient_data import VitalSigns
from .resting import fit_resting

ONLINE_NAMES = ("circulation.R_pa", "heart_rate.H_c")


@dataclasses.dataclass
class Update:
    t: float                    # s, data time of the update (end of its window)
    t_from: float               # s, start of the fitted window
    estimates: dict             # name -> fit.estimation.Estimate
    s2: float
    n_windows: int
    wall_s: float
    model_runs: int
    warnings: list
    pushed: dict = dataclasses.field(default_factory=dict)   # filled by the node

    def to_dict(self) -> dict:
        return {"t": self.t, "t_from": self.t_from, "s2": self.s2, "n_windows": self.n_windows,
                "wall_s": self.wall_s, "model_runs": self.model_runs,
                "estimates": {k: e.to_dict() for k, e in self.estimates.items()},
                "warnings": list(self.warnings), "pushed": dict(self.pushed)}

    def status_dicts(self) -> list:
        """The update as diagnostic statuses (the ``fit/estimates`` message): a summary, then
        one per parameter with value, se, 95 % interval, unit, identifiability and push result."""
        summary = {"name": "fit", "level": 0,
                   "message": f"window [{self.t_from:.0f}, {self.t:.0f}) s, s2 {self.s2:.2f}",
                   "values": {"t": f"{self.t:.3f}", "t_from": f"{self.t_from:.3f}",
                              "s2": f"{self.s2:.4g}", "n_windows": str(self.n_windows),
                              "wall_s": f"{self.wall_s:.2f}",
                              "model_runs": str(self.model_runs)}}
        out = [summary]
        for name, e in self.estimates.items():
            values = {"value": repr(float(e.value)), "se": repr(float(e.se)),
                      "lo": repr(float(e.lo)), "hi": repr(float(e.hi)), "unit": e.unit,
                      "identifiable": str(bool(e.identifiable)).lower(), "note": e.note}
            for target, result in self.pushed.get(name, {}).items():
                values[f"pushed.{target}"] = result
            out.append({"name": name, "level": 0 if e.identifiable else 1,
                        "message": f"{e.value:.5g} [{e.lo:.5g}, {e.hi:.5g}] {e.unit}",
                        "values": values})
        return out

    def line(self) -> str:
        """One log line: 't=900 s R_pa=0.301 [0.296, 0.306] H_c=60.1 [59.6, 60.6] (6.2 s)'."""
        parts = []
        for name, e in self.estimates.items():
            mark = "" if e.identifiable else "?"
            parts.append(f"{name.split('.')[-1]}={e.value:.4g}{mark} [{e.lo:.4g}, {e.hi:.4g}]")
        return (f"t={self.t:.0f} s window [{self.t_from:.0f}, {self.t:.0f}) " + " ".join(parts)
                + f" s2={self.s2:.2f} ({self.wall_s:.1f} s, {self.model_runs} runs)")


class OnlineEstimator:
    """Sliding-window refits of the resting parameters; see the module docstring."""

    def __init__(self, base: Params | None = None, names=ONLINE_NAMES, every_s: float = 300.0,
                 horizon_s: float = 300.0, min_coverage: float = 0.5, exact_intervals=False,
                 **fit_kw):
        if every_s <= 0 or horizon_s <= 0:
            raise ValueError("every_s and horizon_s must be positive")
        self.base = base or Params()
        self.names = tuple(names)
        self.every_s, self.horizon_s = float(every_s), float(horizon_s)
        self.min_coverage = float(min_coverage)
        self.exact_intervals = exact_intervals
        self.fit_kw = fit_kw
        self.bins = {}            # signal -> {bin index: [sum, count]}
        self.fio2_steps = [(-math.inf, 0.21)]
        self.t_first = None
        self.t_last = -math.inf
        self.next_due = None
        self.theta = None
        self.anchor = None
        self.history = []

    # --- input ----------------------------------------------------------------------------
    def add(self, signal: str, t: float, value: float) -> bool:
        """One validated sample; returns False if the signal is not used by the fit."""
        if signal == "fio2":
            self.set_fio2(t, value)
            return True
        if signal not in VITAL_SIGNS or not math.isfinite(value) or not math.isfinite(t):
            return False
        b = self.bins.setdefault(signal, {}).setdefault(int(math.floor(t)), [0.0, 0])
        b[0] += value
        b[1] += 1
        if self.t_first is None:
            self.t_first = t
            self.next_due = t + self.every_s
        self.t_last = max(self.t_last, t)
        return True

    def set_fio2(self, t: float, fio2: float) -> None:
        """The inspired O2 fraction from time t on (a setting: it holds)."""
        lo, hi = FIO2_RANGE          # the streams validated it already: a guard, silent
        if not (math.isfinite(fio2) and lo <= fio2 <= hi):
            return
        self.fio2_steps.append((float(t), float(fio2)))
        self.fio2_steps.sort()

    def due(self, now: float | None = None) -> bool:
        now = self.t_last if now is None else now
        return self.next_due is not None and now >= self.next_due

    # --- fitting --------------------------------------------------------------------------
    def window(self, now: float) -> VitalSigns | None:
        """The last horizon_s of 1 s bins as VitalSigns (None if too sparse)."""
        lo = int(math.floor(now - self.horizon_s))
        hi = int(math.floor(now))
        idx = np.arange(lo, hi)
        signals = {}
        for name, bins in self.bins.items():
            x = np.full(idx.size, np.nan)
            for i, k in enumerate(idx):
                b = bins.get(int(k))
                if b is not None and b[1]:
                    x[i] = b[0] / b[1]
            if np.mean(np.isfinite(x)) >= self.min_coverage:
                signals[name] = x
        if not signals:
            return None
        t = idx + 1.0
        starts = np.array([s[0] for s in self.fio2_steps])
        values = np.array([s[1] for s in self.fio2_steps])
        fio2 = values[np.searchsorted(starts, t - 0.5, side="right") - 1]
        return VitalSigns(t, signals, fio2, source="online")

    def _prune(self, now: float) -> None:
        keep = int(math.floor(now - self.horizon_s)) - 1
        for bins in self.bins.values():
            for k in [k for k in bins if k < keep]:
                del bins[k]

    def prepare(self, now: float | None = None) -> tuple | None:
        """(now, snapshot of the window ending at now) for :meth:`fit_window` (default now:
        the latest sample); schedules the next update ``every_s`` later. None if too sparse.
        Cheap: a node calls it in its callback thread and fits in a worker."""
        now = self.t_last if now is None else float(now)
        self.next_due = now + self.every_s
        data = self.window(now)
        self._prune(now)
        return None if data is None else (now, data)

    def fit_window(self, prepared: tuple) -> Update:
        """Fit one prepared window (the expensive part); updates the warm start."""
        start = time.perf_counter()
        now, data = prepared
        fit = fit_resting(data, self.base, names=self.names, start=self.theta,
                          anchor=self.anchor, exact_intervals=self.exact_intervals,
                          polish=False, **self.fit_kw)
        r = fit.result
        self.theta = r.theta
        self.anchor = fit.anchor
        up = Update(now, now - self.horizon_s, r.estimates, r.s2, len(fit.windows),
                    time.perf_counter() - start, int(r.extra.get("model_runs", 0)),
                    list(r.warnings))
        self.history.append(up)
        return up

    def update(self, now: float | None = None) -> Update | None:
        """prepare + fit_window in one call (ROS-free use)."""
        prepared = self.prepare(now)
        return None if prepared is None else self.fit_window(prepared)

    def current(self) -> dict:
        """name -> value of the latest estimate ({} before the first update)."""
        return {} if not self.history else {k: e.value for k, e in
                                            self.history[-1].estimates.items()}
