"""Bad measurement files are refused before any fit: one line naming the file, the column, the
line and the problem, from the plausible ranges of copd_twin.measures.catalogue (never a
traceback, never a fit of nonsense)."""
import warnings

import numpy as np
import pytest

from copd_twin.fit.cli import main
from copd_twin.fit.patient_data import (DataError, SpirometryData, VitalSigns, read_spirometry,
                                        read_vital_signs)

VITALS_HEADER = "time_s,spo2_percent,heart_rate_bpm,respiratory_rate_per_min,etco2_mmhg"
GOOD_VITALS = "96,64,12,38"
T = np.arange(0.0, 6.0, 0.01)
GOOD_EXHALED = 4.0 * (1 - np.exp(-2 * T))


def vitals_file(tmp_path, rows, header=VITALS_HEADER, good=GOOD_VITALS):
    """A resting file, a row every 5 s over 600 s; ``rows``: {row index: cells after time_s}."""
    lines = [header] + [f"{t},{rows.get(i, good)}"
                        for i, t in enumerate(range(0, 600, 5))]
    path = tmp_path / "vitals.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def spirometry_file(tmp_path, t=T, v=GOOD_EXHALED, header="time_s,volume_l", comment=""):
    path = tmp_path / "spiro.csv"
    path.write_text(comment + header + "\n" + "".join(f"{a:.6g},{b:.6g}\n" for a, b in zip(t, v)))
    return path


def refused(read, path, *words):
    """The reader's one-line message, checked to name the file and each of ``words``."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")             # no overflow / invalid-value warnings either
        with pytest.raises(DataError) as e:
            read(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


# --- 1. fit resting: its own CSV -------------------------------------------------------------
def test_the_reported_resting_file_is_refused_by_the_cli(tmp_path, capsys):
    path = vitals_file(tmp_path, {i: "500,-10,0,1000" for i in range(120)})
    assert main(["resting", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert "vitals.csv: spo2_percent, line 2: 500 is outside the plausible spo2 range " \
           "50 .. 100 %" in err, err


@pytest.mark.parametrize("cells, words", [
    ("96,-10,12,38", ("heart_rate_bpm", "line 5", "-10", "20 .. 250 1/min")),
    ("96,64,1000,38", ("respiratory_rate_per_min", "line 5", "1 .. 80 1/min")),
    ("96,64,12,1000", ("etco2_mmhg", "line 5", "0 .. 150 mmHg")),
    ("96,64,0,38", ("respiratory_rate_per_min", "line 5", "0 is not a respiratory_rate",
                    "empty cell")),
    ("inf,64,12,38", ("spo2_percent", "line 5", "inf")),
    ("0.95,64,12,38", ("spo2_percent", "line 5", "0.95")),     # a fraction in a % column
])
def test_each_vital_sign_is_checked_against_the_catalogue(tmp_path, cells, words):
    refused(read_vital_signs, vitals_file(tmp_path, {3: cells}), *words)


def test_the_other_vital_sign_columns_and_names_are_checked_too(tmp_path):
    path = vitals_file(tmp_path, {0: "96,5000"}, header="time_s,spo2,pao2_mmhg", good="96,80")
    refused(read_vital_signs, path, "pao2_mmhg", "line 2", "20 .. 700 mmHg")
    path = vitals_file(tmp_path, {7: "20,64"}, header="time_s,spo2,heart_rate_bpm", good="96,64")
    refused(read_vital_signs, path, "spo2,", "line 9")           # named as in the file


@pytest.mark.parametrize("times, words", [
    ([0, 5, 5, 10], ("time_s", "line 5", "not after the previous row's 5 s")),
    ([0, 10, 5, 15], ("time_s", "line 5", "5 s is not after")),
    ([0, 5, "inf", 15], ("time_s", "line 5", "not a finite time")),
    ([0, 5, "", 15], ("time_s", "line 5", "empty is not a finite time")),
])
def test_vital_sign_times_must_be_finite_and_increase_strictly(tmp_path, times, words):
    path = tmp_path / "vitals.csv"
    path.write_text("# a comment line\ntime_s,heart_rate_bpm\n"
                    + "".join(f"{t},64\n" for t in times))
    refused(read_vital_signs, path, *words)


def test_missing_values_are_still_empty_cells(tmp_path):
    vs = read_vital_signs(vitals_file(tmp_path, {2: "96,,12,38", 4: ",,,"}))
    assert np.isnan(vs.signals["heart_rate"][2]) and np.isnan(vs.signals["spo2"][4])
    assert np.nanmean(vs.signals["heart_rate"]) == 64


def test_vital_signs_built_in_code_are_checked_alike():
    t = np.arange(3.0)
    with pytest.raises(DataError, match="heart_rate_bpm, sample 2: 500 is outside"):
        VitalSigns(t, {"heart_rate": np.array([64, 500, 64.0])}, np.full(3, 0.21))
    with pytest.raises(DataError, match="sample 3: 1 s is not after"):
        VitalSigns(np.array([0, 2, 1.0]), {"heart_rate": np.full(3, 64.0)}, np.full(3, 0.21))
    with pytest.raises(DataError, match="not a vital sign"):
        VitalSigns(t, {"temperature": np.full(3, 36.6)}, np.full(3, 0.21))


# --- 2. fit spirometry: its own CSV layouts --------------------------------------------------
def test_the_reported_spirometry_files_are_refused_by_the_cli(tmp_path, capsys):
    # volumes around 1e300 (overflow warnings and a GOLD grade before), -100 L (a failing
    # simulation, "sensor: input 'p_o2_sa' is not finite"), duplicate times (fitted)
    for v in (GOOD_EXHALED * 1e300, GOOD_EXHALED * -25):
        text = "volume_l, line 3:" if v[1] > 0 else "volume_l, line 4:"
        path = spirometry_file(tmp_path, v=v)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert main(["spirometry", str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and text in err and "p_o2_sa" not in err, err
        assert "outside the plausible volume range -2 .. 10 L" in err, err
    path = spirometry_file(tmp_path, t=np.full(60, 1.0), v=np.linspace(0, 3, 60))
    assert main(["spirometry", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "time_s, line 3: 1 s is not after the previous row's 1 s" in err, err


@pytest.mark.parametrize("t, v, words", [
    (T, np.full(T.size, 0.01), ("no forced expiration", "FVC 0.01 L", "0.2 .. 10 L")),
    (T, np.where(T < 3, GOOD_EXHALED, np.inf), ("volume_l", "line 302", "inf")),
    (T[::-1], GOOD_EXHALED, ("time_s", "line 3", "not after")),
    (np.arange(5) * 0.3, np.linspace(0, 3, 5), ("at least 1 s",)),
])
def test_a_volume_time_curve_is_checked(tmp_path, t, v, words):
    refused(read_spirometry, spirometry_file(tmp_path, t=t, v=v), *words)


def test_the_lung_volume_and_flow_volume_layouts_are_checked(tmp_path):
    path = spirometry_file(tmp_path, t=T - 1, v=5 - GOOD_EXHALED * 10,
                           header="time_s,lung_volume_l")
    refused(read_spirometry, path, "lung_volume_l", "outside the plausible volume range")
    path = spirometry_file(tmp_path, t=GOOD_EXHALED, v=8.0 * np.exp(-2 * T) * 100,
                           header="volume_l,flow_l_s")
    refused(read_spirometry, path, "flow_l_s", "line 2", "-20 .. 20 L/s")


@pytest.mark.parametrize("comment, words", [
    ("# tlc_l = 1e300\n", ("tlc_l must be", "(0, 10]",)),
    ("# rv_l = -1\n", ("rv_l must be",)),
    ("# predicted_fev1_l = 40\n", ("predicted_fev1_l", "(0.1, 8]")),
    ("# frc_l = 2,5\n", ("frc_l", "'2,5'")),                    # not a number: not ignored
])
def test_static_volumes_are_checked(tmp_path, comment, words):
    refused(read_spirometry, spirometry_file(tmp_path, comment=comment), *words)


def test_a_good_curve_with_missing_cells_still_reads(tmp_path):
    v = GOOD_EXHALED.copy()
    v[100] = np.nan
    data = read_spirometry(spirometry_file(tmp_path, v=v, comment="# tlc_l = 6.1\n"))
    assert data.t.size == T.size - 1 and data.tlc == 6.1
    assert data.metrics()["fvc_l"] == pytest.approx(4.0, abs=0.01)


def test_a_manoeuvre_built_in_code_is_checked_alike():
    with pytest.raises(DataError, match="volume_l, sample 1: 1e"):
        SpirometryData("volume-time", t=T, expired=GOOD_EXHALED + 1e300)


def test_a_streamed_cough_is_no_manoeuvre():
    """The same checks on a manoeuvre cut from a spirometer stream (copd-twin fit spirometry
    of a replayable recording): a forced flow that empties 0.1 L is refused with the reason."""
    from copd_twin.fit.streamed import ManoeuvreAssembler
    t = np.arange(0.0, 6.0, 0.01)
    v = np.where(t < 2.0, 1.0, 1.0 - 0.1 * (1 - np.exp(-(t - 2.0) * 5)))
    v[t >= 5.0] += 0.3                                       # breathing in again: it is over
    q = np.gradient(v, t)
    q[(t >= 2.0) & (t < 2.05)] = -3.0                        # the cough's forced flow
    asm = ManoeuvreAssembler(keep_s=np.inf, source="rec.csv")
    assert asm.add(0.0, 0.01, q, v) + asm.flush(np.inf) == []
    (_, why), = asm.rejected
    assert why.startswith("rec.csv at ") and "no forced expiration: its FVC 0.1 L" in why, why


# --- 3. the numbers given on the command line ------------------------------------------------
@pytest.mark.parametrize("argv, word", [
    (["spirometry", "x.csv", "--sigma-volume", "0"], "positive"),
    (["spirometry", "x.csv", "--sigma-flow", "nan"], "positive"),
    (["spirometry", "x.csv", "--predicted-fev1", "-3"], "plausible fev1 (0.1 .. 8 L)"),
    (["resting", "x.csv", "--bin", "0"], "positive"),
    (["resting", "x.csv", "--skip", "-5"], ">= 0"),
    (["synthesize", "resting", "x.csv", "--duration", "-5"], "positive"),
])
def test_bad_numbers_on_the_command_line_are_usage_errors(argv, word, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert word in err.splitlines()[-1], err
