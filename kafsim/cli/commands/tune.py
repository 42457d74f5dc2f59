"""``kafsim tune``: tune parameters (the controller's gains) for a scenario's whole [sweep] population.

Seeded differential evolution (scipy) over the --vary boxes minimises the worst (--worst, the
default) or the mean (--mean) of one run summary metric (--minimize, e.g. rms_deg.theta) over every
case of the scenario's [sweep] (one case without it), subject to every [[expect]] of the scenario
holding in every case. --budget N: at most N candidate value sets, each run on every case. Cases run
in parallel like kafsim sweep's (--jobs N, or --scheduler). A line per generation shows the best so
far.

Writes FILE.toml: the best values as scenario tables ([controller] kp_theta = ...), the objective at
the scenario's own (the paper's) values and at the tuned ones, and per case the metric before and
after and whether its expectations held. --report DIR: convergence.png and population.png.
Exit status: 0 tuned with every expectation holding, 1 no candidate met every expectation, 2 bad input.
"""

from __future__ import annotations

import argparse
import sys

from kafsim.errors import InputError

__all__ = ["register"]


def register(sub):
    p = sub.add_parser("tune", help="tune gains over a scenario's [sweep] population",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--vary", action="append", required=True, metavar="KEY=LO:HI",
                   help="a scenario key path and its range, e.g. controller.kp_theta=50:300 (repeat)")
    p.add_argument("--minimize", required=True, metavar="METRIC", help="a numeric run summary key, e.g. rms_deg.theta")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--worst", dest="aggregate", action="store_const", const="worst",
                   help="minimise the worst case (the default)")
    g.add_argument("--mean", dest="aggregate", action="store_const", const="mean", help="minimise the mean")
    p.add_argument("--budget", type=int, default=48, metavar="N", help="candidate value sets to run (default 48)")
    p.add_argument("--seed", type=int, default=0, help="seed of the differential evolution (default 0)")
    p.add_argument("--out", required=True, metavar="gains.toml")
    p.add_argument("--report", metavar="DIR", help="plots: convergence, the metric over the population")
    p.add_argument("--jobs", type=int, metavar="N", help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS|local:N", help="a Dask scheduler, or local:N for a LocalCluster")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run, aggregate="worst")


def run(args) -> int:
    from kafsim.terminal import atomic_write_text
    from kafsim.sessions.runner import parse_scheduler
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.twin import tune as tn
    if not args.out.endswith(".toml"):
        raise InputError("--out", args.out, "a FILE.toml")
    parse_scheduler(args.scheduler)
    if args.jobs is not None and args.jobs < 1:
        raise InputError("--jobs", args.jobs, "a whole number >= 1")
    if args.jobs is not None and args.scheduler:
        raise InputError("--jobs", args.jobs, "not together with --scheduler (the cluster has its own workers)")
    sc = load_scenario(args.scenario)
    vary = tn.parse_vary(args.vary, sc)
    tn._check_metric(args.minimize, sc)
    tn.check_budget(args.budget, len(vary))
    n_cases = len(sc.sweep) if sc.sweep is not None else 1
    if not args.quiet:
        print(f"kafsim tune {sc.name}: {args.aggregate} {args.minimize} over {n_cases} case(s), "
              f"{len(vary)} parameter(s), budget {args.budget} candidates", file=sys.stderr, flush=True)
    prog = None if args.quiet else (lambda g, n, best, x: tn.print_progress(g, n, best, x, vary))
    r = tn.tune(sc, vary, args.minimize, args.aggregate, args.budget, args.seed, args.jobs, args.scheduler, prog)
    atomic_write_text(args.out, tn.gains_toml(r))
    print(f"tuned in {r.wall_s:.1f} s: {r.evaluations} candidates, {r.sessions} sessions ({r.where})")
    for (k, _, _), p, v in zip(r.vary, r.paper_x, r.best_x):
        print(f"  {k}: {p if p is not None else '-'} -> {v:.6g}")
    print(f"{args.aggregate} {args.minimize}: {r.paper_f:.4f} with the scenario's values, {r.best_f:.4f} tuned")
    for idx, label, pm, tm, pok, tok, fails in r.per_case:
        print(f"  case {idx} ({label or 'the scenario'}): {pm:.4f} -> {tm:.4f}"
              + ("" if tok else "  expectations FAIL: " + "; ".join(fails)))
    if args.report:
        print("report: " + ", ".join(str(f) for f in tn.write_report(r, args.report)))
    print(f"wrote {args.out}")
    return 0 if r.feasible else 1
