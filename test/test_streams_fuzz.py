"""Property-based fuzzing of every ingestion path (hypothesis): no crash, every bad sample
accounted for in the counts with its reason, every good one delivered unchanged and in order.

Paths: the validator itself, CSV files (cells and rows), WFDB records (values and damaged
files), rosbag2/MCAP files (messages and damaged files), and live readings into the observer.
"""
import math
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from streams_helpers import write_bag
from copd_twin.streams.observer import HELD, MEASURED, Observer
from copd_twin.streams.readings import Reading, check_reading
from copd_twin.streams.sources import StreamError, load_recording
from copd_twin.streams.spec import DEVICES, SIGNAL_DEVICE
from copd_twin.measures.catalogue import SIGNALS
from copd_twin.streams.validate import REASONS, Validator

FUZZ = settings(max_examples=60, deadline=None, derandomize=False,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
MEASURED_SIGNALS = sorted(s for s in SIGNALS if s in SIGNAL_DEVICE)
SCALARS = sorted(s for s in MEASURED_SIGNALS if not SIGNALS[s].waveform)
BIG = 1e5       # beyond every range and every unit heuristic's window


def good_value(signal):
    spec = SIGNALS[signal]
    return st.floats(spec.lo, spec.hi, allow_nan=False).filter(
        lambda v: not (spec.zero_missing and v == 0.0))


def bad_value(signal):
    """(value, expected reason) of a sample that must be rejected whatever its time."""
    spec = SIGNALS[signal]
    kinds = [st.just((math.nan, "nan")), st.sampled_from([(math.inf, "inf"), (-math.inf, "inf")]),
             st.floats(BIG, 1e300).map(lambda v: (v, "out_of_range"))]
    if spec.zero_missing:
        kinds.append(st.just((0.0, "zero_missing")))
    if spec.lo >= 0:
        kinds.append(st.floats(-1e300, -1e-3).map(lambda v: (v, "negative")))
    return st.one_of(kinds)


@st.composite
def sample_stream(draw):
    """A signal and a sequence of (t, v, expected reason or '') with a known good subset."""
    signal = draw(st.sampled_from(MEASURED_SIGNALS))
    items, last_good = [], None
    t = draw(st.floats(0, 1e6))
    for _ in range(draw(st.integers(0, 40))):
        kind = draw(st.sampled_from(["good", "good", "value", "order", "dup", "time"]))
        if kind == "good":
            t += draw(st.floats(1e-3, 100.0))
            items.append((t, draw(good_value(signal)), ""))
            last_good = t
        elif kind == "value":
            t += draw(st.floats(1e-3, 100.0))
            v, reason = draw(bad_value(signal))
            items.append((t, v, reason))
        elif kind == "order" and last_good is not None:
            items.append((last_good - draw(st.floats(1e-3, 1e3)),
                          draw(good_value(signal)), "out_of_order"))
        elif kind == "dup" and last_good is not None:
            items.append((last_good, draw(good_value(signal)), "duplicate"))
        elif kind == "time":
            items.append((draw(st.sampled_from([math.nan, math.inf, -math.inf])),
                          draw(good_value(signal)), "bad_time"))
    return signal, items


def assert_accounted(counts, signal, n_total):
    acc = counts.accepted.get(signal, 0)
    rej = counts.rejected.get(signal, {})
    assert set(rej) <= set(REASONS)
    assert acc + sum(rej.values()) == n_total


@FUZZ
@given(sample_stream(), st.booleans())
def test_validator_accounts_for_every_sample(stream, batched):
    signal, items = stream
    val = Validator()
    if batched and items:
        t, v, expected = zip(*items)
        c = val.check(signal, list(t), list(v))
        reasons, values = c.reasons, list(c.values)
    else:
        reasons, values = [], []
        for t, v, _ in items:
            c = val.check(signal, t, v)
            reasons.append(c.reasons[0])
            values.append(c.values[0])
    assert reasons == [e for _, _, e in items]
    good = [(v, out) for (_, v, e), out in zip(items, values) if not e]
    assert all(v == out for v, out in good)           # delivered unchanged (canonical unit)
    assert all(math.isnan(out) for (_, _, e), out in zip(items, values) if e)
    assert_accounted(val.counts, signal, len(items))


@FUZZ
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True),
       st.floats(0, 1e9))
def test_validator_clock_checks_never_crash(t, v, clock):
    val = Validator()
    for signal in MEASURED_SIGNALS:
        c = val.check(signal, t, v, clock=clock)
        ok = c.ok[0]
        if ok:
            spec = SIGNALS[signal]
            assert spec.lo <= c.values[0] <= spec.hi
            assert clock - spec.max_past <= t <= clock + spec.max_future
        assert_accounted(val.counts, signal, 1)


# --- CSV --------------------------------------------------------------------------------------
GARBAGE = st.text(alphabet="bcdfghjkmpqrsvwxz", min_size=1, max_size=6)


@st.composite
def csv_case(draw):
    signals = draw(st.lists(st.sampled_from(MEASURED_SIGNALS), min_size=1, max_size=3,
                            unique=True))
    header = ["t"] + signals + ["junk"]
    lines, expected = [",".join(header)], {s: [] for s in signals}   # (reason or '', value)
    t = 0.0
    for _ in range(draw(st.integers(0, 25))):
        kind = draw(st.sampled_from(["row"] * 4 + ["short", "long", "quote", "badtime"]))
        cells, exp = [], {}
        for s in signals:
            ck = draw(st.sampled_from(["good", "good", "empty", "nantok", "garbage", "bad"]))
            if ck == "good":
                v = draw(good_value(s))
                cells.append(repr(v))
                exp[s] = ("", v)
            elif ck == "empty":
                cells.append("")
                exp[s] = ("empty", None)
            elif ck == "nantok":
                cells.append("NaN")
                exp[s] = ("nan", None)
            elif ck == "garbage":
                cells.append(draw(GARBAGE))
                exp[s] = ("unparseable", None)
            else:
                v, reason = draw(bad_value(s))
                cells.append(repr(v) if math.isfinite(v) else
                             "nan" if math.isnan(v) else "inf" if v > 0 else "-inf")
                exp[s] = (reason, None)
        if kind == "badtime":
            tcell = draw(GARBAGE)
            exp = {s: (r if r in ("empty", "unparseable") else "bad_time", None)
                   for s, (r, _) in exp.items()}
        else:
            t += draw(st.floats(1e-3, 50.0))
            tcell = repr(t)
        row = [tcell] + cells + [draw(GARBAGE)]
        if kind == "short":
            row = row[:draw(st.integers(1, len(row) - 1))]
        elif kind == "long":
            row = row + ["x"] * draw(st.integers(1, 3))
        elif kind == "quote":
            j = draw(st.integers(0, len(row) - 1))
            row[j] = '"' + row[j]
        if kind in ("short", "long", "quote"):
            exp = {s: ("malformed_row", None) for s in signals}
        lines.append(",".join(row))
        for s in signals:
            expected[s].append(exp[s])
    return "\n".join(lines) + "\n", signals, expected


def delivered(rec, signal):
    """Accepted values of ``signal`` in the readings, in file order."""
    dev, field = SIGNAL_DEVICE[signal]
    out = []
    for r in rec.readings:
        if r.device == dev and field in r.values:
            a = np.atleast_1d(np.asarray(r.values[field], dtype=float))
            out += [float(x) for x in a if math.isfinite(x)]
    return out


@FUZZ
@given(csv_case())
def test_csv_every_cell_accounted_for(tmp_path_factory, case):
    text, signals, expected = case
    f = tmp_path_factory.mktemp("csv") / "f.csv"
    f.write_text(text)
    rec = load_recording(f)
    snap = rec.counts.snapshot()
    n_rows = len(text.splitlines()) - 1
    for s in signals:
        exp = expected[s]
        want = {}
        for reason, _ in exp:
            if reason:
                want[reason] = want.get(reason, 0) + 1
        assert snap["rejected"].get(s, {}) == want, s
        assert delivered(rec, s) == [v for r, v in exp if not r]
        assert_accounted(rec.counts, s, n_rows)
    assert snap["notes"]["f.csv"] == {"unknown_column:junk": n_rows}


@FUZZ
@given(st.binary(max_size=400))
def test_csv_random_bytes_never_crash(tmp_path_factory, data):
    f = tmp_path_factory.mktemp("csvb") / "f.csv"
    f.write_bytes(b"t,spo2,HR\n" + data)
    rec = load_recording(f)
    n = max(len([ln for ln in (b"t,spo2,HR\n" + data).decode("utf-8", "replace")
                 .replace("\x00", "").splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")]) - 1, 0)
    for s in ("spo2", "heart_rate"):
        assert_accounted(rec.counts, s, n)


# --- WFDB -------------------------------------------------------------------------------------
@FUZZ
@given(st.lists(st.tuples(st.floats(-50, 400), st.floats(-50, 400)), min_size=1, max_size=40),
       st.sampled_from([1 / 60, 1.0, 125.0]), st.lists(st.integers(0, 39), max_size=5))
def test_wfdb_values_accounted_for(tmp_path_factory, rows, fs, nan_rows):
    import wfdb
    d = tmp_path_factory.mktemp("wfdb")
    sig = np.array(rows, dtype=float)
    sig = np.round(sig, 1)
    for i in nan_rows:
        if i < len(sig):
            sig[i, 0] = np.nan
    sig[::5, 1] = 0.0
    wfdb.wrsamp("r", fs=fs, units=["%", "bpm"], sig_name=["SpO2", "HR"], p_signal=sig,
                fmt=["16", "16"], adc_gain=[10.0, 10.0], baseline=[0, 0], write_dir=str(d))
    rec = load_recording(d / "r.hea")
    for s in ("spo2", "heart_rate"):
        assert_accounted(rec.counts, s, len(sig))
        vals = delivered(rec, s)
        assert all(SIGNALS[s].lo <= v <= SIGNALS[s].hi for v in vals)
    assert rec.counts.accepted.get("heart_rate", 0) <= len(sig) - len(sig[::5])


@pytest.fixture(scope="module")
def wfdb_copy(tmp_path_factory):
    from streams_helpers import DATA
    d = tmp_path_factory.mktemp("wfdb_src")
    for f in ("s25047-2704-05-04-10-44n.hea", "3234460n.dat"):
        shutil.copy(DATA / f, d / f)
    return d


@FUZZ
@given(st.integers(0, 1007), st.binary(min_size=0, max_size=8), st.booleans())
def test_wfdb_damaged_files(tmp_path_factory, wfdb_copy, cut, junk, damage_header):
    d = tmp_path_factory.mktemp("wfdb_bad")
    hea = (wfdb_copy / "s25047-2704-05-04-10-44n.hea").read_bytes()
    dat = (wfdb_copy / "3234460n.dat").read_bytes()
    if damage_header:
        hea = hea[:cut % len(hea)] + junk + hea[cut % len(hea):]
    else:
        dat = dat[:cut] + junk
    (d / "s25047-2704-05-04-10-44n.hea").write_bytes(hea)
    (d / "3234460n.dat").write_bytes(dat)
    try:
        rec = load_recording(d / "s25047-2704-05-04-10-44n.hea")
    except StreamError:
        return
    for s in rec.counts.names():
        vals = delivered(rec, s)
        assert all(SIGNALS[s].lo <= v <= SIGNALS[s].hi for v in vals)


# --- rosbag2 / MCAP and live readings -----------------------------------------------------------
def any_value():
    return st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                     st.floats(-10, 200), st.sampled_from([0.0, 0.95, 40.0, math.nan]))


@st.composite
def readings(draw, max_n=15):
    out = []
    t = draw(st.floats(0, 1e4))
    for _ in range(draw(st.integers(0, max_n))):
        device = draw(st.sampled_from(sorted(DEVICES)))
        dev = DEVICES[device]
        t = draw(st.one_of(st.just(t), st.floats(0, 2e4),
                           st.floats(0.001, 5).map(lambda d, t=t: t + d)))
        values = {f: draw(any_value()) for f, _ in dev.scalars}
        for f, _ in dev.waveforms:
            values[f] = np.array(draw(st.lists(any_value(), max_size=6)), dtype=float)
        period = draw(st.sampled_from([0.0, 0.01, -0.01, math.nan, math.inf])) \
            if dev.waveforms else 0.0
        out.append(Reading(t, device, values, period, "fuzz"))
    return out


def n_samples(rs):
    return sum(1 for r in rs for _ in r.samples())


@FUZZ
@given(readings())
def test_bag_messages_validated_like_live_ones(tmp_path_factory, rs):
    d = tmp_path_factory.mktemp("bag")
    write_bag(d / "b", rs, "/p")
    rec = load_recording(d / "b")
    direct = Validator()
    for r in rs:
        check_reading(direct, Reading(round(r.t * 1e9) / 1e9, r.device, r.values,
                                      r.sample_period, r.source), None)
    assert rec.counts.snapshot()["accepted"] == direct.counts.snapshot()["accepted"]
    assert rec.counts.snapshot()["rejected"] == direct.counts.snapshot()["rejected"]
    for s in MEASURED_SIGNALS:
        assert_accounted(rec.counts, s, sum(1 for r in rs for sig, *_ in r.samples()
                                            if sig == s))


@FUZZ
@given(st.integers(0, 4000), st.binary(min_size=1, max_size=16))
def test_bag_damaged_files(tmp_path_factory, cut, junk):
    d = tmp_path_factory.mktemp("bagbad")
    rs = [Reading(10.0 + i, "heart_rate", {"heart_rate": 60.0 + i}) for i in range(20)]
    write_bag(d / "b", rs)
    mcap = next((d / "b").glob("*.mcap"))
    data = mcap.read_bytes()
    cut = cut % len(data)
    bad = d / "bad.mcap"
    bad.write_bytes(data[:cut] + junk + data[cut + len(junk):])
    try:
        rec = load_recording(bad)
    except StreamError:
        return
    vals = delivered(rec, "heart_rate")
    assert all(20 <= v <= 250 for v in vals)
    assert_accounted(rec.counts, "heart_rate", rec.counts.accepted.get("heart_rate", 0) +
                     rec.counts.total_rejected("heart_rate"))


@FUZZ
@given(readings(max_n=25), st.one_of(st.none(), st.floats(0, 2e4)))
def test_observer_live_readings(rs, clock):
    observer = Observer()
    n_obs = 0
    for r in rs:
        obs, alerts = observer.on_reading(r, clock)
        n_obs += len(obs)
        assert all(o.status in (MEASURED, HELD) and math.isfinite(o.measured) for o in obs)
        alerts += observer.on_tick(clock if clock is not None else r.t)
    counts = observer.counts
    for s in MEASURED_SIGNALS:
        assert_accounted(counts, s, sum(1 for r in rs for sig, *_ in r.samples() if sig == s))
    # one observation per accepted scalar, per waveform field with an accepted sample, derived
    derived = observer.derived_validator.counts.accepted      # means from a waveform
    assert n_obs <= sum(counts.accepted.values()) + sum(derived.values())
