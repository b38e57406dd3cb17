"""Alerts: clinical thresholds on validated samples, and stale or missing streams.

Rules and stream settings come from ``config/streams.yaml`` (:func:`load_config`). A threshold
rule raises on the first valid sample beyond its limit (or after the condition held ``for``
seconds) and clears when a valid sample is back inside by ``clear_margin``; a stream is stale
when it had valid samples and then none for ``stale_after`` seconds of the twin's clock, and an
expected stream is missing when it has had none since the observer started. Each transition is
an :class:`AlertEvent`; active alerts are repeated (state ACTIVE) every ``resend_every`` s.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

from ..measures.catalogue import SIGNALS
from ..model.config import ConfigError, _read_yaml, config_dir

CLEARED, RAISED, ACTIVE = 0, 1, 2          # Alert.msg states
SEVERITY = {"warn": 1, "error": 2}         # diagnostic_msgs levels


@dataclasses.dataclass(frozen=True)
class Rule:
    name: str
    signal: str
    limit: float
    below: bool                 # True: alert when value < limit; False: value > limit
    clear_margin: float = 0.0
    hold: float = 0.0           # s ("for" in the YAML)
    severity: int = 1
    source: str = "measured"

    def violated(self, v: float) -> bool:
        return v < self.limit if self.below else v > self.limit

    def cleared(self, v: float) -> bool:
        return v >= self.limit + self.clear_margin if self.below \
            else v <= self.limit - self.clear_margin

    def text(self, v: float, cleared: bool = False) -> str:
        unit = SIGNALS[self.signal].unit
        op = (">=" if cleared else "<") if self.below else ("<=" if cleared else ">")
        return f"{self.signal} {v:.4g} {unit} {op} {self.limit:g} {unit}"


@dataclasses.dataclass
class AlertEvent:
    name: str
    signal: str
    state: int
    severity: int
    t: float
    value: float
    threshold: float
    unit: str
    text: str


def default_config_path() -> Path:
    return config_dir() / "streams.yaml"


def load_config(path: str | Path | None = None) -> dict:
    """config/streams.yaml merged with the file ``path`` (if given), checked; a plain dict.

    Returns ``{"rules": [Rule...], "streams": {...}, "zero_means_missing": {...},
    "observer": {...}, "drive": {...}}``.
    """
    base = _read_yaml(default_config_path())
    if path is not None:
        base = _merge(base, _read_yaml(Path(path)))
    where = str(path or default_config_path())
    known = {"alerts", "streams", "zero_means_missing", "observer", "drive"}
    bad = set(base) - known
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {sorted(bad)}; known: {sorted(known)}")
    rules = [_rule(name, spec, where) for name, spec in (base.get("alerts") or {}).items()
             if spec is not None]
    streams = dict(base.get("streams") or {})
    for key in ("expected",):
        for s in streams.get(key) or []:
            if s not in SIGNALS:
                raise ConfigError(f"{where}: streams.{key}: unknown signal {s!r}")
    for s, v in (streams.get("stale_after") or {}).items():
        if s not in SIGNALS or not _positive(v):
            raise ConfigError(f"{where}: streams.stale_after.{s}: a known signal and a "
                              f"positive number of seconds")
    for key in ("missing_after", "resend_every"):
        if key in streams and not _positive(streams[key]):
            raise ConfigError(f"{where}: streams.{key} must be a positive number")
    if streams.get("severity", "warn") not in SEVERITY:
        raise ConfigError(f"{where}: streams.severity: one of {', '.join(SEVERITY)}")
    zm = base.get("zero_means_missing") or {}
    for s, v in zm.items():
        if s not in SIGNALS or not isinstance(v, bool):
            raise ConfigError(f"{where}: zero_means_missing.{s}: a known signal and true/false")
    drive = dict(base.get("drive") or {})
    for key in ("fio2", "fico2"):
        if drive.get(key, "scenario") not in ("scenario", "measured"):
            raise ConfigError(f"{where}: drive.{key}: scenario or measured")
    if drive.get("arterial_gases", "simulated") not in ("simulated", "measured"):
        raise ConfigError(f"{where}: drive.arterial_gases: simulated or measured")
    if "max_hold" in drive and not _positive(drive["max_hold"]):
        raise ConfigError(f"{where}: drive.max_hold must be a positive number of seconds")
    observer = dict(base.get("observer") or {})
    for key in ("p_pa_mean_window", "horizon", "diagnostics_period"):
        if key in observer and not _positive(observer[key]):
            raise ConfigError(f"{where}: observer.{key} must be a positive number")
    apnea = observer.get("apnea_after", 15.0)
    if not (apnea == 0 or _positive(apnea)):
        raise ConfigError(f"{where}: observer.apnea_after must be a number of seconds >= 0, "
                          f"got {apnea!r}")
    for key in ("publish_predictions", "predict_spirometry"):
        if not isinstance(observer.get(key, True), bool):
            raise ConfigError(f"{where}: observer.{key} must be true or false")
    wait = observer.get("max_wait", 0.0)
    if isinstance(wait, bool) or not isinstance(wait, (int, float)) or not (
            math.isfinite(wait) and wait >= 0):
        raise ConfigError(f"{where}: observer.max_wait must be a number >= 0, got {wait!r}")
    return {"rules": rules, "streams": streams, "zero_means_missing": zm,
            "observer": observer, "drive": drive}


def _positive(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and v > 0


def _merge(a: dict, b: dict) -> dict:
    out = copy.deepcopy(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _rule(name: str, spec, where: str) -> Rule:
    w = f"{where}: alerts.{name}"
    if not isinstance(spec, dict):
        raise ConfigError(f"{w}: expected a mapping")
    known = {"signal", "below", "above", "clear_margin", "for", "severity", "source"}
    bad = set(spec) - known
    if bad:
        raise ConfigError(f"{w}: unknown key(s) {sorted(bad)}; known: {sorted(known)}")
    if spec.get("signal") not in SIGNALS:
        raise ConfigError(f"{w}.signal: unknown signal {spec.get('signal')!r}")
    if ("below" in spec) == ("above" in spec):
        raise ConfigError(f"{w}: give exactly one of below, above")
    limit = spec.get("below", spec.get("above"))
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not math.isfinite(limit):
        raise ConfigError(f"{w}: the limit must be a finite number, got {limit!r}")
    margin, hold = spec.get("clear_margin", 0.0), spec.get("for", 0.0)
    for key, v in (("clear_margin", margin), ("for", hold)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v >= 0):
            raise ConfigError(f"{w}.{key}: a number >= 0, got {v!r}")
    if spec.get("severity", "warn") not in SEVERITY:
        raise ConfigError(f"{w}.severity: one of {', '.join(SEVERITY)}")
    if spec.get("source", "measured") not in ("measured", "predicted"):
        raise ConfigError(f"{w}.source: measured or predicted")
    return Rule(name, spec["signal"], float(limit), "below" in spec, float(margin), float(hold),
                SEVERITY[spec.get("severity", "warn")], spec.get("source", "measured"))


class AlertEngine:
    """State of every rule and stream alert; each update returns the transitions."""

    def __init__(self, rules: list, streams: dict | None = None, start: float | None = None):
        streams = streams or {}
        self.rules = list(rules)
        self.expected = tuple(streams.get("expected") or ())
        self.missing_after = float(streams.get("missing_after", 60.0))
        self.stale_override = dict(streams.get("stale_after") or {})
        self.stream_severity = SEVERITY[streams.get("severity", "warn")]
        self.resend_every = float(streams.get("resend_every", 5.0))
        self.start = start
        self.active = {}            # name -> AlertEvent (latest)
        self._since = {}            # rule name -> time its condition started to hold
        self._last_resend = -math.inf

    def on_sample(self, signal: str, t: float, v: float, source: str = "measured") -> list:
        """Evaluate the rules of ``signal`` on a valid sample."""
        out = []
        for r in self.rules:
            if r.signal != signal or r.source != source:
                continue
            if r.name in self.active:
                if r.cleared(v):
                    out.append(self._set(r.name, signal, CLEARED, r.severity, t, v, r.limit,
                                         None, r.text(v, cleared=True)))
                    self._since.pop(r.name, None)
                continue
            if r.violated(v):
                since = self._since.setdefault(r.name, t)
                if t - since >= r.hold:
                    out.append(self._set(r.name, signal, RAISED, r.severity, t, v, r.limit,
                                         None, r.text(v)))
            else:
                self._since.pop(r.name, None)
        return out

    def on_apnea(self, t: float, seconds: float, limit: float) -> list:
        """The twin has had no breath onset for ``seconds`` at time t: alert ``twin_apnea``
        beyond ``limit`` s, clear it at the next breath."""
        name = "twin_apnea"
        if name not in self.active and seconds > limit:
            return [self._set(name, "respiratory_rate", RAISED, SEVERITY["warn"], t, seconds,
                              limit, "s", f"apnea: the twin has not breathed for {seconds:.0f} s")]
        if name in self.active and seconds < limit:
            return [self._set(name, "respiratory_rate", CLEARED, SEVERITY["warn"], t, seconds,
                              limit, "s", "apnea cleared: the twin breathes again")]
        return []

    def on_valid(self, signal: str, t: float) -> list:
        """A valid sample of ``signal`` arrived: clears its stale / missing alerts."""
        out = []
        for kind in ("stale", "missing"):
            name = f"{kind}_{signal}"
            if name in self.active:
                out.append(self._set(name, signal, CLEARED, self.stream_severity, t, math.nan,
                                     self.active[name].threshold, "s",
                                     f"{signal}: stream back"))
        return out

    def on_tick(self, now: float, last_valid: dict, stale_after) -> list:
        """Stale / missing checks at clock time ``now``; re-sends active alerts when due.

        ``last_valid``: signal -> time of its last valid sample; ``stale_after(signal)``: the
        validator's adaptive silence limit.
        """
        if self.start is None:
            self.start = now
        out = []
        for signal, t_last in last_valid.items():
            limit = float(self.stale_override.get(signal, stale_after(signal)))
            name = f"stale_{signal}"
            if math.isfinite(limit) and now - t_last > limit and name not in self.active:
                # stamped when it became stale (not when the check ran): reproducible
                out.append(self._set(name, signal, RAISED, self.stream_severity, t_last + limit,
                                     math.nan, limit, "s", f"{signal}: no valid sample for "
                                     f"{limit:g} s (last at {t_last:.1f} s)"))
        for signal in self.expected:
            name = f"missing_{signal}"
            if signal not in last_valid and now - self.start >= self.missing_after \
                    and name not in self.active:
                out.append(self._set(name, signal, RAISED, self.stream_severity,
                                     self.start + self.missing_after, math.nan,
                                     self.missing_after, "s", f"{signal}: no valid sample "
                                     f"{self.missing_after:g} s after the start"))
        if self.active and now - self._last_resend >= self.resend_every:
            self._last_resend = now
            out += [dataclasses.replace(a, state=ACTIVE) for a in self.active.values()
                    if a not in out]
        return out

    def _set(self, name, signal, state, severity, t, v, threshold, unit, text) -> AlertEvent:
        unit = SIGNALS[signal].unit if unit is None else unit
        ev = AlertEvent(name, signal, state, severity, t, v, threshold, unit, text)
        if state == CLEARED:
            self.active.pop(name, None)
        else:
            self.active[name] = ev
        return ev
