"""Record every topic of a twin, as raw serialized messages, into a rosbag2 MCAP file.

Topics: the loop signals, every ``<block>/monitor``, ``/clock``, ``diagnostics``,
``twin_status`` and ``twin_control`` of the twin's namespace. Subscriptions are raw
(``raw=True``): the CDR bytes go to the bag unchanged. The bag is written with ``rosbags``
(rosbag2 version 9, storage mcap) and carries the message definitions of copd_twin_msgs
(registered from their .msg text), so ``rosbags.highlevel.AnyReader`` reads it back with no
other files.

File layout: while recording, the bag is the rosbag2 directory ``<path>.part/``; its chunks
are flushed to disk every ``flush_period`` seconds (a crash leaves a partial MCAP there that
``mcap recover`` can repair). On a clean stop (end of run or a signal) the single MCAP file
is moved to ``<path>`` (it embeds the rosbag2 metadata) and the directory removed.

Message timestamps are the recorder's sim time (``/clock``) at reception.

Windows are idempotent by index: a window message whose index this recorder already wrote for
that topic (re-sent after a block restart), or a ``/clock`` value not above the last one, is
not written again (counted ``duplicate``). A window that did not arrive while a later one did
(a block restarted in a container whose new writer the recorder matched late) is asked for
as a block asks for its input (so are the first windows of a topic missed by a recorder that
saw the run start, ``/clock`` 0): ``requests`` and ``need`` = {producer's output topic:
[first, last]} (the run of windows missing) in the recorder's status, at once and every
``RESEND_PERIOD``; the producer re-sends what it has of it from its cache and it is written
late (bag timestamps stay monotonic). While the run ends, the last windows still missing
after ``DRAIN_ASK_AFTER`` are asked for the same way. A window asked for ``GIVE_UP`` times in
vain is reported (``gap``) and skipped.

What a crash loses: a kill -9 of the recorder leaves ``<path>.part/`` with every chunk flushed
so far (at most ``flush_period`` = 1 s of wall time is lost, plus the MCAP summary, which
``mcap recover`` or any chunk-by-chunk reader does without); see docs/reliability.md.
"""

from __future__ import annotations

import functools
import shutil
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, KeyValue
from rosgraph_msgs.msg import Clock

from ..model.config import ConfigError
from .stream_codec import QOS_ALERTS, QOS_MEASURED_READER
from ..streams.topics import ALERTS_TOPIC, stream_topics
from .protocol import (CLOCK_TOPIC, CONTROL_TOPIC, DIAGNOSTICS_TOPIC, QOS_CLOCK_ALL,
                     QOS_DIAGNOSTICS, QOS_LOOP, QOS_STATUS_READER, STATUS_TOPIC, TwinNode,
                     cdr_clock_ns, cdr_window_index, guarded, loop_topics, message_class,
                     run_node, window_topics)
from ..streams.msgtypes import ros_type_name, typestore
from .parameters import declare_double, declare_string
from .sequencing import IndexTrack

DRAIN_TIMEOUT = 5.0       # s (wall) after 'done' to wait for the last windows in flight
RESEND_PERIOD = 0.5       # s (wall) between requests for a missing window
GIVE_UP = 20              # requests for one window before it is reported and skipped
DRAIN_ASK_AFTER = 1.0     # s (wall) after 'ending' before the last windows are asked for


class McapBag:
    """A rosbag2 MCAP bag written with rosbags, ending as the single file ``path``."""

    def __init__(self, path: str):
        from rosbags.rosbag2 import StoragePlugin, Writer
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        for p in (self.path, self.part):
            if p.exists():
                raise ConfigError(f"{p} exists already, not overwriting")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.typestore = typestore()
        self.writer = Writer(self.part, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.closed = False

    def add(self, topic: str, msgtype: str):
        return self.writer.add_connection(topic, msgtype, typestore=self.typestore)

    def write(self, conn, timestamp: int, raw: bytes) -> None:
        self.writer.write(conn, timestamp, raw)

    def flush(self) -> None:
        """Write the pending chunk to disk (rosbags keeps up to 1 MiB in memory otherwise)."""
        storage = getattr(self.writer, "storage", None)
        chunk = getattr(storage, "chunk", None)
        if chunk is not None and chunk.bio.tell() and hasattr(storage, "close_chunk"):
            storage.close_chunk()
            storage.bio.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.writer.close()
        mcaps = list(self.part.glob("*.mcap"))
        if len(mcaps) == 1:
            mcaps[0].rename(self.path)
            shutil.rmtree(self.part)


class _Window(IndexTrack):
    """A recorded window topic: what arrived, and whom to ask for what did not: the producer's
    output topic ``out_topic``, whose message index is this topic's index + ``shift``.
    ``offset`` maps the index to the producer's window (the last index is windows - 1 +
    offset)."""

    def __init__(self, out_topic: str, shift: int, offset: int):
        super().__init__()
        self.out_topic, self.shift, self.offset = out_topic, shift, offset


class RecorderNode(TwinNode):
    def __init__(self, cli_args=None):
        super().__init__("recorder", cli_args=cli_args)
        path = declare_string(self, "path", "", "output file (.mcap)")
        self.flush_period = declare_double(self, "flush_period", 1.0,
                                           "wall s between flushes to disk", (0.05, 60.0))
        if not path:
            raise ConfigError("parameter path: an output file is required")
        self.bag = McapBag(path)
        self.tracks = {}              # resolved window topic -> _Window
        self.requests = 0             # times we asked for missing windows (status 'requests')
        self.need = None              # {producer's output topic: [first, last]} we ask for
        self.last_clock = -1
        self.last_ts = 0
        self.written = 0
        self.drain = None             # (wall time, coordinator status) after 'done'
        self.clock_topic = None
        output = {producer: (topic, offset) for topic, _, producer, offset in loop_topics()}
        for topic, name, producer, offset in window_topics():
            # a monitor window k comes with its block's output message of index k + offset
            out_topic, out_offset = output[producer]
            self._record(message_class(name), topic, ros_type_name(name), QOS_LOOP,
                         _Window(out_topic, out_offset - offset, offset))
        self._record(Clock, CLOCK_TOPIC, "rosgraph_msgs/msg/Clock", QOS_CLOCK_ALL)
        self._record(DiagnosticArray, DIAGNOSTICS_TOPIC,
                     "diagnostic_msgs/msg/DiagnosticArray", QOS_DIAGNOSTICS)
        for topic in (STATUS_TOPIC, CONTROL_TOPIC):
            self._record(KeyValue, topic, "diagnostic_msgs/msg/KeyValue", QOS_STATUS_READER)
        # the patient's measurement streams, the observer's residuals, alerts and drive inputs:
        # recorded beside the twin so that a monitoring session replays exactly
        for topic, name in stream_topics():
            self._record(message_class(name), topic, ros_type_name(name),
                         QOS_ALERTS if topic == ALERTS_TOPIC else QOS_MEASURED_READER)
        self.follow_coordinator()
        self.wall_timer(self.flush_period, self.bag.flush)
        self.wall_timer(0.05, self.check_drain)
        self.wall_timer(RESEND_PERIOD, self.ask_for_missing)
        self.publish_status()
        self.get_logger().info(f"recording {len(self.bag.writer.connections)} topics "
                               f"to {self.bag.path}")

    def _record(self, msg_type, topic: str, type_name: str, qos, window=None) -> None:
        name = self.resolve_topic_name(topic)          # namespaced and remapped
        conn = self.bag.add(name, type_name)
        self.create_subscription(msg_type, topic, functools.partial(self.on_raw, conn, name),
                                 qos, raw=True)
        if window is not None:
            self.tracks[name] = window
        elif msg_type is Clock:
            self.clock_topic = name

    @guarded
    def on_raw(self, conn, topic: str, raw: bytes) -> None:
        if topic in self.tracks:
            w = self.tracks[topic]
            if not w.add(cdr_window_index(raw)):
                self.counts["duplicate"] += 1
                return
            if w.gap() is not None and not w.asked:
                self.ask_for_missing()       # at once: the producer keeps only its last outputs
        elif topic == self.clock_topic:
            ns = cdr_clock_ns(raw)
            if ns <= self.last_clock:
                self.counts["duplicate"] += 1
                return
            self.check_clock_gap(ns)
            if ns == 0 and self.last_clock < 0:
                # the run's start (/clock is volatile: a late joiner never gets 0): every
                # window from 0 was sent after it, so one missed before the first that came
                # (a writer matched late) is asked for like any gap
                for w in self.tracks.values():
                    w.expect_from(0)
            self.last_clock = ns
        ts = max(self.get_clock().now().nanoseconds, self.last_ts)
        self.last_ts = ts
        self.bag.write(conn, ts, raw)
        self.written += 1

    def check_clock_gap(self, ns: int) -> None:
        """In lockstep every window's /clock comes once; values skipped were lost with their
        writer (a coordinator killed -9 before this recorder had them: /clock is volatile and
        a restarted coordinator re-publishes only the clock it reached, since an older one
        would set every node's sim time back). Reported as a ``gap``, not written."""
        info = self.run_info or {}
        w = int(info.get("window_ns") or 0)
        if info.get("mode") != "lockstep" or w <= 0 or self.last_clock < 0 \
                or ns - self.last_clock <= w:
            return
        self.report("gap", f"/clock {(self.last_clock + w) * 1e-9:g}-{(ns - w) * 1e-9:g} s "
                           f"never arrived (lost with their writer); recorded without them")

    def diagnostic_values(self) -> dict:
        return {"messages": self.written, "path": str(self.bag.path)}

    def status_extra(self) -> dict:
        return {"requests": self.requests, "need": self.need} if self.requests else {}

    @guarded
    def ask_for_missing(self) -> None:
        """Ask the producers for the windows we lack: gaps, and while the run ends the last
        windows not yet in."""
        if self.finished:
            return
        # the last windows are normally in flight when the run ends: asked for only after
        # DRAIN_ASK_AFTER (a re-sent window is a duplicate to every other reader)
        draining = (self.drain is not None and "windows" in self.drain[1]
                    and self.wall_now() - self.drain[0] >= DRAIN_ASK_AFTER)
        last = int(self.drain[1]["windows"]) - 1 if draining else None
        need = {}
        for topic, w in self.tracks.items():
            gap = w.asking(GIVE_UP, None if last is None else last + w.offset)
            for lost in w.given_up:
                self.report("gap", f"{topic} window {lost} never arrived (asked {GIVE_UP} "
                                   f"times); recorded without it")
            w.given_up.clear()
            if gap is not None:         # in the producer's output indices; merged per topic
                first, last_ = gap[0] + w.shift, gap[1] + w.shift
                if w.out_topic in need:
                    first = min(first, need[w.out_topic][0])
                    last_ = max(last_, need[w.out_topic][1])
                need[w.out_topic] = [first, last_]
        if need:
            self.requests += 1
            self.need = need
            self.publish_status()

    def on_ending(self, info: dict) -> None:
        """Keep recording until the last window of every topic and the final clock are in."""
        self.drain = self.drain or (self.wall_now(), info)

    on_done = on_ending

    def missing(self, info: dict) -> list:
        last = int(info["windows"]) - 1
        out = [t for t, w in self.tracks.items() if not w.has_through(last + w.offset)]
        if self.last_clock < int(info["end_ns"]):
            out.append(self.clock_topic)
        return out

    @guarded
    def check_drain(self) -> None:
        if self.drain is None or self.finished:
            return
        t0, info = self.drain
        missing = self.missing(info) if "windows" in info else []
        if missing and self.wall_now() - t0 < DRAIN_TIMEOUT:
            return
        if missing:
            self.report("incomplete", f"bag lacks the last window of {', '.join(missing)}")
        self.close()
        self.get_logger().info(f"wrote {self.written} messages to {self.bag.path}")
        self.finish()

    def close(self) -> None:
        self.bag.close()


def main(argv=None) -> int:
    return run_node(RecorderNode, "copd-twin-recorder", argv)


if __name__ == "__main__":
    raise SystemExit(main())
