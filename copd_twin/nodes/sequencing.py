"""The window discipline of a block node, ROS-free (unit-tested without DDS): which window comes
next, which input is held for it, when it may be advanced, what to re-send, and what a failing
kernel leaves behind. :class:`copd_twin.nodes.block_node.BlockNode` only wires it to topics.

- Windows are advanced strictly in index order, k = 0, 1, ...; the input of window k is held
  (``pending``) until the run has started and, for a leading block (the process, whose output of
  window k is the blood gases of window k + 1), ``/clock`` has reached t_k = k W.
- An input that repeats a window is ``duplicate``, one that skips ahead ``out_of_order``: both
  :class:`Rejected`, the held input is kept. The input of the window after the end of the run
  (the process's output of the last window) is dropped, never advanced.
- The last ``CACHE`` outputs are kept for re-sending to a peer that asks for one.
- A block that refuses its input (``ValueError``: its input checks, made before anything
  changes) rejects that window (``rejected_by_block``). Any other exception inside the kernel
  leaves the sequence as it was before the window: the input stays held, the state is restored
  (from the checkpoint, where the node keeps one) and :class:`KernelError` says so in one line;
  the node then stops (its supervisor restarts it from the checkpoint, or the run ends).
"""
from __future__ import annotations

import dataclasses

import numpy as np

CACHE = 8                 # output messages kept for re-sending


class Rejected(Exception):
    """An input window that cannot be used; ``reason`` is its diagnostics counter."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


class KernelError(RuntimeError):
    """The block's kernel raised inside a window (the window was not advanced)."""


@dataclasses.dataclass
class Advanced:
    """One advanced window: its index k, the index of its output message (k + 1 for a leading
    block), the loop outputs and the monitors (n_monitors x n)."""
    k: int
    out_index: int
    outputs: dict
    monitors: np.ndarray


class WindowSequence:
    """The windows of one block, in order. ``block`` is a copd_twin.model block, ``state`` its
    state arrays (advanced in place), ``k`` the next window (a restored checkpoint's)."""

    def __init__(self, block, state: dict, window_ns: int, leading: bool, k: int = 0):
        self.block, self.state = block, state
        self.window_ns, self.leading = window_ns, leading
        self.k = k                    # next window to advance
        self.pending = None           # decoded input of window k, waiting to be advanced
        self.clock_ns = -1            # latest /clock (a leading block only waits on it)
        self.n_windows = None         # known once the run started
        self.cache = {}               # output index -> what was sent, for re-sending

    def out_index(self, k: int) -> int:
        return k + 1 if self.leading else k

    # --- inputs ----------------------------------------------------------------------------
    def receive(self, k: int, decode) -> None:
        """The input message of window k arrived; ``decode()`` gives its arrays (or raises
        Rejected). Raises Rejected for a window already held or advanced, or one ahead."""
        if k < self.k or (k == self.k and self.pending is not None):
            raise Rejected("duplicate", f"window {k} already received (next is {self.k})")
        if k > self.k:
            raise Rejected("out_of_order", f"window {k} arrived, expected {self.k}")
        self.pending = decode()

    def clock(self, ns: int) -> bool:
        """/clock reached ``ns``; True if that is progress."""
        if ns > self.clock_ns:
            self.clock_ns = ns
            return True
        return False

    def start(self, n_windows: int) -> None:
        self.n_windows = int(n_windows)

    # --- state of the sequence ----------------------------------------------------------------
    def running(self) -> bool:
        return self.n_windows is not None and self.k < self.n_windows

    def waiting(self) -> bool:
        """Running and waiting for the input (or, leading, the clock) of window k."""
        return self.running() and (self.pending is None or not self.clock_reached())

    def clock_reached(self) -> bool:
        return not self.leading or self.clock_ns >= self.k * self.window_ns

    def ready(self) -> bool:
        """Window k can be advanced now (drops an input that comes after the end)."""
        if self.pending is None or self.n_windows is None:
            return False
        if self.k >= self.n_windows:
            self.pending = None       # the process's output of the last window: not used
            return False
        return self.clock_reached()

    def need(self, input_topic: str, clock_topic: str) -> dict:
        """What this block asks for while it waits: {topic: window index or clock ns}."""
        need = {input_topic: self.k} if self.pending is None else {}
        if self.leading:
            need[clock_topic] = self.k * self.window_ns
        return need

    # --- advancing -----------------------------------------------------------------------
    def advance(self, restore=None) -> Advanced | None:
        """Advance window k if :meth:`ready`. ``restore()`` gives the state before the window
        (the checkpoint) if the kernel fails; without it the state is left as the kernel left
        it and the caller must not go on with it."""
        if not self.ready():
            return None
        k, u = self.k, self.pending
        try:
            outputs, monitors = self.block.advance(k, self.state, u)
        except ValueError as e:           # the block refused the input: nothing changed
            self.pending = None
            raise Rejected("rejected_by_block", f"window {k}: {e}") from e
        except Exception as e:            # noqa: BLE001 - any failure of the kernel
            kept = "not restored"
            if restore is not None:
                try:
                    self.state = restore()
                    kept = "restored to before it"
                except Exception as r:    # noqa: BLE001 - still report the kernel's failure
                    kept = f"not restored ({type(r).__name__}: {r})"
            raise KernelError(f"{self.block.name} window {k}: {type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else '(no message)'} "
                              f"(input kept, state {kept})") from e
        self.pending = None
        self.k = k + 1
        return Advanced(k, self.out_index(k), outputs, monitors)

    # --- re-sending ------------------------------------------------------------------------
    def remember(self, index: int, sent) -> None:
        self.cache[index] = sent
        while len(self.cache) > CACHE:
            del self.cache[min(self.cache)]

    def cached(self, index):
        return self.cache.get(index)
