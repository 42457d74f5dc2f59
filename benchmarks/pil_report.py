"""Size and timing of the board firmware on the Arduino Due's CPU, by processor in the loop (QEMU).

``make pil-report`` runs this and rewrites the generated block ``pil-report`` of docs/hil.md:

1. the paper-sim session (subject 2) with the controller FMU: the controller's inputs of every tick;
2. the same inputs replayed into the board firmware on the emulated Cortex-M3 (``pil.replay``):
   every field of the controller's outputs compared bit for bit with the PC build of the core,
   and the instructions of every tick (QEMU ``-icount``), per phase; the same for paper-sine;
3. the whole paper-sim session in closed loop through the pty (``kafsim run --controller qemu``):
   equal to the FMU session, and its wall time (this part depends on the machine's load);
4. a traced replay of the first ``--trace-ticks`` ticks (every executed instruction): the cycles of
   each tick on the Due bounded with the Cortex-M3's instruction timings and the SAM3X8E's flash
   wait states (``pil.cycle_trace``), which gives the cycles-per-instruction assumption per phase;
5. flash and SRAM from the link map, the stack high-water mark (stack paint), the largest frames.

Usage::

    .venv/bin/python benchmarks/pil_report.py [--closed-loop-seconds S] [--trace-ticks N] [--no-write]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import docblocks  # noqa: E402

PHASES = {4: "calibration", 0: "approach", 1: "ramp", 2: "dwell", 3: "finished"}   # in session order
TICK_S = 1e-3
#: the firmware's target (issue 14; docs/hil.md, "What the 50 % target cost"): its most expensive
#: tick takes at most half of the Due's 1 ms tick at the documented CPI (flash buffers), leaving the
#: rest for the USB stack and the interrupts of the real board
TICK_BUDGET_FRACTION = 0.5
#: a short session that visits every phase (50 calibration ticks, a short approach, one ramp and
#: dwell, finished): 362 ticks, few enough for a traced replay in a test
ALL_PHASES = {"n_cycles": 1, "ramp_time": 0.1, "dwell_time": 0.02, "cal_time": 0.05, "rom_scale_start": 0.2}
INPUT_COLUMNS = [f"encoder_count_{j}" for j in ("theta", "phi", "alpha", "psi")] + \
                [f"adc_code_{j}" for j in ("theta", "phi", "alpha")]


def fmu_session(name: str = "paper-sim", subject: int = 2, duration_s: float | None = None):
    """(scenario, result, controller parameters, inputs n x 7) of an FMU session."""
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.orchestrator.session import controller_parameters
    from kafsim.sessions import run_session
    sc = load_scenario(name).with_overrides(subject=subject)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_session(sc, duration_s=duration_s)
    inputs = np.column_stack([res.log.column(c) for c in INPUT_COLUMNS]).astype(np.int64)
    return sc, res, controller_parameters(sc), inputs


def all_phases_session(subject: int = 2):
    """(controller parameters, inputs) of paper-sim with :data:`ALL_PHASES`: every phase in 362 ticks."""
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.orchestrator.session import controller_parameters
    from kafsim.sessions import run_session
    sc = load_scenario("paper-sim").with_overrides(subject=subject)
    sc = sc.with_overrides(controller={**sc.controller, **ALL_PHASES})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_session(sc)
    inputs = np.column_stack([res.log.column(c) for c in INPUT_COLUMNS]).astype(np.int64)
    return controller_parameters(sc), inputs


def worst_tick_on_the_due(rows: list[dict], params: dict, inputs) -> list[dict]:
    """:func:`cycle_rows` of ``rows`` (a replay's :func:`instruction_rows`) with the cycles per
    instruction of a traced replay of the session ``params``, ``inputs``."""
    from kafsim.hw_bridge import pil
    frames = pil.session_frames(params, inputs)
    trace = pil.cycle_trace(frames)
    phases = pil.replay(frames).ticks[:, 1]
    return cycle_rows(rows, trace, len(frames) - len(inputs) - 1, phases)


def host_outputs(params: dict, inputs) -> np.ndarray:
    """The PC build of the core (ctypes) stepped with ``inputs``: its outputs as pil.OUTPUT_DTYPE."""
    from kafsim.hw_bridge import pil
    from kafsim.fmus.controller.core_binding import ControllerCore
    core = ControllerCore(params)
    out = np.zeros(len(inputs), dtype=pil.OUTPUT_DTYPE)
    lib, state, cin, cout = core._lib, core._state, core._in, core._out
    size = pil.OUTPUT_DTYPE.itemsize
    buf = bytearray(size * len(inputs))
    for k, row in enumerate(np.asarray(inputs).tolist()):
        cin.enc_counts[:] = row[:4]
        cin.adc_codes[:] = row[4:]
        lib.kaf_ctrl_step(state, core._in_ref, core._out_ref)
        buf[k * size:(k + 1) * size] = bytes(cout)
    out[:] = np.frombuffer(bytes(buf), dtype=pil.OUTPUT_DTYPE)
    return out


def first_difference(a: np.ndarray, b: np.ndarray):
    """None if every field of every tick is bit-identical; else (tick, field, value a, value b)."""
    for name in a.dtype.names:
        x, y = np.ascontiguousarray(a[name]), np.ascontiguousarray(b[name])
        ne = (x.view(np.uint8).reshape(len(x), -1) != y.view(np.uint8).reshape(len(y), -1)).any(axis=1)
        if ne.any():
            k = int(np.argmax(ne))
            return k, name, x[k], y[k]
    return None


def instruction_rows(result) -> list[dict]:
    """Per phase: ticks, controller-step and whole-tick instructions (median, max, worst tick)."""
    rows = []
    phase = result.ticks[:, 1]
    step, board = result.step_instructions, result.board_instructions
    for p, name in PHASES.items():
        m = phase == p
        if not m.any():
            continue
        worst = int(result.ticks[m, 0][np.argmax(board[m])])
        rows.append({"phase": p, "name": name, "ticks": int(m.sum()), "step_median": float(np.median(step[m])),
                     "step_max": float(step[m].max()), "board_median": float(np.median(board[m])),
                     "board_max": float(board[m].max()), "worst_tick": worst})
    return rows


def instruction_table(rows: list[dict]) -> str:
    """The deterministic part of the timing table (tests/test_pil.py compares it with the doc)."""
    lines = ["| phase | ticks | controller step: median / max instructions | whole tick: median / max "
             "instructions | worst tick |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['ticks']:,} | {r['step_median']:,.0f} / {r['step_max']:,.0f} | "
                     f"{r['board_median']:,.0f} / {r['board_max']:,.0f} | {r['worst_tick']:,} |")
    return "\n".join(lines)


def memory_table(mem, stack_used: int, frames) -> str:
    from kafsim.hw_bridge import pil
    lines = ["| memory | bytes | of the Due's |", "|---|---|---|",
             f"| flash (code, constants, vectors, initial data) | {mem.flash:,} | {mem.flash_fraction:.1%} of "
             f"{pil.DUE_FLASH // 1024} KiB |",
             f"| SRAM, static (data + bss) | {mem.ram_static:,} | {mem.ram_fraction:.1%} of {pil.DUE_SRAM // 1024} KiB |",
             f"| stack, measured (paint, high-water mark over the replayed session) | {stack_used:,} | "
             f"{stack_used / pil.DUE_SRAM:.1%} (the linker keeps {mem.stack_reserved // 1024} KiB free) |", "",
             "| component | flash | SRAM |", "|---|---|---|"]
    for name, (fl, ram) in mem.by_component.items():
        lines.append(f"| {name} | {fl:,} | {ram:,} |")
    lines += ["", "Largest stack frames (GCC `-fstack-usage`): "
              + ", ".join(f"`{f}` {b} B" for f, b in frames) + "."]
    return "\n".join(lines)


def cycle_rows(rows, trace, frames_offset: int, traced_phases: np.ndarray) -> list[dict]:
    """Per phase: the highest cycles per instruction of the traced ticks (both bounds), applied to
    the phase's most expensive tick of the whole session."""
    from kafsim.hw_bridge import pil
    out = []
    n = len(traced_phases)
    ins = trace.instructions[frames_offset:frames_offset + n]
    worst = trace.cycles_worst[frames_offset:frames_offset + n] / ins
    buffered = trace.cycles_buffered[frames_offset:frames_offset + n] / ins
    for r in rows:
        m = traced_phases == r["phase"]
        if not m.any():   # not traced (finished: one tick); the highest CPI of any phase
            m = np.ones(n, bool)
        cb, cw = float(buffered[m].max()), float(worst[m].max())
        out.append({**r, "cpi_buffered": cb, "cpi_worst": cw,
                    "board_us": r["board_max"] * cb / pil.DUE_HZ * 1e6,
                    "board_us_worst": r["board_max"] * cw / pil.DUE_HZ * 1e6,
                    "step_us": r["step_max"] * cb / pil.DUE_HZ * 1e6,
                    "step_us_worst": r["step_max"] * cw / pil.DUE_HZ * 1e6})
    return out


def time_table(crow) -> str:
    lines = ["| phase | CPI (buffers / none) | controller step, worst tick | whole tick, worst tick | "
             "whole tick, no flash buffers |", "|---|---|---|---|---|"]
    for r in crow:
        lines.append(f"| {r['name']} | {r['cpi_buffered']:.2f} / {r['cpi_worst']:.2f} | {r['step_us']:.0f} us "
                     f"({r['step_us'] / 10:.0f} %) | **{r['board_us']:.0f} us ({r['board_us'] / 10:.0f} %)** | "
                     f"{r['board_us_worst']:.0f} us ({r['board_us_worst'] / 10:.0f} %) |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from kafsim.hw_bridge import pil
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--closed-loop-seconds", type=float, default=None,
                    help="closed-loop session length through the pty (default: the whole session)")
    ap.add_argument("--trace-ticks", type=int, default=10000,
                    help="ticks of the traced replay for the cycle bounds (default 10000: approach, dwell "
                         "and the first ramp)")
    ap.add_argument("--no-write", action="store_true", help="print, do not write docs/hil.md")
    args = ap.parse_args(argv)
    why = pil.missing_tools()
    if why:
        print(f"pil_report: {why}", file=sys.stderr)
        return 1
    machine = docblocks.machine_state()
    tools = pil.toolchain()
    print(f"pil_report: {tools['cc']}; {tools['qemu']}; machine {machine[0]} ({machine[1]})")

    sc, fmu, params, inputs = fmu_session()
    frames = pil.session_frames(params, inputs)
    rep = pil.replay(frames)
    diff = first_difference(rep.outputs, host_outputs(params, inputs))
    same = "every field of every tick bit-identical" if diff is None else \
        f"FIRST DIFFERENCE at tick {diff[0]} in {diff[1]}: {diff[2]!r} vs {diff[3]!r}"
    print(f"replay paper-sim: {len(rep.ticks)} ticks in {rep.wall_s:.1f} s; {same}")
    _, _, params_sine, inputs_sine = fmu_session("paper-sine")
    rep_sine = pil.replay(pil.session_frames(params_sine, inputs_sine))
    diff_sine = first_difference(rep_sine.outputs, host_outputs(params_sine, inputs_sine))
    same_sine = "every field of every tick bit-identical" if diff_sine is None else \
        f"FIRST DIFFERENCE at tick {diff_sine[0]} in {diff_sine[1]}: {diff_sine[2]!r} vs {diff_sine[3]!r}"
    print(f"replay paper-sine: {len(rep_sine.ticks)} ticks; {same_sine}")

    rows = instruction_rows(rep)
    print(instruction_table(rows))

    # closed loop through the pty
    from kafsim.sessions import run_session
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pil_res = run_session(sc, controller="qemu", duration_s=args.closed_loop_seconds)
    wall = time.perf_counter() - t0
    n = pil_res.steps
    from kafsim.hw_bridge.testing import same_rows_as_on_the_wire
    closed_same = pil_res.error is None and same_rows_as_on_the_wire(fmu.log.data[:n], pil_res.log.data[:n]) and \
        _events(fmu, n) == _events(pil_res, n)
    link = next((e.text for e in pil_res.events if e.text.startswith("serial link")), "")
    print(f"closed loop: {n} ticks in {wall:.0f} s ({n / wall:.0f} ticks/s), equal to the FMU: {closed_same}; {link}"
          + (f"; ENDED BY {pil_res.error}" if pil_res.error else f"; ended: {pil_res.stop_reason}"))

    # cycles
    k = min(args.trace_ticks, len(inputs))
    traced_frames = pil.session_frames(params, inputs[:k])
    t0 = time.perf_counter()
    trace = pil.cycle_trace(traced_frames)
    print(f"traced replay of {k} ticks in {time.perf_counter() - t0:.0f} s")
    offset = len(traced_frames) - k - 1
    crow = cycle_rows(rows, trace, offset, rep.ticks[:k, 1])
    print(time_table(crow))
    top = list(trace.by_function.items())[:8]
    per_tick = sum(trace.instructions[offset:offset + k])
    profile = ", ".join(f"`{f}` {100 * v / per_tick:.0f} %" for f, v in top)

    build = pil.build_firmware("board")
    mem = pil.memory_report(build)
    body = "\n".join([
        f"Toolchain: {tools['cc']}; {tools['qemu']}; `{pil.OPT}` (as arduino-cli builds the Due's sketch), "
        f"`-icount shift={pil.ICOUNT_SHIFT}`.",
        "",
        "**Equal to the PC build.** paper-sim (subject 2), the controller FMU's inputs of all "
        f"{len(rep.ticks):,} ticks replayed on the Cortex-M3: {same}. paper-sine (cos() in the reference), "
        f"{len(rep_sine.ticks):,} ticks: {same_sine}. "
        f"Closed loop through the pty (`--controller qemu`), {n:,} ticks: "
        + ("rows bit-identical to the FMU session (the float32 fields as on the wire) and the same events"
           if closed_same else f"**NOT equal to the FMU session** ({pil_res.error or pil_res.stop_reason})")
        + f"; {wall:.0f} s wall, {n / wall:.0f} ticks/s ({machine[0]} machine).",
        "",
        "**Instructions per tick** (QEMU `-icount`, exact to 10 instructions; the controller step alone, and the "
        "whole tick: decoding SENSORS, the step, encoding ACTUATE):",
        "",
        instruction_table(rows),
        "",
        f"**Time per tick on the Due** (84 MHz): the phase's most expensive tick times the highest cycles per "
        f"instruction of its traced ticks (first {k:,} ticks, every executed instruction timed with the "
        "Cortex-M3's worst-case instruction timings; flash waits of 5 cycles where the SAM3X8E's code and data "
        "buffers miss, or, in the last column, on every taken branch and literal load):",
        "",
        time_table(crow),
        "",
        f"Where the instructions go (traced ticks): {profile}.",
        "",
        memory_table(mem, max(rep.stack_bytes, 0), pil.stack_frames(build)),
    ])
    if args.no_write:
        print(body)
    else:
        path = docblocks.write_block("pil-report", body, machine)
        print(f"wrote {path.relative_to(docblocks.REPO)}")
    return 0


def _events(res, n):
    return [(e.t_ns, e.level, e.text) for e in res.events
            if not e.text.startswith(("serial link", "session end")) and e.t_ns < n * 1_000_000]


if __name__ == "__main__":
    sys.exit(main())
