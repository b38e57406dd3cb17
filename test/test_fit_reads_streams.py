"""``copd-twin fit resting`` reads what ``copd-twin replay`` reads: a hospital export with the
same ``--map``, a WFDB record, validated as a stream (a percentage FiO2 converted, kPa to mmHg,
zero = not measured), into the same vital signs as the fit's own format."""
import numpy as np
import pytest

from copd_twin.fit.patient_data import DataError, VitalSigns, read_vital_signs, \
    write_vital_signs
from copd_twin.measures.catalogue import unit_factor
from streams_helpers import LONG

KPA_TO_MMHG = unit_factor("etco2", "kPa")
REPO_MAP = "config/stream_maps/example_icu_export.yaml"
EXPORT = """\
Time,SpO2 (%),Pulse,etCO2 (kPa),awRR,FiO2 (%),PaO2 (kPa),PaCO2 (kPa),HCO3,pH,mPAP,Comment
2024-03-01T08:00:00,94,88,5.2,18,21,9.1,6.2,29,7.36,24,start
2024-03-01T08:00:01,95,87,5.3,17,21,0,0,0,0,25,
2024-03-01T08:00:02,0,86,5.4,16,40,0,0,0,0,26,O2 on
2024-03-01T08:00:03,97,85,5.5,15,40,0,0,0,0,27,
"""


def test_an_export_with_the_replay_map_reads_as_the_fits_own_format(tmp_path):
    from conftest import REPO_ROOT
    export = tmp_path / "export.csv"
    export.write_text(EXPORT)
    got = read_vital_signs(export, REPO_ROOT / REPO_MAP)
    nan = np.nan
    own = VitalSigns(np.arange(4.0), {
        "spo2": np.array([94.0, 95.0, nan, 97.0]),           # 0 = not measured
        "pulse_rate": np.array([88.0, 87.0, 86.0, 85.0]),    # the oximeter's pulse rate
        "etco2": np.array([5.2, 5.3, 5.4, 5.5]) * KPA_TO_MMHG,
        "respiratory_rate": np.array([18.0, 17.0, 16.0, 15.0]),
        "pao2": np.array([9.1, nan, nan, nan]) * KPA_TO_MMHG,
        "paco2": np.array([6.2, nan, nan, nan]) * KPA_TO_MMHG,
        "p_pa_mean": np.array([24.0, 25.0, 26.0, 27.0])},
        np.array([0.21, 0.21, 0.40, 0.40]))
    path = tmp_path / "own.csv"
    write_vital_signs(own, path)
    back = read_vital_signs(path)
    np.testing.assert_allclose(got.t, back.t)
    np.testing.assert_allclose(got.fio2, back.fio2)
    assert set(got.signals) == set(back.signals)
    for name in got.signals:
        np.testing.assert_allclose(got.signals[name], back.signals[name], atol=1e-3,
                                   err_msg=name)                  # own format: 3 decimals
    assert [s[2] for s in got.segments(min_duration=1.0)] == [0.21, 0.40]


def test_a_wfdb_record_reads_without_a_map():
    got = read_vital_signs(LONG)
    assert {"spo2", "heart_rate", "respiratory_rate"} <= set(got.signals)
    assert got.t.size > 100 and np.all(np.diff(got.t) > 0)
    spo2 = got.signals["spo2"][np.isfinite(got.signals["spo2"])]
    assert spo2.min() >= 91.9 - 1e-9 and spo2.max() <= 100.0


def test_a_file_with_no_vital_sign_is_one_clear_error(tmp_path):
    f = tmp_path / "x.csv"
    f.write_text("time,Temp\n0,36.6\n1,36.7\n")
    with pytest.raises(DataError, match="no vital sign"):
        read_vital_signs(f)


def test_the_fit_cli_takes_the_map(tmp_path, capsys):
    from conftest import REPO_ROOT
    from copd_twin.cli import main
    export = tmp_path / "export.csv"
    export.write_text(EXPORT)
    assert main(["fit", "resting", str(tmp_path / "missing.csv"), "--map",
                 str(REPO_ROOT / REPO_MAP)]) == 2
    assert "missing.csv" in capsys.readouterr().err
    # too short to fit, but read through the map: the refusal is about the data, not the format
    code = main(["fit", "resting", str(export), "--map", str(REPO_ROOT / REPO_MAP), "--json"])
    err = capsys.readouterr().err
    assert code == 2 and "time_s" not in err and "no vital-sign column" not in err, err


def _spirometer_export(path, unit_ml=False):
    """The twin's forced manoeuvre as a spirometer streams it: time, flow (+ in), volume above
    the end-expiratory level, 100 Hz, quiet breathing before and after."""
    from copd_twin.model.loop import ClosedLoop
    from copd_twin.model.scenario import spirometry_test
    tr = ClosedLoop(scenario=spirometry_test()).run()
    idx = np.arange(0, tr.t.size, 10)
    v = tr["process.V_A"][idx] - np.min(tr["process.V_A"][: idx.size // 2])
    scale = 1000.0 if unit_ml else 1.0
    rows = ["t,Flow,Vol"] + [f"{t:.3f},{q:.5f},{x * scale:.5f}" for t, q, x in
                             zip(tr.t[idx], tr["process.airflow"][idx], v)]
    path.write_text("\n".join(rows) + "\n")
    return tr


def test_fit_spirometry_reads_a_spirometer_stream_as_replay_does(tmp_path):
    """``copd-twin fit spirometry`` takes what ``replay`` takes: a spirometer's flow / volume
    stream (columns named as the catalogue's aliases, or through a --map), cut into its forced
    manoeuvre as the fit node does; FEV1 and FVC as the twin's own (measures.spirometry)."""
    from copd_twin.fit.patient_data import read_spirometry
    from copd_twin.measures.spirometry import spirometry
    f = tmp_path / "spirometer.csv"
    tr = _spirometer_export(f)
    ref = spirometry(tr)
    data = read_spirometry(f)
    assert data.kind == "flow-volume"
    m = data.metrics()
    assert m["fvc_l"] == pytest.approx(ref["fvc_l"], rel=0.03)
    assert m["fev1_l"] == pytest.approx(ref["fev1_l"], rel=0.03)
    assert m["pefr_l_s"] == pytest.approx(ref["pefr_l_s"], rel=0.03)
    g = tmp_path / "in_ml.csv"
    _spirometer_export(g, unit_ml=True)
    mapping = tmp_path / "map.yaml"
    mapping.write_text("time: {column: t, unit: s}\ncolumns:\n  Flow: {signal: flow, unit: L/s}\n"
                       "  Vol: {signal: volume, unit: ml}\n")
    again = read_spirometry(g, mapping).metrics()
    assert again["fvc_l"] == pytest.approx(m["fvc_l"], rel=1e-3)
    quiet = tmp_path / "quiet.csv"
    quiet.write_text("t,Flow\n" + "".join(f"{i / 100:.2f},{0.5 * np.sin(i / 50):.4f}\n"
                                          for i in range(2000)))
    with pytest.raises(DataError, match="no complete forced manoeuvre"):
        read_spirometry(quiet)
