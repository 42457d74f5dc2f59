"""The board side of the protocol in C: strict builds (core/kaf_proto.c, the emulator, the Due
sketch with its stub HAL) and the board's session state machine, run deterministically through
the Due sketch's own logic on the stub HAL (simulated microseconds, fake sensors)."""

from __future__ import annotations

import dataclasses
import shutil
import struct
import subprocess

import numpy as np
import pytest

from kafsim.native import _compiler
from kafsim.hw_bridge import protocol as P
from kafsim.fmus.controller import params as cp
from kafsim.fmus.controller.core_binding import STATUS, ControllerCore
from kafsim.hw_bridge.firmware import BOARD_INCLUDE_DIRS, CONTROLLER_CORE_DIR, FIRMWARE_DIR, PROTO_DIR
from kafsim.hw_bridge.testing import DUE_DIR, DcMotorPlant, SketchStub

HOST_DIR = FIRMWARE_DIR / "host"
INC = [f"-I{d}" for d in BOARD_INCLUDE_DIRS]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
HASH = P.layout_hash()
IDX = {p.name: i for i, p in enumerate(cp.PARAMS)}


def _cxx() -> str:
    for cxx in ("g++", "clang++", "c++"):
        if shutil.which(cxx):
            return cxx
    pytest.skip("no C++ compiler (the .ino and the headers' C++ check need one)")


def _cc(args, cwd=None):
    proc = subprocess.run(args, capture_output=True, text=True, cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


# ---------------------------------------------------------------------------------------------
# builds
def test_protocol_core_compiles_strictly(tmp_path):
    _cc([_compiler(), *STRICT, "-Wconversion", "-Wshadow", *INC, "-c",
         str(PROTO_DIR / "kaf_proto.c"), "-o", str(tmp_path / "p.o")])
    _cc([_cxx(), "-std=c++11", "-Wall", "-Wextra", "-Werror", "-x", "c++", "-fsyntax-only",
         *INC, str(PROTO_DIR / "kaf_proto.h")])


def test_emulator_compiles_strictly(tmp_path):
    _cc([_compiler(), *STRICT, *INC, "-o", str(tmp_path / "emu"),
         str(HOST_DIR / "kaf_emulator.c"), str(PROTO_DIR / "kaf_proto.c"), str(CONTROLLER_CORE_DIR / "kaf_ctrl.c"),
         "-lm"])


def test_due_sketch_compiles_and_links_on_the_host_with_the_stub_hal(tmp_path):
    """The sketch's C logic and the stub HAL as strict C99, the .ino as C++ (Arduino.h stub),
    linked with the core into a host program that runs setup() and loop()."""
    objs = []
    for src, inc in ((DUE_DIR / "kaf_sketch.c", [DUE_DIR, *BOARD_INCLUDE_DIRS]), (DUE_DIR / "kaf_hal_stub.c", [DUE_DIR]),
                     (PROTO_DIR / "kaf_proto.c", BOARD_INCLUDE_DIRS),
                     (CONTROLLER_CORE_DIR / "kaf_ctrl.c", [CONTROLLER_CORE_DIR])):
        obj = tmp_path / (src.stem + ".o")
        _cc([_compiler(), *STRICT, "-Wconversion", *[f"-I{d}" for d in inc], "-c", str(src), "-o", str(obj)])
        objs.append(str(obj))
    ino = tmp_path / "kafsim_due.o"
    _cc([_cxx(), "-std=c++11", "-Wall", "-Wextra", "-Werror", "-x", "c++", f"-I{DUE_DIR / 'stub'}",
         f"-I{DUE_DIR}", *INC, "-include", "Arduino.h", "-c", str(DUE_DIR / "kafsim_due.ino"),
         "-o", str(ino)])
    main = tmp_path / "main.cpp"
    main.write_text('#include "kaf_hal_stub.h"\n#include "kaf_sketch.h"\n'
                    "void setup(); void loop();\n"
                    "int main() { setup(); for (unsigned t = 0; t < 1000; ++t) { kaf_stub_set_micros(t);"
                    " loop(); }\n return kaf_sketch_board()->state == KAF_STATE_IDLE ? 0 : 1; }\n")
    exe = tmp_path / "sketch"
    _cc([_cxx(), "-std=c++11", "-Wall", f"-I{DUE_DIR}", *INC, str(main), str(ino), *objs,
         "-lm", "-o", str(exe)])
    assert subprocess.run([str(exe)]).returncode == 0


def test_due_hal_has_every_hal_function():
    hal = (DUE_DIR / "kaf_hal.h").read_text()
    names = {line.split("(")[0].split()[-1] for line in hal.splitlines() if line.startswith(("void kaf_hal", "size_t kaf_hal", "uint32_t kaf_hal"))}
    assert len(names) == 8
    for impl in ("kaf_hal_due.cpp", "kaf_hal_stub.c"):
        text = (DUE_DIR / impl).read_text()
        assert all(f"{n}(" in text for n in names), impl


# ---------------------------------------------------------------------------------------------
# the board's session, through the sketch on the stub HAL
@pytest.fixture
def board():
    b = SketchStub()
    b.set_micros(1_000_000)
    return b


def _one(replies, cls):
    assert len(replies) == 1, replies
    assert isinstance(replies[0], cls), replies[0]
    return replies[0]


def _start(b, params=None, flags=0, watchdog_ms=0, seq=10):
    _one(b.send(P.Hello(seq=1, layout_hash=HASH)), P.HelloReply)
    for msg in P.config_messages({**cp.DEFAULTS, **(params or {})}, first_seq=2):
        assert _one(b.send(msg), P.ConfigAck).count == len(msg.entries)
    return _one(b.send(P.Start(seq=seq, flags=flags, watchdog_ms=watchdog_ms)), P.StartAck)


def test_hello_reports_the_board(board):
    h = _one(board.send(P.Hello(seq=7, layout_hash=HASH)), P.HelloReply)
    assert (h.seq, h.name, h.firmware_version, h.version) == (7, "kafsim-due", (0, 1, 0), 1)
    assert (h.layout_hash, h.n_params, h.max_payload, h.watchdog_ms) == (HASH, len(cp.PARAMS), 248, 100)
    assert h.state == P.State.READY and h.tick is None and h.pwm_applied == (0, 0, 0)


def test_a_pc_with_another_layout_hash_is_refused(board):
    h = _one(board.send(P.Hello(seq=1, layout_hash=HASH ^ 1)), P.HelloReply)
    assert h.layout_hash == HASH and h.state == P.State.IDLE  # it still says who it is
    e = _one(board.send(P.config_messages(cp.DEFAULTS)[0]), P.Error)
    assert e.code == P.ErrorCode.LAYOUT and e.request == P.Config.CODE and "layout hash" in e.text
    e = _one(board.send(P.Start(seq=3)), P.Error)
    assert e.code == P.ErrorCode.LAYOUT
    e = _one(board.send(P.Sensors(seq=4, tick=0)), P.Error)
    assert e.code == P.ErrorCode.STATE


def test_config_errors(board):
    _one(board.send(P.Hello(seq=1, layout_hash=HASH)), P.HelloReply)
    raw = bytearray(P.Config(seq=2, entries=((0, 0),)).pack())
    raw[3:5] = (len(cp.PARAMS)).to_bytes(2, "little")  # index past the table
    board.feed(P.encode_frame(bytes(raw)))
    e = _one(board.replies(), P.Error)
    assert (e.code, e.detail, e.seq) == (P.ErrorCode.PARAM_INDEX, len(cp.PARAMS), 2)
    raw[3:5] = IDX["n_cycles"].to_bytes(2, "little")
    raw[5:13] = (2**33).to_bytes(8, "little")  # not an int32
    board.feed(P.encode_frame(bytes(raw)))
    e = _one(board.replies(), P.Error)
    assert (e.code, e.detail) == (P.ErrorCode.PARAM_VALUE, IDX["n_cycles"]) and "n_cycles" in e.text
    board.feed(P.encode_frame(P.Config(seq=3, entries=((IDX["kp_theta"], 1.0),)).pack()[:-1]))
    assert _one(board.replies(), P.Error).code == P.ErrorCode.LENGTH
    # a value the core rejects: START answers with kaf_ctrl_init's own message
    _one(board.send(P.Config(seq=4, entries=((IDX["kp_theta"], -1.0),))), P.ConfigAck)
    e = _one(board.send(P.Start(seq=5)), P.Error)
    assert (e.code, e.detail) == (P.ErrorCode.PARAM_INIT, IDX["kp_theta"])
    assert e.text.startswith("kp_theta = -1 is not allowed")
    assert "kp_theta = -1 is not allowed" in e.describe() and "START" in e.describe()
    # unknown types are answered, reply types (an echo) never
    assert _one(board.send(P.Stop(seq=6)), P.StopAck)
    board.feed(P.encode_frame(b"\x07\x09"))
    e = _one(board.replies(), P.Error)
    assert (e.code, e.request, e.seq) == (P.ErrorCode.UNKNOWN_TYPE, 7, 9)
    board.feed(P.encode_frame(P.Actuate(seq=1).pack()))
    assert board.replies() == []


def _sensors(seq, tick, counts, codes):
    return P.Sensors(seq=seq, tick=tick, enc=tuple(counts), adc=tuple(codes))


def _expect(core_out, act: P.Actuate):
    """ACTUATE carries the core's outputs exactly (ref, torque_est rounded to float32)."""
    assert list(act.pwm) == core_out["pwm"]
    assert np.array(act.ref, np.float32).tobytes() == np.array(core_out["ref"], np.float32).tobytes()
    assert np.array(act.torque_est, np.float32).tobytes() == \
        np.array(core_out["torque_est"], np.float32).tobytes()
    assert (act.status, act.phase, act.cycle) == (core_out["status"], core_out["phase"], core_out["cycle"])


def test_lockstep_ticks_repeat_from_cache_and_order(board):
    ack = _start(board, {"n_cycles": 1})
    assert (ack.watchdog_ms, ack.tick_us) == (100, 1000)
    core, plant = ControllerCore({"n_cycles": 1}), DcMotorPlant({"n_cycles": 1})
    tick0, t = 500, board.now
    for k in range(300):
        counts, codes = plant.sensors()
        t += 1000
        board.set_micros(t)
        act = _one(board.send(_sensors(k % 256, tick0 + k, counts, codes)), P.Actuate)
        out = core.step(counts, codes)
        assert act.tick == tick0 + k and act.flags == 0
        _expect(out, act)
        assert board.pwm()[0] == out["pwm"]  # the board drives what it reports
        if k == 150:  # a retry of this tick, even with other values: the cached reply
            again = _one(board.send(_sensors(99, tick0 + k, [5, 5, 5, 5], [0, 0, 0])), P.Actuate)
            assert again.flags == P.ActuateFlag.REPLAY and again.seq == 99
            assert dataclasses_equal(again, act, ignore=("seq", "flags"))
        plant.advance(act.pwm, 1e-3)
    h = _one(board.send(P.Hello(seq=200, layout_hash=HASH)), P.HelloReply)
    assert (h.state, h.tick, h.stats.steps, h.stats.repeats) == (P.State.RUNNING, tick0 + 299, 300, 1)
    assert h.pwm_applied == tuple(act.pwm)
    # a gap or a step back is refused: the board never skips nor re-steps a tick
    for bad in (tick0 + 301, tick0 + 100):
        e = _one(board.send(_sensors(201, bad, [0] * 4, [0] * 3)), P.Error)
        assert e.code == P.ErrorCode.TICK and f"tick {bad} after tick {tick0 + 299}" in e.text
    # START again: the same seq is answered (a lost START_ACK), another one refused
    assert _one(board.send(P.Start(seq=10)), P.StartAck)
    assert _one(board.send(P.Start(seq=11)), P.Error).code == P.ErrorCode.STATE
    assert _one(board.send(P.config_messages(cp.DEFAULTS)[0]), P.Error).code == P.ErrorCode.STATE
    stop = _one(board.send(P.Stop(seq=12)), P.StopAck)
    assert stop.stats == P.BoardStats(tick0 + 299, 300, 1, 0, 0, 0)
    assert board.pwm()[0] == [0, 0, 0]
    assert _one(board.send(P.Stop(seq=13)), P.StopAck).stats == stop.stats  # idempotent
    assert _one(board.send(_sensors(1, tick0 + 300, [0] * 4, [0] * 3)), P.Error).code == P.ErrorCode.STATE


def dataclasses_equal(a, b, ignore=()):
    da, db = dataclasses.asdict(a), dataclasses.asdict(b)
    for k in ignore:
        da.pop(k), db.pop(k)
    return da == db


def test_watchdog_zeroes_pwm_after_the_stated_silence(board):
    params = {"n_cycles": 1, "cal_time": 0.0}     # no start-up calibration: the motors run from tick 0
    _start(board, params, watchdog_ms=20)
    plant = DcMotorPlant(params)
    t = board.now
    for k in range(50):
        counts, codes = plant.sensors()
        t += 1000
        board.set_micros(t)
        act = _one(board.send(_sensors(k, k, counts, codes)), P.Actuate)
        plant.advance(act.pwm, 1e-3)
    pwm = board.pwm()[0]
    assert any(pwm), "the approach drives the motors"
    assert list(act.pwm) == pwm                         # ACTUATE says what the board applies
    board.set_micros(t + 19_999)
    board.loop(3)
    assert board.pwm()[0] == pwm and board.log_count == 0
    board.set_micros(t + 20_000)  # exactly the stated silence after the last SENSORS
    board.loop()
    assert board.pwm()[0] == [0, 0, 0]
    assert board.log_count == 1
    assert board.last_log == (f"watchdog: no SENSORS for 20 ms after tick 49: PWM zeroed "
                              f"(was {pwm[0]} {pwm[1]} {pwm[2]})")
    board.set_micros(t + 200_000)
    board.loop(5)
    assert board.log_count == 1  # once per silence
    h = _one(board.send(P.Hello(seq=90, layout_hash=HASH)), P.HelloReply)
    assert h.pwm_applied == (0, 0, 0) and h.stats.watchdog_trips == 1 and h.state == P.State.RUNNING
    # the PC retries tick 49, then goes on with tick 50: both replies report the watchdog
    again = _one(board.send(_sensors(91, 49, counts, codes)), P.Actuate)
    assert again.flags == P.ActuateFlag.REPLAY | P.ActuateFlag.WATCHDOG
    assert board.pwm()[0] == [0, 0, 0]  # a replay does not drive the motors again ...
    assert again.pwm == (0, 0, 0)       # ... and says so: its PWM is the applied one, not the cached
    assert (again.ref, again.torque_est, again.status) == (act.ref, act.torque_est, act.status)
    counts, codes = plant.sensors()
    nxt = _one(board.send(_sensors(92, 50, counts, codes)), P.Actuate)
    assert nxt.flags == P.ActuateFlag.WATCHDOG
    assert board.pwm()[0] == list(nxt.pwm)
    board.set_micros(t + 201_000)
    assert _one(board.send(_sensors(93, 51, counts, codes)), P.Actuate).flags == 0
    assert _one(board.send(P.Stop(seq=94)), P.StopAck).stats.watchdog_trips == 1


def test_a_refused_sensors_does_not_feed_the_watchdog(board):
    """Only a SENSORS answered with ACTUATE (a new tick or a replay) feeds the watchdog; one refused
    with ERROR (LENGTH, TICK: a gap or the reserved tick) does not (docs/protocol.md)."""
    params = {"n_cycles": 1, "cal_time": 0.0}
    _start(board, params, watchdog_ms=20)
    plant = DcMotorPlant(params)
    t = board.now
    for k in range(30):
        counts, codes = plant.sensors()
        t += 1000
        board.set_micros(t)
        plant.advance(_one(board.send(_sensors(k, k, counts, codes)), P.Actuate).pwm, 1e-3)
    assert any(board.pwm()[0])
    refused = [_sensors(40, 31, counts, codes),                     # a gap: TICK
               struct.pack("<BBI4i3i", 0x04, 41, 0xFFFFFFFF, *counts, *codes),   # the reserved tick: TICK
               P.Sensors(seq=42, tick=30, enc=tuple(counts), adc=tuple(codes)).pack()[:-1]]     # 33 bytes
    for dt, msg in zip((5_000, 10_000, 15_000, 19_999), refused * 2):
        board.set_micros(t + dt)
        if isinstance(msg, bytes):
            board.feed(P.encode_frame(msg))
            err = _one(board.replies(), P.Error)
        else:
            err = _one(board.send(msg), P.Error)
        assert err.code in (P.ErrorCode.TICK, P.ErrorCode.LENGTH), err
        assert any(board.pwm()[0]) and board.log_count == 0
    board.set_micros(t + 20_000)        # 20 ms after the last SENSORS that was answered
    board.loop()
    assert board.pwm()[0] == [0, 0, 0] and board.log_count == 1
    assert "after tick 29" in board.last_log
    again = _one(board.send(_sensors(50, 29, counts, codes)), P.Actuate)   # a replay does feed it
    assert again.flags == P.ActuateFlag.REPLAY | P.ActuateFlag.WATCHDOG and again.pwm == (0, 0, 0)


def test_no_watchdog_before_the_first_tick_or_after_stop(board):
    _start(board, watchdog_ms=5)
    board.set_micros(board.now + 1_000_000)
    board.loop()
    assert board.log_count == 0  # nothing driven yet: the session may take long to begin
    _one(board.send(_sensors(1, 0, [0] * 4, [2069] * 3)), P.Actuate)
    _one(board.send(P.Stop(seq=2)), P.StopAck)
    board.set_micros(board.now + 1_000_000)
    board.loop()
    assert board.log_count == 0


def test_paced_mode_counts_late_ticks(board):
    _start(board, flags=P.StartFlag.PACED)
    t = board.now
    arrivals = [t + 1000 * k for k in range(10)] + [t + 11_600, t + 12_600, t + 14_200]
    flags = []
    for k, ta in enumerate(arrivals):
        board.set_micros(ta)
        flags.append(_one(board.send(_sensors(k, k, [0] * 4, [2069] * 3)), P.Actuate).flags)
    assert flags == [0] * 10 + [P.ActuateFlag.LATE, 0, P.ActuateFlag.LATE]
    assert _one(board.send(P.Stop(seq=50)), P.StopAck).stats.late_ticks == 2


def test_board_sensors_mode_reads_the_hal(board):
    _start(board, flags=P.StartFlag.BOARD_SENSORS)
    core = ControllerCore()
    for k, (counts, codes) in enumerate([([3, 1, 0, 0], [2069, 2000, 2100]), ([4, 2, 1, 0], [2100, 2069, 2069])]):
        board.set_sensors(counts, codes)
        act = _one(board.send(_sensors(k, k, [9] * 4, [9] * 3)), P.Actuate)  # values ignored
        _expect(core.step(counts, codes), act)


def test_watchdog_latches_in_a_board_sensor_session(board):
    """With its own sensors the board drives a real robot: after a silence it must not resume."""
    params = {"n_cycles": 1, "cal_time": 0.0}     # no start-up calibration: the motors run from tick 0
    _start(board, params, flags=P.StartFlag.BOARD_SENSORS, watchdog_ms=20)
    plant = DcMotorPlant(params)
    t = board.now
    for k in range(50):
        counts, codes = plant.sensors()
        board.set_sensors(counts, codes)
        t += 1000
        board.set_micros(t)
        act = _one(board.send(_sensors(k, k, [0] * 4, [0] * 3)), P.Actuate)
        plant.advance(act.pwm, 1e-3)
    assert any(board.pwm()[0])
    board.set_micros(t + 20_000)
    board.loop()
    assert board.pwm()[0] == [0, 0, 0] and board.log_count == 1
    retry = _one(board.send(_sensors(60, 49, [0] * 4, [0] * 3)), P.Actuate)
    assert retry.flags == P.ActuateFlag.REPLAY | P.ActuateFlag.WATCHDOG
    assert any(act.pwm) and retry.pwm == (0, 0, 0)       # the cached tick drove; the motors are off now
    for k in range(3):                   # the next ticks are refused, and the motors stay off
        err = _one(board.send(_sensors(61 + k, 50, [0] * 4, [0] * 3)), P.Error)
        assert err.code == P.ErrorCode.WATCHDOG and "STOP" in err.text
        assert board.pwm()[0] == [0, 0, 0]
    assert _one(board.send(P.Stop(seq=70)), P.StopAck).stats.watchdog_trips == 1
    _start(board, {"n_cycles": 1}, flags=P.StartFlag.BOARD_SENSORS, seq=71)     # a new session runs
    assert isinstance(_one(board.send(_sensors(72, 0, [0] * 4, [0] * 3)), P.Actuate), P.Actuate)


def test_garbage_is_counted_and_skipped(board):
    _one(board.send(P.Hello(seq=1, layout_hash=HASH)), P.HelloReply)
    board.feed(b"\x00\x13\x37\x00\xff" * 3 + b"\x01" * 300)
    h = _one(board.send(P.Hello(seq=2, layout_hash=HASH)), P.HelloReply)
    assert h.stats.bad_frames == 6 and h.seq == 2  # 3 x [13 37], 2 x [ff], 1 overlong


def test_status_word_passes_through_with_a_trip(board):
    _start(board)
    core = ControllerCore()
    for k, counts in enumerate(([0, 0, 0, 0], [-200, 0, 0, 0])):  # -90 deg: outside the robot ROM
        act = _one(board.send(_sensors(k, k, counts, [2069] * 3)), P.Actuate)
        out = core.step(counts, [2069] * 3)
        _expect(out, act)
    assert act.status & STATUS["TRIPPED"] and act.status & STATUS["JOINT_THETA"] and act.pwm == (0, 0, 0)
