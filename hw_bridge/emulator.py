"""The emulated board: the firmware's C core and protocol compiled for the host, behind a pty.

:func:`build_emulator` compiles ``firmware/host/kaf_emulator.c`` with ``core/kaf_proto.c`` and
``core/kaf_ctrl.c`` (the very sources of the Due sketch) once, cached by content hash like
:mod:`kafsim.native`, with the same flags as the ctypes build of the core, so the emulator and
:class:`~kafsim.fmus.controller.core_binding.ControllerCore` compute bit-identical outputs.
:func:`start_emulator` runs it and returns an :class:`Emulator` whose ``port`` is the pty path
to give to :class:`~kafsim.hw_bridge.serial_slave.SerialControllerSlave` (or to pyserial).

Example
-------
>>> with start_emulator() as emu:                                # doctest: +SKIP
...     slave = SerialControllerSlave("controller", emu.port)
"""

from __future__ import annotations

import functools
import hashlib
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from kafsim.hw_bridge.firmware import BOARD_INCLUDE_DIRS, BOARD_SOURCES, FIRMWARE_DIR, board_headers
from kafsim.native import CACHE_DIR, CFLAGS, NativeBuildError, _compiler
from kafsim.errors import KafsimError

from .progress import BOOT_DEADLINE_S, ProcessProgress, wait_exit

__all__ = ["HOST_DIR", "SOURCES", "EmulatorError", "build_emulator", "Emulator",
           "start_emulator"]

HOST_DIR = FIRMWARE_DIR / "host"
SOURCES = [HOST_DIR / "kaf_emulator.c", *BOARD_SOURCES]


class EmulatorError(KafsimError):
    """The emulator could not be built or started."""


def build_emulator(out_dir: Path | None = None) -> Path:
    """Compile the emulator (if its sources changed) and return the executable's path."""
    out_dir = Path(out_dir or CACHE_DIR / "native")
    flags = [f for f in CFLAGS if f != "-fPIC"] + [f"-I{d}" for d in BOARD_INCLUDE_DIRS]
    h = hashlib.sha256(" ".join(flags).encode())
    for p in SOURCES + board_headers():
        h.update(p.name.encode())
        h.update(p.read_bytes())
    exe = out_dir / f"kaf_emulator-{h.hexdigest()[:16]}"
    if exe.exists():
        return exe
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".kaf_emulator-", dir=out_dir)
    os.close(fd)
    cmd = [_compiler(), *flags, "-o", tmp, *map(str, SOURCES), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise NativeBuildError(f"compiling the emulator failed:\n{' '.join(cmd)}\n{proc.stderr}")
    os.chmod(tmp, 0o755)
    os.replace(tmp, exe)  # atomic: a concurrent builder never runs a half-written file
    return exe


class Emulator:
    """A running emulated board. ``port``: the pty path; ``process``: the Popen.

    Its stderr lines (watchdog events, the exit summary) are collected in :attr:`stderr_lines`
    (and echoed to our stderr if ``echo_stderr``). Use it as a context manager; leaving the
    block stops it (SIGTERM, then SIGKILL).
    """

    def __init__(self, process: subprocess.Popen, port: str, echo_stderr: bool = False):
        self.process = process
        self.port = port
        self.stderr_lines: list[str] = []
        self._echo = echo_stderr
        self._lock = threading.Condition()
        self._reader = threading.Thread(target=self._read_stderr, daemon=True)
        self._reader.start()

    def _read_stderr(self):
        for line in self.process.stderr:
            line = line.rstrip("\n")
            with self._lock:
                self.stderr_lines.append(line)
                self._lock.notify_all()
            if self._echo:
                print(line, file=sys.stderr, flush=True)

    def wait_for_stderr(self, text: str, timeout: float = 2.0) -> str | None:
        """The first stderr line containing ``text``, waiting up to ``timeout`` s (else None)."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while True:
                for line in self.stderr_lines:
                    if text in line:
                        return line
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._lock.wait(left)

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def kill(self) -> None:
        """SIGKILL, as if the board lost power; waits for the process to be gone."""
        if self.alive:
            self.process.kill()
        self.process.wait()

    def stop(self, timeout: float = 60.0) -> int:
        """SIGTERM (the emulator lingers briefly, prints its summary and exits); returns its status.
        Waits while it makes progress (a busy host), up to ``timeout`` s, then SIGKILL."""
        if self.alive:
            self.process.send_signal(signal.SIGTERM)
            if not wait_exit(self.process, deadline_s=timeout):
                self.process.kill()
                self.process.wait()
        self._reader.join(1.0)
        for f in (self.process.stdin, self.process.stdout):
            if f:
                f.close()
        return self.process.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def start_emulator(*, baud: int | None = None, watchdog_ms: int | None = None,
                   name: str | None = None, exit_on_stop: bool = False,
                   echo_stderr: bool = False, timeout: float = BOOT_DEADLINE_S, realtime: bool = False) -> Emulator:
    """Build (if needed) and start the emulator; return once it has printed its pty path (waiting
    while it makes progress, up to ``timeout`` s: :mod:`kafsim.hw_bridge.progress`).

    The emulator watches its stdin (a pipe held by this process), so it exits by itself if
    this process dies. ``watchdog_ms`` sets its default watchdog (START may override it);
    ``realtime`` asks for SCHED_FIFO and mlockall (``--realtime``).
    """
    exe = build_emulator()
    cmd = [str(exe), "--watch-stdin"]
    if baud is not None:
        cmd += ["--baud", str(int(baud))]
    if watchdog_ms is not None:
        cmd += ["--watchdog-ms", str(int(watchdog_ms))]
    if name is not None:
        cmd += ["--name", name]
    if exit_on_stop:
        cmd.append("--exit-on-stop")
    if realtime:
        cmd.append("--realtime")
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, bufsize=1)
    watch = ProcessProgress(proc, deadline_s=timeout)
    line, why = "", None
    while True:
        ready, _, _ = select.select([proc.stdout], [], [], watch.left())
        if ready:
            line = proc.stdout.readline().strip()
            break
        if (why := watch.why_not()) is not None:
            break
    if not line:
        if proc.poll() is None:
            proc.kill()
        err = proc.stderr.read() if proc.stderr else ""
        proc.wait()
        why = why or f"it exited with status {proc.returncode}"
        raise EmulatorError(f"the emulator did not print its pty path ({why}): {err.strip()}")
    return Emulator(proc, line, echo_stderr)


def board_process_slave(name: str, target: str = "emulator", *, realtime: bool = False, **slave_options):
    """A :class:`SerialControllerSlave` on a board process it starts and stops itself:
    ``emulator`` (:func:`start_emulator`) or ``qemu`` (:func:`kafsim.hw_bridge.pil.start_qemu_board`,
    the firmware on the Due's Cortex-M3). The process stops when the slave terminates."""
    from .serial_slave import SerialControllerSlave

    if target == "qemu":
        from .pil import start_qemu_board
        start = start_qemu_board
        # QEMU's UART model answers a tick in 1-5 ms on a loaded machine: wait longer before a retry
        slave_options.setdefault("timeout_s", 0.05)
    elif target == "emulator":
        start = functools.partial(start_emulator, realtime=realtime)
    else:
        raise EmulatorError(f"board target {target!r}: emulator or qemu")

    class BoardProcessSlave(SerialControllerSlave):
        """The controller board in a process of its own behind a pty; it stops with the slave."""

        def __init__(self):
            self.emulator = start()
            try:
                super().__init__(name, self.emulator.port, **slave_options)
                self.board_pids = (self.emulator.process.pid,)     # its silence: wait on its progress
            except BaseException:
                self.emulator.stop()
                raise

        def terminate(self):
            try:
                super().terminate()
            finally:
                self.emulator.stop()

    return BoardProcessSlave()
