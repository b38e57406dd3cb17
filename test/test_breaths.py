"""Breath onsets and rates (copd_twin.measures.breaths) against hand-computed traces."""
import numpy as np
import pytest

from copd_twin.measures.breaths import mean_rate, onsets, onsets_after


def test_onsets_are_where_the_signal_rises_through_zero():
    x = np.array([-1.0, 0.0, 2.0, 1.0, -0.5, 0.0, 0.0, 0.3, -1.0, 4.0])
    #              0     1    2    3     4     5    6    7     8    9
    np.testing.assert_array_equal(onsets(x), [2, 7, 9])     # 0 -> 2, 0 -> 0.3, -1 -> 4
    assert onsets(np.ones(5)).size == 0 and onsets(np.array([])).size == 0


def test_a_window_continuing_a_stream_finds_an_onset_at_its_first_sample():
    np.testing.assert_array_equal(onsets_after(-0.2, [0.5, 1.0, -1.0, 2.0]), [0, 3])
    np.testing.assert_array_equal(onsets_after(0.1, [0.5, 1.0, -1.0, 2.0]), [3])


def test_the_rate_of_a_sine_breathing_at_12_per_minute():
    dt = 0.001
    t = np.arange(0.0, 60.0, dt)
    q = np.sin(2 * np.pi * t / 5.0 - 0.1)                    # a breath every 5 s
    on = onsets(q)
    assert on.size == 12
    assert mean_rate(on, dt) == pytest.approx(12.0, rel=1e-6)
    assert mean_rate(on[:1], dt) == 0.0
