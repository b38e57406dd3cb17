"""Analysis of a run: steady-state (TPSS) statistics and spirometry metrics.

Keys name quantity and unit (``heart_rate_bpm``) so they read the same in tables and JSON.
"""

from __future__ import annotations

import numpy as np

from .actuator import BOOST, FORCED
from .loop import ClosedLoop, Trace

TPSS_UNITS = {
    "heart_rate_bpm": "beats/min", "respiratory_rate_per_min": "breaths/min",
    "minute_ventilation_l_min": "L/min", "tidal_volume_l": "L",
    "arterial_pressure_mean_mmhg": "mmHg", "arterial_pressure_min_mmhg": "mmHg",
    "arterial_pressure_max_mmhg": "mmHg", "systemic_flow_mean_ml_s": "ml/s",
    "pulmonary_artery_pressure_mean_mmhg": "mmHg", "arterial_delay_s": "s",
    "pao2_mmhg": "mmHg", "paco2_mmhg": "mmHg", "sao2_percent": "%",
    "alveolar_po2_mmhg": "mmHg", "alveolar_pco2_mmhg": "mmHg",
}


def breath_onsets(trace: Trace) -> np.ndarray:
    """Indices where the phrenic drive starts a burst (R_p rises from 0)."""
    r = trace["signals.r_p"]
    return np.flatnonzero((r[1:] > 0.0) & (r[:-1] <= 0.0)) + 1


def respiratory_rate(trace: Trace) -> float:
    """Breaths per minute from the mean period between burst onsets."""
    on = breath_onsets(trace)
    if on.size < 2:
        return 0.0
    return 60.0 / (np.mean(np.diff(on)) * trace.dt)


def tpss(trace: Trace, last: float = 200.0) -> dict:
    """Time-period steady-state statistics over the last ``last`` seconds of ``trace``."""
    w = trace.window(trace.t[-1] + trace.dt - last)
    span = w.t.size * w.dt
    p_sa = w["process.P_sa"]
    inspired = np.sum(np.clip(w["process.airflow"], 0.0, None)) * w.dt   # L
    rr = respiratory_rate(w)
    ve = inspired / span * 60.0
    return {
        "heart_rate_bpm": float(np.mean(w["actuator.heart_rate"])),
        "respiratory_rate_per_min": float(rr),
        "minute_ventilation_l_min": float(ve),
        "tidal_volume_l": float(ve / rr) if rr > 0 else 0.0,
        "arterial_pressure_mean_mmhg": float(np.mean(p_sa)),
        "arterial_pressure_min_mmhg": float(np.min(p_sa)),
        "arterial_pressure_max_mmhg": float(np.max(p_sa)),
        "systemic_flow_mean_ml_s": float(np.mean(w["process.q_sa"])),
        "pulmonary_artery_pressure_mean_mmhg": float(np.mean(w["process.P_pa"])),
        "arterial_delay_s": float(np.mean(w["signals.arterial_delay"])),
        "pao2_mmhg": float(np.mean(w["process.p_O2_Sa"])),
        "paco2_mmhg": float(np.mean(w["process.p_CO2_Sa"])),
        "sao2_percent": float(np.mean(w["process.SaO2"])),
        "alveolar_po2_mmhg": float(np.mean(w["process.p_O2_al"])),
        "alveolar_pco2_mmhg": float(np.mean(w["process.p_CO2_al"])),
    }


SPIROMETRY_UNITS = {"fvc_l": "L", "fev1_l": "L", "fev1_fvc": "1", "pefr_l_s": "L/s",
                    "tlc_l": "L", "rv_l": "L", "frc_l": "L"}


def simulated_spirometry(params, progress=None) -> dict:
    """:func:`spirometry` of the twin with ``params`` doing the manoeuvre of
    :func:`~copd_twin.model.scenario.spirometry_test` (about 1 s)."""
    from .scenario import spirometry_test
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
    onsets = np.flatnonzero((q[quiet][1:] > 0) & (q[quiet][:-1] <= 0)) + quiet.start + 1
    frc = float(np.mean(v[onsets])) if onsets.size else float(np.min(v[quiet]))
    fvc = tlc - rv
    return {"fvc_l": fvc, "fev1_l": fev1, "fev1_fvc": fev1 / fvc if fvc > 0 else 0.0,
            "pefr_l_s": pefr, "tlc_l": tlc, "rv_l": rv, "frc_l": frc,
            "curve": {"volume_l": (v[i_f] - v[i_f:]).tolist()[::10],
                      "flow_l_s": (-q[i_f:]).tolist()[::10]}}
