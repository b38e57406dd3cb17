"""The circulation block: valve law, analytic Jacobian, invariants, accuracy against Radau."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from copd_twin.model import circulation as cv
from copd_twin.model.actuator import elastance
from copd_twin.model.params import Circulation, Heart, Initial

C = Circulation()
H = Heart()
INI = Initial()
Y0 = np.array([INI.P_sa, INI.P_sv, INI.P_pa, INI.P_pv, INI.V_lv, INI.V_rv])


def test_valve_law_open_closed_and_conductance():
    q, g = cv.valve(-10.0, C)                 # closed: leak through R_v,c
    assert q == pytest.approx(-10.0 / C.R_v_closed) and g == 1 / C.R_v_closed
    q, g = cv.valve(5.0, C)                   # open: R = R_v,o + exp(-2 dp)
    assert q == pytest.approx(5.0 / (C.R_v_open + math.exp(-10.0)))
    h = 1e-7
    fd = (cv.valve(1.0 + h, C)[0] - cv.valve(1.0 - h, C)[0]) / (2 * h)
    assert cv.valve(1.0, C)[1] == pytest.approx(fd, rel=1e-6)


def _rhs(y, e_lv, e_rv, tau=1.0):
    q, g, f = np.zeros(6), np.zeros(6), np.zeros(6)
    cv.cv_flows(y, e_lv, e_rv, tau, C, q, g)
    cv.cv_rhs(q, C, f)
    return f


def test_analytic_jacobian_matches_finite_differences():
    y = Y0 + np.array([5.0, 0.0, 3.0, 0.0, -60.0, -10.0])
    q, g = np.zeros(6), np.zeros(6)
    cv.cv_flows(y, 0.6, 2.0, 1.0, C, q, g)
    m = np.zeros((6, 6))
    hg = 1.0
    cv._stage_matrix(g, 0.6, 2.0, hg, C, m)
    jac = (np.eye(6) - m) / hg
    for j in range(6):
        d = np.zeros(6)
        d[j] = 1e-6 * max(1.0, abs(y[j]))
        fd = (_rhs(y + d, 0.6, 2.0) - _rhs(y - d, 0.6, 2.0)) / (2 * d[j])
        np.testing.assert_allclose(jac[:, j], fd, rtol=1e-5, atol=1e-8)


def _run_ros2(y0, t_end, h, hr=64.0):
    ws = cv.Workspace()
    y = y0.copy()
    period = 60.0 / hr
    n = int(round(t_end / h))
    out = np.empty((n + 1, 6))
    out[0] = y
    for i in range(n):
        theta = ((i + 0.5) * h / period) % 1.0
        qm = np.zeros(6)
        cv.cv_step(y, elastance(theta, H.E_D_l, H.E_s_l, H), elastance(theta, H.E_D_r, H.E_s_r, H),
                   1.0, h, C, qm, ws.q, ws.g, ws.k1, ws.k2, ws.y1, ws.m, ws.piv)
        out[i + 1] = y
    return out


def test_ros2_conserves_stressed_volume():
    out = _run_ros2(Y0, 2.0, 1e-3)
    caps = np.array([C.C_sa, C.C_sv, C.C_pa, C.C_pv])
    vol = out[:, :4] @ caps + out[:, 4] + out[:, 5]
    assert np.ptp(vol) < 1e-8 * vol[0]


def test_ros2_at_1ms_matches_radau_over_ten_beats():
    """Reference: Radau (rtol 1e-9) on the same equations with continuous elastance."""
    period = 60.0 / 64.0

    def f(t, y):
        theta = (t / period) % 1.0
        return _rhs(y, elastance(theta, H.E_D_l, H.E_s_l, H), elastance(theta, H.E_D_r, H.E_s_r, H))

    t_end = 10 * period
    ref = solve_ivp(f, (0, t_end), Y0, method="Radau", rtol=1e-9, atol=1e-9, max_step=1e-3,
                    t_eval=np.arange(0, t_end, 1e-3)[:-1])
    ours = _run_ros2(Y0, t_end, 1e-3)[: ref.t.size]
    p_sa_ref, p_sa = ref.y[0][-940:], ours[-940:, 0]           # the last beat
    assert abs(p_sa.mean() - p_sa_ref.mean()) < 0.05             # mmHg
    assert abs(p_sa.max() - p_sa_ref.max()) < 0.3
    assert abs(p_sa.min() - p_sa_ref.min()) < 0.3
    assert np.max(np.abs(ours[-940:, 2] - ref.y[2][-940:])) < 1.0  # P_pa waveform, mmHg
