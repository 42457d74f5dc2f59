"""Speed of the co-simulation: the default session through the orchestrator, with and without
quantisation and recording, against the same FMUs stepped by a minimal hand-written loop (raw
ctypes calls, the same quantisation C code) and by libcosimpy, all in this process.

Like with like: every run steps the same session over the same FMUs; each is timed twice, stepping
only and with start-up (loading, instantiating and initialising its FMUs), for all runs alike; per
run the fastest of ``--repeat`` interleaved repetitions counts; CPU time is reported too (it is
much less sensitive than wall time to other load on a shared machine).
Targets (issue 4 / 5): the orchestrator's own (Python) steps within 20 % of the minimal fmpy loop;
recording under 50 % extra. The step kernel's gain is its own ratio. A stricter baseline calls
the FMUs' C functions through raw ctypes. The "Python steps" rows are the same sessions with the
kernel off (``KAFSIM_STEP_KERNEL=0``), the reference implementation of the step order.
Usage: python benchmarks/bench_cosim.py [--seconds 60] [--repeat 3] [--json FILE] [--write-docs]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

from kafsim.fmus.rig import build_all
from kafsim.orchestrator.scenario import load_scenario
from kafsim.sessions import run_session
from kafsim.orchestrator.transforms import QuantisationConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docblocks import HostSteal, machine_state, write_block  # noqa: E402

J4 = ("theta", "phi", "alpha", "psi")
J3 = ("theta", "phi", "alpha")


def _timed(fn):
    """``(result, wall_s, cpu_s)`` of ``fn()``; CPU time is the whole process's (all threads)."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def orchestrator_run(seconds, quantised=True, record=False, kernel=True):
    """The default session through :func:`run_session`. Start-up = everything before the first
    step (FMU build check, loading, instantiation, initialisation, observers); stepping = the
    execution's own wall time plus closing the recording (the last chunk is part of the work)."""
    import os
    os.environ["KAFSIM_STEP_KERNEL"] = "1" if kernel else "0"
    sc = load_scenario("paper-sim")
    if not quantised:
        sc = sc.with_overrides(quantisation=QuantisationConfig(False, False, False))
    rec = None
    if record:
        from kafsim.sessions.recorder import open_recorder
        rec, _ = open_recorder(Path(tempfile.mkdtemp()) / "bench.mcap", sc)
    res, total, cpu_total = _timed(lambda: run_session(sc, duration_s=seconds, recorder=rec))
    close = cpu_close = 0.0
    if rec:
        _, close, cpu_close = _timed(rec.close)
    assert res.error is None, res.error
    return {"steps": res.steps, "setup_s": total - res.wall_s, "step_s": res.wall_s + close,
            "cpu_s": cpu_total + cpu_close}


def _open_pair(fmus):
    """The plant and controller FMUs, initialised with the default session's controller parameters."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from kafsim.fmus.board_io.model import BoardIO
    from kafsim.orchestrator.session import controller_parameters
    slaves = {}
    for name in ("KafPlant", "KafController"):
        md = read_model_description(str(fmus[name]))
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmus[name])), modelIdentifier=name, instanceName=name)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        vr = {v.name: v.valueReference for v in md.modelVariables}
        if name == "KafController":
            for k, v in controller_parameters(load_scenario("paper-sim")).items():
                (s.setReal if isinstance(v, float) else s.setInteger)([vr[k]], [v])
        s.exitInitializationMode()
        slaves[name] = (s, vr)
    return BoardIO(), slaves


def _close(slaves):
    for s, _ in slaves.values():
        s.terminate()
        s.freeInstance()


def minimal_loop(fmus, seconds):
    """The least a master can do: two FMUs, raw ctypes calls, quantisation in between."""
    (board, slaves), setup, cpu_setup = _timed(lambda: _open_pair(fmus))
    (p, pvr), (c, cvr) = slaves["KafPlant"], slaves["KafController"]
    U, D, I = ctypes.c_uint32, ctypes.c_double, ctypes.c_int32
    p_out = (U * 7)(*[pvr[f"encoder_shaft_{j}"] for j in J4] + [pvr[f"sensor_voltage_{j}"] for j in J3])
    p_in = (U * 3)(*[pvr[f"duty_{j}"] for j in J3])
    c_in = (U * 7)(*[cvr[f"encoder_count_{j}"] for j in J4] + [cvr[f"adc_code_{j}"] for j in J3])
    c_out = (U * 3)(*[cvr[f"pwm_{j}"] for j in J3])
    y, duty, counts, pwm = (D * 7)(), (D * 3)(), (I * 7)(), (I * 3)()
    pc, cc = p.component, c.component
    pl, cl = p.dll, c.dll
    n = int(round(seconds * 1000))

    def loop():
        for k in range(n):
            t = k * 1e-3
            pl.fmi2GetReal(pc, p_out, 7, y)
            cnt, codes = board.sample(y[:4], y[4:])
            counts[:] = cnt + codes
            cl.fmi2SetInteger(cc, c_in, 7, counts)
            cl.fmi2DoStep(cc, D(t), D(1e-3), 1)
            cl.fmi2GetInteger(cc, c_out, 3, pwm)
            duty[:] = board.actuate(pwm)
            pl.fmi2SetReal(pc, p_in, 3, duty)
            pl.fmi2DoStep(pc, D(t), D(1e-3), 1)
    _, wall, cpu = _timed(loop)
    _close(slaves)
    return {"steps": n, "setup_s": setup, "step_s": wall, "cpu_s": cpu_setup + cpu}


def fmpy_loop(fmus, seconds):
    """The minimal hand-written loop through fmpy's own API (setReal/doStep/getReal), as issue 4 asks."""
    (board, slaves), setup, cpu_setup = _timed(lambda: _open_pair(fmus))
    (p, pvr), (c, cvr) = slaves["KafPlant"], slaves["KafController"]
    p_out = [pvr[f"encoder_shaft_{j}"] for j in J4] + [pvr[f"sensor_voltage_{j}"] for j in J3]
    p_in = [pvr[f"duty_{j}"] for j in J3]
    c_in = [cvr[f"encoder_count_{j}"] for j in J4] + [cvr[f"adc_code_{j}"] for j in J3]
    c_out = [cvr[f"pwm_{j}"] for j in J3]
    n = int(round(seconds * 1000))

    def loop():
        for k in range(n):
            t = k * 1e-3
            y = p.getReal(p_out)
            c.setInteger(c_in, board.sample7(y))
            c.doStep(t, 1e-3)
            p.setReal(p_in, board.actuate(c.getInteger(c_out)))
            p.doStep(t, 1e-3)
    _, wall, cpu = _timed(loop)
    _close(slaves)
    return {"steps": n, "setup_s": setup, "step_s": wall, "cpu_s": cpu_setup + cpu}


def libcosim_run(fmus, seconds, one_cpu=False):
    """libcosimpy on KafRig.ssp. Start-up = loading the SSP (unzip, instantiate, initialise the three
    FMUs), as for the other runs; stepping = ``simulate_until``.

    libcosim steps its slaves on a pool of worker threads and hands every step to them. Across two
    CPUs of this machine that hand-over costs tens of microseconds a step (the worker is woken on the
    other CPU), more than the FMUs' own work, and less when the other CPU is busy anyway, which is
    why libcosim looked 10x slower than the orchestrator on a quiet machine and 2-3x under load.
    ``one_cpu`` pins the execution (its worker threads inherit the mask at creation) to one CPU,
    the resources of the single-threaded orchestrator: the like-for-like comparison."""
    import os
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    mask = os.sched_getaffinity(0)
    if one_cpu:
        os.sched_setaffinity(0, {min(mask)})
    try:
        ex, setup, cpu_setup = _timed(lambda: CosimExecution.from_ssp_file(str(fmus["KafRig"]), step_size=1_000_000))
        ok, wall, cpu = _timed(lambda: ex.simulate_until(target_time=int(seconds * 1e9)))
        del ex
    finally:
        os.sched_setaffinity(0, mask)
    assert ok
    return {"steps": int(seconds * 1000), "setup_s": setup, "step_s": wall, "cpu_s": cpu_setup + cpu}


RUN_NAMES = {
    "kernel": "orchestrator, quantised (C step kernel)",
    "ideal": "orchestrator, ideal (no quantisation)",
    "kernel_rec": "orchestrator, quantised + MCAP recording",
    "python": "orchestrator, Python steps, quantised",
    "python_rec": "orchestrator, Python steps + MCAP recording",
    "fmpy": "minimal fmpy loop (2 FMUs, fmpy API)",
    "ctypes": "minimal raw-ctypes loop (2 FMUs)",
    "libcosim": "libcosimpy, KafRig.ssp (3 FMUs), its worker threads on both CPUs",
    "libcosim_1cpu": "libcosimpy, KafRig.ssp (3 FMUs), pinned to one CPU",
}


def measure(seconds: float, repeat: int) -> dict:
    """Every run ``repeat`` times (interleaved, so a burst of load hits all alike); per run the
    repetition with the smallest stepping time counts."""
    fmus = build_all()
    orchestrator_run(2.0)   # warm-up (imports, builds)
    fns = {"kernel": lambda: orchestrator_run(seconds), "ideal": lambda: orchestrator_run(seconds, quantised=False),
           "kernel_rec": lambda: orchestrator_run(seconds, record=True),
           "python": lambda: orchestrator_run(seconds, kernel=False),
           "python_rec": lambda: orchestrator_run(seconds, record=True, kernel=False),
           "fmpy": lambda: fmpy_loop(fmus, seconds), "ctypes": lambda: minimal_loop(fmus, seconds),
           "libcosim": lambda: libcosim_run(fmus, seconds),
           "libcosim_1cpu": lambda: libcosim_run(fmus, seconds, one_cpu=True)}
    best: dict = {}
    for _ in range(repeat):
        for key, fn in fns.items():
            r = fn()
            if key not in best or r["step_s"] < best[key]["step_s"]:
                best[key] = r
    return best


def ratios(runs: dict) -> dict:
    """Per-step ratios, each between runs that do the same work (same session, same FMUs)."""
    step = {k: v["step_s"] / v["steps"] for k, v in runs.items()}
    total = {k: (v["setup_s"] + v["step_s"]) / v["steps"] for k, v in runs.items()}
    cpu = {k: v["cpu_s"] / v["steps"] for k, v in runs.items()}
    return {
        # issue 4's target: the orchestrator's own steps (Python, the reference) against the minimal fmpy loop
        "python_steps_overhead_over_fmpy_loop": step["python"] / step["fmpy"] - 1.0,
        "python_steps_overhead_over_ctypes_loop": step["python"] / step["ctypes"] - 1.0,
        "kernel_speedup_over_python_steps": step["python"] / step["kernel"],
        "kernel_speedup_over_fmpy_loop": step["fmpy"] / step["kernel"],
        "recording_extra": step["kernel_rec"] / step["kernel"] - 1.0,
        "recording_extra_python_steps": step["python_rec"] / step["python"] - 1.0,
        "libcosim_over_kernel_stepping": step["libcosim"] / step["kernel"],
        "libcosim_over_kernel_with_startup": total["libcosim"] / total["kernel"],
        "libcosim_over_kernel_cpu": cpu["libcosim"] / cpu["kernel"],
        "libcosim_1cpu_over_kernel_stepping": step["libcosim_1cpu"] / step["kernel"],
        "libcosim_1cpu_over_kernel_with_startup": total["libcosim_1cpu"] / total["kernel"],
        "libcosim_1cpu_over_python_steps_stepping": step["libcosim_1cpu"] / step["python"],
    }


def report(runs: dict, r: dict, seconds: float) -> str:
    lines = [f"Default session (paper-sim, subject 2), {seconds:g} s of simulated time, 1 ms ticks; per run the fastest "
             "of the repetitions. *stepping* counts the steps only; *with start-up* adds loading, instantiating "
             "and initialising the FMUs, for every run alike.", "",
             "| run | x real time, stepping | x real time, with start-up | start-up (s) | CPU s per simulated s |",
             "|---|---|---|---|---|"]
    for key, name in RUN_NAMES.items():
        v = runs[key]
        sim = v["steps"] * 1e-3
        lines.append(f"| {name} | {sim / v['step_s']:.1f} | {sim / (v['setup_s'] + v['step_s']):.1f} | "
                     f"{v['setup_s']:.3f} | {v['cpu_s'] / sim:.4f} |")
    lines += ["", "| ratio (per step, same work) | value | target |", "|---|---|---|",
              f"| orchestrator's Python steps over the minimal fmpy loop | "
              f"{100 * r['python_steps_overhead_over_fmpy_loop']:+.0f} % | < +20 % (issue 4) |",
              f"| orchestrator's Python steps over the raw-ctypes loop | "
              f"{100 * r['python_steps_overhead_over_ctypes_loop']:+.0f} % | - |",
              f"| step kernel speed-up over the Python steps | {r['kernel_speedup_over_python_steps']:.2f}x | - |",
              f"| step kernel speed-up over the minimal fmpy loop | {r['kernel_speedup_over_fmpy_loop']:.2f}x | - |",
              f"| MCAP recording extra (kernel) | {100 * r['recording_extra']:+.0f} % | < +50 % (issue 5) |",
              f"| MCAP recording extra (Python steps) | {100 * r['recording_extra_python_steps']:+.0f} % | - |",
              f"| libcosimpy on one CPU / kernel, stepping | {r['libcosim_1cpu_over_kernel_stepping']:.2f}x | - |",
              f"| libcosimpy on one CPU / kernel, with start-up | {r['libcosim_1cpu_over_kernel_with_startup']:.2f}x | - |",
              f"| libcosimpy on one CPU / Python steps, stepping | {r['libcosim_1cpu_over_python_steps_stepping']:.2f}x | - |",
              f"| libcosimpy on both CPUs / kernel, stepping (wall) | {r['libcosim_over_kernel_stepping']:.2f}x | - |",
              f"| libcosimpy on both CPUs / kernel, CPU time of the process | {r['libcosim_over_kernel_cpu']:.2f}x | - |",
              "",
              "libcosim hands every step to worker threads; on two CPUs each hand-over wakes a thread on the other "
              "CPU, which costs this machine tens of microseconds a step, more than the FMUs' work, and less when "
              "the other CPU is busy anyway (a loaded machine). Pinned to one CPU (the resources of the "
              "single-threaded orchestrator) it does the same work without that cost: the like-for-like row."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration; the fastest counts")
    ap.add_argument("--json")
    ap.add_argument("--write-docs", action="store_true",
                    help="write the tables into docs/cosimulation.md and the speed line of README.md")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    machine = machine_state()
    with HostSteal() as steal:
        runs = measure(args.seconds, args.repeat)
    r = ratios(runs)
    text = report(runs, r, args.seconds)
    if steal.ms is not None:
        text += "\n\n" + steal.sentence("while these runs were measured")[:-1] + (
            ": a run that loses a slice shows it as a slower repetition.")
    print(f"machine: {machine[0]} ({machine[1]})\n{text}")
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": runs, "ratios": r, "machine": machine}, indent=2))
    if args.write_docs:
        write_block("cosim-speed", text, machine)
        k, rec = runs["kernel"], runs["kernel_rec"]
        write_block("readme-speed", (
            f"- The default {args.seconds:g} s session runs at {k['steps'] * 1e-3 / k['step_s']:.0f}x real time "
            f"({rec['steps'] * 1e-3 / rec['step_s']:.0f}x while writing its MCAP recording): the orchestrator "
            f"steps systems of FMUs in a C step kernel that is bit-identical to its Python reference "
            f"(docs/cosimulation.md, which also compares it with fmpy and libcosimpy loops over the same FMUs)."),
            machine)


if __name__ == "__main__":
    main()
