"""One generic rclpy adapter for any model block (sensor, controller, actuator, process).

It subscribes to the block's input signal, turns the message's float64[] fields into numpy
arrays, calls ``block.advance(k, state, u)`` and publishes the output signal plus the
monitoring series (``<block>/monitor``, copd_twin_msgs/SignalWindow; none if the block has no
monitors). It holds no physiology: the block does all of it, exactly as in
:class:`copd_twin.model.loop.ClosedLoop`.

Window discipline (:mod:`copd_twin.nodes.sequencing`, ROS-free): windows are advanced strictly
in index order, k = 0, 1, ...; the input of window k is held until the node may advance it. A
message that repeats a window (``duplicate``), skips ahead (``out_of_order``) or is unusable
(``wrong_n_samples``, ``wrong_length``, ``wrong_sample_period``, ``wrong_stamp``,
``non_finite``: :mod:`copd_twin.nodes.window_codec`) is rejected: counted per reason on
``diagnostics`` and dropped; the node keeps waiting for the right window. The window after
the end of the run (the process's output of the last window, blood gases of window
``windows``) is not advanced. A kernel that fails inside a window stops the node with one line
(``kernel_error``); the window's input and the checkpoint before it are kept, so its supervisor
restarts it from there, or the run ends with that line.

Restarts (see :mod:`copd_twin.nodes.checkpoint`): with a ``checkpoint_dir`` the node saves its
state after every window, right after publishing the window's output (before it, for a
window that depends on when an input arrived: :attr:`BlockNode.checkpoint_first`), and a node
started again (by the launcher's supervision) continues from that checkpoint. Nothing is lost
or duplicated:

- the restarted node re-publishes its last output (readers drop a window index they have),
  once its new writers matched the readers of the run's start (fewer windows asked for again);
- a node that waits for a window keeps asking for it in its status (``requests`` counter and
  ``need`` = {input topic: window index}; the recorder asks for a run [first, last] of the
  windows it lacks): at once and every ``RESEND_PERIOD`` after a
  restart, after ``RESEND_AFTER`` otherwise; the producer of that topic re-publishes the
  message if it has it (it keeps its last ``CACHE`` outputs), the coordinator re-publishes
  ``/clock``. The coordinator asks the same way for the windows it lacks.

A leading block (one with ``initial_output``: the process, whose output of window k is the
blood gases of window k + 1) publishes the initial output when the coordinator starts the run,
and advances window k only once ``/clock`` has reached t_k = k W.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np

from copd_twin_msgs.msg import SignalWindow
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock

from ..model.retune import RUNTIME, retune, validate
from ..model.config import ConfigError

from diagnostic_msgs.msg import KeyValue

from . import checkpoint
from .protocol import (CLOCK_TOPIC, QOS_CLOCK, QOS_LOOP, QOS_STATUS_READER, STATUS_TOPIC, TwinNode,
                     guarded, leads, message_class, monitor_topic, run_node, window_ns)
from .parameters import (declare_double, declare_model_parameters, declare_string,
                         param_groups)
from .sequencing import KernelError, Rejected, WindowSequence
from .window_codec import WindowCodec

RESEND_AFTER = 2.0        # s (wall) waiting for an input before asking for it again
RESEND_PERIOD = 0.5       # s (wall) between requests after a restart
MATCH_TIMEOUT = 10.0      # s (wall) a restarted node waits for its writers to match the readers
RESTART_STALL = 20.0      # s (wall) beyond that a restarted node that has not rejoined ends
RESTARTS_ENV = "COPD_TWIN_RESTARTS"   # set by the launcher: how often this node was restarted


def warm_up(block_cls, params, scenario) -> None:
    """Advance a throwaway copy of the block once, so that numba loads its compiled kernels
    (about 1-2 s per block, even from the disk cache) before the run instead of in window 0.
    The inputs are constant ones: only their types matter; the outputs are discarded."""
    scratch = block_cls(params, scenario)
    u = {name: np.ones(scratch.n) for name in scratch.input_names}
    try:
        with np.errstate(all="ignore"):
            scratch.advance(0, scratch.initial_state(), u)
    except Exception:  # noqa: BLE001 - the kernels are loaded even if the run fails
        pass


class BlockNode(TwinNode):
    """A model block as a ROS node; ``block_cls`` is one of copd_twin.model's blocks."""

    sink = False
    progress_keys = ("next_window",)

    def __init__(self, block_cls, cli_args=None, restarts: int | None = None):
        super().__init__(block_cls.name, cli_args=cli_args)
        self.params, self.scenario = declare_model_parameters(self, param_groups(block_cls))
        block = block_cls(self.params, self.scenario)
        warm_up(block_cls, self.params, self.scenario)
        self.n = block.n
        self.dt = block.dt
        self.window_ns = window_ns(self.n, self.dt)
        self.leading = leads(block_cls)
        self.seq = WindowSequence(block, block.initial_state(), self.window_ns, self.leading)
        self.codec = WindowCodec(block, self.window_ns)
        self.start_info = None           # the coordinator's status when it started the run
        self.requests = 0                # times we asked for our input (status 'requests')
        self.need = None                 # {topic: index} we ask for
        self.t_input = self.wall_now()   # last progress (input, clock or advance)
        self.t_request = -math.inf
        self.answered = {}               # peer -> its last 'requests' we answered
        self.restarts = (int(os.environ.get(RESTARTS_ENV, "0") or 0) if restarts is None
                         else restarts)
        self.checkpoint_dir = declare_string(self, "checkpoint_dir", "",
                                             "directory of the block's checkpoint ('' = none)")
        # a fleet restarts a whole container of nodes at once: their discovery takes longer
        self.match_timeout = declare_double(self, "match_timeout", MATCH_TIMEOUT,
                                            "wall s a restarted node waits for its writers to "
                                            "match the run's readers", (0.0, 600.0))
        self.restart_stall = declare_double(self, "restart_stall", RESTART_STALL,
                                            "wall s after match_timeout a restarted node may "
                                            "go without rejoining the run before it ends for a "
                                            "fresh start", (1.0, 3600.0))
        self.t_born = self.wall_now()
        self.t_resumed = None            # when a restarted node resumed the run
        self.restored = None
        if self.checkpoint_dir:
            os.makedirs(self.checkpoint_dir, exist_ok=True)
            self.restored = checkpoint.load(self.checkpoint_dir, block_cls.name)
        if self.restored is not None:
            cp = self.restored
            if cp.window_ns != self.window_ns:
                raise ValueError(f"{cp.path}: window {cp.window_ns} ns, this node uses "
                                 f"{self.window_ns} ns")
            self.state_arrays = self.checkpoint_state(cp)
            self.seq.k = cp.next_window
            changed = {k: v for k, v in cp.runtime.items() if v != self.runtime_value(k)}
            if changed:                 # runtime changes made before the restart (fit node)
                self.block = block_cls(validate(self.block.params, changed), self.scenario)
                self.params = self.block.params
        self.checkpointer = (checkpoint.Checkpointer(self.checkpoint_dir, block_cls.name,
                                                     getattr(block_cls, "ring_states", {}),
                                                     self.restored)
                             if self.checkpoint_dir else None)
        self.last_checkpoint = self.restored
        slots = int(declare_double(self, "outbox_windows", checkpoint.OUTBOX_WINDOWS,
                                   "last outputs kept on disk for re-sending after a restart "
                                   "(a reader's lag in windows; 0 = none)", (0.0, 1024.0)))
        self.outbox = (checkpoint.Outbox(self.checkpoint_dir, block_cls.name,
                                         self.block.output_names, self.n,
                                         len(self.block.monitors), slots)
                       if self.checkpoint_dir and slots else None)
        self.retune_pending = {}         # accepted runtime parameter changes, applied between windows
        self.add_on_set_parameters_callback(self.on_set_parameters)

        b = self.block
        self.in_type = message_class(b.input_signal.message)
        self.out_type = message_class(b.output_signal.message)
        self.out_pub = self.data_publisher(self.out_type, b.output_signal.topic)
        self.mon_pub = (self.data_publisher(SignalWindow, monitor_topic(b.name))
                        if b.monitors else None)
        self.create_subscription(self.in_type, b.input_signal.topic, self.on_input,
                                 QOS_LOOP)
        if self.leading:
            self.create_subscription(Clock, CLOCK_TOPIC, self.on_clock, QOS_CLOCK)
        self.follow_coordinator()
        self.create_subscription(KeyValue, STATUS_TOPIC, self.on_peer_status, QOS_STATUS_READER)
        self.wall_timer(self.poll_period, self.check_input)
        self.publish_status()
        if self.restored is not None:
            kept = self.refill_cache()
            self.get_logger().info(f"restored from {self.restored.path}: next window {self.k}"
                                   f" (restart {self.restarts})" +
                                   (f"; outputs {kept[0]}-{kept[-1]} kept for re-sending"
                                    if kept else ""))
        self.get_logger().info(
            f"{b.name} block ready: window {self.n} x {self.dt:g} s, "
            f"in '{self.resolve_topic_name(b.input_signal.topic)}', "
            f"out '{self.out_pub.topic_name}'" + (", gated on /clock" if self.leading else ""))

    # --- the sequence's parts, by their old names (subclasses and tests use them) -----------
    block = property(lambda self: self.seq.block,
                     lambda self, b: setattr(self.seq, "block", b))
    state_arrays = property(lambda self: self.seq.state,
                            lambda self, s: setattr(self.seq, "state", s))
    k = property(lambda self: self.seq.k)
    pending = property(lambda self: self.seq.pending)

    def checkpoint_state(self, cp) -> dict:
        """The state arrays of checkpoint ``cp``, with this block's dtypes and shapes."""
        return {k: cp.state[k].astype(np.asarray(v).dtype, copy=False).reshape(np.shape(v))
                for k, v in self.seq.state.items()}

    # --- protocol ------------------------------------------------------------------------
    def status_extra(self) -> dict:
        extra = {"block": self.block.name, "n": self.n, "dt": self.dt, "next_window": self.k,
                 "restarts": self.restarts}
        if self.requests:
            extra.update(requests=self.requests, need=self.need)
        return extra

    def diagnostic_values(self) -> dict:
        return {"next_window": self.k, "pending": self.pending is not None}

    def on_start(self, info: dict) -> None:
        if int(info.get("window_ns", self.window_ns)) != self.window_ns:
            self.report("config", f"window {self.window_ns} ns differs from the "
                                  f"coordinator's {info['window_ns']} ns")
        self.start_info = info
        self.t_restart = self.wall_now()
        self.resume_when_matched()

    def unmatched(self) -> dict:
        """{topic: (matched, expected)} of our outputs whose readers of the run's start are not
        all matched yet (a restarted node's new writers are discovered anew)."""
        expected = self.start_info.get("expected_readers", {})
        return {topic: (count, expected[topic]) for topic, count in self.matched().items()
                if count < expected.get(topic, 0)}

    def resume_when_matched(self) -> None:
        """Join the run: at once at its start; after a restart only once our writers matched
        every reader they had (a reader that had not matched it yet would have to ask for the
        re-published window again), or after
        ``MATCH_TIMEOUT`` with a warning (a reader that died is not waited for)."""
        if self.restored is not None and self.seq.n_windows is None:
            unmatched = self.unmatched()
            if unmatched and self.wall_now() - self.t_restart < self.match_timeout:
                return
            if unmatched:
                self.report("unmatched", "resuming with readers missing: " + ", ".join(
                    f"{t} {m}/{e}" for t, (m, e) in unmatched.items()))
        self.seq.start(self.start_info["windows"])
        self.t_input = self.t_resumed = self.wall_now()
        cp = self.restored
        if cp is not None:              # re-publish the last output (readers drop duplicates)
            self.send(cp.out_index, *self.encoded(cp.out_index, cp.next_window - 1, cp.output,
                                                  cp.monitors))
        elif self.leading and self.k == 0:
            initial = self.block.initial_output(self.state_arrays)
            self.send(0, self.codec.encode(self.out_type, 0, initial), None)
        self.try_advance()

    # --- re-sending ------------------------------------------------------------------------
    def encoded(self, index: int, k: int, outputs: dict, monitors) -> tuple:
        """(output message, monitor message or None) of window k saved on disk."""
        mon = (self.codec.encode_monitors(k, monitors)
               if self.mon_pub is not None and monitors is not None else None)
        return self.codec.encode(self.out_type, index, outputs), mon

    def refill_cache(self) -> list:
        """After a restart: the outputs before the checkpoint's, from the outbox, for a reader
        that asks for one (not re-published: the readers had them, or ask); their indices."""
        kept = [s for s in (self.outbox.load() if self.outbox else [])
                if s.index < self.restored.out_index]
        for sent in kept:
            self.seq.remember(sent.index, self.encoded(sent.index, sent.k, sent.outputs,
                                                       sent.monitors))
        return [sent.index for sent in kept]

    def send(self, index: int, msg, mon) -> None:
        self.seq.remember(index, (msg, mon))
        self.out_pub.publish(msg)
        if mon is not None:
            self.mon_pub.publish(mon)

    def waiting(self) -> bool:
        """Running and waiting for the input (or, leading, the clock) of window k."""
        return not self.finished and self.seq.waiting()

    @guarded
    def check_input(self) -> None:
        """Ask for the input of window k if it is overdue (at once after a restart)."""
        if self.start_info is not None and self.seq.n_windows is None:
            self.resume_when_matched()
        if self.stalled_after_restart():
            return
        if not self.waiting():
            return
        now = self.wall_now()
        overdue = RESEND_PERIOD if self.restarts else RESEND_AFTER
        if now - self.t_input < overdue or now - self.t_request < RESEND_PERIOD:
            return
        self.t_request = now
        self.requests += 1
        self.need = self.seq.need(self.block.input_signal.topic, CLOCK_TOPIC)
        self.publish_status()

    def stalled_after_restart(self) -> bool:
        """A restarted node that has not rejoined the run ends with exit status 1, so that its
        supervisor starts it afresh: without the coordinator's run status ``match_timeout`` +
        ``restart_stall`` after its start, or without the input of its next window as long
        after it resumed (time for an upstream block restarted too to rejoin). Its DDS
        participant is new after the restart and may not hear every peer
        (:mod:`copd_twin.nodes.dds`): seen twice under load in CI, a restarted sensor never
        took its next input and the twin stalled."""
        cp = self.restored
        if cp is None or self.finished or self.seq.k != cp.next_window:
            return False
        now, allowed = self.wall_now(), self.match_timeout + self.restart_stall
        if self.start_info is None:
            if now - self.t_born <= allowed:
                return False
            what = "the coordinator's run status"
        elif self.t_resumed is None or not self.waiting() or now - self.t_resumed <= allowed:
            return False
        else:
            what = f"the input of window {self.k} ({now - self.t_resumed:.0f} s after resuming)"
        self.fail("restart_stall", f"restarted {now - self.t_born:.0f} s ago and still without "
                                   f"{what}: ending, for a fresh start by the supervisor")
        return True

    @guarded
    def on_peer_status(self, msg: KeyValue) -> None:
        self.answer(msg.key, json.loads(msg.value))

    def answer(self, peer: str, info: dict) -> None:
        """Re-send the output a peer asks for (once per request), if we still have it."""
        requests = info.get("requests")
        if not requests or self.answered.get(peer) == requests or peer == self.get_name():
            return
        self.answered[peer] = requests
        index = (info.get("need") or {}).get(self.block.output_signal.topic)
        if index is None:
            return
        # a block asks for one window; the recorder for a run of them, [first, last]
        try:
            first, last = (index, index) if isinstance(index, int) else map(int, index)
        except (TypeError, ValueError):
            return
        for msg, mon in self.seq.cached_between(first, last):
            self.out_pub.publish(msg)
            if mon is not None:
                self.mon_pub.publish(mon)
            self.counts["resent"] += 1

    @guarded
    def _on_status(self, msg: KeyValue) -> None:
        super()._on_status(msg)
        self.answer(msg.key, json.loads(msg.value))

    # --- inputs --------------------------------------------------------------------------
    @guarded
    def on_clock(self, msg: Clock) -> None:
        if self.seq.clock(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec):
            self.t_input = self.wall_now()
        self.try_advance()

    @guarded
    def on_input(self, msg) -> None:
        k = int(msg.window.index)
        try:
            self.seq.receive(k, lambda: self.codec.decode(msg))
            self.t_input = self.wall_now()
        except Rejected as e:
            self.report(e.reason, f"rejected {self.block.input_signal.topic} window {k}: {e}")
            return
        self.try_advance()

    # --- runtime parameter updates (the fit node) -----------------------------------------
    def runtime_value(self, name: str) -> float:
        group, field_ = name.split(".", 1)
        return float(getattr(getattr(self.block.params, group), field_))

    def on_set_parameters(self, parameters) -> SetParametersResult:
        """Validate RUNTIME updates now; apply them before the next window, never mid-window."""
        changes = {p.name: p.value for p in parameters if p.name in RUNTIME}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            validate(self.block.params, {**self.retune_pending, **changes})
        except (ConfigError, TypeError, ValueError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        self.retune_pending.update({k: float(v) for k, v in changes.items()})
        return SetParametersResult(successful=True)

    def apply_retune(self) -> None:
        old = self.block.params
        self.block = retune(self.block, self.state_arrays, self.retune_pending)
        self.params = self.block.params
        text = ", ".join(f"{name} {getattr(getattr(old, g), f):g} -> {v:g}"
                         for name, v in self.retune_pending.items()
                         for g, f in [name.split(".", 1)])
        self.retune_pending = {}
        self.report("retuned", f"window {self.k}: {text}", level=DiagnosticStatus.OK)

    # --- advancing -----------------------------------------------------------------------
    def before_advance(self, k: int) -> None:
        """Hook of a subclass: set time-varying inputs of the block for window k."""

    def try_advance(self) -> None:
        """Advance window k if its input is here, the run started and (leading) the clock
        reached t_k."""
        if not self.seq.ready():
            return
        if self.retune_pending:
            self.apply_retune()
            if self.checkpointer and not self.checkpoint_first and self.last_checkpoint:
                # window k may be advanced again after a restart: with these parameters
                self.save_checkpoint(dataclasses.replace(self.last_checkpoint,
                                                         state=self.state_arrays,
                                                         runtime=self.runtime_values()))
        self.before_advance(self.k)
        restore = None
        if self.checkpoint_dir and self.k > 0:      # the state before window k is on disk
            def restore():
                cp = checkpoint.load(self.checkpoint_dir, self.block.name)
                if cp is None:
                    raise OSError(f"no checkpoint in {self.checkpoint_dir}")
                return self.checkpoint_state(cp)
        try:
            done = self.seq.advance(restore)
        except Rejected as e:
            self.report(e.reason, str(e))
            return
        except KernelError as e:
            self.fail("kernel_error", str(e))
            return
        self.t_input = self.wall_now()
        cp = checkpoint.Checkpoint(
            self.block.name, self.k, done.out_index, self.window_ns, self.state_arrays,
            done.outputs, done.monitors if self.mon_pub is not None else None,
            self.runtime_values()) if self.checkpointer else None
        if cp and self.checkpoint_first:
            self.save_checkpoint(cp)
        mon = (self.codec.encode_monitors(done.k, done.monitors, self.block)
               if self.mon_pub is not None else None)
        self.send(done.out_index, self.codec.encode(self.out_type, done.out_index, done.outputs),
                  mon)
        if self.outbox:
            self.outbox.save(checkpoint.Sent(done.out_index, done.k, done.outputs,
                                             done.monitors if self.mon_pub is not None
                                             else None))
        if cp and not self.checkpoint_first:
            self.save_checkpoint(cp)

    @property
    def checkpoint_first(self) -> bool:
        """Save the checkpoint of a window before publishing its output (else after)?

        After is the default: the checkpoint is then off the loop's critical path (the next
        block computes while this one writes). A node killed between the publish and the save
        restarts from the window before, advances this window again from the same state,
        input and parameters (its upstream and the coordinator re-send them) to the same
        output, which readers that have it drop as a duplicate. Only a block whose window
        depends on when an input arrived saves first (the process with driven settings: a
        setting acts from the next window not yet advanced)."""
        return False

    def runtime_values(self) -> dict:
        return {name: self.runtime_value(name) for name in RUNTIME}

    def save_checkpoint(self, cp) -> None:
        self.checkpointer.save(cp)
        self.last_checkpoint = cp

    def close(self) -> None:
        if self.checkpointer:
            self.checkpointer.close()
        if self.outbox:
            self.outbox.close()

    def fail(self, reason: str, text: str) -> None:
        """Stop this node with one line (exit status 1): what cannot be retried here."""
        self.report(reason, text, DiagnosticStatus.ERROR)
        self.get_logger().error(text)
        self.exit_code = 1
        self.finished = True


def main(block_cls, argv=None) -> int:
    return run_node(lambda: BlockNode(block_cls), f"copd-twin-{block_cls.name}", argv)
