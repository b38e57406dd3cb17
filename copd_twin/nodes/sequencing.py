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

CACHE = 32                # output messages kept for re-sending (a lockstep run is fast)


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

    def cached_between(self, first: int, last: int) -> list:
        """What was sent for the output indices first..last that are still kept, in order."""
        return [self.cache[k] for k in sorted(self.cache) if first <= k <= last]


class IndexTrack:
    """Which window indices of one topic a reader (the recorder) has, so that it can ask for a
    gap as a block asks for its input. ``low`` is the lowest index not received since the first
    one it saw (a reader started mid-run asks for nothing before that); ``ahead`` the indices
    received above it. A gap is the run of indices from ``low`` up to the next one received."""

    def __init__(self):
        self.low = None
        self.first = None             # the lowest index the track starts from
        self.ahead = set()
        self.asked = 0                # requests made for the current gap
        self.given_up = []            # indices asked for ``give_up`` times in vain

    def expect_from(self, index: int) -> None:
        """The reader was there when index ``index`` was sent (it saw the run start): what it
        lacks from there on is a gap to ask for, even before the first one it received."""
        if self.first is None:
            self.low = self.first = index
        elif index < self.first:
            self.ahead.update(range(self.first, self.low))
            self.low = self.first = index

    def add(self, index: int) -> bool:
        """Take ``index``; False if it was received before (a duplicate)."""
        if self.low is None:
            self.low = self.first = index
        if index < self.low or index in self.ahead:
            return False
        self.ahead.add(index)
        while self.low in self.ahead:
            self.ahead.discard(self.low)
            self.low += 1
            self.asked = 0
        return True

    def gap(self, upto: int | None = None) -> tuple | None:
        """(first, last) of the lowest run of missing indices below one that arrived (or,
        given ``upto``, the last index of a run that ends: up to it), or None."""
        if self.low is None:
            return None
        if self.ahead:
            return self.low, min(self.ahead) - 1
        if upto is not None and self.low <= upto:
            return self.low, upto
        return None

    def asking(self, give_up: int, upto: int | None = None) -> tuple | None:
        """The gap to ask for now (counted), or None; a window asked for ``give_up`` times in
        vain is skipped (``given_up``) so that one lost window does not stall the rest."""
        gap = self.gap(upto)
        if gap is None:
            return None
        if self.asked >= give_up:
            self.given_up.append(gap[0])
            self.add(gap[0])            # moves low past it (and past what followed)
            return self.asking(give_up, upto)
        self.asked += 1
        return gap

    def has_through(self, last: int) -> bool:
        """Every index from the first seen up to ``last`` received (or given up)."""
        return self.low is not None and self.low > last
