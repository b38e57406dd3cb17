"""Synthetic patients: recordings made by the twin itself with known parameters, plus noise.

Used by the recovery tests, the benchmark and ``copd-twin fit synthesize``. The spirometry
recording is the full 70 s protocol (``simulate`` from t = 0, MODEL_SPEC §13), not the fit's
warm-started shortcut; the vital signs come from the full closed loop from its initial state.

Noise (defaults, per sample):

=====================  ===========  =======================================================
volume (spirometer)    0.02 L       white, 100 Hz (ATS accuracy 3 % / 50 ml)
flow                   0.10 L/s     white
static volumes         0.03 L       TLC, RV, FRC each (plethysmograph repeatability)
SpO2                   1 %          white, then rounded to 1 % (oximeter display)
EtCO2                  1.5 mmHg     white
respiratory rate       1 /min       white
heart rate             2 /min       white
P_pa (mean)            1.5 mmHg     white
=====================  ===========  =======================================================
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..measures.spirometry import spirometry
from ..measures.vitals import observe
from ..model.loop import ClosedLoop, simulate
from ..model.params import Params
from ..model.scenario import Scenario, spirometry_test
from .patient_data import SpirometryData, VitalSigns
from .vitals import joined, record

LEAD_S = 30.0        # s of the warm-up recorded before a synthetic recording starts
SPIRO_NOISE = {"volume": 0.02, "flow": 0.10, "static": 0.03}
VITAL_NOISE = {"spo2": 1.0, "etco2": 1.5, "respiratory_rate": 1.0, "heart_rate": 2.0,
               "pulse_rate": 2.0, "p_pa_mean": 1.5, "pao2": 3.0, "paco2": 1.5,
               "minute_ventilation": 0.3, "tidal_volume": 0.03}


def spirometry_recording(params: Params, kind: str = "volume-time", rate: float = 100.0,
                         static: tuple = ("tlc", "rv", "frc"), noise: dict | None = None,
                         seed: int = 0) -> SpirometryData:
    """A forced manoeuvre of the twin with ``params``, as a spirometer would record it."""
    noise = dict(SPIRO_NOISE, **(noise or {}))
    rng = np.random.default_rng(seed)
    trace = simulate(params, spirometry_test())
    metrics = spirometry(trace)
    phase = trace["actuator.spirometry_phase"]
    i_f = int(np.flatnonzero(phase >= 2.0)[0])
    t = trace.t - trace.t[i_f]
    v = trace["process.V_A"]
    q = trace["process.airflow"]
    step = max(1, int(round(1.0 / (rate * trace.dt))))
    st = {k: float(metrics[f"{k}_l"] + rng.normal(0.0, noise["static"])) for k in static}
    if kind == "volume-time":
        idx = np.arange(i_f, t.size, step)
        e = v[i_f] - v[idx]
        return SpirometryData("volume-time", t=t[idx], expired=e + rng.normal(0, noise["volume"],
                                                                           idx.size),
                              source="synthetic", **st)
    if kind == "lung-volume":
        idx = np.arange(i_f - int(round(5.0 / trace.dt)), t.size, step)
        return SpirometryData("lung-volume", t=t[idx], lung_volume=v[idx] + rng.normal(
            0, noise["volume"], idx.size), source="synthetic", **st)
    if kind == "flow-volume":
        idx = np.arange(i_f, t.size, step)
        e = v[i_f] - v[idx] + rng.normal(0, noise["volume"], idx.size)
        f = -q[idx] + rng.normal(0, noise["flow"], idx.size)
        return SpirometryData("flow-volume", volume=e, flow=f, source="synthetic", **st)
    raise ValueError(f"kind {kind!r}: volume-time, lung-volume or flow-volume")


@dataclasses.dataclass
class PatientPhase:
    """A stretch of a synthetic session: from t_start [s] on, these parameters and FiO2."""
    t_start: float
    params: Params
    fio2: float = 0.21


def vital_signs_recording(phases, duration: float, warmup: float = 600.0, rate: float = 1.0,
                          signals=("spo2", "etco2", "respiratory_rate", "heart_rate", "p_pa_mean"),
                          noise: dict | None = None, seed: int = 0) -> VitalSigns:
    """Vital signs of a synthetic patient; the patient may change (a new phase) mid-session.

    The twin runs ``warmup`` s before the recording starts (the patient was resting), then the
    phases in order: at each phase start the loop continues with the new parameters (its state
    carried over) and inspired O2. t = 0 is the start of the recording.
    """
    noise = dict(VITAL_NOISE, **(noise or {}))
    rng = np.random.default_rng(seed)
    phases = sorted(phases, key=lambda p: p.t_start)
    first = phases[0]
    loop = ClosedLoop(first.params, Scenario(duration=warmup + duration,
                                             fio2=((0.0, first.fio2),)))
    lead = min(LEAD_S, warmup)            # recorded so that the first breaths are known
    loop.run(warmup - lead, record=False)
    traces, fio2_all = [record(loop, lead)] if lead > 0 else [], []
    bounds = [p.t_start for p in phases[1:]] + [duration]
    for phase, t_end in zip(phases, bounds):
        if phase is not first:
            loop = _continue(loop, phase, warmup + duration)
        span = t_end - phase.t_start
        if span <= 0:
            continue
        traces.append(record(loop, span))
        fio2_all.append(np.full(int(round(span * rate)), phase.fio2))
    t, obs = observe(joined(traces), rate, signals)
    keep = t >= warmup
    out = {}
    for s in signals:
        x = obs[s][keep]
        x = x + rng.normal(0.0, noise[s], x.size)
        if s == "spo2":
            x = np.clip(np.round(x), 0, 100)
        out[s] = x
    return VitalSigns(t[keep] - warmup, out, np.concatenate(fio2_all), "synthetic")


def _continue(loop: ClosedLoop, phase: PatientPhase, total: float) -> ClosedLoop:
    """A loop with new parameters / FiO2 that carries on from ``loop``'s state."""
    import copy
    scen = Scenario(duration=total, fio2=((0.0, phase.fio2),))
    new = ClosedLoop(phase.params, scen)
    new.states = copy.deepcopy(loop.states)
    new.gases = copy.deepcopy(loop.gases)
    new.k = loop.k
    return new
