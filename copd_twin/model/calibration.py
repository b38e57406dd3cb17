"""Calibration of the resting anchors so that the closed loop rests where the paper does.

MODEL_SPEC §7 and §9: the chemoreflex is anchored at the sensed gases of an open-loop run with
the paper's nominal drive (g_t = 13.6 1/s, K_ctrl = 0.66: RR 11.7/min, V_E 5.4 L/min), so that
closing the loop reproduces that breathing; the nominal stroke volume H_c is the stroke volume
at 64 beats/min and CBF_f the brain's share of that output, so that the heart-rate law gives
64 beats/min at that state and the brain is perfused by the CBF that law sees.
``calibrate_rest(params)`` returns the calibrated copy and the figures it measured.
"""

from __future__ import annotations

import numpy as np

from .loop import simulate
from .params import Params
from .scenario import Scenario
from .gas_laws import cerebral_blood_flow


def calibrate_rest(params: Params | None = None, duration: float = 700.0,
                   last: float = 200.0, heart_rate: float = 64.0,
                   iterations: int = 6, tol: float = 0.01) -> tuple[Params, dict]:
    """Fixed point of the anchors: H_c changes the flows, hence the sensed gases, hence H."""
    params = params or Params()
    for _ in range(iterations):
        _, fig = _calibrate_once(params, duration, last, heart_rate)
        old = (params.chemoreflex.p_co2_s0, params.chemoreflex.p_o2_a0, params.heart_rate.H_c,
               params.cerebral_flow.CBF_f)
        # relaxed update: the 200 s means carry a slow breathing-pattern ripple
        new = [0.5 * (a + b) for a, b in
               zip(old, (fig["p_co2_s0"], fig["p_o2_a0"], fig["H_c"], fig["CBF_f"]))]
        done = abs(new[0] - old[0]) < tol and abs(new[2] - old[2]) < tol
        params = params.replace(chemoreflex={"p_co2_s0": new[0], "p_o2_a0": new[1]},
                                cerebral_flow={"CBF_f": new[3]}, heart_rate={"H_c": new[2]})
        if done:
            break
    return params, fig


def _calibrate_once(params: Params, duration: float, last: float,
                    heart_rate: float) -> tuple[Params, dict]:
    c = params.chemoreflex
    open_loop = params.replace(chemoreflex={"open_loop": 1.0, "g_t_fixed": c.g_t_fixed,
                                            "K_ctrl_fixed": c.K_ctrl_fixed})
    trace = simulate(open_loop, Scenario(duration=duration)).window(duration - last)
    p_co2_s0 = float(np.mean(trace["signals.p_co2_s"]))
    p_o2_a0 = float(np.mean(trace["signals.p_o2_sa_s"]))
    # the mean CBF the heart-rate law sees at this state (S.39) and the output delivered:
    # CBF_f is the brain's share of that output, H_c the stroke volume at heart_rate
    cbf = np.mean([cerebral_blood_flow(pc, po, params.cerebral_flow) for pc, po in
                   zip(trace["signals.p_co2_sa_s"][::50], trace["signals.p_o2_sa_s"][::50])])
    output = 60.0 * float(np.mean(trace["process.q_sa"]))              # ml/min
    CBF_f = float(cbf / output)
    H_c = output / heart_rate
    calibrated = params.replace(chemoreflex={"p_co2_s0": p_co2_s0, "p_o2_a0": p_o2_a0},
                                cerebral_flow={"CBF_f": CBF_f}, heart_rate={"H_c": H_c})
    return calibrated, {"p_co2_s0": p_co2_s0, "p_o2_a0": p_o2_a0, "H_c": H_c, "CBF_f": CBF_f,
                        "cbf_ml_min": float(cbf), "output_ml_min": output}


if __name__ == "__main__":
    _, figures = calibrate_rest()
    print(figures)
