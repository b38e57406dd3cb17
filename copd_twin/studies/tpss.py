"""Study ``tpss``: the resting steady-state summary of healthy and every COPD preset."""

from __future__ import annotations

import numpy as np

from ..measures.tpss import TPSS_UNITS
from ..model.config import presets, preset_params
from .cases import Protocol, tpss_case

NAME = "tpss"
TITLE = "Steady state at rest (TPSS), healthy and COPD presets"

COLUMNS = [("preset", "preset"), ("heart_rate_bpm", "HR", 1),
           ("respiratory_rate_per_min", "RR", 2), ("minute_ventilation_l_min", "VE", 2),
           ("tidal_volume_l", "VT", 3), ("arterial_pressure_mean_mmhg", "MAP", 1),
           ("arterial_pressure_min_mmhg", "Psa min", 1),
           ("arterial_pressure_max_mmhg", "Psa max", 1),
           ("systemic_flow_mean_ml_s", "q_sa", 1),
           ("pulmonary_artery_pressure_mean_mmhg", "P_pa", 1),
           ("arterial_delay_s", "delay", 1), ("pao2_mmhg", "PaO2", 1),
           ("paco2_mmhg", "PaCO2", 1), ("sao2_percent", "SaO2", 1),
           ("alveolar_po2_mmhg", "PAO2", 1), ("alveolar_pco2_mmhg", "PACO2", 1)]
UNITS_LINE = ("HR beats/min, RR breaths/min, VE L/min, VT L, pressures mmHg, q_sa ml/s, "
              "delay s, SaO2 %")


def preset_names() -> list:
    names = list(presets())
    return ["healthy"] + [n for n in names if n != "healthy"]


def tasks(protocol: Protocol, options: dict) -> list:
    return [tpss_case(f"tpss {n}", preset_params(n), protocol) for n in preset_names()]


def summarize(protocol: Protocol, options: dict, results: list) -> dict:
    rows = [{"preset": n, **r} for n, r in zip(preset_names(), results)]
    return {"protocol": protocol.to_dict(), "rows": rows, "units": TPSS_UNITS}


def text(summary: dict) -> str:
    from .report import table_text
    p = summary["protocol"]
    return (f"{TITLE}: mean of the last {p['tpss_last']:g} s of {p['tpss_duration']:g} s\n"
            f"({UNITS_LINE})\n" + table_text(summary["rows"], COLUMNS))


PLOTTED = [("heart_rate_bpm", "heart rate [beats/min]", 64.0),
           ("respiratory_rate_per_min", "respiratory rate [1/min]", 11.7),
           ("minute_ventilation_l_min", "minute ventilation [L/min]", 5.40),
           ("pulmonary_artery_pressure_mean_mmhg", "mean P_pa [mmHg]", None),
           ("pao2_mmhg", "PaO2 [mmHg]", None), ("paco2_mmhg", "PaCO2 [mmHg]", None)]


def render(summary: dict, report) -> None:
    from .report import pyplot
    p = summary["protocol"]
    report.section(TITLE, f"Mean of the last {p['tpss_last']:g} s of a {p['tpss_duration']:g} s "
                   f"run at 21 % O2 ({UNITS_LINE}).")
    report.table("tpss", summary["rows"], COLUMNS)
    plt = pyplot()
    rows = summary["rows"]
    names = [r["preset"] for r in rows]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    for ax, (key, label, paper) in zip(axes.flat, PLOTTED):
        vals = [r[key] for r in rows]
        ax.bar(np.arange(len(vals)), vals, color=["tab:green"] + ["tab:red"] * (len(vals) - 1))
        if paper is not None:
            ax.axhline(paper, color="k", ls="--", lw=1, label=f"paper healthy {paper:g}")
            ax.legend(fontsize=8, loc="lower right")
        lo, hi = min(vals), max(vals)
        span = hi - lo
        ax.set_ylim(max(0.0, lo - 0.3 * span - 0.05 * abs(lo)), hi + 0.2 * span + 0.02 * abs(hi))
        ax.set_title(label, fontsize=10)
        ax.set_xticks(np.arange(len(names)))
        ax.set_xticklabels(names, rotation=60, ha="right", fontsize=8)
    fig.tight_layout()
    report.figure("tpss_presets", fig, "Resting steady state of each preset (dashed: the "
                  "paper's healthy value)")
