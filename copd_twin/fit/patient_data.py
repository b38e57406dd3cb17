"""Measurement files of the fits: formats, readers and writers.

Both are CSV with one header line of column names; lines starting with ``#`` are comments, and
a comment ``# key = value`` (or ``# key: value``) carries one metadata number. Extra columns are
ignored; empty cells and ``nan`` are missing values.

Spirometry (``copd-twin fit spirometry FILE``), one of three layouts, recognised by the header:

=========================  ================================================================
``time_s,volume_l``        volume-time curve: volume exhaled [L] since time zero, the start
                           of the forced expiration (the spirometer's back-extrapolated time
                           zero), t >= 0
``time_s,lung_volume_l``   absolute lung volume [L] over time (e.g. body plethysmograph),
                           same time zero; t < 0 holds the deep inspiration (from -boost s)
                           and may hold quiet breathing before it
``volume_l,flow_l_s``      expiratory flow-volume curve: volume exhaled [L] and expiratory
                           flow [L/s], positive out of the lungs; rows in time order, ending
                           on the end-of-test plateau (FVC = mean of the last 25 rows)
=========================  ================================================================

Every value must be a plausible measurement of its signal (the range and unit of
:mod:`copd_twin.measures.catalogue`; a 0 that means "not measured" there is refused: leave the
cell empty), and times finite and strictly increasing: a file that is not is refused, naming
its line and column, never fitted.

Metadata (all optional, absolute lung volumes in L, e.g. from plethysmography or gas dilution):
``tlc_l``, ``rv_l``, ``frc_l``; ``predicted_fev1_l`` (FEV1 used as 100 % predicted for the GOLD
grade). Without absolute volumes (tlc/rv/frc or a lung_volume_l column) V_0 is only weakly
visible to the fit, and the report says so.

Vital signs (``copd-twin fit resting FILE``): ``time_s`` plus any of the columns in
:data:`VITAL_COLUMNS` (a bare signal name such as ``spo2`` is accepted too), e.g.::

    time_s,spo2_percent,etco2_mmhg,respiratory_rate_per_min,heart_rate_bpm,p_pa_mean_mmhg,fio2
    0,96,38.5,11.9,64,19.2,0.21

``fio2`` (inspired O2 fraction) defaults to 0.21 throughout; a change in it (a hypoxic
challenge, supplemental O2) starts a new segment of the recording.

Any other recording, one that ``copd-twin replay`` plays (a CSV with a ``--map``, a WFDB record,
a rosbag2 MCAP of measurement messages), is read by the streams' reader with the same mapping
and validated as a stream: a hospital export that replays also fits, with no rewriting. Vital
signs come from its scalar samples (:func:`vital_signs_from_recording`), a forced manoeuvre from
a spirometer's flow / volume waveforms, cut out as the fit node does
(:func:`spirometry_from_recording`).
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from ..measures.catalogue import SIGNALS, plausible, range_text, signal_for_name
from ..measures.spirometry import fvc_of_flow_volume, recorded_metrics, value_at
from ..measures.vitals import SIGNALS as VITAL_SIGNS
from ..model.scenario import FIO2_RANGE

# the fit's own vital-sign columns: name in the file -> signal of the catalogue, whose canonical
# unit the column holds (the name spells it); p_pa_mmhg is the older name of the mean pressure
VITAL_COLUMNS = {
    "spo2_percent": "spo2",
    "etco2_mmhg": "etco2",
    "respiratory_rate_per_min": "respiratory_rate",
    "heart_rate_bpm": "heart_rate",
    "pulse_rate_bpm": "pulse_rate",
    "p_pa_mean_mmhg": "p_pa_mean",
    "p_pa_mmhg": "p_pa_mean",
    "pao2_mmhg": "pao2",
    "paco2_mmhg": "paco2",
    "minute_ventilation_l_min": "minute_ventilation",
    "tidal_volume_l": "tidal_volume",
}
CANONICAL_COLUMN = {sig: col for col, sig in reversed(VITAL_COLUMNS.items())}   # the first


def vital_column_signal(name: str) -> str | None:
    """The vital sign (of :data:`copd_twin.measures.vitals.SIGNALS`) a column holds: one of
    :data:`VITAL_COLUMNS`, or a signal's name or alias (:mod:`copd_twin.measures.catalogue`)."""
    sig = VITAL_COLUMNS.get(name) or signal_for_name(name)
    return sig if sig in VITAL_SIGNS else None


SPIRO_META = ("tlc_l", "rv_l", "frc_l", "predicted_fev1_l")
# the catalogue signal of each static volume (metadata)
STATIC_SIGNALS = {"tlc": "volume", "rv": "volume", "frc": "volume", "predicted_fev1": "fev1"}


class DataError(ValueError):
    """A measurement file that cannot be used; the message names the file and the problem."""


# --- validation: every measured column against the catalogue, one rule for every source ---
def _row(lines, i: int) -> str:
    """Where row ``i`` of a table is: its line in the file, else its sample number."""
    return f"line {lines[i]}" if lines is not None else f"sample {i + 1}"


def _first_bad(where, column, bad, lines, problem) -> None:
    """DataError at the first row flagged in ``bad`` (``problem(i)`` says what is wrong)."""
    if not np.any(bad):
        return
    i, n = int(np.argmax(bad)), int(np.count_nonzero(bad))
    more = f" (and {n - 1} more rows)" if n > 1 else ""
    raise DataError(f"{where}: {column}, {_row(lines, i)}: {problem(i)}{more}")


def check_measured(where, column, signal, values, lines=None) -> None:
    """DataError at the first value of ``column`` that is not a measurement of the catalogue's
    ``signal`` (:func:`~copd_twin.measures.catalogue.plausible`): infinite, outside the
    plausible range, or the 0 that means "not measured". NaN (an empty cell) is a missing
    value and passes: these files write "not measured" as an empty cell, so a 0 is an error
    here rather than the streams' silently dropped sample."""
    spec = SIGNALS[signal]
    v = np.asarray(values, dtype=float)

    def problem(i):
        if v[i] == 0.0 and spec.zero_missing:
            return f"0 is not a {signal} (a missing value is an empty cell)"
        return f"{v[i]:g} is outside the plausible {signal} range {range_text(signal)}"
    _first_bad(where, column, ~np.isnan(v) & ~plausible(signal, v), lines, problem)


def check_times(where, column, t, lines=None) -> None:
    """DataError unless the times are finite and strictly increasing: one row per instant, in
    order (a sorted file with repeated times would be fitted as a different recording)."""
    t = np.asarray(t, dtype=float)
    _first_bad(where, column, ~np.isfinite(t), lines,
               lambda i: f"{'empty' if np.isnan(t[i]) else f'{t[i]:g}'} is not a finite time")
    back = np.concatenate([[False], np.diff(t) <= 0])
    _first_bad(where, column, back, lines,
               lambda i: f"{t[i]:g} s is not after the previous row's {t[i - 1]:g} s "
                         "(times must increase strictly)")


def _read_csv(path) -> tuple[list, np.ndarray, dict, np.ndarray]:
    """(column names, float table [rows x cols], metadata, file line of each row) of a
    commented CSV. A metadata value that is not a number is kept as its text."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise DataError(f"{path}: cannot read ({e.strerror})") from None
    meta, body = {}, []
    for n, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            kv = s[1:].replace(":", "=", 1) if "=" not in s else s[1:]
            if "=" in kv:
                key, _, value = kv.partition("=")
                try:
                    meta[key.strip().lower()] = float(value.strip())
                except ValueError:
                    meta[key.strip().lower()] = value.strip()
            continue
        body.append((n, line))
    if not body:
        raise DataError(f"{path}: no header line")
    names = [c.strip().lower() for c in next(csv.reader([body[0][1]]))]
    data, lines = [], []
    for n, line in body[1:]:
        row = next(csv.reader([line]))
        if len(row) != len(names):
            raise DataError(f"{path}: line {n} has {len(row)} fields, header has "
                            f"{len(names)}")
        vals = []
        for cell in row:
            cell = cell.strip()
            try:
                vals.append(float(cell) if cell else math.nan)
            except ValueError:
                raise DataError(f"{path}: line {n}: {cell!r} is not a number") from None
        data.append(vals)
        lines.append(n)
    if not data:
        raise DataError(f"{path}: header only, no data")
    return names, np.array(data, dtype=float), meta, np.array(lines)


# --- spirometry -------------------------------------------------------------------------------
# the curve fields of each layout, and each field's file column and catalogue signal
SPIRO_CURVES = {"volume-time": ("t", "expired"), "lung-volume": ("t", "lung_volume"),
                "flow-volume": ("volume", "flow")}
SPIRO_COLUMNS = {"t": ("time_s", None), "expired": ("volume_l", "volume"),
                 "lung_volume": ("lung_volume_l", "volume"), "volume": ("volume_l", "volume"),
                 "flow": ("flow_l_s", "flow")}


@dataclasses.dataclass
class SpirometryData:
    """A measured forced manoeuvre. Exactly one of the curve layouts is filled in.

    ``t``/``expired``: volume-time (expired volume [L] at t [s] >= 0); ``t``/``lung_volume``:
    absolute lung volume [L]; ``volume``/``flow``: flow-volume curve. Static volumes [L] may be
    None.
    """
    kind: str                                 # "volume-time", "lung-volume" or "flow-volume"
    t: np.ndarray | None = None
    expired: np.ndarray | None = None
    lung_volume: np.ndarray | None = None
    volume: np.ndarray | None = None
    flow: np.ndarray | None = None
    tlc: float | None = None
    rv: float | None = None
    frc: float | None = None
    predicted_fev1: float | None = None
    source: str = ""
    lines: np.ndarray | None = dataclasses.field(default=None, repr=False)  # file line of a row

    def __post_init__(self):
        self._check()

    def _check(self):
        where = self.source or "spirometry data"
        if self.kind not in SPIRO_CURVES:
            raise DataError(f"{where}: unknown kind {self.kind!r}")
        fields = SPIRO_CURVES[self.kind]
        curves = {f: np.asarray(getattr(self, f), dtype=float) for f in fields}
        for f, v in curves.items():
            column, signal = SPIRO_COLUMNS[f]
            if signal:
                check_measured(where, column, signal, v, self.lines)
        ok = np.logical_and.reduce([~np.isnan(v) for v in curves.values()])  # missing cells
        for f, v in curves.items():
            setattr(self, f, v[ok])                   # file (time) order kept
        if self.lines is not None:
            self.lines = np.asarray(self.lines)[ok]
        if self.kind == "flow-volume":
            if self.volume.size < 10:
                raise DataError(f"{where}: needs at least 10 flow-volume points")
        else:
            check_times(where, "time_s", self.t, self.lines)
            if np.sum(self.t >= 0) < 10 or self.t[-1] < 1.0:
                raise DataError(f"{where}: needs at least 1 s of the forced expiration "
                                f"(t >= 0, 10 samples or more)")
        for name, signal in STATIC_SIGNALS.items():
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and v > 0
                                      and plausible(signal, v)):
                spec = SIGNALS[signal]
                raise DataError(f"{where}: {name}_l must be a number of litres in "
                                f"({max(spec.lo, 0.0):g}, {spec.hi:g}] (the plausible "
                                f"{signal}), got {v!r}")
        self._check_manoeuvre(where)

    def _check_manoeuvre(self, where):
        """A curve that passed the sample checks but holds no forced expiration (a flat line,
        a few ml of noise) would be fitted as a patient with no vital capacity."""
        m = self.metrics()
        for key, signal in (("fvc_l", "fvc"), ("fev1_l", "fev1")):
            if key in m and not plausible(signal, m[key]):
                raise DataError(f"{where}: no forced expiration: its {signal.upper()} "
                                f"{m[key]:.3g} L is outside the plausible range "
                                f"{range_text(signal)}")

    # --- the forced expiration as exhaled volume from time zero -----------------------------
    def expiration(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(t >= 0, exhaled volume) for the time layouts, None for a flow-volume curve."""
        if self.kind == "volume-time":
            sel = self.t >= 0.0
            return self.t[sel], self.expired[sel]
        if self.kind == "lung-volume":
            sel = self.t >= 0.0
            v0 = value_at(self.t, self.lung_volume, 0.0)
            return self.t[sel], v0 - self.lung_volume[sel]
        return None

    def fvc_plateau(self) -> float:
        """FVC of a flow-volume file (:func:`~copd_twin.measures.spirometry.fvc_of_flow_volume`)."""
        return fvc_of_flow_volume(self.volume)

    @property
    def has_absolute_volumes(self) -> bool:
        return self.kind == "lung-volume" or any(v is not None for v in (self.tlc, self.rv,
                                                                         self.frc))

    def metrics(self) -> dict:
        """FVC, FEV1, FEV1/FVC (and PEFR, TLC, RV, FRC when measured) of the recording, as
        :func:`copd_twin.measures.spirometry.recorded_metrics` estimates them."""
        exp = self.expiration()
        if exp is not None:
            out = recorded_metrics(t=exp[0], expired=exp[1])
            if self.kind == "lung-volume":
                out["tlc_l"] = value_at(self.t, self.lung_volume, 0.0)
                out["rv_l"] = value_at(self.t, self.lung_volume, self.t[-1], half=0.25)
        else:
            out = recorded_metrics(volume=self.volume, flow=self.flow)
        for name in ("tlc", "rv", "frc"):
            v = getattr(self, name)
            if v is not None:
                out[f"{name}_l"] = v
        return out


SPIRO_LAYOUTS = (("time_s", "lung_volume_l"), ("time_s", "volume_l"), ("volume_l", "flow_l_s"))


def _csv_header(path) -> list | None:
    """The column names of a CSV (its first line that is not a comment), None if not a CSV."""
    from ..streams.sources import StreamError, recording_kind
    try:
        if recording_kind(Path(path)) != "csv":
            return None
    except StreamError:
        pass                     # no suffix the streams know: a CSV or nothing
    try:
        with open(path, newline="") as f:
            for line in f:
                if line.strip() and not line.strip().startswith("#"):
                    return [c.strip().lower() for c in next(csv.reader([line]))]
    except OSError as e:
        raise DataError(f"{path}: cannot read ({e.strerror})") from None
    return []


def read_spirometry(path, mapping=None) -> SpirometryData:
    """A forced manoeuvre from ``path``: this module's CSV layouts, or (with a ``mapping``, in
    another format, or a CSV with a spirometer's flow / volume columns) the stream that
    ``copd-twin replay`` reads (:func:`spirometry_from_recording`)."""
    header = _csv_header(path) if mapping is None else None
    own = header is not None and any(all(c in header for c in layout) for layout in SPIRO_LAYOUTS)
    if not own and (header is None or any(signal_for_name(c) in ("flow", "volume")
                                          for c in header)):
        from ..streams.sources import StreamError, load_recording
        try:
            return spirometry_from_recording(load_recording(path, mapping))
        except StreamError as e:
            raise DataError(str(e)) from None
    names, table, meta, lines = _read_csv(path)
    col = {n: i for i, n in enumerate(names)}
    static = {k[:-2]: meta.get(k) for k in SPIRO_META}
    kw = dict(tlc=static["tlc"], rv=static["rv"], frc=static["frc"],
              predicted_fev1=static["predicted_fev1"], source=str(path), lines=lines)
    if "time_s" in col and "lung_volume_l" in col:
        return SpirometryData("lung-volume", t=table[:, col["time_s"]],
                              lung_volume=table[:, col["lung_volume_l"]], **kw)
    if "time_s" in col and "volume_l" in col:
        return SpirometryData("volume-time", t=table[:, col["time_s"]],
                              expired=table[:, col["volume_l"]], **kw)
    if "volume_l" in col and "flow_l_s" in col:
        return SpirometryData("flow-volume", volume=table[:, col["volume_l"]],
                              flow=table[:, col["flow_l_s"]], **kw)
    raise DataError(f"{path}: header {','.join(names)} is not a spirometry layout; expected "
                    "time_s,volume_l or time_s,lung_volume_l or volume_l,flow_l_s, or a "
                    "spirometer's flow / volume stream (columns such as Flow, Vol, or a --map)")


def spirometry_from_recording(rec) -> SpirometryData:
    """The best forced manoeuvre (largest FEV1 + FVC, as ATS/ERS choose) that
    :class:`~copd_twin.fit.streamed.ManoeuvreAssembler` finds in a recording's validated
    spirometer waveforms (the fit node's path for ``measured/spirometry``)."""
    from .streamed import ManoeuvreAssembler
    assembler = ManoeuvreAssembler(keep_s=math.inf, source=str(rec.path))
    cuts = []
    for r in sorted((r for r in rec.readings if r.device == "spirometry"), key=lambda r: r.t):
        cuts += assembler.add_reading(r)
    cuts += assembler.flush(math.inf)
    if not cuts:
        why = "; ".join(f"at {t:.1f} s: {w}" for t, w in assembler.rejected)
        raise DataError(f"{rec.path}: no complete forced manoeuvre in its spirometer flow / "
                        f"volume" + (f" ({why})" if why else ""))

    def score(cut):
        m = cut.data.metrics()
        return m.get("fev1_l", 0.0) + m.get("fvc_l", 0.0)
    return max(cuts, key=score).data


def write_spirometry(data: SpirometryData, path, comment: str = "") -> None:
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    for name in ("tlc", "rv", "frc", "predicted_fev1"):
        v = getattr(data, name)
        if v is not None:
            lines.append(f"# {name}_l = {v:.4f}")
    if data.kind == "volume-time":
        lines.append("time_s,volume_l")
        lines += [f"{a:.3f},{b:.4f}" for a, b in zip(data.t, data.expired)]
    elif data.kind == "lung-volume":
        lines.append("time_s,lung_volume_l")
        lines += [f"{a:.3f},{b:.4f}" for a, b in zip(data.t, data.lung_volume)]
    else:
        lines.append("volume_l,flow_l_s")
        lines += [f"{a:.4f},{b:.4f}" for a, b in zip(data.volume, data.flow)]
    Path(path).write_text("\n".join(lines) + "\n")


# --- vital signs ------------------------------------------------------------------------------
@dataclasses.dataclass
class VitalSigns:
    """Vital-sign streams on a common clock: t [s], signal name -> values (NaN = missing),
    and the inspired O2 fraction at each sample. ``lines``: the file line of each sample and
    ``columns``: signal -> column name in the file, for the error messages."""
    t: np.ndarray
    signals: dict
    fio2: np.ndarray
    source: str = ""
    lines: np.ndarray | None = dataclasses.field(default=None, repr=False)
    columns: dict = dataclasses.field(default_factory=dict, repr=False)

    def __post_init__(self):
        where = self.source or "vital signs"
        self.t = np.asarray(self.t, dtype=float)
        self.fio2 = np.asarray(self.fio2, dtype=float)
        if self.t.size < 2:
            raise DataError(f"{where}: needs at least two samples")
        check_times(where, "time_s", self.t, self.lines)
        if not self.signals:
            raise DataError(f"{where}: no vital-sign column (known: "
                            f"{', '.join(VITAL_COLUMNS)})")
        self.signals = {k: np.asarray(v, dtype=float) for k, v in self.signals.items()}
        for sig, v in self.signals.items():
            if sig not in VITAL_SIGNS or v.shape != self.t.shape:
                raise DataError(f"{where}: {sig!r} is not a vital sign with one value per "
                                f"time (known: {', '.join(VITAL_SIGNS)})")
            check_measured(where, self.columns.get(sig, CANONICAL_COLUMN[sig]), sig, v,
                           self.lines)
        lo, hi = FIO2_RANGE
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(self.fio2) | (self.fio2 < lo) | (self.fio2 > hi)
        _first_bad(where, "fio2", bad, self.lines,
                   lambda i: f"{self.fio2[i]:g} is not a fraction in [{lo:g}, {hi:g}] (needed "
                             "on every row; 0.21 = room air)")

    def segments(self, min_duration: float = 60.0) -> list[tuple[float, float, float]]:
        """(t_start, t_end, fio2) of the runs of constant inspired O2, in time order."""
        out = []
        f = np.round(self.fio2, 4)
        edges = np.flatnonzero(np.diff(f) != 0) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [f.size]])
        for a, b in zip(starts, ends):
            t0 = self.t[a]
            t1 = self.t[b] if b < f.size else self.t[-1] + np.median(np.diff(self.t))
            out.append((float(t0), float(t1), float(f[a])))
        return out

    def window(self, t_from: float, t_to: float) -> "VitalSigns":
        sel = (self.t >= t_from) & (self.t < t_to)
        if np.sum(sel) < 2:
            raise DataError(f"{self.source or 'vital signs'}: fewer than 2 samples in "
                            f"[{t_from:g}, {t_to:g}) s")
        return VitalSigns(self.t[sel] - 0.0, {k: v[sel] for k, v in self.signals.items()},
                          self.fio2[sel], self.source,
                          None if self.lines is None else self.lines[sel], self.columns)


def vital_signs_from_recording(rec) -> VitalSigns:
    """The vital signs of a recording read and validated by
    :func:`copd_twin.streams.sources.load_recording`: every accepted scalar sample at its time,
    on the union of the sample times (NaN where a signal has none), the inspired O2 held from
    each setting on (0.21 before the first)."""
    samples, fio2 = {}, []
    for r in rec.readings:
        for signal, t, v, _ in r.samples():
            if not math.isfinite(v):                 # rejected by the validation, or missing
                continue
            if signal == "fio2":
                fio2.append((t, v))
            elif signal in VITAL_SIGNS:
                samples.setdefault(signal, {})[t] = v
    if not samples:
        raise DataError(f"{rec.path}: no vital sign accepted (known: "
                        f"{', '.join(VITAL_SIGNS)})")
    t = np.array(sorted({ti for d in samples.values() for ti in d}))
    signals = {name: np.array([d.get(ti, np.nan) for ti in t]) for name, d in samples.items()}
    f = np.full(t.size, 0.21)
    for ts, v in sorted(fio2):
        f[t >= ts] = v
    return VitalSigns(t, signals, f, rec.path)


def _own_format(path) -> bool:
    """A CSV in this module's vital-sign format: ``time_s`` first, known column names."""
    header = _csv_header(path)
    return bool(header) and header[0] == "time_s" and any(vital_column_signal(n) for n in header)


def read_vital_signs(path, mapping=None) -> VitalSigns:
    """Vital signs from ``path``: this module's CSV format, or (with a ``mapping`` or in any
    other format) what the streams' reader accepts (:func:`vital_signs_from_recording`)."""
    if mapping is not None or not _own_format(path):
        from ..streams.sources import StreamError, load_recording
        try:
            return vital_signs_from_recording(load_recording(path, mapping))
        except StreamError as e:
            raise DataError(str(e)) from None
    names, table, _, lines = _read_csv(path)
    if "time_s" not in names:
        raise DataError(f"{path}: the first column must be time_s (header: {','.join(names)})")
    col = {n: i for i, n in enumerate(names)}
    signals, columns = {}, {}
    for name, i in col.items():
        sig = vital_column_signal(name)
        if sig is None:
            continue
        if sig in signals:
            raise DataError(f"{path}: two columns give {sig}")
        signals[sig], columns[sig] = table[:, i], name
    fio2 = table[:, col["fio2"]] if "fio2" in col else np.full(table.shape[0], 0.21)
    if "fio2" in col and np.nanmax(fio2) > 1.0:
        raise DataError(f"{path}: fio2 is a fraction (0.21), not a percentage")
    return VitalSigns(table[:, col["time_s"]], signals, fio2, str(path), lines, columns)


def write_vital_signs(vs: VitalSigns, path, comment: str = "") -> None:
    sigs = list(vs.signals)
    head = ["time_s"] + [CANONICAL_COLUMN[s] for s in sigs] + ["fio2"]
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    lines.append(",".join(head))
    for i, t in enumerate(vs.t):
        cells = [f"{t:.3f}"] + [("" if not np.isfinite(vs.signals[s][i])
                                 else f"{vs.signals[s][i]:.3f}") for s in sigs]
        cells.append(f"{vs.fio2[i]:.4f}")
        lines.append(",".join(cells))
    Path(path).write_text("\n".join(lines) + "\n")
