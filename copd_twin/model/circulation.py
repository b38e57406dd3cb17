"""Circulation: six compartments joined by four valves (S.16-S.19), solved by a Rosenbrock step.

Loop: LV -(aortic valve)-> sa -(R_s/tau)-> sv -(tricuspid)-> RV -(pulmonary valve)-> pa
-(R_pa)-> pv -(mitral)-> LV.  States ``y`` (CV_STATES): P_sa, P_sv, P_pa, P_pv [mmHg],
V_lv, V_rv [ml]. Inputs held over a step: ventricular elastances E_lv, E_rv [mmHg/ml] and the
vasodilation factor tau [1]. Flows in ml/s.

An open valve couples a ventricle to its artery with a time constant of 0.3-0.8 ms, so explicit
methods need steps below 0.2 ms. The two-stage L-stable Rosenbrock method ROS2 (Verwer et al.,
SIAM J. Sci. Comput. 20, 1999) with the analytic Jacobian integrates it accurately at 1 ms.
"""

import math

import numpy as np

from .jit import inline_kernel, kernel

CV_STATES = ("P_sa", "P_sv", "P_pa", "P_pv", "V_lv", "V_rv")
FLOWS = ("q_av", "q_sa", "q_tv", "q_pvv", "q_pa", "q_mv")
N_CV = 6

GAMMA = 1.0 + 1.0 / math.sqrt(2.0)  # ROS2 stage coefficient (L-stable choice)
_EXP_MAX = 50.0                     # clip of the valve-law exponent (closed valve beyond it)


@kernel
def closed_below(c):
    """dp [mmHg] below which R_v,o + exp(-slope dp) >= R_v,c for sure: the valve is closed and
    :func:`valve` need not evaluate its exponential (about half the valves at any time). A
    margin of 1e-6 mmHg over the exact threshold -ln(R_v,c - R_v,o) / slope keeps the result
    bit for bit that of the full formula (the rounding of exp is ~1e-16 of it)."""
    span = c.R_v_closed - c.R_v_open
    if span <= 0.0:
        return math.inf                       # R_v,o >= R_v,c: always the closed branch
    return -math.log(span) / c.valve_slope - 1e-6


@kernel
def valve(dp, c, dp_closed=-math.inf):
    """Valve flow q = dp / R_v(dp) [ml/s] and conductance dq/d(dp) [ml/s/mmHg] (S.17).

    R_v = min(R_v,o + exp(-slope dp), R_v,c): open for dp > 0, leaking dp / R_v,c when closed.
    ``dp_closed``: :func:`closed_below` of ``c``, where the caller has it (a shortcut only).
    """
    if dp < dp_closed:
        return dp / c.R_v_closed, 1.0 / c.R_v_closed
    e = math.exp(min(-c.valve_slope * dp, _EXP_MAX))
    r = c.R_v_open + e
    if r >= c.R_v_closed:
        return dp / c.R_v_closed, 1.0 / c.R_v_closed
    return dp / r, 1.0 / r + dp * c.valve_slope * e / (r * r)


@inline_kernel
def ventricular_pressures(y, e_lv, e_rv, c):
    """P_lv, P_rv [mmHg] from volumes and elastances (S.19)."""
    return e_lv * (y[4] - c.V_lv_d), e_rv * (y[5] - c.V_rv_d)


@inline_kernel
def cv_flows(y, e_lv, e_rv, tau, c, q, g, dp_closed=-math.inf):
    """Fill ``q`` with the six flows (FLOWS order) and ``g`` with their conductances."""
    P_sa, P_sv, P_pa, P_pv = y[0], y[1], y[2], y[3]
    P_lv, P_rv = ventricular_pressures(y, e_lv, e_rv, c)
    q[0], g[0] = valve(P_lv - P_sa, c, dp_closed)
    g[1] = tau / c.R_s
    q[1] = g[1] * (P_sa - P_sv)
    q[2], g[2] = valve(P_sv - P_rv, c, dp_closed)
    q[3], g[3] = valve(P_rv - P_pa, c, dp_closed)
    g[4] = 1.0 / c.R_pa
    q[4] = g[4] * (P_pa - P_pv)
    q[5], g[5] = valve(P_pv - P_lv, c, dp_closed)


@inline_kernel
def cv_rhs(q, c, f):
    """State derivatives ``f`` (CV_STATES order) from the flows ``q`` (S.18 and volume balance)."""
    q_av, q_sa, q_tv, q_pvv, q_pa, q_mv = q[0], q[1], q[2], q[3], q[4], q[5]
    f[0] = (q_av - q_sa) / c.C_sa
    f[1] = (q_sa - q_tv) / c.C_sv
    f[2] = (q_pvv - q_pa) / c.C_pa
    f[3] = (q_pa - q_mv) / c.C_pv
    f[4] = q_mv - q_av
    f[5] = q_tv - q_pvv


@inline_kernel
def _stage_matrix(g, e_lv, e_rv, hg, c, m):
    """m = I - h gamma J, with J the analytic Jacobian of cv_rhs(cv_flows(y))."""
    m[:, :] = 0.0
    # dq_k / dy as (column, value) pairs per flow; rows of J follow cv_rhs.
    g_av, g_sa, g_tv, g_pvv, g_pa, g_mv = g[0], g[1], g[2], g[3], g[4], g[5]
    inv_c = (1.0 / c.C_sa, 1.0 / c.C_sv, 1.0 / c.C_pa, 1.0 / c.C_pv)
    # q_av = G(P_lv - P_sa): d/dV_lv = g_av e_lv, d/dP_sa = -g_av
    # q_sa: d/dP_sa = g_sa, d/dP_sv = -g_sa
    # q_tv: d/dP_sv = g_tv, d/dV_rv = -g_tv e_rv
    # q_pvv: d/dV_rv = g_pvv e_rv, d/dP_pa = -g_pvv
    # q_pa: d/dP_pa = g_pa, d/dP_pv = -g_pa
    # q_mv: d/dP_pv = g_mv, d/dV_lv = -g_mv e_lv
    # row P_sa: (q_av - q_sa)/C_sa
    m[0, 0] = -(-g_av - g_sa) * inv_c[0]
    m[0, 1] = -(g_sa) * inv_c[0]
    m[0, 4] = -(g_av * e_lv) * inv_c[0]
    # row P_sv: (q_sa - q_tv)/C_sv
    m[1, 0] = -(g_sa) * inv_c[1]
    m[1, 1] = -(-g_sa - g_tv) * inv_c[1]
    m[1, 5] = -(g_tv * e_rv) * inv_c[1]
    # row P_pa: (q_pvv - q_pa)/C_pa
    m[2, 2] = -(-g_pvv - g_pa) * inv_c[2]
    m[2, 3] = -(g_pa) * inv_c[2]
    m[2, 5] = -(g_pvv * e_rv) * inv_c[2]
    # row P_pv: (q_pa - q_mv)/C_pv
    m[3, 2] = -(g_pa) * inv_c[3]
    m[3, 3] = -(-g_pa - g_mv) * inv_c[3]
    m[3, 4] = -(g_mv * e_lv) * inv_c[3]
    # row V_lv: q_mv - q_av
    m[4, 0] = -(g_av)
    m[4, 3] = -(g_mv)
    m[4, 4] = -(-g_mv * e_lv - g_av * e_lv)
    # row V_rv: q_tv - q_pvv
    m[5, 1] = -(g_tv)
    m[5, 2] = -(g_pvv)
    m[5, 5] = -(-g_tv * e_rv - g_pvv * e_rv)
    for i in range(N_CV):
        for j in range(N_CV):
            m[i, j] *= hg
        m[i, i] += 1.0


@inline_kernel
def _lu_factor(m, piv):
    """In-place LU of m = I - h gamma J, without pivoting.

    J is compartmental (non-negative off-diagonal entries, flows conserve volume), so m is a
    non-singular M-matrix and Gaussian elimination without pivoting is stable. ``piv`` is kept
    for the calling convention.
    """
    n = N_CV                  # a constant trip count: the loops unroll
    for k in range(n):
        piv[k] = k
        inv = 1.0 / m[k, k]
        for i in range(k + 1, n):
            mik = m[i, k]
            if mik != 0.0:
                mik *= inv
                m[i, k] = mik
                for j in range(k + 1, n):
                    m[i, j] -= mik * m[k, j]


@inline_kernel
def _lu_solve(m, piv, b):
    """Solve m x = b in place (b becomes x) with the factors of _lu_factor."""
    n = N_CV                  # a constant trip count: the loops unroll
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= m[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= m[i, j] * b[j]
        b[i] = s / m[i, i]


class Workspace:
    """Scratch arrays of the circulation step (allocated once per block, not per step)."""

    def __init__(self):
        self.q = np.zeros(N_CV)
        self.g = np.zeros(N_CV)
        self.f = np.zeros(N_CV)
        self.k1 = np.zeros(N_CV)
        self.k2 = np.zeros(N_CV)
        self.y1 = np.zeros(N_CV)
        self.m = np.zeros((N_CV, N_CV))
        self.piv = np.zeros(N_CV, dtype=np.int64)


@inline_kernel
def cv_step(y, e_lv, e_rv, tau, h, c, q_mean, q, g, k1, k2, y1, m, piv, dp_closed=-math.inf):
    """Advance ``y`` in place by h [s] with ROS2; add the step-mean flows to ``q_mean``.

    ROS2: (I - gamma h J) k1 = f(y);  (I - gamma h J) k2 = f(y + h k1) - 2 k1;
    y_new = y + h (3 k1 + k2) / 2.  The step-mean flows are the trapezoid of the flows at y and
    at the stage point y + h k1 (an L-stable predictor of y_new; both are evaluated anyway).
    """
    cv_flows(y, e_lv, e_rv, tau, c, q, g, dp_closed)
    for j in range(N_CV):
        q_mean[j] += 0.5 * q[j]
    cv_rhs(q, c, k1)
    _stage_matrix(g, e_lv, e_rv, GAMMA * h, c, m)
    _lu_factor(m, piv)
    _lu_solve(m, piv, k1)
    for j in range(N_CV):
        y1[j] = y[j] + h * k1[j]
    cv_flows(y1, e_lv, e_rv, tau, c, q, g, dp_closed)
    for j in range(N_CV):
        q_mean[j] += 0.5 * q[j]
    cv_rhs(q, c, k2)
    for j in range(N_CV):
        k2[j] -= 2.0 * k1[j]
    _lu_solve(m, piv, k2)
    for j in range(N_CV):
        y[j] += h * (1.5 * k1[j] + 0.5 * k2[j])
