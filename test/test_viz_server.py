"""The Rerun viewer the twin serves listens on 127.0.0.1 and nowhere else.

Listening sockets are read from /proc/net/tcp{,6} and matched to the server process through
the socket inodes of /proc/<pid>/fd (no psutil needed).
"""
import os
import signal
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("rerun")

from copd_twin.viz.server import ViewerServer, free_port  # noqa: E402
from twin_runs import children_of  # noqa: E402
from waiting import scaled

REPO = Path(__file__).resolve().parent.parent


def _decode(addr: str):
    ip_hex, port_hex = addr.split(":")
    raw = bytes.fromhex(ip_hex)
    if len(raw) == 4:
        ip = socket.inet_ntop(socket.AF_INET, raw[::-1])
    else:   # IPv6: four little-endian 32-bit words
        ip = socket.inet_ntop(socket.AF_INET6,
                              b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))
    return ip, int(port_hex, 16)


def listening(pid: int) -> set:
    """{(ip, port)} of the TCP sockets process ``pid`` (and its children) listens on."""
    pids = {pid} | {int(p) for p in _children(pid)}
    inodes = set()
    for p in pids:
        fd_dir = Path(f"/proc/{p}/fd")
        for fd in fd_dir.iterdir() if fd_dir.exists() else ():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:        # 0A = LISTEN
                out.add(_decode(f[1]))
    return out


def _children(pid: int):
    try:
        return subprocess.run(["pgrep", "-P", str(pid)], capture_output=True,
                              text=True).stdout.split()
    except OSError:
        return []


def _other_addresses() -> list:
    """Non-loopback IPv4 addresses of this machine (to try to connect through)."""
    out = subprocess.run(["hostname", "-I"], capture_output=True, text=True).stdout.split()
    return [a for a in out if ":" not in a and not a.startswith("127.")]


def test_viewer_server_listens_on_loopback_only():
    grpc, web = free_port(), free_port()
    with ViewerServer(grpc, web) as server:
        socks = listening(server.proc.pid)
        assert socks == {("127.0.0.1", grpc), ("127.0.0.1", web)}, socks
        assert server.web_url.startswith(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F"
                                         f"127.0.0.1%3A{grpc}%2Fproxy")
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=scaled(30)) as r:
            assert r.status == 200 and b"<html" in r.read(4096).lower()
        for addr in _other_addresses():
            for port in (grpc, web):
                with pytest.raises(OSError):
                    socket.create_connection((addr, port), timeout=1).close()
        # the SDK reaches the gRPC proxy
        import rerun as rr
        rec = rr.RecordingStream("copd_twin_test")
        rec.connect_grpc(server.grpc_url)
        rr.log("x", rr.Scalars(1.0), recording=rec)
        rec.flush(timeout_sec=10)
        rr.disconnect(recording=rec)
    assert server.proc.poll() is not None


def test_busy_port_is_refused_with_a_clear_message():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(OSError, match="in use"):
            ViewerServer(port, free_port()).start()


def test_view_command_serves_an_rrd_on_loopback_only(tmp_path, venv_python):
    import rerun as rr
    rrd = tmp_path / "x.rrd"
    rec = rr.RecordingStream("copd_twin")
    rec.save(str(rrd))
    rr.log("a", rr.Scalars(1.0), recording=rec)
    rr.disconnect(recording=rec)
    grpc, web = free_port(), free_port()
    code = ("import argparse, sys; from copd_twin.viz.cli import add_view_parser; "
            "p = argparse.ArgumentParser(); add_view_parser(p.add_subparsers()); "
            "a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))")
    proc = subprocess.Popen([venv_python, "-c", code, "view", str(rrd), "--rerun-port",
                             str(grpc), "--rerun-web-port", str(web)], cwd=str(REPO),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = proc.stdout.readline()
        assert f"http://127.0.0.1:{web}/" in line, line
        socks = listening(proc.pid)
        assert socks == {("127.0.0.1", grpc), ("127.0.0.1", web)}, socks
        # the file goes to the server over gRPC: a server given it as an argument spins a core
        servers = [c for c in children_of(proc.pid).values() if "--serve-web" in c]
        assert servers and not any(str(rrd) in c for c in servers), servers
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=scaled(60)) == 0
    assert not listening(proc.pid) if Path(f"/proc/{proc.pid}").exists() else True


def test_launch_options_are_checked():
    import argparse
    from copd_twin.viz.cli import Viewer, add_viz_arguments
    p = argparse.ArgumentParser()
    p.add_argument("--no-viz", action="store_true")
    add_viz_arguments(p)
    for argv, msg in ((["--no-viz", "--rerun-save", "a.rrd"], "contradicts"),
                      (["--rerun-save", "a.txt"], ".rrd"),
                      (["--rerun-connect", "http://x"], "rerun\\+http"),
                      (["--no-viewer"], "nothing to show"),
                      (["--rerun-port", "70000"], "not a port")):
        with pytest.raises(ValueError, match=msg):
            Viewer(p.parse_args(argv))
    v = Viewer(p.parse_args(["--rerun-connect", "rerun+http://127.0.0.1:1/proxy",
                             "--viz-rate", "0"]))
    assert not v.serves and v.node_parameters() == {
        "rerun_connect": "rerun+http://127.0.0.1:1/proxy", "rerun_save": "", "rate_hz": 0.0}
    assert not Viewer(p.parse_args(["--no-viz"])).enabled


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


def test_a_taken_default_port_falls_back_to_a_free_one():
    from copd_twin.viz import cli
    from copd_twin.viz.server import port_open
    with socket.socket() as s:
        if port_open(cli.GRPC_PORT):
            pytest.skip("the default port is in use already")
        s.bind(("127.0.0.1", cli.GRPC_PORT))
        s.listen()
        assert cli._ports(None, 12345) == (0, 12345)         # default taken: any free one
        assert cli._ports(cli.GRPC_PORT, None)[0] == cli.GRPC_PORT   # asked for: kept
