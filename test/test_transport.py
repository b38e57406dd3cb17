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


def test_hinted_lookup_finds_the_binary_search_bracket():
    """A hint (the row of the previous bracket) only shortens the search: the same values bit
    for bit as without it, from a good, a stale, a far or no hint, on a wrapped ring whose Q
    rises in beats (flat stretches included, where q_sa is zero)."""
    rng = np.random.default_rng(7)
    ring, meta = tr.new_ring(3000)
    Q = 0.0
    for i in range(7000):
        Q += max(0.0, np.sin(2 * np.pi * i / 800)) * 0.4
        tr.ring_push(ring, meta, 1e-3 * i, Q, i, 2.0 * i, rng.random(), 0, 0, 0)
    q_lo, q_hi = ring[(meta[0] + 1) % 3000, 1], ring[meta[0], 1]
    targets = np.sort(rng.uniform(q_lo, q_hi, 400))
    on_rows = ring[rng.integers(0, 3000, 100), 1]   # exactly on stored Q, flat stretches too
    targets = np.concatenate([targets, np.sort(on_rows), rng.uniform(q_lo, q_hi, 100),
                              [q_lo, q_hi, q_lo - 1]])
    hint = -1
    plain, hinted = np.zeros(4), np.zeros(4)
    for k, q in enumerate(targets):
        if k % 97 == 0:
            hint = int(rng.integers(0, 3000))        # a hint from anywhere in the ring
        flag = tr.ring_lookup(ring, meta, q, tr.COL_LV, plain)
        hinted_flag, hint = tr.ring_lookup_from(ring, meta, q, tr.COL_LV, hinted, hint)
        assert hinted_flag == flag
        assert np.array_equal(plain, hinted)


def test_arterial_delay_is_volume_over_flow():
    ring, meta = tr.new_ring(40000)
    q, dt = 69.0, 1e-3
    for i in range(40000):
        t = (i - 39999) * dt
        tr.ring_push(ring, meta, t, q * t, 0, 0, 0, 0, 0, 0)
    ahead = np.zeros((1000, len(tr.AHEAD_COLUMNS)))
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
