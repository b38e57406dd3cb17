"""Decoding the twin's windowed messages straight from their CDR bytes (numpy, no ROS).

The viz node subscribes with ``raw=True`` and a replay reads raw bytes from the bag, so both
skip the generic deserialization (which builds Python objects for every field): the float64[]
fields become numpy views of the message bytes. Layout (XCDR1, as rmw_fastrtps writes it):
a 4-byte encapsulation header (byte 1 bit 0: little endian), then the fields, each aligned to
its size relative to the start of the body::

    WindowInfo  int32 sec, uint32 nanosec | uint64 index | float64 sample_period | uint32 n
    float64[]   uint32 count, (align 8) count x float64
    string      uint32 length (with the NUL), bytes
    string[]    uint32 count, count x string (each aligned to 4)
"""

from __future__ import annotations

import struct

import numpy as np

from ..model.signals import LOOP

FIELDS = {sig.topic: tuple(f[0] for f in sig.fields) for sig in LOOP}
_BODY = 4          # bytes of the encapsulation header


class Window:
    """One decoded window: ``data[j]`` (n samples) is series ``names[j]``."""
    __slots__ = ("t0", "dt", "n", "index", "names", "units", "data", "block")

    def __init__(self, t0, dt, n, index, names, data, units=None, block=""):
        self.t0, self.dt, self.n, self.index = t0, dt, n, index
        self.names, self.data, self.units, self.block = names, data, units, block


class _Reader:
    __slots__ = ("raw", "pos", "end")

    def __init__(self, raw, pos):
        self.raw, self.pos = raw, pos
        self.end = "<" if raw[1] & 1 else ">"

    def align(self, n):
        self.pos += (-(self.pos - _BODY)) % n

    def u32(self):
        self.align(4)
        (v,) = struct.unpack_from(self.end + "I", self.raw, self.pos)
        self.pos += 4
        return v

    def doubles(self):
        count = self.u32()
        self.align(8)
        a = np.frombuffer(self.raw, dtype=self.end + "f8", count=count, offset=self.pos)
        self.pos += 8 * count
        return a

    def string(self):
        length = self.u32()
        s = bytes(self.raw[self.pos:self.pos + length - 1]).decode()
        self.pos += length
        return s

    def strings(self):
        return tuple(self.string() for _ in range(self.u32()))


def _window_info(raw):
    end = "<" if raw[1] & 1 else ">"
    sec, nsec, index, dt, n = struct.unpack_from(end + "iIQdI", raw, _BODY)
    return sec + nsec * 1e-9, dt, n, index


_INFO_END = _BODY + 28     # end of WindowInfo (8 + 8 + 8 + 4 bytes)


def decode_signal(topic: str, raw) -> Window:
    """A loop signal message (BloodGases, SensedGases, RespiratoryDrive, Actuation)."""
    t0, dt, n, index = _window_info(raw)
    r = _Reader(raw, _INFO_END)
    names = FIELDS[topic]
    data = np.empty((len(names), n))
    for j in range(len(names)):
        a = r.doubles()
        if a.size != n:
            raise ValueError(f"{topic}.{names[j]}: {a.size} samples, window says {n}")
        data[j] = a
    return Window(t0, dt, n, index, names, data)


def decode_signal_window(raw, _cache={}) -> Window:
    """A SignalWindow (a block's monitors).

    The names and units of a block's windows never change during a run, so they are decoded
    once per (block, number of series, message length, n) and then skipped (string padding
    bytes are not deterministic, so the bytes themselves cannot serve as the key).
    """
    t0, dt, n, index = _window_info(raw)
    r = _Reader(raw, _INFO_END)
    block = r.string()
    count = r.u32()
    key = (block, count, len(raw), n)
    cached = _cache.get(key)
    if cached is None:
        names = tuple(r.string() for _ in range(count))
        units = r.strings()
        cached = _cache[key] = (names, units, r.pos)
    names, units, r.pos = cached
    data = r.doubles()
    if data.size != len(names) * n:
        raise ValueError(f"{block} monitor: {data.size} values for {len(names)} x {n}")
    return Window(t0, dt, n, index, names, data.reshape(len(names), n), units, block)
