"""Realtime benchmark: the twin paced at rate 1.0 for 10 minutes (issue target: no deadline
miss, /clock jitter p99 under 5 ms).

Starts `copd-twin launch --mode realtime --rate 1` (all nodes, no viz) in a namespace of its
own, subscribes to its /clock from this process and time-stamps every message on arrival.
Prints the late windows the coordinator counted, the jitter of the /clock period (|arrival
interval - clock_period|) and of the clock against the wall (arrival time - sim time / rate,
minus its median), p50 / p99 / max.

    .venv/bin/python bench/bench_realtime.py [--duration 600] [--rate 1]
"""

import argparse
import os
import re
import subprocess
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

LATE = re.compile(r"late windows: (\d+)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="sim seconds")
    ap.add_argument("--rate", type=float, default=1.0)
    args = ap.parse_args()
    ns = f"rt{os.getpid()}"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))
    os.environ.update(env)

    rclpy.init()
    node = rclpy.create_node("realtime_probe")
    arrivals = []
    node.create_subscription(
        Clock, f"/{ns}/clock",
        lambda m: arrivals.append((time.monotonic(), m.clock.sec + m.clock.nanosec * 1e-9)),
        QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [rclpy.spin_once(node, timeout_sec=0.05)
                                               for _ in iter(stop.is_set, True)], daemon=True)
    spinner.start()
    cmd = [sys.executable, "-m", "copd_twin.launch", "--mode", "realtime", "--rate",
           str(args.rate), "--duration", str(args.duration), "--namespace", ns, "--no-viz"]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    stop.set()
    spinner.join(timeout=2)
    node.destroy_node()
    rclpy.try_shutdown()
    late = LATE.search(res.stdout)
    if res.returncode != 0 or not late:
        sys.exit(f"realtime run failed (exit {res.returncode}):\n{res.stdout[-3000:]}"
                 f"{res.stderr[-2000:]}")
    a = np.array([x for x in arrivals if x[1] > 0.0])
    period = 0.01                                  # the coordinator's clock_period default
    jitter = np.abs(np.diff(a[:, 0]) - period) * 1e3
    lag = (a[:, 0] - a[:, 1] / args.rate)
    lag = np.abs(lag - np.median(lag)) * 1e3

    def q(v):
        return f"p50 {np.percentile(v, 50):.2f}, p99 {np.percentile(v, 99):.2f}, " \
               f"max {v.max():.2f} ms"
    print(f"realtime x{args.rate:g}, {args.duration:g} s sim, load {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores: late windows {late.group(1)} (target 0)")
    print(f"  /clock messages received: {len(a)}; period jitter {q(jitter)} (target p99 < 5)")
    print(f"  clock vs wall deviation {q(lag)}")


if __name__ == "__main__":
    main()
