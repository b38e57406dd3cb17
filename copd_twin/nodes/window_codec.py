"""The messages of one block's windows: a loop signal (copd_twin_msgs, one float64[] field per
signal array plus the WindowInfo header) to and from the block's arrays, and its monitors as a
SignalWindow. Decoding checks the header and the arrays against the block (sizes, sample
period, stamp, finite values) and raises :class:`~copd_twin.nodes.sequencing.Rejected`.
"""
from __future__ import annotations

import array
import math

import numpy as np

from copd_twin_msgs.msg import SignalWindow

from .protocol import time_msg
from .sequencing import Rejected


def to_array(a: np.ndarray) -> array.array:
    """A float64 numpy array as the array.array('d') rclpy stores float64[] in (one memcpy)."""
    return array.array("d", np.ascontiguousarray(a, dtype=np.float64).tobytes())


class WindowCodec:
    """Encode and decode the windows of ``block`` (n samples of dt s, windows of window_ns)."""

    def __init__(self, block, window_ns: int):
        self.block, self.window_ns = block, window_ns
        self.n, self.dt = block.n, block.dt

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

    def encode_monitors(self, k: int, monitors: np.ndarray, block=None) -> SignalWindow:
        """The monitors of window k (of ``block``, default the codec's: a retuned block has
        the same monitors)."""
        b = block or self.block
        msg = SignalWindow()
        self.window_info(msg.window, k)
        msg.block = b.name
        msg.names = list(b.monitor_names)
        msg.units = [m[1] for m in b.monitors]
        msg.data = to_array(monitors.reshape(-1))
        return msg
