"""Reading a recording while (or after) a recorder writes it: the MCAP in ``FILE.part/``."""
import struct
from collections import defaultdict
from pathlib import Path


def read_partial(part_dir):
    """{topic: {index: msg}} of the window topics in the MCAP a killed recorder left in
    ``FILE.part/``: read record by record up to where the file ends (no summary)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from copd_twin.streams.msgtypes import typestore
    store = typestore()
    (path,) = Path(part_dir).glob('*.mcap')
    channels, schemas, windows, ended = {}, {}, defaultdict(dict), None
    with open(path, 'rb') as f:
        try:
            for rec in StreamReader(f, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, schemas[rec.schema_id])
                elif isinstance(rec, Message):
                    topic, msgtype = channels[rec.channel_id]
                    msg = store.deserialize_cdr(rec.data, msgtype)
                    if hasattr(msg, 'window'):
                        windows[topic][msg.window.index] = msg
        except (McapError, EOFError) as e:        # the unflushed tail and the summary
            ended = type(e).__name__
    return windows, ended


def flushed_windows(part_dir):
    """Complete windows a running recorder has flushed so far into ``part_dir`` (0 before its
    file exists or while its first records are being written)."""
    from mcap.exceptions import McapError
    try:
        return complete_windows(read_partial(part_dir)[0])
    except (OSError, ValueError, McapError, EOFError, KeyError, struct.error):
        return 0


def complete_windows(windows):
    """Windows 0..n-1 present on every loop / monitor topic (blood gases up to n)."""
    def prefix(d):
        k = 0
        while k in d:
            k += 1
        return k
    n = min(prefix(d) - (1 if t == '/blood_gases' else 0) for t, d in windows.items())
    return max(n, 0)
