"""Dissociation laws and the Milhorn CBF against published values (MODEL_SPEC §4, §9)."""

import numpy as np
import pytest
from scipy.optimize import brentq

from copd_twin.model import gas_laws as gl
from copd_twin.model.params import Blood, CerebralFlow

B = Blood()
CBF = CerebralFlow()


def test_mwc_saturation_p50_and_s100():
    p50 = brentq(lambda p: gl.mwc_saturation(p, B) - 0.5, 5, 60)
    assert p50 == pytest.approx(25.5, abs=0.2)            # Ben-Tal 2006
    assert gl.mwc_saturation(100.0, B) == pytest.approx(0.965, abs=0.002)


def test_mwc_slope_matches_finite_difference():
    for p in (10.0, 26.0, 60.0, 100.0, 300.0):
        h = 1e-4 * p
        fd = (gl.mwc_saturation(p + h, B) - gl.mwc_saturation(p - h, B)) / (2 * h)
        assert gl.mwc_saturation_slope(p, B) == pytest.approx(fd, rel=1e-6)


def test_ellwein_o2_curve_inverse_slope_and_p50():
    p50 = brentq(lambda p: gl.o2_content(p, B) / B.K_O2 - 0.5, 5, 60)
    assert p50 == pytest.approx(26.7, abs=0.1)
    for p in (5.0, 40.0, 95.0, 150.0):
        assert gl.o2_pressure(gl.o2_content(p, B), B) == pytest.approx(p, rel=1e-9)
        c, slope = gl.o2_content_and_slope(p, B)
        assert c == gl.o2_content(p, B)
        assert slope == pytest.approx(gl.o2_content_slope(p, B), rel=1e-12)
        h = 1e-5 * p
        fd = (gl.o2_content(p + h, B) - gl.o2_content(p - h, B)) / (2 * h)
        assert slope == pytest.approx(fd, rel=1e-6)


def test_co2_and_bicarbonate():
    assert gl.co2_pressure(gl.co2_content(46.0, B), B) == pytest.approx(46.0)
    # z_eq(46 mmHg) = 0.028 M, the paper's initial capillary bicarbonate (CMISS check)
    assert gl.hco3_equilibrium(46.0, B) == pytest.approx(0.028, rel=0.01)


@pytest.mark.parametrize("p_co2, expected", [(30.0, 494.0), (40.0, 671.5), (50.0, 923.0)])
def test_milhorn_cbf_reactivity(p_co2, expected):
    # MODEL_SPEC §9: CBF 494 / 671 / 923 ml/min at PaCO2 30 / 40 / 50 (PaO2 95 mmHg)
    assert gl.cerebral_blood_flow(p_co2, 95.0, CBF) == pytest.approx(expected, rel=0.01)


def test_milhorn_cbf_rises_in_hypoxia_and_is_flat_above_threshold():
    normal = gl.cerebral_blood_flow(40.0, 98.0, CBF)
    assert gl.cerebral_blood_flow(40.0, 120.0, CBF) == normal
    assert gl.cerebral_blood_flow(40.0, 40.0, CBF) - normal == pytest.approx(478.0, rel=0.02)
    assert np.isfinite(gl.cerebral_blood_flow(200.0, 500.0, CBF))
