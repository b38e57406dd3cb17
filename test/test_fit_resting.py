"""Resting fit: R_pa and H_c recovered from vital signs the twin itself made; the chemoreflex
gains reported unidentifiable at rest in room air and informed by a hypoxic challenge.

Noise (copd_twin.fit.synthetic): SpO2 1 % (rounded), EtCO2 1.5 mmHg, RR 1/min, HR 2/min,
P_pa 1.5 mmHg, white at 1 Hz.
"""

import numpy as np
import pytest

from copd_twin.fit.patient_data import VitalSigns
from copd_twin.fit.resting import RestingProblem, fit_resting, windows
from copd_twin.fit.estimation import summarize
from copd_twin.fit.synthetic import PatientPhase, vital_signs_recording
from copd_twin.model.params import Params

PATIENT = Params().replace(circulation={"R_pa": 0.30}, heart_rate={"H_c": 60.0})


def test_windows_of_a_recording_with_a_hypoxic_challenge():
    t = np.arange(1.0, 601.0)
    fio2 = np.where(t <= 300, 0.21, 0.15)
    noise = np.random.default_rng(0).normal(0.0, 3.0, t.size)
    vs = VitalSigns(t, {"heart_rate": 64 + noise, "spo2": 96 + 0 * t}, fio2)
    wins, f0, schedule, replay = windows(vs, bin_s=60.0)
    assert f0 == 0.21
    assert schedule == [(0.0, 0.15)] and replay == pytest.approx(300.0, abs=1)
    steady = [w for w in wins if w.steady]
    assert {w.signal for w in steady} == {"heart_rate", "spo2"}
    assert len([w for w in wins if not w.steady]) == 2 * 5
    hr = [w for w in steady if w.signal == "heart_rate"][0]
    assert hr.mean == pytest.approx(64.0, abs=4 * 3.0 / np.sqrt(300))
    assert hr.se == pytest.approx(3.0 / np.sqrt(300), rel=0.2)     # white noise: n_eff = n


def test_resting_room_air_recovers_r_pa_and_h_c():
    data = vital_signs_recording([PatientPhase(0.0, PATIENT)], duration=300.0, seed=5)
    res = fit_resting(data)
    est = res.result.estimates
    for name, true in (("circulation.R_pa", 0.30), ("heart_rate.H_c", 60.0)):
        e = est[name]
        assert e.identifiable, e.note
        assert abs(e.value - true) <= 0.05 * true, (name, e.value)
        assert abs(e.value - true) <= 5 * e.se, (name, e.value, e.se)
    for name in ("chemoreflex.co2_span", "chemoreflex.o2_gain"):
        assert not est[name].identifiable
        assert "held at its prior" in est[name].note
        assert est[name].value == getattr(Params().chemoreflex, name.split(".")[1])
    assert set(res.frozen) == {"chemoreflex.co2_span", "chemoreflex.o2_gain"}
    assert res.result.extra["model_runs"] <= 20


def test_a_hypoxic_challenge_informs_the_chemoreflex_gains():
    """Local identifiability at the truth: with FiO2 0.15 for 4 min the data pin the gains
    down (posterior sd well below the prior's), while room air alone does not."""
    phases = [PatientPhase(0.0, PATIENT), PatientPhase(240.0, PATIENT, 0.15)]
    data = vital_signs_recording(phases, duration=480.0, seed=6)
    c = PATIENT.chemoreflex
    truth = np.array([0.30, 60.0, c.co2_span, c.o2_gain])
    for recording, informed in ((data, True), (data.window(0.0, 240.0), False)):
        rp = RestingProblem(recording, Params(), init_s=400.0)
        rp.model.set_anchor(truth, from_anchor=False)
        s = summarize(rp.problem, truth, s2=1.0)
        for name in ("chemoreflex.co2_span", "chemoreflex.o2_gain"):
            k = rp.names.index(name)
            ratio = s.estimates[name].se / rp.problem.prior_sd[k]
            assert (ratio < 0.3) == informed, (name, ratio, informed)
