"""The PC <-> board protocol as pure functions: framing, CRC, COBS, messages. No I/O.

Specified byte by byte in ``docs/protocol.md``; the board side is ``firmware/proto/kaf_proto.c``.
In short:

* frame on the wire: ``0x00 | COBS(payload | CRC-16) | 0x00``; the CRC is CRC-16/CCITT-FALSE
  (poly 0x1021, init 0xFFFF, no reflection, no final xor) of the payload, appended
  little-endian; a payload is at most :data:`MAX_PAYLOAD` bytes, so a frame at most
  :data:`MAX_FRAME` bytes;
* payload: ``type (u8) | seq (u8) | fields``, all little-endian;
* the PC sends HELLO, CONFIG, START, SENSORS, STOP; the board answers each with the request's
  type | 0x80 (HELLO_REPLY, CONFIG_ACK, START_ACK, ACTUATE, STOP_ACK) or with ERROR;
* the layout hash (:func:`layout_hash`) covers :data:`LAYOUT` (every message layout) and the
  controller's parameter table (names, types, order): HELLO carries it both ways and the board
  refuses CONFIG and START unless the PC's hash equals its own.

Bad input of any kind (bytes that are not a valid frame, a payload that is not a valid message,
a value that does not fit its field) raises :class:`ProtocolError` and nothing else;
:class:`FrameDecoder` never raises on bytes: it counts what it discards.

Example
-------
>>> frame = encode_frame(Sensors(seq=7, tick=42, enc=(1, 2, 3, 4), adc=(2069,) * 3).pack())
>>> frame[0], frame[-1]
(0, 0)
>>> dec = FrameDecoder()
>>> [decode_message(p) for p in dec.feed(b"\\x12garbage" + frame)][0].tick
42
>>> dec.bad_frames
1
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from typing import ClassVar, Sequence

from kafsim.errors import KafsimError

from kafsim.fmus.controller.params import PARAMS, Param

__all__ = [
    "PROTOCOL_VERSION", "MAX_PAYLOAD", "MAX_BODY", "MAX_ENCODED", "MAX_FRAME", "CONFIG_MAX_ENTRIES",
    "NO_TICK", "MAX_TICK", "ProtocolError",
    "crc16", "cobs_encode", "cobs_decode", "encode_frame", "decode_frame", "FrameDecoder",
    "State", "StartFlag", "ActuateFlag", "ErrorCode", "BoardStats",
    "Hello", "HelloReply", "Config", "ConfigAck", "Start", "StartAck", "Sensors", "Actuate",
    "Stop", "StopAck", "Error", "MESSAGES", "MESSAGE_NAMES", "decode_message", "config_messages",
    "LAYOUT", "layout_string", "layout_hash", "fnv1a32",
]

PROTOCOL_VERSION = 1
#: longest payload (type .. last field, without the CRC)
MAX_PAYLOAD = 248
#: payload + CRC
MAX_BODY = MAX_PAYLOAD + 2
#: COBS of the longest body (one overhead byte per started 254 bytes)
MAX_ENCODED = MAX_BODY + MAX_BODY // 254 + 1
#: longest frame with both delimiters (253 bytes)
MAX_FRAME = MAX_ENCODED + 2
#: sentinel of ``last_tick`` in HELLO_REPLY/STOP_ACK: no tick stepped yet
NO_TICK = 0xFFFF_FFFF
#: largest tick number a SENSORS frame can carry
MAX_TICK = NO_TICK - 1
_MIN_PAYLOAD = 2  # type + seq


class ProtocolError(KafsimError, ValueError):
    """Bytes or values that are not valid in the protocol (the protocol's only error type)."""


# =============================================================================================
# CRC and COBS
def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, MSB first, no final xor.

    >>> hex(crc16(b"123456789"))
    '0x29b1'
    """
    return binascii.crc_hqx(data, crc)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result holds no 0x00 byte.

    Canonical form: a final block of exactly 254 non-zero bytes gets no trailing code byte.

    >>> cobs_encode(b"\\x11\\x00\\x00\\x22").hex()
    '0211010222'
    """
    out = bytearray()
    blocks = bytes(data).split(b"\x00")
    last = len(blocks) - 1
    for i, block in enumerate(blocks):
        while len(block) >= 254:
            out.append(0xFF)
            out += block[:254]
            block = block[254:]
            if not block and i == last:
                return bytes(out)
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises :class:`ProtocolError` on invalid input."""
    data = bytes(data)
    n = len(data)
    if n == 0:
        raise ProtocolError("empty COBS block")
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        if code == 0:
            raise ProtocolError(f"0x00 inside COBS data at byte {i}")
        j = i + code
        if j > n:
            raise ProtocolError(f"COBS block at byte {i} (code {code}) runs past the end ({n} bytes)")
        block = data[i + 1:j]
        if 0 in block:
            raise ProtocolError("0x00 inside COBS data")
        out += block
        i = j
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(payload: bytes) -> bytes:
    """``0x00 | COBS(payload | CRC-16 little-endian) | 0x00``."""
    payload = bytes(payload)
    if not _MIN_PAYLOAD <= len(payload) <= MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes: must be {_MIN_PAYLOAD} to "
                            f"{MAX_PAYLOAD} bytes")
    body = payload + crc16(payload).to_bytes(2, "little")
    return b"\x00" + cobs_encode(body) + b"\x00"


def decode_frame(encoded: bytes) -> bytes:
    """The payload of one frame given without its delimiters; checks length, COBS and CRC."""
    if len(encoded) > MAX_ENCODED:
        raise ProtocolError(f"frame of {len(encoded)} bytes: longer than {MAX_ENCODED}")
    body = cobs_decode(encoded)
    if len(body) < _MIN_PAYLOAD + 2:
        raise ProtocolError(f"frame body of {len(body)} bytes: shorter than {_MIN_PAYLOAD + 2}")
    # no "longer than MAX_BODY" check: COBS of at most MAX_ENCODED bytes decodes to at most
    # MAX_ENCODED - 1 = MAX_BODY bytes
    payload, crc = body[:-2], int.from_bytes(body[-2:], "little")
    calc = crc16(payload)
    if crc != calc:
        raise ProtocolError(f"bad CRC: frame says {crc:#06x}, payload gives {calc:#06x}")
    return payload


class FrameDecoder:
    """Streaming frame decoder: feed it any bytes, get back the payloads of the valid frames.

    Every 0x00 ends a frame and starts the next, so the decoder resynchronises on the next
    delimiter after garbage or a lost byte. A non-empty stretch between two delimiters that is
    not a valid frame (COBS, length or CRC) is discarded and counted in :attr:`bad_frames`; so
    is a stretch that grows past :data:`MAX_ENCODED` bytes without a delimiter (the decoder then
    skips to the next 0x00). Empty stretches (the back-to-back delimiters between two frames)
    are not counted. :meth:`feed` never raises for bytes input.
    """

    def __init__(self):
        self._buf = b""
        self._skipping = False
        self.bad_frames = 0
        self.frames = 0
        self.bytes_in = 0

    def reset(self) -> None:
        """Forget a partial frame (the counters are kept)."""
        self._buf, self._skipping = b"", False

    def feed(self, data: bytes) -> list[bytes]:
        data = bytes(data)
        self.bytes_in += len(data)
        if self._buf:
            data = self._buf + data
        parts = data.split(b"\x00")
        tail = parts.pop()
        out = []
        for k, part in enumerate(parts):
            if k == 0 and self._skipping:
                self._skipping = False  # the end of an overlong stretch: already counted
                continue
            if not part:
                continue
            try:
                out.append(decode_frame(part))
                self.frames += 1
            except ProtocolError:
                self.bad_frames += 1
        if parts and self._skipping:
            self._skipping = False
        if self._skipping:
            tail = b""
        elif len(tail) > MAX_ENCODED:
            self.bad_frames += 1
            self._skipping = True
            tail = b""
        self._buf = tail
        return out


# =============================================================================================
# enums and flags
class State:
    """Board session states (HELLO_REPLY ``state``)."""

    IDLE = 0     #: no HELLO with a matching layout hash yet: CONFIG and START are refused
    READY = 1    #: handshake done: CONFIG, START allowed
    RUNNING = 2  #: session running: SENSORS step the controller
    NAMES = {0: "idle", 1: "ready", 2: "running"}


class StartFlag:
    PACED = 1 << 0          #: real-time mode: the board counts ticks that arrive late
    BOARD_SENSORS = 1 << 1  #: step with the board's own encoders/ADC, not the SENSORS values


class ActuateFlag:
    REPLAY = 1 << 0    #: answered from the cache: this tick was already stepped
    WATCHDOG = 1 << 1  #: the watchdog zeroed the PWM since the previous tick was stepped
    LATE = 1 << 2      #: paced mode: this tick arrived later than 1.5 ticks after the previous


class ErrorCode:
    #: ERROR ``detail`` of a code that has none (u16; docs/protocol.md lists what each code puts there)
    DETAIL_NONE = 0xFFFF
    UNKNOWN_TYPE = 1   #: the board does not know the message type
    LENGTH = 2         #: wrong payload length for the type
    LAYOUT = 3         #: no HELLO with the board's layout hash: CONFIG/START refused
    STATE = 4          #: not allowed in the board's state (e.g. SENSORS before START)
    PARAM_INDEX = 5    #: CONFIG entry with an index past the parameter table
    PARAM_VALUE = 6    #: CONFIG value not representable (int32 out of range, NaN for an int)
    PARAM_INIT = 7     #: START: kaf_ctrl_init rejected the parameters (text: its message)
    TICK = 8           #: SENSORS tick neither the last one (repeat) nor the next one
    UNSUPPORTED = 9    #: a START flag this board cannot honour
    WATCHDOG = 10      #: a board-sensor session was stopped by the watchdog (latched until STOP)
    NAMES = {1: "unknown type", 2: "length", 3: "layout", 4: "state", 5: "parameter index",
             6: "parameter value", 7: "parameter rejected", 8: "tick order", 9: "unsupported",
             10: "watchdog latched"}


# =============================================================================================
# messages
@dataclass(frozen=True)
class BoardStats:
    """Counters of the board since power-up (HELLO_REPLY) or of the session (STOP_ACK)."""

    last_tick: int = NO_TICK   #: last tick stepped (NO_TICK: none)
    steps: int = 0             #: controller steps (one per new tick)
    repeats: int = 0           #: repeated ticks answered from the cache
    bad_frames: int = 0        #: frames the board discarded (COBS, CRC, length)
    watchdog_trips: int = 0    #: times the watchdog zeroed the PWM
    late_ticks: int = 0        #: paced mode: ticks that arrived late


def _u8(name, v):
    return _int(name, v, 0, 0xFF)


def _int(name, v, lo, hi):
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ProtocolError(f"{name} = {v!r} does not fit its field: an integer in [{lo}, {hi}]")
    return v


def _ints(name, vs, n, lo=-2**31, hi=2**31 - 1):
    vs = tuple(vs)
    if len(vs) != n:
        raise ProtocolError(f"{name} has {len(vs)} values, not {n}")
    return tuple(_int(f"{name}[{i}]", int(v) if _integral(v) else v, lo, hi) for i, v in enumerate(vs))


def _integral(v) -> bool:
    return not isinstance(v, bool) and hasattr(v, "__index__")


class _Message:
    CODE: ClassVar[int]
    FMT: ClassVar[str]
    _S: ClassVar[struct.Struct]

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "FMT" in cls.__dict__:
            cls._S = struct.Struct(cls.FMT)

    def pack(self) -> bytes:
        try:
            return self._S.pack(self.CODE, _u8("seq", self.seq), *self._fields())
        except (struct.error, OverflowError) as exc:
            raise ProtocolError(f"{type(self).__name__}: {exc}") from None

    @classmethod
    def unpack(cls, payload: bytes):
        if len(payload) != cls._S.size:
            raise ProtocolError(f"{cls.__name__} payload of {len(payload)} bytes, not {cls._S.size}")
        code, seq, *rest = cls._S.unpack(payload)
        return cls._make(seq, rest)

    @classmethod
    def _make(cls, seq, r):
        """The message from its sequence number and the unpacked fields after it (in field order)."""
        return cls(seq, *r)


@dataclass(frozen=True)
class Hello(_Message):
    """PC -> board: start of a handshake (no side effect on a running session)."""

    CODE: ClassVar[int] = 0x01
    FMT: ClassVar[str] = "<BBHI"
    seq: int = 0
    layout_hash: int = 0
    version: int = PROTOCOL_VERSION

    def _fields(self):
        return (_int("version", self.version, 0, 0xFFFF), _int("layout_hash", self.layout_hash, 0, 2**32 - 1))

    @classmethod
    def _make(cls, seq, r):
        return cls(seq, layout_hash=r[1], version=r[0])


@dataclass(frozen=True)
class HelloReply(_Message):
    """Board -> PC: who it is, its layout hash, its state and counters, the PWM it applies."""

    CODE: ClassVar[int] = 0x81
    FMT: ClassVar[str] = "<BBH16sBBBBIHHHBIIIIII3i"
    seq: int = 0
    version: int = PROTOCOL_VERSION
    name: str = ""
    firmware_version: tuple[int, int, int] = (0, 0, 0)
    state: int = State.IDLE
    layout_hash: int = 0
    n_params: int = 0
    max_payload: int = MAX_PAYLOAD
    watchdog_ms: int = 0
    session_flags: int = 0
    stats: BoardStats = field(default_factory=BoardStats)
    pwm_applied: tuple[int, int, int] = (0, 0, 0)

    @property
    def tick(self) -> int | None:
        """The last tick the board stepped, or None."""
        return None if self.stats.last_tick == NO_TICK else self.stats.last_tick

    def _fields(self):
        name = self.name.encode("utf-8")
        if len(name) > 16:
            raise ProtocolError(f"firmware name {self.name!r} longer than 16 bytes")
        s = self.stats
        return (self.version, name, *_ints("firmware_version", self.firmware_version, 3, 0, 255),
                self.state, self.layout_hash, self.n_params, self.max_payload, self.watchdog_ms,
                self.session_flags, s.last_tick, s.steps, s.repeats, s.bad_frames,
                s.watchdog_trips, s.late_ticks, *_ints("pwm_applied", self.pwm_applied, 3))

    @classmethod
    def _make(cls, seq, r):
        name = r[1].split(b"\x00", 1)[0].decode("utf-8", errors="replace")
        return cls(seq, r[0], name, tuple(r[2:5]), r[5], r[6], r[7], r[8], r[9], r[10],
                   BoardStats(*r[11:17]), tuple(r[17:20]))


@dataclass(frozen=True)
class Config(_Message):
    """PC -> board: set parameters of the next session, as (table index, value) entries.

    A value is 8 bytes: float64 for a ``double`` parameter, int64 (which must fit an int32)
    for an ``int32`` parameter, by the type in the parameter table.
    """

    CODE: ClassVar[int] = 0x02
    FMT: ClassVar[str] = "<BBB"
    ENTRY: ClassVar[str] = "<H8s"
    seq: int = 0
    entries: tuple[tuple[int, float | int], ...] = ()

    def pack(self) -> bytes:
        entries = tuple(self.entries)
        if len(entries) > CONFIG_MAX_ENTRIES:
            raise ProtocolError(f"CONFIG with {len(entries)} entries: at most {CONFIG_MAX_ENTRIES}")
        out = bytearray(struct.pack(self.FMT, self.CODE, _u8("seq", self.seq), len(entries)))
        for index, value in entries:
            out += struct.pack(self.ENTRY, _int("index", index, 0, 0xFFFF), _pack_value(index, value))
        return bytes(out)

    @classmethod
    def unpack(cls, payload: bytes):
        head = struct.calcsize(cls.FMT)
        if len(payload) < head:
            raise ProtocolError(f"CONFIG payload of {len(payload)} bytes")
        _, seq, n = struct.unpack_from(cls.FMT, payload)
        if len(payload) != head + n * _ENTRY_SIZE:
            raise ProtocolError(f"CONFIG with {n} entries must be {head + n * _ENTRY_SIZE} bytes, "
                                f"not {len(payload)}")
        entries = []
        for k in range(n):
            index, raw = struct.unpack_from(cls.ENTRY, payload, head + k * _ENTRY_SIZE)
            entries.append((index, _unpack_value(index, raw)))
        return cls(seq, tuple(entries))


_ENTRY_SIZE = struct.calcsize(Config.ENTRY)
CONFIG_MAX_ENTRIES = (MAX_PAYLOAD - struct.calcsize(Config.FMT)) // _ENTRY_SIZE


def _param(index: int) -> Param:
    if not 0 <= index < len(PARAMS):
        raise ProtocolError(f"parameter index {index}: the table has {len(PARAMS)} parameters")
    return PARAMS[index]


def _pack_value(index: int, value) -> bytes:
    p = _param(index)
    if p.ctype == "double":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProtocolError(f"{p.name} = {value!r}: a number is needed")
        return struct.pack("<d", float(value))
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return struct.pack("<q", _int(p.name, value, -2**31, 2**31 - 1))


def _unpack_value(index: int, raw: bytes):
    p = _param(index)
    if p.ctype == "double":
        return struct.unpack("<d", raw)[0]
    v = struct.unpack("<q", raw)[0]
    return _int(p.name, v, -2**31, 2**31 - 1)


@dataclass(frozen=True)
class ConfigAck(_Message):
    CODE: ClassVar[int] = 0x82
    FMT: ClassVar[str] = "<BBB"
    seq: int = 0
    count: int = 0  #: entries applied

    def _fields(self):
        return (self.count,)


@dataclass(frozen=True)
class Start(_Message):
    """PC -> board: initialise the controller with the configured parameters and run."""

    CODE: ClassVar[int] = 0x03
    FMT: ClassVar[str] = "<BBBH"
    seq: int = 0
    flags: int = 0          #: :class:`StartFlag` bits
    watchdog_ms: int = 0    #: silence after which the board zeroes the PWM; 0 = board default

    def _fields(self):
        return (_u8("flags", self.flags), _int("watchdog_ms", self.watchdog_ms, 0, 0xFFFF))


@dataclass(frozen=True)
class StartAck(_Message):
    CODE: ClassVar[int] = 0x83
    FMT: ClassVar[str] = "<BBHI"
    seq: int = 0
    watchdog_ms: int = 0  #: the watchdog in force
    tick_us: int = 0      #: the controller tick (tick_s) in microseconds, rounded

    def _fields(self):
        return (self.watchdog_ms, self.tick_us)


@dataclass(frozen=True)
class Sensors(_Message):
    """PC -> board: what the microcontroller reads in tick ``tick``."""

    CODE: ClassVar[int] = 0x04
    FMT: ClassVar[str] = "<BBI4i3i"
    seq: int = 0
    tick: int = 0
    enc: tuple[int, int, int, int] = (0, 0, 0, 0)  #: encoder counts theta, phi, alpha, psi
    adc: tuple[int, int, int] = (0, 0, 0)          #: ADC codes theta, phi, alpha

    def _fields(self):
        return (_int("tick", self.tick, 0, MAX_TICK), *_ints("enc", self.enc, 4), *_ints("adc", self.adc, 3))

    @classmethod
    def _make(cls, seq, r):
        return cls(seq, r[0], tuple(r[1:5]), tuple(r[5:8]))


@dataclass(frozen=True)
class Actuate(_Message):
    """Board -> PC: what the controller drives and reports in tick ``tick``.

    ``ref`` (rad) and ``torque_est`` (N m) travel as float32: the value is the controller's
    double rounded to the nearest float32 (relative error <= 2**-24 = 6e-8; for |ref| < 2 pi,
    absolute error < 2.4e-7 rad).
    """

    CODE: ClassVar[int] = 0x84
    FMT: ClassVar[str] = "<BBIB3i4f3fIBi"
    seq: int = 0
    tick: int = 0
    flags: int = 0                                       #: :class:`ActuateFlag` bits
    #: the PWM the board applies from this reply on: the tick's, or 0 in a replay after the watchdog
    pwm: tuple[int, int, int] = (0, 0, 0)
    ref: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    torque_est: tuple[float, float, float] = (0.0, 0.0, 0.0)
    status: int = 0
    phase: int = 0
    cycle: int = 0

    def _fields(self):
        return (self.tick, self.flags, *_ints("pwm", self.pwm, 3), *self.ref, *self.torque_est,
                self.status, self.phase, self.cycle)

    @classmethod
    def _make(cls, seq, r):
        return cls(seq, r[0], r[1], tuple(r[2:5]), tuple(r[5:9]), tuple(r[9:12]), r[12], r[13], r[14])


@dataclass(frozen=True)
class Stop(_Message):
    """PC -> board: end the session (PWM 0). Idempotent."""

    CODE: ClassVar[int] = 0x05
    FMT: ClassVar[str] = "<BB"
    seq: int = 0

    def _fields(self):
        return ()


@dataclass(frozen=True)
class StopAck(_Message):
    """Board -> PC: the session's counters."""

    CODE: ClassVar[int] = 0x85
    FMT: ClassVar[str] = "<BB6I"
    seq: int = 0
    stats: BoardStats = field(default_factory=BoardStats)

    def _fields(self):
        s = self.stats
        return (s.last_tick, s.steps, s.repeats, s.bad_frames, s.watchdog_trips, s.late_ticks)

    @classmethod
    def _make(cls, seq, r):
        return cls(seq, BoardStats(*r))


@dataclass(frozen=True)
class Error(_Message):
    """Board -> PC: the request ``request`` (type byte, seq ``seq``) failed: ``code`` and text."""

    CODE: ClassVar[int] = 0xFF
    FMT: ClassVar[str] = "<BBBBH"
    seq: int = 0
    code: int = 0
    request: int = 0
    detail: int = 0xFFFF   #: u16: e.g. the parameter index; ErrorCode.DETAIL_NONE (0xFFFF) if none
    text: str = ""

    def pack(self) -> bytes:
        text = self.text.encode("utf-8")
        head = struct.calcsize(self.FMT)
        if head + len(text) > MAX_PAYLOAD:
            raise ProtocolError(f"ERROR text of {len(text)} bytes: at most {MAX_PAYLOAD - head}")
        try:
            return struct.pack(self.FMT, self.CODE, _u8("seq", self.seq), _u8("code", self.code),
                               _u8("request", self.request), _int("detail", self.detail, 0, 0xFFFF)) + text
        except struct.error as exc:
            raise ProtocolError(f"Error: {exc}") from None

    @classmethod
    def unpack(cls, payload: bytes):
        head = struct.calcsize(cls.FMT)
        if len(payload) < head:
            raise ProtocolError(f"ERROR payload of {len(payload)} bytes, at least {head}")
        _, seq, code, request, detail = struct.unpack_from(cls.FMT, payload)
        return cls(seq, code, request, detail, payload[head:].decode("utf-8", errors="replace"))

    def describe(self) -> str:
        req = _NAMES.get(self.request, f"type {self.request:#04x}")
        kind = ErrorCode.NAMES.get(self.code, f"code {self.code}")
        return f"board refused {req} ({kind}): {self.text}" if self.text else f"board refused {req} ({kind})"


#: every message class by type code
MESSAGES: dict[int, type] = {m.CODE: m for m in (Hello, HelloReply, Config, ConfigAck, Start, StartAck,
                                                  Sensors, Actuate, Stop, StopAck, Error)}
#: the message names of docs/protocol.md, by type code
MESSAGE_NAMES: dict[int, str] = {0x01: "HELLO", 0x02: "CONFIG", 0x03: "START", 0x04: "SENSORS",
                                 0x05: "STOP", 0x81: "HELLO_REPLY", 0x82: "CONFIG_ACK",
                                 0x83: "START_ACK", 0x84: "ACTUATE", 0x85: "STOP_ACK", 0xFF: "ERROR"}
_NAMES = MESSAGE_NAMES


def decode_message(payload: bytes):
    """The message object of a frame payload; :class:`ProtocolError` if it is not one."""
    payload = bytes(payload)
    if len(payload) < _MIN_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes: too short for a message")
    cls = MESSAGES.get(payload[0])
    if cls is None:
        raise ProtocolError(f"unknown message type {payload[0]:#04x}")
    return cls.unpack(payload)


def config_messages(values: dict[str, float | int], first_seq: int = 0,
                    per_frame: int = CONFIG_MAX_ENTRIES) -> list[Config]:
    """CONFIG messages that set every parameter of ``values`` (name -> value), in table order,
    ``per_frame`` entries each (at most CONFIG_MAX_ENTRIES).

    ``values`` must name only parameters of the table (the caller validates the names);
    sequence numbers count up from ``first_seq`` (mod 256).
    """
    if not 1 <= per_frame <= CONFIG_MAX_ENTRIES:
        raise ProtocolError(f"per_frame = {per_frame}: 1 to {CONFIG_MAX_ENTRIES}")
    index = {p.name: i for i, p in enumerate(PARAMS)}
    entries = [(index[name], values[name]) for name in sorted(values, key=index.__getitem__)]
    return [Config((first_seq + k) % 256, tuple(entries[i:i + per_frame]))
            for k, i in enumerate(range(0, len(entries), per_frame))]


# =============================================================================================
# layout hash
def _layout() -> str:
    parts = [f"kafsim-proto/{PROTOCOL_VERSION}", "frame=00|cobs(payload|crc16-ccitt-false-le)|00",
             f"max_payload={MAX_PAYLOAD}"]
    for code, cls in sorted(MESSAGES.items()):
        fmt = cls.FMT + ("+n*" + Config.ENTRY + "(d|q)" if cls is Config else "")
        fmt += "+text" if cls is Error else ""
        parts.append(f"{MESSAGE_NAMES[code]}={code:02x}:{fmt}")
    return ";".join(parts)


#: the message layouts as one string; ``kaf_proto.h`` has the same literal (a test checks)
LAYOUT = _layout()


def layout_string(params: Sequence[Param] = PARAMS) -> str:
    """What :func:`layout_hash` hashes: :data:`LAYOUT` plus the parameter table."""
    table = ",".join(f"{p.name}:{'D' if p.ctype == 'double' else 'I'}" for p in params)
    return f"{LAYOUT};params={len(params)}:{table}"


def fnv1a32(data: bytes, h: int = 0x811C9DC5) -> int:
    """32-bit FNV-1a."""
    for b in data:
        h = ((h ^ b) * 0x01000193) & 0xFFFF_FFFF
    return h


def layout_hash(params: Sequence[Param] = PARAMS) -> int:
    """FNV-1a-32 of :func:`layout_string`: equal on both ends iff layouts and tables agree."""
    return fnv1a32(layout_string(params).encode("ascii"))

