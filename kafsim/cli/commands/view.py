"""``kafsim view``: review one session, or two side by side, in the Rerun viewer.

    kafsim view RUN.mcap                  # one session
    kafsim view BASELINE.mcap CANDIDATE.mcap   # two sessions in one viewer, signals overlaid

Writes one .rrd (RUN.rrd, or BASELINE_vs_CANDIDATE.rrd, beside the first recording; ``--out``
chooses another path) that holds the session(s) and the review layout, then opens it in the
viewer (``--rrd-only``: write it and stop). The layout (docs/recording.md, "Reviewing a session"):

- tabs of plots over the whole session: per joint reference and measured (deg) and the tracking
  error with its RMS against the paper's Figure 11 bound; velocity and joint torque; per motor
  duty, voltage, current and torque with the controller's estimate; encoder counts and ADC codes;
  controller phase and cycle and every status flag (state, trip cause, trip joint) in its own
  lane, with a close-up around a trip; trips and faults as vertical lines in every plot;
- a summary document (outcome, stop reason, trip, faults, RMS against the bounds, peaks, events),
  the 3D leg seen from its lateral side, and the event log;
- the session's identity (scenario, subject, start time, git revision, kafsim version, the
  scenario TOML) as recording properties (selection panel) and in the summary.

With two sessions, A (the first) and B share every plot, B in pink; the leg shows A.
Simulated time is the one timeline ``sim_time``. A truncated recording is refused: run
``kafsim recover`` first, or pass ``--recover`` (the review then ends with a "recording recovered"
event where the session was cut).
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

from kafsim.errors import InputError, KafsimError

__all__ = ["register", "rerun_executable", "review_path", "APPLICATION_ID", "TIMELINE"]

from kafsim.orchestrator.recording.review import APPLICATION_ID, TIMELINE  # noqa: E402


def register(sub):
    p = sub.add_parser("view", help="review one or two session recordings in the Rerun viewer",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recordings", nargs="+", metavar="RECORDING",
                   help="the session's .mcap file; a second one is overlaid on the first")
    p.add_argument("--rrd-only", action="store_true", help="write the .rrd, do not start the viewer")
    p.add_argument("--out", metavar="FILE.rrd", help="where to write the .rrd (default beside the first recording)")
    p.add_argument("--recover", action="store_true",
                   help="also read a truncated recording (every complete chunk)")
    p.set_defaults(func=run)


def rerun_executable() -> str:
    """Path of the ``rerun`` CLI: beside the running interpreter, else on PATH."""
    here = Path(sys.executable).parent / "rerun"
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    found = shutil.which("rerun")
    if not found:
        raise KafsimError("the rerun CLI was not found (pip install rerun-sdk==0.41.0)")
    return found


def review_path(recordings: list[Path]) -> Path:
    """RUN.rrd beside RUN.mcap; A_vs_B.rrd beside A for two."""
    a = Path(recordings[0])
    if len(recordings) == 1:
        return a.with_suffix(".rrd")
    return a.with_name(f"{a.stem}_vs_{Path(recordings[1]).stem}.rrd")


def _line(label: str, path, s: dict) -> str:
    rms = s["rms_deg"] or {}
    r = ", ".join(f"{j} {v:.3f}" for j, v in rms.items() if v is not None and not math.isnan(v))
    trip = f"; trip at {s['trip']['t']:.3f} s: {s['trip']['cause']}" if s["trip"] else ""
    return (f"{label + ': ' if label else ''}{path}: {s['scenario']}, subject {s['subject']}, "
            f"{s['duration_s']:.3f} s simulated, {s['outcome']} ({s['stop_reason']}){trip}"
            + (f"; RMS error (deg) {r}" if r else ""))


def run(args) -> int:
    from kafsim.orchestrator.recording.review import write_review
    recs = [Path(r) for r in args.recordings]
    if len(recs) > 2:
        raise InputError("RECORDING", " ".join(map(str, recs)), "one recording, or two (A B) to overlay")
    out = Path(args.out) if args.out else review_path(recs)
    if out.suffix != ".rrd":
        raise InputError("--out", str(out), "a path ending in .rrd")
    if any(out.resolve() == r.resolve() for r in recs):
        raise InputError("--out", str(out), "a path other than the recordings")
    rrd, summaries = write_review(recs, out, recover=args.recover)
    labels = [""] if len(recs) == 1 else ["A", "B"]
    for lb, path, s in zip(labels, recs, summaries):
        print(_line(lb, path, s))
    print(f"wrote {rrd}" + (" (both sessions in one recording, overlaid; the layout is inside)" if len(recs) > 1
                            else " (the layout is inside)"))
    if args.rrd_only:
        return 0
    return subprocess.call([rerun_executable(), str(rrd)])
