"""Issue 16: the session review (``kafsim view``): a fault session's .rrd holds what a reviewer needs
(status flags with the trip, tracking error with its RMS, the summary document, the properties, one
timeline), two sessions share one recording, a cut session says so, and the event texts say what
happened."""

from __future__ import annotations

import re

import numpy as np
import pytest

from kafsim.orchestrator.metrics import rms_tracking_error_deg
from kafsim.orchestrator.recording.reader import read_recording
from kafsim.orchestrator.recording.recovery import RECOVERED_EVENT_PREFIX
from kafsim.orchestrator.recording.review import (FLAG_GROUPS, FLAG_HIGH, TIMELINE, flag_lane, load_session,
                                                  session_summary)
from tests.cli_helpers import REPO, assert_clean_input_error, kafsim

pytestmark = pytest.mark.integration


def _run(path, scenario, **kw):
    from kafsim.sessions.recorder import open_recorder
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.sessions import run_session
    sc = load_scenario(scenario)
    rec, _ = open_recorder(path, sc)
    try:
        res = run_session(sc, recorder=rec, **kw)
    finally:
        rec.close()
    return res


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    d = tmp_path_factory.mktemp("review")
    fault, paper = d / "fault.mcap", d / "paper.mcap"
    return {"dir": d, "fault": fault, "fault_res": _run(fault, "fault-stuck-encoder"),
            "paper": paper, "paper_res": _run(paper, "paper-sim")}


def _rrd(path):
    """entity -> list of (is_static, record batch) of the recording store; and the blueprint's views."""
    from rerun.chunk import RrdReader
    r = RrdReader(str(path))
    out = {}
    for c in r.stream(store=r.recordings()[0]).to_chunks():
        out.setdefault(c.entity_path, []).append((c.is_static, c.to_record_batch()))
    views = {}
    for c in r.stream(store=r.blueprints()[0]).to_chunks():
        m = re.match(r"/view/([0-9a-f-]+)(/(\w+))?$", c.entity_path)
        if not m:
            continue
        rb = c.to_record_batch()
        v = views.setdefault(m.group(1), {})
        for n in rb.schema.names:
            if n.startswith(("ViewBlueprint:", "ViewContents:", "TimeAxis:", "ScalarAxis:", "EyeControls3D:")):
                val = rb.column(n).to_pylist()[-1]
                key = n.split(":")[1]
                v[key] = val if key == "query" else val[0]
    return out, views


def _series(chunks, entity):
    """(t_ns, values (n, k)) of a temporal Scalars entity, and its SeriesLines names."""
    ts, vs, names = [], [], None
    for static, rb in chunks[entity]:
        if static:
            if "SeriesLines:names" in rb.schema.names:
                names = rb.column("SeriesLines:names").to_pylist()[-1]
            continue
        assert [n for n in rb.schema.names if rb.schema.field(n).metadata.get(b"rerun:kind") == b"index"] == [TIMELINE]
        ts.append(rb.column(TIMELINE).cast("int64").to_numpy())
        col = rb.column("Scalars:scalars")
        vs.append(col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1))
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    return t[order], np.concatenate(vs)[order], names


def _text(chunks, entity, component):
    return [rb.column(component).to_pylist()[-1][0] for _, rb in chunks[entity] if component in rb.schema.names]


def test_fault_session_review_has_flags_trip_error_summary_and_properties(sessions, tmp_path):
    src = tmp_path / "fault.mcap"
    src.write_bytes(sessions["fault"].read_bytes())
    proc = kafsim("view", src, "--rrd-only", timeout=300)
    assert proc.returncode == 0, proc.stderr
    rrd = tmp_path / "fault.rrd"
    rec = read_recording(src)
    trip = next(e for e in rec.events() if e.text.startswith("safety trip"))
    fault = next(e for e in rec.events() if e.text.startswith("fault injected"))
    assert trip.t_ns == sessions["fault_res"].log.t_ns[np.argmax(
        sessions["fault_res"].log.column("status").astype(int) & 8 > 0)]         # the tick TRIPPED was set
    assert f"wrote {rrd}" in proc.stdout and "safety_trip" in proc.stdout and f"trip at {trip.t:.3f} s" in proc.stdout
    chunks, views = _rrd(rrd)

    # every status flag is its own named series; the trip's cause and joint rise at the trip tick
    for group, names in FLAG_GROUPS.items():
        t, lanes, got = _series(chunks, f"/controller/status/{group.replace(' ', '_')}")
        assert got == names
        bits = np.round((lanes - [flag_lane(i, len(names)) for i in range(len(names))]) / FLAG_HIGH)
        assert set(np.unique(bits)) <= {0.0, 1.0}
        set_at = {n: (int(t[np.argmax(bits[:, i] > 0)]) if bits[:, i].any() else None) for i, n in enumerate(names)}
        if group == "trip cause":
            assert set_at == {n: (trip.t_ns if n == "TRIP_ENCODER_STUCK" else None) for n in names}
        elif group == "trip joint":
            assert set_at == {n: (trip.t_ns if n == "JOINT_THETA" else None) for n in names}
        else:
            assert set_at["TRIPPED"] == trip.t_ns and set_at["FINISHED"] is None and set_at["RUNNING"] == 0
            running = bits[:, names.index("RUNNING")]
            assert running[t < trip.t_ns].all() and not running[t >= trip.t_ns].any()

    # the tracking error, in degrees, with its RMS (the run summary's) in its name
    ref, meas = rec.joint_states("/joint_states/reference"), rec.joint_states("/joint_states/measured")
    rms = rms_tracking_error_deg(ref.position, meas.position)
    for k, j in enumerate(("theta", "phi", "alpha")):
        t, err, names = _series(chunks, f"/joints/{j}/tracking_error")
        assert np.array_equal(t, meas.t_ns)
        assert np.allclose(err[:, 0], np.degrees(ref.position[:, k] - meas.position[:, k]),
                           rtol=0, atol=1e-12)
        assert f"RMS {rms[j]:.3f}" in names[0]
        t, ang, names = _series(chunks, f"/joints/{j}/angle")
        assert names == [f"{j} reference", f"{j} measured"]
        assert np.allclose(ang[:, 1], np.degrees(meas.position[:, k]), rtol=0, atol=1e-12)
    for entity in ("/joints/psi/velocity", "/joints/psi/effort", "/motors/theta/duty", "/motors/alpha/voltage",
                   "/motors/phi/current", "/motors/theta/torque"):
        t, v, names = _series(chunks, entity)
        assert len(t) == len(meas.t_ns) and names, entity
    # step series (drawn StepAfter) hold their change points only (issue 26): held to every tick,
    # they are the recorded values exactly, and they are fewer points than ticks
    for entity, topic, col in (("/sensors/theta/encoder_count", "/sensors/encoder_counts", [0]),
                               ("/sensors/alpha/adc_code", "/sensors/adc_codes", [2]),
                               ("/controller/phase_cycle", "/controller/status", [1, 2])):
        t, v, names = _series(chunks, entity)
        t_all, data, _ = rec.float_arrays(topic)
        held = v[np.searchsorted(t, t_all, side="right") - 1]
        assert names and t[0] == t_all[0] and t[-1] == t_all[-1], entity
        assert held.tobytes() == np.ascontiguousarray(data[:, col]).tobytes(), entity
        assert len(t) < len(t_all) // 2, entity
    assert _series(chunks, "/motors/theta/torque")[2] == ["theta torque (plant)", "theta torque estimated (controller)"]

    # the trip and the fault are marked in every plot
    trip_marks = [e for e in chunks if e.startswith("/markers/") and e.endswith("_safety_trip")]
    fault_marks = [e for e in chunks if e.startswith("/markers/") and e.endswith("_fault")]
    ts_views = [v for v in views.values() if v.get("class_identifier") == "TimeSeries"]
    assert len(trip_marks) >= 30 and len(fault_marks) == len(trip_marks)
    assert all(_series(chunks, e)[0][0] == trip.t_ns for e in trip_marks)
    for v in ts_views:
        assert any(q.endswith("_safety_trip") for q in v["query"]), v["display_name"]

    # the summary document: outcome, trip, the paper's bounds, RMS, events
    doc = _text(chunks, "/summary", "TextDocument:text")[0]
    for word in ("SAFETY TRIP", f"trip at **{trip.t:.3f} s**", "encoder stuck", "joint **theta**", "< 1.5", "< 0.6",
                 f"{rms['theta']:.3f} meets", f"{rms['phi']:.3f} **EXCEEDS**", "fault injected: theta encoder stuck",
                 "session end (safety trip)"):
        assert word in doc, word

    # the session's identity as recording properties
    meta = rec.metadata["kafsim"]
    props = {e: rb for e, items in chunks.items() if e.startswith("/__properties") for _, rb in items}
    session = props["/__properties/session"]

    def prop(name):
        col = [n for n in session.schema.names if n.endswith(f":{name}") or n == name][0]
        return session.column(col).to_pylist()[-1][0]
    assert prop("scenario") == "fault-stuck-encoder" and prop("subject") == "2"
    assert prop("start_time_utc") == meta["wall_clock_start"] and prop("git_revision") == meta["git_revision"]
    assert prop("kafsim_version") == meta["kafsim_version"]
    toml = props["/__properties/scenario\\ TOML"]
    scenario = (REPO / "scenarios" / "fault-stuck-encoder.toml").read_text()
    assert toml.column(toml.schema.names[-1]).to_pylist()[-1][0] == scenario
    name = [rb.column("RecordingInfo:name").to_pylist()[-1][0] for _, rb in chunks["/__properties"]
            if "RecordingInfo:name" in rb.schema.names]
    assert name and name[0].startswith("fault-stuck-encoder s2")

    # the events, with their own texts; one timeline from 0
    assert _all(chunks, "/events", "TextLog:text") == [e.text for e in rec.events()]
    for e, items in chunks.items():
        for static, rb in items:
            if not static:
                idx = [n for n in rb.schema.names if rb.schema.field(n).metadata.get(b"rerun:kind") == b"index"]
                assert idx == [TIMELINE], (e, idx)

    # the layout: plots over the whole session (0 to the end), a fixed camera on the leg
    by_name = {v.get("display_name"): v for v in views.values()}
    assert {"theta (deg)", "phi (deg)", "alpha (deg)", "summary", "leg", "events"} <= set(by_name)
    end = trip.t_ns + 100_000_000                                  # the session stops 100 ms after the trip
    assert end == int(_series(chunks, "/joints/theta/angle")[0][-1])
    for v in ts_views:
        if "close-up" not in v["display_name"]:
            assert v["view_range"]["start"] == 0 and end <= v["view_range"]["end"] <= end * 1.03
    start = fault.t_ns - 300_000_000                               # from 0.3 s before the fault
    assert any(f"close-up from {start * 1e-9:.2f} s" in v["display_name"] and v["view_range"]["start"] == start
               for v in ts_views)
    assert by_name["leg"]["position"] and by_name["leg"]["look_target"]


def _all(chunks, entity, component):
    """Every value of a temporal list component, in time order."""
    rows = []
    for static, rb in chunks[entity]:
        if not static and component in rb.schema.names:
            t = rb.column(TIMELINE).cast("int64").to_pylist()
            rows += list(zip(t, [v[0] for v in rb.column(component).to_pylist()]))
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def test_summary_from_the_recording_equals_the_run_summary(sessions):
    from kafsim.orchestrator.session import peak_currents, summarise
    for key in ("fault", "paper"):
        res = sessions[f"{key}_res"]
        want = summarise(res)
        got = session_summary(load_session(sessions[key]))
        for j in ("theta", "phi", "alpha"):
            assert got["rms_deg"][j] == pytest.approx(want["rms_deg"][j], abs=1e-9)
            assert got["peak_current_a"][j] == pytest.approx(peak_currents(res)[j], abs=1e-12)
        assert got["peak_torque_nm"] == pytest.approx(want["peak_torque_nm"], abs=1e-12)
        assert set(got["rom_deg"]) == set(want["rom_deg"])
        for j, (lo, hi) in want["rom_deg"].items():
            assert got["rom_deg"][j] == pytest.approx([lo, hi], abs=1e-9)
        assert got["stop_reason"] == res.stop_reason
        assert got["outcome"] == ("safety_trip" if res.tripped else "completed")
    fault = session_summary(load_session(sessions["fault"]))
    trip = next(e for e in sessions["fault_res"].events if e.text.startswith("safety trip"))
    assert fault["trip"] == {"t": pytest.approx(trip.t_ns * 1e-9), "cause": "encoder stuck (motor-model mismatch)",
                             "joint": "theta"}
    assert fault["faults"] == [{"t": pytest.approx(12.0), "text": "theta encoder stuck"}]


def test_event_texts_say_what_happened(sessions):
    paper = [e.text for e in sessions["paper_res"].events]
    ramps = [t for t in paper if t.startswith("ramp")]
    assert ramps == [f"ramp {d} (cycle {c})" for c in (1, 2, 3) for d in ("A->B", "B->A")]
    dwells = [t for t in paper if t.startswith("dwell")]
    assert dwells == ["dwell at A (start)"] + [f"dwell at {s} (cycle {c})" for c in (1, 2, 3) for s in "BA"]
    ends = [t for t in paper if t.startswith("session") and t != "session start"]
    assert ends == ["session finished: 3 cycles done, the controller reports FINISHED"]
    assert sessions["paper_res"].stop_reason == "session finished"
    fault = [e.text for e in sessions["fault_res"].events]
    assert [t for t in fault if t.startswith("safety trip")] == [
        "safety trip: encoder stuck (motor-model mismatch) (theta); PWM set to zero"]
    assert [t for t in fault if t.startswith("session") and t != "session start"] == [
        "session end (safety trip): 100 ms after the trip, PWM at zero"]
    assert sessions["fault_res"].stop_reason == "safety trip"


def test_two_sessions_share_one_recording_and_layout(sessions, tmp_path):
    a, b = tmp_path / "baseline.mcap", tmp_path / "candidate.mcap"
    a.write_bytes(sessions["paper"].read_bytes())
    b.write_bytes(sessions["fault"].read_bytes())
    proc = kafsim("view", a, b, "--rrd-only", timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith(f"A: {a}: paper-sim, subject 2") and "completed (session finished)" in lines[0]
    assert lines[1].startswith(f"B: {b}: fault-stuck-encoder") and "safety_trip" in lines[1]
    rrd = tmp_path / "baseline_vs_candidate.rrd"
    assert lines[2].startswith(f"wrote {rrd}")
    chunks, views = _rrd(rrd)
    for lb, src in (("A", a), ("B", b)):
        meas = read_recording(src).joint_states("/joint_states/measured")
        t, ang, names = _series(chunks, f"/{lb}/joints/theta/angle")
        assert names == [f"theta reference ({lb})", f"theta measured ({lb})"]
        assert np.allclose(ang[:, 1], np.degrees(meas.position[:, 0]), rtol=0, atol=1e-12)
        assert f"/__properties/session\\ {lb}" in chunks
    theta = next(v for v in views.values() if v.get("display_name") == "theta (deg)")
    assert {"/A/joints/theta/angle", "/B/joints/theta/angle"} <= set(theta["query"])
    assert theta["view_range"]["start"] == 0 and theta["view_range"]["end"] >= 66_250_000_000
    doc = _text(chunks, "/summary", "TextDocument:text")[0]
    assert "RMS A (deg)" in doc and "RMS B (deg)" in doc and "**A: baseline.mcap**" in doc
    events = _all(chunks, "/A/events", "TextLog:text") + _all(chunks, "/B/events", "TextLog:text")
    assert "[B] safety trip: encoder stuck (motor-model mismatch) (theta); PWM set to zero" in events
    assert not (tmp_path / "baseline.rrd").exists()


def test_a_cut_recording_says_it_was_recovered_and_where(sessions, tmp_path):
    data = sessions["paper"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 3])
    assert_clean_input_error(kafsim("view", cut, "--rrd-only"), "cut.mcap", "truncated", "kafsim recover")
    proc = kafsim("view", cut, "--recover", "--rrd-only", timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "cut (recording cut (recovered))" in proc.stdout
    chunks, _ = _rrd(tmp_path / "cut.rrd")
    last = _all(chunks, "/events", "TextLog:text")[-1]
    end = int(_series(chunks, "/joints/theta/angle")[0][-1])
    assert last.startswith(RECOVERED_EVENT_PREFIX) and f"cut at t = {end * 1e-9:.3f} s" in last
    assert "CUT SHORT" in _text(chunks, "/summary", "TextDocument:text")[0]
    # kafsim recover writes the same closing event, and its file is reviewed without --recover
    assert kafsim("recover", cut).returncode == 0
    proc = kafsim("view", tmp_path / "cut.recovered.mcap", "--rrd-only", timeout=300)
    assert proc.returncode == 0, proc.stderr
    chunks, _ = _rrd(tmp_path / "cut.recovered.rrd")
    assert _all(chunks, "/events", "TextLog:text")[-1] == last


def test_view_rejects_bad_arguments(sessions, tmp_path):
    before = set(tmp_path.iterdir())
    f = sessions["fault"]
    assert_clean_input_error(kafsim("view", f, f, f, "--rrd-only"), "RECORDING", "one recording, or two")
    assert_clean_input_error(kafsim("view", f, "--out", tmp_path / "x.png", "--rrd-only"), "--out", ".rrd")
    assert_clean_input_error(kafsim("view", tmp_path / "missing.mcap", "--rrd-only"), "missing.mcap", "no such file")
    assert set(tmp_path.iterdir()) == before


def test_a_trimmed_baseline_is_reviewed_beside_a_session(sessions, tmp_path):
    """A baseline of ``kafsim test`` (issue 12: a few channels, every 5th tick, no events) opens like
    any recording, alone and as B against a full session."""
    src = REPO / "scenarios" / "baselines" / "board-emulator.mcap"
    if not src.is_file():
        pytest.skip("no committed baseline (scenarios/baselines/board-emulator.mcap)")
    b = tmp_path / "baseline.mcap"
    b.write_bytes(src.read_bytes())
    s = session_summary(load_session(b))
    assert s["outcome"] == "baseline" and "every 5th tick" in s["stop_reason"] and s["rms_deg"] is None
    a = tmp_path / "run.mcap"
    a.write_bytes(sessions["paper"].read_bytes())
    proc = kafsim("view", a, b, "--rrd-only", timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "B: " in proc.stdout and "baseline (a baseline trimmed to" in proc.stdout
    chunks, _ = _rrd(tmp_path / "run_vs_baseline.rrd")
    t, ang, names = _series(chunks, "/B/joints/theta/angle")
    meas = read_recording(b).joint_states("/joint_states/measured")
    assert names == ["theta measured (B)"] and np.allclose(ang[:, 0], np.degrees(meas.position[:, 0]), atol=1e-12)
    assert "/B/motors/theta/duty" in chunks and "/B/joints/theta/tracking_error" not in chunks
