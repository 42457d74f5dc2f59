"""Integration error and speed of the plant's integrator, side by side, for the default session.

The plant FMU splits each communication step into equal sub-steps of at most ``max_substep``
(default 1 ms) of its integrator (``integrator`` 0: exponential RK4, the motor currents' R/L
decay exact; 1: classical RK4). This script measures what the choice costs and gains:

1. **Error along the default session.** The default session (``paper-sim``, subject 2, 66 s) is
   run once; its PWM duties, tick by tick, are then replayed open loop through each candidate
   integrator and through a fine reference (classical RK4, 64 sub-steps per 1 ms tick). The worst
   angle error over all four joints and the whole session is the figure (target: at most 1e-3 deg,
   1/450 of an encoder count). Replaying the duties isolates the integration error: in closed
   loop a 1e-6 deg difference can move an encoder edge by a tick and the loops then diverge by
   quantisation, not by integration.
2. **Speed.** The same default session, run by the orchestrator (C step kernel, no recording) with
   the candidate's plant parameters: real-time factor (fastest of ``--repeat`` interleaved rounds: every
   candidate runs once per round, so a change of load hits all alike).
3. **Any communication step.** The session's duties held over steps of 1e-4 .. 1 s (the duty at
   the start of each step), the FMU's default integrator with its automatic sub-steps against the
   fine reference on the same held input: the error table of docs/model.md.

Usage: python benchmarks/plant_integration_error.py [--repeat 3] [--write-docs]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from kafsim.fmus.plant.model import PlantModel, lib, plant_parameters

TICK = 1e-3
REF_SUBSTEPS = 64
TARGET_DEG = 1e-3
#: (label, plant FMU parameters): the candidates; the first is the previous default, the second the new one
CANDIDATES = [
    ("RK4, 4 sub-steps (before)", {"integrator": 1, "substeps": 4}),
    ("exponential RK4, 1 sub-step (default)", {"integrator": 0, "substeps": 1}),
    ("RK4, 1 sub-step", {"integrator": 1, "substeps": 1}),
    ("RK4, 2 sub-steps", {"integrator": 1, "substeps": 2}),
    ("exponential RK4, 2 sub-steps", {"integrator": 0, "substeps": 2}),
]
STEPS = (1e-4, 1e-3, 1e-2, 0.064, 0.1, 1.0)


def default_session(plant: dict | None = None):
    from kafsim.orchestrator.scenario import load_scenario
    from kafsim.sessions import run_session
    sc = load_scenario("paper-sim")
    if plant:
        sc = sc.with_overrides(plant={**sc.plant, **plant})
    res = run_session(sc)
    if res.error is not None:
        raise RuntimeError(res.error)
    return res


def session_voltages(model: PlantModel):
    """The default session's terminal voltages per tick (duty -> L298 output), and its length."""
    res = default_session()
    duty = res.log.columns(["duty_theta", "duty_phi", "duty_alpha"])
    return np.array([[model.driver_voltage(d) for d in row] for row in duty])


def replay(model, x0, V, h, substeps, method):
    x = x0.copy()
    xs = [x]
    for v in V:
        x = model.step(x, v, h, substeps, method=method)
        xs.append(x)
    return np.array(xs)


def errors(xs, ref):
    return (float(np.degrees(np.abs(xs[:, :4] - ref[:, :4]).max())),
            float(np.abs(xs[:, 8:] - ref[:, 8:]).max()))


def realtime_factors(candidates, repeat):
    """Real-time factor of each candidate: best of ``repeat`` rounds, each round running every
    candidate once (interleaved, so a change of the machine's load hits all of them alike)."""
    best = {label: math.inf for label, _ in candidates}
    steps = {}
    for _ in range(repeat):
        for label, plant in candidates:
            res = default_session(plant)
            best[label] = min(best[label], res.wall_s)
            steps[label] = res.steps
    return {label: steps[label] * TICK / best[label] for label in best}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="interleaved rounds of session runs; the fastest counts")
    ap.add_argument("--write-docs", action="store_true", help="write the tables into docs/model.md")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import docblocks
    machine = docblocks.machine_state()
    model = PlantModel(plant_parameters(2))
    x0 = model.consistent_state([0, 0, 0, 0])
    default_session()                       # warm-up: builds, imports
    V = session_voltages(model)
    ref = replay(model, x0, V, TICK, REF_SUBSTEPS, "rk4")
    print(f"default session: {len(V)} ticks; fine reference: classical RK4, {REF_SUBSTEPS} sub-steps per tick")
    print(f"machine: {machine[0]} ({machine[1]})")
    rows = []
    head = f"{'integrator':40s} {'worst angle err (deg)':>22s} {'worst current err (A)':>22s} {'x real time':>12s}"
    print(head)
    rtfs = realtime_factors(CANDIDATES, args.repeat)
    for label, plant in CANDIDATES:
        method = "rk4" if plant["integrator"] == 1 else "etdrk4"
        ea, ei = errors(replay(model, x0, V, TICK, plant["substeps"], method), ref)
        rtf = rtfs[label]
        rows.append((label, ea, ei, rtf))
        ok = "meets" if ea <= TARGET_DEG else "EXCEEDS"
        print(f"{label:40s} {ea:22.2e} {ei:22.2e} {rtf:12.0f}   error target <= {TARGET_DEG:g} deg: {ok}")
    step_rows = []
    max_sub = lib().kaf_plant_default_max_substep()
    print(f"\nany communication step (default integrator, sub-steps of at most {max_sub:g} s):")
    print(f"{'step (s)':>10s} {'sub-steps':>10s} {'worst angle err (deg)':>22s} {'worst current err (A)':>22s}")
    for H in STEPS:
        k = max(1, int(round(H / TICK)))
        Vh = V[::k] if H >= TICK else np.repeat(V, int(round(TICK / H)), axis=0)[:20000]
        n = lib().kaf_plant_substeps(H, max_sub, 1)
        xs = replay(model, x0, Vh, H, n, "etdrk4")
        rs = replay(model, x0, Vh, H, max(REF_SUBSTEPS, int(round(REF_SUBSTEPS * H / TICK))), "rk4")
        ea, ei = errors(xs, rs)
        step_rows.append((H, n, ea, ei, len(Vh)))
        print(f"{H:10g} {n:10d} {ea:22.2e} {ei:22.2e}")
    if args.write_docs:
        body = ["| integrator | worst angle error (deg) | worst current error (A) | default session, x real time |",
                "|---|---|---|---|"]
        body += [f"| {lab} | {ea:.1e} | {ei:.1e} | {rtf:.0f} |" for lab, ea, ei, rtf in rows]
        body += ["", f"Any communication step (default integrator, automatic sub-steps of at most {max_sub:g} s; "
                 "the session's duties held over each step, against classical RK4 with 64 sub-steps per ms "
                 "on the same input):", "",
                 "| communication step (s) | sub-steps | worst angle error (deg) | worst current error (A) |",
                 "|---|---|---|---|"]
        body += [f"| {H:g} | {n} | {ea:.1e} | {ei:.1e} |" for H, n, ea, ei, _ in step_rows]
        docblocks.write_block("plant-integration-error", "\n".join(body), machine)
        print("wrote docs/model.md")
    return rows, step_rows


if __name__ == "__main__":
    main()
