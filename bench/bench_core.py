"""Benchmark of the numerical core: 1000 s of healthy physiology, closed loop, one core.

Prints the composed loop's speed (x real time) as the median of repeated runs, and, measured in
the same process, the baseline of the same loop with trace recording and the reference solver
(if available) for a shorter span. Target (issue): >= 500 x real time.

    .venv/bin/python bench/bench_core.py [--sim 1000] [--repeat 3]
"""

import argparse
import os
import statistics
import time

from copd_twin.model.loop import ClosedLoop


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def cpu_timed(fn) -> float:
    """CPU seconds of this process: less sensitive than wall time to a loaded machine."""
    t = time.process_time()
    fn()
    return time.process_time() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", type=float, default=1000.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--reference", type=float, default=100.0,
                    help="simulated seconds for the reference solver (0 = skip)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})   # one core

    ClosedLoop().run(5.0, record=False)                                  # compile / load cache
    loop = [timed(lambda: ClosedLoop().run(args.sim, record=False)) for _ in range(args.repeat)]
    rec = [timed(lambda: ClosedLoop().run(args.sim, record=True)) for _ in range(args.repeat)]
    cpu = [cpu_timed(lambda: ClosedLoop().run(args.sim, record=False))
           for _ in range(args.repeat)]
    m_loop, m_rec, m_cpu = statistics.median(loop), statistics.median(rec), statistics.median(cpu)
    print(f"composed loop, {args.sim:g} s simulated, median of {args.repeat}: "
          f"{m_loop:.3f} s wall = {args.sim / m_loop:.0f} x real time (target >= 500)")
    print(f"  CPU time of the same run: {m_cpu:.3f} s = {args.sim / m_cpu:.0f} x real time "
          f"(wall/CPU {m_loop / m_cpu:.2f}: above 1 means the machine was busy; load "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"  with full trace recording: {m_rec:.3f} s = {args.sim / m_rec:.0f} x real time "
          f"(ratio {m_rec / m_loop:.2f})")
    if args.reference > 0:
        try:
            from copd_twin.model.reference import reference_run
        except ImportError:
            print("  reference solver: not available")
            return
        from copd_twin.model.params import Params
        from copd_twin.model.scenario import Scenario
        reference_run(Params(), Scenario(duration=5.0), 5.0)                # compile
        t_ref = timed(lambda: reference_run(Params(), Scenario(duration=args.reference),
                                            args.reference))
        per_s_loop = m_loop / args.sim
        print(f"reference solver (DOPRI5, rtol 1e-7), {args.reference:g} s simulated: "
              f"{t_ref:.2f} s wall = {args.reference / t_ref:.1f} x real time; "
              f"composed loop is {t_ref / args.reference / per_s_loop:.0f} x faster")


if __name__ == "__main__":
    main()
