"""The controller block: respiratory rhythm generator, ramp and heart-rate control.

- Oscillator (S.27-S.34): reduced pre-Botzinger model, states A (scaled voltage) and h_p
  (persistent-sodium inactivation), driven by the tonic drive g_t [1/s].
- Ramp (S.35-S.36): the phrenic drive R_p starts at K_ctrl at burst onset and integrates A
  while the burst lasts (discrete time, one update per step, MODEL_SPEC §6.2 precedence).
- Chemoreflex (MODEL_SPEC §7): sensed gases -> ventilatory demand F -> target rate and depth
  -> (g_t, K_ctrl) through the plant tables, smoothed with time constant tau_g.
- Heart rate (S.39): H = CBF(p_CO2, p_O2 peripheral) / (CBF_f H_c).

Inputs (sensed_gases) per step; outputs (drive): R_p [1] held over each step, H [1/min].
"""

import math

import numpy as np

from .block import Block
from .gas_laws import cerebral_blood_flow
from .jit import kernel, window_kernel
from .signals import DRIVE, SENSED_GASES

STATES = ("A", "h_p", "R_p", "A_prev", "g_t", "K_ctrl")
MONITORS = (("A", "1"), ("h_p", "1"), ("g_t", "1/s"), ("K_ctrl", "1"), ("demand", "1"))


@kernel
def oscillator_rhs(A, h_p, g_t, o):
    """dA/dt, dh_p/dt [1/s] of the reduced pre-BotC oscillator (S.27-S.34)."""
    m_inf = 1.0 / (1.0 + math.exp((A - o.theta_mp) / o.sigma_mp))
    dA = (o.g_NaP * m_inf * h_p * (1.0 - A) - g_t * (A - o.b) - o.g_L * (A - o.E_L))
    e_u = math.exp((A - o.theta_hp) / (2.0 * o.sigma_hp))
    alpha_h = 1.0 / (e_u * 2.0 * o.tau_hp)           # exp(-u) / (2 tau): one exp for both
    beta_h = e_u / (2.0 * o.tau_hp)
    return dA, alpha_h * (1.0 - h_p) - beta_h * h_p


@kernel
def oscillator_step(A, h_p, g_t, dt, o):
    """One classic RK4 step of the oscillator with g_t held."""
    a1, b1 = oscillator_rhs(A, h_p, g_t, o)
    a2, b2 = oscillator_rhs(A + 0.5 * dt * a1, h_p + 0.5 * dt * b1, g_t, o)
    a3, b3 = oscillator_rhs(A + 0.5 * dt * a2, h_p + 0.5 * dt * b2, g_t, o)
    a4, b4 = oscillator_rhs(A + dt * a3, h_p + dt * b3, g_t, o)
    return (A + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            h_p + dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4))


@kernel
def ramp_update(A, A_prev, R_prev, K_ctrl, dt, r):
    """Phrenic drive R_p for the coming step (S.35-S.36, precedence of MODEL_SPEC §6.2)."""
    if A > r.Tr1 and R_prev < r.Tr4:
        return K_ctrl                                        # burst onset
    if R_prev > r.Tr3 and abs(A - A_prev) / dt < r.eps:
        return R_prev                                        # hold (tonic regime)
    if A > r.Tr1:
        return R_prev + r.I_l * (A + A_prev) * 0.5 * dt      # ramp (S.36, trapezoid)
    return 0.0


@kernel
def _interp(x, xs, ys):
    """Piecewise-linear interpolation, clamped at the ends (xs increasing)."""
    n = xs.shape[0]
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    k = 1
    while xs[k] < x:
        k += 1
    w = (x - xs[k - 1]) / (xs[k] - xs[k - 1])
    return ys[k - 1] + w * (ys[k] - ys[k - 1])


@kernel
def hypoxic_factor(p_o2_a, c):
    """Lloyd-Cunningham hypoxic multiplier [1] of the peripheral (arterial) pO2 [mmHg], 1 at rest.

    The carotid bodies are the body's O2 sensors, so the hypoxic term reads the arterial signal
    [CHOICE, MODEL_SPEC §7 Step 1 in the arterial domain]; the central (averaged) CO2 signal
    stays in the CO2 term.
    """
    p = min(p_o2_a, c.o2_ceiling)
    rest = 1.0 + c.o2_k / (min(c.p_o2_a0, c.o2_ceiling) - c.o2_asym)
    return (1.0 + c.o2_k / max(p - c.o2_asym, 1.0)) / rest


@kernel
def ventilatory_demand(p_co2_s, p_o2_a, c):
    """Demand F [multiples of resting alveolar ventilation] (spec §7 step 1).

    CO2 term from the sensed pCO2 (threshold co2_span below its resting value), hypoxic term
    from the peripheral pO2; capped at F_max.
    """
    co2 = max(0.0, (p_co2_s - (c.p_co2_s0 - c.co2_span)) / c.co2_span)
    hyp = 1.0 + c.o2_gain * (hypoxic_factor(p_o2_a, c) - 1.0)
    if c.o2_additive > 0.5:
        return min(co2 + hyp - 1.0, c.F_max)
    return min(co2 * hyp, c.F_max)


@kernel
def chemoreflex_targets(F, V_D, c, tab_g, tab_rr, tab_a, tab_c):
    """(g_t [1/s], K_ctrl [1]) realising demand F (spec §7 steps 2-3)."""
    if F <= 0.0:
        return c.g_t_apnea, 0.0
    rr = min(max(c.RR0 * F ** c.beta, c.RR_min), c.RR_max)
    v_alv0 = (c.V_T0 - V_D) * c.RR0
    v_t = V_D + F * v_alv0 / rr
    g_t = _interp(rr, tab_rr, tab_g)
    a = _interp(g_t, tab_g, tab_a)
    k = max(0.0, (v_t - _interp(g_t, tab_g, tab_c)) / a)
    return g_t, k


@kernel
def heart_rate_demand(p_co2, p_o2, fp, hp):
    """H [1/min] = CBF / (CBF_f H_c) (S.39), clipped to [H_min, H_max]."""
    h = cerebral_blood_flow(p_co2, p_o2, fp) / (fp.CBF_f * hp.H_c)
    return min(max(h, hp.H_min), hp.H_max)


@window_kernel
def controller_window(dt, n, x, p_o2_s, p_co2_s, p_o2_a, p_co2_a, o, r, c, fp, hp, V_D,
                      tab_g, tab_rr, tab_a, tab_c, every, r_p, heart, mon):
    """Advance the controller over n steps; fill r_p, heart (n) and mon (5 x n).

    The chemoreflex (demand and targets) is evaluated every ``every`` steps from the window
    start and held between: its inputs are the sensed gases (seconds-long sensor lags) and its
    targets reach the oscillator through the tau_g (5 s) filter, so a 10 ms hold changes
    nothing the loop can see, at a tenth of the cost (multi-rate, issue 16).
    """
    A, h_p, R, A_prev, g_f, k_f = x[0], x[1], x[2], x[3], x[4], x[5]
    smooth = 1.0 - math.exp(-dt / c.tau_g)
    F, g_target, k_target = 1.0, c.g_t_fixed, c.K_ctrl_fixed
    for i in range(n):
        if c.open_loop < 0.5 and i % every == 0:
            F = ventilatory_demand(p_co2_s[i], p_o2_a[i], c)
            g_target, k_target = chemoreflex_targets(F, V_D, c, tab_g, tab_rr, tab_a, tab_c)
        g_f += smooth * (g_target - g_f)
        k_f += smooth * (k_target - k_f)
        R = ramp_update(A, A_prev, R, k_f, dt, r)
        r_p[i] = R
        heart[i] = heart_rate_demand(p_co2_a[i], p_o2_a[i], fp, hp)
        mon[0, i], mon[1, i], mon[2, i], mon[3, i], mon[4, i] = A, h_p, g_f, k_f, F
        A_prev = A
        A, h_p = oscillator_step(A, h_p, g_f, dt, o)
    x[0], x[1], x[2], x[3], x[4], x[5] = A, h_p, R, A_prev, g_f, k_f


class Controller(Block):
    name = "controller"
    input_signal = SENSED_GASES
    output_signal = DRIVE
    monitors = MONITORS
    states = STATES
    param_groups = ("oscillator", "ramp", "chemoreflex", "plant_tables", "cerebral_flow",
                    "heart_rate", "lungs", "initial", "numerics")

    def __init__(self, params, scenario=None):
        super().__init__(params, scenario)
        t = params.plant_tables
        self._tables = tuple(np.array(v, dtype=float) for v in (t.g_t, t.rr, t.vt_a, t.vt_c))
        self._every = max(1, int(round(params.numerics.reflex_every)))

    def initial_state(self) -> dict:
        p = self.params
        c = p.chemoreflex
        g0 = c.g_t_fixed
        k0 = c.K_ctrl_fixed
        x = np.array([p.initial.A, p.initial.h_p, 0.0, p.initial.A, g0, k0])
        return {"x": x}

    def advance(self, k: int, state: dict, u: dict):
        self.check_inputs(u)
        p = self.params
        r_p = np.empty(self.n)
        heart = np.empty(self.n)
        mon = np.empty((len(MONITORS), self.n))
        f = {name: np.ascontiguousarray(u[name], dtype=float) for name in self.input_names}
        controller_window(self.dt, self.n, state["x"], f["p_o2_s"], f["p_co2_s"],
                          f["p_o2_sa_s"], f["p_co2_sa_s"], p.oscillator, p.ramp, p.chemoreflex,
                          p.cerebral_flow, p.heart_rate, p.lungs.V_D, *self._tables,
                          self._every, r_p, heart, mon)
        return {"r_p": r_p, "heart_rate": heart}, mon
