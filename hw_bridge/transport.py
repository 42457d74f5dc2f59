"""Byte transport to the board over pyserial, with timeouts.

Any pyserial URL opens: a device path (``/dev/ttyACM0``, ``COM5``), a pty path (the emulated
board), ``socket://host:port``, ``loop://``. The board link (``board_link.py``, C) needs the
port's file descriptor (:meth:`SerialTransport.fileno`): a device, a pty or ``socket://``. The port is opened non-blocking (pyserial
``timeout=0``) and :meth:`SerialTransport.read` waits for data with ``select`` on the port's
file descriptor until a deadline, then takes everything that is there in one call (pyserial's
``read_until`` would read one byte a call).

Failures are :class:`TransportError` (could not open) and :class:`LinkLost` (the port reported
an error or a hang-up while open: USB cable pulled, emulator killed). Both are
:class:`~kafsim.errors.KafsimError`.
"""

from __future__ import annotations

import select
import time

import serial

from kafsim.errors import KafsimError

__all__ = ["TransportError", "LinkLost", "SerialTransport", "LINGER_S"]

#: wait before closing after the last write, so that the last frame reaches the other end
LINGER_S = 0.02


class TransportError(KafsimError):
    """The port could not be opened (or used)."""


class LinkLost(TransportError):
    """The open port failed: the device is gone (or the emulator was killed)."""


class SerialTransport:
    """A pyserial port, opened by :meth:`open`, closed by :meth:`close` (never raises).

    Parameters
    ----------
    url : str
        Device path, pty path or pyserial URL.
    baud : int
        Baud rate (ignored by USB CDC ports such as the Due's native port, and by ptys).
    """

    def __init__(self, url: str, baud: int = 921600):
        self.url = url
        self.baud = int(baud)
        self._ser = None
        self._fd = None
        self.bytes_sent = 0
        self.bytes_received = 0

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def open(self) -> "SerialTransport":
        if self._ser is not None:
            return self
        try:
            ser = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0, write_timeout=2.0,
                                        exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(f"cannot open serial port {self.url}: {exc}") from None
        try:
            ser.reset_input_buffer()  # bytes from before this session are not ours
        except (serial.SerialException, OSError):
            pass
        try:
            self._fd = ser.fileno()
        except (AttributeError, serial.SerialException, OSError, NotImplementedError):
            self._fd = None  # e.g. loop://: poll instead of select
        self._ser = ser
        return self

    def fileno(self) -> int:
        """The port's file descriptor (for the C link, hw_bridge/board_link.py); TransportError if the URL
        has none (e.g. ``loop://``)."""
        if self._ser is None or self._fd is None:
            raise TransportError(f"{self.url} has no file descriptor: the board link needs a serial device, "
                                 f"a pty or socket://HOST:PORT")
        return self._fd

    def send(self, data: bytes) -> None:
        """Write all bytes (blocking up to the write timeout)."""
        if self._ser is None:
            raise LinkLost(f"{self.url} is not open")
        try:
            n = self._ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"writing to {self.url} failed: {exc}") from None
        self.bytes_sent += n or 0

    def read(self, deadline: float) -> bytes:
        """Bytes that arrive before ``deadline`` (``time.monotonic()``): everything available
        as soon as anything is; ``b""`` if nothing came in time."""
        ser = self._ser
        if ser is None:
            raise LinkLost(f"{self.url} is not open")
        try:
            while True:
                data = ser.read(4096)
                if data:
                    self.bytes_received += len(data)
                    return data
                left = deadline - time.monotonic()
                if left <= 0:
                    return b""
                if self._fd is not None:
                    r, _, x = select.select([self._fd], [], [self._fd], left)
                    if not r and not x:
                        return b""
                else:
                    time.sleep(min(left, 0.0005))
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkLost(f"reading from {self.url} failed: {exc}") from None

    def discard_input(self) -> None:
        if self._ser is not None:
            try:
                self._ser.reset_input_buffer()
            except (serial.SerialException, OSError):
                pass

    def close(self, linger_s: float = LINGER_S) -> None:
        """Linger ``linger_s`` (the last frame must get out), then close. Never raises."""
        ser, self._ser, self._fd = self._ser, None, None
        if ser is None:
            return
        try:
            if linger_s > 0:
                time.sleep(linger_s)
            ser.close()
        except Exception:  # noqa: BLE001 - closing a dead port must not raise
            pass

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
