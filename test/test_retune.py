"""Runtime parameter changes of a running block (copd_twin.model.retune), as the block nodes
should apply the fit node's updates: between windows, state carried, P_A continuous."""

import numpy as np
import pytest

from copd_twin.model.retune import RUNTIME, retune, validate
from copd_twin.model.config import ConfigError
from copd_twin.model.loop import ClosedLoop
from copd_twin.model.params import Params


def run_with_change(changes, t_change=20.0, after=10.0):
    loop = ClosedLoop(Params())
    loop.run(t_change, record=False)
    p_a_before = loop.step()["monitors"]["process"]
    for name, block in list(loop.blocks.items()):
        group_changes = {k: v for k, v in changes.items()
                         if k.split(".")[0] in block.param_groups}
        if group_changes:
            loop.blocks[name] = retune(block, loop.states[name], group_changes)
    after_trace = loop.run(after)
    return p_a_before, after_trace


def test_elastance_change_keeps_alveolar_pressure_continuous():
    mon, trace = run_with_change({"lungs.E_T": 2.75, "lungs.V_0": 1.06})
    names = ClosedLoop(Params()).blocks["process"].monitor_names
    p_a_last = mon[names.index("P_A"), -1]
    p_a = trace["process.P_A"]
    assert abs(p_a[0] - p_a_last) < 0.05                    # no jump at the change
    assert np.max(np.abs(trace["process.airflow"][:200])) < 1.5   # no artificial inflow burst
    frc = np.min(trace["process.V_A"][-5000:])
    assert frc == pytest.approx(4.5 / 2.75 + 1.06, abs=0.15)   # the new FRC


def test_pulmonary_resistance_change_takes_effect_next_window():
    _, base = run_with_change({})
    _, ph = run_with_change({"circulation.R_pa": 0.3698})
    assert np.mean(ph["process.P_pa"][-3000:]) > np.mean(base["process.P_pa"][-3000:]) + 4.0


def test_runtime_changes_are_validated():
    assert validate(Params(), {"heart_rate.H_c": 60}).heart_rate.H_c == 60.0
    with pytest.raises(ConfigError, match="lungs.E_T"):
        validate(Params(), {"lungs.E_T": -1.0})
    assert set(n.split(".")[0] for n in RUNTIME) <= set(Params().to_dict())
