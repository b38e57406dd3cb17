"""The what-if forecast core (copd_twin.whatif): exact against the loop it forks, window by
window and bit for bit, with and without an intervention; forks of a pipelined cut; requests
refused in one line naming the field; alert firings read off the forecast's own vital signs."""
import dataclasses

import numpy as np
import pytest

from copd_twin.model.config import load_params
from copd_twin.model.loop import ORDER, ClosedLoop
from copd_twin.model.scenario import Scenario
from copd_twin.streams.alerts import load_config
from copd_twin.whatif import fork as forks
from copd_twin.whatif import forecast, request

PRESET = 'copd-hypoxaemic'
WARM = 20            # windows run before the fork
HORIZON = 40.0       # s forecast


def _loop(scenario=None):
    loop = ClosedLoop(load_params(PRESET), scenario or Scenario(duration=3600.0))
    loop.run(WARM * loop.n * loop.params.numerics.dt, record=False)
    return loop


def _same_steps(a, b):
    """Differences between two ClosedLoop.step results (signals and monitors)."""
    bad = []
    for part in ('signals', 'monitors'):
        assert set(a[part]) == set(b[part])
        for name in a[part]:
            x, y = a[part][name], b[part][name]
            pairs = x.items() if isinstance(x, dict) else [('', x)]
            for field, v in pairs:
                w = y[field] if isinstance(y, dict) else y
                if not np.array_equal(v, w):
                    bad.append(f'{part}.{name}.{field}')
    return bad


def _forecast_steps(fk, scenario, intervention=None, horizon=HORIZON, rules=()):
    got = []
    fc = forecast.run(fk, scenario, intervention, horizon, rules,
                      each=lambda k, res: got.append((k, res)))
    return fc, got


def test_forecast_without_intervention_equals_the_loop_window_by_window():
    loop = _loop()
    fk = forks.from_loop(loop)
    fc, got = _forecast_steps(fk, loop.scenario)
    assert len(got) == len(fc.t) == round(HORIZON / fk.window)
    for k, res in got:
        assert k == loop.k
        bad = _same_steps(res, loop.step())
        assert not bad, f'window {k}: {bad}'
    # the fork is untouched: a second forecast from it is the same
    again = forecast.run(fk, loop.scenario, None, HORIZON)
    for s, v in fc.vitals.items():
        assert np.array_equal(v, again.vitals[s], equal_nan=True), s


def test_forecast_with_an_fio2_step_equals_a_run_with_the_step_at_that_window():
    loop = _loop()
    fk = forks.from_loop(loop)
    step = request.Intervention(fio2=((0.0, 0.28),))
    fc, got = _forecast_steps(fk, loop.scenario, step)
    ref = ClosedLoop(load_params(PRESET),
                     Scenario(duration=3600.0, fio2=((0.0, 0.21), (fk.t, 0.28))))
    for _ in range(fk.k):
        ref.step()
    for k, res in got:
        assert k == ref.k
        bad = _same_steps(res, ref.step())
        assert not bad, f'window {k}: {bad}'
    assert fc.label == 'FiO2 0.28'
    assert fc.end('spo2', 10.0) > forecast.run(fk, loop.scenario, None, HORIZON).end('spo2', 10.0)


def test_a_cut_inside_the_pipeline_forks_the_same_loop():
    """The distributed twin's checkpoints are of two windows at most (a block has advanced
    window k, the next not yet): a fork of such a cut, its input in flight included, goes on as
    the loop does."""
    loop = _loop()
    snapshot = forks.from_loop(loop)                      # the same state, kept aside
    k, value, saved = loop.k, loop.gases, {}
    start = 2                                              # sensor and controller advanced k
    mons = {}
    for b in ORDER[:start]:
        value, mons[b] = loop.blocks[b].advance(k, loop.states[b], value)
    for i, b in enumerate(ORDER):
        saved[b] = forks.Saved(k + 1 if i < start else k, k, loop.states[b],
                               value if i == start - 1 else loop.gases,
                               loop.blocks[b].params, mons.get(b))
    fk = forks.from_saved(saved)
    assert (fk.k, fk.start) == (k, start)
    whole = forecast.run(snapshot, loop.scenario, None, HORIZON)
    cut = forecast.run(fk, loop.scenario, None, HORIZON)
    for s in whole.vitals:
        assert np.array_equal(whole.vitals[s], cut.vitals[s], equal_nan=True), s


def test_checkpoints_of_no_one_moment_are_refused():
    loop = _loop()
    base = {b: forks.Saved(loop.k, loop.k, loop.states[b], loop.gases, loop.params)
            for b in ORDER}
    forks.from_saved(base)                                  # all at window k: a cut
    for bad in ({'controller': loop.k + 1},                 # ahead of the sensor upstream
                {'process': loop.k - 1},                    # two windows apart
                {'sensor': loop.k + 2}):
        saved = {b: dataclasses.replace(s, next_window=bad.get(b, s.next_window))
                 for b, s in base.items()}
        with pytest.raises(forks.NotACut):
            forks.from_saved(saved)
    with pytest.raises(forks.NotACut, match='actuator'):
        forks.from_saved({b: s for b, s in base.items() if b != 'actuator'})


def test_each_rule_fires_at_the_first_window_its_condition_holds():
    loop = _loop()
    rules = load_config('config/streams_copd.yaml')['rules']
    fc = forecast.run(forks.from_loop(loop), loop.scenario,
                      request.Intervention(fio2=((5.0, 0.12),)), 60.0, rules)
    low = fc.firings['spo2_low']
    assert low is not None and low.t > fc.t_fork + 5.0
    rule = next(r for r in rules if r.name == 'spo2_low')
    first = np.flatnonzero(fc.vitals['spo2'] < rule.limit)[0]
    assert low.t == fc.t[first] and low.value == fc.vitals['spo2'][first]
    above = fc.firings['spo2_above_band']
    assert above is None or above.t - fc.t_fork >= 60.0       # 'for: 60' s of the rule
    out = fc.to_dict()
    assert out['source'] == 'forecast' and out['alerts']['spo2_low']['in_s'] == low.t - fc.t_fork
    assert len(out['per_minute']['t']) == 1


def test_first_firings_equal_the_observers_engine_fed_every_sample():
    """forecast.firings_of feeds each rule from its first violating sample on: the same first
    firings as the AlertEngine fed every window of every vital sign in the observer's order
    (holds, hysteresis and gaps of NaN included)."""
    from copd_twin.streams.alerts import RAISED, AlertEngine
    rules = forecast.forecast_rules(load_config('config/streams_copd.yaml')['rules'])
    rng = np.random.default_rng(5)
    t = 100.0 + np.arange(900.0)
    for trial in range(6):
        vitals = {}
        for s in forecast.VITALS:
            lims = [r.limit for r in rules if r.signal == s] or [50.0]
            wave = np.mean(lims) + (1 + trial) * np.sin(t / (20 + 7 * trial)) * np.ptp(lims + [10])
            v = wave + rng.normal(0, 1.0, t.size)
            v[rng.random(t.size) < 0.05] = np.nan
            vitals[s] = v
        engine, want = AlertEngine(rules), {r.name: None for r in rules}
        for w, tw in enumerate(t):
            for s in forecast.VITALS:
                if np.isfinite(vitals[s][w]):
                    for ev in engine.on_sample(s, float(tw), float(vitals[s][w]), source='forecast'):
                        if ev.state == RAISED and want[ev.name] is None:
                            want[ev.name] = (float(tw), float(vitals[s][w]), ev.text)
        got = forecast.firings_of(rules, t, vitals)
        assert {n: None if f is None else (f.t, f.value, f.text) for n, f in got.items()} == want
        assert any(f is not None for f in got.values())


@pytest.mark.parametrize('spec, field', [
    ({'fio2': 1.5}, 'fio2'), ({'fio2': [[0, 0.3], [-5, 0.4]]}, 'fio2[1].t'),
    ({'fico2': 0.5}, 'fico2'), ({'metabolism': 9}, 'metabolism'),
    ({'horizon': 1e9}, 'horizon'), ({'horizon': 'long'}, 'horizon'),
    ({'protocol': 'scuba'}, 'protocol'), ({'target': 'spo2=92:88', 'vary': 'fio2'}, 'target'),
    ({'target': 'spo2=88:92'}, 'target'), ({'target': 'spo2=88:92', 'vary': 'peep'}, 'vary'),
    ({'params': {'lungs.nothing': 1.0}}, 'params'), ({'fio': 0.3}, 'fio'),
])
def test_bad_requests_get_one_line_naming_the_field(spec, field):
    with pytest.raises(request.RequestError) as e:
        request.parse(spec)
    text = str(e.value)
    assert '\n' not in text and field in text


def test_a_protocol_sets_what_the_request_leaves_open():
    r = request.parse({'protocol': 'hypoxic-challenge'})
    assert r.intervention.fio2 == ((0.0, 0.15),) and r.horizon == 1200.0
    r = request.parse({'protocol': 'exertion', 'metabolism': 3})
    assert r.intervention.metabolism == ((0.0, 3.0),)


def test_titration_finds_the_lowest_level_reaching_the_band():
    from copd_twin.whatif.titration import STEADY_S, titrate
    loop = _loop()
    fk = forks.from_loop(loop)
    target = request.Target.parse('spo2=93:97')
    t = titrate(fk, loop.scenario, target, request.Intervention(), 60.0)
    assert t.chosen is not None and t.chosen in t.tried
    levels = sorted(t.tried)
    steady = {lv: t.tried[lv].end('spo2', STEADY_S) for lv in levels}
    assert steady[t.chosen] >= target.lo
    assert all(steady[lv] < target.lo for lv in levels if lv < t.chosen)
    assert len(t.tried) < 8                      # bisection, not every level
    assert t.holds == (steady[t.chosen] <= target.hi)
    d = t.to_dict()
    assert d['paco2_cost_mmhg'] == d['steady_paco2'] - t.tried[0.21].end('paco2', STEADY_S)


def test_early_warning_raises_once_and_clears_when_no_longer_forecast():
    from copd_twin.streams.alerts import ACTIVE, CLEARED, RAISED
    from copd_twin.whatif.warning import EarlyWarning
    loop = _loop()
    fk = forks.from_loop(loop)
    rules = load_config('config/streams_copd.yaml')['rules']
    low = forecast.run(fk, loop.scenario, request.Intervention(fio2=((10.0, 0.12),)), 60.0,
                       rules)
    ok = forecast.run(fk, loop.scenario, request.Intervention(fio2=((0.0, 0.40),)), 60.0,
                      rules)
    w = EarlyWarning()
    first = w.update(low)
    spo2 = [e for e in first if e.name == 'forecast_spo2_low']
    assert [e.state for e in spo2] == [RAISED] and 'spo2 predicted < 88 %' in spo2[0].text
    assert spo2[0].t == low.t_fork
    assert [e.state for e in w.update(low) if e.name == 'forecast_spo2_low'] == [ACTIVE]
    assert [e.state for e in w.update(ok) if e.name == 'forecast_spo2_low'] == [CLEARED]


def test_a_rolling_forecast_extends_when_the_twin_followed_it_and_restarts_when_not():
    from copd_twin.measures.vitals import POINT
    from copd_twin.whatif.warning import Rolling
    loop = _loop()
    rules = [r for r in load_config('config/streams_copd.yaml')['rules'] if r.signal == 'spo2']
    horizon = 60.0
    rolling = Rolling(horizon, rules)
    rolling.update(forks.from_loop(loop), loop.scenario)
    for _ in range(15):                               # the live twin goes on as forecast
        loop.step()
    later = forks.from_loop(loop)
    got = rolling.update(later, loop.scenario)
    assert (rolling.started, rolling.extended) == (1, 1)
    fresh = forecast.run(later, loop.scenario, None, horizon, rules)
    assert got.t_fork == fresh.t_fork and np.array_equal(got.t, fresh.t)
    # the fresh one averages RR_BREATHS breaths of its own only after ~5 onsets
    settled = fresh.t >= fresh.t_fork + 35.0
    for s in POINT:                                   # the signals of one instant: exact
        assert np.array_equal(got.vitals[s], fresh.vitals[s]), s
    for s in set(fresh.vitals) - set(POINT):          # volumes summed from another start
        np.testing.assert_allclose(got.vitals[s][settled], fresh.vitals[s][settled],
                                   rtol=1e-12, err_msg=s)
    assert got.firings == fresh.firings
    # a parameter pushed to the live twin: the forecast starts afresh
    pushed = dataclasses.replace(later, params={
        b: p.replace(lungs={'E_T': p.lungs.E_T * 1.1}) for b, p in later.params.items()})
    rolling.update(pushed, loop.scenario)
    assert (rolling.started, rolling.extended) == (2, 1)


def test_a_driven_setting_in_force_at_the_fork_is_held_by_the_forecast():
    """The live twin's process used FiO2 0.28 (a blender setting driving it) while its scenario
    says air: the forecast without intervention goes on at 0.28, as the twin does."""
    driven = Scenario(duration=3600.0, fio2=((0.0, 0.28),))
    loop = ClosedLoop(load_params(PRESET), driven)
    for _ in range(WARM - 1):
        loop.step()
    last = loop.step()['monitors']['process']
    saved = {b: forks.Saved(loop.k, loop.k, loop.states[b], loop.gases, loop.params,
                            last if b == 'process' else None) for b in ORDER}
    fk = forks.from_saved(saved)
    assert fk.used == {'fio2': 0.28, 'fico2': 0.0}
    air = Scenario(duration=3600.0)                        # what the node's scenario says
    held = forks.as_used(air, fk)
    assert held.fio2 == ((0.0, 0.28),) and held.fico2 == air.fico2
    assert forks.as_used(driven, fk) is driven             # nothing driven: the scenario
    fc, got = _forecast_steps(fk, held)
    for k, res in got:
        assert not _same_steps(res, loop.step()), k
