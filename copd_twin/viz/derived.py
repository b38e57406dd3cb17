"""Values the viz layer computes from the streamed windows (pure numpy, no rerun, no ROS).

- :class:`BreathDetector`: breath by breath respiratory rate, tidal volume and minute
  ventilation from the lung volume V_A and the airflow (+ into the lungs);
- :class:`FlowVolume`: flow-volume loop (spirogram) points, tidal and forced, and the results
  of the forced manoeuvre (:class:`copd_twin.measures.spirometry.ForcedManoeuvre`);

Every ``update`` takes one window: start time ``t0`` [s], step ``dt`` [s] and 1-D arrays of its
``n`` samples (sample i at ``t0 + i dt``), and keeps what it needs across windows.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..measures.breaths import onsets_after
from ..measures.spirometry import END_OF_TEST, FEV_TIME, ForcedManoeuvre
from ..model.actuator import BOOST, FORCED, IDLE, RESIDUAL

# Breath detection
Q_EXPIRE = 0.01          # L/s, airflow below -Q_EXPIRE counts as an expiration
MIN_BREATH = 1.0         # s, shortest breath accepted (60 breaths/min)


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
        return done


class FlowVolume:
    """Flow-volume loop (spirogram) points and the results of the forced manoeuvre.

    A point is ``(-V_A, airflow)`` [L, L/s]: in a 2-D view (y axis pointing down) expiration
    (airflow < 0) is drawn above the volume axis and the lung empties to the right (TLC on the
    left, RV on the right), as on a clinical flow-volume loop; the view's tick labels give V_A.
    Points of windows without a manoeuvre are *tidal*, the others *forced* (deep inspiration,
    forced expiration, residual). The metrics are those of
    :class:`copd_twin.measures.spirometry.ForcedManoeuvre`, reported as events when known.
    """

    def __init__(self):
        self.manoeuvre = ForcedManoeuvre()
        self.events = []
        self.last = None                # (t_end, last point) of the previous window

    def update(self, t0: float, dt: float, phase, v, q, stride: int = 1):
        """Feed one window; return ``(tidal points | None, forced points | None, events)``,
        points ``(m, 2)`` decimated by ``stride``, events ``[(t, kind, text)]``."""
        v = np.asarray(v, dtype=float)
        q = np.asarray(q, dtype=float)
        manoeuvre = self.manoeuvre.phase != IDLE or bool(np.asarray(phase).any())
        self.events = [e for e in map(self._text, self.manoeuvre.update(t0, dt, phase, v, q))
                       if e is not None]
        points = np.column_stack((-v[::stride], q[::stride]))
        if self.last is not None and abs(self.last[0] - t0) < 0.5 * dt:
            points = np.vstack((self.last[1], points))      # join the previous window's strip
        self.last = (t0 + v.size * dt, points[-1:])
        return (None, points, self.events) if manoeuvre else (points, None, self.events)

    def _text(self, event):
        t, kind = event[0], event[1]
        m = self.manoeuvre
        if kind == "phase":
            return (t, "scenario", f"spirometry: {PHASE_NAMES.get(event[2], event[2])} -> "
                                   f"{PHASE_NAMES.get(event[3], event[3])}")
        if kind == "fev1":
            return (t, "scenario", f"spirometry: FEV1 {m.fev1:.2f} L, PEFR {m.pefr:.2f} L/s")
        if kind == "end_of_test":
            return (t, "scenario", self.result_text())
        return None

    def result_text(self) -> str:
        r = self.manoeuvre.metrics()
        return (f"spirometry result: FVC {r['fvc_l']:.2f} L, FEV1 {r['fev1_l']:.2f} L, "
                f"FEV1/FVC {r['fev1_fvc']:.2f}, PEFR {r['pefr_l_s']:.2f} L/s, "
                f"TLC {r['tlc_l']:.2f} L, RV {r['rv_l']:.2f} L "
                f"(end of test: < {END_OF_TEST * 1e3:.0f} ml exhaled in {FEV_TIME:g} s)")


PHASE_NAMES = {IDLE: "idle", BOOST: "deep inspiration", FORCED: "forced expiration",
               RESIDUAL: "residual"}
