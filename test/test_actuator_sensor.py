"""Actuator (muscles, elastance, vasodilation, spirometry) and sensor blocks."""

import math

import numpy as np
import pytest

from copd_twin.model import actuator as act
from copd_twin.model.params import Heart, Muscle, Params
from copd_twin.model.scenario import Scenario, spirometry_test
from copd_twin.model.sensor import Sensor

M = Muscle()
H = Heart()


def test_muscle_exact_solution():
    # dx/dt = -k1 x + k2 R: x(t) = x_inf + (x0 - x_inf) exp(-k1 t)
    x = act.muscle_state(0.1, 1.0, 0.37, M)
    x_inf = M.k2 / M.k1
    assert x == pytest.approx(x_inf + (0.1 - x_inf) * math.exp(-M.k1 * 0.37), rel=1e-14)


def test_elastance_shape():
    assert act.elastance(0.0, H.E_D_l, H.E_s_l, H) == pytest.approx(H.E_D_l)
    assert act.elastance(H.T_M_f, H.E_D_l, H.E_s_l, H) == pytest.approx(H.E_s_l)
    assert act.elastance(H.T_M_f + H.T_R_f, H.E_D_l, H.E_s_l, H) == pytest.approx(H.E_D_l)
    assert act.elastance(0.9, H.E_D_r, H.E_s_r, H) == H.E_D_r


def test_vasodilation_range():
    assert act.vasodilation(64.0, H) == pytest.approx(1.0, abs=1e-9)
    assert act.vasodilation(120.0, H) == pytest.approx(1.65)
    assert act.vasodilation(1e6, H) == pytest.approx(H.tau_max)
    assert act.vasodilation(-1e6, H) == 1.0


def _drive(n, heart=64.0):
    return {"r_p": np.zeros(n), "heart_rate": np.full(n, heart)}


def test_heart_phase_and_latched_rate():
    """At 60 beats/min a beat lasts one 1 s window; a new demand takes effect at the next beat."""
    a = act.Actuator(Params(), Scenario())
    s = a.initial_state()
    a.advance(0, s, _drive(a.n, 60.0))
    assert min(s["x"][1], 1.0 - s["x"][1]) < 1e-9          # one full beat
    _, mon1 = a.advance(1, s, _drive(a.n, 120.0))
    _, mon2 = a.advance(2, s, _drive(a.n, 120.0))
    assert np.all(mon1[2] == 60.0)                         # beat in progress keeps its rate
    assert np.all(mon2[2] == 120.0)
    theta = np.concatenate([mon1[1][-1:], mon2[1]])
    assert np.sum(np.diff(theta) < 0) == 2                  # two beats per second at 120/min


def test_spirometry_phases_sequence():
    p = Params()
    sc = spirometry_test(t_request=0.5)
    a = act.Actuator(p, sc)
    s = a.initial_state()
    r = np.zeros(a.n)
    r[600:] = 0.7                                  # a burst onset at t = 0.6 s
    phases = []
    for k in range(6):
        _, mon = a.advance(k, s, {"r_p": r if k == 0 else np.full(a.n, 0.8),
                                  "heart_rate": np.full(a.n, 64.0)})
        phases.append(mon[4])
    ph = np.concatenate(phases)
    assert ph[599] == act.IDLE and ph[600] == act.BOOST
    assert ph[2599] == act.BOOST and ph[2600] == act.FORCED
    assert ph[-1] == act.RESIDUAL


def test_sensor_means_and_gains():
    p = Params().replace(sensor={"K_CO2_s": 1.1})
    s = Sensor(p)
    n = s.n
    u = {"p_o2_sa": np.full(n, 95.0), "p_co2_sa": np.full(n, 40.0), "hco3_sa": np.full(n, 0.024),
         "p_o2_b": np.full(n, 33.0), "p_co2_b": np.full(n, 48.0), "hco3_b": np.full(n, 0.029),
         "arterial_delay": np.full(n, 16.0)}
    y, _ = s.advance(0, s.initial_state(), u)
    assert y["p_o2_s"][0] == pytest.approx(64.0)
    assert y["p_co2_s"][0] == pytest.approx(1.1 * 44.0)
    assert y["hco3_s"][0] == pytest.approx(0.0265)
    assert y["p_o2_sa_s"][0] == 95.0


def test_block_rejects_bad_window():
    s = Sensor(Params())
    n = s.n
    u = {name: np.ones(n) for name in s.input_names}
    u["p_o2_sa"][3] = np.nan
    with pytest.raises(ValueError, match="p_o2_sa"):
        s.advance(0, {}, u)
    with pytest.raises(ValueError, match="samples"):
        s.advance(0, {}, {name: np.ones(n - 1) for name in s.input_names})


def test_blocks_declare_the_parameter_groups_they_read():
    from copd_twin.model.loop import make_blocks
    from copd_twin.model.params import GROUPS
    blocks = make_blocks(Params(), Scenario())
    used = set()
    for b in blocks.values():
        assert b.param_groups and set(b.param_groups) <= set(GROUPS)
        used |= set(b.param_groups)
    assert used == set(GROUPS)          # every parameter belongs to some block
