"""The actuator block: respiratory muscles, heart-muscle elastance and vasodilation.

- Muscles (S.37-S.38): dx_m/dt = -k1 x_m + k2 R_p, solved exactly with R_p held over a step;
  P_L = P_m - P_L0 - k_p x_m.
- Heart (S.40-S.41): cardiac phase theta in [0, 1), dtheta/dt = H/60; time-varying elastance
  of each ventricle (contraction over T_M,f, relaxation over T_R,f of the period). With
  ``beat_latch`` the heart rate in effect changes once per beat, at theta's wrap-around.
- Vasodilation (S.42): tau = 1 + (tau_max - 1) sigmoid((H - H_tau) / w_tau).
- Spirometry (MODEL_SPEC §13): the scenario's manoeuvre overrides R_p here, where x_m is known.

Inputs (drive): R_p [1], H [1/min]. Outputs (actuation) at each step's midpoint.
"""

import math

import numpy as np

from .block import Block
from .jit import kernel, window_kernel
from .signals import ACTUATION, DRIVE

STATES = ("x_m", "theta", "H_eff", "phase", "t_phase", "R_ctrl_prev")
MONITORS = (("x_m", "m"), ("theta", "1"), ("heart_rate", "1/min"), ("r_p_applied", "1"),
            ("spirometry_phase", "1"))
# Spirometry phases
IDLE, BOOST, FORCED, RESIDUAL = 0.0, 1.0, 2.0, 3.0


@kernel
def elastance(theta, e_d, e_s, h):
    """Ventricular elastance [mmHg/ml] at cardiac phase theta in [0, 1) (S.41)."""
    if theta <= h.T_M_f:
        return e_d + (e_s - e_d) * 0.5 * (1.0 - math.cos(math.pi * theta / h.T_M_f))
    if theta <= h.T_M_f + h.T_R_f:
        return e_d + (e_s - e_d) * 0.5 * (math.cos(math.pi * (theta - h.T_M_f) / h.T_R_f) + 1.0)
    return e_d


@kernel
def vasodilation(H, h):
    """Systemic vasodilation factor tau [1] at heart rate H [1/min] (S.42), overflow-safe."""
    z = (H - h.H_tau) / h.w_tau
    if z >= 0.0:
        s = 1.0 / (1.0 + math.exp(-z))
    else:
        e = math.exp(z)
        s = e / (1.0 + e)
    return 1.0 + (h.tau_max - 1.0) * s


@kernel
def muscle_state(x_m, R_p, t, mp):
    """Exact x_m [m] after t [s] with R_p held (S.37)."""
    x_inf = mp.k2 * R_p / mp.k1
    return x_inf + (x_m - x_inf) * math.exp(-mp.k1 * t)


@kernel
def spirometry_drive(R_ctrl, R_ctrl_prev, x_m, t, x, sp):
    """R_p applied to the muscles under the spirometry protocol; updates phase in x."""
    if sp.enabled < 0.5:
        return R_ctrl
    if x[3] == IDLE and t >= sp.t_request and R_ctrl > 0.0 and R_ctrl_prev <= 0.0:
        x[3], x[4] = BOOST, t
    if x[3] == BOOST and t - x[4] >= sp.boost_duration:
        x[3], x[4] = FORCED, t
    if x[3] == FORCED and x_m <= 0.0:
        x[3], x[4] = RESIDUAL, t
    if x[3] == BOOST:
        return R_ctrl + sp.boost
    if x[3] == FORCED:
        return sp.forced
    if x[3] == RESIDUAL:
        return sp.residual
    return R_ctrl


@window_kernel
def actuator_window(t0, dt, n, x, r_p, heart, mp, P_m, h, sp,
                    p_l, dp_l, e_lv, e_rv, tau, mon):
    """Advance the actuator over n steps; fill the actuation arrays and mon (5 x n)."""
    for i in range(n):
        t = t0 + i * dt
        if x[2] <= 0.0 or h.beat_latch < 0.5:
            x[2] = heart[i]
        R = spirometry_drive(r_p[i], x[5], x[0], t, x, sp)
        x[5] = r_p[i]
        x_mid = muscle_state(x[0], R, 0.5 * dt, mp)
        p_l[i] = P_m - mp.P_L0 - mp.k_p * x_mid
        dp_l[i] = -mp.k_p * (-mp.k1 * x_mid + mp.k2 * R)
        theta_mid = (x[1] + x[2] * dt / 120.0) % 1.0
        e_lv[i] = elastance(theta_mid, h.E_D_l, h.E_s_l, h)
        e_rv[i] = elastance(theta_mid, h.E_D_r, h.E_s_r, h)
        tau[i] = vasodilation(x[2], h)
        mon[0, i], mon[1, i], mon[2, i], mon[3, i], mon[4, i] = x[0], x[1], x[2], R, x[3]
        x[0] = muscle_state(x[0], R, dt, mp)
        x[1] += x[2] * dt / 60.0
        if x[1] >= 1.0:
            x[1] -= 1.0
            x[2] = heart[i]            # new beat: the heart rate in effect follows the demand


class Actuator(Block):
    name = "actuator"
    input_signal = DRIVE
    output_signal = ACTUATION
    monitors = MONITORS
    states = STATES
    param_groups = ("muscle", "heart", "lungs", "numerics")

    def initial_state(self) -> dict:
        return {"x": np.array([0.0, 0.0, 0.0, IDLE, 0.0, 0.0])}

    def advance(self, k: int, state: dict, u: dict):
        self.check_inputs(u)
        p = self.params
        out = {name: np.empty(self.n) for name in self.output_names}
        mon = np.empty((len(MONITORS), self.n))
        actuator_window(k * self.n * self.dt, self.dt, self.n, state["x"],
                        np.ascontiguousarray(u["r_p"], dtype=float),
                        np.ascontiguousarray(u["heart_rate"], dtype=float),
                        p.muscle, p.lungs.P_m, p.heart, self.scenario.spirometry,
                        out["p_l"], out["dp_l_dt"], out["e_lv"], out["e_rv"],
                        out["vasodilation"], mon)
        return out, mon
