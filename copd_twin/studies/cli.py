"""``copd-twin study NAME [--out DIR] [--jobs N] [--json] ...``: run studies, write a report.

``add_study_parser(subparsers)`` adds the ``study`` sub-command to the ``copd-twin`` parser;
``python -m copd_twin.studies NAME ...`` runs it on its own.
"""

from __future__ import annotations

import datetime
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from . import STUDIES
from .report import Report, pyplot, strip_bulk
from .runner import Scheduler, code_version, default_cache_dir, default_jobs, run_tasks
from .targets import COMPARISON_COLUMNS, comparisons

if TYPE_CHECKING:
    from .cases import Protocol

CHOICES = [*STUDIES, "all"]


def run_studies(names, protocol: Protocol | None = None, options: dict | None = None,
                jobs: int | None = None, cache_dir=None, progress: bool = True,
                scheduler: Scheduler | None = None):
    """Run the named studies' tasks together in one pool (or on the Dask cluster of
    ``scheduler``); return (summaries, timings, wall)."""
    from .cases import Protocol           # the model: loaded when a study runs, not for --help
    protocol = protocol or Protocol()
    options = options or {}
    modules = [STUDIES[n] for n in names]
    lists = [m.tasks(protocol, options) for m in modules]
    t0 = time.perf_counter()
    results, timings = run_tasks([t for tl in lists for t in tl], jobs, cache_dir, progress,
                                 desc="+".join(names), scheduler=scheduler)
    wall = time.perf_counter() - t0
    summaries, i = {}, 0
    for m, tl in zip(modules, lists):
        summaries[m.NAME] = m.summarize(protocol, options, results[i:i + len(tl)])
        i += len(tl)
    return summaries, timings, wall


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


TIMING_COLUMNS = [("label", "task"), ("kind", "kind"), ("cached", "cached"),
                  ("wall_s", "wall this run [s]", 2), ("computed_wall_s", "wall computed [s]", 2),
                  ("simulated_s", "simulated [s]", 0), ("speed", "x real time", 0)]


def timing_rows(timings) -> list:
    rows = []
    for t in timings:
        row = dict(vars(t))
        row["speed"] = (t.simulated_s / t.computed_wall_s
                        if t.computed_wall_s > 0 and t.simulated_s > 0 else None)
        rows.append(row)
    return rows


def write_report(out, summaries: dict, timings, wall: float, protocol: Protocol,
                 jobs) -> Path:
    """``jobs``: the worker count, or a text naming where the cases ran."""
    workers = jobs if isinstance(jobs, str) else f"{jobs} worker(s)"
    report = Report(out, "copd_twin: studies of Kurian et al. (ACS Omega 2023)")
    comp = comparisons(summaries)
    n_match = sum(r["status"] == "match" for r in comp)
    n_miss = sum(r["status"] == "miss" for r in comp)
    meta = {"created": datetime.datetime.now().isoformat(timespec="seconds"),
            "git_commit": _git_commit(), "code_version": code_version(),
            "studies": list(summaries), "quick": protocol.quick, "jobs": jobs,
            "wall_s": wall, "protocol": protocol.to_dict()}
    quick = ("\n\n**Quick mode**: runs shortened (see the protocol in results.json); the "
             "numbers are a smoke test, not the paper's protocol." if protocol.quick else "")
    report.header.append(
        f"Generated {meta['created']} from commit {meta['git_commit']} (model code "
        f"{meta['code_version'][:12]}), studies: {', '.join(summaries)}; {workers}, "
        f"{wall:.1f} s wall.{quick}\n")
    report.section("Results beside the paper", (
        f"Each result beside the paper's value (PAPER_TARGETS.md of the project) and its "
        f"tolerance: **{n_match} match, {n_miss} miss**, "
        f"{sum(r['status'] == 'info' for r in comp)} for reference only."))
    if comp:
        report.table("paper_comparison", comp, COMPARISON_COLUMNS + [("note", "note")])
        misses = [r for r in comp if r["status"] == "miss"]
        if misses:
            report.add("Outside the tolerance:\n\n" + "\n".join(
                f"- {r['group']}: {r['quantity']}: ours {_v(r['ours'])} vs paper "
                f"{r['paper']} ({r['tolerance']}){'; ' + r['note'] if r['note'] else ''}"
                for r in misses))
    for name, summary in summaries.items():
        STUDIES[name].render(summary, report)
    rows = timing_rows(timings)
    report.section("Timings", f"{len(rows)} tasks, {sum(r['cached'] for r in rows)} from the "
                   f"cache; total wall {wall:.1f} s with {workers}.")
    report.table("timings", rows, TIMING_COLUMNS)
    computed = rows
    if computed:
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(8, 0.22 * len(computed) + 1.2))
        ys = range(len(computed))
        ax.barh(list(ys), [r["computed_wall_s"] for r in computed],
                color=["0.6" if r["cached"] else "tab:blue" for r in computed])
        ax.set_yticks(list(ys))
        ax.set_yticklabels([r["label"] for r in computed], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel("wall time of the computation [s] (grey: from the cache in this run)")
        fig.tight_layout()
        report.figure("timings", fig, "Wall time per task")
    report.results = {"meta": meta, "paper_comparison": comp, "studies": summaries,
                      "timings": rows}
    return report.write()


def _v(x):
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def writable_folder(path, option: str) -> None:
    """``path`` exists as a writable folder (made if missing), or ValueError naming ``option``."""
    import os
    try:
        Path(path).mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{option} {path}: not a usable folder ({e.strerror or e})") from None
    if not os.access(path, os.W_OK):
        raise ValueError(f"{option} {path}: the folder is not writable")


def execution(args):
    """(jobs, cache folder, scheduler, workers text) of the runner options of ``args``."""
    jobs = default_jobs() if args.jobs is None else args.jobs
    if jobs < 1:
        raise ValueError(f"--jobs {args.jobs}: at least 1")
    cache = None if args.no_cache else (args.cache or default_cache_dir())
    if cache is not None:
        writable_folder(cache, "--cache")
    if args.scheduler and args.scheduler_file:
        raise ValueError("give --scheduler or --scheduler-file, not both")
    scheduler = None
    if args.scheduler or args.scheduler_file:
        scheduler = Scheduler(address=args.scheduler, file=args.scheduler_file)
    return jobs, cache, scheduler, (f"Dask cluster {scheduler}" if scheduler
                                    else f"{jobs} worker(s)")


def add_execution_arguments(p) -> None:
    """The runner options: --jobs, --cache, --no-cache, --scheduler, --scheduler-file."""
    p.add_argument("--jobs", type=int, default=None,
                   help=f"worker processes (default: all cores, here {default_jobs()})")
    p.add_argument("--cache", default=None,
                   help=f"cache folder (default {default_cache_dir()})")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the cases on this Dask scheduler's cluster instead of local "
                        "processes (results come back into the local cache)")
    p.add_argument("--scheduler-file", default=None, metavar="FILE",
                   help="the same, the scheduler named by a Dask scheduler file")


def cmd_study(args) -> int:
    names = list(STUDIES) if args.name == "all" else [args.name]
    from .cases import Protocol
    protocol = Protocol.reduced() if args.quick else Protocol()
    jobs, cache, scheduler, workers = execution(args)
    out = args.out or ("study_report" if args.name == "all" else None)
    if out:                      # before the computation, which a bad folder would waste
        writable_folder(out, "--out")
    options = {"presets": args.preset} if args.preset else {}
    summaries, timings, wall = run_studies(names, protocol, options, jobs, cache,
                                           progress=not args.quiet, scheduler=scheduler)
    path = write_report(out, summaries, timings, wall, protocol, workers) if out else None
    if args.json:
        print(json.dumps({"studies": strip_bulk(summaries),
                          "paper_comparison": comparisons(summaries),
                          "timings": timing_rows(timings), "wall_s": wall,
                          "report": str(path) if path else None}, default=str))
    else:
        for name, summary in summaries.items():
            print(STUDIES[name].text(summary))
            print()
        comp = comparisons(summaries)
        if comp:
            from .report import table_text
            print("Beside the paper (PAPER_TARGETS.md):")
            print(table_text(comp, COMPARISON_COLUMNS))
        n_cached = sum(t.cached for t in timings)
        print(f"\n{len(timings)} tasks ({n_cached} from the cache) in {wall:.1f} s with "
              f"{workers}" + (f"; report: {path}" if path else ""))
    return 0


def add_study_parser(subparsers):
    """Add ``study`` to an argparse sub-parsers object (of the ``copd-twin`` command)."""
    p = subparsers.add_parser(
        "study", help=f"run a study ({', '.join(CHOICES)})",
        description="Run a study of the paper in parallel, with cached results, and report "
        "it beside the paper's values. `all` writes a report folder (Markdown, PNG, CSV, JSON).")
    p.add_argument("name", choices=CHOICES, help="which study ('all': every one, and a report)")
    p.add_argument("--out", default=None, help="write a report folder (md, png, csv, json) "
                   "to DIR (default for 'all': ./study_report)")
    add_execution_arguments(p)
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--quick", action="store_true",
                   help="reduced study: runs a tenth as long or less (smoke test, CI)")
    p.add_argument("--preset", action="append", default=None,
                   help="hypoxia, hypercapnia: preset(s) to run (repeatable; default healthy, "
                        "and copd-all for hypercapnia)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_study)
    return p


def _cmd_cohort(args) -> int:
    from .cohort import cmd_cohort       # loaded only when it runs
    return cmd_cohort(args)


def add_cohort_parser(subparsers):
    """Add ``cohort`` to an argparse sub-parsers object (of the ``copd-twin`` command)."""
    p = subparsers.add_parser(
        "cohort", help="a virtual cohort: N patients drawn from parameter distributions",
        description="Draw N virtual patients from the parameter distributions of COHORT.yaml, "
        "run each through its scenario (in parallel and cached, or on a Dask cluster), and "
        "report the distributions, alerts and GOLD grades (Markdown, PNG, CSV, parquet).")
    p.add_argument("file", help="the cohort YAML (example: config/cohort_flight.yaml)")
    p.add_argument("--n", type=int, default=None, help="patients (overrides the file's n)")
    p.add_argument("--seed", type=int, default=None, help="seed (overrides the file's seed)")
    p.add_argument("--out", default=None, help="report folder (default ./cohort_report)")
    add_execution_arguments(p)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_cohort)
    return p


def main(argv=None) -> int:
    import argparse
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] != ["study"]:
        argv = ["study", *argv]
    parser = argparse.ArgumentParser(prog="python -m copd_twin.studies")
    add_study_parser(parser.add_subparsers(dest="command", required=True))
    from ..commands import run_command
    return run_command(parser.parse_args(argv), "copd-twin study")
