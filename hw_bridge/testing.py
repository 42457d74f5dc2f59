"""Test helpers for the bridge: a small closed-loop plant and a corrupting serial relay.

* :class:`DcMotorPlant`: three DC gear motors, each on its own inertia/damper/spring joint
  (numpy, vectorised over the motors), psi passive and following phi (eq. 18); it produces the
  encoder counts and ADC codes that the controller reads and takes its PWM commands. Small and
  deterministic: enough to drive a whole controller session in closed loop, not a robot model.
* :class:`CorruptingRelay`: sits between two ptys (the PC's and the board's) and forwards
  bytes both ways, corrupting a given fraction of them and injecting random garbage bursts,
  from a seeded random generator.
* :func:`run_closed_loop`: step any controller (the in-process core, a serial slave) against
  the plant.
* ctypes access to the C side: :func:`proto_library` (``core/kaf_proto.c``),
  :class:`CFrameDecoder`, and :class:`SketchStub`, the Due sketch's logic on the stub HAL with
  simulated time.
"""

from __future__ import annotations

import ctypes
import functools
import math
import os
import random
import select
import threading
import tty
from pathlib import Path

import numpy as np

from kafsim.hw_bridge.firmware import BOARD_INCLUDE_DIRS, BOARD_SOURCES, FIRMWARE_DIR
from kafsim.native import load_library

from kafsim.fmus.controller.params import DEFAULTS, MOTORS

__all__ = ["DcMotorPlant", "CorruptingRelay", "RelayStats", "run_closed_loop", "proto_library",
           "CFrameDecoder", "c_cobs_encode", "c_cobs_decode", "SketchStub", "sketch_stub_library",
           "WIRE_F32_COLUMNS", "same_rows_as_on_the_wire"]

TWO_PI = 2.0 * math.pi


class DcMotorPlant:
    """Three DC gear motors driving inertia/damper/spring joints; psi = eq18_psi_gain*phi.

    Per motor m (joint side): ``V = pwm/pwm_max*(supply - drop)``,
    ``i = (V - Kt*N*w)/R``, ``J w' = Kt*N*i - B w - K q``; semi-implicit Euler (the damping
    and back-EMF implicit), exact enough at 1 ms. Sensors follow the controller's own models
    (encoder counts with gear, sign and index offset; ACS712 -> divider -> ADC), so the
    controller decodes what the plant did.

    Parameters
    ----------
    params : dict
        Controller parameters (defaults filled in from the table).
    q0 : sequence of 3 floats
        Initial theta, phi, alpha (rad).
    """

    J = np.array([0.6, 0.02, 0.01])   # kg m^2 at the joint
    B = np.array([0.5, 0.05, 0.02])   # N m s/rad
    K = np.array([2.0, 1.0, 2.0])     # N m/rad (tissue stiffness, roughly)

    def __init__(self, params: dict | None = None, q0=(0.0, 0.0, 0.0)):
        p = {**DEFAULTS, **(params or {})}
        self.p = p
        self.ktn = np.array([p[f"kt_{m}"] * p[f"trans_ratio_{m}"] for m in MOTORS])
        self.r = np.array([p[f"r_{m}"] for m in MOTORS])
        self.v_per_pwm = (p["supply_voltage"] - p["driver_drop"]) / p["pwm_max"]
        joints = ("theta", "phi", "alpha", "psi")
        self.counts_per_rad = np.array([p["counts_per_rev"] * p[f"enc_gear_{j}"] / TWO_PI
                                        for j in joints])
        self.enc_sign = np.array([p[f"enc_sign_{j}"] for j in joints])
        self.enc_offset = np.array([p[f"index_offset_{j}"] for j in joints])
        self.sens = np.array([p[f"cs_sensitivity_{m}"] for m in MOTORS])
        self.cs_off = np.array([p[f"cs_offset_{m}"] for m in MOTORS])
        self.code_per_volt = np.array([p[f"adc_divider_{m}"] for m in MOTORS]) / p["adc_vref"] * 2 ** p["adc_bits"]
        self.code_max = 2 ** p["adc_bits"] - 1
        self.psi_gain = p["eq18_psi_gain"]
        self.q = np.array(q0, dtype=float)
        self.w = np.zeros(3)
        self.pwm = np.zeros(3)

    def sensors(self) -> tuple[list[int], list[int]]:
        """Encoder counts (theta, phi, alpha, psi) and ADC codes (theta, phi, alpha)."""
        q4 = np.append(self.q, self.psi_gain * self.q[1])
        counts = self.enc_offset + self.enc_sign * np.rint(q4 * self.counts_per_rad).astype(np.int64)
        i = (self.pwm * self.v_per_pwm - self.ktn * self.w) / self.r
        codes = np.clip(np.rint((i * self.sens + self.cs_off) * self.code_per_volt), 0, self.code_max)
        return counts.tolist(), codes.astype(np.int64).tolist()

    def advance(self, pwm, dt: float) -> None:
        """Apply ``pwm`` (3 ints) for ``dt`` seconds."""
        self.pwm = np.asarray(pwm, dtype=float)
        v = self.pwm * self.v_per_pwm
        a = dt / self.J
        c = self.B + self.ktn ** 2 / self.r
        drive = self.ktn * v / self.r - self.K * self.q
        self.w = (self.w + a * drive) / (1.0 + a * c)
        self.q = self.q + dt * self.w


class RelayStats:
    """What a :class:`CorruptingRelay` did, per direction (``to_board``, ``to_pc``)."""

    def __init__(self):
        self.forwarded = {"to_board": 0, "to_pc": 0}
        self.corrupted = {"to_board": 0, "to_pc": 0}
        self.bursts = {"to_board": 0, "to_pc": 0}
        self.burst_bytes = {"to_board": 0, "to_pc": 0}

    def __repr__(self):
        return (f"RelayStats(forwarded={self.forwarded}, corrupted={self.corrupted}, "
                f"bursts={self.bursts}, burst_bytes={self.burst_bytes})")


class CorruptingRelay:
    """A seeded corrupting relay between the PC and a board (or emulator) on ``board_port``.

    It opens ``board_port`` (a pty slave path or tty), creates a new pty whose slave path is
    :attr:`port` (give that to the PC side), and forwards bytes both ways in a thread. Each
    forwarded byte is replaced by a different random value with probability ``byte_error``;
    before each forwarded chunk, with probability ``burst_rate``, a burst of 1 to ``burst_max``
    random bytes (zeros included, so fake delimiters too) is injected.

    Use as a context manager, or :meth:`start` / :meth:`stop`.
    """

    def __init__(self, board_port: str, *, seed: int = 0, byte_error: float = 0.01,
                 burst_rate: float = 0.01, burst_max: int = 40):
        self.board_port = board_port
        self.byte_error = float(byte_error)
        self.burst_rate = float(burst_rate)
        self.burst_max = int(burst_max)
        self._rng = {"to_board": random.Random(f"{seed}/to_board"), "to_pc": random.Random(f"{seed}/to_pc")}
        self.stats = RelayStats()
        self.port: str | None = None
        self._thread = None

    def start(self) -> "CorruptingRelay":
        self._board = os.open(self.board_port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self._board)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # before anyone writes: no echo, no CR/LF translation
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._run, name="corrupting-relay", daemon=True)
        self._thread.start()
        return self

    def _mangle(self, data: bytes, direction: str) -> bytes:
        rng = self._rng[direction]
        out = bytearray()
        if self.burst_rate and rng.random() < self.burst_rate:
            n = rng.randint(1, self.burst_max)
            out += rng.randbytes(n)
            self.stats.bursts[direction] += 1
            self.stats.burst_bytes[direction] += n
        buf = bytearray(data)
        p = self.byte_error
        if p:
            rand = rng.random
            for k in range(len(buf)):
                if rand() < p:
                    buf[k] ^= rng.randint(1, 255)
                    self.stats.corrupted[direction] += 1
        self.stats.forwarded[direction] += len(buf)
        out += buf
        return bytes(out)

    @staticmethod
    def _write_all(fd: int, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(fd, view)
                view = view[n:]
            except BlockingIOError:
                select.select([], [fd], [], 0.01)
            except OSError:
                return  # the other end is gone

    def _run(self):
        ends = {self._master: (self._board, "to_board"), self._board: (self._master, "to_pc")}
        while True:
            try:
                r, _, _ = select.select([self._master, self._board, self._wake_r], [], [])
            except (OSError, ValueError):
                return
            if self._wake_r in r:
                return
            for fd in r:
                try:
                    data = os.read(fd, 4096)
                except BlockingIOError:
                    continue
                except OSError:
                    return  # the board or the PC end is gone
                if not data:
                    return
                out, direction = ends[fd]
                self._write_all(out, self._mangle(data, direction))

    def stop(self) -> None:
        if self._thread is None:
            return
        os.write(self._wake_w, b"x")
        self._thread.join(2.0)
        self._thread = None
        for fd in (self._wake_r, self._wake_w, self._master, self._slave, self._board):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def run_closed_loop(step, plant: DcMotorPlant, n: int, dt: float | None = None) -> list:
    """Run ``n`` ticks: ``out = step(k, counts, codes)`` (a dict or sequence whose ``pwm`` /
    first three values are the PWM), ``plant.advance(pwm, dt)``; returns the outputs."""
    dt = plant.p["tick_s"] if dt is None else dt
    outs = []
    for k in range(n):
        counts, codes = plant.sensors()
        out = step(k, counts, codes)
        pwm = out["pwm"] if isinstance(out, dict) else out[:3]
        plant.advance(pwm, dt)
        outs.append(out)
    return outs


# =============================================================================================
# ctypes access to the C side, for tests: the protocol library and the Due sketch on the stub HAL
DUE_DIR = FIRMWARE_DIR / "due"


@functools.lru_cache(maxsize=None)
def proto_library() -> ctypes.CDLL:
    """``proto/kaf_proto.c`` (+ the controller core) as a shared library, with argtypes set."""
    lib = load_library("kaf_proto", BOARD_SOURCES, BOARD_INCLUDE_DIRS)
    _proto_signatures(lib)
    return lib


def _proto_signatures(lib) -> None:
    u8p, szp = ctypes.c_char_p, ctypes.POINTER(ctypes.c_size_t)
    for name, args, res in (
            ("kaf_crc16", [u8p, ctypes.c_size_t, ctypes.c_uint16], ctypes.c_uint16),
            ("kaf_cobs_encode", [u8p, ctypes.c_size_t, ctypes.c_void_p], ctypes.c_size_t),
            ("kaf_cobs_decode", [u8p, ctypes.c_size_t, ctypes.c_void_p, ctypes.c_size_t, szp], ctypes.c_int),
            ("kaf_frame_encode", [u8p, ctypes.c_size_t, ctypes.c_void_p, ctypes.c_size_t], ctypes.c_size_t),
            ("kaf_frame_decoder_init", [ctypes.c_void_p], None),
            ("kaf_frame_decoder_feed", [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_void_p, szp], ctypes.c_int),
            ("kaf_proto_layout", [], ctypes.c_char_p),
            ("kaf_proto_layout_hash", [], ctypes.c_uint32),
            ("kaf_board_sizeof", [], ctypes.c_uint32)):
        f = getattr(lib, name)
        f.argtypes, f.restype = args, res


class CFrameDecoder:
    """The C streaming frame decoder (``KafFrameDecoder``), fed through ctypes."""

    def __init__(self):
        self._lib = proto_library()
        self._state = ctypes.create_string_buffer(512)  # >= sizeof(KafFrameDecoder)
        self._lib.kaf_frame_decoder_init(self._state)
        self._payload = ctypes.create_string_buffer(256)
        self._n = ctypes.c_size_t()

    @property
    def bad_frames(self) -> int:
        # KafFrameDecoder: buf[251], size_t len, int skipping, uint32 frames, uint32 bad_frames
        off = _align(251, ctypes.sizeof(ctypes.c_size_t)) + ctypes.sizeof(ctypes.c_size_t) + 4 + 4
        return int.from_bytes(self._state.raw[off:off + 4], "little")

    def feed(self, data: bytes) -> list[bytes]:
        out = []
        feed, st, pl, n = self._lib.kaf_frame_decoder_feed, self._state, self._payload, ctypes.byref(self._n)
        for b in data:
            if feed(st, b, pl, n):
                out.append(pl.raw[:self._n.value])
        return out


def _align(x: int, a: int) -> int:
    return (x + a - 1) // a * a


def c_cobs_encode(data: bytes) -> bytes:
    lib = proto_library()
    out = ctypes.create_string_buffer(len(data) + len(data) // 254 + 2)
    n = lib.kaf_cobs_encode(data, len(data), out)
    return out.raw[:n]


def c_cobs_decode(data: bytes) -> bytes | None:
    """None where the C decoder rejects the input."""
    lib = proto_library()
    out = ctypes.create_string_buffer(len(data) + 1)
    n = ctypes.c_size_t()
    if lib.kaf_cobs_decode(data, len(data), out, len(out), ctypes.byref(n)) != 0:
        return None
    return out.raw[:n.value]


class SketchStub:
    """The Due sketch (``due/kaf_sketch.c``) on the stub HAL, as one shared library.

    Deterministic: time only moves by :meth:`set_micros`. :meth:`send` feeds a payload as a
    frame and runs ``loop()``; :meth:`replies` returns the decoded messages it wrote.
    """

    def __init__(self):
        from . import protocol as P
        self.P = P
        self.lib = sketch_stub_library()
        self.lib.kaf_stub_reset()
        self.lib.kaf_sketch_setup()
        self._dec = P.FrameDecoder()
        self.now = 0

    def set_micros(self, t: int) -> None:
        self.now = t
        self.lib.kaf_stub_set_micros(ctypes.c_uint32(t & 0xFFFF_FFFF))

    def loop(self, times: int = 1) -> None:
        for _ in range(times):
            self.lib.kaf_sketch_loop()

    def feed(self, data: bytes) -> None:
        for k in range(0, len(data), 64):  # kaf_sketch_loop() reads at most 64 bytes a call
            chunk = data[k:k + 64]
            assert self.lib.kaf_stub_feed(chunk, len(chunk))
            self.loop()

    def send(self, msg) -> list:
        self.feed(self.P.encode_frame(msg.pack()))
        return self.replies()

    def replies(self) -> list:
        buf = ctypes.create_string_buffer(65536)
        n = self.lib.kaf_stub_take_tx(buf, len(buf))
        return [self.P.decode_message(p) for p in self._dec.feed(buf.raw[:n])]

    def pwm(self) -> tuple[list[int], int]:
        out, mx = (ctypes.c_int32 * 3)(), ctypes.c_int32()
        self.lib.kaf_stub_pwm(out, ctypes.byref(mx))
        return list(out), mx.value

    def set_sensors(self, counts, codes) -> None:
        self.lib.kaf_stub_set_sensors((ctypes.c_int32 * 4)(*counts), (ctypes.c_int32 * 3)(*codes))

    @property
    def last_log(self) -> str:
        return self.lib.kaf_stub_last_log().decode()

    @property
    def log_count(self) -> int:
        return self.lib.kaf_stub_log_count()


@functools.lru_cache(maxsize=None)
def sketch_stub_library() -> ctypes.CDLL:
    lib = load_library("kaf_sketch_stub",
                       [DUE_DIR / "kaf_sketch.c", DUE_DIR / "kaf_hal_stub.c",
                        *BOARD_SOURCES], [DUE_DIR, *BOARD_INCLUDE_DIRS])
    c = ctypes
    for name, args, res in (
            ("kaf_sketch_setup", [], None), ("kaf_sketch_loop", [], None),
            ("kaf_stub_reset", [], None),
            ("kaf_stub_feed", [c.c_char_p, c.c_size_t], c.c_int),
            ("kaf_stub_take_tx", [c.c_void_p, c.c_size_t], c.c_size_t),
            ("kaf_stub_set_micros", [c.c_uint32], None),
            ("kaf_stub_set_sensors", [c.c_void_p, c.c_void_p], None),
            ("kaf_stub_pwm", [c.c_void_p, c.POINTER(c.c_int32)], None),
            ("kaf_stub_pwm_calls", [], c.c_uint32),
            ("kaf_stub_last_log", [], c.c_char_p),
            ("kaf_stub_log_count", [], c.c_uint32),
            ("kaf_stub_baud", [], c.c_uint32)):
        f = getattr(lib, name)
        f.argtypes, f.restype = args, res
    return lib


#: the recorded columns a serial link carries as float32 (ACTUATE ref and torque_est, docs/protocol.md)
WIRE_F32_COLUMNS = tuple([f"ref_{j}" for j in ("theta", "phi", "alpha", "psi")] +
                         [f"torque_est_{j}" for j in ("theta", "phi", "alpha")])


def same_rows_as_on_the_wire(a: np.ndarray, b: np.ndarray) -> bool:
    """Record rows of two sessions (one with the controller FMU, one over a serial link) are the
    same: every column bit-identical, except the float32 columns of ACTUATE, which must be equal
    once both are rounded to float32."""
    from kafsim.orchestrator.observers import RECORD_COLUMNS
    if a.shape != b.shape:
        return False
    f32 = [RECORD_COLUMNS.index(c) for c in WIRE_F32_COLUMNS]
    exact = [i for i in range(len(RECORD_COLUMNS)) if i not in f32]
    return bool(np.array_equal(a[:, exact], b[:, exact]) and
                np.array_equal(a[:, f32].astype(np.float32), b[:, f32].astype(np.float32)))
