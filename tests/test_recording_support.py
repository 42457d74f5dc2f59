"""Shared helpers of the recording tests (no tests here): synthetic sessions, rrd reading."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from kafsim.orchestrator.recording.session import RECORD_COLUMNS, SessionRecorder

TICK_NS = 1_000_000
Z_B = -0.418
RERUN = str(Path(sys.executable).parent / "rerun")
SCENARIO_TEXT = 'name = "synthetic"\nduration_s = 3.0\n[trajectory]\nkind = "sine"\n'
INTEGER_COLUMNS = [c for c in RECORD_COLUMNS if c.startswith(("encoder_count", "adc_code"))
                   or c in ("status", "phase", "cycle")]


def synthetic_rows(n: int, tick_ns: int = TICK_NS) -> tuple[np.ndarray, np.ndarray]:
    """Times (ns) and rows of simple sines: measured = reference delayed by 20 ms, plus an offset."""
    t_ns = np.arange(n, dtype=np.int64) * tick_ns
    t = t_ns * 1e-9
    col = {c: i for i, c in enumerate(RECORD_COLUMNS)}
    rows = np.empty((n, len(RECORD_COLUMNS)))
    amp = np.radians([45.0, 15.0, 20.0, 12.0])
    freq = np.array([0.5, 0.7, 0.9, 0.7])
    for j, name in enumerate(["theta", "phi", "alpha", "psi"]):
        rows[:, col[f"ref_{name}"]] = amp[j] * np.sin(2 * np.pi * freq[j] * t)
        rows[:, col[name]] = amp[j] * np.sin(2 * np.pi * freq[j] * (t - 0.02)) + 0.001 * (j + 1)
        rows[:, col[f"{name}_dot"]] = amp[j] * 2 * np.pi * freq[j] * np.cos(2 * np.pi * freq[j] * (t - 0.02))
    k = np.arange(len(RECORD_COLUMNS))
    rest = [c for c in RECORD_COLUMNS if not c.startswith("ref_") and c not in
            ("theta", "phi", "alpha", "psi") and not c.endswith("_dot")]
    for c in rest:
        i = col[c]
        rows[:, i] = (1 + 0.1 * k[i]) * np.sin(2 * np.pi * 0.3 * t + 0.2 * k[i])
    for c in INTEGER_COLUMNS:
        rows[:, col[c]] = np.round(1000 * rows[:, col[c]])
    rows[:, col["phase"]] = (t // 1.0) % 3
    rows[:, col["cycle"]] = t // 1.5
    return t_ns, rows


EVENTS = [(0, "INFO", "session start"), (1_234_000_000, "WARN", "phi near its limit"),
          (2_500_000_000, "ERROR", "synthetic fault injected")]


def record_session(path, n: int = 3000, events=EVENTS, **kw) -> tuple[np.ndarray, np.ndarray]:
    """Record ``n`` synthetic rows and the events to ``path``; returns (t_ns, rows)."""
    t_ns, rows = synthetic_rows(n)
    ev = sorted(events)
    with SessionRecorder(path, scenario_name="synthetic", tick_ns=TICK_NS, z_B=Z_B,
                         metadata={"subject": "2", "kafsim_version": "test"},
                         scenario_text=SCENARIO_TEXT, scenario_filename="synthetic.toml", **kw) as rec:
        e = 0
        for i in range(n):
            while e < len(ev) and ev[e][0] <= t_ns[i]:
                rec.log(*ev[e])
                e += 1
            rec.record(int(t_ns[i]), rows[i])
        for item in ev[e:]:
            rec.log(*item)
    return t_ns, rows


def rerun_cli(*args, timeout=120) -> subprocess.CompletedProcess:
    """Run a ``rerun`` subcommand (never the viewer)."""
    assert args[0] in ("mcap", "rrd"), args
    return subprocess.run([RERUN, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def rrd_chunks(path):
    """Every chunk of an .rrd as (entity path, is_static, record batch)."""
    from rerun.chunk import RrdReader
    return [(c.entity_path, c.is_static, c.to_record_batch()) for c in RrdReader(str(path)).stream().to_chunks()]


def rrd_max_time_ns(chunks, entity: str, timeline: str = "message_log_time") -> int | None:
    """Largest time of ``entity`` on ``timeline`` in rrd chunks (None if absent)."""
    best = None
    for ent, static, rb in chunks:
        if ent == entity and not static and timeline in rb.schema.names:
            col = rb.column(timeline).cast("int64").to_numpy()
            if len(col):
                best = int(col.max()) if best is None else max(best, int(col.max()))
    return best


def rerun_recovery_prefix(path) -> bytes:
    """The bytes of a truncated MCAP file that ``rerun mcap convert --recover`` (0.41) gets data from.

    Its reader keeps a chunk only once it has read a complete record after it (in our files the
    chunk's first MessageIndex): a file cut inside that record, or right at the chunk's end, loses
    that chunk to Rerun, while kafsim's recovery keeps every complete chunk (docs/recording.md).
    Returns the file up to the end of the last chunk Rerun keeps; kafsim's recovery of these bytes
    is Rerun's recovery (tests/test_recording_crash.py checks both ways).
    """
    import struct
    data = Path(path).read_bytes()
    pos, cut = 8, 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if end > len(data):
            break
        if op == 0x0F:                  # DataEnd: a finished file, nothing to recover
            return data
        cut = pos                       # whatever precedes a complete record is kept (a chunk too) ...
        if op != 0x06:                  # ... and a complete record that is not a Chunk itself
            cut = end
        pos = end
    return data[:cut]
