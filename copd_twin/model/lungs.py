"""Lungs: ventilation, alveolar gas, dead space, pulmonary capillary and heart mixing chambers.

Equations S.1-S.15 and S.22 (MODEL_SPEC §2-§5.3). The gas states GAS_STATES:

=============  ====================================================  ==========
V_A            alveolar volume; P_A = E_T (V_A - V_0) + P_L (S.4)   L
f_O2_al/CO2    alveolar mole fractions (wet gas, S.5-S.6)            1
p_O2_cap/CO2   pulmonary capillary partial pressures (S.11, S.14)    mmHg
z_cap          capillary bicarbonate (S.15)                          mol/L
c_*_pv         pulmonary-vein contents, O2 and CO2 / bicarbonate    ml/ml, mol/L
c_*_lv         left-ventricle contents
c_*_rv         right-ventricle contents                              ml/ml, mol/L
f_*_al2 ...    the second ventilated unit's alveolar fractions,      1, mmHg,
z_cap2         capillary pressures and bicarbonate                   mol/L
hpv_1, hpv_2   each unit's hypoxic vasoconstriction state            1
=============  ====================================================  ==========

V_A replaces P_A as the state: S.1 and S.4 give dV_A/dt = P_m Q_A / P_A, so the pleural
pressure enters without its derivative (P_A follows algebraically).
"""

import math

from .gas_laws import co2_dissolved_pressure, co2_total, haldane_co2, o2_content_and_slope
from .jit import inline_kernel, kernel

GAS_STATES = ("V_A", "f_O2_al", "f_CO2_al", "p_O2_cap", "p_CO2_cap", "z_cap",
              "c_O2_pv", "c_CO2_pv", "z_pv", "c_O2_lv", "c_CO2_lv", "z_lv",
              "c_O2_rv", "c_CO2_rv", "z_rv",
              "f_O2_al2", "f_CO2_al2", "p_O2_cap2", "p_CO2_cap2", "z_cap2", "hpv_1", "hpv_2")
N_GAS = len(GAS_STATES)
G_PV = GAS_STATES.index("c_O2_pv")      # first of each chamber's (c_O2, c_CO2, z)
G_LV = GAS_STATES.index("c_O2_lv")
G_RV = GAS_STATES.index("c_O2_rv")
G_U2 = GAS_STATES.index("f_O2_al2")     # the second unit's (f_O2, f_CO2, p_O2, p_CO2, z)
G_HPV = GAS_STATES.index("hpv_1")       # each unit's vasoconstriction state
V_PV_MIN = 10.0                         # ml, floor of the pulmonary-vein mixing volume

# Inspired-gas regimes of S.10, chosen at the start of each step.
EXPIRATION = 0   # q <= 0: f_i = f_al, no convective term
INSPIRATION = 1  # q > 0: f_i = f_d (dead-space gas) or f_m (mouth) per V_i


@kernel
def alveolar_pressure(V_A, P_L, lp):
    """P_A [mmHg] from the alveolar volume [L] and pleural pressure [mmHg] (S.4)."""
    return lp.E_T * (V_A - lp.V_0) + P_L


@kernel
def airway_resistance(V_A, lp):
    """Airway resistance [mmHg s/L]; COPD small-airways law R (1 + alpha (6 - V_A))."""
    return max(lp.R * (1.0 + lp.alpha * (6.0 - V_A)), 1e-3 * lp.R)


@kernel
def max_expiratory_flow(V_A, lp):
    """Ceiling of the expiratory flow [L/s] at V_A [L]: the Starling-resistor law of Pride et al.
    (1967), V'max = (P_el - P_tm') / R_us, with the lung's own recoil P_el = E_T (V_A - V_0).

    The volume offset V_0 is lung without recoil (emphysematous airspace); the airways keep the
    radial traction of the recoiling share f = 1 - V_0 / V_A of the lung. So the airways collapse
    once their transmural pressure falls below P_tm' = (1 - f) P_el, and the upstream segment's
    lumen scales with f, its resistance R_us = R_aw / f^2 (Poiseuille) [CHOICE, docs/model.md].
    V_0 <= 0 (f = 1) is the healthy lung: the ceiling P_el / R_aw binds only at a pleural
    pressure above the mouth's, which the paper's manoeuvre never reaches.
    """
    P_el = lp.E_T * (V_A - lp.V_0)
    if P_el <= 0.0 or V_A <= 0.0:
        return 0.0
    f = min(1.0 - lp.V_0 / V_A, 1.0)
    return P_el * f * f * f / airway_resistance(V_A, lp)


@kernel
def airflow(V_A, P_L, lp):
    """Mouth airflow q [L/s], positive into the lungs (S.3), expiration limited by
    :func:`max_expiratory_flow` (dynamic airway compression)."""
    q = (lp.P_m - alveolar_pressure(V_A, P_L, lp)) / airway_resistance(V_A, lp)
    if q < 0.0:
        return max(q, -max_expiratory_flow(V_A, lp))
    return q


# Plug-flow equilibration (Piiper & Scheid 1981): blood leaving a capillary traversed in plug
# flow is short of alveolar pO2 by exp(-D / (Q beta)) of its initial gap, beta the capacitance
# coefficient: the content-pressure secant between the venous blood that enters and the blood
# that leaves. The capillary state here is one well-mixed pool, which with the same D would be
# short by 1 / (1 + D / (Q beta)): 12 mmHg at rest whatever the alveolar pO2. The pool
# therefore exchanges through the conductance that gives the plug-flow deficit,
# D_eff = Q beta (exp(D / (Q beta)) - 1), at least D (no flow) and at most Q beta
# EQUILIBRATION_CAP (a deficit under 0.5 %), and never faster than MAX_POOL_RATE (the 1 ms RK4
# step is stable below 2780 /s).
EQUILIBRATION_CAP = 200.0
_CAP_RATIO = math.log1p(EQUILIBRATION_CAP)
MAX_POOL_RATE = 1500.0                  # 1/s


@kernel
def o2_conductance(p_O2_cap, p_O2_v, c_O2_v, q_blood, lp, bp):
    """(D_eff [L/s/mmHg], C_O2 [ml/ml], dC_O2/dp [ml/ml/mmHg]) of a capillary pool at
    p_O2_cap [mmHg] perfused at q_blood [L/s] with venous blood at p_O2_v [mmHg], c_O2_v [ml/ml]
    (Piiper-Scheid plug-flow equivalent, above)."""
    c, slope = o2_content_and_slope(p_O2_cap, bp)
    gap = p_O2_cap - p_O2_v
    beta = (c - c_O2_v) / gap if abs(gap) > 1e-3 else slope
    q_beta = max(q_blood, 0.0) * beta
    ratio = lp.D_O2 / q_beta if q_beta > lp.D_O2 / _CAP_RATIO else _CAP_RATIO
    D_eff = max(lp.D_O2, q_beta * math.expm1(ratio))
    return min(D_eff, MAX_POOL_RATE * lp.V_cap * slope), c, slope


@kernel
def hpv_activation(p_O2_al, lp):
    """Hypoxic pulmonary vasoconstriction of a unit, 0 (none) to 1 (maximal), at its alveolar
    pO2 [mmHg]: a Hill curve 1 / (1 + (p / hpv_p50)^hpv_n) (after Marshall et al. 1994, whose
    stimulus mixes alveolar and mixed-venous pO2; here the unit's alveolar pO2 [CHOICE])."""
    return 1.0 / (1.0 + (max(p_O2_al, 0.0) / lp.hpv_p50) ** lp.hpv_n)


@inline_kernel
def perfusion_shares(x, lp):
    """(w_1, w_2) [1]: the two ventilated units' shares of the non-shunt pulmonary flow, their
    baseline shares 1 - q_2, q_2 each narrowed by its vasoconstriction state (x hpv_1, hpv_2)."""
    g1 = (1.0 - lp.q_2) * (1.0 - lp.hpv_max * x[G_HPV])
    g2 = lp.q_2 * (1.0 - lp.hpv_max * x[G_HPV + 1])
    return g1 / (g1 + g2), g2 / (g1 + g2)


@inline_kernel
def mixed_alveolar(x, lp):
    """(F_O2, F_CO2) [1] of the gas the units expire together: their fractions weighted by
    ventilation (1 - v_2, v_2). This is the alveolar gas a capnograph and the dead space see."""
    v = lp.v_2
    return ((1.0 - v) * x[1] + v * x[G_U2]), ((1.0 - v) * x[2] + v * x[G_U2 + 1])


@inline_kernel
def unit_index(u):
    """(index of f_O2_al, index of p_O2_cap) of unit u (0 or 1) in GAS_STATES."""
    return (1, 3) if u == 0 else (G_U2, G_U2 + 2)


@inline_kernel
def unit_fluxes(x, u, w, dry, q_blood, p_O2_v, c_O2_v, lp, bp):
    """(J_O2, J_CO2 [L/s], D_eff, C_O2,cap, dC_O2/dp) of unit u: the fluxes from its capillary
    pool into its alveolar gas (S.5-S.6) through its share w of the membrane. The pool's
    conductances are per capillary volume, so w scales the unit's membrane as its flow; the
    pool is perfused at the whole non-shunt flow's rate q_blood [L/s] per its share."""
    if u == 1 and lp.v_2 == 0.0 and w == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0    # no second unit (q_2 needs v_2): 0 x finite terms
    iF, iP = unit_index(u)
    D_eff, c, slope = o2_conductance(x[iP], p_O2_v, c_O2_v, q_blood, lp, bp)
    return (w * D_eff * (x[iP] - x[iF] * dry), w * lp.D_CO2 * (x[iP + 1] - x[iF + 1] * dry),
            D_eff, c, slope)


@kernel
def gas_exchange(x, dry, q_pa, p_O2_v, lp, bp):
    """(V'O2, V'CO2) [ml/min STPD]: the lungs' O2 uptake and CO2 output across the membranes of
    both units, for gas states ``x``, P_A - p_w = ``dry`` [mmHg], capillary flow q_pa [ml/s]
    and the venous pO2 p_O2_v [mmHg] of the blood entering (x's c_O2_rv)."""
    w1, w2 = perfusion_shares(x, lp)
    q_blood = (1.0 - lp.shunt) * max(q_pa, 0.0) * 1e-3
    J1_O2, J1_CO2, _, _, _ = unit_fluxes(x, 0, w1, dry, q_blood, p_O2_v, x[G_RV], lp, bp)
    J2_O2, J2_CO2, _, _, _ = unit_fluxes(x, 1, w2, dry, q_blood, p_O2_v, x[G_RV], lp, bp)
    return exchange_ml_min(J1_O2 + J2_O2, J1_CO2 + J2_CO2)


@inline_kernel
def exchange_ml_min(J_O2, J_CO2):
    """(V'O2, V'CO2) [ml/min] of the alveolar fluxes J_O2, J_CO2 [L/s] (gas into the alveoli
    positive: the uptake is -J_O2)."""
    return -60000.0 * J_O2, 60000.0 * J_CO2


@inline_kernel
def _alveolar_rhs(x, iF, V_u, q_u, J_O2, J_CO2, f_O2_in, f_CO2_in, dx):
    """A unit's alveolar fractions (S.5-S.6 over its volume V_u [L]): gas enters at q_u [L/s]
    (when positive) with fractions f_in, leaves at its own."""
    f_O2, f_CO2 = x[iF], x[iF + 1]
    J = J_O2 + J_CO2
    q_in = max(q_u, 0.0)
    dx[iF] = (J_O2 + q_in * (f_O2_in - f_O2) - f_O2 * J) / V_u
    dx[iF + 1] = (J_CO2 + q_in * (f_CO2_in - f_CO2) - f_CO2 * J) / V_u


@inline_kernel
def _capillary_rhs(x, iF, iP, D_eff, c_O2_cap, slope, dry, k_flow, c_O2_rv, p_CO2_rv, z_rv,
                   H_rv, lp, bp, dx):
    """A unit's capillary pool (S.11, S.14, S.15 corrected; blood at k_flow [1/s]); returns its
    Haldane CO2 [ml/ml] (:func:`gas_laws.haldane_co2`)."""
    f_O2, f_CO2 = x[iF], x[iF + 1]
    p_O2_cap, p_CO2_cap, z_cap = x[iP], x[iP + 1], x[iP + 2]
    # one content law C_O2 (gas_laws) for the diffusion capacitance and the convective term,
    # so the blood takes up what J_O2 delivers
    dc_O2 = D_eff / lp.V_cap * (f_O2 * dry - p_O2_cap) + k_flow * (c_O2_rv - c_O2_cap)
    dx[iP] = dc_O2 / slope
    D_CO2_b = lp.D_CO2 / bp.molar_volume           # blood-side conductance, mol/s/mmHg
    hydration = bp.delta * bp.r2
    dehydration = bp.delta * bp.l2 * bp.h
    # Haldane: the CO2 that deoxygenated haemoglobin held and oxygenation releases (the pool's
    # own change and what the inflow brought beyond the outflow) goes to the dissolved CO2
    H_cap = haldane_co2(c_O2_cap, bp)
    dH = -bp.haldane * dc_O2 if H_cap > 0.0 else 0.0
    release = k_flow * (H_rv - H_cap) - dH
    dx[iP + 1] = (D_CO2_b / (bp.sigma_CO2 * lp.V_cap) * (f_CO2 * dry - p_CO2_cap)
                  + dehydration / bp.sigma_CO2 * z_cap - hydration * p_CO2_cap
                  + k_flow * (p_CO2_rv - p_CO2_cap)
                  + release / (bp.molar_volume * bp.sigma_CO2))
    dx[iP + 2] = (hydration * bp.sigma_CO2 * p_CO2_cap - dehydration * z_cap
                  + k_flow * (z_rv - z_cap))
    return H_cap


@inline_kernel
def gas_rhs(x, P_L, regime, f_O2_i, f_CO2_i, q_pa, V_pv, q_mv, V_lv, q_tv, V_rv,
            c_O2_ret, c_CO2_ret, z_ret, p_O2_rv, lp, bp, dx):
    """Derivatives ``dx`` of the gas states ``x`` (GAS_STATES order); returns the alveolar
    fluxes (J_O2, J_CO2) [L/s] of both units (:func:`gas_exchange` at ``x``).

    Inputs held over the step: P_L [mmHg]; regime and inspired fractions f_i (S.10); mean flows
    q_pa (capillary), q_mv (into LV), q_tv (into RV) [ml/s]; mean pulmonary-vein (stressed)
    and ventricular volumes [ml]; systemic venous return contents (after the venous delay)
    [ml/ml, mol/L]; the pO2 [mmHg] of the RV blood (x's c_O2_rv) entering the capillaries.

    Two ventilated units share the alveolar volume by their ventilation shares (1 - v_2, v_2)
    and the non-shunt flow by their perfusion shares (:func:`perfusion_shares`); each unit's
    airflow keeps its volume at its share of V_A, v_u (q + J) - J_u, so the gas the units
    exchange and inspire is conserved. The shunt share of q_pa passes with mixed venous blood
    (docs/model.md, gas exchange).
    """
    V_A = x[0]
    c_O2_rv, c_CO2_rv, z_rv = x[G_RV], x[G_RV + 1], x[G_RV + 2]
    P_A = alveolar_pressure(V_A, P_L, lp)
    q = airflow(V_A, P_L, lp)
    dry = P_A - lp.p_w
    q_blood = (1.0 - lp.shunt) * max(q_pa, 0.0) * 1e-3    # L/s through the ventilated units
    k_flow = q_blood / lp.V_cap                            # 1/s
    p_CO2_rv = co2_dissolved_pressure(c_CO2_rv, z_rv, c_O2_rv, bp)
    H_rv = haldane_co2(c_O2_rv, bp)
    w1, w2 = perfusion_shares(x, lp)
    v1, v2 = 1.0 - lp.v_2, lp.v_2
    J1_O2, J1_CO2, D1, c1, s1 = unit_fluxes(x, 0, w1, dry, q_blood, p_O2_rv, c_O2_rv, lp, bp)
    J2_O2, J2_CO2, D2, c2, s2 = unit_fluxes(x, 1, w2, dry, q_blood, p_O2_rv, c_O2_rv, lp, bp)
    J = J1_O2 + J1_CO2 + J2_O2 + J2_CO2
    dx[0] = lp.P_m * (q + J) / P_A                 # S.1 with S.4, S.2
    # what enters a unit: the inspired (dead-space or mouth) gas while breathing in (S.10),
    # the other unit's gas when the units trade gas while breathing out
    inspiring = regime == INSPIRATION and q > 0.0
    _alveolar_rhs(x, 1, v1 * V_A, v1 * (q + J) - J1_O2 - J1_CO2, J1_O2, J1_CO2,
                  f_O2_i if inspiring else x[G_U2], f_CO2_i if inspiring else x[G_U2 + 1], dx)
    H1 = _capillary_rhs(x, 1, 3, D1, c1, s1, dry, k_flow, c_O2_rv, p_CO2_rv, z_rv, H_rv, lp,
                        bp, dx)
    H2 = 0.0
    if v2 > 0.0:
        _alveolar_rhs(x, G_U2, v2 * V_A, v2 * (q + J) - J2_O2 - J2_CO2, J2_O2, J2_CO2,
                      f_O2_i if inspiring else x[1], f_CO2_i if inspiring else x[2], dx)
        H2 = _capillary_rhs(x, G_U2, G_U2 + 2, D2, c2, s2, dry, k_flow, c_O2_rv, p_CO2_rv,
                            z_rv, H_rv, lp, bp, dx)
    else:
        for j in range(G_U2, G_U2 + 5):
            dx[j] = 0.0
    # vasoconstriction follows each unit's alveolar pO2 with the lag tau_hpv
    dx[G_HPV] = (hpv_activation(x[1] * dry, lp) - x[G_HPV]) / lp.tau_hpv
    dx[G_HPV + 1] = (hpv_activation(x[G_U2] * dry, lp) - x[G_HPV + 1]) / lp.tau_hpv

    # Mixing chambers (S.22). The pulmonary veins mix the units' capillary outflows and the
    # shunt in their stressed volume C_pv P_pv [CHOICE; the spec passes it through]: the
    # capillary outflow swings with the pulsatile q_pa, and a pass-through would hand the LV,
    # which fills at q_mv, blood of other moments in the beat than the capillary released
    # (~1 % of the O2 uptake). CO2 leaves the capillary as dissolved plus bicarbonate plus
    # Haldane CO2, the content the capillary conserves.
    s = lp.shunt
    c_O2_cap = (1.0 - s) * (w1 * c1 + w2 * c2) + s * c_O2_rv
    c_CO2_cap = ((1.0 - s) * (w1 * (co2_total(x[4], x[5], bp) + H1)
                              + w2 * (co2_total(x[G_U2 + 3], x[G_U2 + 4], bp) + H2))
                 + s * c_CO2_rv)
    z_cap = (1.0 - s) * (w1 * x[5] + w2 * x[G_U2 + 4]) + s * z_rv
    k_pv = max(q_pa, 0.0) / max(V_pv, V_PV_MIN)
    c_O2_pv, c_CO2_pv, z_pv = x[G_PV], x[G_PV + 1], x[G_PV + 2]
    dx[G_PV] = k_pv * (c_O2_cap - c_O2_pv)
    dx[G_PV + 1] = k_pv * (c_CO2_cap - c_CO2_pv)
    dx[G_PV + 2] = k_pv * (z_cap - z_pv)
    k_lv = max(q_mv, 0.0) / V_lv
    dx[G_LV] = k_lv * (c_O2_pv - x[G_LV])
    dx[G_LV + 1] = k_lv * (c_CO2_pv - x[G_LV + 1])
    dx[G_LV + 2] = k_lv * (z_pv - x[G_LV + 2])
    k_rv = max(q_tv, 0.0) / V_rv
    dx[G_RV] = k_rv * (c_O2_ret - c_O2_rv)
    dx[G_RV + 1] = k_rv * (c_CO2_ret - c_CO2_rv)
    dx[G_RV + 2] = k_rv * (z_ret - z_rv)
    return J1_O2 + J2_O2, J1_CO2 + J2_CO2


@kernel
def inspired_gas(q, V_i, f_O2_al, f_CO2_al, f_O2_d, f_CO2_d, f_O2_m, f_CO2_m, lp):
    """(regime, f_O2,i, f_CO2,i) of S.10 for a step starting with airflow q [L/s]; the mouth
    gas f_O2,m, f_CO2,m [1] is the scenario's (or the driven) inspired gas.

    Inspiration draws dead-space gas until V_D has been inspired, then mouth gas; expiration
    has no convective term (f_i = f_al).
    """
    if q <= 0.0:
        return EXPIRATION, f_O2_al, f_CO2_al
    if V_i > lp.V_D:
        return INSPIRATION, f_O2_m, f_CO2_m
    return INSPIRATION, f_O2_d, f_CO2_d
