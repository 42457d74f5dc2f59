"""Speed of the hardware bridge through a pty (the emulated board) or a real board.

1. Round-trip latency of one SENSORS -> ACTUATE exchange: the raw frames through the transport
   (``raw``), and a whole ``SerialControllerSlave.step`` (``step``: encoding, the exchange and
   decoding); median, p99 and max.
2. Ticks per second in lockstep: the slave in closed loop with the DC-motor plant, as fast as
   the link allows.
3. Paced 1 kHz mode of the slave alone (SerialControllerSlave(paced=True), closed loop with the
   small DC-motor plant): the share of ticks whose reply missed its 1 ms deadline, the ticks the
   board saw late (more than 1.5 ms after the previous one).
4. Real-time sessions (``kafsim run --realtime``, issue 14; target: at most 0.1 % of the 1 kHz
   deadlines missed over 60 s on a quiet 2-core machine): first the floor the machine itself sets
   (a paced loop in C that does nothing), then paper-sim with the controller FMU and with the
   emulated board (pacing, plant and exchange all in C: the step kernel), each ``--realtime-seconds``
   long: missed deadlines and how late the steps began (median, p99, max), and the CPU time the
   host took from this virtual machine meanwhile (steal, /proc/stat); ``--realtime-rounds`` times.

Prints its figures; asserts nothing (timing on a shared machine is not a test).

Usage::

    .venv/bin/python benchmarks/bench_bridge.py [--ticks 20000] [--paced-seconds 5] [--realtime-seconds 60]
                                                [--realtime-rounds 2]
                                                [--port PORT]

Without ``--port`` it starts the emulated board; with it, it measures that board (e.g. an
Arduino Due on /dev/ttyACM0: unpower the motor drivers first).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from kafsim.hw_bridge import protocol as P  # noqa: E402
from kafsim.hw_bridge.emulator import start_emulator  # noqa: E402
from kafsim.hw_bridge.serial_slave import INPUTS, OUTPUTS, SerialControllerSlave  # noqa: E402
from kafsim.hw_bridge.testing import DcMotorPlant  # noqa: E402

__all__ = ["raw_round_trips", "lockstep", "paced", "realtime_sessions", "main"]

DT = 1_000_000
#: a long session (stays in its ramps and dwells for any benchmark length)
PARAMS = {"n_cycles": 1000}


#: what main() printed (written into docs/hil.md with --write)
LINES: list[str] = []


def say(text: str) -> None:
    print(text, flush=True)
    LINES.append(text)


def _pct(x: np.ndarray) -> str:
    return (f"median {np.median(x) * 1e6:7.1f} us   p99 {np.percentile(x, 99) * 1e6:7.1f} us   "
            f"max {x.max() * 1e6:8.1f} us")


def raw_round_trips(port: str, n: int) -> np.ndarray:
    """Seconds per SENSORS -> ACTUATE exchange, frames built beforehand."""
    s = SerialControllerSlave("bench", port)
    s.setup(0, PARAMS)
    tr, dec = s._transport, P.FrameDecoder()
    frames = [P.encode_frame(P.Sensors(seq=k % 256, tick=k, enc=(0, 0, 0, 0), adc=(2069,) * 3).pack())
              for k in range(n)]
    out = np.empty(n)
    try:
        for k, frame in enumerate(frames):
            t0 = time.perf_counter()
            tr.send(frame)
            got = []
            deadline = time.monotonic() + 1.0
            while not got:
                got = dec.feed(tr.read(deadline))
            out[k] = time.perf_counter() - t0
    finally:
        s.terminate()
    return out


def lockstep(port: str, n: int, paced_mode: bool = False):
    """(seconds per step, wall time, slave) for n closed-loop ticks."""
    s = SerialControllerSlave("bench", port, paced=paced_mode)
    s.setup(0, PARAMS)
    s.bind([m for m, _ in INPUTS], [m for m, _ in OUTPUTS])
    plant = DcMotorPlant(PARAMS)
    steps = np.empty(n)
    t_start = time.perf_counter()
    try:
        for k in range(n):
            counts, codes = plant.sensors()
            s.set_inputs(counts + codes)
            t0 = time.perf_counter()
            s.step(k * DT, DT)
            if paced_mode:  # completion relative to the tick's scheduled start
                steps[k] = time.monotonic() - (s._pacer._head.w0_ns + k * DT) * 1e-9
            else:
                steps[k] = time.perf_counter() - t0
            plant.advance(s.get_outputs()[:3], 1e-3)
    finally:
        wall = time.perf_counter() - t_start
        s.terminate()
    return steps, wall, s


def paced(port: str, seconds: float):
    return lockstep(port, int(seconds * 1000), paced_mode=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000, help="lockstep ticks (default 20000)")
    ap.add_argument("--paced-seconds", type=float, default=5.0, help="paced run length (default 5 s)")
    ap.add_argument("--realtime-seconds", type=float, default=60.0,
                    help="length of each real-time session (default 60 s; 0 skips them)")
    ap.add_argument("--realtime-rounds", type=int, default=2,
                    help="rounds of the three real-time runs (default 2: the host's steal time varies)")
    ap.add_argument("--port", help="a real board's port (default: start the emulated board)")
    ap.add_argument("--write", action="store_true", help="write the figures into docs/hil.md (block bench-bridge)")
    args = ap.parse_args(argv)
    import docblocks
    machine = docblocks.machine_state()
    LINES.clear()
    say(f"bench_bridge: {platform.python_implementation()} {platform.python_version()}, "
          f"{os.cpu_count()} CPUs, {'board on ' + args.port if args.port else 'emulated board (pty)'}")
    emu = None if args.port else start_emulator()
    port = args.port or emu.port
    try:
        steps, wall, s = lockstep(port, args.ticks)
        raw = raw_round_trips(port, min(args.ticks, 10000))
        say(f"round trip, raw frames ({len(raw)}):      {_pct(raw)}")
        say(f"round trip, slave.step ({len(steps)}):    {_pct(steps)}")
        say(f"lockstep with the plant:  {args.ticks / wall:8.0f} ticks/s  "
              f"({args.ticks} ticks in {wall:.2f} s; {s.retried_frames} retried frames)")
        steps, wall, s = paced(port, args.paced_seconds)
        n = len(steps)
        say(f"paced 1 kHz ({n} ticks, {wall:.2f} s): {s.missed_deadlines} missed deadlines "
              f"({100 * s.missed_deadlines / n:.2f} %), {s.late_ticks} ticks late at the board "
              f"({100 * s.late_ticks / n:.2f} %)")
        say(f"  reply after the tick's start: {_pct(steps)}")
    finally:
        if emu:
            emu.stop()
    if args.realtime_seconds > 0:
        realtime_sessions(args.realtime_seconds, args.port, args.realtime_rounds)
    if args.write:
        path = docblocks.write_block("bench-bridge", "```\n" + "\n".join(LINES) + "\n```", machine)
        print(f"wrote {path.relative_to(docblocks.REPO)}")
    return 0


def _rt_line(what: str, st: dict, steal: float | None = None) -> str:
    late = st["late_us"]
    return (f"{what:44s} {st['ticks']:6d} ticks, {st['missed']:5d} missed ({100 * st['missed_fraction']:.3f} %), "
            f"late start median {late['median']:.0f} us, p99 {late['p99']:.0f} us, max {late['max']:.0f} us"
            + ("" if steal is None else f", host steal {steal:.0f} ms"))


def realtime_sessions(seconds: float, port: str | None = None, rounds: int = 1) -> list[dict]:
    """The real-time figures, ``rounds`` times: the machine's floor, then paper-sim --realtime with
    the FMU and the board; each with the CPU time the host took from the machine meanwhile."""
    import warnings
    from docblocks import HostSteal, machine_state
    from kafsim.orchestrator.realtime import Pacer, enter_realtime, leave_realtime
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.sessions import run_session
    state, detail = machine_state()
    say(f"real-time sessions, {seconds:g} s each, {rounds} round(s) (machine {state}: {detail}); "
        "target: at most 0.1 % missed")
    sc = load_scenario("paper-sim")
    out = []
    for _ in range(rounds):
        got, why = enter_realtime()
        try:
            with HostSteal() as steal:
                floor = Pacer(1_000_000)
                floor.idle_run(int(seconds * 1000))
        finally:
            leave_realtime(got)
        row = {"floor": floor.stats()}
        say(_rt_line("floor: an idle paced loop in C", row["floor"], steal.ms)
            + ("" if not why else f"  [{why}]"))
        for controller in ("fmu", f"serial:{port}" if port else "emulator"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with HostSteal() as steal:
                    res = run_session(sc, controller=controller, duration_s=seconds, realtime=True)
            if res.error is not None:
                say(f"{controller}: {res.error}")
                continue
            row[controller] = res.realtime
            say(_rt_line(f"kafsim run --realtime --controller {controller}", res.realtime, steal.ms)
                + f"  ({res.kernel_steps} of {res.steps} steps in the C kernel)")
        out.append(row)
    return out


if __name__ == "__main__":
    sys.exit(main())
