"""Every figure of issue 26 in one run: size, cost and memory of recording a real session.

One default session (``paper-sim``, subject 2, the C step kernel) of ``--seconds`` simulated
seconds is run three times in this process: unrecorded, recorded (what ``kafsim run`` does) with
the recorder's default compression, and recorded with each other compression offered. Printed:

1. **Cost**: wall and CPU time per simulated second, recorded and unrecorded, and the CPU time of
   the recorder's writer thread (``McapWriter.worker_cpu_s``) against the rest of the process
   (the step kernel's thread). CPU time is meaningful on a loaded machine, wall time is not.
2. **Size**: MB per minute of session; bytes per tick by part: CDR payload per channel (the
   uncompressed message bodies), MCAP message-record headers (31 bytes a message), chunk record
   headers, message indexes, everything else (header, schemas, channels, metadata, attachment,
   summary, footer); the compression ratio of the chunks.
3. **Levers**, exact (sizes are deterministic): the same chunks' records recompressed with every
   compression and level (LZ4, zstd 1/3/9, none); the file without message indexes; the file
   with 2 / 4 consecutive chunks merged (more simulated time per chunk, which the crash bound
   forbids unless the hand-over shrinks, ``docs/recording.md``); the integer signals (encoder
   counts, ADC codes) as ``std_msgs/msg/Int32MultiArray`` (raw CDR bytes).
4. **Review**: the .rrd that ``kafsim view --rrd-only`` writes for the recording, its size and
   its conversion time (wall and CPU).
5. **Memory**: peak RSS of ``kafsim run --duration S`` in a child process for each ``--rss``
   duration (default 60; ``--rss 60,600`` for the long-session comparison).

Usage::

    .venv/bin/python benchmarks/bench_recording_size.py [--seconds 60] [--rss 60,600] [--write-doc]

``--write-doc`` writes the tables into docs/recording.md (generated block ``recording-size``).
"""

from __future__ import annotations

import argparse
import os
import resource
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docblocks import machine_state, write_block  # noqa: E402

__all__ = ["file_parts", "recompressed_size", "main"]

_MAGIC = 8


def _records(buf, pos: int, end: int):
    """(opcode, body start, body end) of the records in ``buf[pos:end]``."""
    while pos + 9 <= end:
        op, n = struct.unpack_from("<BQ", buf, pos)
        yield op, pos + 9, pos + 9 + n
        pos += 9 + n


def _decompress(comp: str, data: bytes, size: int) -> bytes:
    if comp == "":
        return data
    if comp == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    import zstandard
    return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)


def file_parts(path: Path) -> dict:
    """Walk an MCAP file: bytes of each part, payload bytes and counts per channel, and the
    uncompressed records of every chunk (for recompression)."""
    buf = path.read_bytes()
    topics: dict[int, str] = {}
    out = {"file": len(buf), "chunk_head": 0, "chunk_data": 0, "chunk_uncompressed": 0, "index": 0,
           "message_head": 0, "other": 0, "chunks": [], "payload": {}, "count": {}, "compression": set()}
    data_end = len(buf) - _MAGIC
    for op, b0, b1 in _records(buf, _MAGIC, data_end):
        if op == 0x06:                      # Chunk
            t0, t1, usize, crc, clen = struct.unpack_from("<QQQII", buf, b0)
            comp = bytes(buf[b0 + 32:b0 + 32 + clen]).decode()
            dpos = b0 + 32 + clen
            (dlen,) = struct.unpack_from("<Q", buf, dpos)
            data = bytes(buf[dpos + 8:dpos + 8 + dlen])
            out["chunk_head"] += 9 + (dpos + 8 - b0)
            out["chunk_data"] += dlen
            out["chunk_uncompressed"] += usize
            out["compression"].add(comp)
            recs = _decompress(comp, data, usize)
            out["chunks"].append(recs)
            for mop, m0, m1 in _records(recs, 0, len(recs)):
                if mop == 0x05:
                    (cid,) = struct.unpack_from("<H", recs, m0)
                    out["payload"][cid] = out["payload"].get(cid, 0) + (m1 - m0 - 22)
                    out["count"][cid] = out["count"].get(cid, 0) + 1
                    out["message_head"] += 31
                elif mop == 0x04:
                    pass
        elif op == 0x07:                    # MessageIndex
            out["index"] += b1 - b0 + 9
        else:
            if op == 0x04:                  # Channel: id, schema, topic
                cid, _ = struct.unpack_from("<HH", buf, b0)
                (n,) = struct.unpack_from("<I", buf, b0 + 4)
                topics[cid] = bytes(buf[b0 + 8:b0 + 8 + n]).decode()
            out["other"] += b1 - b0 + 9
            if op == 0x02:                  # Footer: the rest is the magic
                break
    out["other"] += 2 * _MAGIC
    out["topics"] = topics
    return out


def _compressor(comp: str, level: int | None):
    if comp == "lz4":
        import lz4.frame
        return lz4.frame.compress
    if comp == "zstd":
        import zstandard
        return zstandard.ZstdCompressor(level=level or 3).compress
    return lambda b: b


def recompressed_size(chunks: list[bytes], comp: str, level: int | None = None, merge: int = 1) -> tuple[int, float]:
    """Compressed bytes of the chunks' records (``merge`` consecutive chunks joined into one), and
    the CPU seconds the compression took."""
    fn = _compressor(comp, level)
    total, c0 = 0, time.process_time()
    for i in range(0, len(chunks), merge):
        total += len(fn(b"".join(chunks[i:i + merge])))
    return total, time.process_time() - c0


def _index_bytes(n_per_channel: dict[int, int], n_chunks: int, merge: int) -> int:
    """Message index bytes for the same messages in ``n_chunks / merge`` chunks (15 bytes a
    channel and chunk, 16 a message; only channels with messages in a chunk get one: the per-tick
    channels in every chunk)."""
    msgs = sum(n_per_channel.values())
    per_tick = [c for c, n in n_per_channel.items() if n >= n_chunks]
    return 16 * msgs + 15 * len(per_tick) * -(-n_chunks // merge) + 15 * (len(n_per_channel) - len(per_tick))


def _session(seconds: float, record: str | None, tmp: Path, indexes: bool | None = None):
    """(result, wall s, CPU s, writer-thread CPU s, path) of one default session; ``record`` None:
    unrecorded, else the compression (``indexes``: message indexes, None the default)."""
    from kafsim.orchestrator.recording import session as rsession
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.sessions import run_session
    from kafsim.sessions.recorder import open_recorder
    os.environ["KAFSIM_STEP_KERNEL"] = "1"
    sc = load_scenario("paper-sim")
    rec, path = None, None
    if record is not None:
        old = rsession.DEFAULT_COMPRESSION
        rsession.DEFAULT_COMPRESSION = record
        try:
            rec, path = open_recorder(tmp / f"s_{record or 'none'}_{indexes}.mcap", sc)
            if indexes is not None:
                rec._w.message_indexes = indexes
            inner, spent = rec.record_block, [0.0]

            def timed_block(t_ns, rows):                 # wall time of the hand-over, on the kernel's thread
                w = time.perf_counter()
                inner(t_ns, rows)
                spent[0] += time.perf_counter() - w
            rec.record_block = timed_block
        finally:
            rsession.DEFAULT_COMPRESSION = old
    w0, c0 = time.perf_counter(), time.process_time()
    res = run_session(sc, duration_s=seconds, recorder=rec)
    if rec is not None:
        rec.close()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    assert res.error is None, res.error
    worker = rec._w.worker_cpu_s if rec is not None else 0.0
    _session.handover_wait_s = rec._w.handover_wait_s if rec is not None else 0.0
    _session.record_block_s = spent[0] if rec is not None else 0.0
    return res, wall, cpu, worker, path


def _peak_rss_mb(seconds: float, tmp: Path, record: bool = True) -> tuple[float, float]:
    """Peak RSS (MB) and wall time of ``kafsim run --duration seconds`` (recorded, with enough cycles
    to last that long) in a child process."""
    out = tmp / f"rss_{seconds:g}.mcap"
    hwm = tmp / "hwm.txt"
    # the child's own high-water mark (VmHWM of its address space): the rusage of a forked child
    # counts the parent's memory at the fork
    code = ("import atexit, sys\n"
            "def hwm():\n"
            "    line = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]\n"
            f"    open({str(hwm)!r}, 'w').write(line.split()[1])\n"
            "atexit.register(hwm)\n"
            "from kafsim.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    cycles = int(seconds // 20) + 2              # a cpm cycle is 20 s: the session lasts the duration
    cmd = [sys.executable, "-c", code, "run", "paper-sim", "--duration", f"{seconds:g}",
           "--set", f"controller.n_cycles={cycles}", "--quiet"]
    cmd += ["--record", str(out)] if record else ["--no-record"]
    w0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if proc.returncode:
        raise RuntimeError(f"{' '.join(cmd[3:])} exited {proc.returncode}: {proc.stderr[-2000:]}")
    out.unlink(missing_ok=True)
    return int(hwm.read_text()) / 1024, time.perf_counter() - w0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of the session (default 60)")
    p.add_argument("--rss", default="60", help="durations, s, whose peak RSS is measured (comma-separated; '' none)")
    p.add_argument("--write-doc", action="store_true", help="write the tables into docs/recording.md")
    args = p.parse_args(argv)
    machine = machine_state()
    from kafsim.orchestrator.recording import session as rsession
    from kafsim.orchestrator.recording.writer import COMPRESSIONS, ZSTD_LEVEL
    default = rsession.DEFAULT_COMPRESSION
    s = args.seconds
    lines: list[str] = []

    def say(text=""):
        print(text)
        lines.append(text)

    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        # ---------------------------------------------------------------- cost
        _session(min(s, 2.0), None, tmp)                   # warm-up: builds, caches
        dflt = f"{default or 'none'}, {'with' if rsession.DEFAULT_MESSAGE_INDEXES else 'no'} message indexes"
        runs = {"unrecorded": _session(s, None, tmp), dflt: _session(s, default, tmp)}
        wait_default, block_default = _session.handover_wait_s, _session.record_block_s
        for comp in COMPRESSIONS:
            for indexes in (True, False):
                name = f"{comp or 'none'}, {'with' if indexes else 'no'} message indexes"
                if name not in runs:
                    runs[name] = _session(s, comp, tmp, indexes)
        base = runs["unrecorded"]
        steps = base[0].steps
        say(f"Cost: {s:g} s default session ({steps} ticks), C step kernel; wall time is NOT meaningful on a loaded "
            f"machine, CPU time is (process CPU, all threads).")
        say("")
        say("| run | wall s / sim s | CPU s / sim s | writer thread CPU s / sim s | rest CPU s / sim s | "
            "CPU vs unrecorded | MB / min | read_recording CPU s / sim s |")
        say("|---|---|---|---|---|---|---|---|")
        from kafsim.orchestrator.recording.reader import read_recording
        for name, (_, wall, cpu, worker, fpath) in runs.items():
            label = name if name == "unrecorded" else f"recorded, {name}" + (" (default)" if name == dflt else "")
            size = read = "-"
            if fpath is not None:
                size = f"{fpath.stat().st_size / 1e6 / (s / 60):.2f}"
                c0 = time.process_time()
                r = read_recording(fpath)
                for topic in ("/joint_states/measured", "/joint_states/reference"):
                    r.joint_states(topic)
                read = f"{(time.process_time() - c0) / s:.4f}"
            say(f"| {label} | {wall / s:.4f} | {cpu / s:.4f} | {worker / s:.4f} | {(cpu - worker) / s:.4f} | "
                f"{100 * (cpu / base[2] - 1):+.0f} % | {size} | {read} |")
        say("")
        say(f"The kernel's thread spent {block_default / s * 1e3:.2f} ms a simulated second (wall) in "
            f"`record_block`, of which {wait_default / s * 1e3:.2f} ms waiting for the chunk before to be written; "
            "the rest is the copy, the hand-over and waiting for the interpreter lock.")
        say("")

        # ---------------------------------------------------------------- size
        path = runs[dflt][4]
        parts = file_parts(path)
        n_ticks = steps
        topics = parts["topics"]
        mb_min = parts["file"] / 1e6 / (s / 60)
        chunks = parts["chunks"]
        n_chunks = len(chunks)
        ratio = parts["chunk_uncompressed"] / max(parts["chunk_data"], 1)
        say(f"Size: {parts['file'] / 1e6:.2f} MB for {s:g} s = **{mb_min:.2f} MB a minute** of session "
            f"({default or 'no'} compression, {n_chunks} chunks, {sum(parts['count'].values())} messages); "
            f"chunks compressed {ratio:.2f}x.")
        say("")
        say("| part | bytes a tick (uncompressed) | share of uncompressed | messages a tick |")
        say("|---|---|---|---|")
        unc_total = parts["chunk_uncompressed"] + parts["chunk_head"] + parts["index"] + parts["other"]
        for cid in sorted(parts["payload"], key=lambda c: -parts["payload"][c]):
            b = parts["payload"][cid]
            say(f"| CDR payload `{topics.get(cid, cid)}` | {b / n_ticks:.1f} | {100 * b / unc_total:.1f} % | "
                f"{parts['count'][cid] / n_ticks:.3f} |")
        say(f"| MCAP message record headers (31 B each) | {parts['message_head'] / n_ticks:.1f} | "
            f"{100 * parts['message_head'] / unc_total:.1f} % | |")
        say(f"| chunk record headers | {parts['chunk_head'] / n_ticks:.2f} | "
            f"{100 * parts['chunk_head'] / unc_total:.2f} % | |")
        say(f"| message indexes (not compressed) | {parts['index'] / n_ticks:.1f} | "
            f"{100 * parts['index'] / unc_total:.1f} % | |")
        say(f"| header, schemas, channels, metadata, attachment, summary, footer | {parts['other'] / n_ticks:.2f} | "
            f"{100 * parts['other'] / unc_total:.2f} % | |")
        say("")
        fixed = parts["chunk_head"] + parts["index"] + parts["other"]
        say(f"In the file: compressed chunk data {parts['chunk_data'] / n_ticks:.1f} B a tick, message indexes "
            f"{parts['index'] / n_ticks:.1f} B a tick ({100 * parts['index'] / parts['file']:.0f} % of the file), "
            f"the rest {(parts['chunk_head'] + parts['other']) / n_ticks:.2f} B a tick.")
        say("")

        # ---------------------------------------------------------------- levers
        say("Levers, exact (the same records; MB a minute of session; chunk compression CPU per simulated s):")
        say("")
        say("| lever | file MB / min | vs the recorded file | compression CPU s / sim s |")
        say("|---|---|---|---|")

        def row(label, chunk_bytes, index_bytes, cpu, n_ch=n_chunks):
            size = chunk_bytes + index_bytes + parts["other"] + parts["chunk_head"] * n_ch / n_chunks
            say(f"| {label} | {size / 1e6 / (s / 60):.2f} | {100 * (size / parts['file'] - 1):+.1f} % | "
                f"{cpu / s:.4f} |")

        idx = parts["index"]
        for comp, level in (("lz4", None), ("zstd", 1), ("zstd", 3), ("zstd", 9), ("", None)):
            b, cpu = recompressed_size(chunks, comp, level)
            row(f"{comp or 'no compression'}{'' if level is None else f' level {level}'}", b, idx, cpu)
        zl = ZSTD_LEVEL
        zb, zcpu = recompressed_size(chunks, "zstd", zl)
        row(f"zstd {zl}, no message indexes", zb, 0, zcpu)
        for merge in (2, 4):
            b, cpu = recompressed_size(chunks, "zstd", zl, merge)
            row(f"zstd {zl}, {merge} chunks merged ({merge * 50} ms a chunk: breaks the crash bound)", b,
                _index_bytes(parts["count"], n_chunks, merge), cpu, -(-n_chunks // merge))
        # integer signals: Float64MultiArray of k values -> Int32MultiArray of k values, 4 bytes less a value
        ints = {c: parts["count"][c] for c, t in topics.items() if t in ("/sensors/encoder_counts", "/sensors/adc_codes")}
        k = {"/sensors/encoder_counts": 4, "/sensors/adc_codes": 3}
        saved = sum(n * 4 * k[topics[c]] for c, n in ints.items())
        say(f"| integer signals as Int32MultiArray (uncompressed CDR only) | - | "
            f"{-saved / n_ticks:.0f} B a tick uncompressed ({-100 * saved / parts['chunk_uncompressed']:.1f} % of the "
            f"chunks' records) | - |")
        say("")

        # ---------------------------------------------------------------- review
        from kafsim.orchestrator.recording.review import write_review
        rrd = tmp / "review.rrd"
        w0, c0 = time.perf_counter(), time.process_time()
        write_review([path], rrd)
        rw, rc = time.perf_counter() - w0, time.process_time() - c0
        say(f"Review: `kafsim view --rrd-only` of the recording writes {rrd.stat().st_size / 1e6:.1f} MB of .rrd "
            f"({rrd.stat().st_size / parts['file']:.2f}x the MCAP) in {rw:.2f} s wall, {rc:.2f} s CPU.")
        from rerun.chunk import RrdReader
        kinds: dict[str, int] = {}
        for c in RrdReader(str(rrd)).stream().to_chunks():
            rb = c.to_record_batch()
            for name in rb.schema.names:
                kind = name.split(":")[0]
                kinds[kind] = kinds.get(kind, 0) + rb.column(name).nbytes
        total = sum(kinds.values())
        top = sorted(kinds.items(), key=lambda kv: -kv[1])[:4]
        say("Its columns before the .rrd's own compression: " + ", ".join(
            f"{k} {v / 1e6:.1f} MB ({100 * v / total:.0f} %)" for k, v in top) + f" of {total / 1e6:.1f} MB "
            "(a row id of 16 bytes and a time of 8 bytes for every point of every entity).")
        say("")

        # ---------------------------------------------------------------- memory
        durations = [float(x) for x in args.rss.split(",") if x.strip()]
        if durations:
            say("| `kafsim run --duration S --set controller.n_cycles=S/20+2` | peak RSS MB, recorded | "
                "peak RSS MB, `--no-record` | wall s, recorded |")
            say("|---|---|---|---|")
            for d in durations:
                rss, wall = _peak_rss_mb(d, tmp)
                bare, _ = _peak_rss_mb(d, tmp, record=False)
                say(f"| {d:g} s | {rss:.0f} | {bare:.0f} | {wall:.1f} |")
            say("")
        say(f"This process's peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB.")
    if args.write_doc:
        print(f"wrote {write_block('recording-size', chr(10).join(lines).rstrip(), machine)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
