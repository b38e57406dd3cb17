"""Command-line pieces of the visualization, for ``copd-twin`` (no rerun import at load time).

- :func:`add_view_parser`: the ``view`` sub-command (``copd-twin view FILE.rrd|FILE.mcap``);
- :func:`add_trace_arguments` / :func:`save_trace_if_asked`: ``--rerun-save`` for the
  in-process commands (``simulate``, ``spirometry``);
- :func:`add_viz_arguments`: ``--rerun-save``, ``--rerun-connect``, ``--no-viz``,
  ``--no-viewer``, ``--rerun-port``, ``--rerun-web-port``, ``--viz-rate`` for ``launch``;
- :class:`Viewer`: what ``launch`` does with them: checks (:func:`check_viz_options`), the
  127.0.0.1-only viewer server (started before the nodes, its URL printed), the viz node's ROS
  parameters (:meth:`Viewer.node_parameters`) and, on a terminal, keeping the viewer up after
  the run until Ctrl-C (:meth:`Viewer.linger`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

GRPC_PORT, WEB_PORT = 9876, 9090      # as copd_twin.viz.server (not imported here: it is light)
VIEWER_NICE = 10                      # the live viewer server runs below the twin's priority


def add_viz_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the live view (for ``copd-twin launch``)."""
    g = parser.add_argument_group("live view (Rerun)")
    if "--no-viz" not in parser._option_string_actions:
        g.add_argument("--no-viz", action="store_true", help="no visualization at all")
    g.add_argument("--rerun-save", default=None, metavar="FILE.rrd",
                   help="also write the visualization to this Rerun recording")
    g.add_argument("--rerun-connect", default=None, metavar="URL",
                   help="send to a running Rerun viewer / server (e.g. "
                        "rerun+http://127.0.0.1:9876/proxy) instead of serving one")
    g.add_argument("--no-viewer", action="store_true",
                   help="do not serve the web viewer (with --rerun-save: only the file)")
    g.add_argument("--rerun-port", type=int, default=None, metavar="PORT",
                   help=f"gRPC port of the served viewer, on 127.0.0.1 (default {GRPC_PORT}, "
                        f"or any free port if it is taken; 0: any free port)")
    g.add_argument("--rerun-web-port", type=int, default=None, metavar="PORT",
                   help=f"web viewer port, on 127.0.0.1 (default {WEB_PORT}, or any free "
                        f"port if it is taken; 0: any free port)")
    g.add_argument("--viz-rate", type=float, default=None, metavar="HZ",
                   help="display rate of waveforms (default 50; 0: every sample)")


def check_viz_options(args) -> None:
    """Refuse contradictory or unusable options with a one-line ValueError."""
    if args.no_viz and (args.rerun_save or args.rerun_connect):
        raise ValueError("--no-viz contradicts --rerun-save / --rerun-connect")
    if args.rerun_save:
        if not args.rerun_save.endswith(".rrd"):
            raise ValueError(f"--rerun-save {args.rerun_save}: use a .rrd file name")
        if Path(args.rerun_save).exists():
            raise ValueError(f"--rerun-save: {args.rerun_save} exists already")
    if args.rerun_connect and not args.rerun_connect.startswith(("rerun://", "rerun+http://",
                                                                 "rerun+https://")):
        raise ValueError(f"--rerun-connect {args.rerun_connect}: expected a rerun+http://"
                         f"HOST:PORT/proxy URL")
    if args.no_viewer and not (args.rerun_save or args.rerun_connect) and not args.no_viz:
        raise ValueError("--no-viewer without --rerun-save or --rerun-connect: nothing to "
                         "show (use --no-viz)")
    for opt in ("rerun_port", "rerun_web_port"):
        port = getattr(args, opt)
        if port is not None and not 0 <= port <= 65535:
            raise ValueError(f"--{opt.replace('_', '-')} {port}: not a port")
    if args.viz_rate is not None and not args.viz_rate >= 0:
        raise ValueError(f"--viz-rate {args.viz_rate:g}: must be >= 0")


def _ports(grpc, web) -> tuple:
    """The ports to serve on: as given; a default one (None) that is taken becomes any free
    port (0), so that twins side by side each get a viewer."""
    from .server import port_open
    return tuple((0 if port_open(default) else default) if port is None else port
                 for port, default in ((grpc, GRPC_PORT), (web, WEB_PORT)))


class Viewer:
    """The viz side of ``copd-twin launch``; ``enabled`` False with --no-viz."""

    def __init__(self, args):
        check_viz_options(args)
        self.args = args
        self.enabled = not args.no_viz
        self.server = None

    @property
    def serves(self) -> bool:
        return self.enabled and not self.args.rerun_connect and not self.args.no_viewer

    def start(self, out=sys.stdout) -> None:
        """Start the 127.0.0.1-only viewer server (if this run serves one); print its URL."""
        if not self.serves:
            return
        from .server import ViewerServer
        ports = _ports(self.args.rerun_port, self.args.rerun_web_port)
        self.server = ViewerServer(*ports, nice=VIEWER_NICE).start()
        print(f"copd-twin: live view at {self.server.web_url}", file=out, flush=True)

    def node_parameters(self) -> dict:
        """ROS parameters of the viz node."""
        a = self.args
        out = {"rerun_connect": a.rerun_connect or (self.server.grpc_url if self.server else ""),
               "rerun_save": str(Path(a.rerun_save).resolve()) if a.rerun_save else ""}
        if a.viz_rate is not None:
            out["rate_hz"] = float(a.viz_rate)
        return out

    def linger(self, out=sys.stdout) -> None:
        """After the run: on a terminal, keep serving the viewer until Ctrl-C."""
        if self.server is None or not self.server.running() or not sys.stdin.isatty():
            return
        print(f"copd-twin: run finished; the live view stays at {self.server.web_url} "
              f"(Ctrl-C to stop)", file=out, flush=True)
        try:
            while self.server.running():
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()


# --- copd-twin simulate / spirometry: the in-process run into a recording ----------------------
def add_trace_arguments(parser: argparse.ArgumentParser) -> None:
    """``--rerun-save FILE.rrd`` for the in-process commands (simulate, spirometry)."""
    parser.add_argument("--rerun-save", default=None, metavar="FILE.rrd",
                        help="also write the run to a Rerun recording (copd-twin view FILE.rrd)")


def save_trace_if_asked(trace, args) -> None:
    """After an in-process run: write ``trace`` to ``args.rerun_save`` if it was given."""
    path = getattr(args, "rerun_save", None)
    if not path:
        return
    if not path.endswith(".rrd") or Path(path).exists():
        raise ValueError(f"--rerun-save {path}: a new .rrd file name is required")
    from .recordings import save_trace
    save_trace(trace, path)


# --- copd-twin view ---------------------------------------------------------------------------
def add_view_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``view`` sub-command to the copd-twin CLI's subparsers."""
    p = subparsers.add_parser(
        "view", help="open a recording (.rrd, or a twin's .mcap) in the Rerun viewer",
        description="Serve the Rerun web viewer on 127.0.0.1 with a saved .rrd recording, or "
                    "replay a rosbag2 .mcap recording of the twin (copd-twin launch --record) "
                    "into it. Prints the viewer URL and serves until Ctrl-C.")
    p.add_argument("file", metavar="FILE", help="a .rrd or .mcap file")
    p.add_argument("--save", default=None, metavar="OUT.rrd",
                   help=".mcap: write the replay to this .rrd file (and do not serve unless "
                        "--serve)")
    p.add_argument("--serve", action="store_true", help="with --save: serve the viewer too")
    p.add_argument("--namespace", default=None, metavar="NS",
                   help=".mcap: namespace of the twin in the bag (default: detected)")
    p.add_argument("--rerun-port", type=int, default=None, metavar="PORT",
                   help=f"gRPC port on 127.0.0.1 (default {GRPC_PORT}, or any free port if "
                        f"it is taken; 0: any free)")
    p.add_argument("--rerun-web-port", type=int, default=None, metavar="PORT",
                   help=f"web viewer port on 127.0.0.1 (default {WEB_PORT}, or any free port "
                        f"if it is taken; 0: any free)")
    p.add_argument("--viz-rate", type=float, default=None, metavar="HZ",
                   help=".mcap: display rate of waveforms (default 50; 0: every sample)")
    p.set_defaults(func=cmd_view)
    return p


def _serve_until_interrupted(server, out) -> None:
    print(f"copd-twin view: serving {server.web_url} (Ctrl-C to stop)", file=out, flush=True)
    try:
        while server.running():
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass


def send_rrd(server, path: Path) -> None:
    """The recordings and blueprint of the .rrd file ``path`` sent to ``server``'s gRPC proxy
    (which keeps them for the viewers that connect). Not ``rerun FILE.rrd``: a server given a
    file spins a core for as long as it runs (rerun 0.41, measured: 1.0 core idle)."""
    import rerun as rr
    from .recordings import APPLICATION_ID
    rec = rr.RecordingStream(APPLICATION_ID)
    rec.connect_grpc(server.grpc_url)
    rr.log_file_from_path(path, recording=rec)
    rec.flush()
    rr.disconnect(recording=rec)


def cmd_view(args, out=sys.stdout) -> int:
    from ..streams.bagfile import unfinished_segment
    path = unfinished_segment(Path(args.file))       # a killed recorder's FILE.part/
    if not path.is_file():
        raise ValueError(f"{args.file}: no such file")
    suffix = path.suffix.lower()
    if suffix not in (".rrd", ".mcap"):
        raise ValueError(f"{args.file}: expected a .rrd or .mcap file")
    if args.save and (not args.save.endswith(".rrd") or Path(args.save).exists()):
        raise ValueError(f"--save {args.save}: a new .rrd file name is required")
    from .server import ViewerServer
    ports = _ports(args.rerun_port, args.rerun_web_port)
    if suffix == ".rrd":
        with ViewerServer(*ports) as server:
            send_rrd(server, path)
            _serve_until_interrupted(server, out)
        return 0
    import rerun as rr
    from .logger import TwinLogger
    from .recordings import open_recording, replay_mcap
    server = None
    if not args.save or args.serve:
        server = ViewerServer(*ports).start()
    try:
        rec = open_recording(connect=server.grpc_url if server else None, save=args.save)
        kw = {} if args.viz_rate is None else {"rate_hz": args.viz_rate}
        log = TwinLogger(rec, **kw)
        n = replay_mcap(str(path), log, args.namespace,
                        warn=lambda line: print(f"copd-twin view: {line}", file=out, flush=True))
        log.close()
        rr.disconnect(recording=rec)
        print(f"copd-twin view: replayed {n} messages of {path}" +
              (f" into {args.save}" if args.save else ""), file=out, flush=True)
        if server is not None:
            _serve_until_interrupted(server, out)
    finally:
        if server is not None:
            server.stop()
    return 0
