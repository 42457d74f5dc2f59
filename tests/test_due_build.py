"""The Arduino Due firmware compiled and linked against the real Arduino SAM core (issue 27).

Runs where ``KAFSIM_SAM_CORE`` names the core (CI: .ci/run points it at the vendored copy) and the
ARM cross compiler is installed; skipped with the reason elsewhere. docs/hil.md, "Build and flash
the Due".
"""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from kafsim.hw_bridge import due_build as D
from kafsim.hw_bridge import pil

REPO = Path(__file__).resolve().parent.parent
CORE = os.environ.get(D.SAM_CORE_ENV)
needs_core = pytest.mark.skipif(
    not CORE, reason=f"{D.SAM_CORE_ENV} is not set: it names the Arduino SAM core's folder (CI sets it; "
                     "docs/hil.md, 'Build and flash the Due')")
needs_tools = pytest.mark.skipif(D.missing_tools() is not None, reason=str(D.missing_tools()))


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    if not CORE:
        pytest.skip(f"{D.SAM_CORE_ENV} is not set")
    if D.missing_tools():
        pytest.skip(D.missing_tools())
    return D.build_due(CORE, tmp_path_factory.mktemp("due"))


def _nm(path: Path) -> dict[str, tuple[int, int, str]]:
    """name -> (address, size, type) of the defined symbols with a size."""
    out = subprocess.run(["arm-none-eabi-nm", "-S", "--defined-only", str(path)], capture_output=True,
                         text=True, check=True).stdout
    syms = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4:
            syms[parts[3]] = (int(parts[0], 16), int(parts[1], 16), parts[2])
    return syms


@needs_core
@needs_tools
def test_fits_the_due(build):
    s = build.sizes
    assert build.elf.is_file() and build.map.is_file() and build.bin.is_file()
    assert 0 < s.flash <= D.DUE_FLASH == 512 * 1024
    assert 0 < s.ram_static and s.ram_static + s.stack_worst <= D.DUE_SRAM == 96 * 1024
    # the stack bound covers the controller step called from the protocol, below the sketch's loop()
    chain = [f.replace(" (tail call)", "") for f in s.stack_path]
    assert chain[:4] == ["Reset_Handler", "main", "loop", "kaf_sketch_loop"], chain
    assert "(interrupt)" in chain and s.stack_worst >= 1000
    # the .bin is the flash image bossac writes: as long as the flash figure, starting with the vector
    # table (initial stack pointer at the top of the Due's 96 KiB SRAM, then the reset handler)
    image = build.bin.read_bytes()
    assert len(image) == s.flash
    sp, reset = struct.unpack_from("<II", image)
    syms = _nm(build.elf)
    assert sp == 0x20070000 + 96 * 1024
    assert reset == syms["Reset_Handler"][0] | 1


@needs_tools
def test_stack_bound_covers_the_stack_measured_in_qemu():
    """The static stack bound's method, applied to the processor-in-the-loop replay firmware (the same
    core objects), lies above the stack that firmware's paint measures over a session's start and
    600 ticks on the emulated Cortex-M3 -- and not far above (the bound follows the real deepest path:
    CONFIG/START -> kaf_ctrl_init -> derive)."""
    import numpy as np
    if pil.missing_tools():
        pytest.skip(pil.missing_tools())
    inputs = np.tile(np.array([[0, 0, 0, 0, 2048, 2048, 2048]]), (600, 1))
    r = pil.replay(pil.session_frames({"check_encoder_stuck": 0, "check_tracking": 0}, inputs))
    _, path, main_line = D.stack_bound(r.build.elf, r.build.dir)
    assert r.stack_bytes > 500
    assert r.stack_bytes <= main_line <= 1.5 * r.stack_bytes, (r.stack_bytes, main_line, path)
    assert "derive" in path


@needs_core
@needs_tools
def test_core_objects_are_the_qemu_builds(build):
    """The controller core, the protocol and the division are compiled with the PIL's flags: their
    objects are the ones the processor-in-the-loop runs (a digest of code, data and relocations),
    and the ELF holds their functions with the sizes they have in those objects."""
    if pil.missing_tools():
        pytest.skip(pil.missing_tools())
    qemu = pil.build_firmware("board")
    elf = _nm(build.elf)
    qemu_elf = _nm(qemu.elf)
    mapping = build.map.read_text()
    for src in D.CORE_OBJECTS:
        due_obj = build.objects[src.name]
        assert D.core_object_digest(due_obj) == D.core_object_digest(qemu.dir / (src.stem + ".o")), src.name
        funcs = {n: v for n, v in _nm(due_obj).items() if v[2] in "Tt" and v[1] > 0}
        kept = [n for n in funcs if n in elf]
        assert kept, src.name
        for n in kept:
            assert elf[n][1] == funcs[n][1], (src.name, n)
            if n in qemu_elf:
                assert qemu_elf[n][1] == elf[n][1], (src.name, n)
        # the linked sections come from this very object
        assert re.search(rf"\.text\.\w+\s+0x[0-9a-f]+\s+0x[0-9a-f]+ {re.escape(str(due_obj))}\n", mapping)
    for n in ("kaf_board_init", "kaf_board_rx", "kaf_board_poll", "kaf_ctrl_init", "kaf_ctrl_step",
              "__wrap___aeabi_ddiv", "kaf_hal_init", "kaf_hal_set_pwm", "setup", "loop"):
        assert n in elf, n


@needs_core
@needs_tools
def test_platform_flags_give_the_same_core_code(build, tmp_path):
    """platform.txt's own C recipe (what arduino-cli uses for a sketch folder) compiles the core to
    the same code and data as the PIL's flags: the Arduino IDE's build of the sketch holds it too."""
    core = D.find_core(CORE)
    for src in D.CORE_OBJECTS:
        obj = tmp_path / (src.stem + ".o")
        subprocess.run(D.platform_c_command(core, src, obj), check=True, capture_output=True)
        assert D.core_object_digest(obj) == D.core_object_digest(build.objects[src.name]), src.name


@needs_core
@needs_tools
def test_unresolved_symbol_fails_the_link(tmp_path):
    # a live call of a function nobody defines: serialEvent() is the core's weak hook, which
    # loop()'s caller runs (an unreferenced function would be dropped by --gc-sections, and its
    # undefined reference with it)
    bad = tmp_path / "kaf_missing.cpp"
    bad.write_text('extern "C" int kaf_no_such_function(int);\n'
                   "void serialEvent() { kaf_no_such_function(1); }\n")
    with pytest.raises(D.DueBuildError, match="undefined reference to `kaf_no_such_function'"):
        D.build_due(CORE, tmp_path / "out", extra_sources=(bad,))
    assert not (tmp_path / "out" / f"{D.PROJECT}.elf").exists()


@needs_core
@needs_tools
def test_warning_in_kafsim_code_fails(tmp_path):
    bad = tmp_path / "kaf_warn.c"
    bad.write_text("int kaf_warn(int x) { int unused; return x; }\n")
    with pytest.raises(D.DueBuildError, match=r"(?s)warnings in kafsim.s code.*unused variable"):
        D.build_due(CORE, tmp_path / "out", extra_sources=(bad,))


@needs_core
@needs_tools
def test_doc_block_is_this_build(build):
    """docs/hil.md's pinned size table equals a fresh build's, for the compiler and core it names."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import docblocks
    import due_report
    body = docblocks.read_blocks(REPO / "docs" / "hil.md")[due_report.BLOCK]
    text = body.split("\n", 1)[1].strip()
    fresh = due_report.render(build)
    first, first_fresh = text.split("\n", 1)[0], fresh.split("\n", 1)[0]
    if first != first_fresh:
        pytest.skip(f"docs/hil.md's table is of another compiler or core: {first!r}, here {first_fresh!r}")
    assert text == fresh.strip()


def _cli(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "kafsim.cli", "device", "build", *args],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=600)


def test_without_a_core_says_what_to_get(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != D.SAM_CORE_ENV}
    r = _cli("--target", "due", "--out", str(tmp_path / "out"), env=env)
    assert r.returncode == 2, r.stderr
    assert "Arduino SAM core" in r.stderr and D.SAM_CORE_ENV in r.stderr and "--core" in r.stderr
    assert D.VENDORED_CORE["commit"][:12] in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()
    r = _cli("--core", str(tmp_path), "--out", str(tmp_path / "out"), env=env)
    assert r.returncode == 2 and "--core" in r.stderr and "platform.txt" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


@needs_core
@needs_tools
def test_cli_build(tmp_path):
    r = _cli("--target", "due", "--core", CORE, "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    for name in (f"{D.PROJECT}.elf", f"{D.PROJECT}.bin", f"{D.PROJECT}.map"):
        assert (tmp_path / "out" / name).is_file()
    assert "flash, total" in r.stdout and "bossac" in r.stdout
