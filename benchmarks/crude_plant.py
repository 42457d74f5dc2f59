"""docs/hil.md, "A first bench test": when the motor-model check trips against a crude plant, from a run.

    python benchmarks/crude_plant.py --write-docs      rewrite the block hil-crude-plant of docs/hil.md

The run is the controller core itself (the C the board, the FMU, the emulator and QEMU run) with
every parameter at its default, the ADC codes held at one value and a plain integrator for a plant:
theta, phi and alpha's counts are the rounded sum of 2e-4 counts per PWM unit of every tick so far,
psi's count stays 0. Deterministic: an ``exact`` block (tests/test_docs_generated.py renders it
again), and tests/test_protocol_conformance.py drives the emulated board with the documented plant
and expects the documented tick.
"""

from __future__ import annotations

import math
import sys

from kafsim.fmus.controller.params import DEFAULTS
from kafsim.fmus.controller.core_binding import STATUS, ControllerCore, trip_text

COMMAND = "python benchmarks/crude_plant.py --write-docs"
#: counts per PWM unit per tick, the same for theta, phi and alpha
GAIN = 2e-4
CODES = (2048, 2068, 2100)
ROUNDINGS = {"nearest (ties to even)": round, "floor": math.floor, "toward zero": math.trunc}
PHASES = {0: "approach", 1: "ramp", 2: "dwell", 3: "finished", 4: "calibration"}


def run(code: int, rounding=math.floor, max_ticks: int = 60_000) -> dict:
    """Tick by tick until the core trips (or max_ticks): the trip tick and what led to it."""
    core = ControllerCore()
    total = [0.0, 0.0, 0.0]
    enc = [0, 0, 0, 0]
    began = {}                                 # phase -> first tick of its first run
    for k in range(max_ticks):
        out = core.step(enc, [code] * 3)
        began.setdefault((out["phase"], out["cycle"]), k)
        if out["status"] & STATUS["TRIPPED"]:
            return {"tick": k, "text": trip_text(out["status"]), "phase": out["phase"], "cycle": out["cycle"],
                    "phase_began": began[(out["phase"], out["cycle"])], "began": began}
        for j in range(3):
            total[j] += GAIN * out["pwm"][j]
        enc = [rounding(t) for t in total] + [0]
    return {"tick": None, "began": began}


def block() -> str:
    tick_s, cal = DEFAULTS["tick_s"], DEFAULTS["cal_time"]
    cal_ticks = round(cal / tick_s)
    rows, first = [], None
    for code in CODES:
        by = {}
        for name, fn in ROUNDINGS.items():
            r = run(code, fn)
            key = (r["tick"], r.get("text"), r.get("phase"), r.get("cycle"), r.get("phase_began"))
            by.setdefault(key, []).append(name)
            first = first or r
        for (tick, text, phase, cycle, began), names in by.items():
            if tick is None:
                rows.append(f"| {code} | {', '.join(names)} | no trip | | | | |")
                continue
            where = (f"{'first ' if cycle == 0 else ''}{PHASES[phase]} (phase {phase}, cycle {cycle}), "
                     f"{(tick - began) * tick_s * 1e3:.0f} ms after it began at tick {began}")
            cause = text.removeprefix("safety trip: ").removesuffix("; PWM set to zero")
            rows.append(f"| {code} | {', '.join(names)} | {tick} | {tick * tick_s:.3f} s | "
                        f"{(tick - cal_ticks) * tick_s:.3f} s | {where} | {cause} |")
    b = first["began"]
    timeline = ", ".join(f"{PHASES[p]} from tick {k}" for (p, c), k in sorted(b.items(), key=lambda kv: kv[1]))
    return "\n".join([
        "A run of the controller core (the C the board runs) against the crudest plant: every parameter at its "
        f"default (the parameter table of docs/protocol.md: cpm, tick {tick_s * 1e3:g} ms, a {cal:g} s start-up "
        "calibration, every check on), the three ADC codes held at one value, and for theta, phi and alpha a plain "
        f"integrator, `count_j = R({GAIN:g} * (PWM_j of tick 0 + ... + PWM_j of tick k-1))` sent with tick k "
        "(0 at tick 0), `R` the rounding to an integer; psi's count stays 0 (it has no motor). Times are "
        f"`tick * tick_s` from the first tick (tick 0). The calibration is part of the session: its {cal_ticks} "
        f"ticks (PWM 0) come first, and the time after it is shown too. Ticks of the run: {timeline}.",
        "",
        "| ADC codes | rounding R | trips at tick | from the first tick | after the calibration | in | trip |",
        "|---|---|---|---|---|---|---|",
        *rows,
    ])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv != ["--write-docs"]:
        print(block())
        return 0
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
    import docblocks
    print(f"wrote {docblocks.write_block('hil-crude-plant', block())}: hil-crude-plant")
    return 0


if __name__ == "__main__":
    sys.exit(main())
