"""Forced manoeuvres cut out of a streamed airflow / volume waveform (``measured/spirometry``).

A pneumotachograph or spirometer streams flow [L/s, + inspiration] and volume [L] (above the
end-expiratory level) all along, quiet breathing included. :class:`ManoeuvreAssembler` keeps
the last ``keep_s`` seconds and recognises a forced expiration by its flow (expiratory faster
than ``forced_flow``, quiet breathing peaks near 0.5 L/s). The manoeuvre is complete when
inspiration resumes after it (``RESUME_VOLUME`` above the lowest volume: noise-proof, unlike a
flow threshold), when the device reports its result (a message with FEV1 or FVC), or when the
stream has been silent for ``gap_s`` of data time (:meth:`flush`). It becomes
:class:`~copd_twin.fit.patient_data.SpirometryData` from the largest volume (TLC, from a 50 ms running
mean: the raw maximum sits about two noise sd high) on, exhaled volume = that level minus the
volume (a flow-only stream is integrated, trapezoid):

- with measured flow, a flow-volume curve (expiratory flow against exhaled volume): the fit then
  uses its descending limb and the FVC plateau, which do not depend on where time zero is (the
  volume-time fit is very sensitive to it: 10 ms move alpha by ~7 %);
- with volume only, a volume-time curve from the largest volume (the twin's manoeuvre starts
  its forced phase at TLC): within one sample of the true start at 100 Hz.

Waveform samples must come in time order (the stream validation has dropped the others);
a sample at or before the last one is ignored.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .patient_data import DataError, SpirometryData

FORCED_FLOW = 2.0        # L/s expiratory: a forced expiration (quiet breathing ~0.5 L/s)
RESUME_VOLUME = 0.15     # L inspired after the forced expiration: the manoeuvre is over
SLOPE_S = 0.1            # s over which a volume-only stream's slope is taken
SMOOTH_S = 0.05          # s running mean for the TLC level
MIN_EXPIRATION = 1.0     # s of forced expiration needed (SpirometryData: FEV1 needs 1 s)


class Cut(NamedTuple):
    """One forced manoeuvre found in the stream: data time of its start (TLC) and end."""
    t_start: float
    t_end: float
    data: SpirometryData


class ManoeuvreAssembler:
    def __init__(self, keep_s: float = 60.0, gap_s: float = 2.0,
                 forced_flow: float = FORCED_FLOW, source: str = "measured/spirometry"):
        self.keep_s, self.gap_s, self.forced_flow = keep_s, gap_s, forced_flow
        self.source = source
        self.t = []              # sample times [s]
        self.flow = []           # L/s (NaN where the message had no flow)
        self.volume = []         # L (NaN where the message had no volume)
        self.t_forced = None     # time of the first forced-expiratory sample of a manoeuvre
        self.v_min = math.nan    # smallest volume since then
        self.rejected = []       # (time, reason) of recognised manoeuvres that could not be used

    def add(self, t0: float, period: float, flow, volume, result: bool = False) -> list:
        """A reading's waveforms (from ``t0`` every ``period`` s) and whether it carries the
        device's FEV1/FVC; returns the manoeuvres completed by it (:class:`Cut`)."""
        flow = np.asarray(flow if flow is not None else (), dtype=float).ravel()
        volume = np.asarray(volume if volume is not None else (), dtype=float).ravel()
        n = max(flow.size, volume.size)
        done = []
        if n and math.isfinite(t0) and (n == 1 or (math.isfinite(period) and period > 0)):
            flow = flow if flow.size == n else np.full(n, np.nan)
            volume = volume if volume.size == n else np.full(n, np.nan)
            for i in range(n):
                t = t0 + i * (period if n > 1 else 0.0)
                if self.t and t <= self.t[-1]:
                    continue
                done += self._sample(t, flow[i], volume[i])
        if result and self.t_forced is not None:
            done += self._complete()
        self._trim()
        return done

    def add_reading(self, r) -> list:
        """A spirometry :class:`~copd_twin.streams.readings.Reading`: its flow / volume, and a
        device result (FEV1 or FVC) that ends the manoeuvre; the manoeuvres completed by it."""
        result = any(math.isfinite(float(r.values.get(f, math.nan))) for f in ("fev1", "fvc"))
        return self.add(r.t, r.sample_period, r.values.get("flow"), r.values.get("volume"),
                        result=result)

    def flush(self, now: float) -> list:
        """Complete a manoeuvre the stream went silent in (``now``: data time)."""
        if self.t_forced is not None and self.t and now - self.t[-1] >= self.gap_s:
            return self._complete()
        return []

    # --- internals ----------------------------------------------------------------------------
    def _sample(self, t, q, v) -> list:
        if not math.isfinite(v) and math.isfinite(q):         # flow only: integrate (trapezoid)
            last = self.volume[-1] if self.volume else 0.0
            q_last = self.flow[-1] if self.flow and math.isfinite(self.flow[-1]) else q
            v = last + 0.5 * (q + q_last) * (t - self.t[-1]) if self.t else 0.0
        self.t.append(t)
        self.flow.append(q)
        self.volume.append(v)
        if not math.isfinite(v):
            return []
        if self.t_forced is None:
            if self._flow(q) < -self.forced_flow:
                self.t_forced, self.v_min = t, v
            return []
        self.v_min = min(self.v_min, v)
        if v - self.v_min >= RESUME_VOLUME:                   # inspiring again: it is over
            return self._complete(drop_last=True)
        return []

    def _flow(self, q) -> float:
        """The flow now: measured, or the volume's slope over the last SLOPE_S (volume-only
        streams; one sample's slope would be all noise)."""
        if math.isfinite(q):
            return q
        k = len(self.t) - 1
        j = k
        while j > 0 and self.t[k] - self.t[j] < SLOPE_S:
            j -= 1
        if j == k or not (math.isfinite(self.volume[j]) and self.t[k] > self.t[j]):
            return math.nan
        return (self.volume[k] - self.volume[j]) / (self.t[k] - self.t[j])

    def _trim(self) -> None:
        if not self.t:
            return
        horizon = self.t[-1] - self.keep_s
        if self.t_forced is not None:
            horizon = min(horizon, self.t_forced - self.keep_s)
        k = 0
        while k < len(self.t) and self.t[k] < horizon:
            k += 1
        if k:
            del self.t[:k], self.flow[:k], self.volume[:k]

    def _complete(self, drop_last: bool = False) -> list:
        end = len(self.t) - (1 if drop_last else 0)
        t = np.asarray(self.t[:end])
        q = np.asarray(self.flow[:end])
        v = np.asarray(self.volume[:end])
        t_forced, self.t_forced = self.t_forced, None
        try:
            return [self._data(t, q, v, t_forced)]
        except DataError as e:
            self.rejected.append((t_forced, str(e)))
            return []

    def _data(self, t, q, v, t_forced) -> Cut:
        ok = np.isfinite(v)
        t, v, q_measured = t[ok], v[ok], q[ok]
        before = t <= t_forced
        if not before.any():
            raise DataError(f"{self.source}: the forced expiration at {t_forced:.2f} s has "
                            f"no inspiration before it in the last {self.keep_s:g} s")
        # the largest volume from a 50 ms running mean: the maximum of the raw samples sits
        # about two noise sd above the true TLC level
        w = max(1, int(round(SMOOTH_S / max(float(np.median(np.diff(t))), 1e-6))))
        vs = np.convolve(v, np.ones(w) / w, mode="same") if t.size > w else v
        i_max = int(np.argmax(np.where(before, vs, -np.inf)))
        v_ref = vs[i_max]
        if t[-1] - t[i_max] < MIN_EXPIRATION:
            raise DataError(f"{self.source}: forced expiration of {t[-1] - t[i_max]:.2f} s "
                            f"(at least {MIN_EXPIRATION:g} s needed)")
        source = f"{self.source} at {t[i_max]:.2f} s"
        if np.isfinite(q_measured[i_max:]).all():
            # flow-volume: independent of where time zero is put (the fit is very sensitive
            # to it: 10 ms move alpha by ~7 %); the descending limb and the FVC plateau
            data = SpirometryData("flow-volume", volume=v_ref - v[i_max:],
                                  flow=-q_measured[i_max:], source=source)
        else:
            data = SpirometryData("volume-time", t=t[i_max:] - t[i_max],
                                  expired=v_ref - v[i_max:], source=source)
        return Cut(float(t[i_max]), float(t[-1]), data)
