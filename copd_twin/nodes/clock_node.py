"""The coordinator node of a twin: :class:`copd_twin.nodes.coordinator.Coordinator` (the
handshake, window accounting, ``/clock``, deadlines, checkpoint and restart; what each mode
does is described there) wired to its ROS parameters, topics, timers and checkpoint file.

It subscribes to the loop topics it counts (lockstep: the process's output only) and to the
participants' status; it publishes ``/clock``, its status and diagnostics; with a
``checkpoint_dir`` it keeps the coordinator's :class:`~copd_twin.nodes.coordinator.Run` in
``<dir>/clock.json`` (:mod:`copd_twin.nodes.clock_checkpoint`) and a coordinator started
again goes on from it.
"""

from __future__ import annotations

import functools
import json
import math
import os

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterType
from rosgraph_msgs.msg import Clock

from ..model.config import ConfigError, load_scenario
from . import clock_checkpoint
from .coordinator import SNAP, Coordinator, Phase, Run, Settings, phase_delay  # noqa: F401
from .pacing import MODES, RATE_RANGE
from .parameters import declare, declare_double, declare_string
from .protocol import (BLOCK_NAMES, CLOCK_TOPIC, COORDINATOR, MISSING_AFTER, QOS_CLOCK, QOS_LOOP,
                       QOS_STATUS_READER, STATUS_TOPIC, TwinNode, cdr_window_index, guarded,
                       log_at, loop_topics, message_class, run_node, time_msg)

TICK_PERIOD = 0.05        # s (wall) between the coordinator's periodic transitions
RESTARTS_ENV = "COPD_TWIN_RESTARTS"   # set by the launcher: how often this node was restarted
LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR}


class ClockNode(TwinNode):
    def __init__(self, cli_args=None, restarts: int | None = None):
        super().__init__(COORDINATOR, use_sim_time=False, cli_args=cli_args)
        mode = declare_string(self, "mode", "lockstep",
                              "lockstep: next window as soon as all blocks delivered; "
                              "realtime: /clock paced to wall time x rate")
        if mode not in MODES:
            raise ConfigError(f"parameter mode: '{mode}' is not one of {', '.join(MODES)}")
        rate = declare_double(self, "rate", 1.0, "realtime: sim seconds per wall second",
                              RATE_RANGE)
        duration = declare_double(self, "duration", 0.0,
                                  "run length [s sim]; 0 = the scenario's duration",
                                  (0.0, math.inf))
        scenario_file = declare_string(self, "scenario_file", "",
                                       "scenario (for its duration when duration is 0)")
        self.period = declare_double(self, "clock_period", 0.01,
                                     "realtime: wall period of /clock [s]", (1e-3, 1.0))
        start_phase = declare_double(
            self, "start_phase", -1.0,
            "realtime: start the windows at this phase of the wall window (a fraction in "
            "[0, 1) of window / rate on the steady clock, shared by the host's processes); "
            "negative: at once", (-1.0, 0.999999))
        participants = tuple(declare(
            self, "participants", list(BLOCK_NAMES),
            "node names to wait for before starting (the blocks, recorder, viz ...)",
            ParameterType.PARAMETER_STRING_ARRAY))
        start_timeout = declare_double(self, "start_timeout", 0.0,
                                       "wall s to wait for the participants; 0 = forever",
                                       (0.0, math.inf))
        drain_timeout = declare_double(self, "drain_timeout", 30.0,
                                       "realtime: wall s to wait for late windows at the end",
                                       (0.0, math.inf))
        missing = [b for b in BLOCK_NAMES if b not in participants]
        if missing:
            raise ConfigError(f"parameter participants: must include {', '.join(missing)}")
        self.mode = mode
        settings = Settings(mode, rate, duration or load_scenario(scenario_file or None).duration,
                            start_phase, participants, start_timeout, drain_timeout,
                            MISSING_AFTER)

        self.clock_pub = self.data_publisher(Clock, CLOCK_TOPIC, QOS_CLOCK)
        watched = [t for t in loop_topics() if mode == "realtime" or t[3] == 1]
        self.window_subs = [
            self.create_subscription(message_class(name), topic,
                                     functools.partial(self.on_window, producer, offset),
                                     QOS_LOOP, raw=True)
            for topic, name, producer, offset in watched]
        self.create_subscription(KeyValue, STATUS_TOPIC, self.on_participant, QOS_STATUS_READER)
        restarts = (int(os.environ.get(RESTARTS_ENV, "0") or 0) if restarts is None
                    else restarts)
        self.core = Coordinator(settings, self, [(t[0], t[2], t[3]) for t in watched],
                                self.wall_now(), restarts)
        self.checkpoint_dir = declare_string(self, "checkpoint_dir", "",
                                             "directory of the coordinator's checkpoint "
                                             "('' = none)")
        restored = None
        if self.checkpoint_dir:
            os.makedirs(self.checkpoint_dir, exist_ok=True)
            restored = clock_checkpoint.load(self.checkpoint_dir)
        if restored is not None:
            where = clock_checkpoint.path(self.checkpoint_dir)
            try:
                self.core.restore(Run.from_json(restored), self.wall_now(), str(where))
            except ValueError as e:
                raise ConfigError(f"{where}: {e}") from None
        self.wall_timer(TICK_PERIOD, self.tick)
        if restored is None:
            self.get_logger().info(f"coordinator ({mode}) waiting for "
                                   f"{', '.join(participants)}")

    # TwinNode's state is the coordinator's phase, as its status names it
    @property
    def state(self) -> str:
        core = self.__dict__.get("core")
        return core.phase.status if core is not None else Phase.WAITING.value

    @state.setter
    def state(self, value: str) -> None:
        """TwinNode sets 'waiting' at its start and 'done' at its finish: both the phase's."""
        if value != self.state:
            raise RuntimeError(f"coordinator: state {value!r} set in phase {self.state!r}")

    # --- the Port of the coordinator ---------------------------------------------------------
    def publish_clock(self, ns: int) -> None:
        self.clock_pub.publish(Clock(clock=time_msg(ns)))

    def save(self, run: Run) -> None:
        """Write the run as it is now (before what it decides is published)."""
        if self.checkpoint_dir:
            clock_checkpoint.save(self.checkpoint_dir, run.to_json())

    def report(self, reason: str, detail: str, level="warn") -> None:
        super().report(reason, detail, LEVELS.get(level, level))

    def count(self, reason: str) -> None:
        self.counts[reason] += 1

    def log(self, level: str, text: str) -> None:
        log_at(self.get_logger(), level, text)

    def own_links(self) -> tuple:
        return self.readers(), self.matched()

    def unmatched(self, expected_readers: dict) -> bool:
        topic = self.clock_pub.topic_name
        return (self.clock_pub.get_subscription_count() < expected_readers.get(topic, 0)
                or any(sub.get_publisher_count() < 1 for sub in self.window_subs))

    def start_ticks(self, t_start: float) -> None:
        """The realtime ticks every ``clock_period``, in phase with ``t_start`` (with one tick
        per window, a tick at each window boundary; also after a restart)."""
        delay = (t_start - self.wall_now()) % self.period
        if delay <= SNAP or self.period - delay <= SNAP:
            self.wall_timer(self.period, self.realtime_tick)
            return

        def first():
            self.destroy_timer(once)
            self.wall_timer(self.period, self.realtime_tick)
            self.realtime_tick()
        once = self.wall_timer(delay, first)

    def stop(self, code: int, clean: bool) -> None:
        """End the node with exit ``code``: after the 'done' handshake, or (not ``clean``) at
        once (the participants never came)."""
        if clean:
            self.finish()
        self.exit_code = code
        self.finished = True

    # --- status --------------------------------------------------------------------------
    def status_extra(self) -> dict:
        return self.core.status_extra()

    def diagnostic_values(self) -> dict:
        return self.core.diagnostic_values(self.wall_now())

    # --- callbacks -----------------------------------------------------------------------
    @guarded
    def on_participant(self, msg: KeyValue) -> None:
        self.core.on_participant(msg.key, json.loads(msg.value), self.wall_now())

    @guarded
    def on_window(self, block: str, offset: int, raw: bytes) -> None:
        k = cdr_window_index(raw) - offset
        if k >= 0:                                       # else the process's initial output
            self.core.on_window(block, k, self.wall_now())

    @guarded
    def realtime_tick(self) -> None:
        self.core.realtime_tick(self.wall_now())

    @guarded
    def tick(self) -> None:
        self.core.tick(self.wall_now())


def main(argv=None) -> int:
    return run_node(ClockNode, "copd-twin-clock", argv)


if __name__ == "__main__":
    raise SystemExit(main())
