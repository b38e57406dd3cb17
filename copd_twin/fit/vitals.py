"""The twin's run recorded for its vital signs (:mod:`copd_twin.measures.vitals` defines them).
"""

from __future__ import annotations

import numpy as np

from ..measures.vitals import SERIES
from ..model.loop import Trace


def record(loop, duration: float) -> Trace:
    """Run ``loop`` for ``duration`` s recording only what
    :func:`copd_twin.measures.vitals.observe` needs.

    A full Trace of a 600 s run holds ~50 series x 600 000 samples (~250 MB); this keeps 7.
    """
    n = loop.n
    dt = loop.params.numerics.dt
    n_windows = int(round(duration / (n * dt)))
    rows = {b: [loop.blocks[b].monitor_names.index(name) for name in names]
            for b, names in SERIES.items()}
    buf = {b: np.empty((len(names), n_windows * n)) for b, names in SERIES.items()}
    t0 = loop.t
    for w in range(n_windows):
        mon = loop.step()["monitors"]
        cols = slice(w * n, (w + 1) * n)
        for b, idx in rows.items():
            buf[b][:, cols] = mon[b][idx]
    series = {b: dict(zip(names, buf[b])) for b, names in SERIES.items()}
    t = t0 + np.arange(n_windows * n) * dt
    return Trace(dt, t, series, {})


def joined(traces) -> Trace:
    """Traces :func:`record` made back to back (the loop carried on between them) as one, so
    the breath-by-breath signals carry across (a new trace would start without breaths)."""
    traces = list(traces)
    series = {b: {name: np.concatenate([tr.series[b][name] for tr in traces])
                  for name in traces[0].series[b]} for b in traces[0].series}
    return Trace(traces[0].dt, np.concatenate([tr.t for tr in traces]), series, {})
