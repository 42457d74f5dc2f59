"""``kafsim inspect``: what a session recording holds.

Prints the channels with message counts, the duration, the events (/rosout) and the RMS tracking
errors of theta, phi and alpha in degrees, recomputed from /joint_states/reference against
/joint_states/measured (messages matched by time) with :func:`kafsim.orchestrator.metrics.rms_tracking_error_deg`,
the same function the run summary uses. ``--json`` prints one JSON object instead:
``path, complete, duration_s, message_count, channels, events, rms_deg, metadata, attachments``.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from kafsim.orchestrator.metrics import TRACKED_JOINTS, rms_tracking_error_deg
from kafsim.terminal import print_table
from kafsim.orchestrator.recording.reader import Recording, read_recording

__all__ = ["register", "inspect_recording", "recording_rms_deg"]


def register(sub):
    p = sub.add_parser("inspect", help="channels, events and tracking errors of a session recording",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", help="the session's .mcap file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--recover", action="store_true",
                   help="also read a truncated recording (every complete chunk)")
    p.set_defaults(func=run)


def recording_rms_deg(rec: Recording) -> dict[str, float] | None:
    """RMS tracking error (deg) of theta, phi, alpha; None without both joint-state topics."""
    if "/joint_states/reference" not in rec.topics or "/joint_states/measured" not in rec.topics:
        return None
    ref = rec.joint_states("/joint_states/reference")
    meas = rec.joint_states("/joint_states/measured")
    if ref.position.shape[1] < 3 or meas.position.shape[1] < 3:
        return None
    if len(ref.t_ns) == len(meas.t_ns) and np.array_equal(ref.t_ns, meas.t_ns):
        a, b = ref.position, meas.position
    else:                                   # e.g. a recovered file cut between the two topics
        _, ia, ib = np.intersect1d(ref.t_ns, meas.t_ns, assume_unique=False, return_indices=True)
        a, b = ref.position[ia], meas.position[ib]
    return rms_tracking_error_deg(a[:, :3], b[:, :3])


def inspect_recording(path, recover: bool = False) -> dict:
    """Everything ``kafsim inspect --json`` prints, as a dict."""
    rec = read_recording(path, recover=recover)
    rms = recording_rms_deg(rec)
    return {
        "path": str(rec.path),
        "complete": rec.complete,
        "duration_s": rec.duration_s,
        "start_s": rec.start_ns * 1e-9,
        "end_s": rec.end_ns * 1e-9,
        "message_count": rec.message_count,
        "channels": [{"topic": c.topic, "type": c.schema_name, "encoding": c.message_encoding,
                      "messages": c.message_count,
                      "first_s": None if c.first_ns is None else c.first_ns * 1e-9,
                      "last_s": None if c.last_ns is None else c.last_ns * 1e-9} for c in rec.channels],
        "events": [e.as_dict() for e in rec.events()],
        "rms_deg": {j: (None if rms is None or math.isnan(rms[j]) else rms[j]) for j in TRACKED_JOINTS},
        "metadata": rec.metadata,
        "attachments": [{"name": n, "media_type": m, "bytes": len(d)} for n, m, d in rec.attachments],
        "problems": rec.problems,
    }


def _rate(c: dict) -> str:
    if c["messages"] < 2 or not c["last_s"] or c["last_s"] == c["first_s"]:
        return "-"
    return f"{(c['messages'] - 1) / (c['last_s'] - c['first_s']):.1f}"


def run(args) -> int:
    info = inspect_recording(args.recording, recover=args.recover)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    state = "complete" if info["complete"] else "TRUNCATED (read with --recover)"
    print(f"{info['path']}: {state}, {info['message_count']} messages, "
          f"{info['duration_s']:.3f} s of simulated time")
    meta = info["metadata"].get("kafsim", {})
    for key in ("scenario_name", "wall_clock_start", "host"):
        if key in meta:
            print(f"  {key}: {meta[key]}")
    print_table("Channels", ["topic", "type", "messages", "rate (Hz)"],
                [[c["topic"], c["type"], c["messages"], _rate(c)] for c in info["channels"]])
    if info["events"]:
        print_table("Events (/rosout)", ["t (s)", "level", "text"],
                    [[f"{e['t']:.3f}", e["level"], e["text"]] for e in info["events"]])
    else:
        print("no events")
    rms = info["rms_deg"]
    if all(v is not None for v in rms.values()):
        print_table("RMS tracking error (reference vs measured)", ["joint", "RMS (deg)"],
                    [[j, f"{v:.4f}"] for j, v in rms.items()])
    else:
        print("no RMS tracking error: no /joint_states/reference and /joint_states/measured messages")
    for p in info["problems"]:
        print(f"note: {p}")
    return 0
