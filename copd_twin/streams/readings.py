"""Readings: one measurement message as plain values, and its validation sample by sample.

A :class:`Reading` is what one message of a measurement type carries (``copd_twin_msgs/
PulseOximetry`` ...): the device, the stamp, scalar fields and waveform arrays. Live messages,
rosbag2 messages and rows of a CSV or WFDB file all become readings; :func:`check_reading`
validates each field as a sample (waveform element i at ``t + i * sample_period``) and returns
the reading with every rejected value replaced by NaN, the messages' "not measured".
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from ..measures.catalogue import DERIVED, SIGNALS
from .spec import DEVICES, SIGNAL_DEVICE
from .validate import Validator

WAVEFORM_BATCH = 0.1   # s of waveform samples per assembled reading (at most)
UNIFORM_TOL = 0.01     # relative spacing tolerance for samples to share one reading


@dataclasses.dataclass
class Reading:
    t: float                      # s, header.stamp
    device: str                   # key of spec.DEVICES
    values: dict                  # field -> float (scalar) | np.ndarray (waveform)
    sample_period: float = 0.0    # s, spacing of waveform samples
    source: str = ""              # header.frame_id
    derived: dict = dataclasses.field(default_factory=dict)   # e.g. {'fev1_fvc': 0.62}

    def samples(self):
        """(signal, t, value, field) of every value this reading carries (NaN included)."""
        dev = DEVICES[self.device]
        for field, signal in dev.scalars:
            if field in self.values:
                yield signal, self.t, float(self.values[field]), field
        for field, signal in dev.waveforms:
            arr = np.asarray(self.values.get(field, ()), dtype=float)
            for i, v in enumerate(arr):
                yield signal, self.t + i * self.sample_period, float(v), field

    def has_data(self) -> bool:
        return any(np.any(np.isfinite(np.asarray(v, dtype=float))) for v in self.values.values()) \
            or bool(self.derived)


def check_reading(validator: Validator, reading: Reading, clock: float | None = None,
                  units: dict | None = None) -> Reading:
    """Validate every field of ``reading``; return a copy with rejected values as NaN.

    ``units``: declared unit per field (None: the message's own, canonical units). A waveform
    with a non-finite or negative sample period cannot be placed in time: all of its samples
    are rejected as ``bad_time``. FEV1/FVC is derived when the reading has both.
    """
    dev = DEVICES[reading.device]
    units = units or {}
    out = {}
    for field, signal in dev.scalars:
        if field in reading.values:
            c = validator.check(signal, reading.t, reading.values[field],
                                unit=units.get(field), clock=clock)
            out[field] = float(c.values[0])
    period = float(reading.sample_period)
    for field, signal in dev.waveforms:
        if field not in reading.values:
            continue
        arr = np.asarray(reading.values[field], dtype=float).ravel()
        if arr.size == 0:
            out[field] = arr
            continue
        if arr.size > 1 and not (math.isfinite(period) and period > 0):
            t = np.full(arr.size, np.nan)            # counted as bad_time
        else:
            t = reading.t + np.arange(arr.size) * (period if math.isfinite(period) else 0.0)
        c = validator.check(signal, t, arr, unit=units.get(field), clock=clock)
        out[field] = c.values
    return _with_derived(validator, dataclasses.replace(reading, values=out, derived={}),
                         clock)


def readings_from_columns(columns: list, validator: Validator, source: str = "") -> list:
    """Validate the columns of a file and assemble them into readings in file order.

    ``columns``: :class:`~copd_twin.streams.sources.Column` objects (one signal each, the values
    the reader could parse), each checked as a whole file (a wrong time stamp is rejected, not
    the good samples after it). Scalars of one row and one device make one reading;
    consecutive, evenly spaced waveform samples of one column make readings of up to
    WAVEFORM_BATCH s.
    """
    rows = {}          # (first row, device, waveform field or "") -> Reading
    for col in columns:
        checked = validator.check(col.signal, col.t[col.usable], col.values[col.usable],
                                  unit=col.unit, zero_missing=col.zero_missing, whole_file=True)
        rows_used = col.row[col.usable]
        device, field = SIGNAL_DEVICE[col.signal]
        if SIGNALS[col.signal].waveform:
            for start, t0, period, vals in _waveform_runs(checked, rows_used):
                key = (start, device, field)
                rows[key] = Reading(t0, device, {field: vals}, period, source)
            continue
        for i in np.flatnonzero(checked.ok):
            key = (int(rows_used[i]), device, "")
            r = rows.get(key)
            if r is None:
                r = rows[key] = Reading(float(checked.t[i]), device, {}, 0.0, source)
            r.values[field] = float(checked.values[i])
    return [_with_derived(validator, rows[key]) for key in sorted(rows)]


def _with_derived(validator: Validator, r: Reading, clock: float | None = None) -> Reading:
    """Add the derived signals (FEV1/FVC) whose inputs are both valid in ``r``."""
    for name, (num, den) in DERIVED.items():
        a, b = r.values.get(num, math.nan), r.values.get(den, math.nan)
        if name in validator.signals and math.isfinite(a) and math.isfinite(b):
            c = validator.check(name, r.t, a / b, clock=clock)
            if c.ok[0]:
                r.derived[name] = float(c.values[0])
    return r


def _waveform_runs(checked, rows_used: np.ndarray):
    """(first row, t0, period, values) of runs of accepted, evenly spaced samples."""
    idx = np.flatnonzero(checked.ok)
    t, v = checked.t, checked.values
    i = 0
    while i < idx.size:
        j = i + 1
        period = t[idx[j]] - t[idx[i]] if j < idx.size else 0.0
        while (j < idx.size and t[idx[j]] - t[idx[i]] < WAVEFORM_BATCH
               and abs((t[idx[j]] - t[idx[j - 1]]) - period) <= UNIFORM_TOL * period):
            j += 1
        run = idx[i:j]
        yield int(rows_used[run[0]]), float(t[run[0]]), float(period if run.size > 1 else 0.0), \
            v[run].copy()
        i = j


class RunningMean:
    """Mean of a waveform's accepted samples over the last ``window`` seconds (the mean P_pa of
    a catheter that sends only the pressure waveform), once they cover at least ``coverage``
    of the window (a dropout gives no mean rather than a biased one); at most one value per
    ``every`` seconds of sample time."""

    def __init__(self, window: float, coverage: float = 0.8, every: float = 1.0):
        self.window, self.coverage, self.every = window, coverage, every
        self.samples = collections.deque()          # (t, v), time order
        self.t_emitted = -math.inf

    def add(self, t: np.ndarray, v: np.ndarray) -> tuple:
        """Add samples (later ones than the last only); return (t_last, mean) or None."""
        for ti, vi in zip(np.asarray(t, dtype=float), np.asarray(v, dtype=float)):
            if math.isfinite(ti) and math.isfinite(vi) and \
                    (not self.samples or ti > self.samples[-1][0]):
                self.samples.append((float(ti), float(vi)))
        if not self.samples:
            return None
        t_last = self.samples[-1][0]
        while self.samples[0][0] < t_last - self.window:
            self.samples.popleft()
        if len(self.samples) < 2 or t_last - self.t_emitted < self.every:
            return None
        times = np.fromiter((s[0] for s in self.samples), float, len(self.samples))
        step = float(np.median(np.diff(times)))
        covered = np.sum(np.minimum(np.diff(times), 2.0 * step)) + step
        if covered < self.coverage * self.window - 0.5 * step:
            return None
        self.t_emitted = t_last
        return t_last, float(np.mean([s[1] for s in self.samples]))

