"""The twin beside the patient: validated measurements, the twin's predictions, residuals, alerts.

:class:`Observer` is the whole logic of the observer node without ROS: feed it the twin's
monitor windows (:meth:`on_window`), measurement readings (:meth:`on_reading`), clock ticks
(:meth:`on_tick`) and wall-clock flushes (:meth:`flush`); each returns the :class:`Obs`
(observations) and :class:`~copd_twin.streams.alerts.AlertEvent` to publish. Every value of a
reading is validated first (:func:`~copd_twin.streams.readings.check_reading`); only accepted
values are compared, alerted on and counted as fresh.

Matching: a measurement at time t is compared with the twin's sample at t. When the twin has
not computed t yet (in realtime mode the process computes window k once the clock reaches t_k,
so a measurement just after t_k can arrive first), the comparison can wait for that window, at
most ``observer.max_wait`` wall seconds (default 0: no wait); then it is made with the twin's
latest sample and marked HELD. Alerts on the measured value never wait. With a max_wait longer
than the twin's delay, every residual is exact and a recorded session replays to the same
observations.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..measures.catalogue import SIGNALS, WAVEFORM_MEANS, with_overrides
from ..model.params import Blood
from .alerts import AlertEngine, load_config
from .predict import PREDICTABLE, TwinPredictor
from .readings import Reading, RunningMean, check_reading
from .spec import DEVICES
from .validate import Validator

MEASURED, HELD, PREDICTION = 0, 1, 2      # Observation.msg status


@dataclasses.dataclass
class Obs:
    signal: str
    unit: str
    status: int
    t: float              # s, time of the measurement (or of the prediction)
    measured: float
    predicted: float
    residual: float
    t_pred: float         # s, time of the twin sample the prediction is from
    source: str = ""


class Observer:
    """``spirometry``: the twin's own (:func:`~copd_twin.measures.spirometry.simulated_spirometry`)
    for the FEV1, FVC and FEV1/FVC predictions (NaN without it)."""

    def __init__(self, config: dict | None = None, blood: Blood | None = None,
                 spirometry: dict | None = None):
        self.config = config if config is not None else load_config()
        obs = self.config.get("observer", {})
        self.validator = Validator(with_overrides(self.config.get("zero_means_missing")))
        window = float(obs.get("p_pa_mean_window", 5.0))
        self.predictor = TwinPredictor(blood, horizon=float(obs.get("horizon", 60.0)),
                                       p_pa_mean_window=window, spirometry=spirometry)
        # the measured mean over the same window as the predicted one; checked by a validator
        # of its own: the counts (diagnostics) account for the samples that arrived, and a mean
        # derived from them did not arrive
        self.means = {w: RunningMean(window) for w in WAVEFORM_MEANS}
        self.derived_validator = Validator(self.validator.signals)
        self.alerts = AlertEngine(self.config.get("rules", []), self.config.get("streams"))
        self.publish_predictions = bool(obs.get("publish_predictions", True))
        self.max_wait = float(obs.get("max_wait", 0.0))
        self.apnea_after = float(obs.get("apnea_after", 15.0))
        self.last_valid = {}          # signal -> time of its last valid sample
        self.pending = []             # (signal, t, value, source, wall time of arrival)

    # --- inputs ---------------------------------------------------------------------------
    def on_window(self, block: str, t0: float, dt: float, names, data) -> tuple:
        """A monitor window of the twin; returns (observations, alerts) of its predictions."""
        if not self.predictor.add_window(block, t0, dt, names, data):
            return [], []
        obs, alerts = self._resolve(), []
        if block != "process":
            return obs, alerts
        t = self.predictor.latest
        if self.apnea_after > 0:
            alerts += self.alerts.on_apnea(t, self.predictor.breaths.seconds_since_onset(t),
                                           self.apnea_after)
        if not self.publish_predictions:
            return obs, alerts
        for signal in PREDICTABLE:
            v, tp = self.predictor.predict(signal, t)
            if not math.isfinite(v):
                continue
            obs.append(Obs(signal, SIGNALS[signal].unit, PREDICTION, tp, math.nan, float(v),
                           math.nan, tp))
            alerts += self.alerts.on_sample(signal, tp, float(v), source="predicted")
        return obs, alerts

    def on_reading(self, reading: Reading, clock: float | None = None,
                   wall: float | None = None) -> tuple:
        """A measurement reading at wall time ``wall``; returns (observations, alerts).

        One observation per accepted scalar value, one per waveform field (its last accepted
        sample) and one per derived signal (FEV1/FVC) -- now, or once the twin reaches its time
        (:meth:`on_window`, :meth:`flush`).
        """
        wall = time.monotonic() if wall is None else wall
        checked = check_reading(self.validator, reading, clock)
        dev = DEVICES[reading.device]
        obs, alerts = [], []
        samples = []
        for field, signal in dev.scalars:
            v = checked.values.get(field, math.nan)
            if math.isfinite(v):
                samples.append((signal, reading.t, v))
        # a lone sample may come with no usable period (validation accepts it at t)
        period = reading.sample_period if math.isfinite(reading.sample_period) else 0.0
        for field, signal in dev.waveforms:
            arr = np.asarray(checked.values.get(field, ()), dtype=float)
            ok = np.flatnonzero(np.isfinite(arr))
            if ok.size:
                times = reading.t + ok * period
                samples.append((signal, float(times[-1]), float(arr[ok[-1]])))
                samples += self._waveform_mean(signal, times, arr[ok], samples, clock)
        samples += [(name, reading.t, v) for name, v in checked.derived.items()]
        for signal, t, v in samples:
            self.last_valid[signal] = max(t, self.last_valid.get(signal, -math.inf))
            alerts += self.alerts.on_valid(signal, t)
            alerts += self.alerts.on_sample(signal, t, v)
            if signal not in PREDICTABLE or self.predictor.reaches(signal, t):
                obs.append(self._observe(signal, t, v, reading.source, MEASURED))
            else:
                self.pending.append((signal, t, v, reading.source, wall))
        return obs + self.flush(wall), alerts

    def _waveform_mean(self, signal, times, values, samples, clock) -> list:
        """The mean signal (P_pa mean) from the waveform, unless the reading has one."""
        mean_signal = WAVEFORM_MEANS.get(signal)
        if mean_signal is None or any(s[0] == mean_signal for s in samples):
            return []
        got = self.means[signal].add(times, values)
        if got is None:
            return []
        c = self.derived_validator.check(mean_signal, got[0], got[1], clock=clock)
        return [(mean_signal, got[0], float(c.values[0]))] if c.ok[0] else []

    def _observe(self, signal: str, t: float, v: float, source: str, status: int) -> Obs:
        pred, tp = self.predictor.predict(signal, t)
        return Obs(signal, SIGNALS[signal].unit, status, t, v, float(pred), v - float(pred),
                   float(tp), source)

    def _resolve(self) -> list:
        """Observations of the pending measurements the twin has now reached."""
        if not self.pending:
            return []
        out, keep = [], []
        for p in self.pending:
            if self.predictor.reaches(p[0], p[1]):
                out.append(self._observe(*p[:4], MEASURED))
            else:
                keep.append(p)
        self.pending = keep
        return out

    def flush(self, wall: float | None = None) -> list:
        """HELD observations of measurements that waited ``max_wait`` for the twin."""
        if not self.pending:
            return []
        wall = time.monotonic() if wall is None else wall
        out = [self._observe(*p[:4], HELD) for p in self.pending if wall - p[4] >= self.max_wait]
        self.pending = [p for p in self.pending if wall - p[4] < self.max_wait]
        return out

    def on_tick(self, now: float) -> list:
        """Stale / missing stream checks at clock time ``now``; returns alerts."""
        return self.alerts.on_tick(now, self.last_valid, self.validator.stale_after)

    # --- outputs --------------------------------------------------------------------------
    @property
    def counts(self):
        return self.validator.counts
