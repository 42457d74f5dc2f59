"""``kafsim test``: run the scenario files that carry ``[[expect]]`` as a test suite (a CI gate).

Finds the scenario files with ``[[expect]]`` under PATH ... (default: ./scenarios if it exists, else
the installed presets), runs every case (a scenario with [sweep] is a parametrised test: every case
is one test case) on every core, a Dask LocalCluster (--scheduler local:N) or an existing cluster
(--scheduler tcp://HOST:8786), and prints a table: case, verdict, the first failing assessment with
its measured value and bound. Exit status: 0 all passed, 1 any failed, 2 bad input (nothing runs),
130 interrupted (the finished cases are still reported).

--junit FILE writes JUnit XML (one testsuite per scenario file, one testcase per case, the case's
rerun command in system-out); --report DIR writes DIR/index.md and, for each failed case, a PNG of
the compared signals against the baseline tube or the bound and the case's MCAP recording.
--update-baselines writes each baseline whose data changed (and leaves the others untouched).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from kafsim.errors import InputError

__all__ = ["register"]

#: with more cases than this the table lists only the failed ones (and a line per file)
FULL_TABLE_MAX = 40


def register(sub):
    p = sub.add_parser("test", help="run scenario files with [[expect]] as tests (JUnit, report, CI gate)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("paths", nargs="*", metavar="PATH", help="scenario files or folders (default: scenarios/)")
    p.add_argument("-k", dest="keyword", metavar="TEXT", help="only the cases whose id contains TEXT")
    add_execution_options(p)
    from kafsim.cli.commands.run import add_set_option
    add_set_option(p)
    p.add_argument("--junit", metavar="FILE", help="write JUnit XML (GitHub, GitLab, Jenkins)")
    p.add_argument("--report", metavar="DIR", help="write DIR/index.md, and a PNG and the MCAP of each failed case")
    p.add_argument("--update-baselines", action="store_true",
                   help="write the baselines whose data changed (from the first case that uses each)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def add_execution_options(p):
    p.add_argument("--jobs", type=int, metavar="N", help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS|local:N",
                   help="run on a Dask cluster: local:N starts a LocalCluster of N workers, tcp://HOST:8786 "
                        "uses an existing one (pip install 'kafsim[cluster]')")


def run(args) -> int:
    from kafsim.terminal import atomic_write_text, print_table
    from kafsim.sessions.runner import CaseProgress, Runner, fmu_set, parse_scheduler
    from kafsim.sessions.suite import (discover, junit_xml, load_cases, make_tasks, table_rows,
                                           update_baselines, write_report)
    parse_scheduler(args.scheduler)
    if args.jobs is not None and args.jobs < 1:
        raise InputError("--jobs", args.jobs, "a whole number >= 1")
    files = discover(args.paths)
    if not files:
        raise InputError("PATH", " ".join(args.paths) or "scenarios/", "paths holding scenario files with [[expect]]",
                         "none found")
    cases = load_cases(files, args.keyword, update=args.update_baselines, sets=args.sets)
    if not cases:
        raise InputError("-k", args.keyword, "text that appears in a case id", "no case selected")
    fmus = fmu_set()
    t0 = time.perf_counter()
    recordings = {}
    with Runner(fmus, args.jobs, args.scheduler) as runner:
        progress = CaseProgress("kafsim test", len(cases), args.quiet)
        try:
            outcome = runner.run(make_tasks(cases, fmus, update=args.update_baselines), progress)
        finally:
            progress.close()
        results = outcome.results
        where = runner.where
        if args.update_baselines and not outcome.interrupted:
            for path, state, by in update_baselines(cases, results):
                print(f"baseline {path}: {state}" + (f" (from {by})" if state == "written" else ""))
        if args.report and not outcome.interrupted:
            again = [c for c in cases if c.key in results and not results[c.key].passed]
            if again:
                from kafsim.sessions.runner import CaseTask
                progress = CaseProgress("recording the failed cases", len(again), args.quiet)
                try:
                    rec = runner.run([CaseTask(c.case, fmus, [], record=True, key=c.key) for c in again], progress)
                finally:
                    progress.close()
                recordings = {k: r.recording for k, r in rec.results.items() if r.recording}
                outcome.interrupted = rec.interrupted
    total_s = time.perf_counter() - t0

    rows = table_rows(cases, results)
    n_fail = sum(1 for c in cases if c.key in results and not results[c.key].passed)
    n_run = len(results)
    shown = rows if len(rows) <= FULL_TABLE_MAX else [r for r in rows if r[1] != "pass"]
    n_files = len({c.file for c in cases})
    title = (f"kafsim test: {len(cases)} case{'s' if len(cases) != 1 else ''} from {n_files} scenario "
             f"file{'s' if n_files != 1 else ''}")
    if len(rows) > FULL_TABLE_MAX:
        title += f" (showing the {len(shown)} that did not pass)"
    if shown:
        from rich.markup import escape           # case ids and messages hold [brackets]
        shown = [[escape(str(x)) for x in r] for r in shown]
        print_table(title, ["case", "verdict", "first failing assessment (measured vs bound)", "wall (s)"], shown,
                    left=("verdict", "first failing assessment (measured vs bound)"))
    print(f"{n_run - n_fail} passed, {n_fail} failed" + (f", {len(cases) - n_run} not run" if n_run < len(cases) else "")
          + f" in {total_s:.1f} s ({where})")
    for c in cases:
        r = results.get(c.key)
        if r is not None and not r.passed:
            print(f"  rerun: {c.case.rerun_command}    # {c.id}")
    if args.junit:
        atomic_write_text(args.junit, junit_xml(cases, results, total_s))
        print(f"wrote {args.junit}")
    if args.report:
        index = write_report(Path(args.report), cases, results, recordings,
                             f"{n_run - n_fail} passed, {n_fail} failed in {total_s:.1f} s ({where}).")
        print(f"wrote {index}")
    if outcome.interrupted:
        print("kafsim test: interrupted", file=sys.stderr)
        return 130
    return 1 if n_fail or n_run < len(cases) else 0
