"""Speed and memory of the runner (issue 12), printed as ratios from one run of this script.

1. Runner overhead per case: the runner in this process (``--jobs 1``: parse, FMUs by hash,
   session, summary, assessments, result) against a bare loop ``summarise(run_session(sc))`` over
   the same cases in the same process; best of 5 each, interleaved. Both sides run in this one
   process, so the verdict is on their CPU time (what the runner itself costs); the wall times
   are printed too. Target: at most +10 %.
2. ``--jobs 2`` against a serial loop over the same 24 cases (full paper-sim sessions), the pool's
   start-up counted (and warm: a second run on the started workers). Target: at least 1.7x on
   this 2-core machine.
3. ``--scheduler local:2`` (Dask LocalCluster) against the local pool on the same 24 cases, both
   with their start-up counted, and both again warm. Target: within 15 %.
   2 and 3 take the best of three interleaved rounds (the machine may be shared).

This machine is a virtual machine whose host takes CPU time from it now and then ("steal" in
/proc/stat): the block prints how much it took during the measurement, since a stolen slice
lands on one side of a ratio and not the other.
4. Worker memory: the resident set of one pool worker after 50 and after 500 short cases.
   Target: within 50 MB.

    python benchmarks/bench_sweep.py                 # print
    python benchmarks/bench_sweep.py --write-docs    # and rewrite docs/cosimulation.md's block

Like with like: both sides of each ratio run the same cases (same scenarios, same seeds) on the
same FMUs. A user's bare loop ``run_session(sc)`` also checks the FMU build each call, which the
runner's workers skip (they get the FMUs by hash once), so the overhead is printed against both
that loop and one that skips the check too (``build=False``): the latter is the runner's own cost.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

CASES_TOML = """[scenario]
name = "bench"
{duration}
[controller]
gains = "simulation"
n_cycles = 3
[sweep]
subject = [1, 2, 3]
[sweep.monte_carlo]
n = {n}
seed = 5
"controller.kp_theta" = {{ uniform = [110.0, 130.0] }}
[[expect]]
outcome = "completed"
[[expect]]
metric = "rms_deg.theta"
lt = 1.5
"""


def _cases(n_per_subject: int, duration: float | None):
    from kafsim.orchestrator.scenario import parse_scenario
    from kafsim.sessions.suite import SuiteCase
    from kafsim.orchestrator.sweep import expand
    text = CASES_TOML.format(duration=f"duration_s = {duration}" if duration else "", n=n_per_subject)
    sc = parse_scenario(text, "bench")
    return [SuiteCase(Path("bench.toml"), "bench.toml", c, list(sc.expect), i) for i, c in enumerate(expand(sc))]


def _bare(cases, fmu_dir=None, cpu=False):
    """A bare loop; with ``fmu_dir``, ``run_session(..., build=False)`` as the runner's workers call it.
    Its wall time, or ``(wall, CPU)`` with ``cpu``."""
    from kafsim.orchestrator.session import summarise
    from kafsim.sessions import run_session
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for c in cases:
            if fmu_dir is None:
                summarise(run_session(c.case.scenario))
            else:
                summarise(run_session(c.case.scenario, fmu_dir=fmu_dir, build=False))
    wall, c = time.perf_counter() - t0, time.process_time() - c0
    return (wall, c) if cpu else wall


def _runner(cases, fmus, warm: bool = True, **kw):
    """A Runner (``kw``: ``jobs``, ``scheduler``) over ``cases``, its start-up included:
    ``(wall, CPU of this process)`` of that cold run, then the wall time of a second, warm run of
    the same cases on the same workers (None without ``warm``)."""
    from kafsim.sessions.runner import Runner
    from kafsim.sessions.suite import make_tasks
    t0, c0 = time.perf_counter(), time.process_time()
    with Runner(fmus, **kw) as r:
        out = r.run(make_tasks(cases, fmus))
        cold = time.perf_counter() - t0, time.process_time() - c0
        assert len(out.results) == len(cases) and all(x.passed for x in out.results.values()), "a case failed"
        if not warm:
            return cold, None
        t1 = time.perf_counter()
        r.run(make_tasks(cases, fmus))
        return cold, time.perf_counter() - t1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write-docs", action="store_true", help="rewrite the sweep-speed block of docs/cosimulation.md")
    args = ap.parse_args(argv)
    import docblocks
    from docblocks import HostSteal
    from kafsim.sessions.runner import Runner, fmu_set
    from kafsim.sessions.suite import make_tasks
    machine = docblocks.machine_state()
    fmus = fmu_set()
    lines = []

    def say(s):
        print(s, flush=True)
        lines.append(s)

    # 1. overhead per case, in one process
    few = _cases(4, 20.0)                       # 12 cases of 20 s
    _bare(few[:2])                               # warm the caches on both sides
    steal = HostSteal().start()
    bare, bare_nb, runner = [], [], []
    for _ in range(5):                          # interleaved, best of 5 each
        bare.append(_bare(few, cpu=True))
        bare_nb.append(_bare(few, Path(fmus.source_dir), cpu=True))
        runner.append(_runner(few, fmus, warm=False, jobs=1)[0])
    (bw, bc), (nw, nc), (rw, rc) = (tuple(min(x[i] for x in side) for i in (0, 1)) for side in (bare, bare_nb, runner))
    r1, r1nb = rc / bc - 1, rc / nc - 1
    n = len(few)
    say(f"| runner overhead per case, in one process ({n} cases of 20 s, best of 5, CPU time) | "
        f"{r1 * 100:+.1f} % against `run_session(sc)` ({rc / n * 1e3:.0f} vs {bc / n * 1e3:.0f} ms CPU per case); "
        f"{r1nb * 100:+.1f} % against `run_session(sc, build=False)` ({nc / n * 1e3:.0f} ms); wall "
        f"{(rw / bw - 1) * 100:+.1f} % / {(rw / nw - 1) * 100:+.1f} % | "
        f"at most +10 % | {'met' if max(r1, r1nb) <= 0.10 else 'NOT met'} |")

    # 2. and 3. on 24 full sessions: serial loop, local pool, Dask local:2; best of 3 rounds, interleaved
    #    (the machine may be shared: each side gets the quieter of two chances)
    many = _cases(8, None)                      # 24 full paper-sim sessions (66 s each)
    try:
        import distributed  # noqa: F401
        have_dask = True
    except ImportError:
        have_dask = False
    serial, pool, dask = [], [], []
    for _ in range(3):
        serial.append(_bare(many))
        pool.append(_runner(many, fmus, jobs=2))
        if have_dask:
            dask.append(_runner(many, fmus, scheduler="local:2"))
    serial_s = min(serial)
    pool_cold, pool_warm = min(p[0][0] for p in pool), min(p[1] for p in pool)
    r2 = serial_s / pool_cold
    say(f"| --jobs 2 vs a serial loop, {len(many)} full sessions (pool start-up counted; best of 3) | {r2:.2f}x "
        f"({pool_cold:.1f} s vs {serial_s:.1f} s; warm pool {serial_s / pool_warm:.2f}x) | at least 1.7x | "
        f"{'met' if r2 >= 1.7 else 'NOT met'} |")
    if have_dask:
        dask_cold, dask_warm = min(d[0][0] for d in dask), min(d[1] for d in dask)
        r3, r3w = dask_cold / pool_cold - 1, dask_warm / pool_warm - 1
        verdict = "met" if max(r3, r3w) <= 0.15 else ("met warm, NOT with start-up" if r3w <= 0.15 else
                                                      ("met with start-up, NOT warm" if r3 <= 0.15 else "NOT met"))
        say(f"| --scheduler local:2 vs the local pool, same {len(many)} sessions (best of 3) | {r3 * 100:+.1f} % with "
            f"start-up ({dask_cold:.1f} vs {pool_cold:.1f} s), {r3w * 100:+.1f} % warm ({dask_warm:.1f} vs "
            f"{pool_warm:.1f} s) | within 15 % | {verdict} |")
    else:
        say("| --scheduler local:2 | Dask is not installed (pip install 'kafsim[cluster]') | within 15 % | not measured |")

    # 4. memory of one worker after 50 and 500 cases
    tiny = _cases(167, 0.5)[:500]
    seen = []
    with Runner(fmus, jobs=1, in_process=False) as r:
        r.run(make_tasks(tiny, fmus), on_result=lambda x: seen.append(x.rss_bytes))
    m50, m500 = seen[49] / 2**20, seen[499] / 2**20
    say(f"| worker memory after 500 vs after 50 cases (one pool worker, 0.5 s sessions) | {m500 - m50:+.1f} MB "
        f"({m50:.0f} -> {m500:.0f} MB resident) | within 50 MB | {'met' if abs(m500 - m50) <= 50 else 'NOT met'} |")

    steal.stop()
    tail = "" if steal.ms is None else f"\n\n{steal.sentence('during these measurements')}"
    print(tail.strip())
    if args.write_docs:
        body = "| measure | measured | target | |\n|---|---|---|---|\n" + "\n".join(lines) + tail
        docblocks.write_block("sweep-speed", body, machine)
        print(f"wrote the sweep-speed block ({machine[0]}: {machine[1]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
