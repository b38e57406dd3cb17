"""Checkpoints of a block node: its state after each window, written atomically.

A block node with a ``checkpoint_dir`` (the launcher passes ``<run dir>/checkpoints``) writes
``<dir>/<block>.npz`` after every window it advances, *before* it publishes that window's
output, so the file on disk is never behind what the rest of the twin has seen. The file is
written to ``<block>.npz.tmp`` and moved over the old one with ``os.replace`` (atomic on
POSIX): a node killed at any instant leaves either the previous or the new checkpoint, never a
torn one. (No fsync: this protects against a process crash, not against a power loss.)

Format (``numpy.savez``, no pickles)::

    meta          int64 [format version, next window k, index of the last output message,
                         window length in ns]
    block         the block's name (0-d unicode array)
    s.<name>      the block's state arrays (``block.initial_state()`` keys)
    y.<field>     the last output message's fields (window k - 1, or the process's k)
    m             the last monitor window (absent if the block has no monitors)
    p.<group.name> the block's runtime-tunable parameters (RUNTIME of copd_twin.model.retune)
                  as they are now: a restart keeps what the fit node changed at runtime

A restarted node loads it, continues with window k and re-publishes the last output (readers
drop what they already have: windows are idempotent by index).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT = 1


@dataclass
class Checkpoint:
    block: str
    next_window: int
    out_index: int
    window_ns: int
    state: dict
    output: dict
    monitors: np.ndarray | None = None
    runtime: dict = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)


def checkpoint_path(directory, block: str) -> Path:
    return Path(directory) / f"{block}.npz"


def save(directory, cp: Checkpoint) -> Path:
    """Write ``cp`` atomically to ``<directory>/<block>.npz``."""
    path = checkpoint_path(directory, cp.block)
    tmp = path.with_name(path.name + ".tmp")
    arrays = {"meta": np.array([FORMAT, cp.next_window, cp.out_index, cp.window_ns],
                               dtype=np.int64),
              "block": np.array(cp.block)}
    arrays.update({f"s.{k}": np.asarray(v) for k, v in cp.state.items()})
    arrays.update({f"y.{k}": np.asarray(v) for k, v in cp.output.items()})
    if cp.monitors is not None:
        arrays["m"] = np.asarray(cp.monitors)
    arrays.update({f"p.{k}": np.float64(v) for k, v in cp.runtime.items()})
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, path)
    return path


def load(directory, block: str):
    """The block's checkpoint in ``directory``, or None if there is none."""
    path = checkpoint_path(directory, block)
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        fmt, k, out_index, wns = (int(v) for v in z["meta"])
        if fmt != FORMAT:
            raise ValueError(f"{path}: checkpoint format {fmt}, expected {FORMAT}")
        name = str(z["block"])
        if name != block:
            raise ValueError(f"{path}: checkpoint of block {name}, expected {block}")
        state = {k_[2:]: z[k_].copy() for k_ in z.files if k_.startswith("s.")}
        output = {k_[2:]: z[k_].copy() for k_ in z.files if k_.startswith("y.")}
        monitors = z["m"].copy() if "m" in z.files else None
        runtime = {k_[2:]: float(z[k_]) for k_ in z.files if k_.startswith("p.")}
    return Checkpoint(name, k, out_index, wns, state, output, monitors, runtime, path)
