"""Drive: a validated measurement replaces the simulated input of a block.

Three inputs can be driven, each selected in ``config/streams.yaml`` (``drive:``):

- ``fio2: measured`` / ``fico2: measured`` -- the inspired O2 (CO2) fraction of the process block
  comes from the device (``measured/inspired_o2``, ``measured/inspired_co2``) instead of the
  scenario: :class:`MeasuredSetting` turns the values received so far into the scenario the
  process advances with (a value holds until the next one; before the first, the scenario's own
  steps apply).
- ``arterial_gases: measured`` -- the sensor block receives the measured arterial gases
  (``measured/blood_gas``: PaO2, PaCO2, HCO3-) in place of the process's: :class:`GasOverride`
  rewrites the ``blood_gases`` window the process sends (sample-and-hold from each sample's
  stamp for ``max_hold`` seconds; brain gases and the transport delay stay simulated).

Both act only on values that passed validation, and only on samples at or after the stamp of
the measured value: a value that arrives after its window was computed acts from the next.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

import numpy as np

from ..model.scenario import Scenario

MAX_SETTINGS = 10_000     # measured values remembered per series


class HeldSeries:
    """Validated (t, value) samples, held from each stamp until the next (or ``max_hold``)."""

    def __init__(self, max_hold: float = math.inf):
        self.max_hold = max_hold
        self.t: list = []
        self.v: list = []

    def add(self, t: float, v: float) -> None:
        if not (math.isfinite(t) and math.isfinite(v)):
            return
        i = bisect.bisect_right(self.t, t)
        if i and self.t[i - 1] == t:
            self.v[i - 1] = v
        else:
            self.t.insert(i, t)
            self.v.insert(i, v)
        if len(self.t) > MAX_SETTINGS:
            del self.t[0], self.v[0]

    def at(self, times: np.ndarray) -> np.ndarray:
        """Held value at each time (NaN before the first sample or after max_hold)."""
        times = np.asarray(times, dtype=float)
        if not self.t:
            return np.full(times.shape, np.nan)
        idx = np.searchsorted(np.asarray(self.t), times, side="right") - 1
        ts, vs = np.asarray(self.t), np.asarray(self.v)
        out = np.where(idx >= 0, vs[np.clip(idx, 0, None)], np.nan)
        out[(idx >= 0) & (times - ts[np.clip(idx, 0, None)] > self.max_hold)] = np.nan
        return out

    def __len__(self) -> int:
        return len(self.t)


class MeasuredSetting:
    """Measured values of a scenario input (``fio2`` or ``fico2``) as the process's scenario
    (process node, ``drive.fio2`` / ``drive.fico2``).

    Before advancing window k the process node sets
    ``block.scenario = setting.scenario_for(base_scenario, t_k)``.
    """

    def __init__(self, field: str = "fio2"):
        if field not in ("fio2", "fico2"):
            raise ValueError(f"a driven setting is fio2 or fico2, not {field!r}")
        self.field = field
        self.settings = HeldSeries()

    def add(self, t: float, value: float) -> None:
        self.settings.add(t, value)

    def scenario_for(self, base: Scenario, t_from: float = -math.inf) -> Scenario:
        """``base`` with its steps of the field replaced by the settings from the first one on.

        Settings before ``t_from`` collapse into the one in force at ``t_from``.
        """
        s = self.settings
        if not len(s):
            return base
        first = s.t[0]
        own = getattr(base, self.field)
        steps = [st for st in own if st[0] < first] if t_from < first else []
        i0 = max(0, bisect.bisect_right(s.t, t_from) - 1)
        steps += list(zip(s.t[i0:], s.v[i0:]))
        return dataclasses.replace(base, **{self.field: tuple(steps)})


# blood_gases field -> (ArterialBloodGas field, factor to the twin's unit)
GAS_FIELDS = {"p_o2_sa": ("pao2", 1.0), "p_co2_sa": ("paco2", 1.0), "hco3_sa": ("hco3", 1e-3)}


class GasOverride:
    """Measured arterial gases in place of the process's (``drive.arterial_gases``)."""

    def __init__(self, max_hold: float = 3600.0):
        self.series = {f: HeldSeries(max_hold) for f in GAS_FIELDS}

    def add(self, t: float, values: dict) -> None:
        """A validated blood gas reading: ``{'pao2': mmHg, 'paco2': mmHg, 'hco3': mmol/L}``."""
        for field, (abg, factor) in GAS_FIELDS.items():
            v = values.get(abg, math.nan)
            if v is not None and math.isfinite(v):
                self.series[field].add(t, v * factor)

    def apply(self, t0: float, dt: float, gases: dict) -> tuple:
        """The window's gases with measured values where they hold; and how many samples."""
        out = dict(gases)
        replaced = 0
        for field, series in self.series.items():
            if field not in gases or not len(series):
                continue
            sim = np.asarray(gases[field], dtype=float)
            held = series.at(t0 + np.arange(sim.size) * dt)
            use = np.isfinite(held)
            if np.any(use):
                out[field] = np.where(use, held, sim)
                replaced += int(np.count_nonzero(use))
        return out, replaced
