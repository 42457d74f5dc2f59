"""``kafsim tune`` on paper-sim's three subjects (docs/identification.md, issue 25).

Tunes the theta PI gains (kp_theta 30-480 V/rad, ki_theta 0-240 V/(rad s)) for the worst theta RMS over
subjects 1-3 of paper-sim (three cycles each), with every [[expect]] of the preset holding in every case,
seed 0, 33 candidates (the paper's gains and four generations of 8). Prints the table; with
--write-docs writes the block and the figure ``docs/identification-tune.png``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))

VARY = [("controller.kp_theta", 30.0, 480.0), ("controller.ki_theta", 0.0, 240.0)]
BUDGET = 33
SEED = 0


def block(r) -> str:
    rows = ["| case | theta RMS, paper's gains (deg) | tuned (deg) | every [[expect]] holds (paper / tuned) |",
            "|---|---|---|---|"]
    for idx, label, pm, tm, pok, tok, _ in r.per_case:
        rows.append(f"| {label} | {pm:.3f} | {tm:.3f} | {'yes' if pok else 'no'} / {'yes' if tok else 'no'} |")
    gains = ", ".join(f"`{k} = {v:.4g}`" for (k, _, _), v in zip(r.vary, r.best_x))
    paper = ", ".join(f"`{k} = {p:g}`" for (k, _, _), p in zip(r.vary, r.paper_x))
    return ("\n".join(rows) + "\n\n"
            f"Worst case {r.paper_f:.3f} deg with the paper's simulation gains ({paper}), {r.best_f:.3f} deg tuned "
            f"({gains}); {r.evaluations} candidates, {r.sessions} sessions, seed {r.seed}. The preset's "
            "expectations: outcome completed, theta RMS < 1.5 deg, alpha RMS < 0.6 deg.\n\n"
            "![the theta RMS per subject before and after](identification-tune.png)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--write-docs", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.twin.tune import tune, write_report
    sc = load_scenario("paper-sim")
    r = tune(sc, VARY, "rms_deg.theta", "worst", BUDGET, SEED, jobs=args.jobs,
             progress=lambda g, n, best, x: print(f"generation {g}: {n} candidates, best {best:.4f}", flush=True))
    text = block(r)
    print(text)
    if args.write_docs:
        from docblocks import write_block
        with tempfile.TemporaryDirectory() as d:
            files = write_report(r, d)
            shutil.copyfile(files[1], REPO / "docs" / "identification-tune.png")
        write_block("tune-paper-sim", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
