"""The fit machinery on problems with known answers: intervals, identifiability, formats, GOLD.

No twin runs here (fast): an exponential decay with a known solution stands in for the model.
"""

import numpy as np
import pytest

from copd_twin.fit.patient_data import (DataError, SpirometryData, VitalSigns, read_spirometry,
                                read_vital_signs, write_spirometry, write_vital_signs)
from copd_twin.measures.spirometry import fev1_from_flow_volume
from copd_twin.fit.estimation import Problem, fit, profile
from copd_twin.fit.spirometry import gold_grade

RNG = np.random.default_rng(7)
T = np.linspace(0.0, 5.0, 200)
SIGMA = 0.01


def decay_problem(a_true=2.0, k_true=0.8, with_c=False):
    """y = a exp(-k t) (+ c, unobservable when added to a constant that is itself fitted)."""
    y = a_true * np.exp(-k_true * T) + RNG.normal(0, SIGMA, T.size)

    def res(theta):
        a, k = theta[0], theta[1]
        m = a * np.exp(-k * T)
        if with_c:                       # c and d only appear as their sum: not separable
            m = m + theta[2] + theta[3]
        return (m - y) / SIGMA

    n = 4 if with_c else 2
    names = ("a", "k", "c", "d")[:n]
    return Problem(names, ("1",) * n, [0.0, 0.0, -1, -1][:n], [10, 10, 1, 1][:n],
                   [1.0, 0.5, 0.1, 0.1][:n], [1.0, 1.0, 0, 0][:n], [10, 10, 0.5, 0.5][:n], res)


def test_recovers_known_parameters_with_calibrated_intervals():
    prob = decay_problem()
    r = fit(prob, [1.0, 0.3])
    a, k = r.estimates["a"], r.estimates["k"]
    assert a.value == pytest.approx(2.0, abs=4 * a.se)
    assert k.value == pytest.approx(0.8, abs=4 * k.se)
    assert a.lo < 2.0 < a.hi or abs(a.value - 2.0) < 3 * a.se
    assert 0.5 < r.s2 < 1.5                       # the noise is what was assumed
    assert a.identifiable and k.identifiable
    assert not r.warnings


def test_unidentifiable_sum_is_reported():
    r = fit(decay_problem(with_c=True), [1.0, 0.3, 0.0, 0.0])
    c, d = r.estimates["c"], r.estimates["d"]
    assert "correlated" in c.note and "correlated" in d.note
    assert abs(r.correlation[2, 3]) > 0.95
    assert r.estimates["a"].identifiable


def test_profile_interval_matches_the_jacobian_one_on_a_nearly_linear_problem():
    prob = decay_problem()
    r = fit(prob, [1.0, 0.3])
    pr = profile(prob, r, "a", n_points=9)
    lo, hi = pr["interval"]
    e = r.estimates["a"]
    assert lo == pytest.approx(e.lo, rel=0.05, abs=2 * e.se * 0.1)
    assert hi == pytest.approx(e.hi, rel=0.05, abs=2 * e.se * 0.1)
    assert not pr["flat"]


@pytest.mark.parametrize("fev1, ratio, pred, grade", [
    (3.3, 0.83, 3.39, None), (2.9, 0.65, 3.39, 1), (2.0, 0.6, 3.39, 2), (1.2, 0.5, 3.39, 3),
    (0.8, 0.45, 3.39, 4)])
def test_gold_grades(fev1, ratio, pred, grade):
    g = gold_grade(fev1, ratio, pred)
    assert g["grade"] == grade
    assert g["obstruction"] == (grade is not None)


def test_spirometry_formats_round_trip(tmp_path):
    t = np.arange(0, 6, 0.01)
    e = 4.0 * (1 - np.exp(-2 * t))
    for data in (SpirometryData("volume-time", t=t, expired=e, tlc=5.0, rv=1.0),
                 SpirometryData("lung-volume", t=t - 1, lung_volume=5 - e),
                 SpirometryData("flow-volume", volume=e, flow=8.0 * np.exp(-2 * t), frc=1.8)):
        path = tmp_path / f"{data.kind}.csv"
        write_spirometry(data, path, "a comment")
        back = read_spirometry(path)
        assert back.kind == data.kind
        assert back.metrics()["fvc_l"] == pytest.approx(data.metrics()["fvc_l"], abs=1e-3)
    m = read_spirometry(tmp_path / "volume-time.csv").metrics()
    assert m["tlc_l"] == 5.0 and m["rv_l"] == 1.0
    assert m["fev1_l"] == pytest.approx(4.0 * (1 - np.exp(-2.0)), abs=0.01)


def test_fev1_from_a_flow_volume_curve():
    t = np.arange(0, 8, 0.001)
    v = 4.0 * (1 - np.exp(-1.5 * t))
    f = 6.0 * np.exp(-1.5 * t)
    assert fev1_from_flow_volume(v, f) == pytest.approx(4.0 * (1 - np.exp(-1.5)), abs=0.01)


@pytest.mark.parametrize("text, word", [
    ("a,b\n1,2\n", "not a spirometry layout"),
    ("time_s,volume_l\n0,0\n0.1,x\n", "not a number"),
    ("time_s,volume_l\n0,0\n", "at least 1 s"),
    ("# only a comment\n", "no header"),
])
def test_spirometry_files_refused_with_a_reason(tmp_path, text, word):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DataError, match=word):
        read_spirometry(path)


def test_vital_signs_segments_and_round_trip(tmp_path):
    t = np.arange(1.0, 601.0)
    fio2 = np.where(t < 300, 0.21, 0.15)
    vs = VitalSigns(t, {"heart_rate": 64 + 0 * t, "p_pa_mean": 19 + 0 * t}, fio2)
    assert [s[2] for s in vs.segments()] == [0.21, 0.15]
    path = tmp_path / "v.csv"
    write_vital_signs(vs, path)
    back = read_vital_signs(path)
    assert set(back.signals) == {"heart_rate", "p_pa_mean"}
    assert back.segments()[1][0] == pytest.approx(300.0)
    path.write_text("time_s,heart_rate_bpm,fio2\n0,64,21\n1,64,21\n")
    with pytest.raises(DataError, match="fraction"):
        read_vital_signs(path)
