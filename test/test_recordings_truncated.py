"""A recording whose recorder was killed (an MCAP without its summary and end magic): `view`
and `replay --check` read its complete messages record by record and say it was cut short."""
import argparse
import io
import json
import shutil

import pytest

from copd_twin.streams.bagfile import is_truncated_mcap, open_bag
from copd_twin.streams.msgtypes import typestore
from copd_twin.streams.sources import StreamError, load_recording

N, FLUSH_EVERY = 10, 2          # messages written, and flushed (one chunk) every FLUSH_EVERY


def heart_rate_cdr(store, t: float, bpm: float) -> bytes:
    T, name = store.types, "copd_twin_msgs/msg/HeartRate"
    stamp = T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=0)
    msg = T[name](header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="monitor"),
                  heart_rate=bpm)
    return store.serialize_cdr(msg, name)


@pytest.fixture
def killed_recording(tmp_path):
    """What a recorder killed while writing leaves: the project's own bag writer, flushed
    every FLUSH_EVERY messages, one more message not yet flushed, a torn last record."""
    from copd_twin.nodes.recorder_node import McapBag
    bag = McapBag(str(tmp_path / "r.mcap"))
    conn = bag.add("/p/measured/heart_rate", "copd_twin_msgs/msg/HeartRate")
    for i in range(N):
        bag.write(conn, (10 + i) * 10**9, heart_rate_cdr(bag.typestore, 10.0 + i, 60.0 + i))
        if (i + 1) % FLUSH_EVERY == 0:
            bag.flush()
    bag.write(conn, (10 + N) * 10**9, heart_rate_cdr(bag.typestore, 10.0 + N, 99.0))
    (part,) = bag.part.glob("*.mcap")
    cut = tmp_path / "killed.mcap"
    shutil.copy(part, cut)
    with open(cut, "r+b") as f:               # the write in progress when it was killed
        f.truncate(f.seek(0, 2) - 3)
    bag.close()
    return cut


def test_the_complete_messages_are_read_record_by_record(killed_recording):
    assert is_truncated_mcap(killed_recording)
    with open_bag(killed_recording, typestore()) as reader:
        assert reader.recovered == N and "cut off after byte" in reader.truncated
        assert [c.msgcount for c in reader.connections] == [N]
        got = [reader.deserialize(raw, c.msgtype).heart_rate
               for c, _t, raw in reader.messages(reader.connections)]
    assert got == [60.0 + i for i in range(N)]


def test_replay_check_reads_a_truncated_recording(killed_recording, capsys):
    from copd_twin.nodes.replay_command import add_replay_parser
    rec = load_recording(killed_recording)
    assert rec.counts.snapshot()["accepted"] == {"heart_rate": N}
    assert rec.counts.notes["killed.mcap"] == {"truncated:messages_recovered": N}
    parser = argparse.ArgumentParser(prog="copd-twin")
    add_replay_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["replay", str(killed_recording), "--check", "--json"])
    assert args.func(args) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["readings"] == N
    assert info["notes"]["killed.mcap"] == {"truncated:messages_recovered": N}


def _view(path, out_rrd) -> str:
    """``copd-twin view PATH --save OUT_RRD``: its output (exit 0 asserted)."""
    pytest.importorskip("rerun")
    from copd_twin.viz.cli import add_view_parser, cmd_view
    parser = argparse.ArgumentParser(prog="copd-twin")
    add_view_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["view", str(path), "--save", str(out_rrd), "--namespace", "p"])
    out = io.StringIO()
    assert cmd_view(args, out=out) == 0
    return out.getvalue()


def test_view_replays_a_truncated_recording(killed_recording, tmp_path):
    out_rrd = tmp_path / "out.rrd"
    lines = _view(killed_recording, out_rrd).splitlines()
    assert "truncated" in lines[0] and f"replaying the {N} complete messages" in lines[0]
    assert lines[1].startswith(f"copd-twin view: replayed {N} messages")
    assert out_rrd.stat().st_size > 0


def test_a_file_that_is_no_mcap_at_all_is_still_a_one_line_error(tmp_path):
    bad = tmp_path / "b.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    assert is_truncated_mcap(bad)
    with pytest.raises(StreamError, match="cannot read rosbag2 file.*not an MCAP recording"):
        load_recording(bad)


def test_the_part_folder_a_killed_recorder_leaves_is_read_as_its_segment(killed_recording,
                                                                        tmp_path):
    part = tmp_path / "k.mcap.part"          # what the recorder leaves: FILE.part/FILE.part.mcap
    part.mkdir()
    shutil.copy(killed_recording, part / "k.mcap.part.mcap")
    rec = load_recording(part)
    assert rec.counts.snapshot()["accepted"] == {"heart_rate": N}
    assert f"replaying the {N} complete messages" in _view(part, tmp_path / "o.rrd")
