"""Speed of session recording: 60 000 rows (60 s at 1 kHz, ~603 000 messages).

1. :class:`kafsim.orchestrator.recording.session.SessionRecorder` (vectorised encoding on its
   writer thread, one chunk flushed to the OS per 50 ms: per ``record_block`` of 50 rows as a
   session hands them over, or per 50 ms of ``record()`` calls) with zstd (the default), LZ4 and without
   compression: wall and CPU time for the whole session (the calls + ``close()``), rows/s,
   messages/s, MB written and the cost per row in microseconds. The CPU time counts both threads.
2. The same messages written with the ``mcap`` package's own ``Writer`` and the hand-written CDR
   encoder, one ``encode_*`` + ``add_message`` call per message, LZ4, ``flush()`` every 50 ms
   (the same crash safety); the ratio of the two wall times.

Usage::

    .venv/bin/python benchmarks/bench_recording.py [--rows 60000] [--compare-rows 60000] [--write-doc]

``--write-doc`` writes the table into docs/recording.md (generated block ``recording-speed``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from kafsim.orchestrator.recording import cdr
from kafsim.orchestrator.recording.session import (JOINT_NAMES, RECORD_COLUMNS, TF_PERIOD_NS, TOPICS,
                                            SessionRecorder)
from kafsim.orchestrator.recording.urdf import JOINTS, joint_origins, joint_quaternions, robot_urdf

__all__ = ["synthetic", "bench_session", "bench_mcap_writer", "main"]

TICK_NS = 1_000_000
Z_B = -0.418


def synthetic(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Times (ns) and rows of sines, one frequency and phase per column."""
    t_ns = np.arange(n, dtype=np.int64) * TICK_NS
    k = np.arange(len(RECORD_COLUMNS))
    rows = np.sin(2 * np.pi * (0.2 + 0.05 * k[None, :]) * t_ns[:, None] * 1e-9 + k[None, :]) * (1 + 0.1 * k)
    return t_ns, rows


def bench_session(path: Path, t_ns: np.ndarray, rows: np.ndarray, compression: str, block: int = 1) -> dict:
    """Record all rows with SessionRecorder (``record`` per row, or ``record_block`` of ``block``
    rows, as the orchestrator hands them over); returns timings and sizes."""
    start, cpu = time.perf_counter(), time.process_time()
    rec = SessionRecorder(path, scenario_name="bench", tick_ns=TICK_NS, z_B=Z_B, metadata={"bench": "1"},
                          compression=compression)
    rec.log(0, "INFO", "start")
    if block == 1:
        record = rec.record
        for i in range(len(t_ns)):
            record(int(t_ns[i]), rows[i])
    else:
        for i in range(0, len(t_ns), block):
            rec.record_block(t_ns[i:i + block], rows[i:i + block])
    rec.log(int(t_ns[-1]), "INFO", "end")
    rec.close()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return {"wall_s": wall, "cpu_s": cpu, "messages": rec.message_count, "bytes": path.stat().st_size,
            "chunks": rec._w.chunk_count}


def bench_mcap_writer(path: Path, t_ns: np.ndarray, rows: np.ndarray) -> dict:
    """The same messages through ``mcap.writer.Writer``, one call per message."""
    from mcap.writer import CompressionType, Writer

    start = time.perf_counter()
    f = open(path, "wb")
    w = Writer(f, compression=CompressionType.LZ4)
    w.start(profile="ros2", library="bench")
    sid = {name: w.register_schema(name, "ros2msg", text.encode()) for name, text in cdr.SCHEMAS.items()}
    ch = {topic: w.register_channel(topic, "cdr", sid[typ]) for topic, typ, _, _ in TOPICS}
    w.add_message(ch["/robot_description"], 0, cdr.encode_string(robot_urdf(Z_B)), 0)
    count = 1
    origins = joint_origins(Z_B)
    tick = [(ch[topic], typ, fields, label) for topic, typ, fields, label in TOPICS[:10]]
    for i in range(len(t_ns)):
        t, row = int(t_ns[i]), rows[i]
        for cid, typ, fields, label in tick:
            if typ == "sensor_msgs/msg/JointState":
                data = cdr.encode_joint_state(t, JOINT_NAMES, **{f: row[c] for f, c in fields.items()})
            else:
                data = cdr.encode_float64_multiarray(row[fields["data"]], [label])
            w.add_message(cid, t, data, t, i)
            count += 1
        if t % TF_PERIOD_NS == 0:
            quat = joint_quaternions(row[None, 4:8])[0]
            tf = [(t, parent, child, origins[j], quat[j]) for j, (_, parent, child, _) in enumerate(JOINTS)]
            w.add_message(ch["/tf"], t, cdr.encode_tf_message(tf), t)
            count += 1
        if i % 50 == 49:
            w.flush()
    w.finish()
    f.close()
    wall = time.perf_counter() - start
    return {"wall_s": wall, "messages": count, "bytes": path.stat().st_size}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rows", type=int, default=60_000, help="rows recorded (default 60000 = 60 s at 1 kHz)")
    p.add_argument("--compare-rows", type=int, default=60_000,
                   help="rows for the mcap-Writer comparison (default 60000; 0 skips it)")
    p.add_argument("--write-doc", action="store_true", help="write the table into docs/recording.md")
    args = p.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import docblocks
    machine = docblocks.machine_state()
    t_ns, rows = synthetic(args.rows)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs")
    table = ["| writer | wall s | CPU s | rows/s | msg/s | MB | chunks | us/row (CPU) |",
             "|---|---|---|---|---|---|---|---|"]
    n = args.rows
    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for comp, block in (("zstd", 50), ("lz4", 50), ("lz4", 1), ("", 50)):
            best = min((bench_session(Path(tmp) / f"s{k}.mcap", t_ns, rows, comp, block) for k in range(3)),
                       key=lambda r: r["wall_s"])
            results[comp, block] = best
            how = "record()" if block == 1 else f"record_block({block})"
            print(f"SessionRecorder {how:17s}, compression {comp or 'none':4s}: {n} rows in {best['wall_s']:.3f} s "
                  f"(CPU {best['cpu_s']:.3f} s)  {n / best['wall_s']:,.0f} rows/s  "
                  f"{best['messages'] / best['wall_s']:,.0f} msg/s  {best['bytes'] / 1e6:.1f} MB  "
                  f"{best['chunks']} chunks  {best['cpu_s'] / n * 1e6:.2f} us/row CPU")
            table.append(f"| SessionRecorder, `{how}`, {comp or 'no compression'} | {best['wall_s']:.3f} | "
                         f"{best['cpu_s']:.3f} | {n / best['wall_s']:,.0f} | {best['messages'] / best['wall_s']:,.0f} | "
                         f"{best['bytes'] / 1e6:.1f} | {best['chunks']} | {best['cpu_s'] / n * 1e6:.2f} |")
        ratio = None
        if args.compare_rows:
            m = min(args.compare_rows, args.rows)
            ref = bench_mcap_writer(Path(tmp) / "mcap.mcap", t_ns[:m], rows[:m])
            ours = bench_session(Path(tmp) / "ours.mcap", t_ns[:m], rows[:m], "lz4", 50)
            ratio = ref["wall_s"] / ours["wall_s"]
            print(f"mcap Writer + hand-written CDR, lz4:    {m} rows in {ref['wall_s']:.3f} s  "
                  f"{ref['messages'] / ref['wall_s']:,.0f} msg/s  {ref['bytes'] / 1e6:.1f} MB  "
                  f"{ref['wall_s'] / m * 1e6:.2f} us/row")
            print(f"ratio (mcap Writer / SessionRecorder record_block(50), same rows, lz4): {ratio:.1f}x")
            table.append(f"| `mcap` package Writer, one call per message, lz4, flushed every 50 rows | "
                         f"{ref['wall_s']:.3f} | - | {m / ref['wall_s']:,.0f} | {ref['messages'] / ref['wall_s']:,.0f} | "
                         f"{ref['bytes'] / 1e6:.1f} | - | {ref['wall_s'] / m * 1e6:.2f} (wall) |")
    if args.write_doc:
        body = "\n".join(table) + (f"\n\n{n} rows (60 s at 1 kHz, {results['lz4', 50]['messages']} messages), best of 3; "
                                    f"the `mcap` Writer takes {ratio:.1f}x the wall time of `record_block`."
                                    if ratio else "")
        print(f"wrote {docblocks.write_block('recording-speed', body, machine)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
