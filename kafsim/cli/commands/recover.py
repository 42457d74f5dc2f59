"""``kafsim recover``: rebuild a valid recording from a truncated one (a crashed or killed session).

Keeps every complete record of FILE and writes a valid MCAP with summary and footer to OUT (default
``<stem>.recovered.mcap`` beside FILE), then prints what was recovered. A killed session loses at
most the last 100 ms of simulated time before the last tick it had handed to the recorder (each
block of ticks is written as a chunk and flushed to the OS before the next one is handed over; at
most one chunk is in flight; tested by killing sessions at random moments). The recovered file
ends with a WARN event saying that it was recovered and where the session was cut.
"""

from __future__ import annotations

import argparse

from kafsim.orchestrator.recording.recovery import recover_file

__all__ = ["register"]


def register(sub):
    p = sub.add_parser("recover", help="rebuild a valid recording from a truncated one",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="the truncated .mcap file")
    p.add_argument("--out", help="output file (default <stem>.recovered.mcap beside FILE)")
    p.set_defaults(func=run)


def run(args) -> int:
    rep = recover_file(args.file, args.out)
    state = "was complete; copied" if rep.source_complete else (
        f"was truncated: {rep.bytes_dropped} trailing bytes dropped")
    print(f"{rep.source} {state}")
    print(f"recovered {rep.messages} messages in {rep.chunks} chunks, "
          f"{rep.start_ns * 1e-9:.3f} s to {rep.end_ns * 1e-9:.3f} s of simulated time "
          f"({rep.duration_s:.3f} s)")
    for topic, n in rep.message_counts.items():
        print(f"  {topic}: {n}")
    if rep.closing_event:
        print(f"closing event added: {rep.closing_event}")
    print(f"wrote {rep.output}")
    return 0
