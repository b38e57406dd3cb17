"""One generic rclpy adapter for any model block (sensor, controller, actuator, process).

It subscribes to the block's input signal, turns the message's float64[] fields into numpy
arrays, calls ``block.advance(k, state, u)`` and publishes the output signal plus the
monitoring series (``<block>/monitor``, copd_twin_msgs/SignalWindow; none if the block has no
monitors). It holds no physiology: the block does all of it, exactly as in
:class:`copd_twin.model.loop.ClosedLoop`.

Window discipline: windows are advanced strictly in index order, k = 0, 1, ...; the input of
window k is held until the node may advance it. A message that repeats a window (``duplicate``),
skips ahead (``out_of_order``) or is unusable (``wrong_n_samples``, ``wrong_length``,
``wrong_sample_period``, ``wrong_stamp``, ``non_finite``) is rejected: counted per reason on
``diagnostics`` and dropped; the node keeps waiting for the right window. The window after
the end of the run (the process's output of the last window, blood gases of window
``windows``) is not advanced.

A leading block (one with ``initial_output``: the process, whose output of window k is the
blood gases of window k + 1) publishes the initial output when the coordinator starts the run,
and advances window k only once ``/clock`` has reached t_k = k W.
"""

from __future__ import annotations

import array
import math

import numpy as np

from copd_twin_msgs.msg import SignalWindow
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock

from ..fit.retune import RUNTIME, retune, validate
from ..model.config import ConfigError

from .common import (CLOCK_TOPIC, QOS_CLOCK, QOS_LOOP, TwinNode, guarded, leads, message_class,
                     monitor_topic, run_node, time_msg, window_ns)
from .parameters import declare_model_parameters, param_groups


class Rejected(Exception):
    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


def to_array(a: np.ndarray) -> array.array:
    """A float64 numpy array as the array.array('d') rclpy stores float64[] in (one memcpy)."""
    return array.array("d", np.ascontiguousarray(a, dtype=np.float64).tobytes())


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

    def __init__(self, block_cls):
        super().__init__(block_cls.name)
        self.params, self.scenario = declare_model_parameters(self, param_groups(block_cls))
        self.block = block_cls(self.params, self.scenario)
        self.state_arrays = self.block.initial_state()
        warm_up(block_cls, self.params, self.scenario)
        self.n = self.block.n
        self.dt = self.block.dt
        self.window_ns = window_ns(self.n, self.dt)
        self.k = 0                       # next window to advance
        self.pending = None              # decoded input of window k, waiting to be advanced
        self.clock_ns = -1               # latest /clock (leading block only)
        self.leading = leads(block_cls)
        self.n_windows = None            # known once the coordinator started the run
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
        self.publish_status()
        self.get_logger().info(
            f"{b.name} block ready: window {self.n} x {self.dt:g} s, "
            f"in '{self.resolve_topic_name(b.input_signal.topic)}', "
            f"out '{self.out_pub.topic_name}'" + (", gated on /clock" if self.leading else ""))

    # --- protocol ------------------------------------------------------------------------
    def status_extra(self) -> dict:
        return {"block": self.block.name, "n": self.n, "dt": self.dt, "next_window": self.k}

    def diagnostic_values(self) -> dict:
        return {"next_window": self.k, "pending": self.pending is not None}

    def on_start(self, info: dict) -> None:
        self.n_windows = int(info["windows"])
        if int(info.get("window_ns", self.window_ns)) != self.window_ns:
            self.report("config", f"window {self.window_ns} ns differs from the "
                                  f"coordinator's {info['window_ns']} ns")
        if self.leading:
            initial = self.block.initial_output(self.state_arrays)
            self.out_pub.publish(self.encode(self.out_type, 0, initial))
        self.try_advance()

    # --- inputs --------------------------------------------------------------------------
    @guarded
    def on_clock(self, msg: Clock) -> None:
        self.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        self.try_advance()

    @guarded
    def on_input(self, msg) -> None:
        k = int(msg.window.index)
        try:
            if k < self.k or (k == self.k and self.pending is not None):
                raise Rejected("duplicate", f"window {k} already received (next is {self.k})")
            if k > self.k:
                raise Rejected("out_of_order", f"window {k} arrived, expected {self.k}")
            self.pending = self.decode(msg)
        except Rejected as e:
            self.report(e.reason, f"rejected {self.block.input_signal.topic} window {k}: {e}")
            return
        self.try_advance()

    def decode(self, msg) -> dict:
        """The input message as {field: float64 array of n}, or Rejected."""
        w = msg.window
        if w.n_samples != self.n:
            raise Rejected("wrong_n_samples", f"n_samples {w.n_samples}, expected {self.n}")
        if not math.isclose(w.sample_period, self.dt, rel_tol=1e-9):
            raise Rejected("wrong_sample_period",
                           f"sample_period {w.sample_period:g}, expected {self.dt:g}")
        stamp = w.stamp.sec * 1_000_000_000 + w.stamp.nanosec
        if stamp != w.index * self.window_ns:
            raise Rejected("wrong_stamp", f"stamp {stamp} ns, expected "
                                          f"{w.index * self.window_ns} ns")
        u = {}
        for name in self.block.input_names:
            a = np.frombuffer(getattr(msg, name), dtype=np.float64).copy()
            if a.size != self.n:
                raise Rejected("wrong_length", f"{name} has {a.size} samples, expected {self.n}")
            if not np.isfinite(a).all():
                raise Rejected("non_finite", f"{name} is not finite")
            u[name] = a
        return u

    # --- runtime parameter updates (the fit node) -----------------------------------------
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
    def try_advance(self) -> None:
        """Advance window k if its input is here, the run started and (leading) the clock
        reached t_k."""
        if self.pending is None or self.n_windows is None:
            return
        if self.k >= self.n_windows:
            self.pending = None          # the process's output of the last window: not used
            return
        if self.leading and self.clock_ns < self.k * self.window_ns:
            return
        k, u, self.pending = self.k, self.pending, None
        if self.retune_pending:
            self.apply_retune()
        try:
            y, monitors = self.block.advance(k, self.state_arrays, u)
        except ValueError as e:
            self.report("rejected_by_block", f"window {k}: {e}")
            return
        self.k = k + 1
        out_index = k + 1 if self.leading else k
        self.out_pub.publish(self.encode(self.out_type, out_index, y))
        if self.mon_pub is not None:
            self.mon_pub.publish(self.encode_monitors(k, monitors))

    def window_info(self, w, index: int) -> None:
        w.stamp = time_msg(index * self.window_ns)
        w.index = index
        w.sample_period = self.dt
        w.n_samples = self.n

    def encode(self, msg_type, index: int, y: dict):
        msg = msg_type()
        self.window_info(msg.window, index)
        for name, a in y.items():
            setattr(msg, name, to_array(a))
        return msg

    def encode_monitors(self, k: int, monitors: np.ndarray) -> SignalWindow:
        msg = SignalWindow()
        self.window_info(msg.window, k)
        msg.block = self.block.name
        msg.names = list(self.block.monitor_names)
        msg.units = [m[1] for m in self.block.monitors]
        msg.data = to_array(monitors.reshape(-1))
        return msg


def main(block_cls, argv=None) -> int:
    return run_node(lambda: BlockNode(block_cls), f"copd-twin-{block_cls.name}", argv)
