"""Stability of the chemoreflex and heart-rate loops (issue 13, item 1; studies.stability).

Each identification (closed loop to the operating point, then three broken-loop multisine
records) takes about 30 s here; the results are module-scope fixtures shared by the tests.
"""

import numpy as np
import pytest

from copd_twin.model.params import Params
from copd_twin.studies import STUDIES
from copd_twin.studies import stability as st


@pytest.fixture(scope="module")
def rest():
    return st.analyse(Params(), 0.21)


@pytest.fixture(scope="module")
def hypoxic():
    return st.analyse(Params(), 0.12)


@pytest.fixture(scope="module")
def spec_gain():
    """A CO2 span of 1.4 mmHg (3.3 times the current CO2 loop gain) without smoothing: clearly
    unstable (CO2 loop margin ~0.5; V_E swings in simulation). At 2 mmHg the margin is near
    0.9, too marginal for a clear-cut case."""
    return st.analyse(st.variant_params({"co2_span": 1.4, "tau_g": 0.05}), 0.21)


def test_registered():
    assert STUDIES["stability"] is st


def test_margins_math_on_a_known_loop():
    """A delay and a lag, L = k exp(-sT)/(1 + s tau): the phase crossover and the gain margin
    follow analytically (tolerance: the grid, 0.5 %)."""
    f = st.dense_grid(n=20000)
    k, T, tau = 3.0, 16.0, 60.0
    s = 2j * np.pi * f
    m = st.margins(f, k * np.exp(-s * T) / (1 + s * tau))
    w180 = 2 * np.pi * m["f_180"]
    assert w180 * T + np.arctan(w180 * tau) == pytest.approx(np.pi, rel=5e-3)
    assert m["gm"] == pytest.approx(np.sqrt(1 + (w180 * tau) ** 2) / k, rel=5e-3)
    assert m["dc"] == pytest.approx(k, rel=1e-3) and m["stable"]


def test_margin_positive_at_rest_default(rest):
    """Default parameters at 21 % O2: the whole 3 x 3 loop has gain margin > 1.2 and phase
    margin > 20 deg (generalized Nyquist), and the closed loop settles."""
    assert rest["mimo"]["gm"] > 1.2
    assert rest["mimo"]["pm"] > 20.0
    assert rest["siso"]["co2"]["gm"] > 1.5
    assert st.stable_by_simulation(rest["op"])


def test_margin_positive_at_12_percent_default(hypoxic):
    """Default parameters at 12 % O2: the whole loop has gain margin > 1.2 (1.67 in the
    report) and the closed-loop simulation settles, as the analysis predicts."""
    assert hypoxic["mimo"]["gm"] > 1.2 and hypoxic["mimo"]["stable"]
    assert st.stable_by_simulation(hypoxic["op"])


def test_prediction_agrees_with_simulation(rest, spec_gain):
    """Stable case (default, rest): margin > 1 and V_E settles (< 2 % slow oscillation).
    Unstable case (co2_span 2 mmHg, no smoothing, rest): the CO2 loop's gain margin < 1 and
    V_E keeps oscillating (> 3 %) at a period within 35 % of 1 / f_180 of the CO2 loop. (The
    whole-loop eigenlocus margin is not used there: around a point that is the mean of a
    large oscillation its locus tracking picks spurious crossings, docs/model.md caveats.)"""
    assert rest["mimo"]["stable"] and rest["op"]["ve_osc_second"] < 0.02
    co2, op = spec_gain["siso"]["co2"], spec_gain["op"]
    assert not co2["stable"] and co2["gm"] < 0.9
    assert op["ve_osc_second"] > 0.03
    assert op["ve_osc_period_s"] == pytest.approx(1.0 / co2["f_180"], rel=0.35)


def test_static_loop_gain_bounds_the_identified_lines(rest):
    """The static CO2 loop gain (two broken-loop runs with the CO2 input held at op -/+ 0.5
    mmHg, 4000 s to settle: the blood CO2 store's tau is ~1000 s, 72 ml/mmHg of blood over
    the 4.3 ml/min per mmHg the lungs eliminate more; mean of the next 200 s) exceeds 1 and
    bounds the identified CO2 loop from above at its lowest line (a low-pass loop), within
    10 %. The fit's extrapolated DC ("dc" in the table) is not pinned by lines down to
    0.56 mHz when the slowest pole sits near 0.16 mHz, so it is not compared."""
    loop, op = st.settled_loop(Params(), 0.21, st.Settings())
    g = st.static_gain(loop, op, "co2", 0.5, settle=4000.0, average=200.0)
    static = -g["p_co2_s"]
    lowest = abs(complex(*rest["lines"]["co2"]["p_co2_s"][0]))
    assert static > 1.0                   # the DC loop gain of the CO2 loop exceeds 1
    assert lowest <= 1.1 * static
