"""One inspired O2 range wherever an FiO2 enters the twin (model.scenario.FIO2_RANGE): scenario
steps, ``simulate --fio2``, the driven setting of the process node, a measured stream, a patient
file of the fit."""
import numpy as np
import pytest

from copd_twin.fit.patient_data import DataError, VitalSigns
from copd_twin.model.scenario import FIO2_RANGE, Scenario, check_fio2
from copd_twin.measures.catalogue import SIGNALS
from copd_twin.streams.validate import Validator

LO, HI = FIO2_RANGE


def test_the_range():
    assert (LO, HI) == (0.05, 1.0)
    assert (SIGNALS["fio2"].lo, SIGNALS["fio2"].hi) == FIO2_RANGE


@pytest.mark.parametrize("fio2", [LO, 0.21, HI])
def test_fractions_in_range_are_taken_everywhere(fio2):
    assert Scenario(fio2=((0.0, fio2),)).fio2_at(np.array([1.0]))[0] == fio2
    assert check_fio2(fio2) == fio2
    VitalSigns(np.arange(2.0), {"heart_rate": np.full(2, 64.0)}, np.full(2, fio2))


@pytest.mark.parametrize("fio2", [0.0, 0.03, 1.2, float("nan")])
def test_fractions_out_of_range_are_refused_everywhere(fio2):
    with pytest.raises(ValueError, match="outside|not finite"):
        Scenario(fio2=((0.0, fio2),))
    with pytest.raises(ValueError, match=r"drive/fio2 .*\[0.05, 1\]"):
        check_fio2(fio2, "drive/fio2")                    # the process node's guard
    with pytest.raises(DataError, match=r"fraction in \[0.05, 1\]"):
        VitalSigns(np.arange(2.0), {"heart_rate": np.full(2, 64.0)}, np.full(2, fio2))


def test_a_measured_stream_rejects_out_of_range_and_converts_percent():
    got = Validator().check("fio2", np.arange(3.0), np.array([0.03, 0.4, 40.0]))
    assert list(got.ok) == [False, True, True] and got.reasons[0] == "out_of_range"
    np.testing.assert_allclose(got.values[1:], [0.4, 0.4])   # 40 (a percentage) -> 0.4
