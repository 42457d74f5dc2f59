"""The crash bound: a session killed with SIGKILL at any moment loses at most 100 ms of simulated time.

1. Real sessions (paper-sim, 4 s; every fourth with Python steps) are killed at 20 random moments
   during the simulation (benchmarks/crash_loss.py: a zygote forks them, the recorder publishes the
   last tick handed to it in a memory-mapped file before each hand-over). Every recovered file is a
   clean prefix of an un-killed run, ends with the "recording recovered" event, and lost at most
   ``CRASH_LOSS_BOUND_NS`` against the last tick handed over. The figures (max, median) are printed.
2. The per-row ``record()`` path, paced at twice real time, killed mid-run: ``kafsim recover`` and
   ``rerun mcap convert --recover`` both bring back everything up to 100 ms before the last row.
3. The bound's arithmetic matches the execution's block length, and docs/recording.md and
   ``kafsim recover --help`` state the same interval.
"""

from __future__ import annotations

import os
import re
import signal
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from kafsim.orchestrator.recording.reader import read_recording
from kafsim.orchestrator.recording.recovery import RECOVERED_EVENT_LEVEL, RECOVERED_EVENT_PREFIX
from kafsim.orchestrator.recording.session import (CRASH_LOSS_BOUND_NS, FLUSH_INTERVAL_NS, MAX_HANDOVER_NS)
from tests.cli_helpers import REPO, kafsim
from tests.test_recording_support import (record_session, rerun_cli, rerun_recovery_prefix, rrd_chunks,
                                          rrd_max_time_ns, synthetic_rows)

sys.path.insert(0, str(REPO / "benchmarks"))
import crash_loss  # noqa: E402

KILLS = 20


@pytest.mark.integration
def test_sessions_killed_at_random_moments_lose_at_most_100_ms(tmp_path):
    kills, reference = crash_loss.kill_sessions(tmp_path, kills=KILLS, seed=16)
    s = crash_loss.summarise_losses(kills)
    print(f"\n{s['kills']} kills ({s['python_steps']} with Python steps): loss max {s['max_ms']:.1f} ms, "
          f"median {s['median_ms']:.1f} ms, min {s['min_ms']:.1f} ms (bound {s['bound_ms']:.0f} ms)")
    lo = crash_loss.KILL_WINDOW[0] * crash_loss.SESSION_S * 1e9
    ref = read_recording(reference).joint_states("/joint_states/measured")
    assert ref.t_ns[-1] == pytest.approx(crash_loss.SESSION_S * 1e9, abs=2e6)
    for k in kills:
        assert k.handed_ns >= k.target_ns >= lo                  # killed during the simulation
        assert k.handed_ns < ref.t_ns[-1]                         # ... before its end
        assert 0 <= k.loss_ns <= CRASH_LOSS_BOUND_NS, (k.handed_ns, k.recovered_ns)
        rec = read_recording(k.recovered)
        meas = rec.joint_states("/joint_states/measured")
        n = len(meas.t_ns)
        assert np.array_equal(meas.t_ns, ref.t_ns[:n])            # a clean prefix of the un-killed run
        assert meas.position.tobytes() == ref.position[:n].tobytes()
        last = rec.events()[-1]
        assert last.text.startswith(RECOVERED_EVENT_PREFIX) and last.level == RECOVERED_EVENT_LEVEL
        assert f"cut at t = {k.recovered_ns * 1e-9:.3f} s" in last.text and last.t_ns == k.recovered_ns
        assert rec.events()[0].text == "session start"
    assert s["over_bound"] == 0 and s["python_steps"] >= 4
    # Rerun's own recovery of a killed file: every chunk a complete record follows (a separate property,
    # docs/recording.md; where the kill fell decides which case this is, both are checked in
    # test_rerun_recovery_keeps_a_chunk_once_a_complete_record_follows_it)
    k = kills[0]
    assert rerun_recovered_end(k.path, tmp_path / "k0") == recovered_end_of(rerun_recovery_prefix(k.path), tmp_path)


CHILD = r"""
import mmap, struct, sys, time
from tests.test_recording_support import synthetic_rows, TICK_NS, Z_B
from kafsim.orchestrator.recording.session import SessionRecorder
path, progress = sys.argv[1], sys.argv[2]
with open(progress, "r+b") as f:
    mm = mmap.mmap(f.fileno(), 8)
t_ns, rows = synthetic_rows(20_000)
rec = SessionRecorder(path, scenario_name="crash", tick_ns=TICK_NS, z_B=Z_B, metadata={"test": "sigkill"})
rec.log(0, "INFO", "start")
start = time.perf_counter()
for i in range(len(t_ns)):
    mm[:8] = struct.pack("<q", int(t_ns[i]))
    rec.record(int(t_ns[i]), rows[i])
    if i % 10 == 9:                         # pace: simulated time runs at 2x wall time
        lag = t_ns[i] * 0.5e-9 - (time.perf_counter() - start)
        if lag > 0:
            time.sleep(lag)
"""


def _run_and_kill(tmp_path, kill_after_ns: int):
    path, progress = tmp_path / "crash.mcap", tmp_path / "progress"
    progress.write_bytes(struct.pack("<q", -1))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(progress)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        from kafsim.hw_bridge.progress import ProcessProgress
        watch = ProcessProgress(proc)                 # start-up on a busy host: wait while it gets somewhere
        while struct.unpack("<q", progress.read_bytes())[0] < kill_after_ns:
            why = watch.why_not()
            assert why is None, (why, proc.communicate() if proc.poll() is not None else "")
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    last_ns = struct.unpack("<q", progress.read_bytes())[0]
    return path, last_ns


def test_record_per_row_killed_loses_at_most_the_last_100_ms(tmp_path):
    path, last_ns = _run_and_kill(tmp_path, 1_237_000_000)
    assert last_ns >= 1_237_000_000
    t_ns, rows = synthetic_rows(20_000)

    proc = kafsim("recover", path)
    assert proc.returncode == 0, proc.stderr
    rec = read_recording(tmp_path / "crash.recovered.mcap")
    meas = rec.joint_states("/joint_states/measured")
    n = len(meas.t_ns)
    assert np.array_equal(meas.t_ns, t_ns[:n])                       # a clean prefix, nothing reordered
    assert meas.position.tobytes() == np.ascontiguousarray(rows[:n, 4:8]).tobytes()
    recovered_end = int(meas.t_ns[-1])
    assert 0 <= last_ns - recovered_end <= CRASH_LOSS_BOUND_NS, (last_ns, recovered_end)
    events = [e.text for e in rec.events()]
    assert events[0] == "start" and events[1].startswith(RECOVERED_EVENT_PREFIX) and len(events) == 2
    assert rec.metadata["kafsim"]["test"] == "sigkill"

    # Rerun's own recovery of the crashed file: all but possibly the last chunk of ours
    rerun_end = rerun_recovered_end(path, tmp_path / "crash")
    assert rerun_end == recovered_end_of(rerun_recovery_prefix(path), tmp_path)
    assert 0 <= recovered_end - rerun_end <= FLUSH_INTERVAL_NS
    assert last_ns - rerun_end <= CRASH_LOSS_BOUND_NS + FLUSH_INTERVAL_NS, (last_ns, rerun_end)


def rerun_recovered_end(path, stem) -> int | None:
    """Last time of /joint_states/measured in ``rerun mcap convert --recover`` of ``path``."""
    rrd = stem.with_suffix(".rrd")
    conv = rerun_cli("mcap", "convert", path, "-o", rrd, "--timeline-type", "duration", "--recover")
    assert conv.returncode == 0, conv.stderr
    return rrd_max_time_ns(rrd_chunks(rrd), "/joint_states/measured/position")


def recovered_end_of(data: bytes, tmp_path) -> int:
    """Last time of /joint_states/measured in kafsim's recovery of a file holding ``data``."""
    from kafsim.orchestrator.recording.recovery import recover_file
    src = tmp_path / "prefix.mcap"
    src.write_bytes(data)
    meas = read_recording(recover_file(src, tmp_path / "prefix.recovered.mcap").output).joint_states(
        "/joint_states/measured")
    return int(meas.t_ns[-1])


def _top_level_records(data: bytes) -> list[tuple[int, int, int]]:
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos, pos + 9 + length))
        if op == 0x0F:
            break
        pos += 9 + length
    return out


def test_rerun_recovery_keeps_a_chunk_once_a_complete_record_follows_it(tmp_path):
    """Where a kill can cut a file around one chunk, and what each recovery gets back: kafsim's keeps
    every complete chunk (the 100 ms bound); Rerun's drops a complete chunk when the file ends before
    the record after it (the chunk's first message index) is complete, so it may lose one chunk (at
    most one flush interval) more. Under load a kill lands between the two writes more often."""
    full = tmp_path / "full.mcap"
    record_session(full, n=3000)
    data = full.read_bytes()
    recs = _top_level_records(data)
    chunks = [i for i, r in enumerate(recs) if r[0] == 0x06]
    i = chunks[len(chunks) // 2]
    _, start, end = recs[i]
    first_index = recs[i + 1]
    assert first_index[0] == 0x07                                  # MessageIndex follows the chunk
    j = i + 1
    while recs[j][0] == 0x07:
        j += 1
    cuts = {"inside the chunk": (start + end) // 2, "at the chunk's end": end,
            "inside its first message index": (first_index[1] + first_index[2]) // 2,
            "after its first message index": first_index[2], "after all its indexes": recs[j][1]}
    ends = {}
    for name, cut in cuts.items():
        p = tmp_path / f"cut{len(ends)}.mcap"
        p.write_bytes(data[:cut])
        ours = recovered_end_of(data[:cut], tmp_path)
        theirs = rerun_recovered_end(p, tmp_path / f"cut{len(ends)}")
        assert theirs == recovered_end_of(rerun_recovery_prefix(p), tmp_path), name
        ends[name] = (ours, theirs)
    before = ends["inside the chunk"][0]                      # the chunk cut through: lost to both
    assert ends["inside the chunk"] == (before, before)
    after = ends["after all its indexes"][0]
    assert 0 < after - before <= FLUSH_INTERVAL_NS
    for name in ("at the chunk's end", "inside its first message index"):
        assert ends[name] == (after, before), name            # kafsim keeps the chunk, Rerun does not (yet)
    for name in ("after its first message index", "after all its indexes"):
        assert ends[name] == (after, after), name


def _one_line(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def test_the_bound_adds_up_and_docs_and_help_state_it():
    from kafsim.orchestrator.execution import Execution
    assert Execution(object(), 1_000_000).max_block_ns == MAX_HANDOVER_NS      # a session's longest hand-over
    assert FLUSH_INTERVAL_NS + MAX_HANDOVER_NS <= CRASH_LOSS_BOUND_NS == 100_000_000
    bound = f"{CRASH_LOSS_BOUND_NS // 1_000_000} ms"
    helptext = _one_line(kafsim("recover", "--help").stdout)
    assert f"loses at most the last {bound} of simulated time" in helptext
    doc = _one_line((REPO / "docs" / "recording.md").read_text())
    assert f"loses at most the last {bound} of simulated time" in doc
    assert f"flush interval ({FLUSH_INTERVAL_NS // 1_000_000} ms of simulated time)" in doc

