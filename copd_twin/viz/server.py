"""A local Rerun viewer server bound to 127.0.0.1 only (gRPC proxy + web viewer).

The SDK's ``rr.serve_web_viewer`` binds 0.0.0.0; the ``rerun`` binary binds where it is told.
So the twin runs the venv's ``rerun`` binary (from the ``rerun_cli`` package, started directly,
not through its Python wrapper, so stopping it stops the server) as::

    rerun --serve-web --bind 127.0.0.1 --port GRPC --web-viewer-port WEB [FILE.rrd]

Both of its listening sockets (the gRPC proxy the viz node sends to with ``rr.connect_grpc``,
and the HTTP server of the web viewer) are on 127.0.0.1. The viewer URL it prints names the
proxy as ``localhost``; :attr:`ViewerServer.web_url` names it ``127.0.0.1`` so a browser never
tries ``::1``. To reach it from another machine, forward the two ports (``ssh -L``).
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
import urllib.parse
from pathlib import Path

HOST = "127.0.0.1"
GRPC_PORT = 9876          # rerun's default gRPC proxy port
WEB_PORT = 9090           # rerun's default web viewer port
MEMORY_LIMIT = "1GiB"     # the server keeps this much for viewers that connect late
START_TIMEOUT = 20.0      # s


def rerun_binary() -> str:
    """Path of the rerun executable shipped with rerun-sdk (``rerun_cli/rerun``)."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return override
    import rerun_cli
    path = Path(rerun_cli.__file__).with_name("rerun")
    if not path.exists():
        raise OSError(f"rerun binary not found at {path} (is rerun-sdk installed?)")
    return str(path)


def grpc_url(port: int = GRPC_PORT, host: str = HOST) -> str:
    return f"rerun+http://{host}:{port}/proxy"


def web_url(web_port: int = WEB_PORT, grpc_port: int | None = GRPC_PORT,
            host: str = HOST) -> str:
    """URL of the web viewer, connected to the gRPC proxy (None: the viewer's own data)."""
    base = f"http://{host}:{web_port}/"
    if grpc_port is None:
        return base
    return base + "?url=" + urllib.parse.quote(grpc_url(grpc_port, host), safe="")


def port_open(port: int, host: str = HOST, timeout: float = 0.2) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def wait_for_port(port: int, host: str = HOST, timeout: float = START_TIMEOUT,
                  proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not port_open(port, host):
        if proc is not None and proc.poll() is not None:
            raise OSError(f"rerun server exited with status {proc.returncode} "
                          f"before listening on {host}:{port}")
        if time.monotonic() > deadline:
            raise OSError(f"nothing listens on {host}:{port} after {timeout:g} s")
        time.sleep(0.05)


def free_port(host: str = HOST) -> int:
    """A TCP port free right now on ``host`` (for tests and ``--rerun-port 0``)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class ViewerServer:
    """The rerun binary serving the web viewer and a gRPC proxy on 127.0.0.1.

    ``files``: .rrd files to serve instead of (or besides) live data. ``nice``: run the server
    at a lower CPU priority (the twin's nodes first). Use as a context manager,
    or :meth:`start` / :meth:`stop`. ``log``: file object for the server's output (default:
    discarded; its first lines are the analytics notice and the addresses).
    """

    def __init__(self, grpc_port: int = GRPC_PORT, web_port: int = WEB_PORT, files=(),
                 memory_limit: str = MEMORY_LIMIT, log=None, host: str = HOST, nice: int = 0):
        self.host = host
        self.grpc_port = grpc_port or free_port(host)
        self.web_port = web_port or free_port(host)
        self.files = [str(f) for f in files]
        self.memory_limit = memory_limit
        self.log = log
        self.nice = nice          # niceness increment of the server (the twin goes first)
        self.proc = None

    @property
    def command(self) -> list:
        return [rerun_binary(), "--serve-web", "--bind", self.host,
                "--port", str(self.grpc_port), "--web-viewer-port", str(self.web_port),
                "--server-memory-limit", self.memory_limit, *self.files]

    @property
    def grpc_url(self) -> str:
        return grpc_url(self.grpc_port, self.host)

    @property
    def web_url(self) -> str:
        return web_url(self.web_port, self.grpc_port, self.host)

    def start(self, timeout: float = START_TIMEOUT) -> "ViewerServer":
        for port in (self.grpc_port, self.web_port):
            if port_open(port, self.host):
                raise OSError(f"port {self.host}:{port} is in use (another viewer?): choose "
                              f"other ports (--rerun-port / --rerun-web-port)")
        out = self.log if self.log is not None else subprocess.DEVNULL
        env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}
        nice = self.nice
        self.proc = subprocess.Popen(self.command, stdin=subprocess.DEVNULL, stdout=out,
                                     stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True,
                                     preexec_fn=(lambda: os.nice(nice)) if nice else None)
        try:
            wait_for_port(self.grpc_port, self.host, timeout, self.proc)
            wait_for_port(self.web_port, self.host, timeout, self.proc)
        except OSError:
            self.stop()
            raise
        return self

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait(self) -> int:
        return self.proc.wait()

    def stop(self, timeout: float = 5.0) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout)

    def __enter__(self):
        return self.start() if self.proc is None else self

    def __exit__(self, *exc):
        self.stop()
