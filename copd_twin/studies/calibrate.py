"""Study ``calibrate``: the paper's three one-parameter searches (Table 2) with root finders.

Also evaluates each criterion at the paper's own parameter value, for reference.
"""

from __future__ import annotations

from ..model.params import Params
from .cases import Protocol, ppa_case, spirometry_case
from .searches import DFRC_TARGET, DTLC_TARGET, FEV1_FVC_TARGET, PPA_TARGET, Search

NAME = "calibrate"
TITLE = "COPD calibration: one search per manifestation (Table 2)"

PAPER = {"alpha": (0.205, 0.025), "E_T": (2.75, 0.1), "V_0": (1.06, 0.05),
         "R_pa": (0.3698, 0.03)}
PAPER_LUNGS_EMPHYSEMA = {"E_T": 2.75, "V_0": 1.06}


def tasks(protocol: Protocol, options: dict) -> list:
    base = Params()
    return [Search("R_pa", base, protocol), Search("emphysema", base, protocol),
            Search("alpha", base, protocol),
            spirometry_case("spirometry healthy", base, protocol),
            spirometry_case("spirometry alpha 0.205", base.replace(lungs={"alpha": 0.205}),
                            protocol),
            spirometry_case("spirometry E_T 2.75 V_0 1.06",
                            base.replace(lungs=PAPER_LUNGS_EMPHYSEMA), protocol),
            ppa_case("P_pa R_pa 0.198", base, protocol),
            ppa_case("P_pa R_pa 0.3698", base.replace(circulation={"R_pa": 0.3698}), protocol)]


def _check(name, value):
    paper, tol = PAPER[name]
    return {"parameter": name, "found": value, "paper": paper, "tolerance": tol,
            "difference": value - paper, "within": abs(value - paper) <= tol}


def summarize(protocol: Protocol, options: dict, results: list) -> dict:
    r_pa, emph, alpha, h, sa, em, ppa_h, ppa_ph = results
    at_paper = {
        "healthy": h, "small_airways": sa, "emphysema": em,
        "small_airways_fev1_fvc": sa["fev1_fvc"],
        "small_airways_pefr_drop_percent": 100.0 * (1.0 - sa["pefr_l_s"] / h["pefr_l_s"]),
        "emphysema_dFRC": em["frc_l"] - h["frc_l"], "emphysema_dTLC": em["tlc_l"] - h["tlc_l"],
        "healthy_ppa_mean": ppa_h["pulmonary_artery_pressure_mean_mmhg"],
        "ph_ppa_mean": ppa_ph["pulmonary_artery_pressure_mean_mmhg"],
        "ph_ppa_max": ppa_ph["pulmonary_artery_pressure_max_mmhg"],
    }
    rows = [
        {**_check("alpha", alpha["alpha"]), "criterion": "FEV1/FVC = 0.70",
         "achieved": alpha["fev1_fvc"], "at_paper_value": sa["fev1_fvc"],
         "method": "brentq", "evaluations": alpha["evaluations"],
         "converged": alpha["converged"]},
        {**_check("E_T", emph["E_T"]), "criterion": "dFRC = +0.90 L", "achieved": emph["dFRC"],
         "at_paper_value": at_paper["emphysema_dFRC"], "method": "root (hybr), 2-D",
         "evaluations": emph["evaluations"], "converged": emph["converged"]},
        {**_check("V_0", emph["V_0"]), "criterion": "dTLC = +0.66 L", "achieved": emph["dTLC"],
         "at_paper_value": at_paper["emphysema_dTLC"], "method": "root (hybr), 2-D",
         "evaluations": emph["evaluations"], "converged": emph["converged"]},
        {**_check("R_pa", r_pa["R_pa"]), "criterion": "mean P_pa (last 10 s of 110 s) = 35 mmHg",
         "achieved": r_pa["ppa_mean"], "at_paper_value": at_paper["ph_ppa_mean"],
         "method": "brentq", "evaluations": r_pa["evaluations"],
         "converged": r_pa["converged"]},
    ]
    return {"protocol": protocol.to_dict(), "rows": rows, "alpha": alpha, "emphysema": emph,
            "R_pa": r_pa, "at_paper": at_paper,
            "targets": {"fev1_fvc": FEV1_FVC_TARGET, "dFRC": DFRC_TARGET, "dTLC": DTLC_TARGET,
                        "ppa_mean": PPA_TARGET}}


COLUMNS = [("parameter", "parameter"), ("found", "found", 4), ("paper", "paper", 4),
           ("tolerance", "tol", 3), ("difference", "found - paper", 4),
           ("within", "within tol"), ("criterion", "criterion"), ("achieved", "achieved", 3),
           ("at_paper_value", "criterion at paper value", 3), ("method", "method"),
           ("evaluations", "evals")]

NOTE = ("R_pa: with this model's circulation (paper CV parameters, dead volumes that match the "
        "healthy pressures, MODEL_SPEC §5.1) the mean P_pa at the paper's R_pa = 0.3698 is only "
        "about 28 mmHg (its systolic peak reaches about 32-35 mmHg), so the R_pa that gives a "
        "mean of 35 mmHg is larger than the paper's.")


def text(summary: dict) -> str:
    from .report import table_text
    ap = summary["at_paper"]
    return (f"{TITLE}\n" + table_text(summary["rows"], COLUMNS) + "\n"
            f"  PEFR drop at the found alpha {summary['alpha']['pefr_drop_percent']:.1f} % "
            f"(at 0.205: {ap['small_airways_pefr_drop_percent']:.1f} %; paper about 27 %, "
            f"20-32 %)\n"
            f"  mean P_pa at R_pa 0.198: {ap['healthy_ppa_mean']:.1f} mmHg; at 0.3698: "
            f"{ap['ph_ppa_mean']:.1f} mmHg (peak {ap['ph_ppa_max']:.1f}); paper 35\n  " + NOTE)


def render(summary: dict, report) -> None:
    import numpy as np
    from .report import pyplot
    plt = pyplot()
    ap = summary["at_paper"]
    report.section(TITLE, "Each COPD manifestation's parameter found by a root finder on "
                   "its criterion (scipy.optimize: brentq on a bracket for alpha and R_pa, "
                   "a 2-D hybrd solve for (E_T, V_0)), beside the paper's value and the "
                   "PAPER_TARGETS tolerance.")
    report.table("calibration", summary["rows"], COLUMNS)
    report.add(f"PEFR drop at the found alpha: {summary['alpha']['pefr_drop_percent']:.1f} % "
               f"(at alpha = 0.205: {ap['small_airways_pefr_drop_percent']:.1f} %; paper "
               f"about 27 %, accepted 20-32 %). Mean P_pa at R_pa = 0.198: "
               f"{ap['healthy_ppa_mean']:.1f} mmHg; at 0.3698: {ap['ph_ppa_mean']:.1f} mmHg "
               f"(peak {ap['ph_ppa_max']:.1f} mmHg).\n\n{NOTE}")
    # found vs paper
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.4))
    for ax, row in zip(axes, summary["rows"]):
        ax.errorbar([0], [row["paper"]], yerr=[row["tolerance"]], fmt="s", color="k",
                    capsize=8, label="paper ± tolerance")
        ax.plot([1], [row["found"]], "o", ms=9,
                color="tab:green" if row["within"] else "tab:red", label="found here")
        ax.set_xticks([0, 1])
        ax.set_xticklabels(["paper", "ours"])
        ax.set_xlim(-0.6, 1.6)
        ax.set_title(f"{row['parameter']}: {row['found']:.4g} vs {row['paper']:g}", fontsize=10)
        ax.margins(y=0.4)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    report.figure("calibration_vs_paper", fig, "Calibrated parameters (green: within the "
                  "tolerance of PAPER_TARGETS, red: outside) beside the paper's values")
    # criterion curves seen by the searches
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    h = sorted(summary["alpha"]["history"], key=lambda d: d["alpha"])
    ax = axes[0]
    ax.plot([d["alpha"] for d in h], [d["fev1_fvc"] for d in h], "o-", ms=4)
    ax.axhline(FEV1_FVC_TARGET, color="k", ls="--", lw=1)
    ax.axvline(0.205, color="tab:orange", lw=1, label="paper 0.205")
    ax.axvline(summary["alpha"]["alpha"], color="tab:green", lw=1, ls=":", label="found")
    ax.set_xlabel("alpha [1/L]")
    ax.set_ylabel("FEV1/FVC")
    ax.legend(fontsize=8)
    ax = axes[1]
    hist = summary["emphysema"]["history"]
    ax.plot([d["E_T"] for d in hist], [d["V_0"] for d in hist], ".-", color="0.5", lw=0.8,
            label="iterates")
    ax.add_patch(plt.Rectangle((2.75 - 0.1, 1.06 - 0.05), 0.2, 0.1, color="tab:orange",
                               alpha=0.3, label="paper ± tol"))
    ax.plot([summary["emphysema"]["E_T"]], [summary["emphysema"]["V_0"]], "o",
            color="tab:green", label="found")
    ax.set_xlabel("E_T [mmHg/L]")
    ax.set_ylabel("V_0 [L]")
    ax.legend(fontsize=8)
    ax = axes[2]
    h = sorted(summary["R_pa"]["history"], key=lambda d: d["R_pa"])
    ax.plot([d["R_pa"] for d in h], [d["ppa_mean"] for d in h], "o-", ms=4, label="mean")
    ax.plot([d["R_pa"] for d in h], [d["ppa_max"] for d in h], "^:", ms=4, label="peak")
    ax.axhline(PPA_TARGET, color="k", ls="--", lw=1)
    ax.axvspan(0.3698 - 0.03, 0.3698 + 0.03, color="tab:orange", alpha=0.25,
               label="paper 0.3698 ± 0.03")
    ax.axvline(summary["R_pa"]["R_pa"], color="tab:green", lw=1, ls=":", label="found")
    ax.set_xlabel("R_pa [mmHg s/ml]")
    ax.set_ylabel("P_pa, last 10 s of 110 s [mmHg]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    report.figure("calibration_searches", fig, "The criteria at the points the root finders "
                  "evaluated (dashed: target)")
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for key, label in (("healthy", "healthy"), ("small_airways", "alpha 0.205"),
                       ("emphysema", "E_T 2.75, V_0 1.06")):
        c = ap[key]["curve"]
        ax.plot(np.asarray(c["volume_l"]), np.asarray(c["flow_l_s"]), label=label)
    ax.set_xlabel("expired volume [L]")
    ax.set_ylabel("expiratory flow [L/s]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    report.figure("flow_volume", fig, "Flow-volume curves of the forced expiration at the "
                  "paper's parameter values")
