"""The forced-manoeuvre metrics of a run (the spirometry test of the paper): FVC, FEV1,
FEV1/FVC, PEFR, TLC, RV and FRC, and the flow-volume curve.

Keys name quantity and unit (``fev1_l``) so they read the same in tables and JSON.
"""

from __future__ import annotations

import numpy as np

from ..model.actuator import BOOST, FORCED
from ..model.loop import ClosedLoop, Trace
from .breaths import onsets

SPIROMETRY_UNITS = {"fvc_l": "L", "fev1_l": "L", "fev1_fvc": "1", "pefr_l_s": "L/s",
                    "tlc_l": "L", "rv_l": "L", "frc_l": "L"}


def simulated_spirometry(params, progress=None) -> dict:
    """:func:`spirometry` of the twin with ``params`` doing the manoeuvre of
    :func:`~copd_twin.model.scenario.spirometry_test` (about 1 s)."""
    from ..model.scenario import spirometry_test
    return spirometry(ClosedLoop(params, spirometry_test()).run(progress=progress))


def spirometry(trace: Trace) -> dict:
    """FVC, FEV1, FEV1/FVC, PEFR, TLC, RV, FRC of a run with the forced manoeuvre.

    TLC is the largest alveolar volume of the deep inspiration, RV the volume left at the end
    of the forced expiration, FVC = TLC - RV, FEV1 the volume expired in the first second of
    the forced expiration, PEFR its peak expiratory flow, FRC the mean end-expiratory volume of
    the quiet breaths before the manoeuvre. Also returns the flow-volume curve.
    """
    phase = trace["actuator.spirometry_phase"]
    v = trace["process.V_A"]
    q = trace["process.airflow"]
    boost = np.flatnonzero(phase == BOOST)
    forced = np.flatnonzero(phase >= FORCED)
    if boost.size == 0 or forced.size == 0:
        raise ValueError("the trace holds no complete spirometry manoeuvre")
    i_b, i_f = boost[0], forced[0]
    tlc = float(np.max(v[i_b:i_f + 1]))
    rv = float(v[-1])
    n1 = int(round(1.0 / trace.dt))
    fev1 = float(v[i_f] - v[min(i_f + n1, v.size - 1)])
    pefr = float(np.max(-q[i_f:]))
    quiet = slice(max(0, i_b - int(round(30.0 / trace.dt))), i_b)
    starts = onsets(q[quiet]) + quiet.start          # quiet breaths before the manoeuvre
    frc = float(np.mean(v[starts])) if starts.size else float(np.min(v[quiet]))
    fvc = tlc - rv
    return {"fvc_l": fvc, "fev1_l": fev1, "fev1_fvc": fev1 / fvc if fvc > 0 else 0.0,
            "pefr_l_s": pefr, "tlc_l": tlc, "rv_l": rv, "frc_l": frc,
            "curve": {"volume_l": (v[i_f] - v[i_f:]).tolist()[::10],
                      "flow_l_s": (-q[i_f:]).tolist()[::10]}}
