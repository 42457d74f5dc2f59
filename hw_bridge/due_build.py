"""The board firmware for the Arduino Due, compiled and linked against the Arduino SAM core.

``kafsim device build --target due [--core PATH] --out DIR`` and ``make due`` call
:func:`build_due`. Without arduino-cli: the compile and link commands are the recipes of the
core's own ``platform.txt`` (``recipe.c.o.pattern``, ``recipe.cpp.o.pattern``,
``recipe.S.o.pattern``, ``recipe.ar.pattern``, ``recipe.c.combine.pattern``,
``recipe.objcopy.bin.pattern``) with the board properties of its ``boards.txt``
(:data:`BOARD`), expanded here the way the Arduino IDE expands them, and run with Debian's
``arm-none-eabi-gcc`` on the PATH (``compiler.path`` empty). What is compiled:

* the Arduino core (``cores/arduino``, archived into ``core.a``) and the Due's variant
  (``variants/arduino_due_x/variant.cpp``) with platform.txt's flags, warnings off
  (``compiler.warning_flags.none``, the IDE's default): third-party code, not ours;
* the sketch (``kafsim_due.ino``, turned into C++ with ``#include <Arduino.h>`` in front, as
  the IDE does), its logic ``kaf_sketch.c`` and the HAL ``kaf_hal_due.cpp`` with platform.txt's
  flags and ``compiler.warning_flags.all`` plus ``-Werror``;
* kafsim's C core (``kaf_ctrl.c``, ``kaf_proto.c``) and the Cortex-M3 division
  (``m3/kaf_ddiv.c``) with **exactly the flags of the processor-in-the-loop build**
  (:data:`kafsim.hw_bridge.pil.CFLAGS`, :data:`~kafsim.hw_bridge.pil.OPT`): their objects are
  then the very objects that ``tests/test_pil.py`` runs on the Cortex-M3 in QEMU and compares
  bit for bit with the PC build, by construction (``tests/test_due_build.py`` checks that they
  are equal). platform.txt's C flags differ from those in ``-std=gnu11``, ``--param
  max-inline-insns-single=500``, ``-g`` and ``-Dprintf=iprintf`` and lack ``-Werror``; with
  Debian's GCC 12 they give the same code and data (the test checks that too, so an arduino-cli
  build of the sketch folder holds the same core).

The link is platform.txt's combine recipe: ``flash.ld`` of the variant, ``libsam_sam3x8e_gcc_rel.a``,
``-Wl,--gc-sections``, ``-Wl,--unresolved-symbols=report-all``, plus kafsim's one extra flag
``-Wl,--wrap=__aeabi_ddiv`` (:data:`DUE_LINK_FLAGS`, in ``compiler.c.elf.extra_flags``, as the
Makefile of ``firmware/due`` passes it to arduino-cli). Outputs: ``kafsim_due.elf``,
``kafsim_due.bin`` (for ``bossac``), ``kafsim_due.map``, the objects' ``.su`` stack-usage files
and :class:`DueSizes` (flash, RAM, stack).
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import shutil
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from kafsim.errors import InputError, KafsimError

from . import pil
from .firmware import BOARD_INCLUDE_DIRS, CONTROLLER_CORE_DIR, PROTO_DIR

__all__ = ["SAM_CORE_ENV", "VENDORED_CORE", "BOARD", "DUE_LINK_FLAGS", "DueBuildError", "SamCoreMissing",
           "find_core", "missing_tools", "DueBuild", "DueSizes", "build_due", "due_sizes", "size_table",
           "core_object_digest", "CORE_OBJECTS", "platform_c_command", "components", "component_table"]

#: the environment variable that names the Arduino SAM core's folder (``--core`` wins over it)
SAM_CORE_ENV = "KAFSIM_SAM_CORE"
#: the version of the Arduino SAM core this build was written and checked against
VENDORED_CORE = {"repository": "https://github.com/arduino/ArduinoCore-sam",
                 "commit": "790ff2c852bf159787a9966bddee4d9f55352d15", "date": "2020-09-17",
                 "platform_version": "1.6.12"}
#: the board of boards.txt: the Due, uploaded through its programming port (bossac, no 1200 baud
#: touch needed); its build properties are those of arduino_due_x (native port) but for the name
BOARD = "arduino_due_x_dbg"
#: Arduino IDE version passed as -DARDUINO (platform.txt's {runtime.ide.version}); 1.8.19
IDE_VERSION = "10819"
#: kafsim's link flag beyond platform.txt's: m3/kaf_ddiv.c in place of libgcc's division
#: (the same as pil.WRAP without the counted controller step, which only the QEMU board has)
DUE_LINK_FLAGS = ("-Wl,--wrap=__aeabi_ddiv",)
PROJECT = "kafsim_due"

FIRMWARE_DIR = pil.FIRMWARE_DIR
DUE_DIR = FIRMWARE_DIR / "due"
SKETCH_SOURCES = (DUE_DIR / "kafsim_due.ino", DUE_DIR / "kaf_sketch.c", DUE_DIR / "kaf_hal_due.cpp")
#: kafsim's C core and the M3 division: compiled with the PIL's flags (see the module docstring)
CORE_OBJECTS = (CONTROLLER_CORE_DIR / "kaf_ctrl.c", PROTO_DIR / "kaf_proto.c", pil.M3_DIR / "kaf_ddiv.c")
#: -I flags of the portable C (the same folders as the PIL build's)
_BOARD_INCLUDES = tuple(f"-I{d}" for d in BOARD_INCLUDE_DIRS)

#: the Due's SAM3X8E: 512 KiB flash, 96 KiB SRAM
DUE_FLASH = pil.DUE_FLASH
DUE_SRAM = pil.DUE_SRAM


class DueBuildError(KafsimError):
    """The Due firmware did not compile or link, or a tool is missing."""


class SamCoreMissing(KafsimError):
    """No Arduino SAM core was named (``--core`` or ``$KAFSIM_SAM_CORE``)."""

    exit_code = 2


def _what_to_get() -> str:
    v = VENDORED_CORE
    return (f"the Due build needs the Arduino SAM core (the Arduino Due's board package, "
            f"{v['repository']}; checked with commit {v['commit'][:12]} of {v['date']}, platform.txt version "
            f"{v['platform_version']}; a subset is enough: cores/arduino, variants/arduino_due_x, system/libsam, "
            f"system/CMSIS, platform.txt, boards.txt). Point the build at its folder with --core PATH or the "
            f"environment variable {SAM_CORE_ENV}=PATH; it is not copied into kafsim. An IDE-installed copy "
            f"lives in ~/.arduino15/packages/arduino/hardware/sam/<version>/")


def find_core(path: str | os.PathLike | None = None) -> Path:
    """The SAM core's folder from ``path`` or ``$KAFSIM_SAM_CORE``; :class:`SamCoreMissing` without one,
    :class:`InputError` when the folder is not a SAM core."""
    field = "--core"
    if path is None or str(path) == "":
        path = os.environ.get(SAM_CORE_ENV) or None
        field = SAM_CORE_ENV
    if path is None:
        raise SamCoreMissing(_what_to_get())
    p = Path(path).expanduser().resolve()
    need = ["platform.txt", "boards.txt", "cores/arduino/Arduino.h", "variants/arduino_due_x/variant.cpp",
            "variants/arduino_due_x/linker_scripts/gcc/flash.ld",
            "variants/arduino_due_x/libsam_sam3x8e_gcc_rel.a", "system/libsam/chip.h"]
    absent = [n for n in need if not (p / n).is_file()]
    if absent:
        raise InputError(field, str(path), "the folder of the Arduino SAM core (with platform.txt, boards.txt, "
                         "cores/arduino, variants/arduino_due_x, system/libsam)", f"missing: {', '.join(absent)}")
    return p


def missing_tools() -> str | None:
    """Why the Due build cannot run here (a sentence naming the Debian packages), or None."""
    missing = [f"{t} (Debian package {pkg})" for t, pkg in
               ((pil.ARM_CC, "gcc-arm-none-eabi"), ("arm-none-eabi-g++", "gcc-arm-none-eabi"),
                ("arm-none-eabi-objcopy", "binutils-arm-none-eabi")) if shutil.which(t) is None]
    if not missing and not pil._has_newlib():
        missing.append("newlib for arm-none-eabi (Debian package libnewlib-arm-none-eabi)")
    if missing:
        return "the Due build needs " + ", ".join(missing) + " (make system-deps installs them)"
    return None


# =============================================================================================
# platform.txt / boards.txt
def read_properties(path: Path) -> dict[str, str]:
    """``key=value`` lines of an Arduino properties file (``#`` comments)."""
    props = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#") or "=" not in line:
            continue
        k, _, v = line.partition("=")
        props[k.strip()] = v.strip()
    return props


_VAR = re.compile(r"\{([\w.-]+)\}")


def expand(value: str, props: dict[str, str], depth: int = 0) -> str:
    """``{key}`` references replaced by their values, recursively; an unknown key is an error
    (a recipe that names a property we do not set must not silently lose a flag)."""
    if depth > 20:
        raise DueBuildError(f"platform.txt: property references nest too deep in {value!r}")

    def sub(m):
        k = m.group(1)
        if k not in props:
            raise DueBuildError(f"platform.txt: recipe uses {{{k}}}, which kafsim's Due build does not set")
        return expand(props[k], props, depth + 1)
    return _VAR.sub(sub, value)


def board_properties(core: Path, build_path: Path) -> dict[str, str]:
    """platform.txt with :data:`BOARD`'s properties of boards.txt over it and the build's own."""
    props = read_properties(core / "platform.txt")
    prefix = BOARD + "."
    for k, v in read_properties(core / "boards.txt").items():
        if k.startswith(prefix) and not k.startswith(prefix + "menu."):
            props[k[len(prefix):]] = v
    props.update({
        "compiler.path": "",                       # Debian's arm-none-eabi-* on the PATH
        "runtime.ide.version": IDE_VERSION,
        "build.arch": "SAM",
        "build.path": str(build_path),
        "build.project_name": PROJECT,
        "build.system.path": str(core / "system"),
        "build.core.path": str(core / "cores" / props.get("build.core", "arduino")),
        "build.variant.path": str(core / "variants" / props["build.variant"]),
        "archive_file": "core.a",
        "compiler.c.elf.extra_flags": " ".join(DUE_LINK_FLAGS),
    })
    props["archive_file_path"] = str(build_path / "core.a")
    return props


def _recipe(props: dict, name: str, **values) -> list[str]:
    p = dict(props)
    p.update(values)
    return shlex.split(expand(props[name], p))


def platform_c_command(core: Path, src: Path, obj: Path) -> list[str]:
    """The command platform.txt's ``recipe.c.o.pattern`` gives for one of kafsim's C files (the way
    arduino-cli compiles it in a sketch folder), warnings ``all``."""
    props = board_properties(core, obj.parent)
    props["compiler.warning_flags"] = props["compiler.warning_flags.all"]
    return _recipe(props, "recipe.c.o.pattern", includes=_quote(_BOARD_INCLUDES),
                   source_file=str(src), object_file=str(obj))


def _quote(paths) -> str:
    return " ".join(shlex.quote(str(x)) for x in paths)


# =============================================================================================
# build
@dataclass(frozen=True)
class DueSizes:
    """Memory of the linked firmware (from ``arm-none-eabi-size -A`` and the linker's symbols)."""

    text: int          #: .text: code, constants, vector table
    exidx: int         #: .ARM.exidx
    data: int          #: .relocate: initialised data (in flash and copied to SRAM)
    bss: int           #: .bss
    stack_worst: int   #: worst-case stack of the firmware's call tree (GCC -fstack-usage, see stack_bound)
    stack_path: tuple  #: the deepest call chain
    stack_main: int      #: the main line's part of stack_worst (from the reset handler, no interrupt)

    @property
    def flash(self) -> int:
        return self.text + self.exidx + self.data

    @property
    def ram_static(self) -> int:
        return self.data + self.bss

    @property
    def ram_free(self) -> int:
        """SRAM left for the stack (from the top of SRAM down) and the heap (from _end up)."""
        return DUE_SRAM - self.ram_static


@dataclass(frozen=True)
class DueBuild:
    """One linked Due firmware."""

    dir: Path
    elf: Path
    bin: Path
    map: Path
    core: Path
    objects: dict        #: source name (``kaf_ctrl.c``...) -> object path
    sizes: DueSizes
    toolchain: str

    @property
    def stack_usage_files(self) -> list[Path]:
        return sorted(self.dir.rglob("*.su"))


def _run(cmd: list[str], what: str, cwd: Path | None = None, warnings_fail_outside: Path | None = None) -> str:
    """Run ``cmd``; its stdout. ``warnings_fail_outside``: a compiler warning in a file outside that
    folder (the SAM core's) fails the build. (-Werror would also stop at the warnings GCC 12 gives
    inside the core's own headers, e.g. -Wexpansion-to-defined in chip.h and pmc.h, which are not
    kafsim's to fix.)"""
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    except OSError as exc:
        raise DueBuildError(f"{what}: {exc}") from None
    if proc.returncode != 0:
        raise DueBuildError(f"{what} failed:\n{_quote(cmd)}\n{(proc.stdout + proc.stderr).strip()}")
    if warnings_fail_outside is not None:
        ours = [ln for ln in proc.stderr.splitlines()
                if (m := re.match(r"^(.+?):\d+:\d+: warning:", ln))
                and not os.path.abspath(m.group(1)).startswith(str(warnings_fail_outside) + os.sep)]
        if ours:
            raise DueBuildError(f"{what}: warnings in kafsim's code (they fail the build):\n" + "\n".join(ours))
    return proc.stdout


def _ino_to_cpp(ino: Path, out: Path) -> Path:
    """The IDE's sketch preprocessing: ``#include <Arduino.h>`` in front, ``#line`` back to the .ino.
    (The IDE also adds prototypes of the sketch's functions; kafsim_due.ino defines only setup() and
    loop(), which Arduino.h declares.)"""
    cpp = out / (ino.name + ".cpp")
    cpp.write_text(f'#include <Arduino.h>\n#line 1 "{ino}"\n' + ino.read_text())
    return cpp


def build_due(core: str | os.PathLike | None = None, out_dir: str | os.PathLike | None = None, *,
              extra_sources: tuple = (), jobs: int | None = None) -> DueBuild:
    """Compile and link the Due firmware into ``out_dir`` (default ``build/due`` of the current
    directory); ``core``: the SAM core's folder (else ``$KAFSIM_SAM_CORE``). ``extra_sources``:
    more C files of the sketch (the tests use it to break the link)."""
    core = find_core(core)
    why = missing_tools()
    if why:
        raise DueBuildError(why)
    out = Path(out_dir or Path("build") / "due").resolve()
    out.mkdir(parents=True, exist_ok=True)
    obj_dir = out / "obj"
    shutil.rmtree(obj_dir, ignore_errors=True)
    (obj_dir / "core").mkdir(parents=True)
    (obj_dir / "variant").mkdir()
    (obj_dir / "sketch").mkdir()
    (obj_dir / "kafsim").mkdir()
    props = board_properties(core, out)
    core_src = Path(props["build.core.path"])
    variant = Path(props["build.variant.path"])
    includes_arduino = _quote(["-I" + str(core_src), "-I" + str(variant)])
    includes_sketch = includes_arduino + " " + _quote(["-I" + str(DUE_DIR), *_BOARD_INCLUDES])
    # -fstack-usage: the .su files for the stack bound; it does not change the code
    su = "-fstack-usage"

    def arduino_cmd(src: Path, obj: Path, includes: str, warnings: str) -> list[str]:
        kind = {".c": "c", ".cpp": "cpp", ".S": "S"}[src.suffix]
        p = dict(props)
        p["compiler.warning_flags"] = props[warnings]
        p[f"compiler.{kind}.extra_flags"] = su if kind != "S" else ""
        return _recipe(p, f"recipe.{kind}.o.pattern", includes=includes, source_file=str(src),
                       object_file=str(obj))

    jobs_ = []   # (what, command, warnings outside this folder fail)
    core_objs = []
    for src in sorted(core_src.rglob("*")):
        if src.suffix in (".c", ".cpp", ".S") and src.is_file():
            obj = obj_dir / "core" / (str(src.relative_to(core_src)).replace(os.sep, "_") + ".o")
            core_objs.append(obj)
            jobs_.append((f"compiling the Arduino core's {src.name}",
                          arduino_cmd(src, obj, includes_arduino, "compiler.warning_flags.none"), None))
    link_objs = []
    for src in sorted(variant.glob("*.cpp")) + sorted(variant.glob("*.c")):
        obj = obj_dir / "variant" / (src.name + ".o")
        link_objs.append(obj)
        jobs_.append((f"compiling the variant's {src.name}",
                      arduino_cmd(src, obj, includes_arduino, "compiler.warning_flags.none"), None))
    sketch = [_ino_to_cpp(SKETCH_SOURCES[0], obj_dir / "sketch"), *SKETCH_SOURCES[1:],
              *(Path(s) for s in extra_sources)]
    for src in sketch:
        obj = obj_dir / "sketch" / (src.name + ".o")
        link_objs.append(obj)
        jobs_.append((f"compiling {src.name}", arduino_cmd(src, obj, includes_sketch, "compiler.warning_flags.all"),
                      core))
    objects = {}
    for src in CORE_OBJECTS:
        obj = obj_dir / "kafsim" / (src.stem + ".o")
        objects[src.name] = obj
        link_objs.append(obj)
        jobs_.append((f"compiling {src.name} (the PIL's flags)",
                      [pil.ARM_CC, *pil.CFLAGS, pil.OPT, *_BOARD_INCLUDES, "-c", str(src), "-o", str(obj)], core))
    # .su files land beside the objects (GCC names them after the object)
    with ThreadPoolExecutor(max_workers=jobs or min(4, os.cpu_count() or 1)) as ex:
        for f in [ex.submit(_run, cmd, what, obj_dir, own) for what, cmd, own in jobs_]:
            f.result()
    archive = out / "core.a"
    archive.unlink(missing_ok=True)
    for obj in core_objs:
        _run(_recipe(props, "recipe.ar.pattern", object_file=str(obj)), "archiving the Arduino core")
    elf, binf, mapf = out / f"{PROJECT}.elf", out / f"{PROJECT}.bin", out / f"{PROJECT}.map"
    for f in (elf, binf, mapf):
        f.unlink(missing_ok=True)
    _run(_recipe(props, "recipe.c.combine.pattern", object_files=_quote(link_objs)), "linking the Due firmware")
    _run(_recipe(props, "recipe.objcopy.bin.pattern"), "writing the .bin")
    return DueBuild(out, elf, binf, mapf, core, objects, due_sizes(elf, obj_dir), toolchain())


def toolchain() -> str:
    return pil.toolchain()["cc"]


# =============================================================================================
# sizes and stack
def due_sizes(elf: Path, obj_dir: Path) -> DueSizes:
    out = _run(["arm-none-eabi-size", "-A", str(elf)], "arm-none-eabi-size")
    sec = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            sec[parts[0]] = int(parts[1])
    worst, path, main_line = stack_bound(elf, obj_dir)
    return DueSizes(sec.get(".text", 0), sec.get(".ARM.exidx", 0), sec.get(".relocate", 0), sec.get(".bss", 0),
                    worst, tuple(path), main_line)


def _base_name(sig: str) -> str:
    """``Serial_::write`` of ``virtual size_t Serial_::write(const uint8_t*, size_t)`` (a .su entry)
    or of ``Serial_::write(unsigned char const*, unsigned int)`` (objdump -C); C names unchanged."""
    head = sig.split("(", 1)[0].strip()
    return head.split()[-1] if head else sig


def stack_bound(elf: Path, obj_dir: Path) -> tuple[int, list[str], int]:
    """The deepest stack of the firmware's call tree: the largest sum of GCC's ``-fstack-usage``
    frames along a call chain from the reset handler, plus the deepest chain from an interrupt
    handler on top of it.

    The calls are read from the linked code (``objdump -d``: ``bl``/``blx`` to a function; a branch
    ``b``/``b.w``/``bCC`` to another function is a tail call, whose frame replaces the caller's), the
    frames from the .su files of every object compiled here (overloads and same-named static
    functions take the largest frame). A library function (libsam, newlib, libgcc) has no .su file
    and counts as :data:`LIBRARY_FRAME` bytes. Calls through a function pointer do not show as a
    branch to a symbol; :data:`INDIRECT_CALLS` adds each of them as an edge from its caller. A frame
    GCC reports as ``dynamic`` (a variable-length array) must have its bound in :data:`DYNAMIC_FRAMES`.
    An interrupt can arrive at the main line's deepest point: the bound adds the deepest handler's
    chain and the 32 bytes the Cortex-M3 stacks on exception entry (r0-r3, r12, lr, pc, xPSR). A
    second interrupt of higher priority nesting on the first is not included (the core leaves every
    peripheral interrupt but the USB's at its default priority, so they do not preempt each other).
    Returns (bytes, the chain: main line, then "(interrupt)", then the handler's; the main line's bytes).
    """
    frames: dict[str, int] = {}
    for su in obj_dir.rglob("*.su"):
        for line in su.read_text().splitlines():
            parts = line.split("\t")
            if len(parts) < 3 or not parts[1].strip().isdigit():
                continue
            name = _base_name(parts[0].split(":", 3)[3])
            size = int(parts[1])
            if "dynamic" in parts[2] and "bounded" not in parts[2]:
                if name not in DYNAMIC_FRAMES:
                    raise DueBuildError(f"{su.name}: {name} has a dynamic stack frame ({line.strip()}) and no "
                                        "bound in due_build.DYNAMIC_FRAMES")
                size += DYNAMIC_FRAMES[name]
            frames[name] = max(frames.get(name, 0), size)
    dis = _run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", "-C", str(elf)], "objdump")
    calls: dict[str, set[str]] = {}    # bl/blx: the callee's frame goes on top of the caller's
    tails: dict[str, set[str]] = {}    # b to another function: a tail call, in place of the caller's frame
    cur = None
    fn_re = re.compile(r"^[0-9a-f]+ <(.+)>:$")
    call_re = re.compile(r"\s(bl|blx|b\.w|b|b\.n|b[a-z]{2}(?:\.[nw])?)\s+[0-9a-f]+ <([^>+]+)>$")
    for line in dis.splitlines():
        m = fn_re.match(line)
        if m:
            cur = _base_name(m.group(1))
            calls.setdefault(cur, set())
            tails.setdefault(cur, set())
            continue
        m = call_re.search(line)
        if m and cur is not None:
            callee = _base_name(m.group(2))
            if callee != cur:
                (calls if m.group(1) in ("bl", "blx") else tails)[cur].add(callee)
    ctors = {f for f in calls if f.startswith("_GLOBAL__sub_I_")}
    for caller, callees in INDIRECT_CALLS.items():
        if caller in calls:
            calls[caller].update(c for c in callees if c in calls)
    if "__libc_init_array" in calls:
        calls["__libc_init_array"].update(ctors)

    memo: dict[str, tuple[int, list[str]]] = {}

    def deepest(fn: str, stack: frozenset = frozenset()) -> tuple[int, list[str]]:
        if fn in memo:
            return memo[fn]
        best = (0, [])
        for c in sorted(calls.get(fn, ())):
            if c in stack or c == fn:   # recursion (none in kafsim's code): counted once
                continue
            d = deepest(c, stack | {fn})
            if d[0] > best[0]:
                best = d
        r = (frames.get(fn, LIBRARY_FRAME) + best[0], [fn] + best[1])
        for c in sorted(tails.get(fn, ())):
            if c in stack or c == fn:
                continue
            d = deepest(c, stack | {fn})
            if d[0] > r[0]:
                r = (d[0], [fn + " (tail call)"] + d[1])
        memo[fn] = r
        return r

    if "Reset_Handler" not in calls:
        raise DueBuildError(f"{elf.name}: no Reset_Handler")
    main = deepest("Reset_Handler")
    handlers = [deepest(h) for h in sorted(calls) if h.endswith("_Handler") and h != "Reset_Handler"]
    irq = max(handlers, default=(0, []))
    return main[0] + EXCEPTION_FRAME + irq[0], main[1] + ["(interrupt)"] + irq[1], main[0]


#: bytes charged for a library function without a .su file (libsam, newlib, libgcc): their leaf
#: routines push at most 9 words (36 bytes, libgcc's soft-float routines); 48 leaves room
LIBRARY_FRAME = 48
#: the Cortex-M3's exception entry: r0-r3, r12, lr, pc, xPSR
EXCEPTION_FRAME = 32
#: bounds of the variable-length arrays GCC reports as dynamic frames: USB_SendStringDescriptor's
#: buffer of 2 * strlen + 2 bytes for the longest USB string (USB_PRODUCT "Arduino Due" and
#: USB_MANUFACTURER "Arduino LLC" of boards.txt, 11 characters), rounded up to 8
DYNAMIC_FRAMES = {"USB_SendStringDescriptor": 24}
#: calls through function pointers, which the disassembly does not show (caller -> callees, by name;
#: every overload of a name)
INDIRECT_CALLS = {
    # the reset handler calls the static constructors (__libc_init_array) and main through registers
    "Reset_Handler": ("main", "__libc_init_array", "SystemInit"),
    # the protocol's KafBoardIo callbacks (kaf_sketch.c)
    "kaf_board_rx": ("io_write", "io_set_pwm", "io_read_sensors", "io_log"),
    "kaf_board_poll": ("io_write", "io_set_pwm", "io_read_sensors", "io_log"),
    "kaf_board_init": ("io_write", "io_set_pwm", "io_read_sensors", "io_log"),
    # SerialUSB (a Serial_) through the Stream/Print virtuals
    "kaf_hal_serial_write": ("Serial_::write",),
    "kaf_hal_serial_read": ("Serial_::read", "Serial_::available"),
    "kaf_hal_init": ("Serial_::begin",),
    # the USB interrupt calls the handler UDD_SetStack installed (gpf_isr)
    "UOTGHS_Handler": ("USB_ISR",),
    # attachInterrupt's handlers, called from the PIO interrupt handlers through a table
    "PIOA_Handler": ("isr_alpha", "isr_psi"), "PIOB_Handler": ("isr_alpha", "isr_psi"),
    "PIOC_Handler": ("isr_alpha", "isr_psi"), "PIOD_Handler": ("isr_alpha", "isr_psi"),
}


# =============================================================================================
# the core objects: the same as the QEMU build's
def core_object_digest(obj: Path) -> str:
    """sha256 over the allocated sections of a relocatable object (code, constants, data and their
    relocations; not debug information, not the file's own name): equal digests mean the same
    machine code, linked the same way."""
    out = _run(["arm-none-eabi-objdump", "-h", "-w", str(obj)], "objdump -h")
    names = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 7 and parts[0].isdigit():
            name, flags = parts[1], " ".join(parts[6:])
            if "ALLOC" in flags:
                names.append(name)
    h = hashlib.sha256()
    for name in sorted(names):
        dump = _run(["arm-none-eabi-objdump", "-s", "-j", name, str(obj)], "objdump -s")
        relocs = _run(["arm-none-eabi-objdump", "-r", "-j", name, str(obj)], "objdump -r")
        h.update(name.encode() + b"\0" + _strip_header(dump).encode() + b"\0" + _strip_header(relocs).encode())
    return h.hexdigest()


def _strip_header(text: str) -> str:
    # objdump's first lines name the file
    return "\n".join(ln for ln in text.splitlines() if "file format" not in ln and ln.strip())


# =============================================================================================
# the table of docs/hil.md
def _component(path: str) -> str:
    name = os.path.basename(path.split("(")[0])
    if "/obj/kafsim/" in path:
        return {"kaf_ctrl.o": "controller core (kaf_ctrl.c)", "kaf_proto.o": "protocol (kaf_proto.c)",
                "kaf_ddiv.o": "division (m3/kaf_ddiv.c)"}.get(name, name)
    if "/obj/sketch/" in path:
        return "sketch, its logic and the HAL (firmware/due/), the static KafBoard"
    if "/obj/variant/" in path or name == "core.a":
        return "Arduino core and variant (USB CDC stack, UARTs, wiring)"
    if name.startswith("libsam"):
        return "libsam (SAM3X peripheral drivers, prebuilt)"
    if name == "libgcc.a":
        return "libgcc (soft-float double arithmetic)"
    if name == "libm.a":
        return "newlib libm"
    return "newlib libc and the C start files"


def components(b: DueBuild) -> dict[str, tuple[int, int]]:
    """(flash, SRAM) bytes of each part of the firmware, from the link map's input sections."""
    text = b.map.read_text()
    text = text[text.index("Linker script and memory map"):]
    comp: dict[str, list[int]] = {}
    for m in pil._MAP_LINE.finditer(text):
        sec, size, path = m.group(1) or "", int(m.group(3), 16), m.group(4)
        if size == 0 or not (path.endswith(".o") or path.endswith(")")):
            continue
        c = comp.setdefault(_component(path), [0, 0])
        if sec.startswith((".text", ".rodata", ".vectors", ".ARM.exidx", ".ARM.extab", ".glue", ".init", ".fini",
                           ".ctors", ".dtors", ".preinit_array", ".init_array", ".fini_array")):
            c[0] += size
        elif sec.startswith((".data", ".ramfunc")):
            c[0] += size
            c[1] += size
        elif sec.startswith(".bss") or sec == "COMMON":
            c[1] += size
    return {k: (v[0], v[1]) for k, v in sorted(comp.items(), key=lambda kv: (-kv[1][0], kv[0]))}


def size_table(b: DueBuild) -> str:
    s = b.sizes
    rows = [
        "| memory | bytes | of the Due's |",
        "|---|---|---|",
        f"| flash: code, constants, vectors (.text, .ARM.exidx) | {s.text + s.exidx:,} | |",
        f"| flash: initial values of .data | {s.data:,} | |",
        f"| **flash, total** (the .bin bossac writes) | **{s.flash:,}** | {s.flash / DUE_FLASH:.1%} of 512 KiB |",
        f"| SRAM, static: .data + .bss | {s.ram_static:,} | {s.ram_static / DUE_SRAM:.1%} of 96 KiB |",
        f"| stack, static worst case (call tree, -fstack-usage; an interrupt on top) | {s.stack_worst:,} | "
        f"{s.stack_worst / DUE_SRAM:.1%} of 96 KiB |",
        f"| stack, the main line's part of it (no interrupt) | {s.stack_main:,} | |",
        f"| SRAM left for stack and heap | {s.ram_free:,} | {s.ram_free / DUE_SRAM:.1%} |",
    ]
    return "\n".join(rows)


def component_table(b: DueBuild) -> str:
    rows = ["| component | flash | SRAM |", "|---|---|---|"]
    rows += [f"| {k} | {f:,} | {r:,} |" for k, (f, r) in components(b).items()]
    return "\n".join(rows)
