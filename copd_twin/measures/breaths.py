"""Breaths: where they begin, and the rate they come at.

A breath begins where a signal rises through zero: the airflow q (L/s, inspiration positive)
at the mouth, or the phrenic drive R_p at the start of its burst. Every onset in the package is
found here: the TPSS rate, the spirometry FRC, the fit's vital signs, the studies' per-breath
course, the observer's prediction and the viewer's per-breath trends.
"""
from __future__ import annotations

import numpy as np


def onsets(x: np.ndarray) -> np.ndarray:
    """Indices i with x[i-1] <= 0 < x[i] (``x``: airflow [L/s] or phrenic drive R_p)."""
    x = np.asarray(x)
    return np.flatnonzero((x[1:] > 0.0) & (x[:-1] <= 0.0)) + 1


def onsets_after(last: float, x: np.ndarray) -> np.ndarray:
    """:func:`onsets` of a window ``x`` that continues a stream whose previous sample was
    ``last``: indices into ``x``, an onset at its first sample included."""
    return onsets(np.concatenate(([last], np.asarray(x, dtype=float)))) - 1


def mean_rate(onset_index: np.ndarray, dt: float) -> float:
    """Breaths/min from the mean period between onsets (sample indices, step dt [s]); 0 with
    fewer than two onsets."""
    if len(onset_index) < 2:
        return 0.0
    return 60.0 / (float(np.mean(np.diff(onset_index))) * dt)
