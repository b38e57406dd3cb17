"""The process block: lungs, gas exchange, circulation, tissues, transport delays and brain.

Input (actuation, held over each step): P_L [mmHg], dP_L/dt [mmHg/s], E_lv, E_rv [mmHg/ml],
vasodilation tau [1]; plus the scenario's inspired O2 and CO2 fractions and metabolic scale.
Output (blood_gases): arterial and brain gases of the NEXT window. The lung-to-artery transport
delay (about 16 s) is much longer than a window, so these are known one window ahead; this is
what lets the four blocks run as a pipeline with no algebraic loop.

One step (MODEL_SPEC §16): circulation by ROS2 (:mod:`.circulation`), then the gas states by
classic RK4 with the step-mean flows (:mod:`.lungs`), then the discrete updates (inspired volume
V_i, dead-space latch f_d, delay histories).
"""

from __future__ import annotations

import math

import numpy as np

from . import circulation as cv
from .block import Block
from .gas_laws import (co2_pressure, hco3_equilibrium, mwc_saturation, o2_pressure,
                       o2_pressure_near)
from .jit import kernel, window_kernel
from .lungs import (G_HPV, G_LV, G_PV, G_RV, G_U2, GAS_STATES, N_GAS, airflow,
                    alveolar_pressure, exchange_ml_min, gas_rhs, hpv_activation,
                    inspired_gas, mixed_alveolar, perfusion_shares)
from .signals import ACTUATION, BLOOD_GASES
from .transport import (AHEAD_COLUMNS, COL_TISSUE, arterial_lookahead, brain_flow,
                        brain_window, initial_contents, new_ring, ring_lookup_from, ring_push,
                        tissue_flow_step, tissue_outflow)

# State vector layout: gas states, circulation states, then the hybrid/discrete ones.
STATES = GAS_STATES + cv.CV_STATES + ("f_O2_d", "f_CO2_d", "V_i", "Q", "q_bar", "c_O2_B", "c_CO2_B",
                                      "q_tis")
I_CV = N_GAS
I_FD = N_GAS + cv.N_CV
I_VI, I_Q, I_QBAR, I_BRAIN, I_QTIS = I_FD + 2, I_FD + 3, I_FD + 4, I_FD + 5, I_FD + 7

MONITORS = (
    ("P_A", "mmHg"), ("V_A", "L"), ("airflow", "L/s"), ("p_O2_al", "mmHg"), ("p_CO2_al", "mmHg"),
    ("p_O2_cap", "mmHg"), ("p_CO2_cap", "mmHg"), ("P_sa", "mmHg"), ("P_sv", "mmHg"),
    ("P_pa", "mmHg"), ("P_pv", "mmHg"), ("V_lv", "ml"), ("V_rv", "ml"), ("P_lv", "mmHg"),
    ("P_rv", "mmHg"), ("q_av", "ml/s"), ("q_sa", "ml/s"), ("q_pa", "ml/s"),
    ("p_O2_Sa", "mmHg"), ("p_CO2_Sa", "mmHg"), ("SaO2", "%"), ("p_O2_v", "mmHg"),
    ("p_CO2_v", "mmHg"), ("f_O2_m", "1"), ("f_CO2_m", "1"), ("V_O2", "ml/min"),
    ("V_CO2", "ml/min"), ("delay_clamped", "1"),
    ("p_O2_al2", "mmHg"), ("p_CO2_al2", "mmHg"), ("p_O2_cap2", "mmHg"), ("q_share_2", "1"),
)
N_MON = len(MONITORS)


def history_exhausted(n: int, history: float) -> str:
    """What ``n`` clamped arterial look-ups (``Process.clamped_lookups``) mean, in one line."""
    return (f"{n} arterial delay look-up(s) ran past the {history:g} s transport-delay history "
            "(clamped to its oldest sample; raise numerics.history)")


@window_kernel
def process_window(t0, dt, n, x, ring, meta, ahead, P_L, E_lv, E_rv, tau, fio2, fico2, met,
                   lp, bp, cp, tp, fp, n_sub, brain_every, monitor, gases, mon, ws_q, ws_g, ws_f, ws_k1, ws_k2,
                   ws_y1, ws_m, ws_piv, q_mean, gx, k1, k2, k3, k4, tmp, look):
    """Advance the process over one window of n steps from t0; returns clamped lookups.

    ``ahead`` and ``gases`` (7 x n) hold this window's arterial contents and sensor signals on
    entry and the next window's on exit; ``mon`` (N_MON x n) this
    window's monitors (state at each step start, flows as step means), left alone when
    ``monitor`` is false (nothing in the loop reads them).
    """
    y = x[I_CV:I_CV + 6]
    Q_start = x[I_Q]
    h_cv = dt / n_sub
    decay_tis = math.exp(-dt / tp.tau_tissue)
    dp_closed = cv.closed_below(cp)
    hint = -1                                 # the venous look-ups walk on from the last one
    p_O2_v = o2_pressure(x[G_RV], bp)         # pO2 of the blood entering the capillaries
    for i in range(n):
        for j in range(N_GAS):
            gx[j] = x[j]
        if i > 0:                             # from the step before: one or two iterations
            p_O2_v = o2_pressure_near(gx[G_RV], p_O2_v, bp)
        V_A = gx[0]
        P_A = alveolar_pressure(V_A, P_L[i], lp)
        q0 = airflow(V_A, P_L[i], lp)
        P_lv, P_rv = cv.ventricular_pressures(y, E_lv[i], E_rv[i], cp)
        if monitor:
            mon[0, i], mon[1, i], mon[2, i] = P_A, V_A, q0
            f_O2_mix, f_CO2_mix = mixed_alveolar(gx, lp)
            mon[3, i], mon[4, i] = f_O2_mix * (P_A - lp.p_w), f_CO2_mix * (P_A - lp.p_w)
            mon[28, i], mon[29, i] = gx[G_U2] * (P_A - lp.p_w), gx[G_U2 + 1] * (P_A - lp.p_w)
            mon[30, i], mon[31, i] = gx[G_U2 + 2], perfusion_shares(gx, lp)[1]
            mon[5, i], mon[6, i] = gx[3], gx[4]
            for j in range(6):
                mon[7 + j, i] = y[j]
            mon[13, i], mon[14, i] = P_lv, P_rv
            p_O2_Sa = gases[0, i]              # this window's arterial gases (sent last window)
            mon[18, i], mon[19, i] = p_O2_Sa, gases[1, i]
            mon[20, i] = 100.0 * mwc_saturation(p_O2_Sa, bp)
            mon[21, i] = p_O2_v
            mon[22, i] = co2_pressure(gx[G_RV + 1], gx[G_RV], bp)
            mon[23, i] = fio2[i]
            mon[24, i] = fico2[i]
            mon[27, i] = ahead[i, 4]           # this sample's arterial gases came from a clamp

        # --- circulation (ROS2), step-mean flows
        P_pv0, V_lv0, V_rv0 = y[3], y[4], y[5]
        for j in range(6):
            q_mean[j] = 0.0
        for s in range(n_sub):
            cv.cv_step(y, E_lv[i], E_rv[i], tau[i], h_cv, cp, q_mean,
                       ws_q, ws_g, ws_k1, ws_k2, ws_y1, ws_m, ws_piv, dp_closed)
        for j in range(6):
            q_mean[j] /= n_sub
        q_av, q_sa, q_tv, q_pa, q_mv = q_mean[0], q_mean[1], q_mean[2], q_mean[4], q_mean[5]
        if monitor:
            mon[15, i], mon[16, i], mon[17, i] = q_av, q_sa, q_pa
        V_pv = 0.5 * cp.C_pv * (P_pv0 + y[3])
        V_lv = 0.5 * (V_lv0 + y[4])
        V_rv = 0.5 * (V_rv0 + y[5])

        # --- tissues and transport: arterial inflow is this window's look-ahead
        x[I_QTIS] = tissue_flow_step(x[I_QTIS], q_sa, decay_tis)
        c_O2_t, c_CO2_t, z_t = tissue_outflow(ahead[i, 0], ahead[i, 1], x[I_QTIS], met[i], tp, bp)
        Q_mid = x[I_Q] + 0.5 * q_sa * dt
        x[I_Q] += q_sa * dt
        hint = ring_lookup_from(ring, meta, Q_mid - tp.V_del_v, COL_TISSUE, look, hint)[1]
        c_O2_ret, c_CO2_ret, z_ret = look[0], look[1], look[2]

        # --- gas states (RK4), inspired-gas regime from the step start (S.9-S.10)
        regime, f_O2_i, f_CO2_i = inspired_gas(q0, x[I_VI], gx[1], gx[2], x[I_FD], x[I_FD + 1],
                                               fio2[i], fico2[i], lp)
        J_O2, J_CO2 = gas_rhs(gx, P_L[i], regime, f_O2_i, f_CO2_i, q_pa, V_pv, q_mv, V_lv,
                              q_tv, V_rv, c_O2_ret, c_CO2_ret, z_ret, p_O2_v, lp, bp, k1)
        if monitor:                           # the step-start exchange (lungs.gas_exchange)
            mon[25, i], mon[26, i] = exchange_ml_min(J_O2, J_CO2)
        for j in range(N_GAS):
            tmp[j] = gx[j] + 0.5 * dt * k1[j]
        gas_rhs(tmp, P_L[i], regime, f_O2_i, f_CO2_i, q_pa, V_pv, q_mv, V_lv, q_tv, V_rv,
                c_O2_ret, c_CO2_ret, z_ret, p_O2_v, lp, bp, k2)
        for j in range(N_GAS):
            tmp[j] = gx[j] + 0.5 * dt * k2[j]
        gas_rhs(tmp, P_L[i], regime, f_O2_i, f_CO2_i, q_pa, V_pv, q_mv, V_lv, q_tv, V_rv,
                c_O2_ret, c_CO2_ret, z_ret, p_O2_v, lp, bp, k3)
        for j in range(N_GAS):
            tmp[j] = gx[j] + dt * k3[j]
        gas_rhs(tmp, P_L[i], regime, f_O2_i, f_CO2_i, q_pa, V_pv, q_mv, V_lv, q_tv, V_rv,
                c_O2_ret, c_CO2_ret, z_ret, p_O2_v, lp, bp, k4)
        for j in range(N_GAS):
            x[j] = gx[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])

        # --- discrete updates: inspired volume, dead-space latch, delay histories
        if q0 > 0.0:
            x[I_VI] += q0 * dt
        else:
            x[I_VI] = 0.0
            x[I_FD], x[I_FD + 1] = mixed_alveolar(x, lp)
        ring_push(ring, meta, t0 + (i + 1) * dt, x[I_Q], x[G_LV], x[G_LV + 1], x[G_LV + 2], c_O2_t,
                  c_CO2_t, z_t)

    # --- the next window's arterial contents and brain, known thanks to the delay
    x[I_QBAR] = (x[I_Q] - Q_start) / (n * dt)
    clamped = arterial_lookahead(ring, meta, t0 + n * dt, x[I_Q], x[I_QBAR], dt, n,
                                 tp.V_del_a, ahead, look)
    # a heart that pumps less (pulmonary hypertension) perfuses the brain less
    brain_window(x[I_BRAIN:I_BRAIN + 2], ahead, brain_flow(x[I_QTIS], fp, tp), dt, n, tp, bp,
                 gases, brain_every)
    return clamped


class Process(Block):
    """Lungs, gas exchange, circulation, tissues, delays, brain (S.1-S.23, spec §8)."""

    name = "process"
    input_signal = ACTUATION
    output_signal = BLOOD_GASES
    monitors = MONITORS
    states = STATES
    # state arrays that change only by rows appended at a head (index of the newest row in
    # meta[0], n rows per window into history / dt): checkpoints write just the new rows
    ring_states = {"ring": "ring_meta"}
    param_groups = ("lungs", "blood", "circulation", "transport", "cerebral_flow", "muscle",
                    "initial", "numerics")

    def __init__(self, params, scenario=None):
        super().__init__(params, scenario)
        p = params
        self._groups = (p.lungs, p.blood, p.circulation, p.transport, p.cerebral_flow)
        self._n_sub = int(round(p.numerics.cv_substeps))
        self._brain_every = max(1, int(round(p.numerics.brain_every)))
        self._ws = cv.Workspace()
        self._scratch = [np.zeros(6)] + [np.zeros(N_GAS) for _ in range(6)] + [np.zeros(4)]
        self.clamped_lookups = 0
        self.monitoring = True     # False: advance skips the monitors and returns None for them
        self._no_monitors = np.empty((N_MON, 0))

    def initial_state(self) -> dict:
        p = self.params
        ini, bp, lp, tp = p.initial, p.blood, p.lungs, p.transport
        x = np.zeros(len(STATES))
        c_O2, c_CO2, z = initial_contents(ini, bp)
        P_L0 = lp.P_m - p.muscle.P_L0                      # relaxed muscles, x_m = 0
        x[0] = (lp.P_m - P_L0) / lp.E_T + lp.V_0            # FRC, P_A = P_m
        x[1], x[2] = ini.f_O2_al, ini.f_CO2_al
        x[3], x[4], x[5] = ini.p_O2_cap, ini.p_CO2_cap, hco3_equilibrium(ini.p_CO2_cap, bp)
        x[G_PV:G_PV + 3] = c_O2, c_CO2, z
        x[G_LV:G_LV + 3] = c_O2, c_CO2, z
        c_O2_t, c_CO2_t, z_t = tissue_outflow(c_O2, c_CO2, ini.q_init, 1.0, tp, bp)
        x[G_RV:G_RV + 3] = c_O2_t, c_CO2_t, z_t
        x[I_CV:I_CV + 6] = (ini.P_sa, ini.P_sv, ini.P_pa, ini.P_pv, ini.V_lv, ini.V_rv)
        x[G_U2:G_U2 + 5] = x[1:6]                         # the second unit starts as the first
        x[G_HPV] = x[G_HPV + 1] = hpv_activation(x[1] * (lp.P_m - lp.p_w), lp)
        x[I_FD], x[I_FD + 1] = x[1], x[2]
        x[I_QBAR] = x[I_QTIS] = ini.q_init
        x[I_BRAIN] = c_O2 - tp.M_B_O2 / 12.5     # near the brain's steady state at 750 ml/min
        x[I_BRAIN + 1] = c_CO2 + tp.M_B_CO2 / 12.5
        n_rows = int(round(p.numerics.history / self.dt))
        ring, meta = new_ring(n_rows)
        t_hist = (np.arange(n_rows) - (n_rows - 1)) * self.dt
        ring[:, 0] = t_hist
        ring[:, 1] = ini.q_init * t_hist
        ring[:, 2:5] = (c_O2, c_CO2, z)
        ring[:, 5:8] = (c_O2_t, c_CO2_t, z_t)
        meta[:] = (n_rows - 1, n_rows)
        ahead = np.zeros((self.n, len(AHEAD_COLUMNS)))
        look = np.zeros(4)
        arterial_lookahead(ring, meta, 0.0, 0.0, ini.q_init, self.dt, self.n, tp.V_del_a,
                           ahead, look)
        gases = np.zeros((len(BLOOD_GASES.fields), self.n))
        brain_window(x[I_BRAIN:I_BRAIN + 2], ahead, brain_flow(ini.q_init, p.cerebral_flow, tp),
                     self.dt, self.n, tp, bp, gases, self._brain_every)
        return {"x": x, "ring": ring, "ring_meta": meta, "ahead": ahead, "gases": gases}

    def initial_output(self, state: dict) -> dict:
        """Blood gases of window 0 (from the initial delay histories)."""
        return self._gases_dict(state["gases"])

    def _gases_dict(self, gases: np.ndarray) -> dict:
        return {name: gases[j].copy() for j, name in enumerate(self.output_names)}

    def advance(self, k: int, state: dict, u: dict):
        self.check_inputs(u)
        t = self.window_times(k)
        fio2 = self.scenario.fio2_at(t)
        fico2 = self.scenario.fico2_at(t)
        met = self.scenario.metabolism_at(t)
        mon = np.empty((N_MON, self.n)) if self.monitoring else self._no_monitors
        ws = self._ws
        sq = self._scratch
        clamped = process_window(
            k * self.n * self.dt, self.dt, self.n, state["x"], state["ring"], state["ring_meta"],
            state["ahead"], np.ascontiguousarray(u["p_l"], dtype=float),
            np.ascontiguousarray(u["e_lv"], dtype=float),
            np.ascontiguousarray(u["e_rv"], dtype=float),
            np.ascontiguousarray(u["vasodilation"], dtype=float), fio2, fico2, met,
            *self._groups, self._n_sub, self._brain_every, self.monitoring, state["gases"], mon,
            ws.q, ws.g, ws.f, ws.k1, ws.k2, ws.y1, ws.m, ws.piv, *sq)
        self.clamped_lookups += clamped
        return self._gases_dict(state["gases"]), (mon if self.monitoring else None)
