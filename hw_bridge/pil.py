"""Processor in the loop: the board firmware on the Arduino Due's CPU (a Cortex-M3) in QEMU.

The controller core and the board's protocol (``kafsim/fmus/controller/core/`` and ``firmware/proto/``) are compiled unchanged for the
Cortex-M3 (``-mcpu=cortex-m3 -mthumb``, soft-float: the Due's SAM3X8E has no FPU; newlib's libm)
with the small board-support layer of ``firmware/qemu/`` and run in QEMU's ``mps2-an385``
machine (Debian packages ``gcc-arm-none-eabi``, ``libnewlib-arm-none-eabi``, ``qemu-system-arm``).

* :func:`start_qemu_board` boots the board firmware (``kaf_pil.c``) with its UART bridged to a
  pty (``-serial pty``): the PC side is the same
  :class:`~kafsim.hw_bridge.serial_slave.SerialControllerSlave` as for a real board
  (``kafsim run --controller qemu``, ``kafsim device emulate --target qemu``).
* :func:`replay` runs the same board code fed from a host file (``kaf_pil_replay.c``,
  semihosting) at the full speed of QEMU: the SENSORS of a whole recorded session in, every
  reply and the controller's full double outputs of every tick out, with the instruction counts
  of every tick. QEMU's one-byte UART model limits the closed loop to a few hundred ticks per
  second; the replay does a whole paper-sim session in seconds.
* Instruction counts: QEMU runs with ``-icount shift=ICOUNT_SHIFT``, so virtual time advances
  exactly ``2**ICOUNT_SHIFT`` ns per guest instruction; the firmware reads a 25 MHz timer around
  the controller step (interrupts masked) and :func:`instructions` converts.

Reports (memory from the link map, stack, time per tick): ``benchmarks/pil_report.py``
(``make pil-report``), docs/hil.md "Processor in the loop".
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kafsim.hw_bridge.firmware import BOARD_INCLUDE_DIRS, BOARD_SOURCES, FIRMWARE_DIR, board_headers
from kafsim.native import CACHE_DIR
from kafsim.errors import KafsimError

from .progress import BOOT_DEADLINE_S, STALL_S, ProcessProgress, communicate, wait_exit

__all__ = ["ARM_CC", "QEMU", "MACHINE", "ICOUNT_SHIFT", "OPT", "CFLAGS", "PilError", "missing_tools",
           "toolchain", "FirmwareBuild", "build_inputs", "build_firmware", "QemuBoard", "start_qemu_board", "instructions",
           "session_frames", "ReplayResult", "replay", "OUTPUT_DTYPE"]

QEMU_DIR = FIRMWARE_DIR / "qemu"

ARM_CC = "arm-none-eabi-gcc"
QEMU = "qemu-system-arm"
MACHINE = "mps2-an385"
#: virtual time per guest instruction: 2**ICOUNT_SHIFT ns; the 25 MHz timer then resolves
#: 40 / 2**ICOUNT_SHIFT = 10 instructions
ICOUNT_SHIFT = 2
#: the optimisation arduino-cli uses for the Due's sketch (platform.txt of arduino:sam)
OPT = "-Os"
ARCH = ("-mcpu=cortex-m3", "-mthumb", "-mfloat-abi=soft")
CFLAGS = ARCH + ("-std=c99", "-Wall", "-Wextra", "-Werror", "-ffunction-sections", "-fdata-sections",
                 "-fstack-usage", "-fno-fast-math")
LDSCRIPT = QEMU_DIR / "mps2_an385.ld"
#: the two programs: the board on UART0, and the replay from a host file
PROGRAMS = {"board": "kaf_pil.c", "replay": "kaf_pil_replay.c"}
M3_DIR = FIRMWARE_DIR / "m3"
SOURCES = [QEMU_DIR / "startup.c", QEMU_DIR / "kaf_pil_bsp.c", M3_DIR / "kaf_ddiv.c", *BOARD_SOURCES]
#: link flags shared with the Due build (firmware/due/Makefile): the counted controller step, and
#: the faster correctly rounded division of m3/kaf_ddiv.c in place of libgcc's
WRAP = ("-Wl,--wrap=kaf_ctrl_step", "-Wl,--wrap=__aeabi_ddiv")
TIMER_HZ = 25_000_000


class PilError(KafsimError):
    """The PIL toolchain is missing, the firmware did not build, or QEMU failed."""


def missing_tools() -> str | None:
    """Why PIL cannot run here (a sentence naming the Debian packages), or None."""
    missing = [f"{tool} (Debian package {pkg})" for tool, pkg in
               ((ARM_CC, "gcc-arm-none-eabi"), (QEMU, "qemu-system-arm")) if shutil.which(tool) is None]
    if not missing and not _has_newlib():
        missing.append("newlib for arm-none-eabi (Debian package libnewlib-arm-none-eabi)")
    if missing:
        return "processor-in-the-loop needs " + ", ".join(missing) + " (make system-deps installs them)"
    return None


def _has_newlib() -> bool:
    try:
        out = subprocess.run([ARM_CC, *ARCH, "--specs=nano.specs", "-print-file-name=libm.a"],
                             capture_output=True, text=True, timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return False
    return os.path.isabs(out) and os.path.exists(out)


def _require_tools() -> None:
    why = missing_tools()
    if why:
        raise PilError(why)


def toolchain() -> dict:
    """Versions of the cross compiler and of QEMU (first lines of ``--version``)."""
    def first(cmd):
        try:
            return subprocess.run(cmd, capture_output=True, text=True, timeout=30).stdout.splitlines()[0].strip()
        except (OSError, IndexError, subprocess.SubprocessError):
            return "missing"
    return {"cc": first([ARM_CC, "--version"]), "qemu": first([QEMU, "--version"])}


# =============================================================================================
# build
@dataclass(frozen=True)
class FirmwareBuild:
    """One linked firmware: the ELF, its link map and the objects' ``.su`` stack-usage files."""

    program: str
    elf: Path
    map: Path
    dir: Path
    opt: str

    @property
    def stack_usage_files(self) -> list[Path]:
        return sorted(self.dir.glob("*.su"))


def build_inputs(program: str = "board") -> list[Path]:
    """Every file a build of ``program`` reads: its C sources, the linker script, the headers of the
    include directories (the content hash of :func:`build_firmware`; docs/hil.md's generated block
    ``pil-report`` must list them all among its inputs, tests/test_pil.py checks)."""
    return SOURCES + [QEMU_DIR / PROGRAMS[program]] + [LDSCRIPT] + board_headers() + sorted(QEMU_DIR.glob("*.h"))


def build_firmware(program: str = "board", opt: str = OPT, out_dir: Path | None = None) -> FirmwareBuild:
    """Compile and link ``program`` ("board" or "replay") for the Cortex-M3, cached by content hash."""
    _require_tools()
    if program not in PROGRAMS:
        raise PilError(f"program {program!r}: one of {', '.join(PROGRAMS)}")
    sources = SOURCES + [QEMU_DIR / PROGRAMS[program]]
    flags = [*CFLAGS, opt, *(f"-I{d}" for d in BOARD_INCLUDE_DIRS), f"-I{QEMU_DIR}"]
    ldflags = ["-nostartfiles", "--specs=nano.specs", f"-T{LDSCRIPT}", "-Wl,--gc-sections", *WRAP]
    h = hashlib.sha256(" ".join([*flags, *ldflags, toolchain()["cc"]]).encode())
    for p in build_inputs(program):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    out = Path(out_dir or CACHE_DIR / "pil") / f"{program}{opt}-{h.hexdigest()[:16]}"
    build = FirmwareBuild(program, out / "kaf_pil.elf", out / "kaf_pil.map", out, opt)
    if build.elf.exists():
        return build
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=out.parent if out.parent.exists() else None))
    try:
        objs = []
        for src in sources:
            obj = tmp / (src.stem + ".o")
            _run([ARM_CC, *flags, "-c", str(src), "-o", str(obj)], f"compiling {src.name}")
            objs.append(str(obj))
        _run([ARM_CC, *ARCH, opt, *ldflags, f"-Wl,-Map={tmp / 'kaf_pil.map'}", "-o", str(tmp / "kaf_pil.elf"),
              *objs, "-lm"], "linking the firmware")
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.replace(tmp, out)  # atomic: a concurrent builder never sees a half-written build
        except OSError:
            if not build.elf.exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return build


def _run(cmd, what):
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise PilError(f"{what} failed:\n{' '.join(cmd)}\n{proc.stderr.strip()}")


def instructions(counts, shift: int = ICOUNT_SHIFT):
    """Guest instructions from TIMER0 counts: 25 MHz of virtual time at 2**shift ns per instruction."""
    return np.asarray(counts, dtype=np.float64) * (1e9 / TIMER_HZ) / (1 << shift)


# =============================================================================================
# the board behind a pty
def _die_with_parent():
    """preexec_fn: QEMU gets SIGTERM if the process that started it dies (Linux)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class QemuBoard:
    """The PIL board running in QEMU. ``port``: the pty path; ``process``: the Popen.

    Its measurement channel (UART1) is read in a thread: :attr:`ticks` (tick, phase, step counts,
    board counts) for every new tick, :attr:`stack_bytes` after each STOP, and the board's log
    lines (the watchdog) in :attr:`stderr_lines` like the host emulator's. The same interface as
    :class:`~kafsim.hw_bridge.emulator.Emulator`; leaving the ``with`` block stops it.
    """

    def __init__(self, process: subprocess.Popen, port: str, hold_fd: int, echo_stderr: bool = False):
        self.process = process
        self.port = port
        self._hold = hold_fd
        self.stderr_lines: list[str] = []
        self.ticks: list[tuple[int, int, int, int]] = []
        self.stack_bytes: list[int] = []
        self.boot_line = ""
        self._echo = echo_stderr
        self._lock = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.process.stdout:
            line = line.rstrip("\n")
            kind, _, rest = line.partition(" ")
            with self._lock:
                if kind == "T":
                    try:
                        self.ticks.append(tuple(int(x) for x in rest.split()))
                    except ValueError:
                        pass
                elif kind == "S":
                    self.stack_bytes.append(int(rest.split()[0]))
                elif kind == "B":
                    self.boot_line = rest
                elif kind in ("L", "F"):
                    text = f"kaf_pil: {rest}" if kind == "L" else f"kaf_pil: FAULT: {rest}"
                    self.stderr_lines.append(text)
                    if self._echo:
                        print(text, file=sys.stderr, flush=True)
                elif line.strip():
                    self.stderr_lines.append(line)
                    if self._echo:
                        print(line, file=sys.stderr, flush=True)
                self._lock.notify_all()

    def wait_for_stderr(self, text: str, timeout: float = 2.0) -> str | None:
        """The first log line containing ``text``, waiting up to ``timeout`` s (else None)."""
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
        """SIGKILL, as if the board lost power."""
        if self.alive:
            self.process.kill()
        self.process.wait()
        self._close_hold()

    def stop(self, timeout: float = 60.0) -> int:
        """SIGTERM to QEMU; returns its exit status. Waits while it makes progress (a busy host), up
        to ``timeout`` s, then SIGKILL."""
        if self.alive:
            self.process.send_signal(signal.SIGTERM)
            if not wait_exit(self.process, deadline_s=timeout):
                self.process.kill()
                self.process.wait()
        self._reader.join(2.0)
        self._close_hold()
        for f in (self.process.stdin, self.process.stdout):
            if f:
                try:
                    f.close()
                except OSError:
                    pass
        return self.process.returncode

    def _close_hold(self):
        if self._hold is not None:
            try:
                os.close(self._hold)
            except OSError:
                pass
            self._hold = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


_REDIRECT = re.compile(r"char device redirected to (\S+) \(label serial0\)")


def _wait_for_hello(fd: int, watch, seen: list) -> None:
    """Send HELLO until the board answers (QEMU notices a pty reader only on a 1 s timer), for as
    long as QEMU makes progress (``watch``, :class:`~kafsim.hw_bridge.progress.ProcessProgress`)."""
    from . import protocol as P
    frame = P.encode_frame(P.Hello(0, P.layout_hash()).pack())
    dec = P.FrameDecoder()
    while (why := watch.why_not()) is None:
        os.write(fd, frame)
        end = time.monotonic() + 0.05
        while time.monotonic() < end:
            r, _, _ = select.select([fd], [], [], max(0.0, end - time.monotonic()))
            if r:
                try:
                    data = os.read(fd, 4096)
                except BlockingIOError:
                    continue
                if any(p[0] == P.HelloReply.CODE for p in dec.feed(data)):
                    return
    raise PilError(f"the PIL board in QEMU did not answer HELLO on its pty ({why}): {' | '.join(seen)}")


def start_qemu_board(*, echo_stderr: bool = False, timeout: float = BOOT_DEADLINE_S, stall_s: float = STALL_S,
                     icount_shift: int = ICOUNT_SHIFT, opt: str = OPT, qemu: str = QEMU) -> QemuBoard:
    """Build (if needed) and boot the PIL board; return once its pty is ready and it said hello.

    Waits while QEMU is alive and gets somewhere (prints, runs or waits for a CPU:
    :mod:`kafsim.hw_bridge.progress`), up to ``timeout`` s in all; fails at once if QEMU exits, and
    after ``stall_s`` without any progress. ``qemu``: the emulator's executable.
    """
    build = build_firmware("board", opt)
    cmd = [qemu, "-M", MACHINE, "-display", "none", "-monitor", "none", "-nodefaults",
           "-icount", f"shift={icount_shift}", "-kernel", str(build.elf), "-serial", "pty", "-serial", "stdio"]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, bufsize=1, preexec_fn=_die_with_parent)
    watch = ProcessProgress(proc, deadline_s=timeout, stall_s=stall_s)
    port, boot, seen, why = None, None, [], None
    try:
        while boot is None:
            ready, _, _ = select.select([proc.stdout], [], [], watch.left())
            if not ready:      # (an exited QEMU's output is read to its end first: EOF below)
                if (why := watch.why_not()) is not None:
                    break
                continue
            line = proc.stdout.readline()
            if not line:
                proc.wait()
                why = f"it exited with status {proc.returncode}"
                break
            watch.output()
            if watch.elapsed() >= watch.deadline_s:           # it prints, but never what a boot prints
                why = f"not within {watch.deadline_s:g} s, although it kept printing"
                break
            seen.append(line.rstrip())
            m = _REDIRECT.search(line)
            if m:
                port = m.group(1)
            elif line.startswith("B "):
                boot = line[2:].strip()
        if port is None or boot is None:
            raise PilError(f"QEMU did not boot the PIL firmware ({why}; {watch.elapsed():.1f} s): "
                           f"{' | '.join(seen) or 'no output'}")
        # Hold the pty's slave end open: QEMU drops what the board sends while nobody has it open
        # and notices a new reader only once a second; raw mode before the PC's first byte.
        hold = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(hold)
        _wait_for_hello(hold, watch, seen)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    board = QemuBoard(proc, port, hold, echo_stderr)
    board.boot_line = boot
    return board


# =============================================================================================
# the replay
def session_frames(params: dict, inputs, first_tick: int = 0) -> list[bytes]:
    """The frames a :class:`SerialControllerSlave` sends for a lockstep session with the given
    controller ``params`` (overrides of the defaults) and per-tick ``inputs`` (n x 7: the 4
    encoder counts, the 3 ADC codes): HELLO, CONFIG (the whole set), START, SENSORS, STOP."""
    from . import protocol as P
    from kafsim.fmus.controller.params import DEFAULTS
    from kafsim.fmus.controller.core_binding import _coerce
    values = dict(DEFAULTS)
    values.update({k: _coerce(k, v) for k, v in params.items()})
    msgs = [P.Hello(0, P.layout_hash())]
    msgs += P.config_messages(values, first_seq=1)
    msgs.append(P.Start((len(msgs)) % 256))
    seq = len(msgs)
    frames = [P.encode_frame(m.pack()) for m in msgs]
    sensors = struct.Struct(P.Sensors.FMT)
    for k, row in enumerate(np.asarray(inputs, dtype=np.int64).tolist()):
        frames.append(P.encode_frame(sensors.pack(P.Sensors.CODE, (seq + k) % 256, first_tick + k, *row)))
    frames.append(P.encode_frame(P.Stop((seq + len(frames)) % 256).pack()))
    return frames


def _output_dtype() -> np.dtype:
    from kafsim.fmus.controller.core_binding import KafCtrlOutputs
    names, formats, offsets = [], [], []
    for name, ctype in KafCtrlOutputs._fields_:
        f = getattr(KafCtrlOutputs, name)
        is_array = issubclass(ctype, ctypes.Array)
        base = ctype._type_ if is_array else ctype
        n = ctype._length_ if is_array else 1
        code = {ctypes.c_int32: "<i4", ctypes.c_uint32: "<u4", ctypes.c_double: "<f8"}[base]
        names.append(name)
        formats.append((code, (n,)) if n > 1 else code)
        offsets.append(f.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": ctypes.sizeof(KafCtrlOutputs)})


#: one tick's KafCtrlOutputs as both the host and the Cortex-M3 lay it out (AAPCS and x86-64 SysV
#: align doubles to 8 bytes alike; :func:`replay` checks the size)
OUTPUT_DTYPE = _output_dtype()


@dataclass
class ReplayResult:
    """What :func:`replay` got back from the Cortex-M3."""

    replies: bytes                  #: every byte the board sent
    ticks: np.ndarray               #: (n, 4) uint32: tick, phase, step counts, board counts
    outputs: np.ndarray             #: (n,) OUTPUT_DTYPE: the controller's outputs of every tick
    stack_bytes: int                #: stack high-water mark (paint)
    wall_s: float                   #: how long QEMU took
    build: FirmwareBuild = field(repr=False, default=None)

    @property
    def step_instructions(self) -> np.ndarray:
        return instructions(self.ticks[:, 2])

    @property
    def board_instructions(self) -> np.ndarray:
        return instructions(self.ticks[:, 3])


def replay(frames: list[bytes], *, opt: str = OPT, timeout: float = 600.0, icount_shift: int = ICOUNT_SHIFT) \
        -> ReplayResult:
    """Feed ``frames`` (one ``kaf_board_rx`` call each) to the board on the emulated Cortex-M3.

    Waits while QEMU makes progress (:mod:`kafsim.hw_bridge.progress`), up to ``timeout`` s."""
    build = build_firmware("replay", opt)
    with tempfile.TemporaryDirectory(prefix="kafsim-pil-") as d:
        d = Path(d)
        with open(d / "replay_in.bin", "wb") as f:
            for fr in frames:
                f.write(len(fr).to_bytes(2, "little") + fr)
        cmd = [QEMU, "-M", MACHINE, "-display", "none", "-monitor", "none", "-nodefaults",
               "-icount", f"shift={icount_shift}", "-semihosting-config", "enable=on,target=native",
               "-kernel", str(build.elf), "-serial", "null", "-serial", "stdio"]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=d, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        out, err = communicate(proc, ProcessProgress(proc, deadline_s=timeout), "the PIL replay did not finish",
                               PilError)
        wall = time.perf_counter() - t0
        summary = {}
        if (d / "replay_summary.txt").exists():
            for line in (d / "replay_summary.txt").read_text().splitlines():
                k, _, v = line.partition(" ")
                summary[k] = int(v)
        if proc.returncode != 0 or "steps" not in summary:
            raise PilError(f"the PIL replay failed (exit status {proc.returncode}): "
                           f"{(out + err).strip()[-2000:]}")
        if summary["outputs_size"] != OUTPUT_DTYPE.itemsize:
            raise PilError(f"KafCtrlOutputs is {summary['outputs_size']} bytes on the Cortex-M3, "
                           f"{OUTPUT_DTYPE.itemsize} on the host")
        ticks = np.fromfile(d / "replay_ticks.bin", dtype="<u4").reshape(-1, 4)
        outputs = np.fromfile(d / "replay_outputs.bin", dtype=OUTPUT_DTYPE)
        replies = (d / "replay_replies.bin").read_bytes()
    return ReplayResult(replies, ticks, outputs, summary["stack"], wall, build)


# =============================================================================================
# cycles: a worst-case bound from the executed instruction mix
#: Cortex-M3 instruction timings (ARM DDI 0337 "Cortex-M3 Technical Reference Manual", table
#: "Cortex-M3 instruction timings"), the WORST value of each range: P (pipeline refill after a
#: taken branch) 3 cycles, UMULL/SMULL/UMLAL/SMLAL 5, UDIV/SDIV 12, every load and store 2
#: (no pipelining credit), LDRD/STRD 3, LDM/STM/PUSH/POP 1 + registers.
M3_REFILL = 3
#: the Due's flash at 84 MHz: FWS = 4 (the Arduino core's and Zephyr's setting for the SAM3X8E at
#: 84 MHz), so every flash access takes 5 cycles and fetches one 128-bit line
FLASH_ACCESS_CYCLES = 5
FLASH_LINE_BYTES = 16
DUE_HZ = 84_000_000

_INSN = re.compile(r"^0x([0-9a-f]+):\s+([0-9a-f]{4})(?: ([0-9a-f]{4}))?\s+([a-z][\w.]*)\s*(.*)$")
_BRANCHES = {"b", "bl", "bx", "blx", "cbz", "cbnz"}
_COND = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")


def _base(mnemonic: str) -> str:
    m = mnemonic.split(".")[0]
    for c in _COND:
        if len(m) > len(c) and m.endswith(c) and m[:-len(c)] in _BRANCHES | {"mov", "add", "sub", "ldr", "str",
                                                                              "orr", "and", "eor", "rsb", "bic",
                                                                              "lsl", "lsr", "asr", "mvn", "cmp",
                                                                              "cmn", "tst", "teq", "adc", "sbc",
                                                                              "orn", "pop", "push", "ror", "rrx",
                                                                              "ldrd", "strd", "ldrb", "strb",
                                                                              "ldrh", "strh", "mul", "ldm", "stm",
                                                                              "umull", "smull", "clz", "adds",
                                                                              "subs", "movs", "orrs", "ands",
                                                                              "lsls", "lsrs", "asrs", "mvns",
                                                                              "eors", "rsbs", "adcs", "sbcs",
                                                                              "bics", "orns", "umlal", "mla",
                                                                              "mls", "udiv", "sdiv", "ldrsb",
                                                                              "ldrsh", "ldmia", "stmia",
                                                                              "ldmdb", "stmdb"}:
            return m[:-len(c)]
    return m


def _cycles(mnemonic: str, operands: str) -> tuple[int, bool, bool]:
    """(cycles without branch and flash penalties, is a branch, reads flash data)."""
    m = _base(mnemonic)
    writes_pc = "pc" in operands.split(",")[0] if m in ("mov", "add", "ldr") else False
    if m in _BRANCHES:
        return 1, True, False
    if m in ("pop", "ldm", "ldmia", "ldmdb", "push", "stm", "stmia", "stmdb"):
        regs = operands[operands.find("{") + 1:operands.find("}")] if "{" in operands else ""
        n = sum((int(b[1:]) - int(a[1:]) + 1) if "-" in r and (a := r.split("-")[0].strip()).startswith("r")
                and (b := r.split("-")[1].strip()).startswith("r") else 1 for r in regs.split(",") if r.strip())
        return 1 + n, "pc" in regs, False
    if m in ("ldrd", "strd"):
        return 3, False, "[pc" in operands
    if m.startswith("ldr") or m.startswith("str"):
        return 2, writes_pc, "[pc" in operands
    if m in ("umull", "smull", "umlal", "smlal"):
        return 5, False, False
    if m in ("udiv", "sdiv"):
        return 12, False, False
    if m in ("mla", "mls"):
        return 2, False, False
    return 1, writes_pc, False


@dataclass
class CycleTrace:
    """Instructions and cycle bounds of every ``kaf_board_rx`` call of a traced replay (one per
    frame), and the instructions per function over all of them."""

    instructions: np.ndarray     #: per frame
    taken_branches: np.ndarray
    cycles_worst: np.ndarray     #: TRM worst timings + 5-cycle flash on every taken branch and literal
    cycles_buffered: np.ndarray  #: TRM worst timings + flash waits only where the SAM3X's buffers miss
    cycles_best: np.ndarray      #: 1 cycle per instruction + 1 per taken branch, no flash waits
    by_function: dict            #: function -> instructions, summed over the frames


def _tb_summary(tb):
    exec_cycles, lits, branch = 0, [], False
    for addr, size, mn, ops in tb:
        c, br, flash_data = _cycles(mn, ops)
        exec_cycles += c
        if flash_data:  # ldr rX, [pc, #imm]: a literal in flash
            lits.append(((addr + 4) & ~3) // FLASH_LINE_BYTES)
        branch = br
    end = tb[-1][0] + tb[-1][1]
    return (len(tb), exec_cycles, lits, tb[0][0] // FLASH_LINE_BYTES, (end - 1) // FLASH_LINE_BYTES, end, branch)


def cycle_trace(frames: list[bytes], *, opt: str = OPT, icount_shift: int = ICOUNT_SHIFT,
                timeout: float = 3600.0) -> CycleTrace:
    """Replay ``frames`` with QEMU logging every executed translation block (``-d
    exec,nochain,in_asm``, streamed through a FIFO) and bound the cycles of each ``kaf_board_rx``
    call on the Due with the timings above. Slow (minutes for a whole session): for the report."""
    import bisect
    build = build_firmware("replay", opt)
    nm = subprocess.run(["arm-none-eabi-nm", "-n", "-S", str(build.elf)], capture_output=True, text=True).stdout
    symbols, sizes = [], {}
    for ln in nm.splitlines():
        parts = ln.split()
        if len(parts) == 4 and parts[2] in "tT":
            symbols.append((int(parts[0], 16), parts[3]))
            sizes[parts[3]] = (int(parts[0], 16), int(parts[1], 16))
    addrs = [a for a, _ in symbols]
    rx_entry = sizes["kaf_board_rx"][0]
    main_lo, main_len = sizes["main"]
    wait = FLASH_ACCESS_CYCLES - 1
    rows, by_fn, fn_of = [], {}, {}
    with tempfile.TemporaryDirectory(prefix="kafsim-pil-trace-") as d:
        d = Path(d)
        with open(d / "replay_in.bin", "wb") as f:
            for fr in frames:
                f.write(len(fr).to_bytes(2, "little") + fr)
        fifo = d / "trace.fifo"
        os.mkfifo(fifo)
        cmd = [QEMU, "-M", MACHINE, "-display", "none", "-monitor", "none", "-nodefaults",
               "-icount", f"shift={icount_shift}", "-semihosting-config", "enable=on,target=native",
               "-kernel", str(build.elf), "-serial", "null", "-serial", "null", "-d", "exec,nochain,in_asm",
               "-D", str(fifo)]
        proc = subprocess.Popen(cmd, cwd=d, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        try:
            # A translation block is known by its host code address (the first number of a "Trace"
            # line): with -icount QEMU also translates shorter blocks at the same guest PC (when the
            # instruction budget ends inside one). Its disassembly ("IN:" lines) is logged when it is
            # translated, right before its first execution.
            summary, cur, pending = {}, None, None
            in_window = False
            acc = None
            prev = None            # the summary of the block executed before, not yet charged
            prev_pc = None
            prev_in_main = False
            code_lines = (-1, -1)
            data_line = -1
            deadline = time.monotonic() + timeout
            with open(fifo) as log:
                for line in log:
                    if line.startswith("Trace"):
                        host, _, rest = line[line.index(":") + 2:].partition(" [")
                        pc = int(rest.split("/", 2)[1], 16)
                        if pending is not None:
                            summary[host] = _tb_summary(pending) if pending else (0, 0, [], 0, 0, -1, False)
                            pending = None
                        s_ = summary.get(host)
                        if s_ is None:   # not disassembled (should not happen): count nothing
                            s_ = summary[host] = (0, 0, [], 0, 0, -1, False)
                        if prev is not None and acc is not None:
                            n, ex, lits, first, last, end, branch = prev
                            taken = branch and pc != end
                            lit_miss = 0
                            for ln_ in lits:
                                if ln_ != data_line:
                                    lit_miss += 1
                                    data_line = ln_
                            lines = last - first + 1
                            worst = max(ex + len(lits) * wait, lines * FLASH_ACCESS_CYCLES)
                            buffered = max(ex + lit_miss * wait, (lines - 1) * FLASH_ACCESS_CYCLES)
                            code_lines = (last, last + 1)
                            if taken:
                                worst += M3_REFILL + wait
                                buffered += M3_REFILL + (0 if pc // FLASH_LINE_BYTES in code_lines else wait)
                            acc[0] += n
                            acc[1] += taken
                            acc[2] += worst
                            acc[3] += buffered
                            acc[4] += n + taken
                            name = fn_of.get(prev_pc)
                            if name is None:
                                i = bisect.bisect_right(addrs, prev_pc) - 1
                                name = fn_of[prev_pc] = symbols[i][1] if i >= 0 else "?"
                            by_fn[name] = by_fn.get(name, 0) + n
                        in_main = 0 <= pc - main_lo < main_len
                        if pc == rx_entry and prev_in_main:      # main calls kaf_board_rx: one frame
                            acc = [0, 0, 0.0, 0.0, 0]
                            rows.append(acc)
                            in_window = True
                        elif in_window and in_main:             # back in main: the call is over
                            in_window = False
                            acc = None
                        prev_in_main = in_main
                        if in_window:
                            prev, prev_pc = s_, pc
                        else:
                            prev = None
                        cur = None
                    elif line.startswith("IN:"):
                        cur = pending = []
                    elif cur is not None and line.startswith("0x"):
                        mt = _INSN.match(line)
                        if mt:
                            cur.append((int(mt.group(1), 16), 4 if mt.group(3) else 2, mt.group(4), mt.group(5)))
                    if time.monotonic() > deadline:
                        raise PilError(f"the traced PIL replay did not finish within {timeout} s")
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
    a = np.array(rows, dtype=np.float64).reshape(-1, 5)
    return CycleTrace(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4],
                      dict(sorted(by_fn.items(), key=lambda kv: -kv[1])))


# =============================================================================================
# memory
#: the Due's SAM3X8E: 512 KiB flash, 96 KiB SRAM (64 + 32 KiB)
DUE_FLASH = 512 * 1024
DUE_SRAM = 96 * 1024
_MAP_LINE = re.compile(r"^ (\.[\w.$]+|COMMON)?\s*(?:\n\s*)?0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S+)$", re.M)


def _component(path: str) -> str:
    name = os.path.basename(path)
    if "libgcc.a" in path:
        return "libgcc (soft-float double arithmetic)"
    if "libm.a" in path:
        return "newlib libm (floor, ceil, round, ldexp; log10 and pow for messages)"
    if "libc" in path:
        return "newlib libc (memcpy, memset, strlen, ...)"
    return {"kaf_ctrl.o": "controller core (core/kaf_ctrl.c)", "kaf_proto.o": "protocol (core/kaf_proto.c)",
            "kaf_ddiv.o": "division (m3/kaf_ddiv.c)"}.get(name, "QEMU board support and the static KafBoard "
                                                                 "(qemu/*.c)")


@dataclass
class MemoryReport:
    """Flash and SRAM of a firmware from its link map, against the Due's."""

    flash: int                 #: .text (code, constants, vectors) + .ARM.exidx + .data's initial values
    ram_static: int            #: .data + .bss
    by_component: dict         #: component -> (flash bytes, RAM bytes)
    stack_reserved: int        #: the linker script's minimum free stack

    @property
    def flash_fraction(self) -> float:
        return self.flash / DUE_FLASH

    @property
    def ram_fraction(self) -> float:
        return self.ram_static / DUE_SRAM


def memory_report(build: FirmwareBuild) -> MemoryReport:
    text = build.map.read_text()
    text = text[text.index("Linker script and memory map"):]
    comp: dict[str, list[int]] = {}
    out_section = None
    flash = ram = 0
    for line in text.splitlines():
        m = re.match(r"^(\.[\w.]+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)", line)
        if m:
            out_section = m.group(1)
            size = int(m.group(3), 16)
            if out_section in (".text", ".ARM.exidx"):
                flash += size
            elif out_section == ".data":
                flash += size
                ram += size
            elif out_section == ".bss":
                ram += size
    for m in _MAP_LINE.finditer(text):
        sec, size, path = m.group(1) or "", int(m.group(3), 16), m.group(4)
        if size == 0 or not (path.endswith(".o") or path.endswith(")")):
            continue
        c = comp.setdefault(_component(path), [0, 0])
        if sec.startswith((".text", ".rodata", ".vectors", ".ARM.exidx", ".ARM.extab")):
            c[0] += size
        elif sec.startswith(".data"):
            c[0] += size
            c[1] += size
        elif sec.startswith(".bss") or sec == "COMMON":
            c[1] += size
    reserved = int(re.search(r"_min_stack_size\s*=\s*(\d+)K", LDSCRIPT.read_text()).group(1)) * 1024
    return MemoryReport(flash, ram, {k: tuple(v) for k, v in sorted(comp.items(), key=lambda kv: -kv[1][0])},
                        reserved)


def stack_frames(build: FirmwareBuild, n: int = 5) -> list[tuple[str, int]]:
    """The largest stack frames from GCC's -fstack-usage files: (function, bytes)."""
    frames = []
    for su in build.stack_usage_files:
        for line in su.read_text().splitlines():
            parts = line.split("\t")
            if len(parts) >= 2:
                frames.append((parts[0].rsplit(":", 1)[-1], int(parts[1])))
    return sorted(frames, key=lambda f: -f[1])[:n]
