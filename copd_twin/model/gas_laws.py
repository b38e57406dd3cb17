"""Blood-gas dissociation laws shared by every block that converts contents and pressures.

Symbols (MODEL_SPEC §4, paper S.12-S.13):

=========  ==============================================  =====================
g(p)       Ellwein O2 content  K_O2 (1 - exp(-k_O2 p))^2   ml O2 (STPD) / ml blood
g'(p)      dg/dp                                           ml/ml per mmHg
c_CO2(p)   Ellwein CO2 content  K_CO2 p + k_CO2            ml CO2 (STPD) / ml blood
z_eq(p)    bicarbonate in equilibrium with p_CO2 at fixed  mol/L
           pH: r2 sigma_CO2 p / (l2 h)
f~(p)      Ben-Tal MWC haemoglobin saturation (S.12)       1
=========  ==============================================  =====================

Every function takes the parameter tuple ``b`` (:class:`copd_twin.model.params.Blood`).
"""

import math

from .jit import kernel


@kernel
def o2_content(p, b):
    """Ellwein O2 content g(p) [ml/ml] at O2 partial pressure p [mmHg]."""
    s = 1.0 - math.exp(-b.k_O2 * max(p, 0.0))
    return b.K_O2 * s * s


@kernel
def o2_content_slope(p, b):
    """g'(p) [ml/ml/mmHg], the slope of the Ellwein O2 curve."""
    e = math.exp(-b.k_O2 * max(p, 0.0))
    return 2.0 * b.K_O2 * b.k_O2 * e * (1.0 - e)


@kernel
def o2_content_and_slope(p, b):
    """(g(p), g'(p)) sharing one exponential: the capillary equation needs both."""
    e = math.exp(-b.k_O2 * max(p, 0.0))
    s = 1.0 - e
    return b.K_O2 * s * s, 2.0 * b.K_O2 * b.k_O2 * e * s


@kernel
def o2_pressure(c, b):
    """Inverse of g: O2 partial pressure [mmHg] of content c [ml/ml] (clipped to the curve)."""
    r = math.sqrt(min(max(c, 0.0), b.K_O2 * 0.999999999) / b.K_O2)
    return -math.log(1.0 - r) / b.k_O2


@kernel
def co2_content(p, b):
    """Ellwein CO2 content [ml/ml] at CO2 partial pressure p [mmHg]."""
    return b.K_CO2 * p + b.k_CO2


@kernel
def co2_pressure(c, b):
    """CO2 partial pressure [mmHg] of CO2 content c [ml/ml]."""
    return (c - b.k_CO2) / b.K_CO2


@kernel
def hco3_equilibrium(p_co2, b):
    """Bicarbonate z_eq [mol/L] in equilibrium with p_CO2 [mmHg] at pH fixed by h."""
    return b.r2 * b.sigma_CO2 * p_co2 / (b.l2 * b.h)


@kernel
def mwc_saturation(p, b):
    """Ben-Tal MWC saturation f~(p) [1] (S.12); P50 = 25.5 mmHg."""
    a = b.K_T * b.sigma_O2 * max(p, 0.0)
    c = b.K_R * b.sigma_O2 * max(p, 0.0)
    num = b.L * a * (1.0 + a) ** 3 + c * (1.0 + c) ** 3
    den = b.L * (1.0 + a) ** 4 + (1.0 + c) ** 4
    return num / den


@kernel
def mwc_saturation_slope(p, b):
    """df~/dp [1/mmHg] of the MWC saturation (quotient rule, MODEL_SPEC §4)."""
    ka = b.K_T * b.sigma_O2
    kr = b.K_R * b.sigma_O2
    a = ka * max(p, 0.0)
    c = kr * max(p, 0.0)
    a2 = (1.0 + a) * (1.0 + a)           # powers by products: this sits in the inner loop
    c2 = (1.0 + c) * (1.0 + c)
    a3 = a2 * (1.0 + a)
    c3 = c2 * (1.0 + c)
    g = b.L * a * a3 + c * c3
    h = b.L * a3 * (1.0 + a) + c3 * (1.0 + c)
    dg = b.L * ka * a2 * (1.0 + 4.0 * a) + kr * c2 * (1.0 + 4.0 * c)
    dh = 4.0 * (b.L * ka * a3 + kr * c3)
    return (dg * h - g * dh) / (h * h)


@kernel
def cerebral_blood_flow(p_co2, p_o2, m):
    """Milhorn cerebral blood flow [ml/min] from arterial p_CO2, p_O2 [mmHg] (S.39, §9 reading).

    CBF = CBF_0 + W [poly(clip(p_CO2)) + f max(0, g - p_O2)^s], ``m`` is
    :class:`copd_twin.model.params.CerebralFlow`.
    """
    p = min(max(p_co2, m.p_co2_min), m.p_co2_max)
    poly = ((((m.h1 * p + m.i1) * p + m.j1) * p + m.p1) * p + m.q1) * p + m.r1
    hypoxic = m.f * max(0.0, m.g - p_o2) ** m.s
    return max(m.CBF_0 + m.W * (poly + hypoxic), m.CBF_min)
