"""Observation operator: the twin's vital signs as a bedside monitor reports them.

One function maps a run (:class:`~copd_twin.model.loop.Trace`) to sampled streams, so the
synthetic recordings and the fit's model side are the same measurement by construction:

==================  =========================================================================
spo2 [%]            arterial O2 saturation SaO2 (after the transport delay), mean over the sample
etco2 [mmHg]        end-tidal CO2: alveolar pCO2 at the end of the last completed expiration
respiratory_rate    60 / duration of the last completed breath (onset to onset) [1/min]
heart_rate          heart rate in effect, mean over the sample [1/min]
p_pa [mmHg]         mean pulmonary artery pressure over the sample (catheter mPAP)
pao2, paco2         arterial gases after the delay, mean over the sample [mmHg]
minute_ventilation  inspired volume of the last breath x 60 / its duration [L/min]
==================  =========================================================================

Breath-held values (etco2, respiratory_rate, minute_ventilation) before the first completed
breath of the trace take the first breath's value.
"""

from __future__ import annotations

import numpy as np

from ..measures.breaths import onsets
from ..model.loop import Trace

SIGNALS = ("spo2", "etco2", "respiratory_rate", "heart_rate", "p_pa", "pao2", "paco2",
           "minute_ventilation")


def _bin_means(x: np.ndarray, per: int) -> np.ndarray:
    n = x.size // per
    return x[:n * per].reshape(n, per).mean(axis=1)


def _breath_held(trace: Trace, per: int, n_bins: int) -> dict:
    """Per-breath values held until the next onset, sampled at the end of each bin."""
    q = trace["process.airflow"]
    starts = onsets(q)
    ends = (np.arange(n_bins) + 1) * per - 1
    if starts.size < 2:
        nan = np.full(n_bins, np.nan)
        return {"etco2": nan, "respiratory_rate": nan, "minute_ventilation": nan}
    pco2 = trace["process.p_CO2_al"]
    dt = trace.dt
    period = np.diff(starts) * dt                                   # breath k: starts[k]..[k+1]
    insp = np.clip(q, 0.0, None)
    cum = np.concatenate([[0.0], np.cumsum(insp) * dt])
    vol = cum[starts[1:]] - cum[starts[:-1]]
    etco2 = pco2[starts[1:] - 1]                                    # end of breath k's expiration
    k = np.searchsorted(starts[1:], ends, side="right") - 1         # last completed breath
    k = np.clip(k, 0, None)
    return {"etco2": etco2[k], "respiratory_rate": 60.0 / period[k],
            "minute_ventilation": vol[k] * 60.0 / period[k]}


def observe(trace: Trace, rate: float = 1.0, signals=SIGNALS) -> tuple[np.ndarray, dict]:
    """Sample times [s] (end of each sample interval) and {signal: values} at ``rate`` Hz."""
    per = max(1, int(round(1.0 / (rate * trace.dt))))
    n_bins = trace.t.size // per
    t = trace.t[0] + (np.arange(n_bins) + 1) * per * trace.dt
    means = {"spo2": "process.SaO2", "heart_rate": "actuator.heart_rate", "p_pa": "process.P_pa",
             "pao2": "process.p_O2_Sa", "paco2": "process.p_CO2_Sa"}
    out = {}
    held = None
    for s in signals:
        if s in means:
            out[s] = _bin_means(trace[means[s]], per)
        elif s in ("etco2", "respiratory_rate", "minute_ventilation"):
            if held is None:
                held = _breath_held(trace, per, n_bins)
            out[s] = held[s]
        else:
            raise ValueError(f"unknown vital sign {s!r} (known: {', '.join(SIGNALS)})")
    return t, out


# The series observe() reads, per block.
NEEDED = {"process": ("airflow", "p_CO2_al", "SaO2", "P_pa", "p_O2_Sa", "p_CO2_Sa"),
          "actuator": ("heart_rate",)}


def record(loop, duration: float) -> Trace:
    """Run ``loop`` for ``duration`` s recording only what :func:`observe` needs.

    A full Trace of a 600 s run holds ~50 series x 600 000 samples (~250 MB); this keeps 7.
    """
    n = loop.n
    dt = loop.params.numerics.dt
    n_windows = int(round(duration / (n * dt)))
    rows = {b: [loop.blocks[b].monitor_names.index(name) for name in names]
            for b, names in NEEDED.items()}
    buf = {b: np.empty((len(names), n_windows * n)) for b, names in NEEDED.items()}
    t0 = loop.t
    for w in range(n_windows):
        mon = loop.step()["monitors"]
        cols = slice(w * n, (w + 1) * n)
        for b, idx in rows.items():
            buf[b][:, cols] = mon[b][idx]
    series = {b: dict(zip(names, buf[b])) for b, names in NEEDED.items()}
    t = t0 + np.arange(n_windows * n) * dt
    return Trace(dt, t, series, {})
