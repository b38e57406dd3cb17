"""The protocol every node of the distributed twin follows: topics, QoS, handshake, diagnostics.

Topics (relative names, so a twin lives in its namespace; ``/clock`` is remapped into it too)::

    blood_gases, sensed_gases, drive, actuation   loop signals, one message per block per window
    <block>/monitor                               copd_twin_msgs/SignalWindow, monitoring series
    twin_status                                   diagnostic_msgs/KeyValue, key = node name,
                                                  value = JSON status of a participant
    twin_control                                  the same, from the coordinator (its state
                                                  and the run: start, length, end)
    diagnostics                                   diagnostic_msgs/DiagnosticArray
    /clock                                        rosgraph_msgs/Clock from the coordinator

QoS. Loop and monitor topics: reliable, KEEP_ALL, volatile: nothing is overwritten or dropped
(a window is published once and must arrive; with one message per block per window the queues
stay tiny). ``twin_status`` / ``twin_control``: reliable, transient_local, depth 1 per writer:
a node that starts late still sees the last status of every other node. ``/clock``: reliable,
KEEP_LAST(100) (rclpy's TimeSource subscribes best effort, which matches; the recorder
subscribes reliable KEEP_ALL).

Liveness. Every participant re-publishes its status at least every ``HEARTBEAT_PERIOD`` wall
seconds (a heartbeat): the coordinator reports a participant it has not heard of for
``MISSING_AFTER`` (crashed, stopped, hung) on ``diagnostics`` (WARN, reason ``missing``) and
again when it is back (``returned``).

Handshake. Every participant publishes its status whenever it changes: its state
(``waiting`` -> ``done``), the number of readers it has per topic (``readers``) and, for each
data topic it writes, how many readers its writer has *matched* (``matched``, from the writer
side, which is the side that decides whether a reliable sample reaches a reader). The
coordinator starts only when every expected participant is up and every writer has matched all
the readers the participants announced; it then publishes ``/clock`` = 0 and its own status
``running`` (with the run length) on ``twin_control``. Only then does the leading block (the
process) publish window 0, so nothing is lost to discovery races.

End, in two phases so that no writer goes away while a reader still misses its samples: when
every block delivered the last window, the coordinator publishes the final clock and
``ending``; the sinks (recorder, viz: participants that are not blocks) take in what is still
in flight, report ``done`` and exit; then the coordinator publishes ``done``, the blocks report
``done`` and exit, and the coordinator exits last. Every node then exits with status 0.

Exit status of a node: 0 = took part in a complete run, 2 = invalid configuration (one-line
message), 1 = internal error, 128 + N = stopped by signal N before the end of the run.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import struct
import sys
import traceback
from collections import Counter

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..streams.msgtypes import MSG_PACKAGE
from ..model.signals import LOOP, MONITOR_TOPIC
from . import process_exit
from .coordinator import BLOCKS, COORDINATOR

STATUS_TOPIC = "twin_status"       # participants -> coordinator
CONTROL_TOPIC = "twin_control"     # coordinator -> participants
DIAGNOSTICS_TOPIC = "diagnostics"
CLOCK_TOPIC = "/clock"             # absolute, as rclpy's TimeSource; remap it per twin
BLOCK_NAMES = BLOCKS                # in the order a window runs them (model.signals.LOOP)

QOS_LOOP = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
QOS_STATUS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
QOS_STATUS_READER = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
QOS_CLOCK = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
QOS_CLOCK_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
QOS_DIAGNOSTICS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)

WALL_PERIOD = 0.1                  # s (wall), status / match polling
HEARTBEAT_PERIOD = 0.5             # s (wall), status re-published at least this often
MISSING_AFTER = 2.0                # s (wall) without a status: the participant is missing
DIAGNOSTICS_PERIOD = 1.0           # s (wall), periodic diagnostics
STATUS_ACK_TIMEOUT = 1.0           # s (wall), waiting for the coordinator to take our 'done'
SPIN_TIMEOUT = 0.1                 # s (wall), executor wake-up (signals are seen between spins)


# --- topics and types -----------------------------------------------------------------------
def message_class(name: str):
    """The copd_twin_msgs message class called ``name`` (e.g. 'BloodGases')."""
    import importlib
    return getattr(importlib.import_module(f"{MSG_PACKAGE}.msg"), name)


def monitor_topic(block: str) -> str:
    return f"{block}/{MONITOR_TOPIC}"


def block_classes() -> dict:
    """The model blocks by name, in loop order (sensor, controller, actuator, process)."""
    from ..model.actuator import Actuator
    from ..model.controller import Controller
    from ..model.process import Process
    from ..model.sensor import Sensor
    return {cls.name: cls for cls in (Sensor, Controller, Actuator, Process)}


def leads(block_cls) -> bool:
    """A leading block's output of window k belongs to window k + 1 (the process)."""
    return hasattr(block_cls, "initial_output")


def loop_topics() -> list:
    """(relative topic, message name, producer, index offset) of the four loop signals.

    ``index offset`` maps a message's window index to the producer's window: the process's
    output of window k is the blood gases of window k + 1.
    """
    classes = block_classes()
    return [(s.topic, s.message, s.producer, 1 if leads(classes[s.producer]) else 0)
            for s in LOOP]


def window_topics() -> list:
    """As :func:`loop_topics`, for every windowed topic: loop signals and monitors."""
    return loop_topics() + [(monitor_topic(name), "SignalWindow", name, 0)
                            for name, cls in block_classes().items() if cls.monitors]


# --- raw CDR access (the recorder and coordinator do not deserialize whole windows) ---------
def _endian(raw) -> str:
    return "<" if raw[1] & 1 else ">"       # encapsulation CDR_LE = 0x0001, CDR_BE = 0x0000


def cdr_window_index(raw) -> int:
    """``window.index`` of a serialized loop / monitor message (all start with WindowInfo:
    int32 sec, uint32 nanosec, uint64 index at body offset 8 after the 4-byte header)."""
    return struct.unpack_from(_endian(raw) + "Q", raw, 12)[0]


def cdr_clock_ns(raw) -> int:
    """Time in ns of a serialized rosgraph_msgs/Clock."""
    sec, nsec = struct.unpack_from(_endian(raw) + "iI", raw, 4)
    return sec * 1_000_000_000 + nsec


def time_msg(ns: int):
    from builtin_interfaces.msg import Time
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def window_ns(n: int, dt: float) -> int:
    """Length of one window in integer nanoseconds (window k starts at k * window_ns)."""
    return int(round(n * dt * 1e9))


# --- the common node ------------------------------------------------------------------------
def guarded(fn):
    """Callbacks never crash the node: an exception becomes an 'error' diagnostic. A node that
    finished handles nothing more (alone in its process it is no longer spun; in a container
    it waits there to be removed)."""
    @functools.wraps(fn)
    def wrapper(self, *args, **kwargs):
        if self.finished:
            return None
        try:
            return fn(self, *args, **kwargs)
        except Exception as e:  # noqa: BLE001 - reported, the node keeps running
            self.report("error", f"{fn.__name__}: {type(e).__name__}: {e}",
                        DiagnosticStatus.ERROR)
            self.get_logger().debug(traceback.format_exc())
    return wrapper


def log_at(logger, level: str, text: str) -> None:
    """Log ``text`` at ``level`` ('info', 'warning' or 'error') from one call site per severity:
    rclpy keys a logger's context by its caller's line and raises ValueError when one line
    logs at two severities."""
    if level == "error":
        logger.error(text)
    elif level == "warning":
        logger.warning(text)
    else:
        logger.info(text)


class TwinNode(Node):
    """A participant of a twin: status handshake, diagnostics, wall timers, clean finish."""

    sink = True    # only reads the loop (recorder, viz): finishes at 'ending', before blocks

    def __init__(self, name: str, *, use_sim_time: bool = True, cli_args=None):
        # cli_args: this node's own ROS arguments (namespace, remaps, params files) when several
        # nodes share a process (copd_twin.nodes.container); None: the process's arguments
        super().__init__(name, cli_args=cli_args, use_global_arguments=cli_args is None,
                         parameter_overrides=[
                             Parameter("use_sim_time", Parameter.Type.BOOL, use_sim_time)])
        self.finished = False          # True once the node took part in a complete run
        self.exit_code = 0
        self.state = "waiting"
        self.run_info = None           # the coordinator's 'running' status
        self.counts = Counter()        # diagnostic counters, by reason
        self._level = DiagnosticStatus.OK
        self._message = "ok"
        self._last_status = None
        self._t_status = -1e9
        self._data_pubs = []
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._status_pub = self.create_publisher(
            KeyValue, CONTROL_TOPIC if name == COORDINATOR else STATUS_TOPIC, QOS_STATUS)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                               QOS_DIAGNOSTICS)
        from .parameters import declare_double
        # a fleet polls less often: its containers serve hundreds of nodes (copd_twin.fleet)
        self.poll_period = declare_double(self, "poll_period", WALL_PERIOD,
                                          "wall s between status polls (and, in a block, input "
                                          "checks)", (0.01, HEARTBEAT_PERIOD))
        self.wall_timer(self.poll_period, self._poll)
        self.wall_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics)

    # helpers for subclasses
    def wall_timer(self, period: float, callback):
        return self.create_timer(period, callback, clock=self._wall)

    def wall_now(self) -> float:
        return self._wall.now().nanoseconds * 1e-9

    def data_publisher(self, msg_type, topic: str, qos=QOS_LOOP):
        """A publisher whose matched readers are part of the start-up handshake."""
        pub = self.create_publisher(msg_type, topic, qos)
        self._data_pubs.append(pub)
        return pub

    def follow_coordinator(self):
        self.create_subscription(KeyValue, CONTROL_TOPIC, self._on_status, QOS_STATUS_READER)

    # status handshake
    def readers(self) -> dict:
        skip = (self.resolve_topic_name(STATUS_TOPIC), self.resolve_topic_name(CONTROL_TOPIC),
                "/parameter_events")
        return dict(Counter(s.topic_name for s in self.subscriptions if s.topic_name not in skip))

    def matched(self) -> dict:
        return {p.topic_name: p.get_subscription_count() for p in self._data_pubs}

    def status_extra(self) -> dict:
        return {}

    # status fields that change with progress only (every window): sent with the heartbeat,
    # not as a change (a status goes to every node; one per window per node cost as much DDS
    # traffic and JSON as the windows themselves)
    progress_keys = ()

    def publish_status(self, force: bool = False) -> None:
        status = {"state": self.state, "readers": self.readers(), "matched": self.matched(),
                  **self.status_extra()}
        change = json.dumps({k: v for k, v in status.items() if k not in self.progress_keys},
                            sort_keys=True)
        now = self.wall_now()
        if force or change != self._last_status or now - self._t_status >= HEARTBEAT_PERIOD:
            self._last_status = change
            self._t_status = now
            self._status_pub.publish(KeyValue(key=self.get_name(),
                                              value=json.dumps(status, sort_keys=True)))

    def _poll(self):
        if not self.finished:
            self.publish_status()

    @guarded
    def _on_status(self, msg: KeyValue):
        info = json.loads(msg.value)
        if info.get("state") == "running" and self.run_info is None:
            self.run_info = info
            self.state = "running"
            self.on_start(info)
            self.publish_diagnostics()
        elif info.get("state") == "ending" and not self.finished:
            self.on_ending(info)
        elif info.get("state") == "done" and not self.finished:
            self.on_done(info)

    def on_start(self, info: dict) -> None:
        """The coordinator started the run (``info``: its status, with ``windows``)."""

    def on_ending(self, info: dict) -> None:
        """The run is complete: sinks (recorder, viz) end now (``on_done``), blocks wait."""
        if self.sink:
            self.on_done(info)

    def on_done(self, info: dict) -> None:
        self.finish()

    def finish(self) -> None:
        """Report 'done' and stop spinning.

        The data writers do not wait for acknowledgements: by now every reader of our data has
        it (the consumers used it, the coordinator counted it, the sinks reported done), and
        waiting for Fast DDS acks of samples long delivered can take its 3 s heartbeat period.
        Only the final status waits (a few ms), else it may be lost with the writer.
        """
        self.state = "done"
        self.publish_diagnostics()
        self.publish_status(force=True)
        self._status_pub.wait_for_all_acked(Duration(seconds=STATUS_ACK_TIMEOUT))
        self.finished = True

    def close(self) -> None:
        """Release resources; called once when the node stops (also on a signal)."""

    # diagnostics
    def report(self, reason: str, detail: str, level=DiagnosticStatus.WARN) -> None:
        """Count an event by reason, log it (the first few and then every 100th) and publish."""
        self.counts[reason] += 1
        self._level = max(self._level, level)
        self._message = detail
        n = self.counts[reason]
        if n <= 5 or n % 100 == 0:      # one call site per severity (rclpy insists)
            if level >= DiagnosticStatus.ERROR:
                self.get_logger().error(f"{detail} [{reason} #{n}]")
            else:
                self.get_logger().warning(f"{detail} [{reason} #{n}]")
        self.publish_diagnostics()

    def diagnostic_values(self) -> dict:
        return {}

    def publish_diagnostics(self) -> None:
        values = {**{f"count.{k}": v for k, v in sorted(self.counts.items())},
                  "state": self.state, **self.diagnostic_values()}
        status = DiagnosticStatus(
            level=self._level, name=self.get_fully_qualified_name(), message=self._message,
            hardware_id=f"copd_twin{self.get_namespace().rstrip('/')}",
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)


# --- running a node -------------------------------------------------------------------------
def make_executor():
    """rclpy's EventsExecutor (less overhead per message, ../shared/ROS_ON_PIP.md) unless
    COPD_TWIN_EXECUTOR=single."""
    if os.environ.get("COPD_TWIN_EXECUTOR", "events") == "events":
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


def init_beside_twin(namespace: str) -> list:
    """``rclpy.init`` for a tool that runs beside the twin in ``namespace`` (replay, SDC): the
    twin's clock remapped (``/NS/clock``), SIGINT/SIGTERM recorded in the returned list (read
    between spins) instead of raising."""
    ns = namespace.strip("/")
    ros_args = ["--ros-args", "-r", f"/clock:=/{ns}/clock"] if ns else []
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda s, f: stop.append(s))
    rclpy.init(args=[sys.argv[0], *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    return stop


def end_node(node, code: int) -> None:
    """The end of a node's process: ``node.close()`` if it has one (its recordings and
    checkpoints: nothing left to lose after it), then the teardown deadline for the run's exit
    status ``code`` (the DDS teardown may hang, see :mod:`.process_exit`), the node destroyed
    and rclpy shut down. ``node`` None (its construction failed): rclpy only."""
    if node is not None:
        try:
            if hasattr(node, "close"):
                node.close()
        finally:
            process_exit.arm(code)
            node.destroy_node()
    rclpy.try_shutdown()


def run_node(factory, prog: str, argv=None) -> int:
    """Build the node with ``factory()`` and spin it until it finishes or gets a signal.

    Configuration errors (``ValueError``, ``OSError``) print one line and return 2. Spinning
    uses ``spin_once`` in a loop (``EventsExecutor.spin()`` of these wheels does not dispatch),
    which also lets the Python signal handlers run between spins.
    """
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    argv = sys.argv if argv is None else argv
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = factory()
        except (ValueError, OSError) as e:
            print(f"{prog}: error: {e}", file=sys.stderr, flush=True)
            return 2
        executor = make_executor()
        executor.add_node(node)
        while not node.finished and not stop and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        if stop and not node.finished:
            node.get_logger().info(f"stopped by signal {stop[0]}")
            return 128 + stop[0]
        return node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 128 + signal.SIGINT
    except Exception:  # noqa: BLE001 - a bug: show it, but exit cleanly
        traceback.print_exc()
        return 1
    finally:
        end_node(node, 1 if node is None or not node.finished else node.exit_code)
