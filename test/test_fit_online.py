"""The online estimator (ROS-free) follows a replayed synthetic patient whose pulmonary
vascular resistance and stroke volume change mid-session (R_pa 0.198 -> 0.30 mmHg s/ml,
H_c 68 -> 60 ml at t = 600 s); updates every 300 s on the last 300 s."""

import functools
import math

import pytest

from copd_twin.fit.online import OnlineEstimator
from copd_twin.fit.synthetic import PatientPhase, vital_signs_recording
from copd_twin.model.params import Params

BEFORE = {"circulation.R_pa": 0.198, "heart_rate.H_c": 68.0}
AFTER = {"circulation.R_pa": 0.30, "heart_rate.H_c": 60.0}


@functools.lru_cache(maxsize=None)
def session():
    p1 = Params().replace(heart_rate={"H_c": 68.0})
    p2 = Params().replace(circulation={"R_pa": 0.30}, heart_rate={"H_c": 60.0})
    data = vital_signs_recording([PatientPhase(0.0, p1), PatientPhase(600.0, p2)],
                                 duration=1200.0, seed=3)
    est = OnlineEstimator(every_s=300.0, horizon_s=300.0)
    updates = []
    for i, t in enumerate(data.t):                    # replay sample by sample, in time order
        for sig, values in data.signals.items():
            assert est.add(sig, t, values[i]) == math.isfinite(values[i])
        if est.due(t):
            updates.append(est.update(t))
    updates.append(est.update(1200.0))
    return updates


def test_updates_on_schedule():
    ups = session()
    assert [round(u.t) for u in ups] == [301, 601, 901, 1200]
    assert all(u.t - u.t_from == pytest.approx(300.0) for u in ups)


@pytest.mark.parametrize("index, truth", [(1, BEFORE), (3, AFTER)])
def test_converges_before_and_after_the_change(index, truth):
    up = session()[index]
    for name, true in truth.items():
        e = up.estimates[name]
        assert e.identifiable, e.note
        assert abs(e.value - true) <= 0.05 * true, (up.line(), name)
        assert e.lo - 0.01 * true <= true <= e.hi + 0.01 * true, (up.line(), name)


def test_update_record_is_loggable():
    up = session()[-1]
    d = up.to_dict()
    assert set(d["estimates"]) == set(AFTER)
    assert "R_pa=" in up.line() and "H_c=" in up.line()
    assert up.model_runs <= 12
