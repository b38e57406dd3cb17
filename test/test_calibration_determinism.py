"""The stored resting anchors are the calibrated ones; runs are bit-for-bit reproducible."""

import numpy as np
import pytest

from copd_twin.model.calibration import calibrate_rest
from copd_twin.model.loop import ClosedLoop
from copd_twin.model.params import Params


def test_defaults_are_calibrated():
    p = Params()
    _, fig = calibrate_rest(p, iterations=1)
    # 0.15 mmHg: the ripple of a 200 s mean; 1.6 % of the CO2 span of the reflex
    assert fig["p_co2_s0"] == pytest.approx(p.chemoreflex.p_co2_s0, abs=0.15)
    assert fig["p_o2_a0"] == pytest.approx(p.chemoreflex.p_o2_a0, abs=0.2)
    assert fig["H_c"] == pytest.approx(p.heart_rate.H_c, rel=0.005)


def test_lockstep_runs_are_identical():
    a = ClosedLoop().run(30.0)
    b = ClosedLoop().run(30.0)
    for block in a.series:
        for name in a.series[block]:
            assert np.array_equal(a.series[block][name], b.series[block][name]), (block, name)
