"""High-accuracy reference solution of the whole model as ONE right-hand side.

Used by the tests to bound the error of the composed loop (:mod:`copd_twin.model.loop`): the
four blocks exchange signals once per 1 s window and each integrates its own states with a
fixed 1 ms step, holding its inputs over the step; here all continuous states of all blocks
form one vector, integrated by an adaptive embedded Runge-Kutta method with every coupling
evaluated at every stage.

Method
------
* Dormand-Prince 5(4) with FSAL inside each grid interval (Dormand & Prince, J. Comput. Appl.
  Math. 6, 19-26, 1980), error estimate of the embedded 4th-order solution, max-norm over the
  components with scale ``atol_i + rtol max(|y_i|, |y_new_i|)``, and the PI step-size control
  of Hairer, Norsett & Wanner (Solving ODEs I, 2nd ed., §II.4 and §IV.2: code DOPRI5, beta =
  0.04, safety 0.9, step ratio in [0.2, 10]). Default ``rtol = 1e-7``; ``atol`` = ``rtol``
  times a typical magnitude of each state (ATOL_SCALE).
* The integrator always lands on the sampling grid t_i = i dt (dt = params.numerics.dt,
  1 ms) and splits each interval into equal substeps no longer than the controller proposes;
  k1 is re-evaluated at each grid point (the held inputs change there).
* Stiffness: the spec estimates open-valve time constants of 0.3-0.8 ms from R_v,o = 0.001,
  but with the valve law R_v = R_v,o + exp(-2 dP) the open valves run at dP of 1-3 mmHg, where
  exp(-2 dP) dominates R_v,o; the eigenvalues of the circulation Jacobian along a resting run
  go down to about -1230 1/s (tau = 0.8 ms; below -1000 1/s for ~6 % of the time). DOPRI5's
  real stability interval is about [-3.3, 0], so h = 1 ms (h lambda = -1.2) is stable; at
  rtol = 1e-7 about 80-85 % of the grid intervals take one step and the rest two or three
  (1.2 steps per ms on average; 1.7 at rtol = 1e-9), i.e. the steps are limited by the grid
  and by accuracy, never by stability (``reference.steps``, ``trace.solver``).

State vector (STATES)
---------------------
continuous (ODE, integrated by DOPRI5): the gas states of :data:`lungs.GAS_STATES`, the
circulation :data:`circulation.CV_STATES`, muscle x_m [m], cardiac phase theta [1],
oscillator A and h_p [1], brain contents c_O2_B, c_CO2_B [ml/ml], the cumulative systemic
volume Q [ml], and two per-interval quadratures (volumes through the aortic valve and the
pulmonary bed) that give step-mean flows for the monitors (excluded from error control).

discrete, updated at the grid points exactly as in the blocks, by the blocks' own code:

* controller (ramp R_p with the previous-sample A, smoothed g_t / K_ctrl filter, chemoreflex
  demand, heart-rate demand): :func:`controller.controller_window` itself, called with
  n = 1 on the controller's state with A, h_p set from the reference; its own RK4 step of the
  oscillator is discarded (A, h_p are DOPRI5 states).
* actuator (heart rate in effect with the beat latch, spirometry phase and R_p override,
  vasodilation): :func:`actuator.actuator_window` with n = 1 on the actuator's state with
  x_m, theta set from the reference; its muscle/phase update is discarded. At the theta wrap
  (decided on the DOPRI5 theta after the interval) the heart rate in effect takes the demand
  of that step, as in the actuator.
* process: the inspired volume V_i (+ q dt while q > 0, reset otherwise), the dead-space latch
  f_d and the inspired-gas regime of S.10, chosen from the airflow at the interval start and
  held (the process_window logic; these are not separate kernels there, so they are
  re-stated here, DISCRETE).

What is shared with the composed loop
-------------------------------------
All physics: :func:`lungs.gas_rhs`, :func:`circulation.cv_flows` / :func:`~circulation.cv_rhs`
/ :func:`~circulation.ventricular_pressures`, :func:`controller.oscillator_rhs`, the whole
controller and actuator discrete logic (above), :func:`actuator.elastance`,
:func:`transport.tissue_outflow`, :func:`~transport.ring_push`, :func:`~transport.ring_lookup`,
the dissociation laws and the cerebral blood flow of :mod:`gas_laws`, the initial conditions and
delay histories of :meth:`process.Process.initial_state`, ``Controller.initial_state`` and
``Actuator.initial_state``. The only equations written here are one-liners with no kernel of
their own: the muscle ODE dx_m/dt = -k1 x_m + k2 R_p (S.37; the actuator uses its exact
solution), P_L = P_m - P_L0 - k_p x_m (S.38), dtheta/dt = H/60 (S.40), the brain balances
V dc/dt = +-M + q_B (c_Sa - c) (spec §8; :func:`transport.brain_step` is their exact solution
with c_Sa held) and the brain's initial contents (two lines of ``Process.initial_state``, which
returns the brain already advanced by one window). The sensor is :func:`sensor.sense` itself.

What is NOT shared (the composed loop's approximations that this reference removes)
-------------------------------------------------------------------------------------
* Inputs held over a 1 ms step: the process gets P_L and E_lv, E_rv at the step midpoint and
  the gases see step-mean flows; here P_L follows x_m(t), the elastances theta(t) and the flows
  the circulation state at every stage.
* Splitting: circulation by ROS2 then gases by RK4 (then muscle, oscillator, brain in their own
  blocks); here all states advance together with one error control.
* Arterial delay (S.23): the composed loop reads the next window's arterial contents from a
  look-ahead with the cumulative volume extrapolated by the last window's mean flow; here the
  arterial contents at time t are the LV outflow contents where the cumulative volume equals
  Q(t) - V_del_a, with Q(t) the actual integral of q_sa (the venous return likewise with
  V_del_v, from the tissue outflow at the tissue flow q_tis, here an ODE state). The
  histories are sampled on the grid and interpolated linearly (ring_lookup); the delays
  (16-22 s) are far longer than a step, so no lookup ever needs the current interval.
* Brain: exact exponential steps with held arterial contents vs. ODE states here.
* Sensed values: the blocks sample the signals at step midpoints, the reference at the grid
  points where the discrete updates happen (a 0.5 ms shift of inputs to a 2 s filter).

Units as in the model: s, mmHg, L (gas), ml (blood), ml/ml contents, mol/L bicarbonate.

Monitors and Trace
------------------
:func:`reference_run` returns a :class:`loop.Trace` with the series of the composed loop
(``process.*``, ``actuator.*``, ``controller.*`` monitors and the ``signals.*`` of the four
loop signals), sampled at each grid point t_i (state at the interval start, like the blocks'
monitors), flows q_av, q_sa, q_pa as interval means, so :func:`copd_twin.measures.tpss.tpss` and
:func:`copd_twin.measures.spirometry.spirometry` work on it unchanged; plus ``reference.steps`` and
``reference.rejected`` (DOPRI5 steps per interval) and a ``solver`` summary attribute.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from . import circulation as cv
from . import jit
from .actuator import MONITORS as ACT_MONITORS
from .actuator import Actuator, actuator_window, elastance
from .controller import MONITORS as CTRL_MONITORS
from .controller import Controller, controller_window, oscillator_rhs
from .gas_laws import (co2_pressure, hco3_equilibrium, mwc_saturation,
                       o2_pressure)
from .jit import kernel
from .lungs import (G_U2, GAS_STATES, N_GAS, airflow, alveolar_pressure, gas_exchange, gas_rhs,
                    inspired_gas, mixed_alveolar, perfusion_shares)
from .loop import Trace
from .params import Params
from .process import I_CV as P_I_CV
from .process import I_FD as P_I_FD
from .process import I_VI as P_I_VI
from .process import MONITORS as PROC_MONITORS
from .process import Process
from .scenario import Scenario
from .sensor import sense
from .signals import LOOP
from .transport import COL_LV, COL_TISSUE, brain_flow, ring_lookup, ring_push, tissue_outflow

# ---------------------------------------------------------------------------------------------
# State layout
STATES = GAS_STATES + cv.CV_STATES + ("x_m", "theta", "A", "h_p", "c_O2_B", "c_CO2_B", "q_tis",
                                      "Q", "V_av", "V_pa")
NY = len(STATES)
I_CV = N_GAS
G_FO2, G_FCO2 = GAS_STATES.index("f_O2_al"), GAS_STATES.index("f_CO2_al")
G_PO2_CAP, G_PCO2_CAP = GAS_STATES.index("p_O2_cap"), GAS_STATES.index("p_CO2_cap")
G_LV = GAS_STATES.index("c_O2_lv")            # c_O2_lv, c_CO2_lv, z_lv
G_RV = GAS_STATES.index("c_O2_rv")            # c_O2_rv, c_CO2_rv, z_rv
assert GAS_STATES[0] == "V_A" and GAS_STATES[G_LV:G_LV + 3] == ("c_O2_lv", "c_CO2_lv", "z_lv")
I_XM = I_CV + cv.N_CV
I_TH, I_A, I_HP, I_B, I_QT, I_Q, I_VAV, I_VPA = (I_XM + 1, I_XM + 2, I_XM + 3, I_XM + 4,
                                                I_XM + 6, I_XM + 7, I_XM + 8, I_XM + 9)

# Typical magnitude of each state: atol = rtol * scale. Q is controlled absolutely (atol 1e-6 ml,
# no relative part: it grows without bound); the two quadratures are not error-controlled.
ATOL_SCALE = np.array(
    [1.0, 0.1, 0.05, 100.0, 40.0, 0.03, 0.2, 0.5, 0.03, 0.2, 0.5, 0.03, 0.2, 0.5, 0.03]  # gases
    + [0.1, 0.05, 100.0, 40.0, 0.03, 1.0, 1.0]                                 # unit 2, HPV
    + [100.0, 10.0, 20.0, 10.0, 100.0, 100.0]                                  # circulation
    + [0.5, 1.0, 0.5, 0.5, 0.2, 0.5, 100.0])                                   # x_m .. q_tis

# Discrete states of the process (controller and actuator keep their block state layouts).
DISCRETE = ("V_i", "f_O2_d", "f_CO2_d")
D_VI, D_FD = 0, 1
# Rows of the one-sample signal scratch passed to the blocks' kernels.
IO_P_O2_S, IO_P_CO2_S, IO_P_O2_A, IO_P_CO2_A, IO_R_P, IO_HEART = 0, 1, 2, 3, 4, 5
IO_P_L, IO_DP_L, IO_E_LV, IO_E_RV, IO_TAU = 6, 7, 8, 9, 10
N_IO = 11
# Inputs held over an interval (the model system's ``u``).
U_RP, U_G, U_H, U_TAU, U_REG, U_FO2, U_FCO2 = 0, 1, 2, 3, 4, 5, 6
N_U = 7

# Recorded series: (block, name) in the order of the recording kernel's rows.
_SIGNAL_FIELDS = tuple(f[0] for s in LOOP for f in s.fields)
REC_SERIES = (tuple(("process", m[0]) for m in PROC_MONITORS)
              + tuple(("actuator", m[0]) for m in ACT_MONITORS)
              + tuple(("controller", m[0]) for m in CTRL_MONITORS)
              + tuple(("signals", f) for f in _SIGNAL_FIELDS)
              + (("reference", "steps"), ("reference", "rejected")))
N_REC = len(REC_SERIES)
_R_PROC = 0
_R_ACT = len(PROC_MONITORS)
_R_CTRL = _R_ACT + len(ACT_MONITORS)
_R_SIG = _R_CTRL + len(CTRL_MONITORS)
_R_REF = _R_SIG + len(_SIGNAL_FIELDS)
_SIG = {f: _R_SIG + j for j, f in enumerate(_SIGNAL_FIELDS)}
R_SIG_P_O2_SA, R_SIG_P_CO2_SA, R_SIG_HCO3_SA = _SIG["p_o2_sa"], _SIG["p_co2_sa"], _SIG["hco3_sa"]
R_SIG_P_O2_B, R_SIG_P_CO2_B, R_SIG_HCO3_B = _SIG["p_o2_b"], _SIG["p_co2_b"], _SIG["hco3_b"]
R_SIG_DELAY = _SIG["arterial_delay"]
R_SIG_P_O2_S, R_SIG_P_CO2_S, R_SIG_HCO3_S = _SIG["p_o2_s"], _SIG["p_co2_s"], _SIG["hco3_s"]
R_SIG_P_O2_SA_S, R_SIG_P_CO2_SA_S = _SIG["p_o2_sa_s"], _SIG["p_co2_sa_s"]
R_SIG_R_P, R_SIG_HEART = _SIG["r_p"], _SIG["heart_rate"]
R_SIG_P_L, R_SIG_DP_L, R_SIG_E_LV = _SIG["p_l"], _SIG["dp_l_dt"], _SIG["e_lv"]
R_SIG_E_RV, R_SIG_TAU = _SIG["e_rv"], _SIG["vasodilation"]
# rows of the process monitors, by name (the recording follows process.MONITORS)
_P = {m[0]: _R_PROC + j for j, m in enumerate(PROC_MONITORS)}
R_P_A, R_V_A, R_AIRFLOW, R_PO2_AL, R_PCO2_AL = (_P["P_A"], _P["V_A"], _P["airflow"],
                                                _P["p_O2_al"], _P["p_CO2_al"])
R_PO2_CAP, R_PCO2_CAP, R_P_LV, R_P_RV = _P["p_O2_cap"], _P["p_CO2_cap"], _P["P_lv"], _P["P_rv"]
R_CV = tuple(_P[k] for k in cv.CV_STATES)
R_Q_AV, R_Q_SA, R_Q_PA = _P["q_av"], _P["q_sa"], _P["q_pa"]
R_PO2_SA, R_PCO2_SA, R_SAO2 = _P["p_O2_Sa"], _P["p_CO2_Sa"], _P["SaO2"]
R_PO2_V, R_PCO2_V, R_FO2_M = _P["p_O2_v"], _P["p_CO2_v"], _P["f_O2_m"]
R_FCO2_M, R_VO2, R_VCO2 = _P["f_CO2_m"], _P["V_O2"], _P["V_CO2"]
R_CLAMPED = _P["delay_clamped"]
R_PO2_AL2, R_PCO2_AL2 = _P["p_O2_al2"], _P["p_CO2_al2"]
R_PO2_CAP2, R_Q_SHARE2 = _P["p_O2_cap2"], _P["q_share_2"]
_AM = {m[0]: _R_ACT + j for j, m in enumerate(ACT_MONITORS)}
R_X_M, R_THETA = _AM["x_m"], _AM["theta"]


# ---------------------------------------------------------------------------------------------
# Systems: what the DOPRI5 kernel integrates. The kernel calls ``system_rhs``, which numba
# resolves at compile time from the system's NamedTuple class (an overload), so one cached
# kernel serves both the model and the analytic test problem.

class LinearSystem(NamedTuple):
    """dy/dt = M y (an analytic test problem: y(t) = expm(M t) y0)."""
    M: np.ndarray


class ModelSystem(NamedTuple):
    """The whole model: held inputs ``u``, delay histories, scratch, parameter groups."""
    u: np.ndarray          # N_U held inputs (U_* indices)
    ring: np.ndarray       # transport ring (transport.RING_COLUMNS)
    meta: np.ndarray       # ring head / count
    look: np.ndarray       # 4 scratch (ring_lookup output)
    wq: np.ndarray         # 6 scratch flows
    wg: np.ndarray         # 6 scratch conductances
    lp: tuple              # params.Lungs
    bp: tuple              # params.Blood
    cp: tuple              # params.Circulation
    tp: tuple              # params.Transport
    fp: tuple              # params.CerebralFlow
    op: tuple              # params.Oscillator
    mp: tuple              # params.Muscle
    hh: tuple              # params.Heart


@kernel
def _linear_rhs(t, y, s, dy):
    n = y.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += s.M[i, j] * y[j]
        dy[i] = acc


@kernel
def _model_rhs(t, y, s, dy):
    """All continuous derivatives; every coupling evaluated at the current state."""
    u, lp, bp, cp, tp, mp, hh = s.u, s.lp, s.bp, s.cp, s.tp, s.mp, s.hh
    x_m = y[I_XM]
    P_L = lp.P_m - mp.P_L0 - mp.k_p * x_m                        # S.38
    theta = y[I_TH] % 1.0
    e_lv = elastance(theta, hh.E_D_l, hh.E_s_l, hh)              # S.41
    e_rv = elastance(theta, hh.E_D_r, hh.E_s_r, hh)
    ycv = y[I_CV:I_CV + cv.N_CV]
    cv.cv_flows(ycv, e_lv, e_rv, u[U_TAU], cp, s.wq, s.wg)
    cv.cv_rhs(s.wq, cp, dy[I_CV:I_CV + cv.N_CV])                 # S.16-S.19
    q = s.wq
    Q = y[I_Q]
    # venous return (S.23 with V_del_v) and gases (S.1-S.15, S.22)
    ring_lookup(s.ring, s.meta, Q - tp.V_del_v, COL_TISSUE, s.look)
    gas_rhs(y[0:N_GAS], P_L, int(u[U_REG]), u[U_FO2], u[U_FCO2], q[4], cp.C_pv * ycv[3], q[5],
            ycv[4], q[2], ycv[5], s.look[0], s.look[1], s.look[2], o2_pressure(y[G_RV], bp),
            lp, bp, dy[0:N_GAS])
    dy[I_XM] = -mp.k1 * x_m + mp.k2 * u[U_RP]                    # S.37
    dy[I_TH] = u[U_H] / 60.0                                     # S.40
    dy[I_A], dy[I_HP] = oscillator_rhs(y[I_A], y[I_HP], u[U_G], s.op)
    # brain, fed by the arterial contents after the S.23 delay (V_del_a)
    ring_lookup(s.ring, s.meta, Q - tp.V_del_a, COL_LV, s.look)
    c_O2_Sa, c_CO2_Sa = s.look[0], s.look[1]
    q_B = brain_flow(y[I_QT], s.fp, tp)
    dy[I_B] = (-tp.M_B_O2 + q_B * (c_O2_Sa - y[I_B])) / tp.V_B_O2
    dy[I_B + 1] = (tp.M_B_CO2 + q_B * (c_CO2_Sa - y[I_B + 1])) / tp.V_B_CO2
    dy[I_QT] = (q[1] - y[I_QT]) / tp.tau_tissue
    dy[I_Q] = q[1]
    dy[I_VAV] = q[0]
    dy[I_VPA] = q[4]


def system_rhs(t, y, system, dy):
    """dy = f(t, y) of ``system`` (plain-Python dispatch; compiled code uses the overload)."""
    if isinstance(system, LinearSystem):
        _linear_rhs(t, y, system, dy)
    else:
        _model_rhs(t, y, system, dy)


if not jit._DISABLED:
    from numba.extending import overload

    @overload(system_rhs, jit_options={"cache": True, "nogil": True})
    def _system_rhs_overload(t, y, system, dy):
        cls = getattr(system, "instance_class", None)
        if cls is LinearSystem:
            return lambda t, y, system, dy: _linear_rhs(t, y, system, dy)
        if cls is ModelSystem:
            return lambda t, y, system, dy: _model_rhs(t, y, system, dy)
        return None


# ---------------------------------------------------------------------------------------------
# Dormand-Prince 5(4) tableau (Dormand & Prince 1980; Hairer-Norsett-Wanner I, Table II.5.2)
_C2, _C3, _C4, _C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
_A21 = 1.0 / 5.0
_A31, _A32 = 3.0 / 40.0, 9.0 / 40.0
_A41, _A42, _A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
_A51, _A52, _A53, _A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
_A61, _A62, _A63, _A64, _A65 = (9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0,
                                -5103.0 / 18656.0)
_A71, _A73, _A74, _A75, _A76 = (35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0,
                                11.0 / 84.0)
# error coefficients: 5th-order minus embedded 4th-order weights
_E1, _E3, _E4, _E5, _E6, _E7 = (71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0,
                                -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0)
_BETA, _SAFE, _FAC_MIN, _FAC_MAX = 0.04, 0.9, 0.2, 10.0
_EXPO = 0.2 - 0.75 * _BETA

# stats vector of the integrator
ST_ACCEPT, ST_REJECT, ST_NFEV, ST_HMIN, ST_HMAX, ST_FACOLD = 0, 1, 2, 3, 4, 5
N_STATS = 6


def new_stats() -> np.ndarray:
    s = np.zeros(N_STATS)
    s[ST_HMIN], s[ST_HMAX], s[ST_FACOLD] = np.inf, 0.0, 1e-4
    return s


def new_workspace(n: int) -> np.ndarray:
    """Scratch of the DOPRI5 kernel: k1..k7, stage state, new state."""
    return np.zeros((9, n))


@kernel
def dopri5_interval(system, t, t_end, y, h, rtol, atol, ws, stats):
    """Advance ``y`` in place from t to exactly t_end with adaptive DOPRI5 steps.

    ``h`` is the proposed step [s]; returns the proposal for the next call (negative on
    failure: step size underflow or a non-finite state). ``rtol``, ``atol`` are per-component
    arrays; the error is the max over components of |err_i| / (atol_i + rtol_i max(|y_i|,
    |y_new_i|)) and a step is accepted when it is <= 1. ``stats`` accumulates accepted and
    rejected steps, RHS evaluations, min and max accepted step and keeps the PI memory.
    """
    n = y.shape[0]
    k1, k2, k3, k4, k5, k6, k7 = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6]
    yt, yn = ws[7], ws[8]
    facold = stats[ST_FACOLD]
    system_rhs(t, y, system, k1)
    stats[ST_NFEV] += 1
    reject = False
    h_min = 1e-12 * max(1.0, abs(t_end))
    while t_end - t > 1e-12 * max(1.0, abs(t_end)):
        left = t_end - t
        n_left = math.ceil(left / h * (1.0 - 1e-9))
        hs = left / max(n_left, 1)                   # equal steps that land on t_end
        last = n_left <= 1
        for i in range(n):
            yt[i] = y[i] + hs * _A21 * k1[i]
        system_rhs(t + _C2 * hs, yt, system, k2)
        for i in range(n):
            yt[i] = y[i] + hs * (_A31 * k1[i] + _A32 * k2[i])
        system_rhs(t + _C3 * hs, yt, system, k3)
        for i in range(n):
            yt[i] = y[i] + hs * (_A41 * k1[i] + _A42 * k2[i] + _A43 * k3[i])
        system_rhs(t + _C4 * hs, yt, system, k4)
        for i in range(n):
            yt[i] = y[i] + hs * (_A51 * k1[i] + _A52 * k2[i] + _A53 * k3[i] + _A54 * k4[i])
        system_rhs(t + _C5 * hs, yt, system, k5)
        for i in range(n):
            yt[i] = y[i] + hs * (_A61 * k1[i] + _A62 * k2[i] + _A63 * k3[i] + _A64 * k4[i]
                                 + _A65 * k5[i])
        t_new = t_end if last else t + hs
        system_rhs(t_new, yt, system, k6)
        for i in range(n):
            yn[i] = y[i] + hs * (_A71 * k1[i] + _A73 * k3[i] + _A74 * k4[i] + _A75 * k5[i]
                                 + _A76 * k6[i])
        system_rhs(t_new, yn, system, k7)
        stats[ST_NFEV] += 6
        err = 0.0
        for i in range(n):
            e = hs * (_E1 * k1[i] + _E3 * k3[i] + _E4 * k4[i] + _E5 * k5[i] + _E6 * k6[i]
                      + _E7 * k7[i])
            sc = atol[i] + rtol[i] * max(abs(y[i]), abs(yn[i]))
            r = abs(e) / sc
            if not r <= err:              # also catches NaN
                err = r if r == r else 1e300
        fac11 = err ** _EXPO if err > 0.0 else 0.0
        if err <= 1.0:
            # accepted: PI control (Hairer's DOPRI5, beta = 0.04), FSAL
            fac = fac11 / facold ** _BETA
            fac = max(1.0 / _FAC_MAX, min(1.0 / _FAC_MIN, fac / _SAFE))
            h_next = hs / fac
            if reject:
                h_next = min(h_next, hs)
            facold = max(err, 1e-4)
            for i in range(n):
                y[i] = yn[i]
                k1[i] = k7[i]
            t = t_new
            stats[ST_ACCEPT] += 1
            stats[ST_HMIN] = min(stats[ST_HMIN], hs)
            stats[ST_HMAX] = max(stats[ST_HMAX], hs)
            reject = False
            h = h_next
        else:
            h = hs / min(1.0 / _FAC_MIN, fac11 / _SAFE)
            reject = True
            stats[ST_REJECT] += 1
            if h < h_min or err >= 1e300:
                stats[ST_FACOLD] = facold
                return -1.0
    stats[ST_FACOLD] = facold
    return h


# ---------------------------------------------------------------------------------------------
# The grid: discrete updates of all blocks, then one interval of DOPRI5

@kernel
def _arterial(s, Q):
    """Arterial contents at cumulative volume Q (S.23): c_O2, c_CO2, z, time of origin, and
    1.0 if the look-up ran past the history."""
    flag = ring_lookup(s.ring, s.meta, Q - s.tp.V_del_a, COL_LV, s.look)
    return s.look[0], s.look[1], s.look[2], s.look[3], 1.0 if flag != 0 else 0.0


@kernel
def reference_steps(s, m0, n_steps, dt, y, d, xc, xa, fio2, fico2, met, rp, cr, sg, hp, sp, tab_g,
                    tab_rr, tab_a, tab_c, rtol, atol, h, ws, stats, io, mon_c, mon_a, rec):
    """Advance the reference over grid steps m0 .. m0 + n_steps - 1; returns the next h.

    ``y`` continuous states (STATES), ``d`` the process's discrete states (DISCRETE), ``xc``
    and ``xa`` the controller's and the actuator's block states (their layouts), whose
    discrete parts are advanced by the blocks' own window kernels with n = 1 (their own
    integration of A, h_p, x_m and theta is discarded: those are DOPRI5 states here).
    ``fio2``, ``fico2``, ``met`` per step; ``io`` (N_IO x 1), ``mon_c``, ``mon_a`` scratch;
    ``rec`` (N_REC x n_steps) receives the monitors. Returns the proposed step, or a negative
    value on failure.
    """
    u, lp, bp, cp, tp, mp, hh = s.u, s.lp, s.bp, s.cp, s.tp, s.mp, s.hh
    g0 = np.empty(N_GAS)
    for i in range(n_steps):
        t = (m0 + i) * dt
        # --- blood gases at t: arterial after the S.23 delay, brain (as brain_window)
        c_O2_Sa, c_CO2_Sa, z_Sa, t_Sa, clamped = _arterial(s, y[I_Q])
        p_O2_Sa = o2_pressure(c_O2_Sa, bp)
        p_CO2_Sa = co2_pressure(c_CO2_Sa, c_O2_Sa, bp)
        p_O2_B = o2_pressure(max(y[I_B], 0.0), bp)
        p_CO2_B = co2_pressure(y[I_B + 1], y[I_B], bp)
        z_B = hco3_equilibrium(p_CO2_B, bp)
        # --- sensor (S.24-S.26): the sensor block's own law
        (io[IO_P_O2_S, 0], io[IO_P_CO2_S, 0], hco3_s, io[IO_P_O2_A, 0],
         io[IO_P_CO2_A, 0]) = sense(p_O2_Sa, p_CO2_Sa, z_Sa, p_O2_B, p_CO2_B, z_B, sg)
        # --- controller: its own kernel, one step, from the reference's A, h_p at t
        A_now = y[I_A]
        xc[0], xc[1] = A_now, y[I_HP]
        controller_window(dt, 1, xc, io[IO_P_O2_S], io[IO_P_CO2_S], io[IO_P_O2_A],
                          io[IO_P_CO2_A], s.op, rp, cr, s.fp, hp, lp.V_D, tab_g, tab_rr,
                          tab_a, tab_c, 1, io[IO_R_P], io[IO_HEART], mon_c)
        # --- actuator: its own kernel, one step (beat latch, spirometry, vasodilation)
        xa[0], xa[1] = y[I_XM], y[I_TH]
        actuator_window(t, dt, 1, xa, io[IO_R_P], io[IO_HEART], mp, lp.P_m, hh, sp,
                        io[IO_P_L], io[IO_DP_L], io[IO_E_LV], io[IO_E_RV], io[IO_TAU], mon_a)
        H_eff, R_app, tau = mon_a[2, 0], mon_a[3, 0], io[IO_TAU, 0]
        # --- process: inspired-gas regime from the airflow at t (S.9-S.10, as process_window)
        P_L = lp.P_m - mp.P_L0 - mp.k_p * y[I_XM]
        q0 = airflow(y[0], P_L, lp)
        regime, f_O2_i, f_CO2_i = inspired_gas(q0, d[D_VI], y[G_FO2], y[G_FCO2], d[D_FD],
                                               d[D_FD + 1], fio2[i], fico2[i], lp)
        u[U_RP], u[U_G], u[U_H], u[U_TAU] = R_app, mon_c[2, 0], H_eff, tau
        u[U_REG], u[U_FO2], u[U_FCO2] = regime, f_O2_i, f_CO2_i

        # --- monitors at t (flows q_av, q_sa, q_pa filled after the interval: means)
        theta = y[I_TH] % 1.0
        e_lv = elastance(theta, hh.E_D_l, hh.E_s_l, hh)
        e_rv = elastance(theta, hh.E_D_r, hh.E_s_r, hh)
        P_lv, P_rv = cv.ventricular_pressures(y[I_CV:I_CV + cv.N_CV], e_lv, e_rv, cp)
        P_A = alveolar_pressure(y[0], P_L, lp)
        r = rec[:, i]
        r[R_P_A], r[R_V_A], r[R_AIRFLOW] = P_A, y[0], q0
        f_O2_mix, f_CO2_mix = mixed_alveolar(y, lp)
        r[R_PO2_AL], r[R_PCO2_AL] = f_O2_mix * (P_A - lp.p_w), f_CO2_mix * (P_A - lp.p_w)
        r[R_PO2_AL2], r[R_PCO2_AL2] = y[G_U2] * (P_A - lp.p_w), y[G_U2 + 1] * (P_A - lp.p_w)
        r[R_PO2_CAP2], r[R_Q_SHARE2] = y[G_U2 + 2], perfusion_shares(y, lp)[1]
        r[R_PO2_CAP], r[R_PCO2_CAP] = y[G_PO2_CAP], y[G_PCO2_CAP]
        for j in range(cv.N_CV):
            r[R_CV[j]] = y[I_CV + j]
        r[R_P_LV], r[R_P_RV] = P_lv, P_rv
        r[R_PO2_SA], r[R_PCO2_SA] = p_O2_Sa, p_CO2_Sa
        r[R_SAO2] = 100.0 * mwc_saturation(p_O2_Sa, bp)
        r[R_PO2_V] = o2_pressure(y[G_RV], bp)
        r[R_PCO2_V] = co2_pressure(y[G_RV + 1], y[G_RV], bp)
        r[R_FO2_M] = fio2[i]
        r[R_FCO2_M] = fico2[i]
        for j in range(N_GAS):        # the uptake needs the interval's mean q_pa: below
            g0[j] = y[j]
        dry0 = P_A - lp.p_w
        r[R_CLAMPED] = clamped
        for j in range(mon_a.shape[0]):
            r[_R_ACT + j] = mon_a[j, 0]
        r[R_X_M], r[R_THETA] = y[I_XM], y[I_TH]
        for j in range(mon_c.shape[0]):
            r[_R_CTRL + j] = mon_c[j, 0]
        r[R_SIG_P_O2_SA], r[R_SIG_P_CO2_SA], r[R_SIG_HCO3_SA] = p_O2_Sa, p_CO2_Sa, z_Sa
        r[R_SIG_P_O2_B], r[R_SIG_P_CO2_B], r[R_SIG_HCO3_B] = p_O2_B, p_CO2_B, z_B
        r[R_SIG_DELAY] = t - t_Sa
        r[R_SIG_P_O2_S], r[R_SIG_P_CO2_S] = io[IO_P_O2_S, 0], io[IO_P_CO2_S, 0]
        r[R_SIG_HCO3_S] = hco3_s
        r[R_SIG_P_O2_SA_S], r[R_SIG_P_CO2_SA_S] = io[IO_P_O2_A, 0], io[IO_P_CO2_A, 0]
        r[R_SIG_R_P], r[R_SIG_HEART] = io[IO_R_P, 0], io[IO_HEART, 0]
        r[R_SIG_P_L] = P_L
        r[R_SIG_DP_L] = -mp.k_p * (-mp.k1 * y[I_XM] + mp.k2 * R_app)
        r[R_SIG_E_LV], r[R_SIG_E_RV], r[R_SIG_TAU] = e_lv, e_rv, tau

        # --- continuous part over [t, t + dt]
        Q0 = y[I_Q]
        y[I_VAV] = 0.0
        y[I_VPA] = 0.0
        n_acc, n_rej = stats[ST_ACCEPT], stats[ST_REJECT]
        h = dopri5_interval(s, t, t + dt, y, h, rtol, atol, ws, stats)
        r[_R_REF], r[_R_REF + 1] = stats[ST_ACCEPT] - n_acc, stats[ST_REJECT] - n_rej
        r[R_Q_AV], r[R_Q_SA], r[R_Q_PA] = y[I_VAV] / dt, (y[I_Q] - Q0) / dt, y[I_VPA] / dt
        r[R_VO2], r[R_VCO2] = gas_exchange(g0, dry0, r[R_Q_PA], r[R_PO2_V], lp, bp)
        if h < 0.0:
            return h

        # --- discrete updates at t + dt
        if y[I_TH] >= 1.0:            # beat latch (actuator): new beat, H follows the demand
            y[I_TH] -= 1.0
            xa[2] = io[IO_HEART, 0]
        else:
            xa[2] = H_eff
        if q0 > 0.0:                  # inspired volume and dead-space latch (process)
            d[D_VI] += q0 * dt
        else:
            d[D_VI] = 0.0
            d[D_FD], d[D_FD + 1] = mixed_alveolar(y, lp)
        # delay histories: LV outflow and tissue outflow (tissue flow q_tis) at t + dt
        c_O2_a, c_CO2_a, _z, _t, _c = _arterial(s, y[I_Q])
        c_O2_t, c_CO2_t, z_t = tissue_outflow(c_O2_a, c_CO2_a, y[I_QT], met[i], tp, bp)
        ring_push(s.ring, s.meta, t + dt, y[I_Q], y[G_LV], y[G_LV + 1], y[G_LV + 2], c_O2_t,
                  c_CO2_t, z_t)
    return h


# ---------------------------------------------------------------------------------------------
# Python driver

class Reference:
    """The reference solver's state; ``advance(n)`` moves it over n grid steps."""

    def __init__(self, params: Params | None = None, scenario: Scenario | None = None,
                 rtol: float = 1e-7, atol: np.ndarray | None = None):
        p = self.params = params or Params()
        self.scenario = scenario or Scenario()
        self.dt = p.numerics.dt
        proc = Process(p, self.scenario).initial_state()
        x = proc["x"]
        y = np.zeros(NY)
        y[:N_GAS] = x[:N_GAS]
        y[I_CV:I_CV + cv.N_CV] = x[P_I_CV:P_I_CV + cv.N_CV]
        y[I_QT] = p.initial.q_init
        # Process.initial_state returns the brain one window ahead (it feeds the sensors of
        # window 0); the brain at t = 0 is its initial value (same formula as Process).
        c_O2, c_CO2 = x[G_LV], x[G_LV + 1]
        y[I_B] = c_O2 - p.transport.M_B_O2 / 12.5
        y[I_B + 1] = c_CO2 + p.transport.M_B_CO2 / 12.5
        self.y = y
        d = np.zeros(len(DISCRETE))
        d[D_VI] = x[P_I_VI]
        d[D_FD], d[D_FD + 1] = x[P_I_FD], x[P_I_FD + 1]
        self.d = d
        # the controller's and the actuator's own states (A, h_p, x_m, theta are mirrored
        # from y before each of their one-step calls)
        self.xc = Controller(p, self.scenario).initial_state()["x"].astype(float)
        self.xa = Actuator(p, self.scenario).initial_state()["x"].astype(float)
        y[I_XM], y[I_TH] = self.xa[0], self.xa[1]
        y[I_A], y[I_HP] = self.xc[0], self.xc[1]
        self._io = np.zeros((N_IO, 1))
        self._mon_c = np.zeros((len(CTRL_MONITORS), 1))
        self._mon_a = np.zeros((len(ACT_MONITORS), 1))
        self.system = ModelSystem(np.zeros(N_U), proc["ring"], proc["ring_meta"], np.zeros(4),
                                  np.zeros(cv.N_CV), np.zeros(cv.N_CV), p.lungs, p.blood,
                                  p.circulation, p.transport, p.cerebral_flow, p.oscillator,
                                  p.muscle, p.heart)
        t = p.plant_tables
        self._tables = tuple(np.array(v, dtype=float) for v in (t.g_t, t.rr, t.vt_a, t.vt_c))
        self.rtol = np.full(NY, float(rtol))
        self.rtol[I_Q:] = 0.0
        if atol is None:
            atol = np.empty(NY)
            atol[:I_Q] = rtol * ATOL_SCALE
            atol[I_Q] = 1e-6
            atol[I_VAV:] = np.inf
        self.atol = np.asarray(atol, dtype=float)
        self.h = 1e-4
        self.ws = new_workspace(NY)
        self.stats = new_stats()
        self.m = 0
        self.wall = 0.0

    @property
    def t(self) -> float:
        return self.m * self.dt

    def advance(self, n_steps: int) -> np.ndarray:
        """Advance n grid steps; return the monitors (N_REC x n_steps)."""
        p, sc = self.params, self.scenario
        tt = (self.m + np.arange(n_steps)) * self.dt
        fio2 = np.ascontiguousarray(sc.fio2_at(tt), dtype=float)
        fico2 = np.ascontiguousarray(sc.fico2_at(tt), dtype=float)
        met = np.ascontiguousarray(sc.metabolism_at(tt), dtype=float)
        rec = np.full((N_REC, n_steps), np.nan)   # a series the kernel misses stays NaN
        t0 = time.perf_counter()
        h = reference_steps(self.system, self.m, n_steps, self.dt, self.y, self.d, self.xc,
                            self.xa, fio2, fico2, met, p.ramp, p.chemoreflex, p.sensor,
                            p.heart_rate, sc.spirometry, *self._tables, self.rtol, self.atol,
                            self.h, self.ws, self.stats, self._io, self._mon_c, self._mon_a, rec)
        self.wall += time.perf_counter() - t0
        if h < 0.0:
            raise FloatingPointError(
                f"reference: DOPRI5 failed near t = {self.t:.3f} s (step size underflow or "
                f"non-finite state); states {dict(zip(STATES, self.y))}")
        self.h = h
        self.m += n_steps
        return rec

    def solver_summary(self) -> dict:
        s = self.stats
        return {"method": "DOPRI5 (Dormand-Prince 5(4)), PI step control",
                "rtol": float(self.rtol[0]), "accepted": int(s[ST_ACCEPT]),
                "rejected": int(s[ST_REJECT]), "rhs_evaluations": int(s[ST_NFEV]),
                "h_min_s": float(s[ST_HMIN]), "h_max_s": float(s[ST_HMAX]),
                "mean_steps_per_grid_interval": float(s[ST_ACCEPT] / max(self.m, 1)),
                "wall_s": self.wall, "simulated_s": self.t}


def reference_run(params: Params | None = None, scenario: Scenario | None = None,
                  duration: float | None = None, record_every: int = 1,
                  record_from: float = 0.0, rtol: float = 1e-7, chunk: float = 1.0) -> Trace:
    """Run the monolithic reference from t = 0 for ``duration`` s (default: the scenario's).

    Samples every ``record_every`` grid steps (1 = every 1 ms, as the composed loop, so that
    extremes are comparable) from ``record_from`` s on (earlier samples are not stored, to save
    memory on long runs). Returns a :class:`loop.Trace` with the composed loop's series names
    plus ``reference.steps`` / ``reference.rejected``; ``trace.solver`` summarises the solver.
    """
    ref = Reference(params, scenario, rtol=rtol)
    duration = ref.scenario.duration if duration is None else duration
    n_total = int(round(duration / ref.dt))
    n_chunk = max(1, int(round(chunk / ref.dt)))
    every = max(1, int(record_every))
    m_from = int(math.ceil(record_from / ref.dt - 1e-9))
    parts = []
    while ref.m < n_total:
        m_start = ref.m
        rec = ref.advance(min(n_chunk, n_total - ref.m))
        idx = np.arange(m_start, ref.m)
        keep = (idx >= m_from) & (idx % every == 0)
        if np.any(keep):
            parts.append((idx[keep], rec[:, keep]))
    if parts:
        idx = np.concatenate([p[0] for p in parts])
        data = np.concatenate([p[1] for p in parts], axis=1)
    else:
        idx, data = np.zeros(0, dtype=int), np.zeros((N_REC, 0))
    series: dict = {"sensor": {}}          # as the composed loop: the sensor has no monitors
    for j, (block, name) in enumerate(REC_SERIES):
        series.setdefault(block, {})[name] = data[j]
    units = {"sensor": {}, "process": dict(PROC_MONITORS), "actuator": dict(ACT_MONITORS),
             "controller": dict(CTRL_MONITORS),
             "signals": {f[0]: f[1] for s in LOOP for f in s.fields},
             "reference": {"steps": "1", "rejected": "1"}}
    trace = Trace(ref.dt * every, idx * ref.dt, series, units)
    trace.solver = ref.solver_summary()
    return trace
