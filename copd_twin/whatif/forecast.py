"""A forecast: the loop run ahead from a fork under an intervention, in-process (ROS-free).

The blocks are those of the live twin (their own parameters, the fit's pushes included) on the
live scenario with the intervention applied (:meth:`Intervention.scenario`), advanced window
by window by :class:`~copd_twin.model.loop.ClosedLoop` from the fork's states: with no
intervention the forecast is, window for window and bit for bit, what the twin itself computes
next (as long as no measured input reaches the live twin). The vital signs are those of
:mod:`copd_twin.measures.vitals` in their streaming form, evaluated at the last sample of each
window as the observer evaluates its predictions (:class:`~copd_twin.streams.predict
.TwinPredictor`), and every threshold rule of the alert configuration (both sources: what the
monitor would show if the patient follows the twin) goes through the observer's own
:class:`~copd_twin.streams.alerts.AlertEngine` (``for`` and hysteresis alike), which tells when
it would first fire.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import queue
import threading
from typing import Callable

import numpy as np

from ..measures.vitals import SIGNALS as VITALS
from ..model.loop import ClosedLoop, make_blocks
from ..model.retune import retune
from ..model.scenario import Scenario
from ..streams.alerts import RAISED, AlertEngine
from ..streams.predict import TwinPredictor
from .fork import Fork
from .request import Intervention

SOURCE = "forecast"
MONITORED = ("process", "actuator")     # the blocks whose monitors the vital signs read
PREDICTOR_HORIZON = 10.0                # s of full-rate samples kept (mean P_pa needs 5)


@dataclasses.dataclass
class Firing:
    """When a rule first fires in a forecast: sim time [s], the value, the rule's line."""
    rule: str
    signal: str
    t: float
    value: float
    limit: float
    below: bool
    text: str


@dataclasses.dataclass
class Forecast:
    t_fork: float
    window: float
    label: str
    t: np.ndarray                      # sim time of each window's sample [s]
    vitals: dict                       # signal -> value per window
    firings: dict                      # rule name -> Firing, or None if it never fires
    units: dict = dataclasses.field(default_factory=dict)

    @property
    def horizon(self) -> float:
        return len(self.t) * self.window

    def _last(self, seconds: float) -> np.ndarray:
        return self.t >= self.t[-1] - seconds + 1e-9

    def end(self, signal: str, seconds: float = 60.0) -> float:
        """Mean of ``signal`` over the last ``seconds`` of the horizon (its steady state when
        the horizon is long enough)."""
        v = self.vitals[signal][self._last(seconds)]
        v = v[np.isfinite(v)]
        return float(np.mean(v)) if v.size else math.nan

    def worst(self, signal: str, low: bool = True) -> tuple:
        """(lowest value, its time) of ``signal`` (the highest with ``low`` False)."""
        v = self.vitals[signal]
        if not np.any(np.isfinite(v)):
            return math.nan, math.nan
        i = int(np.nanargmin(v) if low else np.nanargmax(v))
        return float(v[i]), float(self.t[i])

    def per_minute(self) -> dict:
        """The vital signs at the end of each minute after the fork: {"t": [...], sig: [...]}."""
        per = max(1, int(round(60.0 / self.window)))
        idx = np.arange(per - 1, len(self.t), per)
        return {"t": self.t[idx].tolist(),
                **{s: [None if not math.isfinite(x) else float(x) for x in v[idx]]
                   for s, v in self.vitals.items()}}

    def to_dict(self, steady_s: float = 300.0) -> dict:
        """JSON-able: the vital signs per minute, their steady state, the worst SpO2, the
        first firing of each rule (sim time, and seconds after the fork)."""
        low, t_low = self.worst("spo2")
        return {"source": SOURCE, "t_fork": self.t_fork, "horizon": self.horizon,
                "intervention": self.label, "units": self.units,
                "steady": {s: _num(self.end(s, steady_s)) for s in self.vitals},
                "worst_spo2": {"value": _num(low), "t": _num(t_low),
                               "in_s": _num(t_low - self.t_fork)},
                "alerts": {name: None if f is None else
                           {"t": f.t, "in_s": f.t - self.t_fork, "value": f.value,
                            "text": f.text} for name, f in self.firings.items()},
                "per_minute": self.per_minute()}


def _num(x: float):
    return float(x) if math.isfinite(x) else None


def forecast_rules(rules) -> list:
    """The threshold rules a forecast can evaluate (on the vital signs), as forecast rules."""
    return [dataclasses.replace(r, source=SOURCE) for r in rules if r.signal in VITALS]


DERIVED = ("ring", "ahead", "gases")     # the process states the digest leaves out


def state_digest(state: dict) -> bytes:
    """A digest of a process state between windows, without its delay ring and what is read
    from it (the ring is the history of the other states: equal states, equal ring, in a run
    from one start; the look-ahead ``ahead`` and the next window's ``gases`` are computed from
    the ring and x). Hashing those 100 kB was ~6 % of a rolling forecast's window."""
    h = hashlib.blake2b(digest_size=16)
    for key in sorted(state):
        if key not in DERIVED:
            h.update(np.ascontiguousarray(state[key]).data)
    return h.digest()


def firings_of(rules, t: np.ndarray, vitals: dict) -> dict:
    """When each forecast rule first fires over the series ``vitals`` at times ``t``: the
    observer's AlertEngine fed the samples as the observer sees them, one rule at a time (the
    rules of an engine do not interact) and from the rule's first violating sample on (before
    it the rule's state stays idle): a rule that never goes past its limit costs one array
    comparison, not an engine call per window."""
    out = {}
    for rule in forecast_rules(rules):
        v = np.asarray(vitals[rule.signal], dtype=float)
        ok = np.isfinite(v)
        hits = np.flatnonzero(ok & rule.violated(np.where(ok, v, 0.0)))
        out[rule.name] = None
        if not hits.size:
            continue
        engine = AlertEngine([rule])
        for w in np.flatnonzero(ok[hits[0]:]) + hits[0]:
            ev = next((e for e in engine.on_sample(rule.signal, float(t[w]), float(v[w]),
                                                   source=SOURCE) if e.state == RAISED), None)
            if ev is not None:
                out[rule.name] = Firing(rule.name, rule.signal, float(t[w]), float(v[w]),
                                        rule.limit, rule.below, ev.text)
                break
    return out


class Run:
    """A forecast being computed: the loop forked from ``fork`` (copied: the fork is not
    changed) on the live ``scenario`` under ``intervention``, and the vital signs of each window
    so far. :meth:`advance` runs it further, :meth:`forecast` reads it from a window on.
    ``digests``: keep :func:`state_digest` of the process state before each window (what
    :class:`~copd_twin.whatif.warning.Rolling` compares a later fork with)."""

    def __init__(self, fork: Fork, scenario: Scenario, intervention: Intervention | None = None,
                 horizon: float = 1800.0, rules=(), digests: bool = False):
        self.intervention = intervention or Intervention()
        f = fork.copy()
        self.fork, self.params, self.rules = f, dict(f.params), list(rules)
        scen = self.intervention.scenario(scenario, f.t, horizon)
        blocks = make_blocks(f.params, scen)
        if self.intervention.params:
            blocks = {b: retune(blk, f.states[b], self.intervention.changes())
                      for b, blk in blocks.items()}
        self.blocks = blocks
        self.loop = ClosedLoop.resume(blocks, f.states, f.value if f.start == 0 else None, f.k)
        self.dt, self.n = blocks["process"].dt, blocks["process"].n
        self.window = self.n * self.dt
        self.predictor = TwinPredictor(horizon=PREDICTOR_HORIZON)
        self.k0 = f.k                          # window of self.t[0]
        self.t = np.empty(0)
        self.vitals = {s: np.empty(0) for s in VITALS}
        self.digests = {} if digests else None

    @property
    def k_end(self) -> int:
        """The next window the run would advance."""
        return self.loop.k

    def windows(self, seconds: float) -> int:
        return int(round(seconds / self.window))

    def advance(self, windows: int, each: Callable | None = None) -> None:
        """``windows`` more windows; ``each(k, step result)`` after each.

        The model runs a window ahead in a thread of its own (its kernels release the GIL)
        while this thread reads the vital signs of the window before: on two cores a forecast
        costs about its physics in wall time, not physics plus vital signs. The windows, and
        so the numbers, are those of the loop stepped alone."""
        t_new = np.empty(windows)
        new = {s: np.empty(windows) for s in VITALS}
        steps = queue.Queue(maxsize=2)          # bounded: the model is at most 2 windows ahead
        stop = threading.Event()
        worker = threading.Thread(target=self._produce, args=(windows, steps, stop),
                                  name="forecast", daemon=True)
        worker.start()
        try:
            for w in range(windows):
                item = steps.get()
                if isinstance(item, BaseException):
                    raise item
                k, digest, partial, res = item
                if digest is not None:
                    self.digests[k] = digest
                if each is not None:
                    each(k, res)
                mons = {**self.fork.monitors, **res["monitors"]} if partial else res["monitors"]
                for b in MONITORED:
                    self.predictor.add_window(b, k * self.window, self.dt,
                                              self.blocks[b].monitor_names, mons[b])
                t = t_new[w] = self.predictor.latest
                breath = self.predictor.breaths.all_at(t)[0]     # = predict(s, t), in one pass
                for s in VITALS:
                    new[s][w] = (breath[s] if s in breath
                                 else float(self.predictor.predict(s, t)[0]))
        finally:
            stop.set()
            while worker.is_alive():            # unblock a producer waiting on a full queue
                try:
                    steps.get(timeout=0.05)
                except queue.Empty:
                    pass
            worker.join()
        self.t = np.concatenate([self.t, t_new])
        self.vitals = {s: np.concatenate([self.vitals[s], new[s]]) for s in VITALS}

    def _produce(self, windows: int, steps: queue.Queue, stop: threading.Event) -> None:
        """The model's side of :meth:`advance`: (k, digest, partial, step result) per window,
        or the exception that stopped it."""
        f, loop = self.fork, self.loop
        first = loop.k == f.k
        try:
            for w in range(windows):
                if stop.is_set():
                    return
                k = loop.k
                digest = (state_digest(loop.states["process"]) if self.digests is not None
                          else None)
                partial = bool(first and w == 0 and f.start)
                res = loop.step(start=f.start, value=f.value) if partial else loop.step()
                steps.put((k, digest, partial, res))
        except BaseException as e:          # noqa: BLE001 - handed to the reading thread
            steps.put(e)

    def drop_before(self, k: int) -> None:
        """Forget the windows before k (a rolling forecast moved past them)."""
        cut = max(0, k - self.k0)
        self.t = self.t[cut:]
        self.vitals = {s: v[cut:] for s, v in self.vitals.items()}
        self.k0 += cut
        if self.digests is not None:
            self.digests = {w: d for w, d in self.digests.items() if w >= k}

    def forecast(self, from_k: int | None = None) -> Forecast:
        """The forecast from window ``from_k`` (default: the fork) to where the run is."""
        from ..measures.catalogue import SIGNALS as CATALOGUE
        k = self.k0 if from_k is None else from_k
        cut = k - self.k0
        t = self.t[cut:]
        vitals = {s: v[cut:] for s, v in self.vitals.items()}
        return Forecast(k * self.window, self.window, self.intervention.label, t, vitals,
                        firings_of(self.rules, t, vitals), {s: CATALOGUE[s].unit for s in VITALS})


def run(fork: Fork, scenario: Scenario, intervention: Intervention | None = None,
        horizon: float = 1800.0, rules=(), each: Callable | None = None) -> Forecast:
    """Run ``horizon`` seconds ahead of ``fork`` (not changed) on the live ``scenario`` under
    ``intervention``; ``each(k, step result)`` is called for every window (tests compare them
    with the live twin's)."""
    r = Run(fork, scenario, intervention, horizon, rules)
    r.advance(r.windows(horizon), each)
    return r.forecast()
