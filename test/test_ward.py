"""A ward (copd_twin.model.ward) advances N patients in one compiled call per window: each
patient equals its own scalar ClosedLoop bit for bit, every signal and monitor of every window
and every state, whatever its neighbours' presets, parameters and scenarios, on one thread or
several; a patient whose input goes non-finite stops alone."""

import numpy as np
import pytest

from copd_twin.model.config import preset_params
from copd_twin.model.loop import ClosedLoop
from copd_twin.model.params import Params
from copd_twin.model.scenario import Scenario, Spirometry, hypercapnia_steps, hypoxia_steps
from copd_twin.model.signals import LOOP
from copd_twin.model.ward import Ward, grid_key

WINDOWS = 60


def patients():
    """Six patients unlike each other: presets, drawn-like parameters, multi-rate numerics,
    constant, stepped and ramped inspired gases, metabolism and a forced manoeuvre."""
    return [
        (preset_params("healthy"), Scenario(duration=WINDOWS)),
        (preset_params("copd-all"), hypoxia_steps(step=10.0)),
        (preset_params("emphysema").replace(lungs={"alpha": 0.12, "v_2": 0.2, "q_2": 0.3}),
         Scenario(duration=WINDOWS, fio2=((0.0, 0.21), (5.0, 0.15, 20.0)))),
        (preset_params("pulmonary-hypertension"),
         Scenario(duration=WINDOWS, spirometry=Spirometry(t_request=20.0))),
        (Params().replace(numerics={"reflex_every": 1.0, "brain_every": 3.0,
                                    "cv_substeps": 2.0}),
         hypercapnia_steps(levels=(0.0, 0.04), step=15.0, recovery=10.0)),
        (preset_params("copd-hypercapnic"),
         Scenario(duration=WINDOWS, metabolism=((0.0, 1.0), (10.0, 1.8, 5.0)))),
    ]


def assert_window_equal(got: dict, want: dict, where: str) -> None:
    for topic, fields in want["signals"].items():
        for field, arr in fields.items():
            assert np.array_equal(got["signals"][topic][field], arr), f"{where} {field}"
    for block, arr in want["monitors"].items():
        assert np.array_equal(got["monitors"][block], arr), f"{where} {block} monitors"


def assert_states_equal(ward: Ward, loops: list) -> None:
    for p, loop in enumerate(loops):
        mine = ward.states(p)
        for block, state in loop.states.items():
            assert set(mine[block]) == set(state), block
            for key, arr in state.items():
                assert np.array_equal(mine[block][key], arr), f"patient {p} {block}.{key}"
        assert ward.clamped_lookups[p] == loop.blocks["process"].clamped_lookups


@pytest.mark.parametrize("threads", [1, 2])
def test_every_patient_equals_its_scalar_loop_window_by_window(threads):
    pats = patients()
    ward = Ward(pats, threads=threads)
    loops = [ClosedLoop(p, s) for p, s in pats]
    for w in range(WINDOWS):
        res = ward.step()
        for p, loop in enumerate(loops):
            assert_window_equal(ward.patient(res, p), loop.step(), f"window {w} patient {p}")
    assert_states_equal(ward, loops)
    assert ward.t == loops[0].t


def test_recorded_and_unrecorded_runs_equal_the_scalar_runs():
    pats = patients()[:4]
    ward = Ward(pats)
    loops = [ClosedLoop(p, s) for p, s in pats]
    assert ward.run(25.0, record=False) is None
    for loop in loops:
        loop.run(25.0, record=False)
    traces = ward.run(10.0)
    for p, loop in enumerate(loops):
        want = loop.run(10.0)
        assert np.array_equal(traces[p].t, want.t)
        for block, series in want.series.items():
            assert set(traces[p].series[block]) == set(series)
            for name, arr in series.items():
                assert np.array_equal(traces[p].series[block][name], arr), f"{p} {name}"
    assert_states_equal(ward, loops)


def test_a_patient_whose_input_goes_non_finite_stops_alone():
    pats = patients()[:3]
    ward = Ward(pats)
    loops = [ClosedLoop(p, s) for p, s in pats]
    for _ in range(3):
        ward.step()
        for loop in loops:
            loop.step()
    ward.states(1)["process"]["gases"][4, 7] = np.nan          # patient 1's brain pCO2
    with pytest.raises(ValueError, match="patient 1: sensor: input 'p_co2_b' is not finite"):
        ward.step()
    res = ward._out
    for p in (0, 2):                                            # the others went on
        assert_window_equal(ward.patient(res, p), loops[p].step(), f"patient {p}")


def test_patients_of_other_time_grids_are_refused():
    fine = Params().replace(numerics={"dt": 5.0e-4})
    assert grid_key(fine) != grid_key(Params())
    with pytest.raises(ValueError, match="one grid_key"):
        Ward([Params(), fine])
    with pytest.raises(ValueError, match="at least one patient"):
        Ward([])


def test_each_ward_block_alone_equals_the_scalar_blocks_fed_the_same_inputs():
    """What a ward's block node runs: one WardBlock of a kind, fed each window the (N, fields,
    n) stack of the scalar loops' own inputs, gives each patient's scalar outputs, monitors
    and states bit for bit; a patient held upstream (status != 0) is left as it was."""
    from copd_twin.model.loop import STAGES
    from copd_twin.model.ward import STAGE_CLASSES, Slices
    pats = patients()[:4]
    loops = [ClosedLoop(p, s) for p, s in pats]
    stages = {name: STAGE_CLASSES[name]([lp.blocks[name] for lp in loops], Slices(4, 2))
              for name in loops[0].ORDER}
    states = {name: st.initial_state() for name, st in stages.items()}
    for w in range(8):
        held = 2 if w == 5 else -1                  # patient 2 held in window 5
        frozen = {name: {k: v[2].copy() for k, v in states[name].items()} for name in states}
        results = [loop.step() for loop in loops]
        for topic, name in STAGES:
            sig = next(s for s in LOOP if s.topic == topic)
            u = np.stack([[res["signals"][topic][f[0]] for f in sig.fields] for res in results])
            status = np.zeros(4, dtype=np.int64)
            if held >= 0:
                status[held] = 1
            out, mon = stages[name].advance(w, states[name], u, status)
            for p, loop in enumerate(loops):
                if p == held:
                    for k, v in states[name].items():
                        assert np.array_equal(v[p], frozen[name][k]), (w, name, k)
                    v_loop = loop.states[name]          # the held one rejoins from the loop
                    for k, v in v_loop.items():
                        states[name][k][p] = v
                    continue
                want = (results[p]["signals"][stages[name].output_signal.topic]
                        if name != "process" else None)
                if want is not None:
                    assert np.array_equal(out[p], np.stack([want[f[0]] for f in
                                                            stages[name].output_signal.fields]))
                assert np.array_equal(mon[p], results[p]["monitors"][name]), (w, p, name)
                for k, v in loop.states[name].items():
                    assert np.array_equal(states[name][k][p], v), (w, p, name, k)
