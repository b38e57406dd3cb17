"""Benchmark of ``copd-twin study all`` end to end: every study, report included.

Runs with an empty cache (everything computed, ``--jobs`` workers), prints the total and the
per-task wall times, then reruns on the now-filled cache (everything found) and prints that.
Target (issue): the cold run under 5 minutes on the 2-core machine.

    .venv/bin/python bench/bench_studies.py [--jobs N] [--quick] [--out DIR] [--cache DIR]
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

from copd_twin.studies import STUDIES
from copd_twin.studies.cases import Protocol
from copd_twin.studies.cli import run_studies, timing_rows, write_report
from copd_twin.studies.runner import default_jobs

TARGET_S = 300.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=default_jobs())
    ap.add_argument("--quick", action="store_true", help="the reduced study (CI smoke size)")
    ap.add_argument("--out", default=None, help="report folder (default: a temporary one)")
    ap.add_argument("--cache", default=None,
                    help="cache folder (default: a new empty temporary one = a cold run)")
    args = ap.parse_args()
    protocol = Protocol.reduced() if args.quick else Protocol()
    with tempfile.TemporaryDirectory(prefix="bench-studies-") as tmp:
        cache = Path(args.cache) if args.cache else Path(tmp) / "cache"
        out = Path(args.out) if args.out else Path(tmp) / "report"
        t0 = time.perf_counter()
        summaries, timings, wall = run_studies(list(STUDIES), protocol, jobs=args.jobs,
                                               cache_dir=cache, progress=True)
        t_report = time.perf_counter()
        write_report(out, summaries, timings, wall, protocol, args.jobs)
        total = time.perf_counter() - t0
        report_s = time.perf_counter() - t_report
        rows = timing_rows(timings)
        print(f"copd-twin study all{' --quick' if args.quick else ''}, {args.jobs} worker(s):")
        print(f"  {'task':<42} {'cached':>6} {'wall [s]':>9} {'sim [s]':>8} {'x real':>7}")
        for r in rows:
            speed = f"{r['speed']:.0f}" if r["speed"] else "-"
            print(f"  {r['label']:<42} {'yes' if r['cached'] else 'no':>6} "
                  f"{r['computed_wall_s']:9.2f} {r['simulated_s']:8.0f} {speed:>7}")
        cpu = sum(r["computed_wall_s"] for r in rows if not r["cached"])
        sim = sum(r["simulated_s"] for r in rows if not r["cached"])
        print(f"  sum of task wall times {cpu:.1f} s (parallel efficiency "
              f"{cpu / max(wall, 1e-9) / args.jobs:.0%} on {args.jobs} workers); "
              f"{sim:.0f} s simulated")
        print(f"simulations {wall:.1f} s + report {report_s:.1f} s = total {total:.1f} s "
              f"(target < {TARGET_S:.0f} s: {'met' if total < TARGET_S else 'MISSED'})")
        t1 = time.perf_counter()
        summaries, timings, wall2 = run_studies(list(STUDIES), protocol, jobs=args.jobs,
                                                cache_dir=cache, progress=False)
        write_report(out, summaries, timings, wall2, protocol, args.jobs)
        warm = time.perf_counter() - t1
        print(f"rerun on the filled cache: {sum(t.cached for t in timings)}/{len(timings)} "
              f"tasks found, simulations {wall2:.2f} s, total with the report {warm:.1f} s")
        print(f"report: {out / 'report.md'}" + (" (temporary)" if not args.out else ""))
        return 0 if total < TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
