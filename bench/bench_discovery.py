"""DDS discovery against the number of participants (issue 14 item 2: "DDS discovery with
hundreds of participants: measure it").

A fleet hosted ``by-kind`` has one participant per container whatever its size; a solo layout
has about seven per patient. This benchmark asks what hundreds of participants would cost on
this machine, apart from the twin: N participants (one rclpy context each, one node with one
publisher and one subscriber on a shared topic), spread over a few worker processes, all
started at once. Discovery of a participant is complete when its node's graph holds all N
publishers of the topic. Printed per N: the time until the median and the last participant
knew all the others, the CPU the workers spent meanwhile (cores), and the memory per
participant (RSS of the workers, over N).

    ROS_DOMAIN_ID=100 .venv/bin/python -u bench/bench_discovery.py [--sizes 25,50,100]
        [--workers 8] [--timeout 200]   (400 participants: ~10 min and a flood of Fast DDS errors)
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import time

TOPIC = "/bench_discovery"


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def worker(index, count, total, t0, timeout, out, release) -> None:
    """``count`` participants in this process; reports when each knew all ``total``, then
    holds them up until every worker has reported (an early exit would remove publishers
    the others are still counting)."""
    import rclpy
    from diagnostic_msgs.msg import KeyValue
    from rclpy.context import Context

    nodes = []
    for k in range(count):
        ctx = Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node(f"p{index}_{k}", context=ctx)
        node.create_publisher(KeyValue, TOPIC, 10)
        node.create_subscription(KeyValue, TOPIC, lambda _m: None, 10)
        nodes.append((ctx, node))
    built = time.monotonic() - t0
    done = [None] * count
    while None in done and time.monotonic() - t0 < timeout:
        for k, (_, node) in enumerate(nodes):
            if done[k] is None and node.count_publishers(TOPIC) >= total:
                done[k] = time.monotonic() - t0
        time.sleep(0.05)
    out.put({"done": done, "built": built, "cpu": time.process_time(), "rss": _rss_mb()})
    release.wait(timeout + 120)
    for ctx, node in nodes:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def measure(n: int, workers: int, timeout: float) -> dict:
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    release = ctx.Event()
    counts = [n // workers + (1 if i < n % workers else 0) for i in range(workers)]
    counts = [c for c in counts if c]
    t0 = time.monotonic()
    procs = [ctx.Process(target=worker, args=(i, c, n, t0, timeout, out, release))
             for i, c in enumerate(counts)]
    for p in procs:
        p.start()
    reports = [out.get(timeout=timeout + 120) for _ in procs]
    release.set()
    for p in procs:
        p.join(60)
        if p.is_alive():
            p.kill()
    times = [t for r in reports for t in r["done"]]
    found = [t for t in times if t is not None]
    wall = max(found) if found else float("nan")
    return {"participants": n, "workers": len(procs), "discovered": len(found),
            "built_s": max(r["built"] for r in reports),
            "median_s": statistics.median(found) if found else float("nan"),
            "last_s": wall if len(found) == n else float("inf"),
            "cores": sum(r["cpu"] for r in reports) / wall if found else float("nan"),
            "mb_per_participant": sum(r["rss"] for r in reports) / n}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="25,50,100")
    ap.add_argument("--workers", type=int, default=8)
    ap.add_argument("--timeout", type=float, default=200.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"DDS discovery benchmark: {os.cpu_count()} cores, ROS_DOMAIN_ID "
          f"{os.environ.get('ROS_DOMAIN_ID', '0')}, {args.workers} worker processes", flush=True)
    print(f"{'participants':>12} {'built s':>8} {'median s':>9} {'last s':>8} {'found':>6} "
          f"{'cores':>6} {'MB/participant':>15}", flush=True)
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        r = measure(n, args.workers, args.timeout)
        rows.append(r)
        print(f"{n:>12} {r['built_s']:>8.1f} {r['median_s']:>9.1f} {r['last_s']:>8.1f} "
              f"{r['discovered']:>6} {r['cores']:>6.2f} {r['mb_per_participant']:>15.1f}",
              flush=True)
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
