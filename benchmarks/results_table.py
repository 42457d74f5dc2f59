"""The results of docs/results.md and README.md, computed by the functions behind the CLI.

Each table is a generated block (benchmarks/docblocks.py):

- ``results-torques``: peak joint torques for the eq. 17 trajectory (``kafsim torques``'s
  :func:`compute_torques`, inverse dynamics), subjects 1-3;
- ``results-rms``: RMS tracking errors of whole sessions (``kafsim run``'s :func:`run_session` and
  :func:`summarise`) for the paper presets and subjects 1-3;
- ``results-phi-sizing``: the phi motor sizing scan (paper-sim-phi-motor with R/k);
- ``results-stuck``: detection latency of a stuck theta encoder over 20 fault times (pinned: 21
  fault sessions take too long for the freshness test, so the block records its inputs' hash);
- ``readme-results``: the headline figures of README.md, from the same sessions.

The first four and the last are deterministic (``exact``): tests/test_docs_generated.py renders
them again and compares. Timing figures live in benchmarks/bench_cosim.py. Usage::

    python benchmarks/results_table.py --write-docs      # about a minute
"""

from __future__ import annotations

import argparse
import functools
import sys
import warnings

import numpy as np

from docblocks import REPO, write_block

__all__ = ["torques_block", "rms_block", "phi_sizing_block", "stuck_block", "readme_results_block", "main"]

J3 = ("theta", "phi", "alpha")
#: (scenario, subject, quantisation) of the RMS table
RMS_RUNS = ([("paper-sim", s, True) for s in (1, 2, 3)] + [("paper-sim", 2, False)]
            + [("paper-experiment", s, True) for s in (1, 2, 3)]
            + [("paper-sim-compliant", s, True) for s in (1, 2, 3)]
            + [("paper-sim-phi-motor", s, True) for s in (1, 2, 3)])
#: divisors k of the catalogue phi motor's resistance in the sizing scan
PHI_SIZING_K = (1, 4, 8, 10, 12, 16)


def _bounds():
    from kafsim.orchestrator.session import PAPER_RMS_BOUNDS_DEG
    return PAPER_RMS_BOUNDS_DEG


@functools.lru_cache(maxsize=None)
def _summary(name_or_text: str, subject: int | None = None, quantised: bool = True) -> dict:
    """The run summary of a preset (or of scenario TOML text), as ``kafsim run --summary-json``."""
    from kafsim.orchestrator.scenario import load_scenario, parse_scenario
    from kafsim.orchestrator.session import summarise
    from kafsim.sessions import run_session
    from kafsim.orchestrator.transforms import QuantisationConfig
    sc = parse_scenario(name_or_text, "scan") if "\n" in name_or_text else load_scenario(name_or_text)
    if subject is not None:
        sc = sc.with_overrides(subject=subject)
    if not quantised:
        sc = sc.with_overrides(quantisation=QuantisationConfig(False, False, False, 0.0, sc.quantisation.seed))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_session(sc)
    if res.error is not None:
        raise SystemExit(f"{sc.name} subject {subject}: {res.error}")
    return summarise(res)


@functools.lru_cache(maxsize=None)
def _peak_torques(subject: int) -> dict:
    from kafsim.cli.commands.torques import compute_torques
    _, _, T = compute_torques(subject)
    return {k: float(np.abs(T[:, i]).max()) for i, k in enumerate(("T_theta", "T_phi", "T_alpha", "T_psi"))}


def _fmt_rms(rms: dict) -> str:
    return " | ".join(f"{rms[j]:.3f}{'' if rms[j] < _bounds()[j] else ' (!)'}" for j in J3)


def torques_block() -> str:
    lines = ["| subject | T_theta (N m) | T_phi | T_alpha | T_psi | paper T_theta |", "|---|---|---|---|---|---|"]
    for s in (1, 2, 3):
        p = _peak_torques(s)
        lines.append(f"| {s} | {p['T_theta']:.2f} | {p['T_phi']:.2f} | {p['T_alpha']:.2f} | {p['T_psi']:.2f} | "
                     f"{'about 29 (sec. 5.3)' if s == 2 else '-'} |")
    return "\n".join(lines)


def rms_block() -> str:
    lines = ["| scenario | subject | quantisation | theta | phi | alpha | peak T_theta (N m) | peak T_phi (N m) "
             "| phi reached (deg) |", "|---|---|---|---|---|---|---|---|---|",
             "| paper, Figure 11 (simulation) | 1-3 | - | < 1.5 | < 0.6 | < 0.6 | - | - | +-20 |",
             "| paper, experiment (sec. 5.3) | healthy | - | 3.2 | 0.8 | 1.8 | about 31 | - | +-20 |"]
    for name, s, quant in RMS_RUNS:
        r = _summary(name, s, quant)
        lo, hi = r["rom_deg"]["phi"]
        lines.append(f"| {name} | {s} | {'on' if quant else 'off (ideal)'} | {_fmt_rms(r['rms_deg'])} | "
                     f"{r['peak_torque_nm']['theta']:.1f} | {r['peak_torque_nm']['phi']:.1f} | {lo:.1f} .. {hi:.1f} |")
    lines += ["", "(!) = above the paper's Figure 11 bound."]
    return "\n".join(lines)


def _phi_motor_scan_text(k: int) -> str:
    from kafsim.fmus.plant.model import plant_parameters
    mo = plant_parameters(2).motor[1]
    R, L = mo.R / k, mo.L / k
    base = (REPO / "scenarios" / "paper-sim-phi-motor.toml").read_text()
    text = (base.replace("R_phi = 10.73", f"R_phi = {R!r}").replace("L_phi = 0.01073", f"L_phi = {L!r}")
            .replace("r_phi = 10.73", f"r_phi = {R!r}").replace("l_phi = 0.01073", f"l_phi = {L!r}"))
    if text.count(repr(R)) != 2 or text.count(repr(L)) != 2:
        raise SystemExit("scenarios/paper-sim-phi-motor.toml changed: update the sizing scan")
    return text


def phi_sizing_block() -> str:
    from kafsim.fmus.plant.model import plant_parameters
    d = plant_parameters(2)
    mo = d.motor[1]
    lines = ["Same Kt and 1:7.5 pinion, L/R kept; the controller's motor model set to the same motor. "
             "Stall torque at the joint = N Kt (supply - L298 drop) / R.", "",
             "| k | R_phi (ohm) | stall at joint (N m) | phi RMS (deg) | peak T_phi (N m) | phi reached (deg) |",
             "|---|---|---|---|---|---|"]
    for k in PHI_SIZING_K:
        R = mo.R / k
        r = _summary(_phi_motor_scan_text(k))
        lo, hi = r["rom_deg"]["phi"]
        stall = mo.N * mo.Kt * (d.supply_voltage - d.driver_drop) / R
        ok = "" if r["rms_deg"]["phi"] < _bounds()["phi"] else " (!)"
        lines.append(f"| {k} | {R:.2f} | {stall:.1f} | {r['rms_deg']['phi']:.3f}{ok} | "
                     f"{r['peak_torque_nm']['phi']:.1f} | {lo:.1f} .. {hi:.1f} |")
    return "\n".join(lines)


def _trip_latency_ms(summary: dict) -> float:
    inj = [e["t"] for e in summary["events"] if e["text"].startswith("fault injected")][0]
    trip = [e["t"] for e in summary["events"] if e["text"].startswith("safety trip")]
    return (trip[0] - inj) * 1e3 if trip else float("inf")


def stuck_block() -> str:
    base = (REPO / "scenarios" / "fault-stuck-encoder.toml").read_text()
    lat = sorted(_trip_latency_ms(_summary(base.replace("t_s = 12.0", f"t_s = {7.0 + 0.0137 * 37 * k / 2.0:.4f}")))
                 for k in range(20))       # spread over the first A->B ramp, not aligned with encoder counts
    fault = _summary("fault-stuck-encoder")
    return "\n".join([
        f"- scenario `fault-stuck-encoder` (fault at 12.000 s): trip after **{_trip_latency_ms(fault):.0f} ms**",
        f"- over 20 fault times (nominal plant): median {lat[10]:.0f} ms, min {lat[0]:.0f} ms, max {lat[-1]:.0f} ms; "
        f"under the datasheet tolerances, for every fault kind: docs/safety.md"])


def _range(values, digits=2) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.{digits}f}" if f"{lo:.{digits}f}" == f"{hi:.{digits}f}" else f"{lo:.{digits}f}-{hi:.{digits}f}"


def readme_results_block() -> str:
    t2 = _peak_torques(2)["T_theta"]
    sim = [_summary("paper-sim", s)["rms_deg"] for s in (1, 2, 3)]
    motor = [_summary("paper-sim-phi-motor", s)["rms_deg"] for s in (1, 2, 3)]
    compliant = [_summary("paper-sim-compliant", s)["rms_deg"] for s in (1, 2, 3)]
    b = _bounds()
    meets = all(r[j] < b[j] for r in sim for j in ("theta", "alpha"))
    return "\n".join([
        f"- The eq. 17 peak knee torque is {t2:.1f} N m for the Table 1 subject; the paper says \"about 29 N m\".",
        f"- With the paper's simulation gains (`paper-sim`), theta and alpha "
        f"{'meet' if meets else 'do NOT all meet'} Figure 11's RMS bounds for all three subjects "
        f"(theta {_range([r['theta'] for r in sim])} deg < {b['theta']}, alpha {_range([r['alpha'] for r in sim])} "
        f"deg < {b['alpha']}). **phi does not** ({_range([r['phi'] for r in sim])} deg against {b['phi']}): the phi "
        f"motor of sec. 5.1 is at full PWM and cannot hold the eq. 6 foot at +-20 deg (`kafsim run` marks it "
        f"motor-limited), and no gains can change that.",
        f"- With a phi motor sized for the foot (`paper-sim-phi-motor`, 1/12 of the resistance) the same gains "
        f"meet all three bounds for all three subjects (phi {_range([r['phi'] for r in motor])} deg), and so they "
        f"do with a compliant foot (`paper-sim-compliant`, phi {_range([r['phi'] for r in compliant])} deg)."])


#: block id -> renderer, in the order --write-docs writes them
RENDERERS = {"results-torques": torques_block, "results-rms": rms_block, "results-phi-sizing": phi_sizing_block,
             "results-stuck": stuck_block, "readme-results": readme_results_block}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write-docs", action="store_true", help="write the blocks into docs/results.md and README.md")
    ap.add_argument("blocks", nargs="*", metavar="BLOCK", help=f"only these blocks ({', '.join(RENDERERS)})")
    args = ap.parse_args(argv)
    for bid in args.blocks or RENDERERS:
        if bid not in RENDERERS:
            ap.error(f"unknown block {bid!r}: one of {', '.join(RENDERERS)}")
        body = RENDERERS[bid]()
        print(f"## {bid}\n{body}\n", flush=True)
        if args.write_docs:
            write_block(bid, body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
