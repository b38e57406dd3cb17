"""Values the viz layer computes from the streamed windows (pure numpy, no rerun, no ROS).

- :class:`BreathTrend`: breath by breath respiratory rate, tidal volume and minute
  ventilation (:mod:`copd_twin.measures.vitals` over one breath);
- :class:`FlowVolume`: flow-volume loop (spirogram) points, tidal and forced, and the results
  of the forced manoeuvre (:class:`copd_twin.measures.spirometry.ForcedManoeuvre`);

Every ``update`` takes one window: start time ``t0`` [s], step ``dt`` [s] and 1-D arrays of its
``n`` samples (sample i at ``t0 + i dt``), and keeps what it needs across windows.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..measures.spirometry import END_OF_TEST, FEV_TIME, ForcedManoeuvre
from ..measures.vitals import BreathLog
from ..model.actuator import BOOST, FORCED, IDLE, RESIDUAL

class Breath(NamedTuple):
    t: float             # s, onset of the next breath (end of this one)
    period: float        # s
    tidal_volume: float  # L
    rate: float          # 1/min
    minute_ventilation: float  # L/min


class BreathTrend:
    """The twin's breath-by-breath rate, tidal volume and minute ventilation: the signals of
    :mod:`copd_twin.measures.vitals` over one breath, from the process windows."""

    def __init__(self):
        self.log = BreathLog()

    def update(self, t0: float, dt: float, v, q, pco2=None) -> list:
        """Breaths completed in this window (V_A [L], airflow [L/s], p_CO2,al [mmHg])."""
        new = self.log.add(t0, dt, q, pco2, v)
        b = self.log.last_breaths(new)
        return [Breath(float(t), 60.0 / rate, float(vt), float(rate), float(ve))
                for t, rate, vt, ve in zip(b["t"], b.get("respiratory_rate", ()),
                                           b.get("tidal_volume", ()),
                                           b.get("minute_ventilation", ()))
                if np.isfinite(rate)]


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
