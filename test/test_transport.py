"""Transport delays (S.23): ring buffer lookup and the delay at constant flow."""

import numpy as np
import pytest

from copd_twin.model import transport as tr
from copd_twin.model.params import Params


def test_ring_lookup_interpolates_and_flags_outside():
    ring, meta = tr.new_ring(50)
    for i in range(80):                      # wraps around: rows 30..79 remain
        t = 0.1 * i
        tr.ring_push(ring, meta, t, 10.0 * t, t, 2 * t, 3 * t, -t, -2 * t, -3 * t)
    out = np.zeros(4)
    assert tr.ring_lookup(ring, meta, 50.05, tr.COL_LV, out) == 0
    np.testing.assert_allclose(out, [5.005, 10.01, 15.015, 5.005])
    assert tr.ring_lookup(ring, meta, 50.05, tr.COL_TISSUE, out) == 0
    np.testing.assert_allclose(out[:3], [-5.005, -10.01, -15.015])
    assert tr.ring_lookup(ring, meta, 1.0, tr.COL_LV, out) == -1     # older than history
    assert out[3] == pytest.approx(3.0)
    assert tr.ring_lookup(ring, meta, 1e9, tr.COL_LV, out) == 1


def test_arterial_delay_is_volume_over_flow():
    ring, meta = tr.new_ring(40000)
    q, dt = 69.0, 1e-3
    for i in range(40000):
        t = (i - 39999) * dt
        tr.ring_push(ring, meta, t, q * t, 0, 0, 0, 0, 0, 0)
    ahead = np.zeros((1000, 4))
    clamped = tr.arterial_lookahead(ring, meta, 0.0, 0.0, q, dt, 1000, 1100.0, ahead, np.zeros(4))
    assert clamped == 0
    np.testing.assert_allclose(ahead[:, 3], 1100.0 / q, rtol=1e-9)


def test_brain_step_exact():
    c = tr.brain_step(0.5, 0.52, 0.7, 11.0, 900.0, 2.0)
    c_eq = 0.52 + 0.7 / 11.0
    assert c == pytest.approx(c_eq + (0.5 - c_eq) * np.exp(-11.0 * 2.0 / 900.0))


def test_tissue_outflow_fick():
    p = Params()
    c_o2, c_co2, z = tr.tissue_outflow(0.19, 0.50, 70.0, 1.0, p.transport, p.blood)
    assert c_o2 == pytest.approx(0.19 - p.transport.M_S_O2 / 70.0)
    assert c_co2 == pytest.approx(0.50 + p.transport.M_S_CO2 / 70.0)
    assert z > 0
