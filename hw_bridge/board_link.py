"""ctypes binding of the PC side of the board link in C (``link/kaf_link.c``).

:class:`Link` runs one request/reply exchange with the retry rules of docs/protocol.md ("Timeouts,
retries, loss"), or one lockstep tick (SENSORS -> ACTUATE), in a single C call on the port's file
descriptor. :class:`~kafsim.hw_bridge.serial_slave.SerialControllerSlave` uses it for every
exchange, and hands its ``kaf_link_fmi2_*`` functions to the step kernel so that a session with a
serial board runs its ticks in C (no Python call per tick: ``kafsim run --realtime``).
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

from kafsim.hw_bridge.firmware import BOARD_INCLUDE_DIRS, BOARD_SOURCES
from kafsim.native import NativeBuildError, load_library

__all__ = ["LINK_DIR", "OK", "BOARD_ERROR", "NO_REPLY", "LOST", "KafLinkIO", "Link", "library"]

LINK_DIR = Path(__file__).resolve().parent / "link"
OK, BOARD_ERROR, NO_REPLY, LOST = 0, 1, 2, 3
MAX_PAYLOAD = 248
MAX_EVENTS = 64


class KafLinkIO(ctypes.Structure):
    """Mirror of ``KafLinkIO`` (kaf_link.h); :func:`library` checks its size against C."""

    _fields_ = [("timeout_ns", ctypes.c_int64), ("silence_ns", ctypes.c_int64), ("retries", ctypes.c_int32),
                ("max_attempts", ctypes.c_int32), ("fd", ctypes.c_int32), ("seq", ctypes.c_int32),
                ("inputs", ctypes.c_int32 * 7), ("int_out", ctypes.c_int32 * 6), ("real_out", ctypes.c_double * 7),
                ("flags", ctypes.c_int32), ("tick_now", ctypes.c_int64),
                ("ticks", ctypes.c_int64), ("retried_frames", ctypes.c_int64), ("bad_frames", ctypes.c_int64),
                ("stale_frames", ctypes.c_int64), ("replayed_frames", ctypes.c_int64),
                ("watchdog_events", ctypes.c_int64), ("late_ticks", ctypes.c_int64),
                ("last_watchdog", ctypes.c_int32), ("result", ctypes.c_int32), ("attempts", ctypes.c_int32),
                ("elapsed_ns", ctypes.c_int64), ("silent_ns", ctypes.c_int64), ("last_rx_ns", ctypes.c_int64),
                ("reply_n", ctypes.c_int32), ("reply", ctypes.c_uint8 * MAX_PAYLOAD), ("text", ctypes.c_char * 160),
                ("n_events", ctypes.c_int32), ("event_ticks", ctypes.c_uint32 * MAX_EVENTS)]


@functools.lru_cache(maxsize=None)
def library() -> ctypes.CDLL:
    lib = load_library("kaf_link", [LINK_DIR / "kaf_link.c", *BOARD_SOURCES],
                       [LINK_DIR, *BOARD_INCLUDE_DIRS])
    c = ctypes
    for name, args, res in (
            ("kaf_link_sizeof", [], c.c_uint32), ("kaf_link_io_sizeof", [], c.c_uint32),
            ("kaf_link_init", [c.c_void_p, c.c_int, c.c_int64, c.c_int32, c.c_int64, c.c_int32], None),
            ("kaf_link_reset_decoder", [c.c_void_p], None),
            ("kaf_link_watch_process", [c.c_void_p, c.c_int32, c.c_int64], c.c_int32),
            ("kaf_link_request", [c.c_void_p, c.c_char_p, c.c_size_t, c.c_uint8, c.c_int64], c.c_int32),
            ("kaf_link_tick", [c.c_void_p, c.c_uint32], c.c_int32)):
        f = getattr(lib, name)
        f.argtypes, f.restype = args, res
    if lib.kaf_link_io_sizeof() != ctypes.sizeof(KafLinkIO):
        raise NativeBuildError(f"KafLinkIO: C {lib.kaf_link_io_sizeof()} bytes, ctypes {ctypes.sizeof(KafLinkIO)}")
    return lib


class Link:
    """One board link on an open file descriptor ``fd`` (the caller keeps it open)."""

    def __init__(self, fd: int, timeout_s: float, retries: int, silence_s: float, max_attempts: int):
        self._lib = library()
        self._mem = ctypes.create_string_buffer(self._lib.kaf_link_sizeof())
        self.address = ctypes.addressof(self._mem)
        self._lib.kaf_link_init(self._mem, fd, round(timeout_s * 1e9), retries, round(silence_s * 1e9),
                                max_attempts)
        self.io = KafLinkIO.from_buffer(self._mem)   # the first member of KafLink

    def set_retries(self, retries: int) -> None:
        self.io.retries = retries

    def watch_process(self, pids, deadline_s: float) -> None:
        """The board is the processes ``pids`` on this machine (a relay and the board, say; this
        process may be one, the calling thread does not count): while the board is silent but one of
        them still runs or waits for a CPU, a request goes on retrying, up to ``deadline_s``
        (kaf_link.h). Empty: a remote board, silence_s decides alone."""
        self._lib.kaf_link_watch_process(self._mem, 0, round(deadline_s * 1e9))
        for pid in pids:
            if self._lib.kaf_link_watch_process(self._mem, int(pid), round(deadline_s * 1e9)) != 0:
                raise ValueError(f"a link watches at most 4 processes, not {len(pids)}")

    def request(self, payload: bytes, reply_type: int, tick: int = -1) -> int:
        """One exchange; the reply (or the board's ERROR) is :attr:`reply`. Returns OK, BOARD_ERROR,
        NO_REPLY or LOST."""
        return self._lib.kaf_link_request(self._mem, payload, len(payload), reply_type, tick)

    def tick(self, tick: int) -> int:
        """SENSORS of ``io.inputs`` for ``tick``; the ACTUATE is in ``io.int_out`` / ``io.real_out``."""
        return self._lib.kaf_link_tick(self._mem, tick)

    @property
    def reply(self) -> bytes:
        return bytes(self.io.reply[:self.io.reply_n])

    def drain_events(self) -> list[int]:
        """Ticks at which a run of WATCHDOG-flagged replies began, since the last call."""
        n = self.io.n_events
        ticks = list(self.io.event_ticks[:n])
        self.io.n_events = 0
        return ticks

    def fmi2_functions(self) -> dict:
        """The addresses of the fmi2-shaped functions (the step kernel's slave handle)."""
        lib = self._lib
        addr = lambda name: ctypes.cast(getattr(lib, name), ctypes.c_void_p).value   # noqa: E731
        return {"component": self.address, "fmi2DoStep": addr("kaf_link_fmi2_do_step"),
                "fmi2SetReal": addr("kaf_link_fmi2_set_real"), "fmi2GetReal": addr("kaf_link_fmi2_get_real"),
                "fmi2SetInteger": addr("kaf_link_fmi2_set_integer"),
                "fmi2GetInteger": addr("kaf_link_fmi2_get_integer"),
                "fmi2SetBoolean": addr("kaf_link_fmi2_set_integer"),
                "fmi2GetBoolean": addr("kaf_link_fmi2_get_integer")}
