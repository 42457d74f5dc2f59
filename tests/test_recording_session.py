"""Issue 5: a synthetic 3 s session recorded with SessionRecorder, read back by the mcap library,
by our reader and by Rerun (``rerun mcap check``, ``rerun mcap convert`` and the .rrd's content)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from kafsim.orchestrator.recording import cdr
from kafsim.orchestrator.recording.reader import RecordingError, read_recording, scan_mcap
from kafsim.orchestrator.recording.recovery import recover_file
from kafsim.orchestrator.recording.session import FLUSH_INTERVAL_NS, RECORD_COLUMNS, TOPICS, SessionRecorder
from tests.test_recording_support import (EVENTS, SCENARIO_TEXT, TICK_NS, Z_B, record_session, rerun_cli,
                                          rrd_chunks, synthetic_rows)

C = {c: i for i, c in enumerate(RECORD_COLUMNS)}
N = 3000                                              # 3 s at 1 kHz


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "synthetic.mcap"
    t_ns, rows = record_session(path, N)
    return path, t_ns, rows


@pytest.fixture(scope="module")
def rrd(session):
    path = session[0]
    out = path.with_suffix(".rrd")
    proc = rerun_cli("mcap", "convert", path, "-o", out, "--timeline-type", "duration", "--application-id", "kafsim")
    assert proc.returncode == 0, proc.stderr
    return rrd_chunks(out)


def test_record_columns_contract():
    assert RECORD_COLUMNS[:8] == ["ref_theta", "ref_phi", "ref_alpha", "ref_psi", "theta", "phi", "alpha", "psi"]
    assert RECORD_COLUMNS[12:16] == ["torque_theta", "torque_phi", "torque_alpha", "T_psi"]
    assert RECORD_COLUMNS[-3:] == ["status", "phase", "cycle"]
    assert len(RECORD_COLUMNS) == len(set(RECORD_COLUMNS)) == 38


def test_rerun_mcap_check_reports_no_problems(session):
    proc = rerun_cli("mcap", "check", "--full", session[0])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(("ok ", "warn", "err", "fail"))]
    assert len(lines) >= 14 and all(ln.startswith("ok ") for ln in lines), proc.stdout
    assert "ros2_timestamp" in proc.stdout


def test_mcap_library_reads_every_message_bit_exact(session):
    mcap_reader = pytest.importorskip("mcap.reader")
    ros2 = pytest.importorskip("mcap_ros2.decoder")
    path, t_ns, rows = session
    got: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[ros2.DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            got.setdefault(channel.topic, []).append((message.log_time, message.publish_time, msg))
        metadata = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
    assert summary.statistics.message_count == sum(len(v) for v in got.values())
    assert sorted(got) == sorted(t for t, *_ in TOPICS)
    for topic, typ, fields, _ in TOPICS[:10]:
        msgs = got[topic]
        assert [m[0] for m in msgs] == t_ns.tolist(), topic                   # log time = sim time
        assert all(m[0] == m[1] for m in msgs)                                # = publish time
        for field, cols in fields.items():
            vals = np.array([getattr(m[2], field) for m in msgs], dtype=np.float64)
            assert vals.tobytes() == np.ascontiguousarray(rows[:, cols]).tobytes(), (topic, field)
        if typ == "sensor_msgs/msg/JointState":
            assert all(list(m[2].name) == ["theta", "phi", "alpha", "psi"] for m in msgs[:5])
            stamps = [m[2].header.stamp.sec * 10**9 + m[2].header.stamp.nanosec for m in msgs]
            assert stamps == t_ns.tolist()                                   # = header stamp
    status = got["/controller/status"][0][2]
    assert status.layout.dim[0].label == "status,phase,cycle"
    assert [m[0] for m in got["/joint_states/reference"][:1]] == [0]
    assert len(got["/joint_states/reference"][0][2].velocity) == 0             # reference: position only
    # /tf at 50 Hz with the measured pose; /tf_static and /robot_description once at t = 0
    tf = got["/tf"]
    assert [m[0] for m in tf] == list(range(0, 3_000_000_000, 20_000_000))
    k = 50                                                                      # t = 1 s
    tr = tf[k][2].transforms
    assert [(x.header.frame_id, x.child_frame_id) for x in tr] == [
        ("base", "us"), ("us", "ls"), ("ls", "ff"), ("ff", "fp")]
    row = rows[k * 20]
    assert tr[0].transform.rotation.x == pytest.approx(np.sin(row[C["theta"]] / 2), abs=1e-15)
    assert tr[1].transform.rotation.z == pytest.approx(np.sin(row[C["phi"]] / 2), abs=1e-15)
    assert tr[3].transform.rotation.y == pytest.approx(np.sin(row[C["psi"]] / 2), abs=1e-15)
    assert tr[2].transform.translation.z == Z_B and tr[2].header.stamp.sec == 1
    static = got["/tf_static"]
    assert len(static) == 1 and static[0][0] == 0
    assert (static[0][2].transforms[0].header.frame_id, static[0][2].transforms[0].child_frame_id) == ("world", "base")
    desc = got["/robot_description"]
    assert len(desc) == 1 and desc[0][0] == 0 and desc[0][2].data.startswith("<?xml")
    logs = got["/rosout"]
    assert [(m[0], m[2].level, m[2].name, m[2].msg) for m in logs] == [
        (t, cdr.LOG_LEVELS[lv], "kafsim", txt) for t, lv, txt in EVENTS]
    meta = {m.name: m.metadata for m in metadata}["kafsim"]
    assert meta["subject"] == "2" and meta["scenario_name"] == "synthetic" and meta["host"]
    assert meta["wall_clock_start"].endswith("Z") and meta["tick_ns"] == str(TICK_NS)
    assert [(a.name, a.media_type, a.data.decode()) for a in attachments] == [
        ("synthetic.toml", "application/toml", SCENARIO_TEXT)]


def test_chunks_span_at_most_the_flush_interval(session):
    mcap_reader = pytest.importorskip("mcap.reader")
    with open(session[0], "rb") as f:
        idx = mcap_reader.make_reader(f).get_summary().chunk_indexes
    assert len(idx) >= 30
    assert all(c.message_end_time - c.message_start_time < FLUSH_INTERVAL_NS for c in idx)
    assert all(a.message_end_time < b.message_start_time for a, b in zip(idx, idx[1:]))   # in time order


def test_our_reader_agrees(session):
    path, t_ns, rows = session
    rec = read_recording(path)
    assert rec.complete and rec.duration_s == pytest.approx(2.999)
    meas, ref = rec.joint_states("/joint_states/measured"), rec.joint_states("/joint_states/reference")
    assert np.array_equal(meas.t_ns, t_ns) and meas.names == ["theta", "phi", "alpha", "psi"]
    assert meas.position.tobytes() == np.ascontiguousarray(rows[:, 4:8]).tobytes()
    assert meas.velocity.tobytes() == np.ascontiguousarray(rows[:, 8:12]).tobytes()
    assert meas.effort.tobytes() == np.ascontiguousarray(rows[:, 12:16]).tobytes()
    assert ref.position.tobytes() == np.ascontiguousarray(rows[:, 0:4]).tobytes() and ref.velocity.shape == (N, 0)
    t, enc, labels = rec.float_arrays("/sensors/encoder_counts")
    assert labels == ["theta,phi,alpha,psi"] and np.array_equal(enc, rows[:, 28:32])
    assert [(e.t_ns, e.level, e.text) for e in rec.events()] == EVENTS
    assert {c.topic: c.message_count for c in rec.channels}["/tf"] == 150


def test_rrd_has_plots_events_and_the_moving_leg(rrd):
    by_entity: dict[str, list] = {}
    for ent, static, rb in rrd:
        by_entity.setdefault(ent, []).append((static, rb))
    # Scalars for reference and measured positions of all four joints
    for topic in ("/joint_states/reference/position", "/joint_states/measured/position"):
        batches = [rb for static, rb in by_entity[topic] if "Scalars:scalars" in rb.schema.names]
        assert sum(rb.num_rows for rb in batches) == N, topic
        first = batches[0].slice(0, 1).to_pylist()[0]
        assert first["SeriesLines:names"] == ["theta", "phi", "alpha", "psi"]
        assert len(first["Scalars:scalars"]) == 4
    _, rows = synthetic_rows(N)
    last = [rb for _, rb in by_entity["/joint_states/measured/position"]][-1]
    assert last.slice(last.num_rows - 1).to_pylist()[0]["Scalars:scalars"] == rows[-1, 4:8].tolist()
    # the events as a TextLog
    logs = [r for _, rb in by_entity["/rosout"] if "TextLog:text" in rb.schema.names for r in rb.to_pylist()]
    assert [(r["TextLog:text"][0], r["TextLog:level"][0]) for r in logs] == [      # Rerun adds the logger name
        ("[kafsim] session start", "INFO"), ("[kafsim] phi near its limit", "WARN"),
        ("[kafsim] synthetic fault injected", "ERROR")]
    # Transform3D for every URDF joint, animated at 50 Hz, plus world -> base
    tf = [r for _, rb in by_entity["/tf"] if "Transform3D:child_frame" in rb.schema.names for r in rb.to_pylist()]
    pairs = {(r["Transform3D:parent_frame"][0], r["Transform3D:child_frame"][0]) for r in tf}
    assert pairs == {("base", "us"), ("us", "ls"), ("ls", "ff"), ("ff", "fp")}
    assert len(tf) == 4 * 150
    static_tf = [r for _, rb in by_entity["/tf_static"] if "Transform3D:child_frame" in rb.schema.names
                 for r in rb.to_pylist()]
    assert [(r["Transform3D:parent_frame"][0], r["Transform3D:child_frame"][0])
            for r in static_tf] == [("world", "base")]
    # the URDF became 3D geometry for every link
    geometry_links = {e.split("/")[3] for e in by_entity if e.startswith("/kafsim/visual_geometries/")}
    assert geometry_links == {"base", "us", "ls", "ff", "fp"}


def test_exception_in_with_block_logs_error_and_closes(tmp_path):
    path = tmp_path / "boom.mcap"
    t_ns, rows = synthetic_rows(250)
    with pytest.raises(RuntimeError, match="plant diverged"):
        with SessionRecorder(path, scenario_name="boom", tick_ns=TICK_NS, z_B=Z_B, metadata={}) as rec:
            for i in range(250):
                rec.record(int(t_ns[i]), rows[i])
            raise RuntimeError("plant diverged")
    r = read_recording(path)                         # complete: summary and footer written
    assert r.complete
    assert [(e.t_ns, e.level, e.text) for e in r.events()] == [(249_000_000, "ERROR", "RuntimeError: plant diverged")]
    assert r.channel("/joint_states/measured").message_count == 250


def test_record_rejects_bad_rows_and_times(tmp_path):
    rec = SessionRecorder(tmp_path / "x.mcap", scenario_name="x", tick_ns=TICK_NS, z_B=Z_B, metadata={})
    rec.record(5_000_000, np.zeros(len(RECORD_COLUMNS)))
    with pytest.raises(ValueError):
        rec.record(6_000_000, np.zeros(3))
    with pytest.raises(ValueError, match="back in time"):
        rec.record(4_000_000, np.zeros(len(RECORD_COLUMNS)))
    with pytest.raises(ValueError, match="level"):
        rec.log(6_000_000, "NOTICE", "x")
    rec.close()
    assert rec.close() == tmp_path / "x.mcap"        # idempotent
    with pytest.raises(ValueError, match="closed"):
        rec.record(7_000_000, np.zeros(len(RECORD_COLUMNS)))
    with pytest.raises(ValueError, match="tick_ns"):
        SessionRecorder(tmp_path / "y.mcap", scenario_name="y", tick_ns=0, z_B=Z_B, metadata={})


def test_truncated_file_raises_unless_recovered(session, tmp_path):
    data = session[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) * 2 // 3])
    with pytest.raises(RecordingError, match="truncated"):
        read_recording(cut)
    rec = read_recording(cut, recover=True)
    assert not rec.complete and 1.5 < rec.duration_s < 2.5
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(tmp_path / "junk.mcap")
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "missing.mcap")


def test_every_cut_point_recovers_a_prefix(tmp_path):
    """Cut a small recording at many byte positions: recovery keeps exactly the complete chunks."""
    path = tmp_path / "small.mcap"
    t_ns, rows = record_session(path, 400, events=[(0, "INFO", "a"), (150_000_000, "WARN", "b")])
    data = path.read_bytes()
    scan = scan_mcap(path)
    ends = sorted(c.offset for c in scan.chunks)
    rng = np.random.default_rng(1)
    cuts = sorted(set(rng.integers(60, len(data), 25).tolist()) | {e + 9 for e in ends} | {len(data) - 1})
    tried = 0
    for cut in cuts:
        src = tmp_path / f"cut{cut}.mcap"
        src.write_bytes(data[:cut])
        if not scan_mcap(src).channels:
            continue
        tried += 1
        rep = recover_file(src, tmp_path / f"rec{cut}.mcap")
        rec = read_recording(rep.output)
        n = rec.channel("/joint_states/measured").message_count
        if n:
            meas = rec.joint_states("/joint_states/measured")
            assert np.array_equal(meas.t_ns, t_ns[:n])                    # a prefix, in order
            assert meas.position.tobytes() == np.ascontiguousarray(rows[:n, 4:8]).tobytes()
        chunk_ends = [c.offset + 9 + struct.unpack_from("<Q", data, c.offset + 1)[0] for c in scan.chunks]
        assert rep.chunks == sum(1 for e in chunk_ends if e <= cut), cut
        src.unlink()
        rep.output.unlink()
    assert tried >= 20


def test_record_block_stores_the_same_as_record_row_by_row(tmp_path):
    """The same messages; the chunks of record_block end where its blocks end (it hands every block
    over before it returns: the crash bound, docs/recording.md)."""
    t_ns, rows = synthetic_rows(2500)
    blocks = ((0, 1), (1, 50), (50, 51), (51, 400), (400, 2500))   # blocks across chunk edges
    paths = {}
    for how in ("rows", "blocks"):
        p = tmp_path / f"{how}.mcap"
        rec = SessionRecorder(p, scenario_name="b", tick_ns=TICK_NS, z_B=Z_B, metadata={})
        rec.log(1_500_000, "INFO", "an event mid-chunk")
        if how == "rows":
            for i in range(len(t_ns)):
                rec.record(int(t_ns[i]), rows[i])
        else:
            for a, b in blocks:
                rec.record_block(t_ns[a:b], rows[a:b])
        rec.close()
        paths[how] = p
    from mcap.reader import make_reader

    def content(p):
        with open(p, "rb") as f:
            r = make_reader(f)
            msgs = [(c.topic, m.log_time, m.sequence, m.data) for _, c, m in r.iter_messages(log_time_order=False)]
            return msgs, [(c.message_start_time, c.message_end_time) for c in r.get_summary().chunk_indexes]
    (ma, ca), (mb, cb) = content(paths["rows"]), content(paths["blocks"])
    assert len(ma) > 10 * 2500 and ma == mb
    assert len(ca) == 2500 // 50 and all(e - s < FLUSH_INTERVAL_NS for s, e in ca + cb)
    ends = {e for _, e in cb}
    assert all(int(t_ns[b - 1]) in ends for _, b in blocks)
    rec = SessionRecorder(tmp_path / "bad.mcap", scenario_name="b", tick_ns=TICK_NS, z_B=Z_B, metadata={})
    with pytest.raises(ValueError, match="back in time"):
        rec.record_block(t_ns[5:2:-1], rows[2:5])
    with pytest.raises(ValueError, match="shape"):
        rec.record_block(t_ns[:3], rows[:2])
    rec.close()


def test_background_writer_gives_the_same_bytes_and_reports_its_errors(tmp_path):
    from kafsim.orchestrator.recording.writer import McapWriter, RecordGroup, message_record

    def write(path, background):
        w = McapWriter(path, background=background)
        sid = w.add_schema("s", "ros2msg", b"float64 x")
        a, b = w.add_channel("/a", sid), w.add_channel("/b", sid)
        g = RecordGroup([(a, b"\x00\x01\x00\x00" + bytes(8)), (b, b"\x00\x01\x00\x00" + bytes(8))], 100)
        x = g.field(0, 4, "<f8", 1)
        for chunk in range(30):
            t = np.arange(100, dtype=np.int64) * 1_000_000 + chunk * 100_000_000
            g.set_times(100, t)
            x[:, 0] = np.sin(t * 1e-9)
            w.write_chunk([("rows", g, t, 0, 50), ("record", b, int(t[50]), message_record(b, 0, int(t[50]), 0, b"e")),
                           ("rows", g, t, 50, 100)], flush=True)
        w.close()
        return path.read_bytes()
    assert write(tmp_path / "fg.mcap", False) == write(tmp_path / "bg.mcap", True)

    w = McapWriter(tmp_path / "err.mcap", background=True)
    w.write_records_chunk(b"\x05", {1: (np.array([0], np.uint64), np.array([0], np.uint64))})
    w.drain()
    w._f.close()                                   # the next chunk's write fails on the writer thread
    w.write_records_chunk(b"\x05", {1: (np.array([0], np.uint64), np.array([0], np.uint64))})
    with pytest.raises(ValueError):                # ... and the next call raises it
        w.write_records_chunk(b"\x05", {1: (np.array([0], np.uint64), np.array([0], np.uint64))})
    w.abort()


def test_at_most_one_chunk_is_in_flight(tmp_path):
    """submit() hands a job over only once the one before it is done, and record_block() hands its
    rows over before it returns (the crash bound, docs/recording.md)."""
    import time
    from kafsim.orchestrator.recording.writer import McapWriter
    w = McapWriter(tmp_path / "one.mcap", background=True)
    in_flight = []
    for k in range(20):
        w.submit(time.sleep, 0.002)                 # a slow job: the next submit must wait for it
        in_flight.append(w._jobs.unfinished_tasks)
    w.close()
    assert max(in_flight) == 1

    t_ns, rows = synthetic_rows(400)
    rec = SessionRecorder(tmp_path / "rb.mcap", scenario_name="b", tick_ns=TICK_NS, z_B=Z_B, metadata={})
    for a in range(0, 400, 37):
        rec.record_block(t_ns[a:a + 37], rows[a:a + 37])
        assert rec._n == 0 and rec._w._jobs.unfinished_tasks <= 1     # nothing held back
    rec.close()


class _PartsRecorder(SessionRecorder):
    """The chunk encoding in numpy through McapWriter.write_chunk's parts: the generic reference
    (the recorder itself does it in kaf_rec.c)."""

    def _encode_block(self, t, rows, events):
        from kafsim.orchestrator.recording import cdr
        from kafsim.orchestrator.recording.session import JOINT_NAMES, TF_PERIOD_NS, _COL, _TICK_TOPICS
        from kafsim.orchestrator.recording.urdf import joint_quaternions
        n, g, tfg = len(t), self._tick, self._tfg
        if n:
            g.set_times(n, t)
            for i, (topic, typ, fields, label) in enumerate(_TICK_TOPICS):
                offs: dict = {}
                if typ == "sensor_msgs/msg/JointState":
                    cdr.encode_joint_state(0, JOINT_NAMES, offsets=offs, **{f: np.zeros(4) for f in fields})
                    g.field(i, offs["stamp"], "<i4", 1)[:n, 0] = t // 1_000_000_000
                    g.field(i, offs["stamp"] + 4, "<u4", 1)[:n, 0] = t % 1_000_000_000
                else:
                    cdr.encode_float64_multiarray(np.zeros(fields["data"].stop - fields["data"].start), [label],
                                                  offsets=offs)
                for fname, cols in fields.items():
                    g.field(i, offs[fname], "<f8", cols.stop - cols.start)[:n] = rows[:, cols]
        slots = t // TF_PERIOD_NS
        prev = np.concatenate([[self._tf_last_slot.value], slots[:-1]]) if n else slots
        tf_rows = np.flatnonzero(slots != prev)
        m = len(tf_rows)
        if m:
            self._tf_last_slot.value = int(slots[-1])
            tt = self._tf_t[:m]
            tt[:] = t[tf_rows]
            tfg.set_times(m, tt)
            offs = {}
            cdr.encode_tf_message([(0, "a", "b", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))] * 4, offsets=offs)
            quat = joint_quaternions(rows[tf_rows][:, _COL["theta"]:_COL["theta"] + 4])
            for i in range(4):
                tfg.field(0, offs[f"stamp[{i}]"], "<i4", 1)[:m, 0] = tt // 1_000_000_000
                tfg.field(0, offs[f"stamp[{i}]"] + 4, "<u4", 1)[:m, 0] = tt % 1_000_000_000
                tfg.field(0, offs[f"rotation[{i}]"], "<f8", 4)[:m] = quat[:, i, :]
        extras = [(int(r) + 1, 0, j) for j, r in enumerate(tf_rows)]
        for k, (tl, cid, rec) in enumerate(events):
            extras.append((int(np.searchsorted(t, tl, side="left")) if n else 0, 1 + k, (cid, tl, rec)))
        extras.sort(key=lambda e: (e[0], e[1]))
        parts, r = [], 0
        for pos, kind, what in extras:
            if pos > r:
                parts.append(("rows", g, t, r, pos))
                r = pos
            parts.append(("rows", tfg, self._tf_t, what, what + 1) if kind == 0 else ("record",) + what)
        if r < n:
            parts.append(("rows", g, t, r, n))
        self._w.write_chunk(parts, flush=True)


def test_chunk_assembly_gives_the_bytes_of_the_generic_writer(tmp_path):
    t_ns, rows = synthetic_rows(1500)
    files = []
    for cls in (SessionRecorder, _PartsRecorder):
        path = tmp_path / f"{cls.__name__}.mcap"
        rec = cls(path, scenario_name="b", tick_ns=TICK_NS, z_B=Z_B, metadata={"wall_clock_start": "x", "host": "h"})
        rec.log(0, "INFO", "start")
        for a, b in ((0, 7), (7, 57), (57, 58), (58, 700), (700, 1400), (1400, 1401), (1401, 1500)):
            rec.log(int(t_ns[a]) + 500_000, "WARN", f"mid-block {a}")       # between ticks
            rec.log(int(t_ns[a]), "INFO", f"at tick {a}")
            rec.record_block(t_ns[a:b], rows[a:b])
        rec.log(int(t_ns[-1]), "INFO", "end")
        rec.close()
        files.append(path.read_bytes())
    assert files[0] == files[1]


def test_many_and_long_events_in_one_chunk(tmp_path):
    """The chunk encoder's scratch buffers grow for a block with many or long events."""
    t_ns, rows = synthetic_rows(120)
    path = tmp_path / "ev.mcap"
    rec = SessionRecorder(path, scenario_name="b", tick_ns=TICK_NS, z_B=Z_B, metadata={})
    texts = [f"event {k} " + "x" * (k * 997) for k in range(150)]
    for k, text in enumerate(texts):
        rec.log(int(t_ns[k % 40]), "INFO", text)
    rec.record_block(t_ns[:50], rows[:50])
    rec.record_block(t_ns[50:], rows[50:])
    rec.close()
    got = read_recording(path)
    assert sorted(e.text for e in got.events()) == sorted(texts)
    assert np.array_equal(got.joint_states("/joint_states/measured").t_ns, t_ns)


def test_git_revision_is_this_checkouts_commit_marked_dirty_and_unknown_outside_it(tmp_path):
    """The recording's ``git_revision`` names kafsim's own commit (``-dirty`` when tracked files differ)
    and ``unknown`` for a copy of kafsim inside somebody else's git repository (an installed wheel in
    a project's venv): never that repository's commit."""
    import importlib.util
    import shutil
    import subprocess
    from kafsim.sessions import recorder as recorder
    from tests.cli_helpers import REPO

    def git(*args, cwd=REPO):
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()

    head = git("rev-parse", "HEAD")
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    assert recorder._git_revision() == head + ("-dirty" if dirty else "")

    other = tmp_path / "project"
    (other / "venv" / "kafsim" / "sessions").mkdir(parents=True)
    copy = other / "venv" / "kafsim" / "sessions" / "recorder.py"
    shutil.copy(recorder.__file__, copy)
    git("init", "-q", cwd=other)
    git("-c", "user.name=x", "-c", "user.email=x@y", "commit", "-q", "--allow-empty", "-m", "theirs", cwd=other)
    spec = importlib.util.spec_from_file_location("glue_copy", copy)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod._git_revision() == "unknown"


def test_recording_metadata_names_the_fmus_the_session_ran(tmp_path):
    """``<FMU>_sha256`` / ``_guid`` describe the FMUs actually run: a worker's FMUs by hash (``fmu_dir``)
    and a ``--controller-fmu`` in the controller's place, not whatever the default build holds."""
    import hashlib
    import shutil
    from fmpy import read_model_description
    from kafsim.fmus.rig import build_all
    from kafsim.sessions.recorder import run_metadata
    from kafsim.orchestrator.scenario import load_scenario

    def sha(p):
        return hashlib.sha256(p.read_bytes()).hexdigest()

    built = build_all()
    sc = load_scenario("paper-sim")
    default = run_metadata(sc)
    assert default["KafPlant_sha256"] == sha(built["KafPlant"])
    assert default["KafController_sha256"] == sha(built["KafController"])
    assert "KafPatient_sha256" not in default     # built beside the rig's FMUs, not run (issue 23)

    other = tmp_path / "other.fmu"                       # any other FMU stands in for a user's controller
    shutil.copy(built["KafBoardIO"], other)
    meta = run_metadata(sc, controller_fmu=other)
    assert meta["KafController_sha256"] == sha(other) != default["KafController_sha256"]
    assert meta["KafController_guid"] == read_model_description(str(other)).guid
    assert meta["KafPlant_sha256"] == default["KafPlant_sha256"]

    worker = tmp_path / "by-hash"
    worker.mkdir()
    shutil.copy(built["KafPlant"], worker / "KafPlant.fmu")
    shutil.copy(built["KafBoardIO"], worker / "KafController.fmu")   # differs from the default build
    meta = run_metadata(sc, fmu_dir=worker)
    assert meta["KafController_sha256"] == sha(worker / "KafController.fmu") != default["KafController_sha256"]
    assert "KafBoardIO_sha256" not in meta                    # only what the worker holds


# issue 21, row "MCAP writer": a chunk written with flush=True must reach the OS before
# write_chunk (or, with the writer thread, drain()) returns; without it 0 bytes of a small chunk
# reached the OS instead of 1969 and the crash bound silently rested on luck.
@pytest.mark.parametrize("background", [False, True])
@pytest.mark.parametrize("compression", ["lz4", "zstd", ""])
@pytest.mark.parametrize("rows", [1, 20, 400])
def test_a_chunk_written_with_flush_reaches_the_os_while_the_writer_is_open(tmp_path, background,
                                                                            compression, rows):
    """After each flush=True chunk (small ones, that a process buffer would keep), a second handle
    on the file -- what a kill leaves behind -- reads every byte written so far, and recovering a
    copy of it keeps every message of every chunk."""
    from kafsim.orchestrator.recording.writer import McapWriter, RecordGroup

    path = tmp_path / "open.mcap"
    w = McapWriter(path, compression=compression, background=background)
    try:
        sid = w.add_schema("s", "ros2msg", b"float64 x")
        cid = w.add_channel("/x", sid)
        g = RecordGroup([(cid, b"\x00\x01\x00\x00" + bytes(8))], rows)
        x = g.field(0, 4, "<f8", 1)
        for chunk in range(3):
            t = np.arange(rows, dtype=np.int64) * 1_000_000 + chunk * 1_000_000_000
            g.set_times(rows, t)
            x[:, 0] = t * 1e-9
            w.write_chunk([("rows", g, t, 0, rows)], flush=True)
            w.drain()                                  # the chunk is written; no flush() called
            with open(path, "rb") as other:            # another handle: what the OS holds
                on_disk = other.read()
            assert len(on_disk) == w._pos, \
                f"chunk {chunk}: {len(on_disk)} bytes reached the OS of {w._pos} written"
            cut = tmp_path / f"cut{chunk}.mcap"
            cut.write_bytes(on_disk)
            rep = recover_file(cut, tmp_path / f"rec{chunk}.mcap")
            assert rep.chunks == chunk + 1 and rep.message_counts == {"/x": rows * (chunk + 1)}
    finally:
        w.close()


def _parse_mcap_by_the_spec(data: bytes):
    """Walk an MCAP file's top-level records (https://mcap.dev/spec) without kafsim's reader:
    returns [(chunk records (decompressed), [(channel id, [(log time, offset)])])]."""
    import lz4.frame
    assert data[:8] == b"\x89MCAP0\r\n" and data[-8:] == b"\x89MCAP0\r\n"
    pos, chunks = 8, []
    while pos < len(data) - 8:
        op, length = struct.unpack_from("<BQ", data, pos)
        body = data[pos + 9:pos + 9 + length]
        pos += 9 + length
        if op == 0x06:                                 # Chunk
            _, _, usize, _, clen = struct.unpack_from("<QQQII", body, 0)
            comp = body[32:32 + clen].decode()
            (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
            records = body[40 + clen:40 + clen + rlen]
            if comp == "lz4":
                records = lz4.frame.decompress(records)
            elif comp == "zstd":
                import zstandard
                records = zstandard.ZstdDecompressor().decompress(records, max_output_size=usize)
            assert comp in ("lz4", "zstd", "") and len(records) == usize
            chunks.append((records, []))
        elif op == 0x07:                               # MessageIndex (after its chunk)
            ch, nb = struct.unpack_from("<HI", body, 0)
            pairs = [struct.unpack_from("<QQ", body, 6 + 16 * i) for i in range(nb // 16)]
            chunks[-1][1].append((ch, pairs))
        elif op == 0x02:                               # Footer: the summary follows; done
            break
    return chunks


# issue 21, row "MCAP recovery": the messages of a file cut short outside any chunk (Message records
# in the data section) are written into new chunks whose message indexes must point at each
# message; with the offsets not advanced every offset was 0 (kafsim's and the mcap reader hid it).
@pytest.mark.parametrize("n", [1, 7, 12_345])
def test_every_message_index_offset_of_a_recovered_unchunked_file_points_at_its_message(tmp_path, n):
    """An unchunked file of n messages on two channels, cut mid-message: the recovered file, parsed by
    hand per the MCAP spec, has a message index entry for every message kept, each pointing at a
    Message record of that channel with that log time, and together covering them all once."""
    from kafsim.orchestrator.recording.writer import MAGIC, Opcode, encode_record, message_record, string_field
    recs = [MAGIC, encode_record(Opcode.HEADER, string_field("") + string_field("by hand")),
            encode_record(Opcode.SCHEMA, struct.pack("<H", 1) + string_field("s") + string_field("ros2msg")
                          + struct.pack("<I", 9) + b"float64 x")]
    for cid, topic in ((1, "/a"), (2, "/b")):
        recs.append(encode_record(Opcode.CHANNEL, struct.pack("<HH", cid, 1) + string_field(topic)
                                  + string_field("cdr") + struct.pack("<I", 0)))
    sent = {}
    for k in range(n):
        cid = 1 + (k % 3 == 2)                         # uneven interleaving of the two channels
        payload = b"\x00\x01\x00\x00" + struct.pack("<d", k) + bytes(k % 5)   # varying lengths
        recs.append(message_record(cid, k, 1_000_000 * k, 0, payload))
        sent[(cid, 1_000_000 * k)] = recs[-1]
    data = b"".join(recs)
    src = tmp_path / "loose.mcap"
    src.write_bytes(data + recs[-1][:-3] if n > 1 else data)        # a last message cut short too
    rep = recover_file(src, tmp_path / "loose.recovered.mcap")
    assert rep.messages == n
    seen = set()
    for records, indexes in _parse_mcap_by_the_spec(rep.output.read_bytes()):
        for ch, pairs in indexes:
            for log_t, off in pairs:
                op, length, mcid, _, mlog = struct.unpack_from("<BQHIQ", records, off)
                assert (op, mcid, mlog) == (Opcode.MESSAGE, ch, log_t), \
                    f"index entry (channel {ch}, t {log_t}) at offset {off} points at " \
                    f"opcode {op:#x}, channel {mcid}, t {mlog}"
                if (ch, log_t) in sent:
                    assert records[off:off + 9 + length] == sent[(ch, log_t)]
                    seen.add((ch, log_t))
    assert seen == set(sent)


# issue 26: the default compression is zstd (15 % smaller than LZ4); message indexes stay (Foxglove's
# indexed reader needs them) but a file without them (``message_indexes=False``) is still read by
# every reader and recovered
def test_a_default_recording_has_zstd_chunks_with_message_indexes(session):
    from kafsim.orchestrator.recording.session import DEFAULT_COMPRESSION
    scan = scan_mcap(session[0])
    assert DEFAULT_COMPRESSION == "zstd"
    assert scan.chunks and {c.compression for c in scan.chunks} == {"zstd"}
    chunks = _parse_mcap_by_the_spec(session[0].read_bytes())
    assert all(len(indexes) >= 10 for _, indexes in chunks)      # one per tick topic at least


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_recording_without_message_indexes_reads_the_same_everywhere(tmp_path, session, compression):
    mcap_reader = pytest.importorskip("mcap.reader")
    ros2 = pytest.importorskip("mcap_ros2.decoder")
    path = tmp_path / "noindex.mcap"
    t_ns, rows = record_session(path, N, compression=compression, message_indexes=False)
    chunks = _parse_mcap_by_the_spec(path.read_bytes())
    assert chunks and all(indexes == [] for _, indexes in chunks)
    indexed = tmp_path / "indexed.mcap"
    record_session(indexed, N, compression=compression)
    ours, ref = read_recording(path), read_recording(session[0])
    # what is left out: 16 bytes a message (a MessageIndex pair), and more
    assert path.stat().st_size < indexed.stat().st_size - 16 * ref.message_count
    assert ours.message_count == ref.message_count
    for topic in ("/joint_states/measured", "/joint_states/reference"):
        a, b = ours.joint_states(topic), ref.joint_states(topic)
        assert np.array_equal(a.t_ns, b.t_ns) and a.position.tobytes() == b.position.tobytes()
    assert [e.text for e in ours.events()] == [e.text for e in ref.events()]
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[ros2.DecoderFactory()])
        got = [(c.topic, m.log_time, d) for _, c, m, d in reader.iter_decoded_messages(log_time_order=False)]
    enc = [d for topic, _, d in got if topic == "/sensors/encoder_counts"]
    assert len(got) == ref.message_count and len(enc) == N
    assert np.array([d.data for d in enc]).tobytes() == np.ascontiguousarray(rows[:, C["encoder_count_theta"]:
                                                                                  C["encoder_count_theta"] + 4]).tobytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    rep = recover_file(cut, tmp_path / "rec.mcap")
    assert rep.chunks > 0 and rep.message_counts["/joint_states/measured"] > N // 4
