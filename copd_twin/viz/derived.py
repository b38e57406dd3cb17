"""Values the viz layer computes from the streamed windows (pure numpy, no rerun, no ROS).

- :class:`BreathDetector`: breath by breath respiratory rate, tidal volume and minute
  ventilation from the lung volume V_A and the airflow (+ into the lungs);
- :class:`FlowVolume`: flow-volume loop (spirogram) points, tidal and forced, and the results
  of the forced manoeuvre (FVC, FEV1, PEFR as :func:`copd_twin.measures.spirometry`);
- :class:`Alerts`: threshold alerts with hysteresis on window means (text for the event log).

Every ``update`` takes one window: start time ``t0`` [s], step ``dt`` [s] and 1-D arrays of its
``n`` samples (sample i at ``t0 + i dt``), and keeps what it needs across windows.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..measures.breaths import onsets_after
from ..model.actuator import BOOST, FORCED, IDLE, RESIDUAL

# Breath detection
Q_EXPIRE = 0.01          # L/s, airflow below -Q_EXPIRE counts as an expiration
MIN_BREATH = 1.0         # s, shortest breath accepted (60 breaths/min)
APNEA_AFTER = 15.0       # s without a breath onset: apnea alert
FEV_TIME = 1.0           # s, FEV1 is the volume expired in the first second of the forced phase
END_OF_TEST = 0.025      # L: expiration has ended when less than this is exhaled in 1 s (ATS)
MAX_STRIP = 20000        # samples kept of the forced expiration (end-of-test check)


class Breath(NamedTuple):
    t: float             # s, onset of the next breath (end of this one)
    period: float        # s
    tidal_volume: float  # L
    rate: float          # 1/min
    minute_ventilation: float  # L/min


class BreathDetector:
    """Breaths from onsets of inspiratory airflow (airflow crossing zero upwards after an
    expiration, at least :data:`MIN_BREATH` after the previous onset)."""

    def __init__(self):
        self.t_onset = None      # time of the current breath's onset
        self.v_onset = 0.0
        self.v_max = -np.inf     # largest V_A since the onset
        self.expired = False     # an expiration seen since the onset
        self.q_last = 0.0
        self.t_last = None       # time of the last sample seen

    def update(self, t0: float, dt: float, v: np.ndarray, q: np.ndarray) -> list:
        """Breaths completed in this window."""
        v = np.asarray(v, dtype=float)
        q = np.asarray(q, dtype=float)
        done, a = [], 0
        for i in onsets_after(self.q_last, q):
            t = t0 + i * dt
            seen = self.expired or bool((q[a:i] < -Q_EXPIRE).any())
            if self.t_onset is not None and (t - self.t_onset < MIN_BREATH - 1e-9 or not seen):
                continue
            if self.t_onset is not None:
                v_max = max(self.v_max, float(v[a:i + 1].max()))
                period = t - self.t_onset
                vt = max(0.0, v_max - self.v_onset)
                rate = 60.0 / period
                done.append(Breath(t, period, vt, rate, vt * rate))
            self.t_onset, self.v_onset, self.v_max, self.expired, a = t, float(v[i]), -np.inf, \
                False, int(i)
        if self.t_onset is not None:
            self.v_max = max(self.v_max, float(v[a:].max()))
            self.expired = self.expired or bool((q[a:] < -Q_EXPIRE).any())
        self.q_last = float(q[-1])
        self.t_last = t0 + (len(q) - 1) * dt
        return done

    def seconds_since_onset(self) -> float:
        """Time from the last breath onset to the last sample (0 before any data)."""
        if self.t_last is None:
            return 0.0
        start = self.t_onset if self.t_onset is not None else 0.0
        return self.t_last - start


class FlowVolume:
    """Flow-volume loop (spirogram) points and the results of the forced manoeuvre.

    A point is ``(-V_A, airflow)`` [L, L/s]: in a 2-D view (y axis pointing down) expiration
    (airflow < 0) is drawn above the volume axis and the lung empties to the right (TLC on the
    left, RV on the right), as on a clinical flow-volume loop; the view's tick labels give V_A.
    Points of windows without a manoeuvre are *tidal*, the others *forced* (deep inspiration,
    forced expiration, residual). FVC, FEV1, PEFR, TLC and RV are those of
    :func:`copd_twin.measures.spirometry`, reported as events when they are known.
    """

    def __init__(self):
        self.phase = IDLE
        self.t, self.v = [], []         # decimated samples since the forced expiration
        self.tlc = None                 # largest V_A of the deep inspiration (set at FORCED)
        self.v_forced = self.t_forced = self.fev1 = self.rv = None
        self.pefr = 0.0
        self.v_boost_max = -np.inf
        self.reported = False
        self.events = []
        self.last = None                # (t_end, last point) of the previous window

    def update(self, t0: float, dt: float, phase, v, q, stride: int = 1):
        """Feed one window; return ``(tidal points | None, forced points | None, events)``,
        points ``(m, 2)`` decimated by ``stride``, events ``[(t, kind, text)]``."""
        v = np.asarray(v, dtype=float)
        q = np.asarray(q, dtype=float)
        phase = np.asarray(phase, dtype=float)
        self.events = []
        manoeuvre = self.phase != IDLE or bool(phase.any())
        if manoeuvre:
            phase = np.broadcast_to(phase, v.shape)
            changes = np.flatnonzero(np.diff(np.concatenate(([self.phase], phase))) != 0)
            start = 0
            for b in list(changes) + [v.size]:
                self._segment(t0, dt, self.phase, v, q, start, b, stride)
                if b < v.size:
                    self._transition(t0 + b * dt, self.phase, float(phase[b]), v[b])
                    self.phase = float(phase[b])
                start = b
        points = np.column_stack((-v[::stride], q[::stride]))
        if self.last is not None and abs(self.last[0] - t0) < 0.5 * dt:
            points = np.vstack((self.last[1], points))      # join the previous window's strip
        self.last = (t0 + v.size * dt, points[-1:])
        return (None, points, self.events) if manoeuvre else (points, None, self.events)

    def _segment(self, t0, dt, ph, v, q, a, b, stride):
        if b <= a or ph == IDLE:
            return
        seg_v, seg_q = v[a:b], q[a:b]
        if ph == BOOST:
            self.v_boost_max = max(self.v_boost_max, float(seg_v.max()))
        if ph < FORCED or self.t_forced is None:
            return
        t = t0 + np.arange(a, b) * dt
        self.t.extend(t[::stride].tolist())
        self.v.extend(seg_v[::stride].tolist())
        self.pefr = max(self.pefr, float(np.max(-seg_q)))
        self.rv = float(seg_v[-1])
        if self.fev1 is None and t[-1] >= self.t_forced + FEV_TIME - 1e-9:
            j = int(np.searchsorted(t, self.t_forced + FEV_TIME - 1e-9))
            self.fev1 = self.v_forced - float(seg_v[j])
            self.events.append((float(t[j]), "scenario", f"spirometry: FEV1 {self.fev1:.2f} L, "
                                                         f"PEFR {self.pefr:.2f} L/s"))
        if self.fev1 is not None and not self.reported:
            tt = np.asarray(self.t)
            j = int(np.searchsorted(tt, tt[-1] - FEV_TIME - 1e-9))
            if tt[-1] - tt[j] >= FEV_TIME - 0.05 and self.v[j] - self.v[-1] < END_OF_TEST:
                self.reported = True
                self.events.append((float(tt[-1]), "scenario", self.result_text()))
            if len(self.t) > MAX_STRIP:
                del self.t[:-MAX_STRIP // 2], self.v[:-MAX_STRIP // 2]

    def _transition(self, t, old, new, v_now):
        names = {IDLE: "idle", BOOST: "deep inspiration", FORCED: "forced expiration",
                 RESIDUAL: "residual"}
        self.events.append((t, "scenario", f"spirometry: {names.get(old, old)} -> "
                                           f"{names.get(new, new)}"))
        if new == FORCED:
            self.tlc = max(self.v_boost_max, float(v_now))
            self.v_forced, self.t_forced = float(v_now), t

    def result_text(self) -> str:
        fvc = self.tlc - self.rv
        fev1 = self.fev1 if self.fev1 is not None else float("nan")
        ratio = fev1 / fvc if fvc > 0 else float("nan")
        return (f"spirometry result: FVC {fvc:.2f} L, FEV1 {fev1:.2f} L, FEV1/FVC {ratio:.2f}, "
                f"PEFR {self.pefr:.2f} L/s, TLC {self.tlc:.2f} L, RV {self.rv:.2f} L "
                f"(end of test: < {END_OF_TEST * 1e3:.0f} ml exhaled in {FEV_TIME:g} s)")


class Rule(NamedTuple):
    name: str
    source: str          # entity source the series is in
    series: str
    above: bool          # alert when the window mean is above (True) or below (False) `on`
    on: float
    off: float           # clears when back past `off` (hysteresis)
    unit: str
    text: str


RULES = (
    Rule("hypoxaemia", "process", "SaO2", False, 90.0, 92.0, "%", "SaO2"),
    Rule("hypercapnia", "process", "p_CO2_Sa", True, 50.0, 48.0, "mmHg", "arterial pCO2"),
    Rule("hypocapnia", "process", "p_CO2_Sa", False, 30.0, 32.0, "mmHg", "arterial pCO2"),
    Rule("tachycardia", "drive", "heart_rate", True, 120.0, 115.0, "1/min", "heart rate"),
    Rule("bradycardia", "drive", "heart_rate", False, 45.0, 48.0, "1/min", "heart rate"),
    Rule("tachypnoea", "breath", "respiratory_rate", True, 30.0, 28.0, "1/min",
         "respiratory rate"),
)


class Alerts:
    """Raise / clear :data:`RULES` on window means; apnea from the breath detector."""

    def __init__(self, rules=RULES):
        self.rules = rules
        self.active = set()

    def check(self, t: float, source: str, means: dict) -> list:
        """``[(t, level, text)]`` for the rules of ``source`` whose state changed."""
        out = []
        for r in self.rules:
            if r.source != source or r.series not in means:
                continue
            x = means[r.series]
            if not np.isfinite(x):
                continue
            raised = r.name in self.active
            if not raised and (x > r.on if r.above else x < r.on):
                self.active.add(r.name)
                out.append((t, "WARN", f"{r.name}: {r.text} {x:.1f} {r.unit} "
                                       f"{'>' if r.above else '<'} {r.on:g} {r.unit}"))
            elif raised and (x < r.off if r.above else x > r.off):
                self.active.discard(r.name)
                out.append((t, "INFO", f"{r.name} cleared: {r.text} {x:.1f} {r.unit}"))
        return out

    def check_apnea(self, t: float, seconds_without_breath: float) -> list:
        raised = "apnea" in self.active
        if not raised and seconds_without_breath > APNEA_AFTER:
            self.active.add("apnea")
            return [(t, "WARN", f"apnea: no breath for {seconds_without_breath:.0f} s")]
        if raised and seconds_without_breath < APNEA_AFTER:
            self.active.discard("apnea")
            return [(t, "INFO", "apnea cleared: breathing again")]
        return []
