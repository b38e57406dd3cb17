"""Study ``hypercapnia``: steady-state CO2 inhalation, 0 to 7 % CO2 in air, the CO2 response.

Each inspired CO2 level is held ``Protocol.hypercapnia_step`` s (480) and followed by
``hypercapnia_recovery`` s (300) of air; a level's values are the mean of its final
``hypercapnia_last`` s (120), computed with :func:`copd_twin.measures.tpss`. The CO2 is added to
air, so the inspired O2 falls with it (21 % x (1 - F_ICO2)).

Human data it is read beside (healthy adults at rest, steady-state CO2 in air):

- :data:`HUMAN_LEVELS`: minute ventilation and heart rate breathing air, 3 % and 6 % CO2 (n = 8,
  mean +- SD; Int J Sports Exerc Med 1:014, Table 4, rest row,
  https://www.clinmedjournals.org/articles/ijsem/ijsem-1-014table4.html);
- :data:`HUMAN_SLOPE`: the slope of V_E against end-tidal PCO2 over rest, 3, 5 and 7 % CO2,
  1.28 and 1.31 L/min per mmHg in two sessions of the same 14 subjects (PMC2945253, Fig. 3,
  https://pmc.ncbi.nlm.nih.gov/articles/PMC2945253/figure/F3).

The twin's end-tidal PCO2 is its alveolar PCO2 (the TPSS mean), the slope a least-squares line
through the levels.
"""

from __future__ import annotations

import numpy as np

from ..model.config import preset_params
from .cases import Protocol, hypercapnia_case

NAME = "hypercapnia"
TITLE = "Hypercapnia: steady-state CO2 inhalation, 0 to 7 % CO2 in air"
DEFAULT_PRESETS = ("healthy", "copd-all")

# F_ICO2 -> (V_E L/min mean, SD; HR beats/min mean, SD), IJSEM 1:014 Table 4, rest, n = 8
HUMAN_LEVELS = {0.0: (8.8, 1.1, 71.9, 9.2), 0.03: (14.9, 0.8, 75.6, 7.7),
                0.06: (26.5, 4.3, 82.0, 10.9)}
HUMAN_SLOPE = (1.28, 1.31)       # L/min per mmHg of PETCO2, PMC2945253 Fig. 3 (n = 14)

COLUMNS = [("preset", "preset"), ("fico2_percent", "FiCO2 %", 1), ("fio2_percent", "FiO2 %", 1),
           ("minute_ventilation_l_min", "VE", 2), ("ve_ratio", "VE/rest", 2),
           ("respiratory_rate_per_min", "RR", 2), ("tidal_volume_l", "VT", 3),
           ("paco2_mmhg", "PaCO2", 1), ("alveolar_pco2_mmhg", "PACO2", 1),
           ("heart_rate_bpm", "HR", 1), ("sao2_percent", "SaO2", 1),
           ("recovered_paco2_mmhg", "PaCO2 after", 1)]
HUMAN_COLUMNS = [("fico2_percent", "FiCO2 %", 0), ("ve", "VE human", 1), ("ve_sd", "SD", 1),
                 ("ve_ratio", "VE/rest human", 2), ("hr", "HR human", 1), ("hr_sd", "SD", 1)]


def _presets(options: dict) -> list:
    return list(options.get("presets") or DEFAULT_PRESETS)


def tasks(protocol: Protocol, options: dict) -> list:
    return [hypercapnia_case(f"hypercapnia {n}", preset_params(n), protocol)
            for n in _presets(options)]


def response_slope(levels: list) -> float:
    """V_E against alveolar (end-tidal) PCO2 over the levels: least-squares slope [L/min/mmHg]."""
    x = np.array([lv["alveolar_pco2_mmhg"] for lv in levels])
    y = np.array([lv["minute_ventilation_l_min"] for lv in levels])
    return float(np.polyfit(x, y, 1)[0]) if x.size >= 2 and np.ptp(x) > 0 else float("nan")


def human_rows() -> list:
    rest = HUMAN_LEVELS[0.0][0]
    return [{"fico2_percent": 100 * f, "ve": ve, "ve_sd": ve_sd, "ve_ratio": ve / rest, "hr": hr,
             "hr_sd": hr_sd} for f, (ve, ve_sd, hr, hr_sd) in HUMAN_LEVELS.items()]


def summarize(protocol: Protocol, options: dict, results: list) -> dict:
    out = {}
    for name, res in zip(_presets(options), results):
        rest = res["levels"][0]["minute_ventilation_l_min"]
        levels = []
        for lv in res["levels"]:
            rec = lv.get("recovery", {})
            levels.append({k: v for k, v in lv.items() if k != "recovery"} | {
                "preset": name, "fico2_percent": 100.0 * lv["fico2"],
                "fio2_percent": 100.0 * lv["fio2"],
                "ve_ratio": lv["minute_ventilation_l_min"] / rest if rest > 0 else float("nan"),
                "recovered_paco2_mmhg": rec.get("paco2_mmhg", float("nan"))})
        out[name] = {"levels": levels, "slope_l_min_mmhg": response_slope(levels),
                     "course": res["course"], "breaths": res["breaths"]}
    return {"protocol": protocol.to_dict(), "presets": out,
            "human": {"levels": human_rows(), "slope_l_min_mmhg": list(HUMAN_SLOPE)}}


def text(summary: dict) -> str:
    from .report import table_text
    p = summary["protocol"]
    lines = [f"{TITLE}: {p['hypercapnia_step']:g} s per level then {p['hypercapnia_recovery']:g}"
             f" s of air, mean of the final {p['hypercapnia_last']:g} s (VE L/min, RR 1/min, "
             "VT L, gases mmHg, HR beats/min)"]
    for name, s in summary["presets"].items():
        lines.append(table_text(s["levels"], COLUMNS))
        lines.append(f"  CO2 response (VE vs PACO2): {s['slope_l_min_mmhg']:.2f} L/min/mmHg")
    h = summary["human"]
    lines.append("Human data (healthy, rest; IJSEM 1:014 Table 4, n = 8):")
    lines.append(table_text(h["levels"], HUMAN_COLUMNS))
    lines.append("  CO2 response slope (PMC2945253 Fig. 3, n = 14): "
                 + " and ".join(f"{x:g}" for x in h["slope_l_min_mmhg"]) + " L/min/mmHg")
    return "\n".join(lines)


def render(summary: dict, report) -> None:
    from .report import pyplot
    plt = pyplot()
    p = summary["protocol"]
    levels = ", ".join(f"{100 * f:g}" for f in p["hypercapnia_levels"])
    report.section(TITLE, f"Inspired CO2 stepped {levels} % in air, {p['hypercapnia_step']:g} s "
                   f"per level and {p['hypercapnia_recovery']:g} s of air after each; values "
                   f"are the mean of the final {p['hypercapnia_last']:g} s of a level. Human "
                   "data: healthy adults at rest (IJSEM 1:014 Table 4, n = 8: air, 3 % and 6 % "
                   "CO2; PMC2945253 Fig. 3, n = 14: slope of V_E on end-tidal PCO2 over rest, "
                   "3, 5, 7 % CO2).")
    rows = [lv for s in summary["presets"].values() for lv in s["levels"]]
    report.table("hypercapnia_levels", rows, COLUMNS)
    report.table("hypercapnia_human", summary["human"]["levels"], HUMAN_COLUMNS)
    slopes = [{"source": f"twin, {n}", "slope": s["slope_l_min_mmhg"]}
              for n, s in summary["presets"].items()]
    slopes += [{"source": "human (PMC2945253)", "slope": x}
               for x in summary["human"]["slope_l_min_mmhg"]]
    report.table("hypercapnia_slope", slopes, [("source", "source"),
                                               ("slope", "VE/PETCO2 L/min/mmHg", 2)])
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    human = summary["human"]["levels"]
    for name, s in summary["presets"].items():
        f = [lv["fico2_percent"] for lv in s["levels"]]
        axes[0].plot(f, [lv["minute_ventilation_l_min"] for lv in s["levels"]], "o-", label=name)
        axes[1].plot(f, [lv["heart_rate_bpm"] for lv in s["levels"]], "o-", label=name)
        axes[2].plot([lv["alveolar_pco2_mmhg"] for lv in s["levels"]],
                     [lv["minute_ventilation_l_min"] for lv in s["levels"]], "o-", label=name)
    hf = [h["fico2_percent"] for h in human]
    axes[0].errorbar(hf, [h["ve"] for h in human], [h["ve_sd"] for h in human], fmt="ks",
                     label="human (IJSEM)")
    axes[1].errorbar(hf, [h["hr"] for h in human], [h["hr_sd"] for h in human], fmt="ks",
                     label="human (IJSEM)")
    x0 = np.array([38.0, 55.0])
    for k in summary["human"]["slope_l_min_mmhg"]:
        axes[2].plot(x0, 6.0 + k * (x0 - 40.0), "k--", lw=0.8)
    axes[2].plot([], [], "k--", lw=0.8, label="human slope (through 6 L/min at 40 mmHg)")
    for ax, (xl, yl) in zip(axes, (("inspired CO2 [%]", "minute ventilation [L/min]"),
                                   ("inspired CO2 [%]", "heart rate [beats/min]"),
                                   ("alveolar PCO2 [mmHg]", "minute ventilation [L/min]"))):
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.legend(fontsize=7)
    fig.tight_layout()
    report.figure("hypercapnia_response", fig, "CO2 response: the twin's levels beside the "
                  "human data (healthy adults at rest)")
