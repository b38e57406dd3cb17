"""The twin's vital signs (copd_twin.measures.vitals): against a hand-built trace, and the batch
form (the fit's) equal to the streaming form (the observer's prediction) on a run of the twin."""
import functools
import math

import numpy as np
import pytest

from copd_twin.fit.vitals import record
from copd_twin.measures.vitals import SIGNALS, observe
from copd_twin.model.loop import ClosedLoop, Trace
from copd_twin.model.params import Params
from copd_twin.model.scenario import Scenario
from copd_twin.streams.predict import SERIES, TwinPredictor

DT = 0.01


def sine_trace(period=5.0, duration=60.0):
    """Breathing at 60/period per minute: airflow A sin, p_CO2,al rising during expiration."""
    t = np.arange(0.0, duration, DT)
    phase = 2 * np.pi * t / period - 2.0                   # the first onset at 1.59 s
    q = 0.5 * np.sin(phase)
    phi = phase % (2 * np.pi)                              # expiration: phi in (pi, 2 pi)
    pco2 = 38.0 + np.where(phi > np.pi, 2.0 * (phi - np.pi) / np.pi, 0.0)
    ones = np.ones_like(t)
    series = {"process": {"airflow": q, "p_CO2_al": pco2, "SaO2": 97.0 * ones,
                          "P_pa": 14.0 + 4.0 * np.sin(2 * np.pi * t), "p_O2_Sa": 95.0 * ones,
                          "p_CO2_Sa": 40.0 * ones},
              "actuator": {"heart_rate": 64.0 * ones}}
    return Trace(DT, t, series, {})


def test_vital_signs_of_a_hand_built_trace():
    tr = sine_trace()
    t, obs = observe(tr, 1.0)
    assert set(obs) == set(SIGNALS)
    np.testing.assert_allclose(t, tr.t[np.arange(1, 61) * 100 - 1])
    assert obs["spo2"][10] == 97.0 and obs["heart_rate"][10] == obs["pulse_rate"][10] == 64.0
    assert obs["pao2"][10] == 95.0 and obs["paco2"][10] == 40.0
    late = t > 25.0                              # >= 5 onsets: the mean of the last 4 breaths
    np.testing.assert_allclose(obs["respiratory_rate"][late], 12.0, rtol=1e-3)
    # inspired volume per breath: integral of the positive half-sine = A period / pi
    np.testing.assert_allclose(obs["minute_ventilation"][late], 12.0 * 0.5 * 5.0 / np.pi,
                               rtol=2e-3)
    # the mean of P_pa over 5 s of a 1 Hz sine: its offset
    np.testing.assert_allclose(obs["p_pa_mean"][t >= 5.0], 14.0, atol=0.01)
    # end-tidal: the last sample of each expiration, where the CO2 ramp nears 40
    assert np.all((obs["etco2"][late] > 39.8) & (obs["etco2"][late] < 40.0))
    first = tr.t[np.flatnonzero((tr["process.airflow"][1:] > 0) &
                                (tr["process.airflow"][:-1] <= 0))[0] + 1]
    assert math.isnan(obs["etco2"][t < first][0])          # no breath yet: no value
    assert np.isnan(obs["respiratory_rate"][t < first]).all()


def test_an_unknown_vital_sign_is_refused():
    with pytest.raises(ValueError, match="unknown vital sign 'p_pa'"):
        observe(sine_trace(), 1.0, ("p_pa",))


@functools.lru_cache(maxsize=None)
def twin_run():
    params = Params()
    loop = ClosedLoop(params, Scenario(duration=400.0, fio2=((0.0, 0.21), (120.0, 0.15))))
    loop.run(60.0, record=False)
    return params, record(loop, 120.0)


def test_the_fit_and_the_observer_measure_the_twin_alike():
    """observe() on a recorded run equals TwinPredictor.predict() fed the same run in windows,
    sample by sample (the FiO2 step at 120 s moves every signal)."""
    params, tr = twin_run()
    t, obs = observe(tr, 1.0)
    pred = TwinPredictor(horizon=60.0)
    n = params.n_window
    k = 0
    for w in range(tr.t.size // n):
        sl = slice(w * n, (w + 1) * n)
        for block, names in SERIES.items():
            if block not in tr.series:
                continue
            have = [s for s in names if s in tr.series[block]]
            if len(have) < len(names):                   # record() keeps what observe needs
                rows = {s: tr[f"{block}.{s}"][sl] if s in tr.series[block]
                        else np.zeros(n) for s in names}
            else:
                rows = {s: tr[f"{block}.{s}"][sl] for s in names}
            pred.add_window(block, tr.t[w * n], tr.dt, names, np.array([rows[s] for s in names]))
        while k < t.size and t[k] <= tr.t[(w + 1) * n - 1] + 1e-9:
            for s in SIGNALS:
                v, _ = pred.predict(s, t[k])
                if math.isnan(obs[s][k]):
                    assert math.isnan(v), (s, t[k])
                else:
                    assert v == pytest.approx(obs[s][k], rel=1e-9, abs=1e-9), (s, t[k])
            k += 1
    assert k == t.size
    assert np.isfinite(obs["respiratory_rate"][-60:]).all()
