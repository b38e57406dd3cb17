"""Opening a rosbag2 recording for reading, an MCAP whose writer was killed included.

A recorder killed while writing (kill -9, power loss, a full disk) leaves an MCAP file without
its summary and end magic, which rosbags' ``AnyReader`` refuses ("File end magic is invalid").
Every record written before the cut is intact (docs/reliability.md, section 4), so
:func:`open_bag` reads such a file record by record (:class:`McapRecords`, with mcap's
``StreamReader``) up to the first incomplete record, and says how many messages it recovered.
Any other bag is read with ``AnyReader``. Both offer the reading interface the project uses:
``connections`` (``id``, ``topic``, ``msgtype``, ``msgcount``), ``messages(connections)``
yielding ``(connection, log time [ns], raw CDR bytes)`` and ``deserialize(raw, msgtype)``.
"""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"      # at the start of an MCAP file, and at its end once closed


def open_bag(path: str | Path, typestore=None):
    """A reader (a context manager) of the rosbag2 file or folder at ``path``; ``typestore``:
    the message types (None: the bag's own definitions)."""
    path = unfinished_segment(Path(path))
    if is_truncated_mcap(path):
        return McapRecords(path, typestore)
    from rosbags.highlevel import AnyReader
    kw = {"default_typestore": typestore} if typestore is not None else {}
    return AnyReader([path], **kw)


def messages_of(reader, connections: list):
    """``reader.messages`` of ``connections`` only (AnyReader reads every message for none)."""
    return reader.messages(connections=connections) if connections else iter(())


def unfinished_segment(path: Path) -> Path:
    """The MCAP inside a recorder's ``FILE.part/`` folder (what a killed recorder leaves, the
    name a user sees), else ``path`` itself."""
    if path.is_dir() and path.suffix == ".part":
        segments = sorted(path.glob("*.mcap"))
        if len(segments) == 1:
            return segments[0]
    return path


def is_truncated_mcap(path: Path) -> bool:
    """An .mcap file that begins as one but does not end with the magic (never closed)."""
    if path.suffix.lower() != ".mcap" or not path.is_file():
        return False
    with path.open("rb") as f:
        head = f.read(len(MAGIC))
        size = f.seek(0, 2)
        f.seek(max(size - len(MAGIC), len(MAGIC)))
        return head == MAGIC and f.read() != MAGIC


@dataclasses.dataclass(frozen=True)
class Connection:
    id: int
    topic: str
    msgtype: str
    msgcount: int


class McapRecords:
    """The complete records of an MCAP file cut short, read in file order.

    Opening it reads the file once for its connections and message counts; ``recovered`` is
    then the number of complete messages and ``truncated`` says where the file stops being
    readable. A file that does not start with an MCAP header record is refused (ValueError).
    """

    def __init__(self, path: Path, typestore=None):
        self.path = Path(path)
        self.typestore = typestore
        self.connections = []
        self.recovered = 0
        self.truncated = ""

    def __enter__(self) -> McapRecords:
        from mcap.records import Channel, Message, Schema
        schemas, channels, counts = {}, {}, {}
        for rec in self._records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel) and rec.schema_id in schemas:
                channels[rec.id] = rec
            elif isinstance(rec, Message) and rec.channel_id in channels:
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
        self.recovered = sum(counts.values())
        self.connections = [Connection(c.id, c.topic, schemas[c.schema_id].name,
                                       counts.get(c.id, 0)) for c in channels.values()]
        if self.typestore is None:
            self.typestore = _typestore_of(schemas.values())
        return self

    def __exit__(self, *exc) -> bool:
        return False

    def messages(self, connections=()):
        """(connection, log time [ns], raw bytes) of the complete messages of ``connections``
        (all of them if empty, as AnyReader), in file order."""
        from mcap.records import Message
        wanted = {c.id: c for c in (connections or self.connections)}
        for rec in self._records():
            if isinstance(rec, Message) and rec.channel_id in wanted:
                yield wanted[rec.channel_id], rec.log_time, rec.data

    def deserialize(self, raw: bytes, msgtype: str):
        return self.typestore.deserialize_cdr(raw, msgtype)

    def _records(self):
        """The file's records up to the first one that is incomplete or unreadable (anything
        after it is the cut-off tail: ``truncated`` says where)."""
        from mcap.exceptions import EndOfFile
        from mcap.records import Header
        from mcap.stream_reader import StreamReader
        with self.path.open("rb") as f:
            records = StreamReader(f, emit_chunks=False).records
            try:
                first = next(records)
            except Exception:
                first = None
            if not isinstance(first, Header):
                raise ValueError("not an MCAP recording (no header record)")
            good = f.tell()
            try:
                for rec in records:
                    yield rec
                    good = f.tell()
            except (EndOfFile, struct.error):        # the file ends inside a record
                self.truncated = f"cut off after byte {good} (its writer did not close it)"
            except Exception as e:   # a damaged tail: stop where the good records end
                self.truncated = f"unreadable after byte {good} ({type(e).__name__})"


def _typestore_of(schemas):
    """ROS 2 Jazzy's types plus those the bag's ros2msg schemas define."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for s in schemas:
        if s.encoding == "ros2msg":
            types.update(get_types_from_msg(s.data.decode(errors="replace"), s.name))
    store.register(types)
    return store
