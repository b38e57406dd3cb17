"""The paper's numbers and tolerances (../shared/PAPER_TARGETS.md) and the check of a result.

``comparisons(summaries)`` turns the studies' summaries into rows: quantity, paper value,
tolerance, ours, and a status ``match`` (within tolerance), ``miss``, or ``info`` (a figure
shown for reference that PAPER_TARGETS does not give a tolerance for).
"""

from __future__ import annotations

import math


def _row(group, quantity, paper, tol_text, ours, lo=None, hi=None, unit="", note=""):
    if isinstance(ours, bool):
        status = "match" if ours else "miss"
    elif ours is None or (isinstance(ours, float) and math.isnan(ours)):
        status = "miss"
    elif lo is None and hi is None:
        status = "info"
    else:
        status = "match" if (lo is None or ours >= lo) and (hi is None or ours <= hi) else "miss"
    return {"group": group, "quantity": quantity, "paper": paper, "tolerance": tol_text,
            "ours": ours, "unit": unit, "status": status, "note": note}


def _pm(group, quantity, paper, tol, ours, unit="", note=""):
    return _row(group, quantity, paper, f"±{tol:g}", ours, paper - tol, paper + tol, unit, note)


def _rng(group, quantity, paper, lo, hi, ours, unit="", note=""):
    return _row(group, quantity, paper, f"{lo:g} to {hi:g}", ours, lo, hi, unit, note)


def comparisons(summaries: dict) -> list:
    rows = []
    tp = summaries.get("tpss")
    if tp:
        h = next(r for r in tp["rows"] if r["preset"] == "healthy")
        g = f"healthy at rest (TPSS, last {tp['protocol']['tpss_last']:g} s of " \
            f"{tp['protocol']['tpss_duration']:g} s)"
        rows += [
            _pm(g, "heart rate", 64.0, 3.0, h["heart_rate_bpm"], "beats/min"),
            _pm(g, "respiratory rate", 11.7, 0.8, h["respiratory_rate_per_min"], "breaths/min"),
            _rng(g, "systemic arterial pressure, min", "about 70", 65, 75,
                 h["arterial_pressure_min_mmhg"], "mmHg"),
            _rng(g, "systemic arterial pressure, max", "about 95", 90, 100,
                 h["arterial_pressure_max_mmhg"], "mmHg"),
            _pm(g, "mean systemic arterial flow", 69.0, 5.0, h["systemic_flow_mean_ml_s"], "ml/s"),
            _rng(g, "arterial transport delay", "about 16", 12, 22, h["arterial_delay_s"], "s"),
            _pm(g, "minute ventilation", 5.40, 0.4, h["minute_ventilation_l_min"], "L/min"),
            _rng(g, "PaO2", "physiological", 80, 105, h["pao2_mmhg"], "mmHg"),
            _rng(g, "PaCO2", "physiological", 35, 46, h["paco2_mmhg"], "mmHg"),
        ]
    cal = summaries.get("calibrate")
    fac = summaries.get("factorial")
    spiro = None
    if cal:
        spiro = cal["at_paper"]["healthy"]
    elif fac:
        spiro = fac["cases"][0]["spirometry"]
    if spiro:
        g = "simulated spirometry (healthy)"
        rows += [_pm(g, "FVC", 4.0, 0.15, spiro["fvc_l"], "L"),
                 _pm(g, "TLC", 5.0, 0.15, spiro["tlc_l"], "L"),
                 _pm(g, "RV", 1.0, 0.1, spiro["rv_l"], "L"),
                 _pm(g, "PEFR", 6.7, 0.4, spiro["pefr_l_s"], "L/s"),
                 _pm(g, "FEV1/FVC", 0.83, 0.02, spiro["fev1_fvc"], "1")]
    if cal:
        a, e, r, ap = cal["alpha"], cal["emphysema"], cal["R_pa"], cal["at_paper"]
        g = "COPD calibration (Table 2)"
        rows += [
            _pm(g, "alpha with FEV1/FVC = 0.70", 0.205, 0.025, a["alpha"], "1/L"),
            _rng(g, "PEFR drop at the found alpha", "about 27", 20, 32,
                 a["pefr_drop_percent"], "%"),
            _rng(g, "PEFR drop at alpha = 0.205", "about 27", 20, 32,
                 ap["small_airways_pefr_drop_percent"], "%"),
            _pm(g, "E_T with FRC +0.90 L, TLC +0.66 L", 2.75, 0.1, e["E_T"], "mmHg/L"),
            _pm(g, "V_0 with FRC +0.90 L, TLC +0.66 L", 1.06, 0.05, e["V_0"], "L"),
            _pm(g, "R_pa with mean P_pa = 35 mmHg (last 10 s of 110 s)", 0.3698, 0.03,
                r["R_pa"], "mmHg s/ml",
                "this model's circulation gives a lower P_pa at a given R_pa (MODEL_SPEC §5.1)"),
            _row(g, "mean P_pa at R_pa = 0.3698", 35.0, "-", ap["ph_ppa_mean"], None, None,
                 "mmHg", "reference: what the paper's R_pa gives here"),
        ]
    hy = summaries.get("hypoxia")
    if hy and "healthy" in hy["presets"]:
        t = hy["presets"]["healthy"]["trends"]
        g = "hypoxia, healthy (21 to 10 % O2)"
        rows += [
            _row(g, "heart rate rises at every step", "yes", "trend", t["heart_rate_rises"]),
            _row(g, "minute ventilation rises at every step", "yes", "trend",
                 t["ventilation_rises"]),
            _row(g, "ventilation rises more steeply at the lower levels", "yes", "trend",
                 t["ventilation_steeper_low"]),
            _row(g, "heart rate rises more steeply at the lower levels", "yes", "trend",
                 t["heart_rate_steeper_low"]),
            _row(g, "alveolar CO2 falls at every step", "yes", "trend", t["alveolar_co2_falls"]),
            _row(g, "arterial CO2 falls at every step", "yes", "trend", t["arterial_co2_falls"]),
        ]
    if fac:
        h = fac["cases"][0]
        g = "factorial study, healthy case at 21 % O2"
        rows += [_pm(g, "heart rate", 64.2, 3.0, h["fio2_0.21"]["heart_rate_bpm"], "beats/min"),
                 _pm(g, "minute ventilation", 5.40, 0.4,
                     h["fio2_0.21"]["minute_ventilation_l_min"], "L/min")]
    return rows


COMPARISON_COLUMNS = [("group", "group"), ("quantity", "quantity"), ("paper", "paper", "g6"),
                      ("tolerance", "tolerance"), ("ours", "ours", "g4"), ("unit", "unit"),
                      ("status", "status")]
