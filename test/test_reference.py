"""The composed loop against the monolithic high-accuracy reference (copd_twin.model.reference).

1. The DOPRI5 kernel meets its tolerance on linear problems with an analytic solution.
2. The reference converges in its own tolerance (rtol 1e-7 vs 1e-10 on the full model).
3. TPSS statistics of the composed loop (4 blocks, 1 s windows, 1 ms steps) agree with the
   reference within 1 % for the healthy preset: 700 s runs, statistics of the last 200 s
   (the MODEL_SPEC §13 protocol; the reference takes about 12-15 s for it on this machine).
4. Spirometry metrics agree within 1 % (healthy and all-COPD presets).
"""

import functools

import numpy as np
import pytest
import scipy.linalg

from copd_twin.model import reference as ref
from copd_twin.measures.tpss import tpss
from copd_twin.measures.spirometry import spirometry
from copd_twin.model.config import load_params
from copd_twin.model.loop import ClosedLoop
from copd_twin.model.scenario import Scenario, spirometry_test

REL_TOL = 0.01              # the acceptance bound: TPSS / spirometry within 1 %
TPSS_DURATION, TPSS_LAST = 700.0, 200.0


# --- 1. the DOPRI5 kernel on analytic problems ---------------------------------------------

def _harmonic_and_decay():
    """Harmonic oscillator (1 Hz) and a coupled decaying pair: dy/dt = M y."""
    w = 2.0 * np.pi
    M = np.zeros((4, 4))
    M[0, 1], M[1, 0] = 1.0, -w * w
    M[2, 2], M[2, 3], M[3, 3] = -2.0, 1.0, -0.5
    return M, np.array([1.0, 0.0, 1.0, 1.0])


def _solve(M, y0, t_end, rtol, grid=None):
    y = y0.copy()
    stats, ws = ref.new_stats(), ref.new_workspace(y.size)
    rt, at = np.full(y.size, rtol), np.full(y.size, 1e-3 * rtol)
    system = ref.LinearSystem(M)
    h = 1e-4
    if grid is None:
        h = ref.dopri5_interval(system, 0.0, t_end, y, h, rt, at, ws, stats)
    else:
        for i in range(int(round(t_end / grid))):
            h = ref.dopri5_interval(system, i * grid, (i + 1) * grid, y, h, rt, at, ws, stats)
    assert h > 0.0
    return y, stats


@pytest.mark.parametrize("rtol", [1e-6, 1e-8])
def test_dopri5_meets_tolerance_on_linear_ode(rtol):
    M, y0 = _harmonic_and_decay()
    t_end = 10.0                                     # ten periods of the oscillator
    y, stats = _solve(M, y0, t_end, rtol)
    exact = scipy.linalg.expm(M * t_end) @ y0
    err = np.max(np.abs(y - exact))
    # global error after many steps: a small multiple of the local tolerance (measured ~5-10x)
    assert err <= 20.0 * rtol, err
    assert stats[ref.ST_ACCEPT] > 100                 # free adaptive steps, not a fixed grid


def test_dopri5_tolerance_proportionality():
    M, y0 = _harmonic_and_decay()
    exact = scipy.linalg.expm(M * 10.0) @ y0
    errs = [np.max(np.abs(_solve(M, y0, 10.0, r)[0] - exact)) for r in (1e-6, 1e-9)]
    assert errs[1] < errs[0] / 100.0                 # 1000x tighter tolerance, >100x smaller


def test_dopri5_stiff_mode_on_the_grid_is_stable():
    """An eigenvalue of -3000 1/s (stiffer than any of the circulation) on the 1 ms grid."""
    M = np.array([[-3000.0, 3000.0], [0.0, -1.0]])
    y0 = np.array([0.0, 1.0])
    y, stats = _solve(M, y0, 2.0, 1e-7, grid=1e-3)
    exact = scipy.linalg.expm(M * 2.0) @ y0
    assert np.max(np.abs(y - exact)) <= 1e-7 * np.max(np.abs(exact)) * 10.0
    assert stats[ref.ST_ACCEPT] >= 2000              # at least one step per grid interval


# --- 2. the reference in its own tolerance --------------------------------------------------

def test_reference_converges_in_its_tolerance():
    params = load_params("healthy")
    states = []
    for rtol in (1e-7, 1e-10):
        r = ref.Reference(params, Scenario(duration=10.0), rtol=rtol)
        r.advance(10000)                             # 10 s: a dozen beats, two breaths
        states.append(r.y.copy())
    scale = np.maximum(np.abs(states[1][:ref.I_Q]), ref.ATOL_SCALE)
    rel = np.abs(states[0][:ref.I_Q] - states[1][:ref.I_Q]) / scale
    assert rel.max() < 1e-6, ref.STATES[int(np.argmax(rel))]
    assert abs(states[0][ref.I_Q] - states[1][ref.I_Q]) < 1e-3      # ml


# --- 3. TPSS: composed loop vs reference ----------------------------------------------------

@functools.lru_cache(maxsize=None)
def _tpss_pair(preset="healthy"):
    params = load_params(preset)
    scenario = Scenario(duration=TPSS_DURATION)
    composed = tpss(ClosedLoop(params, scenario).run(), TPSS_LAST)
    trace = ref.reference_run(params, scenario, record_from=TPSS_DURATION - TPSS_LAST - 1.0)
    return composed, tpss(trace, TPSS_LAST), trace.solver


TPSS_KEYS = ["heart_rate_bpm", "respiratory_rate_per_min", "minute_ventilation_l_min",
             "tidal_volume_l", "arterial_pressure_mean_mmhg", "arterial_pressure_min_mmhg",
             "arterial_pressure_max_mmhg", "systemic_flow_mean_ml_s",
             "pulmonary_artery_pressure_mean_mmhg", "pao2_mmhg", "paco2_mmhg", "sao2_percent",
             "alveolar_po2_mmhg", "alveolar_pco2_mmhg", "arterial_delay_s"]


@pytest.mark.parametrize("key", TPSS_KEYS)
def test_tpss_composed_loop_matches_reference(key):
    composed, reference, _ = _tpss_pair()
    assert composed[key] == pytest.approx(reference[key], rel=REL_TOL), (
        f"{key}: composed {composed[key]:.5g}, reference {reference[key]:.5g}")


def test_reference_solver_statistics():
    solver = _tpss_pair()[2]
    assert solver["rtol"] <= 1e-6
    assert solver["accepted"] >= 700_000             # at least one step per 1 ms interval
    assert solver["rejected"] < 0.01 * solver["accepted"]


# --- 4. spirometry: composed loop vs reference ----------------------------------------------

SPIRO_KEYS = ["fvc_l", "fev1_l", "fev1_fvc", "pefr_l_s", "tlc_l", "rv_l", "frc_l"]


@functools.lru_cache(maxsize=None)
def _spiro_pair(preset):
    params = load_params(preset)
    composed = spirometry(ClosedLoop(params, spirometry_test()).run())
    reference = spirometry(ref.reference_run(params, spirometry_test()))
    return composed, reference


@pytest.mark.parametrize("preset", ["healthy", "copd-all"])
@pytest.mark.parametrize("key", SPIRO_KEYS)
def test_spirometry_composed_loop_matches_reference(preset, key):
    composed, reference = _spiro_pair(preset)
    assert composed[key] == pytest.approx(reference[key], rel=REL_TOL), (
        f"{preset} {key}: composed {composed[key]:.5g}, reference {reference[key]:.5g}")


def test_reference_trace_has_the_composed_series():
    trace = ref.reference_run(load_params("healthy"), Scenario(duration=2.0))
    composed = ClosedLoop(load_params("healthy"), Scenario(duration=2.0)).run()
    for block, names in composed.series.items():
        assert set(names) <= set(trace.series[block]), block
    assert trace.t.size == composed.t.size and np.allclose(trace.t, composed.t)
    assert trace.dt == composed.dt


def test_reference_records_every_series_finite():
    """The record is allocated with NaN: a series the kernel leaves unwritten shows here."""
    trace = ref.reference_run(load_params("healthy"), Scenario(duration=2.0))
    for block, series in trace.series.items():
        for name, values in series.items():
            assert values.size == trace.t.size and np.all(np.isfinite(values)), f"{block}.{name}"
