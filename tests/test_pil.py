"""Processor in the loop (issue 14): the board firmware built for the Due's Cortex-M3 and run in QEMU.

- the whole paper-sim and paper-sine sessions replayed on the Cortex-M3 give the PC build's
  outputs bit for bit, every field of every tick (the core's results do not depend on libm);
- a closed-loop session through the pty (``--controller qemu``) equals the FMU session;
- the faster division of m3/kaf_ddiv.c is IEEE division, bit for bit;
- the firmware fits the Due, and its most expensive tick takes at most half the Due's 1 ms tick (this
  build, in QEMU); docs/hil.md's size and timing table is generated from every source of the build;
- ``kafsim device emulate --target qemu`` serves the board and stops on SIGTERM.

Skipped, with the reason, where the Debian packages gcc-arm-none-eabi, libnewlib-arm-none-eabi or
qemu-system-arm are missing. A whole closed-loop session takes minutes in QEMU (its UART model
moves one byte per round trip between threads): make test runs 2 s of it, ``make pil-report``
the whole session.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from kafsim.hw_bridge import pil
from kafsim.hw_bridge import protocol as P

from .cli_helpers import REPO

pytestmark = [pytest.mark.integration,
              pytest.mark.skipif(pil.missing_tools() is not None, reason=pil.missing_tools() or "")]

sys.path.insert(0, str(REPO / "benchmarks"))
import pil_report  # noqa: E402


@pytest.fixture(scope="module")
def paper_sim():
    """The FMU session and its replay on the Cortex-M3 (shared by the tests below)."""
    sc, res, params, inputs = pil_report.fmu_session()
    return sc, res, params, inputs, pil.replay(pil.session_frames(params, inputs))


def test_whole_paper_sim_session_on_the_cortex_m3_is_bit_identical_to_the_pc(paper_sim):
    sc, res, params, inputs, rep = paper_sim
    # 66513 ticks: the start-up calibration (issue 13: 250 ticks at PWM 0) precedes the approach
    assert len(rep.ticks) == len(inputs) == res.steps == 66513
    assert np.array_equal(rep.ticks[:, 0], np.arange(len(inputs)))
    # every field of KafCtrlOutputs (doubles included) equals the PC build of the core at every tick
    assert pil_report.first_difference(rep.outputs, pil_report.host_outputs(params, inputs)) is None
    # what the board sent is what the controller FMU computed: PWM, status, phase, cycle exactly,
    # ref and torque_est as float32 (docs/protocol.md)
    acts = [P.decode_message(p) for p in P.FrameDecoder().feed(rep.replies)]
    acts = [a for a in acts if isinstance(a, P.Actuate)]
    assert len(acts) == len(inputs)
    log = res.log
    for name, got in (("status", [a.status for a in acts]), ("phase", [a.phase for a in acts]),
                      ("cycle", [a.cycle for a in acts])):
        assert np.array_equal(log.column(name), got), name
    assert np.array_equal(np.array([a.pwm for a in acts]), rep.outputs["pwm"])
    refs = np.array([a.ref for a in acts], dtype=np.float32)
    assert np.array_equal(refs, np.column_stack([log.column(f"ref_{j}") for j in
                                                 ("theta", "phi", "alpha", "psi")]).astype(np.float32))
    # every phase was visited (4: the start-up calibration), the session finished
    assert set(rep.ticks[:, 1]) == {0, 1, 2, 3, 4}
    assert acts[-1].phase == 3 and acts[-1].cycle == 3


def test_paper_sine_is_bit_identical_too_cos_does_not_come_from_libm():
    """Before the core had its own cos(), newlib's and glibc's first differed at tick 4017 of this
    session (the reference), and the PI integrators carried the difference on."""
    _, res, params, inputs = pil_report.fmu_session("paper-sine")
    rep = pil.replay(pil.session_frames(params, inputs))
    assert len(rep.ticks) == res.steps
    assert pil_report.first_difference(rep.outputs, pil_report.host_outputs(params, inputs)) is None


def test_first_difference_finds_a_changed_bit(paper_sim):
    *_, rep = paper_sim
    a = rep.outputs[:100].copy()
    b = a.copy()
    b["ref"][42, 1] = np.nextafter(b["ref"][42, 1], 1.0)
    assert pil_report.first_difference(a, a.copy()) is None
    k, field, *_ = pil_report.first_difference(a, b)
    assert (k, field) == (42, "ref")


def test_closed_loop_pil_session_through_the_pty_equals_the_fmu_session(paper_sim):
    from kafsim.hw_bridge.testing import same_rows_as_on_the_wire
    from kafsim.sessions import run_session
    sc, fmu, *_ = paper_sim
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_session(sc, controller="qemu", duration_s=2.0)
    assert res.error is None and res.steps == 2000, res.error
    assert same_rows_as_on_the_wire(fmu.log.data[:2000], res.log.data)
    ev = lambda r: [(e.t_ns, e.text) for e in r.events if e.t_ns < 2_000_000_000   # noqa: E731
                    and not e.text.startswith(("serial link", "session end"))]
    assert ev(res) == ev(fmu)
    link = [e.text for e in res.events if e.text.startswith("serial link")]
    assert link and link[0].startswith("serial link: 2000 ticks")


def test_faster_division_is_ieee_division_bit_for_bit(tmp_path):
    """m3/kaf_ddiv.c (integer arithmetic only) against the PC's hardware division."""
    src = tmp_path / "t.c"
    src.write_text(r"""
#include <stdint.h>
#include <stdio.h>
#include <string.h>
double __real___aeabi_ddiv(double a, double b) { return a / b; }
double kaf_ddiv(double a, double b);
static uint64_t s = 0x9E3779B97F4A7C15u;
static uint64_t rnd(void) { s ^= s << 13; s ^= s >> 7; s ^= s << 17; return s; }
int main(void) {
    long bad = 0, i;
    for (i = 0; i < 3000000; ++i) {
        uint64_t r1 = rnd(), r2 = rnd(), ua, ub;
        int ea, eb;
        double a, b, x, y;
        switch (i % 5) {   /* mantissas: random, near all-ones, near powers of two, short, one bit apart */
        case 1: r1 |= 0xFFFFFFFFFFF00u; break;
        case 2: r2 &= 0xFFu; break;
        case 3: r1 &= 0xFFFFF00000000000u; r2 &= 0xFFFFFFF000000000u; break;
        case 4: r2 = r1 ^ (1ull << (r2 % 52)); break;
        }
        ea = (i & 1) ? 1 + (int)(rnd() % 2046) : 1003 + (int)(rnd() % 40);
        eb = (i & 1) ? 1 + (int)(rnd() % 2046) : 1003 + (int)(rnd() % 40);
        ua = (r1 & 0x800FFFFFFFFFFFFFu) | ((uint64_t)ea << 52);
        ub = (r2 & 0x800FFFFFFFFFFFFFu) | ((uint64_t)eb << 52);
        memcpy(&a, &ua, 8); memcpy(&b, &ub, 8);
        x = a / b; y = kaf_ddiv(a, b);
        if (memcmp(&x, &y, 8) != 0) { if (bad++ < 5) printf("%a / %a: %a, not %a\n", a, b, y, x); }
    }
    printf("%ld\n", bad);
    return bad != 0;
}
""")
    exe = tmp_path / "t"
    subprocess.run(["cc", "-std=c99", "-O2", "-fno-fast-math", "-o", str(exe), str(src),
                    str(pil.M3_DIR / "kaf_ddiv.c")], check=True)
    proc = subprocess.run([str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == "0", proc.stdout


def test_firmware_fits_the_due(paper_sim):
    *_, rep = paper_sim
    build = pil.build_firmware("board")
    mem = pil.memory_report(build)
    assert 0 < mem.flash < pil.DUE_FLASH and 0 < mem.ram_static < pil.DUE_SRAM
    assert sum(f for f, _ in mem.by_component.values()) == pytest.approx(mem.flash, abs=256)
    assert "controller core (core/kaf_ctrl.c)" in mem.by_component
    assert 0 < rep.stack_bytes < mem.stack_reserved           # the stack paint saw the session's stack


def test_the_worst_tick_of_this_build_takes_at_most_half_the_dues_tick(paper_sim):
    """What docs/hil.md's timing table is for: the most expensive tick of the whole paper-sim session,
    on the firmware built from these sources and run in QEMU (instructions exact, -icount), times the
    highest cycles per instruction of its phase in a traced replay (a short session through every
    phase: pil_report.ALL_PHASES), within TICK_BUDGET_FRACTION of the Due's 1 ms tick. Exact counts
    are the generated block's business (next test), not this one's: a refactor that keeps the
    firmware within its budget passes."""
    *_, rep = paper_sim
    rows = pil_report.instruction_rows(rep)
    assert [r["name"] for r in rows] == list(pil_report.PHASES.values())    # every phase was run
    crow = pil_report.worst_tick_on_the_due(rows, *pil_report.all_phases_session())
    budget_us = pil_report.TICK_BUDGET_FRACTION * pil_report.TICK_S * 1e6
    worst = max(crow, key=lambda r: r["board_us"])
    print(f"\nworst tick: {worst['name']} tick {worst['worst_tick']}, {worst['board_max']:,.0f} instructions x CPI "
          f"{worst['cpi_buffered']:.2f} = {worst['board_us']:.0f} us of {budget_us:.0f} us")
    for r in crow:
        assert 1.0 < r["cpi_buffered"] <= r["cpi_worst"] < 5.0, r   # a trace of this phase was timed
        assert r["board_us"] <= budget_us, (r["name"], r["worst_tick"], r["board_max"], r["cpi_buffered"])


def test_the_doc_table_is_generated_from_a_build_of_these_sources():
    """docs/hil.md's size and timing block is generated (``make pil-report``): its header records the
    hash of its inputs (benchmarks/docblocks.py: the report, the modules it imports and the C, linker
    scripts and headers they name), and the freshness check (tests/test_docs_generated.py) fails when
    they change. That only means something if the inputs are every file the firmware is built from."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import docblocks
    b = docblocks.block("pil-report")
    assert b.kind == "measured" and b.command == "make pil-report"
    covered = {p.resolve() for files in docblocks.input_files(b.inputs).values() for p in files}
    for program in pil.PROGRAMS:
        missing = [str(p.relative_to(REPO)) for p in pil.build_inputs(program) if p.resolve() not in covered]
        assert not missing, f"the pil-report block's inputs miss what the {program} firmware is built from: {missing}"
    assert (REPO / "benchmarks" / "pil_report.py").resolve() in covered and Path(pil.__file__).resolve() in covered
    body = docblocks.read_blocks(REPO / b.doc)[b.id]
    assert docblocks.header_fields(body)["inputs"] == docblocks.inputs_digest(b.inputs), "run `make pil-report`"


def test_device_emulate_target_qemu_serves_the_board_and_stops_on_sigterm():
    from kafsim.hw_bridge.serial_slave import query_hello
    proc = subprocess.Popen([sys.executable, "-m", "kafsim.cli", "device", "emulate", "--target",
                             "qemu"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/"), proc.stderr.read() if proc.poll() is not None else port
        h = query_hello(port, timeout_s=0.5)
        assert h.name == "kafsim-qemu" and h.layout_hash == P.layout_hash()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=300)      # waits on a line-less exit: generous, not short
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "stopped on SIGTERM" in err
    assert not os.path.exists(f"/proc/{proc.pid}")


@pytest.mark.parametrize("script, why", [
    ("echo 'qemu-system-arm: -kernel: no such machine' >&2; exit 1", "it exited with status 1"),
    ("exec sleep 600", "it made no progress for 1 s"),
    ("while :; do :; done", "not within 3 s, although it kept running"),
    ("while :; do echo 'still booting'; sleep 0.01; done", "not within 3 s, although it kept")])
def test_a_qemu_that_does_not_boot_fails_with_the_reason_and_does_not_hang(tmp_path, script, why):
    """The boot waits on QEMU's progress (issue 21: a busy machine once took more than 20 s): it
    fails at once when QEMU exits (with what it said), after ``stall_s`` when it neither prints nor
    runs (stopped, hung), and at the overall deadline when it runs or prints but never boots."""
    fake = tmp_path / "qemu-system-arm"
    fake.write_text(f"#!/bin/sh\n{script}\n")
    fake.chmod(0o755)
    with pytest.raises(pil.PilError, match="QEMU did not boot the PIL firmware") as exc:
        pil.start_qemu_board(qemu=str(fake), stall_s=1.0, timeout=3.0)
    assert why in str(exc.value)
    if "exited" in why:
        assert "no such machine" in str(exc.value)             # what QEMU said comes with it
