"""Recordings as measurement readings: CSV (with a mapping YAML), WFDB and rosbag2/MCAP files.

:func:`load_recording` reads a file, validates every value (:mod:`.validate`) and returns the
readings in file order plus the counts of what was accepted and rejected, per signal and per
file. A file that cannot be read at all raises :class:`StreamError` (one line, no traceback);
anything wrong inside a readable file is a counted rejection, never an exception.

CSV mapping YAML (``copd-twin replay FILE.csv --map MAP.yaml``)::

    time:                      # the time base
      column: t                #   the time column ...
      unit: s                  #   ... in s | ms | min | h | datetime (ISO 8601)
      # period: 1.0            #   or no column: row i is at i * period seconds
    delimiter: ","             # optional; default: sniffed among , ; tab
    zero_means_missing: true   # optional: true | false | [signal, ...]; default: the spec's
    columns:                   # file column -> signal (copd_twin.measures.catalogue) and its unit
      SpO2: {signal: spo2, unit: "%"}
      EtCO2_kPa: {signal: etco2, unit: kPa}
    ignore: [comment]          # columns present on purpose (not reported as unknown)

Without a mapping, a CSV column or WFDB channel named like a signal (``catalogue.ALIASES``: HR,
SpO2, RESP, PULSE, ...) is taken in the signal's canonical unit (CSV) or the header's unit
(WFDB), and the CSV time column is ``t`` or ``time`` in seconds. Columns and channels that
map to no signal are reported as ``unknown_column:<name>`` with the number of values ignored.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime as _dt
import io
import math
import re
from pathlib import Path

import numpy as np

from ..measures.catalogue import SIGNALS, signal_for_name, unit_factor, with_overrides
from ..model.config import ConfigError, _read_yaml, bom_encoding
from .bagfile import McapRecords, messages_of, open_bag, unfinished_segment
from .msgtypes import typestore
from .readings import Reading, check_reading, readings_from_columns
from .spec import DEVICES, SIGNAL_DEVICE
from .validate import Counts, Validator

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "min": 60.0, "h": 3600.0}
DEFAULT_TIME_COLUMNS = ("t", "time", "time_s", "timestamp")


class StreamError(ConfigError):
    """A recording or mapping that cannot be used at all (one line naming file and problem)."""


@dataclasses.dataclass
class ColumnMap:
    signal: str
    unit: str | None = None


@dataclasses.dataclass
class Mapping:
    time_column: str | None = None
    time_unit: str = "s"
    period: float | None = None
    delimiter: str | None = None
    zero_missing: dict = dataclasses.field(default_factory=dict)   # signal -> bool
    columns: dict = dataclasses.field(default_factory=dict)        # name -> ColumnMap
    ignore: frozenset = frozenset()


@dataclasses.dataclass
class Column:
    """One file column mapped to a signal: per row its time and parsed value."""
    name: str
    signal: str
    unit: str | None
    t: np.ndarray
    values: np.ndarray
    usable: np.ndarray      # the reader produced a number (others are counted already)
    row: np.ndarray
    zero_missing: bool | None = None


@dataclasses.dataclass
class Recording:
    path: str
    kind: str               # csv | wfdb | bag
    readings: list          # validated, in file order; t from the file's start (s)
    counts: Counts
    start: float            # s, the file's start in its own time base (t = 0 of readings)

    @property
    def source(self) -> str:
        return Path(self.path).name


def load_mapping(path: str | Path) -> Mapping:
    """Parse and check a mapping YAML; every mistake is a StreamError naming the key."""
    d = _read_yaml(Path(path))
    where = str(path)
    known = {"time", "delimiter", "zero_means_missing", "columns", "ignore"}
    bad = set(d) - known
    if bad:
        raise StreamError(f"{where}: unknown key(s) {sorted(bad)}; known: {sorted(known)}")
    m = Mapping()
    time = d.get("time", {}) or {}
    if not isinstance(time, dict):
        raise StreamError(f"{where}: time: expected a mapping with column/unit or period")
    bad = set(time) - {"column", "unit", "period"}
    if bad:
        raise StreamError(f"{where}: time: unknown key(s) {sorted(bad)}")
    if time.get("column") is not None:
        m.time_column = _column_name(time["column"], f"{where}: time.column")
    m.time_unit = _text(time.get("unit", "s"), f"{where}: time.unit")
    if m.time_unit not in TIME_UNITS and m.time_unit != "datetime":
        raise StreamError(f"{where}: time.unit {m.time_unit!r}: use one of "
                          f"{', '.join(list(TIME_UNITS) + ['datetime'])}")
    if "period" in time:
        p = time["period"]
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not (
                math.isfinite(p) and p > 0):
            raise StreamError(f"{where}: time.period must be a positive number, got {p!r}")
        if m.time_column:
            raise StreamError(f"{where}: time: give column or period, not both")
        m.period = float(p)
    if "delimiter" in d:
        if not isinstance(d["delimiter"], str) or len(d["delimiter"]) != 1:
            raise StreamError(f"{where}: delimiter must be one character")
        m.delimiter = d["delimiter"]
    zm = d.get("zero_means_missing")
    if isinstance(zm, bool):
        m.zero_missing = {s: zm for s in SIGNALS}
    elif isinstance(zm, list):
        for s in zm:
            _check_signal(s, f"{where}: zero_means_missing")
        m.zero_missing = {s: (s in zm) for s in SIGNALS}
    elif zm is not None:
        raise StreamError(f"{where}: zero_means_missing: true, false or a list of signals")
    cols = d.get("columns", {}) or {}
    if not isinstance(cols, dict):
        raise StreamError(f"{where}: columns: expected a mapping column -> {{signal, unit}}")
    seen = {}
    for name, spec in cols.items():
        if isinstance(spec, str):
            spec = {"signal": spec}
        if not isinstance(spec, dict) or "signal" not in spec or set(spec) - {"signal", "unit"}:
            raise StreamError(f"{where}: columns.{name}: expected {{signal: NAME, unit: UNIT}}")
        name = _column_name(name, f"{where}: columns.{name}")
        sig = _check_signal(spec["signal"], f"{where}: columns.{name}.signal")
        if sig in seen:
            raise StreamError(f"{where}: columns.{name}: signal {sig} is already column "
                              f"{seen[sig]}")
        seen[sig] = name
        unit = spec.get("unit")
        if unit is not None:
            unit = _text(unit, f"{where}: columns.{name}.unit")
            try:
                unit_factor(sig, unit)
            except ValueError as e:
                raise StreamError(f"{where}: columns.{name}.unit: {e}") from None
        m.columns[name] = ColumnMap(sig, unit)
    ign = d.get("ignore", []) or []
    if not isinstance(ign, list):
        raise StreamError(f"{where}: ignore: expected a list of column names")
    m.ignore = frozenset(_column_name(c, f"{where}: ignore") for c in ign)
    return m


def _column_name(name, where: str) -> str:
    """A column named in a mapping: text, or an integer (YAML reads a header 2024 as one)."""
    if isinstance(name, bool) or not isinstance(name, (str, int)):
        raise StreamError(f"{where}: expected a column name, got {type(name).__name__} "
                          f"{name!r}")
    return str(name)


def _text(value, where: str) -> str:
    """A unit named in a mapping (text; not a list or a mapping that str() would mangle)."""
    if not isinstance(value, str):
        raise StreamError(f"{where}: expected a unit name, got {type(value).__name__} "
                          f"{value!r}")
    return value


def _check_signal(sig, where: str) -> str:
    if not isinstance(sig, str) or sig not in SIGNAL_DEVICE:     # a device message carries it
        valid = ", ".join(s for s in SIGNALS if s in SIGNAL_DEVICE)
        raise StreamError(f"{where}: unknown signal {sig!r} (valid: {valid})")
    return sig


def load_recording(path: str | Path, mapping: str | Path | Mapping | None = None,
                   validator: Validator | None = None) -> Recording:
    """Read, validate and assemble a CSV, WFDB (.hea/.dat) or rosbag2 (.mcap/.db3/folder) file."""
    path = Path(path)
    m = load_mapping(mapping) if isinstance(mapping, (str, Path)) else mapping
    kind = recording_kind(path)
    if validator is None:
        validator = Validator(with_overrides(m.zero_missing if m else None))
    if kind == "csv":
        columns, t0 = read_csv(path, m or Mapping(), validator.counts)
        readings = readings_from_columns(columns, validator, path.name)
    elif kind == "wfdb":
        columns, t0 = read_wfdb(path, m, validator.counts)
        readings = readings_from_columns(columns, validator, path.name)
    else:
        if m is not None and m.columns:
            raise StreamError(f"{path}: a rosbag2 file needs no column mapping")
        readings = [check_reading(validator, r) for r in read_bag(path, validator.counts)]
    readings = [r for r in readings if r.has_data()]
    if kind == "bag":                # the same time base as files: from the first reading
        t0 = readings[0].t if readings else 0.0
        for r in readings:
            r.t -= t0
    return Recording(str(path), kind, readings, validator.counts, t0)


def recording_kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix in (".csv", ".tsv", ".txt"):
        return "csv"
    if suffix in (".hea", ".dat") or (not suffix and path.with_suffix(".hea").exists()):
        return "wfdb"
    if suffix in (".mcap", ".db3") or (path.is_dir() and (path / "metadata.yaml").exists()) \
            or unfinished_segment(path) != path:
        return "bag"
    raise StreamError(f"{path}: unknown recording type (use .csv, a WFDB .hea/.dat, "
                      f".mcap, .db3 or a rosbag2 folder)")


# --- CSV ----------------------------------------------------------------------------------------

def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise StreamError(f"{path}: cannot read ({e.strerror})") from None
    return _decode(data)


def _decode(data: bytes) -> str:
    """Text of a stream file: UTF-16/32 or UTF-8 by its byte-order mark, else UTF-8; NUL
    characters (padding of some devices' logs) dropped."""
    encoding = bom_encoding(data)
    if encoding is None:
        return data.replace(b"\x00", b"").decode("utf-8", errors="replace")
    return data.decode(encoding, errors="replace").replace("\x00", "")


def _parse_number(text: str):
    """(value, reason): a float, or NaN with 'empty' / 'unparseable'."""
    s = text.strip()
    if not s:
        return math.nan, "empty"
    if s.lower() in ("nan", "na", "n/a", "null", "none", "-", "--", "---"):
        return math.nan, ""          # an explicit "not measured": the validator counts it
    try:
        return float(s.replace(",", ".") if s.count(",") == 1 and "." not in s else s), ""
    except ValueError:
        return math.nan, "unparseable"


def _parse_time(text: str, unit: str) -> float:
    s = text.strip()
    if unit == "datetime":
        try:
            d = _dt.datetime.fromisoformat(s)
        except ValueError:
            return math.nan
        if d.tzinfo is None:
            d = d.replace(tzinfo=_dt.timezone.utc)
        return d.timestamp()
    v, reason = _parse_number(s)
    return v * TIME_UNITS[unit] if not reason else math.nan


def read_csv(path: Path, m: Mapping, counts: Counts) -> tuple:
    """Columns of a CSV file (and its start time); malformed rows and cells are counted."""
    text = _read_text(path)
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise StreamError(f"{path}: empty file (no header row)")
    delim = m.delimiter or _sniff(lines[0])
    header = [h.strip() for h in _split(lines[0], delim)]
    src = path.name
    index = {}
    for j, name in enumerate(header):
        if name in index:
            counts.note(src, f"duplicate_column:{name}")
        else:
            index[name] = j
    tcol = m.time_column
    if tcol is None and m.period is None:
        tcol = next((c for c in header if c.lower() in DEFAULT_TIME_COLUMNS), None)
        if tcol is None:
            raise StreamError(f"{path}: no time column (name one of "
                              f"{', '.join(DEFAULT_TIME_COLUMNS)} or give a --map with time)")
    if tcol is not None and tcol not in index:
        raise StreamError(f"{path}: time column {tcol!r} not in the header "
                          f"({', '.join(header)})")
    mapped = {}                  # column name -> ColumnMap
    if m.columns:
        for name, cm in m.columns.items():
            if name in index:
                mapped[name] = cm
            else:
                counts.note(src, f"missing_column:{name}")
    else:
        used = set()
        for name in header:
            sig = signal_for_name(name)
            if sig in SIGNAL_DEVICE and sig not in used and name != tcol:
                mapped[name] = ColumnMap(sig, None)
                used.add(sig)
    for name in index:
        if name not in mapped and name != tcol and name not in m.ignore:
            counts.note(src, f"unknown_column:{name}", len(lines) - 1)

    rows = lines[1:]
    n = len(rows)
    t = np.full(n, np.nan)
    vals = {name: np.full(n, np.nan) for name in mapped}
    usable = {name: np.zeros(n, dtype=bool) for name in mapped}
    tj = index[tcol] if tcol is not None else None
    for i, line in enumerate(rows):
        fields = _split(line, delim)
        if fields is None or len(fields) != len(header):      # truncated, extra or broken
            for name, cm in mapped.items():
                counts.reject(cm.signal, "malformed_row")
            continue
        t[i] = _parse_time(fields[tj], m.time_unit) if tj is not None else i * m.period
        for name, cm in mapped.items():
            v, reason = _parse_number(fields[index[name]])
            if reason:
                counts.reject(cm.signal, reason)
            else:
                vals[name][i] = v
                usable[name][i] = True
    finite = t[np.isfinite(t)]
    t0 = float(finite[0]) if finite.size else 0.0
    columns = [Column(name, cm.signal, cm.unit, t - t0, vals[name], usable[name],
                      np.arange(n), m.zero_missing.get(cm.signal)) for name, cm in mapped.items()]
    return columns, t0


def _sniff(header_line: str) -> str:
    counts = {d: header_line.count(d) for d in (",", ";", "\t")}
    return max(counts, key=counts.get) if any(counts.values()) else ","


def _split(line: str, delim: str):
    try:
        return next(csv.reader(io.StringIO(line), delimiter=delim, strict=True))
    except (csv.Error, StopIteration):
        return None


# --- WFDB ---------------------------------------------------------------------------------------

_WFDB_NUMBER = re.compile(r"\d+\.?\d*|\.\d+")     # the frequency as wfdb parses it


def read_wfdb(path: Path, m: Mapping | None, counts: Counts) -> tuple:
    """Columns of a WFDB record (header + signal files); unmapped channels are counted."""
    import wfdb
    record = path.with_suffix("") if path.suffix.lower() in (".hea", ".dat") else path
    if path.suffix.lower() == ".dat":       # a .dat names its record through some header
        heads = [h for h in path.parent.glob("*.hea") if path.name in _safe_text(h)]
        if len(heads) != 1:
            raise StreamError(f"{path}: open the record by its .hea header")
        record = heads[0].with_suffix("")
    _check_sampling_frequency(Path(f"{record}.hea"))
    try:
        rec = wfdb.rdrecord(str(record))
    except Exception as e:       # wfdb raises many types on damaged files
        raise StreamError(f"{record}: cannot read WFDB record ({type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else 'damaged'})") from None
    if rec.p_signal is None or not rec.fs or not math.isfinite(float(rec.fs)) or rec.fs <= 0:
        raise StreamError(f"{record}: WFDB record without physical signals or sampling rate")
    data = np.asarray(rec.p_signal, dtype=float)
    n = data.shape[0]
    t = np.arange(n) / float(rec.fs)
    src = Path(str(record)).name
    columns, used = [], set()
    for j, name in enumerate(rec.sig_name):
        cm = (m.columns.get(name) if m and m.columns else None)
        if cm is None and not (m and m.columns):
            sig = signal_for_name(name)
            cm = ColumnMap(sig, rec.units[j]) if sig in SIGNAL_DEVICE else None
        if cm is None or cm.signal in used or (m and name in m.ignore):
            if not (m and name in m.ignore):
                counts.note(src, f"unknown_column:{name}", n)
            continue
        used.add(cm.signal)
        unit = cm.unit if cm.unit is not None else rec.units[j]
        usable = np.ones(n, dtype=bool)
        try:
            unit_factor(cm.signal, unit)
        except ValueError:
            counts.reject(cm.signal, "unknown_unit", n)
            counts.note(src, f"unknown_unit:{name}[{unit}]")
            continue
        zm = m.zero_missing.get(cm.signal) if m else None
        columns.append(Column(name, cm.signal, unit, t, data[:, j], usable, np.arange(n), zm))
    return columns, 0.0


def _check_sampling_frequency(header: Path) -> None:
    """Refuse a record line whose sampling frequency is there but not a positive number:
    wfdb would read the record at its default 250 Hz (the record line: NAME[/SEGMENTS]
    N_SIGNALS [FS[/COUNTER_FREQ[(BASE)]] ...])."""
    if not header.is_file():
        return                       # wfdb says what is missing
    line = next((ln for ln in _read_text(header).splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")), "")
    fields = line.split()
    if len(fields) < 3 or not fields[1].isdigit():   # no frequency (250 Hz by the format), or
        return                                       # no record line: wfdb's to report
    text = fields[2].split("/")[0].split("(")[0]
    if not (_WFDB_NUMBER.fullmatch(text) and float(text) > 0):   # wfdb reads '1e3' as 1
        raise StreamError(f"{header}: sampling frequency {text!r} in the record line is not "
                          f"a positive decimal number (samples per second)")


def _safe_text(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


# --- rosbag2 / MCAP -----------------------------------------------------------------------------

_TYPE_DEVICE = {f"copd_twin_msgs/msg/{d.message}": d.name for d in DEVICES.values()}


def read_bag(path: Path, counts: Counts):
    """Readings of every measurement message in a rosbag2 (MCAP or SQLite3) file, in log order.

    Other topics are noted as ``other_topic:<topic>``; messages that do not deserialize as
    ``malformed_message:<topic>``. Of an MCAP whose writer was killed, the complete messages
    are read (:mod:`.bagfile`), noted as ``truncated:messages_recovered``.
    """
    src = path.name
    out = []
    with bag_errors(path), open_bag(path, typestore()) as reader:
        conns = [c for c in reader.connections if c.msgtype in _TYPE_DEVICE]
        for c in reader.connections:
            if c.msgtype not in _TYPE_DEVICE:
                counts.note(src, f"other_topic:{c.topic}", c.msgcount)
        for conn, _t, raw in messages_of(reader, conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception:
                counts.note(src, f"malformed_message:{conn.topic}")
                continue
            out.append(reading_from_message(_TYPE_DEVICE[conn.msgtype], msg))
        if isinstance(reader, McapRecords):
            counts.note(src, "truncated:messages_recovered", reader.recovered)
    return out


@contextlib.contextmanager
def bag_errors(path: Path):
    """A bag that cannot be read is a StreamError (rosbags and mcap raise their own types)."""
    try:
        yield
    except StreamError:
        raise
    except Exception as e:
        raise StreamError(f"{path}: cannot read rosbag2 file ({type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else 'damaged'})") from None


def reading_from_message(device: str, msg) -> Reading:
    """Reading of a measurement message (rclpy or rosbags object with the same fields)."""
    dev = DEVICES[device]
    stamp = msg.header.stamp
    values = {f: float(getattr(msg, f)) for f, _ in dev.scalars}
    for f, _ in dev.waveforms:
        values[f] = np.asarray(getattr(msg, f), dtype=float)
    period = float(getattr(msg, "sample_period", 0.0)) if dev.waveforms else 0.0
    return Reading(stamp.sec + stamp.nanosec * 1e-9, device, values, period,
                   str(msg.header.frame_id))
