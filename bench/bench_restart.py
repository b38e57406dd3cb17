"""A node killed -9 and started again: how long until it hears every peer, and how often it
hears nothing at all (copd_twin.nodes.dds; CI saw a restarted sensor never take its next input).

Six publishers send a small reliable message every 2 ms each (as a twin's peers keep its
links busy). A subscriber to all six starts, hears them, is killed -9 at a random moment and
is started again: a new DDS participant with the dead one's participant id, hence its ports.
Per restart: the wall time from its start until a message from every publisher arrived;
``deaf`` when that took longer than ``--deaf`` s (it is killed then and the next trial starts).
Two set-ups, in the same run, on one machine:

- ``fast-dds defaults``: shared memory and UDP, the 20 s lease, restarted at once (the
  baseline: the supervisor of stop 27 restarted after 0.5 s);
- ``supervised``: the environment of ``nodes.dds.supervised_env`` (UDP, a 5 s lease) and a
  restart after ``launch.restart_delay(0)`` (the lease, then the back-off).

    .venv/bin/python -u bench/bench_restart.py [--trials 30] [--deaf 20] [--domain 88]
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from copd_twin.launch import restart_delay  # noqa: E402
from copd_twin.nodes import dds  # noqa: E402

PEERS = 6
COMMON = """
import sys, time, rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from std_msgs.msg import UInt64
rclpy.init()
QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_LAST)
"""
PUBLISHER = COMMON + """
node = Node('peer' + sys.argv[1])
pub = node.create_publisher(UInt64, 'bench_restart_' + sys.argv[1], QOS)
node.create_subscription(UInt64, 'bench_restart_back', lambda m: None, QOS)
count = [0]
def tick():
    count[0] += 1
    pub.publish(UInt64(data=count[0]))
node.create_timer(0.002, tick)
rclpy.spin(node)
"""
SUBSCRIBER = COMMON + """
node = Node('listener')
heard, t0 = set(), time.monotonic()
def on(i):
    def cb(msg):
        if i not in heard:
            heard.add(i)
            if len(heard) == int(sys.argv[1]):
                print(f'ALL {time.monotonic() - t0:.3f}', flush=True)
    return cb
subs = [node.create_subscription(UInt64, f'bench_restart_{i}', on(i), QOS)
        for i in range(int(sys.argv[1]))]
back = node.create_publisher(UInt64, 'bench_restart_back', QOS)
node.create_timer(0.002, lambda: back.publish(UInt64(data=1)))
rclpy.spin(node)
"""


def heard_all_after(env: dict, deaf: float) -> float | None:
    """Start the subscriber; seconds until it heard all peers (None: not within ``deaf``).
    It is then killed -9 at a random moment of the next second."""
    proc = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, str(PEERS)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    os.set_blocking(proc.stdout.fileno(), False)
    got, out, deadline = None, "", time.monotonic() + deaf
    while got is None and time.monotonic() < deadline:
        out += (proc.stdout.read() or b"").decode()
        if "ALL " in out:
            got = float(out.split("ALL ")[1].split()[0])
        time.sleep(0.02)
    time.sleep(random.random())
    proc.kill()
    proc.wait()
    return got


def run(name: str, env: dict, pause: float, trials: int, deaf: float) -> dict:
    peers = [subprocess.Popen([sys.executable, "-c", PUBLISHER, str(i)], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for i in range(PEERS)]
    try:
        times = []
        for _ in range(trials):
            times.append(heard_all_after(env, deaf))
            time.sleep(pause)
    finally:
        for p in peers:
            p.kill()
            p.wait()
    heard = sorted(t for t in times if t is not None)
    res = {"name": name, "trials": trials, "deaf": trials - len(heard),
           "p50": statistics.median(heard) if heard else float("nan"),
           "p90": heard[int(0.9 * (len(heard) - 1))] if heard else float("nan")}
    print(f"{name:18s} {trials:3d} restarts (pause {pause:g} s): deaf > {deaf:g} s: "
          f"{res['deaf']:2d}; heard all after p50 {res['p50']:.2f} s, p90 {res['p90']:.2f} s",
          flush=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--deaf", type=float, default=20.0, help="s without every peer: deaf")
    ap.add_argument("--domain", type=int, default=88)
    a = ap.parse_args()
    base = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/"),
            "ROS_DOMAIN_ID": str(a.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with tempfile.TemporaryDirectory() as folder:
        baseline = run("fast-dds defaults", base, 0.0, a.trials, a.deaf)
        ours = run("supervised", dds.supervised_env(base, folder), restart_delay(0),
                   a.trials, a.deaf)
    print(f"deaf restarts: {baseline['deaf']} of {a.trials} -> {ours['deaf']} of {a.trials}; "
          f"median time to hear all, supervised / baseline: "
          f"{ours['p50'] / baseline['p50']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
