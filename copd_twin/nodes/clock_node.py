"""The coordinator of a twin: start-up handshake, ``/clock``, deadlines, end of run.

Start: waits until every participant (parameter ``participants``) has published its status and
every writer has matched all announced readers (see :mod:`copd_twin.nodes.protocol`), checks that
all blocks use the same window, then publishes ``/clock`` = 0 and ``running``.

Modes (window k covers sim time [t_k, t_{k+1}), t_k = k W):

- ``lockstep``: ``/clock`` = t_{k+1} is published as soon as every block has delivered its
  output of window k. The coordinator reads only the process's output for this (the blood
  gases of window k + 1): the process's window k used the actuation of window k, which used
  the drive and the sensed gases of window k, so it implies the other three; the other
  blocks' outputs then go to one reader each instead of two (fewer DDS deliveries and
  wake-ups per window). Deterministic, as fast as the blocks and DDS allow; no deadlines.
- ``realtime``: ``/clock`` follows the wall clock x ``rate``, published every ``clock_period``
  of wall time. The process advances window k once the clock reached t_k. **Deadline:** the
  output of window k of every block is due at t_{k+1}, the end of window k: it is *late* if it
  has not reached the coordinator when the coordinator publishes a clock value >= t_{k+1}.
  Each late (block, window) is reported once on ``diagnostics`` (WARN, reason ``late``), and
  again when it arrives (``late_delivered``, with the lateness in sim seconds). Nothing is
  skipped: the blocks still compute every window, in order, only later. With
  ``start_phase`` (a fleet sets it) the run starts (``running``, ``/clock`` = 0) at that phase
  of the wall window once every participant is there, so that the windows of a fleet's
  patients, the first one included, do not start at the same instant (:func:`phase_delay`).

End: when the clock reaches ``duration`` (rounded to whole windows) and every block delivered
its last window, the coordinator publishes the final clock and ``ending``; once the sinks
(recorder, viz) reported ``done`` it publishes ``done``, waits for the blocks' ``done`` and
exits 0. Restarted blocks (see :mod:`copd_twin.nodes.block_node`): a window index that
arrives again is dropped (counted ``duplicate``); in lockstep the clock simply waits for the
missing block; when a block asks for ``/clock`` in its status the current clock is published
again; when no window came for ``RESEND_AFTER`` the coordinator asks for the ones it lacks.
In realtime mode it waits up to
``drain_timeout`` wall seconds for late windows, then exits 4 if windows are missing. Exit 3:
the participants did not come up within ``start_timeout``.

Restarts: with a ``checkpoint_dir`` the coordinator keeps its run in ``<dir>/clock.json``
(:mod:`copd_twin.nodes.clock_checkpoint`), written before every ``/clock`` it publishes in
lockstep (in realtime: at every window it completes or finds late), before every request for
windows and at every change of its state. A coordinator started again (by the launcher's
supervision) goes on from it: it publishes its ``running`` status again (participants that
have the run ignore it), waits until its ``/clock`` writer matched the readers of the run's
start, re-publishes the clock it had reached and asks the blocks at once (and every
``RESEND_PERIOD`` until a window arrives) for the windows it has not counted; the blocks
re-send them from their caches (windows are idempotent by index). In lockstep the twin is
simply held while the coordinator is down; in realtime the clock is held at the checkpoint's
until every window the blocks produced is counted (:meth:`ClockNode.caught_up`), then resumes
at the wall time (``t_start`` is on the steady clock, which does not restart with the
process) and the windows missed meanwhile are reported late.
"""

from __future__ import annotations

import functools
import json
import math
import os
from collections import Counter

import numpy as np

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterType
from rosgraph_msgs.msg import Clock

from ..model.config import ConfigError, load_scenario
from .protocol import (BLOCK_NAMES, CLOCK_TOPIC, COORDINATOR, MISSING_AFTER, QOS_CLOCK, QOS_LOOP,
                     QOS_STATUS_READER, STATUS_TOPIC, TwinNode, cdr_window_index, guarded,
                     loop_topics, message_class, run_node, time_msg, window_ns)
from . import clock_checkpoint
from .pacing import MODES, RATE_RANGE
from .parameters import declare, declare_double, declare_string

LOG_PERIOD = 2.0          # s (wall), progress / waiting messages
STALL_WARNING = 10.0      # s (wall) without progress in lockstep -> 'stall' diagnostic
DONE_TIMEOUT = 10.0       # s (wall) waiting for the participants' 'done' at the end
RESEND_AFTER = 2.0        # s (wall) without a window before asking for the missing ones
RESEND_PERIOD = 0.5       # s (wall) between requests after a restart, until a window arrives
MATCH_TIMEOUT = 10.0      # s (wall) a restarted coordinator waits for its /clock readers
RESTARTS_ENV = "COPD_TWIN_RESTARTS"   # set by the launcher: how often this node was restarted
SNAP = 1e-3               # s (wall): realtime, a clock this close before a window boundary is it
#                           (a fleet ticks once per window, at the boundaries: copd_twin.fleet)


def phase_delay(now: float, phase: float, wall_window: float) -> float:
    """Wall s from ``now`` to the next instant t with t mod ``wall_window`` = ``phase`` x
    ``wall_window`` (steady-clock s, one time base for every process of a host).

    A fleet gives its coordinators phases spread over the window: their window boundaries,
    where each patient's process advances and its loop runs on through the sensor, controller
    and actuator, fall at different instants instead of all at once, so each container serves
    one patient's burst at a time instead of every patient's together."""
    return (phase * wall_window - now) % wall_window


class ClockNode(TwinNode):
    def __init__(self, cli_args=None, restarts: int | None = None):
        super().__init__(COORDINATOR, use_sim_time=False, cli_args=cli_args)
        self.mode = declare_string(self, "mode", "lockstep",
                                   "lockstep: next window as soon as all blocks delivered; "
                                   "realtime: /clock paced to wall time x rate")
        if self.mode not in MODES:
            raise ConfigError(f"parameter mode: '{self.mode}' is not one of {', '.join(MODES)}")
        self.rate = declare_double(self, "rate", 1.0, "realtime: sim seconds per wall second",
                                   RATE_RANGE)
        duration = declare_double(self, "duration", 0.0,
                                  "run length [s sim]; 0 = the scenario's duration",
                                  (0.0, math.inf))
        scenario_file = declare_string(self, "scenario_file", "",
                                       "scenario (for its duration when duration is 0)")
        self.period = declare_double(self, "clock_period", 0.01,
                                     "realtime: wall period of /clock [s]", (1e-3, 1.0))
        self.start_phase = declare_double(
            self, "start_phase", -1.0,
            "realtime: start the windows at this phase of the wall window (a fraction in "
            "[0, 1) of window / rate on the steady clock, shared by the host's processes); "
            "negative: at once", (-1.0, 0.999999))
        self.participants = list(declare(
            self, "participants", list(BLOCK_NAMES),
            "node names to wait for before starting (the blocks, recorder, viz ...)",
            ParameterType.PARAMETER_STRING_ARRAY))
        self.start_timeout = declare_double(self, "start_timeout", 0.0,
                                            "wall s to wait for the participants; 0 = forever",
                                            (0.0, math.inf))
        self.drain_timeout = declare_double(self, "drain_timeout", 30.0,
                                            "realtime: wall s to wait for late windows at the "
                                            "end", (0.0, math.inf))
        self.duration = duration or load_scenario(scenario_file or None).duration
        missing = [b for b in BLOCK_NAMES if b not in self.participants]
        if missing:
            raise ConfigError(f"parameter participants: must include {', '.join(missing)}")

        self.clock_pub = self.data_publisher(Clock, CLOCK_TOPIC, QOS_CLOCK)
        self.window_subs = []
        for topic, name, producer, offset in self.watched_topics():
            self.window_subs.append(self.create_subscription(message_class(name), topic,
                                     functools.partial(self.on_window, producer, offset),
                                     QOS_LOOP, raw=True))
        self.create_subscription(KeyValue, STATUS_TOPIC, self.on_participant, QOS_STATUS_READER)
        self.statuses = {}
        self.expected_readers = Counter()                # per topic, at the start
        self.delivered = {b: 0 for b in BLOCK_NAMES}     # windows delivered, per block
        self.held = {b: set() for b in BLOCK_NAMES}      # windows that came before their turn
        self.late = {b: set() for b in BLOCK_NAMES}      # windows found late, not yet here
        self.late_count = Counter()                      # late windows, per block
        self.window_ns = None
        self.n_windows = None
        self.end_ns = None
        self.clock_ns = -1                               # last published /clock
        self.deadline_k = 0                              # next window whose deadline to check
        self.t_wait = self.wall_now()
        self.t_log = -math.inf
        self.t_start = None
        self.start_at = None                             # wall s the run is to start at
        self.t_progress = None
        self.t_end = None
        self.t_windows = []                              # wall time each window completed
        self.requests = 0                                # times we asked for windows
        self.need = None                                 # {topic: message index} asked for
        self.t_request = -math.inf
        self.answered = {}                               # block -> last request answered
        self.seen = {}                                   # participant -> wall time of status
        self.missing = set()                             # participants not heard of
        self.restarts = (int(os.environ.get(RESTARTS_ENV, "0") or 0) if restarts is None
                         else restarts)
        self.windows_before = 0                          # windows done before a restart
        self.resuming = False                            # restarted, clock not re-published
        self.catching_up = False                         # restarted, windows not all counted
        self.checkpoint_dir = declare_string(self, "checkpoint_dir", "",
                                             "directory of the coordinator's checkpoint "
                                             "('' = none)")
        self.restored = None
        if self.checkpoint_dir:
            os.makedirs(self.checkpoint_dir, exist_ok=True)
            self.restored = clock_checkpoint.load(self.checkpoint_dir)
        if self.restored is not None:
            self.restore(self.restored)
        self.wall_timer(0.05, self.tick)
        if self.restored is None:
            self.get_logger().info(f"coordinator ({self.mode}) waiting for "
                                   f"{', '.join(self.participants)}")

    def watched_topics(self) -> list:
        """The loop topics whose windows the coordinator counts (lockstep: the process's)."""
        return [t for t in loop_topics() if self.mode == "realtime" or t[3] == 1]

    # --- checkpoint ------------------------------------------------------------------------
    RUN = ("state", "window_ns", "n_windows", "end_ns", "clock_ns", "deadline_k", "t_start",
           "exit_code", "requests")       # attributes saved as they are

    def save(self) -> None:
        """Write the run as it is now (before what it decides is published)."""
        if not self.checkpoint_dir or self.n_windows is None:
            return
        run = {name: getattr(self, name) for name in self.RUN}
        run.update(mode=self.mode, rate=self.rate, delivered=self.delivered,
                   late={b: sorted(v) for b, v in self.late.items()},
                   late_count=dict(self.late_count),
                   expected_readers=dict(self.expected_readers))
        clock_checkpoint.save(self.checkpoint_dir, run)

    def restore(self, run: dict) -> None:
        """Go on with the run of checkpoint ``run`` (see the module docstring)."""
        if (run["mode"], run["rate"]) != (self.mode, self.rate):
            raise ConfigError(f"{clock_checkpoint.path(self.checkpoint_dir)}: a {run['mode']} "
                              f"run at rate {run['rate']:g}, this coordinator is "
                              f"{self.mode} at {self.rate:g}")
        for name in self.RUN:
            setattr(self, name, run[name])
        self.delivered = {b: int(run["delivered"][b]) for b in BLOCK_NAMES}
        self.late = {b: set(run["late"][b]) for b in BLOCK_NAMES}
        self.late_count = Counter(run["late_count"])
        self.expected_readers = Counter(run["expected_readers"])
        self.windows_before = min(self.delivered.values())
        self.t_progress = self.wall_now()
        self.resuming = self.state == "running"
        self.catching_up = self.resuming
        if self.state != "running":
            self.t_end = self.wall_now()
        if self.mode == "realtime" and self.state == "running":
            self.start_ticks()
        self.get_logger().info(
            f"restored from {clock_checkpoint.path(self.checkpoint_dir)}: {self.state}, clock "
            f"{self.clock_ns * 1e-9:g} s, windows done {self.windows_before} of "
            f"{self.n_windows} (restart {self.restarts})")

    def resume(self, now: float) -> None:
        """Restarted: once /clock has its readers (or after MATCH_TIMEOUT), publish the clock
        reached again; then ask for the missing windows until one arrives."""
        topic = self.clock_pub.topic_name
        unmatched = (self.clock_pub.get_subscription_count() < self.expected_readers.get(topic, 0)
                     or any(sub.get_publisher_count() < 1 for sub in self.window_subs))
        if unmatched and now - self.t_progress < MATCH_TIMEOUT:
            return
        self.resuming = False
        self.clock_pub.publish(Clock(clock=time_msg(self.clock_ns)))
        self.t_request = -math.inf
        self.ask_for_windows(now, overdue=0.0)
        self.check_end()

    def caught_up(self) -> bool:
        """Restarted: every window the blocks say they produced (their status' next_window)
        is counted. Until then the realtime clock is held at the checkpoint's, so that the
        blocks cannot run past what their caches can re-send."""
        if any(self.held.values()):
            return False
        for b in BLOCK_NAMES:
            produced = self.statuses.get(b, {}).get("next_window")
            if produced is None or self.delivered[b] < min(produced, self.n_windows):
                return False
        self.get_logger().info(f"caught up: windows done {min(self.delivered.values())}")
        return True

    # --- status --------------------------------------------------------------------------
    def status_extra(self) -> dict:
        if self.n_windows is None:
            return {"mode": self.mode}
        extra = {"mode": self.mode, "rate": self.rate, "windows": self.n_windows,
                 "window_ns": self.window_ns, "end_ns": self.end_ns,
                 "expected_readers": dict(self.expected_readers), "restarts": self.restarts}
        if self.requests:
            extra.update(requests=self.requests, need=self.need)
        return extra

    def diagnostic_values(self) -> dict:
        values = {"mode": self.mode, "sim_time": max(self.clock_ns, 0) * 1e-9,
                  "windows_done": min(self.delivered.values())}
        values.update({f"late.{b}": self.late_count[b] for b in BLOCK_NAMES})
        values["missing"] = ",".join(sorted(self.missing))
        # realtime: the twin's outputs that depend on a missing block are stale
        values["stale"] = ",".join(sorted(b for b in self.missing if b in BLOCK_NAMES))
        if self.t_start is not None and self.clock_ns > 0:
            elapsed = (self.t_end or self.wall_now()) - self.t_start
            values["x_real_time"] = round(self.clock_ns * 1e-9 / max(elapsed, 1e-9), 2)
        return values

    @guarded
    def on_participant(self, msg: KeyValue) -> None:
        if msg.key in self.participants:
            info = self.statuses[msg.key] = json.loads(msg.value)
            self.seen[msg.key] = self.wall_now()
            if msg.key in self.missing:
                self.missing.discard(msg.key)
                self.report("returned", f"{msg.key} is back (status {info.get('state')}, "
                                        f"next window {info.get('next_window', '-')})",
                            DiagnosticStatus.OK)
            requests = info.get("requests")
            if requests and self.answered.get(msg.key) != requests and self.clock_ns >= 0:
                self.answered[msg.key] = requests        # a (restarted) block asks: clock again
                self.clock_pub.publish(Clock(clock=time_msg(self.clock_ns)))

    # --- start-up ------------------------------------------------------------------------
    def start_problems(self) -> list:
        """What still prevents the start (empty list: ready)."""
        missing = [p for p in self.participants if p not in self.statuses]
        if missing:
            return [f"{', '.join(missing)} not up"]
        expected = self.expected_readers = Counter(self.readers())
        for status in self.statuses.values():
            expected.update(status.get("readers", {}))
        problems = []
        writers = [(p, s.get("matched", {})) for p, s in self.statuses.items()]
        writers.append((COORDINATOR, self.matched()))
        for name, matched in writers:
            for topic, count in matched.items():
                if count < expected[topic]:
                    problems.append(f"{name}: {topic} matched {count}/{expected[topic]} readers")
        return problems

    def window_of_blocks(self) -> int:
        """The common window [ns] of the blocks, or ConfigError if they differ."""
        windows = {b: window_ns(self.statuses[b]["n"], self.statuses[b]["dt"])
                   for b in BLOCK_NAMES}
        if len(set(windows.values())) != 1:
            raise ConfigError("blocks use different windows: " + ", ".join(
                f"{b} {w * 1e-9:g} s" for b, w in windows.items()))
        return next(iter(windows.values()))

    def start(self) -> None:
        self.window_ns = self.window_of_blocks()
        self.n_windows = max(1, int(round(self.duration * 1e9 / self.window_ns)))
        self.end_ns = self.n_windows * self.window_ns
        self.state = "running"
        now = self.wall_now()
        self.t_start, self.t_progress = min(self.start_at, now), now
        self.clock_ns = 0
        self.save()
        self.clock_pub.publish(Clock(clock=time_msg(0)))
        self.publish_status(force=True)
        self.publish_diagnostics()
        if self.mode == "realtime":
            self.start_ticks()
        self.get_logger().info(
            f"all participants matched after {now - self.t_wait:.2f} s: running "
            f"{self.n_windows} windows of {self.window_ns * 1e-9:g} s ({self.mode}"
            + (f", rate {self.rate:g}" if self.mode == "realtime" else "") + ")")

    def phase_delay(self, now: float, window: int) -> float:
        """Wall s from ``now`` to this run's start (:func:`phase_delay`; ``window`` in ns)."""
        if self.mode != "realtime" or self.start_phase < 0:
            return 0.0
        return phase_delay(now, self.start_phase, window * 1e-9 / self.rate)

    def start_ticks(self) -> None:
        """The realtime ticks every ``clock_period``, in phase with ``t_start`` (with one tick
        per window, a tick at each window boundary; also after a restart)."""
        delay = (self.t_start - self.wall_now()) % self.period
        if delay <= SNAP or self.period - delay <= SNAP:
            self.wall_timer(self.period, self.realtime_tick)
            return

        def first():
            self.destroy_timer(once)
            self.wall_timer(self.period, self.realtime_tick)
            self.realtime_tick()
        once = self.wall_timer(delay, first)

    # --- running -------------------------------------------------------------------------
    def publish_clock(self, ns: int) -> None:
        if ns > self.clock_ns:
            self.clock_ns = ns
            if self.mode == "lockstep":     # realtime: saved per window (realtime_clock)
                self.save()
            self.clock_pub.publish(Clock(clock=time_msg(ns)))

    @guarded
    def on_window(self, block: str, offset: int, raw: bytes) -> None:
        k = cdr_window_index(raw) - offset
        if k < 0:
            return                                       # the process's initial output
        if k < self.delivered[block]:
            self.counts["duplicate"] += 1                # re-sent after a restart: known
            return
        if k > self.delivered[block]:   # one before it was lost (sent while we restarted):
            self.held[block].add(k)     # held until that one is re-sent
            self.counts["held"] += 1
            return
        self.t_progress = self.wall_now()
        while True:                     # window k, then those held after it
            self.delivered[block] = k + 1
            if k in self.late[block]:
                self.late[block].discard(k)
                lateness = (self.clock_ns - (k + 1) * self.window_ns) * 1e-9
                self.report("late_delivered", f"{block} window {k} delivered {lateness:.3f} "
                                              f"s (sim) after its deadline",
                            DiagnosticStatus.WARN)
            k += 1
            if k not in self.held[block]:
                break
            self.held[block].discard(k)
        if self.mode == "lockstep":     # the process's window k implies the others' window k
            for b in BLOCK_NAMES:
                self.delivered[b] = max(self.delivered[b], self.delivered[block])
        if self.state != "running":
            return
        done = min(self.delivered.values())
        if done - self.windows_before > len(self.t_windows):
            self.t_windows.append(self.t_progress)
            if self.mode == "realtime":
                self.save()
        if self.mode == "lockstep":
            self.publish_clock(min(done, self.n_windows) * self.window_ns)
        self.check_end()

    def realtime_clock(self) -> None:
        sim = int((self.wall_now() - self.t_start) * self.rate * 1e9)
        boundary = (self.deadline_k + 1) * self.window_ns
        if 0 < boundary - sim <= SNAP * self.rate * 1e9:
            sim = boundary           # a tick due at the boundary that fired a hair early
        sim = min(sim, self.end_ns)
        deadline_k = self.deadline_k
        while self.deadline_k < self.n_windows and \
                (self.deadline_k + 1) * self.window_ns <= sim:
            k = self.deadline_k
            for b in BLOCK_NAMES:
                if self.delivered[b] <= k:
                    self.late[b].add(k)
                    self.late_count[b] += 1
                    self.report("late", f"{b} window {k} not delivered by its deadline "
                                        f"t = {(k + 1) * self.window_ns * 1e-9:g} s")
            self.deadline_k += 1
        if self.deadline_k != deadline_k:     # a restart resumes at the wall time anyway
            self.save()
        self.publish_clock(sim)

    @guarded
    def realtime_tick(self) -> None:
        if self.state == "running" and not self.catching_up:
            self.realtime_clock()
            self.check_end()

    def check_end(self) -> None:
        if self.state == "running" and self.clock_ns >= self.end_ns and \
                min(self.delivered.values()) >= self.n_windows:
            self.end_run(complete=True)

    def end_run(self, complete: bool) -> None:
        """The last window is in (or given up): final clock, then 'ending' for the sinks."""
        self.state = "ending"
        self.t_end = self.wall_now()
        self.exit_code = 0 if complete else 4
        self.publish_clock(self.end_ns)
        self.save()
        self.publish_status(force=True)
        wall = self.t_end - self.t_start
        sim = self.end_ns * 1e-9
        self.get_logger().info(
            f"{'done' if complete else 'INCOMPLETE'}: {sim:g} s sim in {wall:.2f} s wall "
            f"({sim / max(wall, 1e-9):.1f}x real time), late windows: "
            f"{sum(self.late_count.values())}"
            + self.window_timing())
        self.publish_diagnostics()

    def not_done(self, names) -> list:
        return [p for p in names if self.statuses.get(p, {}).get("state") != "done"]

    def window_timing(self) -> str:
        """Wall time per window: first window, then the median of the others."""
        if self.windows_before:             # restarted: the windows since (first is the gap)
            t = np.diff(self.t_windows)
            return (f"; since the restart, wall per window: median {np.median(t) * 1e3:.2f} ms"
                    if t.size else "")
        # (with a start phase, window 0 may be in before t_start)
        t = np.diff([min([self.t_start, *self.t_windows[:1]])] + self.t_windows)
        if t.size < 2:
            return ""
        return (f"; wall per window: first {t[0] * 1e3:.1f} ms, then median "
                f"{np.median(t[1:]) * 1e3:.2f} ms, max {t[1:].max() * 1e3:.1f} ms")

    def block_detail(self, block: str) -> str:
        """A block as its last status shows it: its name, its state if not running, what it
        asked for (e.g. ``sensor (waiting; asked 12 times for {'blood_gases': 17})``)."""
        status = self.statuses.get(block, {})
        parts = [] if status.get("state") == "running" else [status.get("state", "no status")]
        if status.get("requests"):
            parts.append(f"asked {status['requests']} times for {status.get('need')}")
        return f"{block} ({'; '.join(parts)})" if parts else block

    def check_liveness(self, now: float) -> None:
        """Report participants whose status heartbeat stopped (dead, SIGSTOPped, hung)."""
        for p in self.participants:
            t = self.seen.get(p)
            if t is not None and p not in self.missing and \
                    self.statuses.get(p, {}).get("state") != "done" and now - t > MISSING_AFTER:
                self.missing.add(p)
                what = ("the clock is held" if self.mode == "lockstep" and p in BLOCK_NAMES
                        else "its outputs are stale, the twin keeps running")
                self.report("missing", f"{p} missing: no status for {now - t:.1f} s; {what}")

    def ask_for_windows(self, now: float, overdue: float = RESEND_AFTER) -> None:
        """No window for ``overdue``: ask the lagging blocks (in our status) to re-send (every
        ``overdue`` again, RESEND_PERIOD after a restart until a window came)."""
        gap = self.catching_up or any(self.held.values())    # a window known to be missing
        if gap:
            overdue = min(overdue, RESEND_PERIOD)
        if (now - self.t_progress < overdue and not gap) or now - self.t_request < overdue:
            return
        k = min(self.delivered.values())
        if k >= self.n_windows:
            return
        self.t_request = now
        self.requests += 1
        self.need = {topic: self.delivered[producer] + offset   # the lagging, and the gaps
                     for topic, _, producer, offset in self.watched_topics()
                     if self.delivered[producer] == k or self.held[producer]
                     or self.delivered[producer] < self.statuses.get(producer, {}).get(
                         "next_window", 0)}
        self.save()                     # a restarted coordinator never repeats a request number
        self.publish_status()

    @guarded
    def tick(self) -> None:
        now = self.wall_now()
        if self.state == "waiting":
            problems = self.start_problems()
            if problems:
                self.start_at = None
            elif self.start_at is None:        # the run starts at its phase (now, if none)
                self.start_at = now + self.phase_delay(now, self.window_of_blocks())
            if not problems and now >= self.start_at - SNAP:
                self.start()
            elif problems and self.start_timeout and now - self.t_wait > self.start_timeout:
                self.get_logger().error("participants did not come up: " + "; ".join(problems))
                self.exit_code = 3
                self.finished = True
            elif problems and now - self.t_log > LOG_PERIOD:
                self.t_log = now
                self.get_logger().info("waiting: " + "; ".join(problems))
        elif self.state == "running" and self.resuming:
            self.resume(now)
        elif self.state == "running" and self.catching_up:
            self.catching_up = not self.caught_up()
            self.ask_for_windows(now)
        elif self.state == "running":
            if self.mode == "realtime":
                if self.clock_ns >= self.end_ns:
                    self.t_end = self.t_end or now
                    if now - self.t_end > self.drain_timeout:
                        self.report("missing", "windows never delivered: " + ", ".join(
                            f"{b} from {self.delivered[b]}" for b in BLOCK_NAMES
                            if self.delivered[b] < self.n_windows), DiagnosticStatus.ERROR)
                        self.end_run(complete=False)
            elif now - self.t_progress > STALL_WARNING:
                self.t_progress = now
                k = min(self.delivered.values())
                waiting = [self.block_detail(b) for b in BLOCK_NAMES   # by their own status
                           if self.statuses.get(b, {}).get("next_window", k) <= k]
                self.report("stall", f"no progress for {STALL_WARNING:g} s: waiting for window "
                                     f"{k} of {', '.join(waiting)}")
            if self.state == "running":
                self.check_liveness(now)
                self.ask_for_windows(now)
            if self.state == "running" and now - self.t_log > LOG_PERIOD:
                self.t_log = now
                self.publish_diagnostics()
        elif self.state == "ending":
            sinks = self.not_done(p for p in self.participants if p not in BLOCK_NAMES)
            if not sinks or now - self.t_end > DONE_TIMEOUT:
                if sinks:
                    self.get_logger().warning(f"no 'done' from {', '.join(sinks)}")
                self.state = "done"
                self.t_end = now
                self.save()
                self.publish_status(force=True)
        elif self.state == "done" and not self.finished:
            pending = self.not_done(self.participants)
            if not pending or now - self.t_end > DONE_TIMEOUT:
                if pending:
                    self.get_logger().warning(f"no 'done' from {', '.join(pending)}")
                code = self.exit_code
                self.finish()
                self.exit_code = code


def main(argv=None) -> int:
    return run_node(ClockNode, "copd-twin-clock", argv)


if __name__ == "__main__":
    raise SystemExit(main())
