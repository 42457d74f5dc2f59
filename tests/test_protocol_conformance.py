"""A client written from docs/protocol.md alone, run against the emulated board (issue 14).

Nothing here imports kafsim's protocol code: framing, CRC-16, COBS and every message are written
from the document, and the parameter table, the layout string and its hash are read from the
document's generated blocks. Only the board process itself is started with kafsim's emulator
helper. If the document and the board disagree anywhere these tests exercise, they fail.
"""

from __future__ import annotations

import math
import os
import re
import select
import struct
import termios
import time
import tty

import pytest

from .cli_helpers import REPO

DOC = (REPO / "docs" / "protocol.md").read_text()
NONE = 0xFFFF


# ---------------------------------------------------------------------------------------------
# from the document: CRC-16/CCITT-FALSE, COBS, frames
def crc16(data: bytes) -> int:
    crc = 0xFFFF                                  # "initial value 0xFFFF"
    for b in data:
        crc ^= b << 8
        for _ in range(8):                        # "polynomial 0x1021 ... no reflection"
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc                                    # "no final xor"


def cobs_encode(data: bytes) -> bytes:
    out, block = bytearray(), bytearray()
    for i, b in enumerate(data):
        if b == 0:
            out += bytes([len(block) + 1]) + block
            block = bytearray()
            continue
        block.append(b)
        if len(block) == 254:                     # "code 255: no 0x00 follows"
            out += b"\xff" + block
            block = bytearray()
            if i == len(data) - 1:                # "a final block of exactly 254 ... no trailing code byte"
                return bytes(out)
    return bytes(out + bytes([len(block) + 1]) + block)


def cobs_decode(data: bytes) -> bytes:
    out, i = bytearray(), 0
    while i < len(data):
        code = data[i]
        if code == 0 or i + code > len(data):
            raise ValueError("bad COBS")
        out += data[i + 1:i + code]
        i += code
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


def frame(payload: bytes) -> bytes:
    return b"\x00" + cobs_encode(payload + crc16(payload).to_bytes(2, "little")) + b"\x00"


def unframe(stretch: bytes) -> bytes | None:
    try:
        body = cobs_decode(stretch)
    except ValueError:
        return None
    if not 4 <= len(body) <= 250 or crc16(body[:-2]) != int.from_bytes(body[-2:], "little"):
        return None
    return body[:-2]


# ---------------------------------------------------------------------------------------------
# from the document: the parameter table and the layout hash
def _block(name: str) -> str:
    m = re.search(rf"<!-- BEGIN GENERATED {name} -->\n(.*?)<!-- END GENERATED {name} -->", DOC, re.S)
    assert m, f"docs/protocol.md has no generated block {name}"
    return m.group(1)


def doc_params() -> list[dict]:
    rows = []
    for line in _block("protocol-params").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[0].isdigit():
            rows.append({"index": int(cells[0]), "name": cells[1].strip("`"), "type": cells[2],
                         "default": float(cells[4]) if cells[2] == "D" else int(cells[4])})
    return rows


PARAMS = doc_params()
INDEX = {p["name"]: p["index"] for p in PARAMS}


def doc_layout() -> tuple[str, int]:
    blk = _block("protocol-layout")
    string = "".join(re.search(r"```\n(.*?)```", blk, re.S).group(1).split("\n"))
    h = int(re.search(r"Its layout hash: \*\*`(0x[0-9a-f]{8})`\*\*", blk).group(1), 16)
    return string, h


def fnv1a32(data: bytes) -> int:
    h = 0x811C9DC5                                # "offset basis"
    for b in data:
        h = ((h ^ b) * 0x01000193) % 2 ** 32      # "h = ((h XOR b) * 0x01000193) mod 2^32"
    return h


LAYOUT, HASH = doc_layout()


# ---------------------------------------------------------------------------------------------
# from the document: messages (offsets and types of the tables)
def hello(seq, layout_hash=HASH, version=1):
    return struct.pack("<BBHI", 0x01, seq, version, layout_hash)


def config(seq, entries, n=None):
    out = struct.pack("<BBB", 0x02, seq, len(entries) if n is None else n)
    for index, value in entries:
        t = PARAMS[index]["type"] if index < len(PARAMS) else "D"
        out += struct.pack("<H", index) + (struct.pack("<d", value) if t == "D" else struct.pack("<q", value))
    return out


def start(seq, flags=0, watchdog_ms=0):
    return struct.pack("<BBBH", 0x03, seq, flags, watchdog_ms)


def sensors(seq, tick, enc=(0, 0, 0, 0), adc=(2068, 2068, 2068)):
    return struct.pack("<BBI4i3i", 0x04, seq, tick, *enc, *adc)


def stop(seq):
    return struct.pack("<BB", 0x05, seq)


def parse(p: bytes) -> dict:
    t = p[0]
    if t == 0x81:
        f = struct.unpack("<BBH16sBBBBIHHHBIIIIII3i", p)
        return {"type": t, "seq": f[1], "version": f[2], "name": f[3].rstrip(b"\0").decode(), "state": f[7],
                "layout_hash": f[8], "n_params": f[9], "watchdog_ms": f[11], "last_tick": f[13],
                "steps": f[14], "repeats": f[15], "bad_frames": f[16], "watchdog_trips": f[17],
                "pwm_applied": f[19:22]}
    if t == 0x82:
        return dict(zip(("type", "seq", "count"), struct.unpack("<BBB", p)))
    if t == 0x83:
        return dict(zip(("type", "seq", "watchdog_ms", "tick_us"), struct.unpack("<BBHI", p)))
    if t == 0x84:
        f = struct.unpack("<BBIB3i4f3fIBi", p)
        return {"type": t, "seq": f[1], "tick": f[2], "flags": f[3], "pwm": f[4:7], "ref": f[7:11],
                "status": f[14], "phase": f[15], "cycle": f[16], "raw": p[6:]}
    if t == 0x85:
        return dict(zip(("type", "seq", "last_tick", "steps", "repeats", "bad_frames", "watchdog_trips",
                         "late_ticks"), struct.unpack("<BB6I", p)))
    if t == 0xFF:
        f = struct.unpack_from("<BBBBH", p)
        return {"type": t, "seq": f[1], "code": f[2], "request": f[3], "detail": f[4], "text": p[6:].decode()}
    raise AssertionError(f"unknown reply type {t:#x}")


class Client:
    """A raw pty, the document's frames, one request at a time."""

    def __init__(self, port: str):
        self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        termios.tcflush(self.fd, termios.TCIOFLUSH)
        self.buf = b""
        self.seq = 0

    def close(self):
        os.close(self.fd)

    def next_seq(self) -> int:
        self.seq = (self.seq + 1) % 256
        return self.seq

    def send_raw(self, data: bytes):
        os.write(self.fd, data)

    def replies(self, timeout: float = 1.0, want: int = 1) -> list[dict]:
        out, deadline = [], time.monotonic() + timeout
        while len(out) < want and time.monotonic() < deadline:
            r, _, _ = select.select([self.fd], [], [], max(0.0, deadline - time.monotonic()))
            if r:
                self.buf += os.read(self.fd, 4096)
            *stretches, self.buf = self.buf.split(b"\x00")
            for s in stretches:
                if s:
                    p = unframe(s)
                    assert p is not None, f"a bad frame from the board: {s.hex()}"
                    out.append(parse(p))
        return out

    def ask(self, payload: bytes) -> dict:
        self.send_raw(frame(payload))
        got = self.replies()
        assert len(got) == 1, got
        assert got[0]["seq"] == payload[1]
        return got[0]


@pytest.fixture
def board():
    from kafsim.hw_bridge.emulator import start_emulator    # the board process, not protocol code
    with start_emulator() as emu:
        c = Client(emu.port)
        try:
            yield c
        finally:
            c.close()


def full_config(c: Client, overrides: dict | None = None, per_frame: int = 24) -> None:
    values = {p["name"]: p["default"] for p in PARAMS}
    values.update(overrides or {})
    entries = [(INDEX[n], v) for n, v in values.items()]
    for k in range(0, len(entries), per_frame):
        r = c.ask(config(c.next_seq(), entries[k:k + per_frame]))
        assert (r["type"], r["count"]) == (0x82, len(entries[k:k + per_frame]))


NO_CHECKS = {f"check_{c}": 0 for c in ("robot_rom", "session_rom", "tracking", "encoder_jump", "encoder_stuck")}


def enc_of(k: int) -> tuple:
    return (k % 7, 0, 0, 0)   # jumps of 6 counts: the encoder-jump check trips unless it is off


def run_ticks(c: Client, first: int, n: int) -> list[dict]:
    out = []
    for k in range(first, first + n):
        r = c.ask(sensors(c.next_seq(), k, enc=enc_of(k)))
        assert (r["type"], r["tick"]) == (0x84, k), r
        out.append(r)
    return out


# ---------------------------------------------------------------------------------------------
def test_the_documents_own_vectors():
    assert crc16(b"123456789") == 0x29B1
    assert fnv1a32(b"") == 0x811C9DC5 and fnv1a32(b"a") == 0xE40C292C
    for text, h in re.findall(r'`"([^"]*)"` -> `(0x[0-9a-f]{8})`', _block("protocol-layout")):
        assert fnv1a32(text.encode()) == int(h, 16), text
    assert fnv1a32(LAYOUT.encode("ascii")) == HASH                 # the hash of the string shown
    n = len(PARAMS)
    table = ",".join(f"{p['name']}:{p['type']}" for p in PARAMS)
    assert LAYOUT.endswith(f";params={n}:{table}")                 # the recipe's parameter part
    assert LAYOUT.startswith("kafsim-proto/1;") and ";ERROR=ff:<BBBBH+text;" in LAYOUT
    assert [p["index"] for p in PARAMS] == list(range(n))
    # the example frames of the document
    assert frame(stop(1)).hex(" ") == "00 05 05 01 db f2 00"
    example = re.search(r"SENSORS seq=2 tick=1000.*?:\n([0-9a-f ]+)\n", DOC).group(1)
    assert frame(sensors(2, 1000, (0, 150, -3, 0), (2069, 2069, 2070))).hex(" ") == example.strip()
    assert cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255))   # canonical final block


def test_handshake_and_errors_before_a_session(board):
    c = board
    r = c.ask(config(c.next_seq(), []))                            # before any HELLO
    assert (r["code"], r["request"], r["detail"]) == (3, 0x02, NONE)
    r = c.ask(sensors(c.next_seq(), 0))                            # no session: STATE, detail = IDLE
    assert (r["code"], r["detail"]) == (4, 0)
    r = c.ask(hello(c.next_seq(), layout_hash=0x12345678))         # another PC's hash: IDLE
    assert (r["type"], r["state"], r["layout_hash"], r["version"]) == (0x81, 0, HASH, 1)
    assert c.ask(start(c.next_seq()))["code"] == 3                  # LAYOUT
    r = c.ask(hello(c.next_seq(), version=2))                      # the board does not check version
    assert (r["type"], r["state"], r["version"]) == (0x81, 1, 1)
    r = c.ask(hello(c.next_seq()))
    assert (r["state"], r["n_params"], r["watchdog_ms"], r["last_tick"]) == (1, len(PARAMS), 100, 0xFFFFFFFF)
    assert r["name"] == "kafsim-emulator"
    # CONFIG errors and their details
    bad = config(c.next_seq(), [(0, 0)], n=2)                      # n says 2, one entry follows
    r = c.ask(bad)
    assert (r["code"], r["detail"]) == (2, len(bad))
    r = c.ask(config(c.next_seq(), [(len(PARAMS), 1.0)]))
    assert (r["code"], r["detail"]) == (5, len(PARAMS))
    r = c.ask(config(c.next_seq(), [(40000, 1.0)]))                # a u16 index above 32767 fits detail
    assert (r["code"], r["detail"]) == (5, 40000)
    r = c.ask(config(c.next_seq(), [(INDEX["n_cycles"], 2 ** 40)]))
    assert (r["code"], r["detail"]) == (6, INDEX["n_cycles"])
    assert c.ask(config(c.next_seq(), []))["count"] == 0           # an empty CONFIG is valid
    # START errors
    r = c.ask(start(c.next_seq(), flags=0x04))                     # a reserved bit
    assert (r["code"], r["detail"]) == (9, 0x04)
    r = c.ask(start(c.next_seq(), flags=0x02))                     # BOARD_SENSORS: no sensors here
    assert (r["code"], r["detail"]) == (9, 0x02)
    full_config(c, {"kp_theta": -1.0})
    r = c.ask(start(c.next_seq()))
    assert (r["code"], r["detail"]) == (7, INDEX["kp_theta"]) and r["text"].startswith("kp_theta = -1")
    assert c.ask(hello(c.next_seq()))["state"] == 1                # a refused START changed nothing
    # unknown types: answered below 0x80, never at or above
    assert c.ask(struct.pack("<BB", 0x10, c.next_seq()))["code"] == 1
    c.send_raw(frame(struct.pack("<BB", 0x90, c.next_seq())))
    assert c.replies(timeout=0.2) == []
    # garbage is counted in the board's bad_frames
    before = c.ask(hello(c.next_seq()))["bad_frames"]
    c.send_raw(b"\x00\x12\x34\x56\x00")
    assert c.ask(hello(c.next_seq()))["bad_frames"] == before + 1


def test_a_session_ticks_repeats_stop_and_staged_parameters(board):
    c = board
    c.ask(hello(c.next_seq()))
    full_config(c, {"n_cycles": 1, "kp_theta": 150.0}, per_frame=24)   # 24 entries a frame: valid
    seq = c.next_seq()
    r = c.ask(start(seq))
    assert (r["type"], r["watchdog_ms"], r["tick_us"]) == (0x83, 100, 1000)
    assert c.ask(start(seq))["type"] == 0x83                       # the same START again: ACK again
    r = c.ask(start(c.next_seq()))
    assert (r["code"], r["detail"]) == (4, 2)                      # a new START while running
    r = c.ask(config(c.next_seq(), []))
    assert (r["code"], r["detail"]) == (4, 2)                      # CONFIG while running
    r = c.ask(sensors(c.next_seq(), 0xFFFFFFFF))                   # the reserved tick, even as the first
    assert (r["code"], r["detail"]) == (8, NONE)
    first = run_ticks(c, 0, 30)
    r = c.ask(sensors(c.next_seq(), 29, enc=(99, 9, 9, 9)))        # a repeat, even with other values
    assert r["flags"] & 1 and r["raw"][1:] == first[-1]["raw"][1:]
    r = c.ask(sensors(c.next_seq(), 31))                           # a gap
    assert (r["code"], r["detail"]) == (8, NONE)
    # HELLO during the session: status only; another hash is remembered until STOP
    r = c.ask(hello(c.next_seq(), layout_hash=1))
    assert (r["state"], r["last_tick"], r["steps"]) == (2, 29, 30)
    run_ticks(c, 30, 5)                                            # the session goes on
    r = c.ask(stop(c.next_seq()))
    assert (r["type"], r["last_tick"], r["steps"], r["repeats"]) == (0x85, 34, 35, 1)
    h = c.ask(hello(c.next_seq(), layout_hash=1))
    assert (h["state"], h["last_tick"]) == (0, 34)                 # IDLE: the last HELLO did not match
    again = c.ask(stop(c.next_seq()))                              # a repeated STOP: the same counters
    assert {k: v for k, v in again.items() if k != "seq"} == {k: v for k, v in r.items() if k != "seq"}
    # staged parameters survive STOP/START: the same inputs give the same outputs
    h = c.ask(hello(c.next_seq()))                                 # back to READY: this resets them ...
    assert h["state"] == 1
    full_config(c, {"n_cycles": 1, **NO_CHECKS}, per_frame=6)
    assert c.ask(start(c.next_seq()))["type"] == 0x83
    a = run_ticks(c, 0, 40)
    c.ask(stop(c.next_seq()))
    assert c.ask(start(c.next_seq()))["type"] == 0x83             # ... but STOP does not
    b = run_ticks(c, 0, 40)
    assert [x["raw"] for x in a] == [x["raw"] for x in b]
    c.ask(stop(c.next_seq()))
    c.ask(hello(c.next_seq()))                                     # not running: defaults again
    assert c.ask(start(c.next_seq()))["type"] == 0x83
    d = run_ticks(c, 0, 40)
    trips = lambda xs: [bool(x["status"] & 0x8) for x in xs]      # noqa: E731  (status bit 3: TRIPPED)
    assert not any(trips(a)) and any(trips(d))                     # the checks are on again
    c.ask(stop(c.next_seq()))


def test_watchdog_and_replays(board):
    c = board
    c.ask(hello(c.next_seq()))
    full_config(c, {"n_cycles": 1, **NO_CHECKS})
    # 250 ms: long enough that no stall of this shared machine fires it while the PC sends ticks
    assert c.ask(start(c.next_seq(), watchdog_ms=250))["watchdog_ms"] == 250
    ticks = run_ticks(c, 0, 300)
    assert any(ticks[-1]["pwm"])
    time.sleep(0.6)                                                # silence: the watchdog fires
    h = c.ask(hello(c.next_seq()))
    assert h["pwm_applied"] == (0, 0, 0) and h["watchdog_trips"] >= 1
    r = c.ask(sensors(c.next_seq(), 299, enc=enc_of(299)))        # a replay feeds it ...
    assert r["flags"] & 0b11 == 0b11                               # REPLAY | WATCHDOG
    assert r["pwm"] == (0, 0, 0) and any(ticks[-1]["pwm"])         # the PWM applied, not the cached
    assert c.ask(hello(c.next_seq()))["pwm_applied"] == (0, 0, 0)  # ... but does not re-arm it
    r = c.ask(sensors(c.next_seq(), 300, enc=enc_of(300)))        # the next new tick does
    assert r["flags"] & 0b10 and not r["flags"] & 1
    assert c.ask(hello(c.next_seq()))["pwm_applied"] == tuple(r["pwm"])
    s = c.ask(stop(c.next_seq()))
    assert s["watchdog_trips"] >= 1 and (s["steps"], s["last_tick"]) == (301, 300)


# ---------------------------------------------------------------------------------------------
# issue 22, points 16-22: what the document leaves no longer open, each checked against the board
HIL = (REPO / "docs" / "hil.md").read_text()
TRIPPED, TRIP_STUCK, JOINT_THETA = 1 << 3, 1 << 8, 1 << 16       # docs/controller.md status word


def _doc_block(doc: str, name: str) -> str:
    m = re.search(rf"<!-- BEGIN GENERATED {name} -->\n(.*?)<!-- END GENERATED {name} -->", doc, re.S)
    assert m, name
    return m.group(1)


def test_the_config_frame_count_is_the_tables():
    """Point 16: "frames of N entries, so F frames for the P parameters" agrees with the table."""
    blk = _block("protocol-config-frames")
    m = re.search(r"frames of \*\*(\d+) entries\*\*.*?\*\*(\d+) frames\*\* for the (\d+) parameters", blk)
    per, frames, n = map(int, m.groups())
    assert n == len(PARAMS) and frames == -(-n // per)
    assert "16 frames for 93" not in DOC


def test_hello_reply_state_is_the_state_after_the_hello(board):
    """Point 17: HELLO_REPLY's state is the one the HELLO leaves (the document says "after")."""
    assert "the state **after** this HELLO was handled" in DOC
    c = board
    assert c.ask(hello(c.next_seq()))["state"] == 1                 # from IDLE: READY (before: IDLE)
    assert c.ask(hello(c.next_seq(), layout_hash=7))["state"] == 0  # from READY: IDLE (before: READY)
    assert c.ask(hello(c.next_seq()))["state"] == 1
    full_config(c, NO_CHECKS)
    assert c.ask(start(c.next_seq()))["type"] == 0x83
    assert c.ask(hello(c.next_seq(), layout_hash=7))["state"] == 2  # a running session stays RUNNING
    c.ask(stop(c.next_seq()))
    assert c.ask(hello(c.next_seq()))["state"] == 1


def _order() -> dict[str, list[str]]:
    """The document's table "The order of the checks": request -> its ERROR codes in order."""
    sec = DOC.split("### The order of the checks", 1)[1].split("\n## ", 1)[0]
    out = {}
    for line in sec.splitlines():
        cells = [x.strip() for x in line.strip().strip("|").split("|")]
        if len(cells) == 2 and cells[0] in ("HELLO", "CONFIG", "START", "SENSORS", "STOP"):
            out[cells[0]] = re.findall(r"`([A-Z_]+)`", cells[1])
    return out


CODES = {"UNKNOWN_TYPE": 1, "LENGTH": 2, "LAYOUT": 3, "STATE": 4, "PARAM_INDEX": 5, "PARAM_VALUE": 6,
         "PARAM_INIT": 7, "TICK": 8, "UNSUPPORTED": 9, "WATCHDOG": 10}


def test_the_order_of_the_checks(board):
    """Point 18: a request that fails two checks gets the code of the one the document lists first."""
    order = _order()
    assert set(order) == {"HELLO", "CONFIG", "START", "SENSORS", "STOP"}
    c = board

    def expect(payload, first, then):
        """``payload`` fails the checks ``first`` and ``then``: the board answers ``first``."""
        req = {0x01: "HELLO", 0x02: "CONFIG", 0x03: "START", 0x04: "SENSORS", 0x05: "STOP"}[payload[0]]
        codes = order[req]
        assert first in codes and then in codes and codes.index(first) < codes.index(then), (req, codes)
        r = c.ask(payload)
        assert (r["type"], r["code"]) == (0xFF, CODES[first]), (req, first, then, r)

    # IDLE (no HELLO yet)
    expect(sensors(c.next_seq(), 0)[:-1], "LENGTH", "STATE")          # 33 bytes, no session
    expect(sensors(c.next_seq(), 0xFFFFFFFF), "STATE", "TICK")
    expect(config(c.next_seq(), [(0, 0)], n=2), "LENGTH", "LAYOUT")
    expect(config(c.next_seq(), [(len(PARAMS), 1.0)]), "LAYOUT", "PARAM_INDEX")
    expect(start(c.next_seq())[:-1], "LENGTH", "LAYOUT")
    expect(start(c.next_seq(), flags=0x04), "LAYOUT", "UNSUPPORTED")
    # READY
    c.ask(hello(c.next_seq()))
    expect(sensors(c.next_seq(), 0)[:-1], "LENGTH", "STATE")          # the case the document names
    bad_int = (INDEX["n_cycles"], 2 ** 40)
    r = c.ask(config(c.next_seq(), [bad_int, (len(PARAMS), 1.0)]))   # entries in frame order
    assert (r["code"], r["detail"]) == (6, INDEX["n_cycles"])
    r = c.ask(config(c.next_seq(), [(len(PARAMS), 1.0), bad_int]))
    assert (r["code"], r["detail"]) == (5, len(PARAMS))
    full_config(c, {"kp_theta": -1.0})
    expect(start(c.next_seq(), flags=0x04), "UNSUPPORTED", "PARAM_INIT")
    assert c.ask(start(c.next_seq()))["code"] == 7                    # and alone: PARAM_INIT
    # RUNNING
    full_config(c, {"n_cycles": 1, **NO_CHECKS})
    seq = c.next_seq()
    assert c.ask(start(seq))["type"] == 0x83
    expect(config(c.next_seq(), [(0, 0)], n=2), "LENGTH", "STATE")
    c.ask(hello(c.next_seq(), layout_hash=7))                         # the hash no longer matches
    expect(config(c.next_seq(), []), "STATE", "LAYOUT")
    expect(start(c.next_seq(), flags=0x04), "STATE", "UNSUPPORTED")
    r = c.ask(start(seq, flags=0x04))                                 # the running session's seq: ACK
    assert r["type"] == 0x83
    expect(sensors(c.next_seq(), 0xFFFFFFFF)[:-1], "LENGTH", "TICK")
    run_ticks(c, 0, 3)
    expect(sensors(c.next_seq(), 9)[:-1], "LENGTH", "TICK")
    r = c.ask(hello(c.next_seq())[:-1])
    assert r["code"] == 2 and order["HELLO"][0] == "LENGTH"
    r = c.ask(stop(c.next_seq()) + b"\x00")
    assert r["code"] == 2 and order["STOP"][0] == "LENGTH"
    c.ask(stop(c.next_seq()))


def _rule_examples() -> list[tuple[dict, str]]:
    """The document's "START's cross-parameter rules": every refused example and the parameter named."""
    out = []
    for line in _block("protocol-start-rules").splitlines():
        cells = [x.strip() for x in line.strip().strip("|").split("|")]
        if len(cells) != 5 or not cells[0].isdigit():
            continue
        examples, named = cells[3].split("; "), cells[4].split("; ")
        assert len(examples) == len(named), line
        for ex, nm in zip(examples, named):
            values = {}
            for name, value in re.findall(r"`(\w+) = ([^`]+)`", ex):
                values[name] = float(value) if PARAMS[INDEX[name]]["type"] == "D" else int(value)
            n, idx = re.fullmatch(r"`(\w+)` \((\d+)\)", nm).groups()
            assert INDEX[n] == int(idx), nm
            out.append((values, n))
    return out


def test_every_documented_start_rule_is_refused_as_documented(board):
    """Point 19: each example of the document, set alone on the defaults, is refused at START with
    PARAM_INIT, the documented parameter's index as detail and its name first in the text."""
    examples = _rule_examples()
    assert len(examples) >= 40
    c = board
    for values, named in examples:
        c.ask(hello(c.next_seq()))                                    # staged parameters: defaults
        full_config(c, values)
        r = c.ask(start(c.next_seq()))
        assert (r["type"], r["code"], r["detail"]) == (0xFF, 7, INDEX[named]), (values, r)
        assert r["text"].startswith(f"{named} = ") and " is not allowed: " in r["text"], r["text"]
    c.ask(hello(c.next_seq()))
    full_config(c, {})
    assert c.ask(start(c.next_seq()))["type"] == 0x83                 # the defaults pass every rule
    c.ask(stop(c.next_seq()))


def test_the_documented_sensor_formulas_are_what_the_board_reads(board):
    """Point 20: counts and codes made with the document's client formulas read back, on the board,
    as the angles and currents they came from (within a count and a code). With cal_time = 0 the
    first tick's reference is the measured pose and its torque estimate is kt*trans_ratio*i."""
    assert "client: count_j = index_offset_j + floor(enc_sign_j * q_j * counts_per_rev * enc_gear_j / (2*pi))" in DOC
    c = board
    P_ = {p["name"]: p["default"] for p in PARAMS}
    params = {"cal_time": 0.0, "enc_sign_theta": -1, "index_offset_theta": 123, "index_offset_alpha": -40,
              "enc_gear_psi": 2.0, **NO_CHECKS}
    P_.update(params)
    joints, motors = ("theta", "phi", "alpha", "psi"), ("theta", "phi", "alpha")
    cases = [((0.3, 0.2, -0.35, 0.1), (0.0, 0.0, 0.0)), ((-0.61, -0.25, 0.5, -0.12), (1.3, -0.4, 0.25)),
             ((1.2, 0.05, -0.9, 0.6), (-2.0, 0.7, -0.05))]
    for q, amps in cases:
        c.ask(hello(c.next_seq()))
        full_config(c, params)
        assert c.ask(start(c.next_seq()))["type"] == 0x83
        counts, codes = [], []
        for j, qj in zip(joints, q):
            cpr, gear = P_["counts_per_rev"], P_[f"enc_gear_{j}"]
            counts.append(P_[f"index_offset_{j}"] + math.floor(P_[f"enc_sign_{j}"] * qj * cpr * gear / (2 * math.pi)))
        full = 2 ** P_["adc_bits"]
        for m, i in zip(motors, amps):
            v = P_[f"adc_divider_{m}"] * (P_[f"cs_offset_{m}"] + P_[f"cs_sensitivity_{m}"] * i)
            codes.append(min(full - 1, max(0, math.floor(v / P_["adc_vref"] * full))))
        r = c.ask(sensors(c.next_seq(), 0, enc=tuple(counts), adc=tuple(codes)))
        assert r["type"] == 0x84 and r["phase"] == 0, r
        torque = struct.unpack("<3f", r["raw"][29:41])
        for k, (j, qj) in enumerate(zip(joints, q)):
            cpr, gear = P_["counts_per_rev"], P_[f"enc_gear_{j}"]
            board_angle = P_[f"enc_sign_{j}"] * (counts[k] - P_[f"index_offset_{j}"]) * 2 * math.pi / (cpr * gear)
            assert r["ref"][k] == struct.unpack("<f", struct.pack("<f", board_angle))[0], (j, r["ref"][k])
            assert abs(board_angle - qj) <= 2 * math.pi / (cpr * gear) + 1e-12, (j, board_angle, qj)
        for k, (m, i) in enumerate(zip(motors, amps)):
            i_board = (codes[k] * P_["adc_vref"] / full / P_[f"adc_divider_{m}"] - P_[f"cs_offset_{m}"]) \
                / P_[f"cs_sensitivity_{m}"]
            per_code = P_["adc_vref"] / full / P_[f"adc_divider_{m}"] / P_[f"cs_sensitivity_{m}"]
            assert -per_code <= i_board - i <= 1e-12, (m, i_board, i)        # floor: at most one code below
            assert torque[k] == pytest.approx(P_[f"kt_{m}"] * P_[f"trans_ratio_{m}"] * i_board, rel=1e-6, abs=1e-6)
        c.ask(stop(c.next_seq()))
    # the document's worked numbers
    assert math.floor(math.radians(90) * 800 / (2 * math.pi)) == 200 and "90 deg\nof theta is count 200" in DOC
    assert math.floor(2 / 3 * 2.5 / 3.3 * 4096) == 2068 and "Zero current is code 2068" in DOC


def test_the_crude_plant_trip_of_hil_md_on_the_board(board):
    """Point 21: docs/hil.md's figure, the documented plant run against the emulated board: the trip
    comes at the documented tick, counted from the first tick with the calibration included."""
    blk = _doc_block(HIL, "hil-crude-plant")
    gain = float(re.search(r"count_j = R\(([0-9.e-]+) \* \(PWM_j", blk).group(1))
    rows = [[x.strip() for x in line.strip("|").split("|")] for line in blk.splitlines()
            if re.match(r"\| 2068 \|", line)]
    row = next(r for r in rows if "floor" in r[1])
    tick = int(row[2])
    assert row[3] == f"{tick * 0.001:.3f} s" and row[4] == f"{(tick - 250) * 0.001:.3f} s"
    c = board
    c.ask(hello(c.next_seq()))
    full_config(c, {})                                             # every parameter at its default
    assert c.ask(start(c.next_seq()))["type"] == 0x83
    total, enc = [0.0, 0.0, 0.0], (0, 0, 0, 0)
    for k in range(tick + 1):
        r = c.ask(sensors(c.next_seq(), k, enc=enc, adc=(2068, 2068, 2068)))
        if r["status"] & TRIPPED:
            break
        total = [t + gain * p for t, p in zip(total, r["pwm"])]
        enc = (*(math.floor(t) for t in total), 0)
    assert k == tick and r["status"] & TRIPPED, (k, r["status"])
    assert r["status"] & TRIP_STUCK and r["status"] & JOINT_THETA
    assert "encoder stuck" in row[6] and "theta" in row[6]
    c.ask(stop(c.next_seq()))


def test_a_refused_sensors_does_not_feed_the_watchdog(board):
    """Point 22: SENSORS refused with ERROR TICK, sent faster than the watchdog, do not keep it from
    firing; the replay after it says PWM 0, as HELLO_REPLY's pwm_applied does."""
    assert "a SENSORS it refuses\n  with ERROR (`LENGTH`, `STATE`, `TICK`, `WATCHDOG`) does **not**" in DOC
    c = board
    c.ask(hello(c.next_seq()))
    full_config(c, {"n_cycles": 1, **NO_CHECKS})
    assert c.ask(start(c.next_seq(), watchdog_ms=250))["watchdog_ms"] == 250
    last = run_ticks(c, 0, 300)[-1]
    assert any(last["pwm"])
    t_end = time.monotonic() + 0.8
    while time.monotonic() < t_end:                                # a gap every 20 ms: ERROR TICK
        r = c.ask(sensors(c.next_seq(), 400, enc=enc_of(400)))
        assert (r["type"], r["code"]) == (0xFF, 8)
        time.sleep(0.02)
    h = c.ask(hello(c.next_seq()))
    assert h["watchdog_trips"] >= 1 and h["pwm_applied"] == (0, 0, 0)
    r = c.ask(sensors(c.next_seq(), 299, enc=enc_of(299)))        # the replay: cached, but PWM 0
    assert r["flags"] & 0b11 == 0b11 and r["pwm"] == (0, 0, 0) == h["pwm_applied"]
    assert r["raw"][13:] == last["raw"][13:]                       # ref, torque, status ... as cached
    c.ask(stop(c.next_seq()))
