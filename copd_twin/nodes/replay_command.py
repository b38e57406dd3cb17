"""``copd-twin replay FILE``: a recording as live measurement streams, on the twin's clock.

The command (parser, checks, summary) lives here, beside the node that runs it
(:mod:`copd_twin.nodes.replay_node`, imported only when it runs, so ``copd-twin --help`` loads
no ROS). The file (CSV with ``--map``, WFDB, rosbag2 MCAP/SQLite3) is read and validated first
(:func:`copd_twin.streams.sources.load_recording`); only accepted values are published, on
``<NS>/measured/<device>``, and what was rejected is counted on ``<NS>/diagnostics`` (and
printed). Reading i, at ``t_i`` seconds from the file's start, is published when the clock
reaches ``T0 + t_i / rate`` and stamped with that time; ``T0`` is the clock when the replay
starts (``--start`` to choose it, ``--align keep`` to keep the file's own times, e.g. a
monitoring session recorded in sim time).

``--clock sim`` follows the twin's ``/clock`` (remapped into NS as the launcher does), so a
replay runs as fast as the twin does (lockstep or realtime x rate); ``--clock wall`` paces by
the wall clock; ``auto`` (default) takes sim if a /clock arrives within ``--wait`` seconds.
``--check`` only reads and validates the file and prints the counts (no ROS).
"""

from __future__ import annotations

import argparse
import json
import math
import sys


def add_replay_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``replay`` sub-command to an argparse ``subparsers`` of the copd-twin CLI."""
    p = subparsers.add_parser(
        "replay", help="replay a recording (CSV, WFDB, MCAP) as measurement streams",
        description="Publish a recording's validated measurements on <NS>/measured/*, paced "
                    "by the twin's sim clock (or the wall clock).")
    p.add_argument("file", metavar="FILE",
                   help="CSV (.csv), WFDB record (.hea), rosbag2 (.mcap, .db3 or folder)")
    p.add_argument("--map", default=None, metavar="MAP.yaml",
                   help="CSV/WFDB mapping: columns -> signals, units, time base "
                        "(see copd_twin/streams/sources.py)")
    p.add_argument("--rate", type=float, default=1.0, metavar="R",
                   help="recording seconds per clock second (default 1; 60 plays a "
                        "one-per-minute record at one sample per second)")
    p.add_argument("--namespace", default="", metavar="NS",
                   help="the patient's (twin's) namespace; /clock is taken from /NS/clock")
    p.add_argument("--clock", choices=("auto", "sim", "wall"), default="auto",
                   help="follow the twin's /clock (sim), the wall clock, or auto (default)")
    p.add_argument("--wait", type=float, default=5.0, metavar="S",
                   help="wall s to wait for /clock (auto, sim) and for the reader (5)")
    p.add_argument("--reader", default="observer", metavar="NODE",
                   help="wait (up to --wait) until this node reads every topic before "
                        "publishing ('' = any subscriber; default observer)")
    p.add_argument("--start", type=float, default=None, metavar="T",
                   help="clock time [s] of the recording's start (default: now)")
    p.add_argument("--align", choices=("now", "keep"), default="now",
                   help="keep: stamp readings with the file's own times (rate 1)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="replay only the first S seconds of the recording")
    p.add_argument("--idle-timeout", type=float, default=30.0, metavar="S",
                   help="sim clock: give up after S wall seconds without clock progress (30)")
    p.add_argument("--check", action="store_true",
                   help="only read and validate the file, print the counts, publish nothing")
    p.add_argument("--json", action="store_true", help="with --check: print one JSON object")
    p.set_defaults(func=cmd_replay)
    return p


FLOAT_OPTIONS = ("rate", "start", "wait", "duration", "idle_timeout")


def check_args(args) -> None:
    from ..streams.topics import check_namespace
    for name in FLOAT_OPTIONS:      # argparse's float() takes 'nan' and 'inf'
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise ValueError(f"--{name.replace('_', '-')} must be a finite number, got {v:g}")
    if not args.rate > 0:
        raise ValueError(f"--rate must be positive, got {args.rate:g}")
    if args.align == "keep" and (args.rate != 1.0 or args.start is not None):
        raise ValueError("--align keep keeps the file's times: no --rate or --start with it")
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration:g}")
    if not args.wait >= 0:
        raise ValueError(f"--wait must be >= 0, got {args.wait:g}")
    if not args.idle_timeout > 0:
        raise ValueError(f"--idle-timeout must be positive, got {args.idle_timeout:g}")
    check_namespace(args.namespace)          # before rclpy, whose RCLError is a traceback


def summary(rec) -> dict:
    snap = rec.counts.snapshot()
    return {"file": rec.path, "kind": rec.kind, "readings": len(rec.readings),
            "span_s": (rec.readings[-1].t if rec.readings else 0.0), **snap}


def cmd_replay(args) -> int:
    from ..streams.sources import load_recording
    check_args(args)
    rec = load_recording(args.file, args.map)
    if args.duration is not None:
        rec.readings = [r for r in rec.readings if r.t <= args.duration]
    info = summary(rec)
    if args.check:
        if args.json:
            print(json.dumps(info))
        else:
            print_summary(info, sys.stdout)
        return 0
    print_summary(info, sys.stderr)
    from .replay_node import run_replay
    return run_replay(rec, args)


def print_summary(info: dict, out) -> None:
    print(f"{info['file']}: {info['kind']}, {info['readings']} readings over "
          f"{info['span_s']:.0f} s", file=out)
    for sig in sorted(set(info["accepted"]) | set(info["rejected"])):
        rej = info["rejected"].get(sig, {})
        flags = info["flagged"].get(sig, {})
        line = f"  {sig:<17} {info['accepted'].get(sig, 0):7d} accepted"
        if rej:
            line += ", rejected " + ", ".join(f"{k} {v}" for k, v in sorted(rej.items()))
        if flags:
            line += ", flagged " + ", ".join(f"{k} {v}" for k, v in sorted(flags.items()))
        print(line, file=out)
    for src, notes in info["notes"].items():
        print(f"  {src}: " + ", ".join(f"{k} ({v})" for k, v in sorted(notes.items())), file=out)
