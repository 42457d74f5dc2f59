"""``kafsim tune``: tune parameters (the PI gains) for a scenario's whole [sweep] population (issue 25).

Differential evolution (:func:`scipy.optimize.differential_evolution`, seeded, so a run is
reproducible) over the ``--vary KEY=LO:HI`` box minimises the worst (default) or the mean of one run
summary metric over every case of the scenario's [sweep] (subjects, tolerance draws, patient
models), subject to every [[expect]] of the scenario holding in every case. A candidate that breaks
an expectation anywhere scores :data:`PENALTY` per failed (case, expectation) on top of its metric, so
the search is drawn back into the feasible region and any feasible candidate beats any infeasible
one. The paper's values (the scenario as written) are one member of the first generation, so the
result is never worse than them when they are feasible.

Each generation's candidates x cases are one batch of sessions on the runner of ``kafsim sweep``
(local process pool or Dask); a progress line per generation.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kafsim.errors import InputError

__all__ = ["PENALTY", "parse_vary", "TuneResult", "tune", "gains_toml", "write_report"]

#: added to the objective per failed (case, expectation)
PENALTY = 1000.0


def parse_vary(specs, sc) -> list[tuple[str, float, float]]:
    """``KEY=LO:HI`` -> (key, lo, hi); each key a sweep key path whose LO and HI the scenario accepts."""
    from kafsim.orchestrator.sweep import case_of, set_key
    from kafsim.orchestrator.scenario import scenario_from_data
    if not specs:
        raise InputError("--vary", None, "at least one KEY=LO:HI, e.g. controller.kp_theta=50:300")
    out = []
    base = case_of(sc, 0).scenario.data if sc.sweep is not None else sc.data
    for spec in specs:
        key, eq, rng = spec.partition("=")
        lo_t, colon, hi_t = rng.partition(":")
        try:
            lo, hi = float(lo_t), float(hi_t)
        except ValueError:
            lo = hi = None
        if not eq or not colon or lo is None or not (math.isfinite(lo) and math.isfinite(hi)):
            raise InputError("--vary", spec, "KEY=LO:HI with numbers LO < HI, e.g. controller.kp_theta=50:300")
        if not lo < hi:
            raise InputError("--vary", spec, "LO < HI")
        if any(k == key for k, _, _ in out):
            raise InputError("--vary", spec, "each key once")
        for v in (lo, hi):
            try:
                scenario_from_data(set_key(base, key, v), sc.name)
            except InputError as exc:
                raise InputError("--vary", spec, exc.allowed, f"{exc.field} = {v:g}: {exc}") from None
        out.append((key, lo, hi))
    return out


def check_budget(budget, d: int) -> tuple[int, int]:
    """(scipy popsize, candidates per generation) for ``d`` parameters; InputError if ``budget`` is too small."""
    popsize = max(2, math.ceil(8 / d))               # >= 8 candidates per generation
    pop = popsize * d
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 2 * pop + 1:
        raise InputError("--budget", budget, f"at least {2 * pop + 1} candidates (the scenario's own values and "
                         f"two generations of {pop} for {d} parameter{'s' if d > 1 else ''})")
    return popsize, pop


def _check_metric(metric: str, sc) -> None:
    from kafsim.orchestrator.assessments import numeric_summary_paths
    paths = numeric_summary_paths(len(sc.faults))
    if metric not in paths:
        raise InputError("--minimize", metric, "a numeric run summary key, e.g. rms_deg.theta, "
                         "peak_current_a.theta (docs/cosimulation.md, The run summary)")


def _current(sc, key):
    """The value the scenario (with its presets) gives ``key``, or None."""
    from kafsim.orchestrator.session import controller_parameters, plant_parameters_for
    section, _, name = key.partition(".")
    if section == "controller":
        return controller_parameters(sc).get(name)
    if section == "plant":
        v = plant_parameters_for(sc).get(name)
        if v is None:
            from kafsim.fmus.plant.fmu import variables
            v = next((x.start for x in variables() if x.name == name), None)
        return v
    return None


@dataclass
class TuneResult:
    vary: list
    metric: str
    aggregate: str
    best_x: np.ndarray
    best_f: float
    paper_x: list                       #: the scenario's own values (None where it has none)
    paper_f: float | None
    per_case: list                      #: (index, label, paper metric, tuned metric, paper passed, tuned passed, failures)
    history: list = field(default_factory=list)   #: (evaluations, best objective so far) per generation
    evaluations: int = 0
    sessions: int = 0
    wall_s: float = 0.0
    feasible: bool = True
    message: str = ""
    seed: int = 0
    where: str = ""
    scenario: str = ""
    all_f: list = field(default_factory=list)


class _Population:
    """Runs candidates on every case of the population (one batch of sessions per generation)."""

    def __init__(self, sc, vary, metric, aggregate, runner, fmus, progress=None):
        from kafsim.orchestrator.sweep import expand
        self.sc, self.vary, self.metric, self.aggregate = sc, vary, metric, aggregate
        self.cases = expand(sc)
        self.runner, self.fmus = runner, fmus
        self.progress = progress
        self.evaluations = self.sessions = 0
        self.best = (math.inf, None, None)      # (f, x, per-case results)
        self.history, self.all_f = [], []
        self.generation = 0

    def _case(self, case, x):
        from kafsim.orchestrator.sweep import Case, _case_scenario, set_key
        if x is None:
            return case
        data = case.scenario.data
        for (key, _, _), v in zip(self.vary, x):
            data = set_key(data, key, float(v))
        scen = _case_scenario(self.sc, data)
        scen.text = case.scenario.text
        return Case(case.index, case.seed, {**case.params, **{k: float(v) for (k, _, _), v in zip(self.vary, x)}},
                    scen, case.total, case.source, case.from_sweep)

    def evaluate(self, xs) -> list[tuple[float, list]]:
        """Objective and per-case (metric, passed, failures) of each candidate (None: the scenario as is)."""
        from kafsim.orchestrator.assessments import summary_value
        from kafsim.sessions.runner import CaseTask
        tasks = []
        n = len(self.cases)
        for ci, x in enumerate(xs):
            for k, case in enumerate(self.cases):
                tasks.append(CaseTask(self._case(case, x), self.fmus, list(self.sc.expect), key=ci * n + k))
        out = self.runner.run(tasks)
        if out.interrupted:
            raise KeyboardInterrupt
        res = []
        for ci, x in enumerate(xs):
            per, fails, vals = [], 0, []
            for k in range(n):
                r = out.results.get(ci * n + k)
                if r is None or r.error is not None or r.summary is None:
                    per.append((math.nan, False, [r.error if r is not None else "not run"]))
                    fails += 1 + len(self.sc.expect)
                    continue
                bad = [f"{v[0]}: {v[3]}" for v in r.failures]
                ok = r.passed
                try:
                    m = float(summary_value(r.summary, self.metric))
                except (KeyError, TypeError, ValueError):
                    m = math.nan
                if not math.isfinite(m):
                    fails += 1
                fails += len(r.failures) if r.verdicts else (0 if ok else 1)
                per.append((m, ok, bad))
                vals.append(m if math.isfinite(m) else 0.0)
            agg = (max(vals) if self.aggregate == "worst" else float(np.mean(vals))) if vals else 0.0
            f = agg + PENALTY * fails
            res.append((f, per))
            self.all_f.append(f)
            if x is not None and f < self.best[0]:
                self.best = (f, np.array(x, float), per)
        self.evaluations += len(xs)
        self.sessions += len(tasks)
        return res

    def map(self, func, iterable):
        """scipy's ``workers``: one batch for the whole generation (``func`` is scipy's wrapper of the
        objective; the candidates run on the runner instead)."""
        xs = [np.asarray(x, float) for x in iterable]
        vals = [f for f, _ in self.evaluate(xs)]
        self.history.append((self.evaluations, self.best[0]))
        if self.progress:
            self.progress(self.generation, self.evaluations, self.best[0], self.best[1])
        self.generation += 1
        return vals


def tune(sc, vary, metric: str, aggregate: str = "worst", budget: int = 60, seed: int = 0,
         jobs=None, scheduler=None, progress=None) -> TuneResult:
    """Tune ``vary`` [(key, lo, hi)] for scenario ``sc``'s population; at most ``budget`` candidates."""
    from scipy.optimize import differential_evolution
    from kafsim.sessions.runner import Runner, fmu_set
    _check_metric(metric, sc)
    if aggregate not in ("worst", "mean"):
        raise InputError("aggregate", aggregate, "worst or mean")
    d = len(vary)
    popsize, pop = check_budget(budget, d)
    maxiter = (budget - 1) // pop - 1
    lo = np.array([v[1] for v in vary])
    hi = np.array([v[2] for v in vary])
    paper = [_current(sc, k) for k, _, _ in vary]
    x0 = None
    if all(p is not None and lo[i] <= p <= hi[i] for i, p in enumerate(paper)):
        x0 = np.array(paper, float)
    t0 = time.perf_counter()
    fmus = fmu_set()
    with Runner(fmus, jobs, scheduler) as runner:
        popn = _Population(sc, vary, metric, aggregate, runner, fmus, progress)
        (paper_f, paper_per), = popn.evaluate([None])
        res = differential_evolution(lambda x: 0.0, list(zip(lo, hi)), seed=seed, popsize=popsize,
                                     maxiter=maxiter, tol=0.0, atol=0.0, polish=False, updating="deferred",
                                     workers=popn.map, x0=x0, init="sobol" if pop & (pop - 1) == 0 else "latinhypercube")
        where = runner.where
        best_f, best_x, best_per = popn.best
        if best_x is None or (paper_f <= best_f and x0 is not None):
            best_x, best_f, best_per = (x0 if x0 is not None else res.x), paper_f, paper_per
    per_case = []
    for case, (pm, pok, _), (tm, tok, tfails) in zip(popn.cases, paper_per, best_per):
        per_case.append((case.index, case.label, pm, tm, pok, tok, tfails))
    feasible = all(p[5] for p in per_case)
    return TuneResult(vary, metric, aggregate, best_x, float(best_f), paper, float(paper_f), per_case,
                      popn.history, popn.evaluations, popn.sessions, time.perf_counter() - t0, feasible,
                      str(res.message), seed, where, sc.name, popn.all_f)


def _tv(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) or isinstance(v, np.floating) else str(v)
    if isinstance(v, str):
        import json
        return json.dumps(v)
    if v is None:
        return '"none"'
    return "[" + ", ".join(_tv(x) for x in v) + "]"


def gains_toml(r: TuneResult) -> str:
    """gains.toml: the tuned values as scenario tables, then the metric per case before and after."""
    L = [f"# kafsim tune {r.scenario}: {r.aggregate} {r.metric} over {len(r.per_case)} cases, seed {r.seed}",
         "# the tables below are scenario tables: copy them into the scenario (docs/identification.md),",
         "# or set them on a run: kafsim run SCENARIO "
         + " ".join(f"--set {k}={float(v)!r}" for (k, _, _), v in zip(r.vary, r.best_x)), ""]
    by_section: dict = {}
    for (key, _, _), v in zip(r.vary, r.best_x):
        sec, _, name = key.partition(".")
        by_section.setdefault(sec, []).append((name, float(v)))
    for sec, items in by_section.items():
        L.append(f"[{sec}]")
        L += [f"{n} = {_tv(v)}" for n, v in items]
        L.append("")
    L += ["[tune]", f"scenario = {_tv(r.scenario)}", f"metric = {_tv(r.metric)}", f"aggregate = {_tv(r.aggregate)}",
          'method = "scipy.optimize.differential_evolution, seeded, penalty per failed expectation"',
          f"seed = {r.seed}", f"candidates = {r.evaluations}", f"sessions = {r.sessions}", f"wall_s = {r.wall_s:.1f}",
          f"feasible = {_tv(r.feasible)}", f"objective_tuned = {_tv(r.best_f)}",
          f"objective_paper = {_tv(r.paper_f)}",
          f"vary = {_tv([k for k, _, _ in r.vary])}", f"bounds = [{', '.join(_tv([lo, hi]) for _, lo, hi in r.vary)}]",
          f"paper_values = {_tv([float(p) if p is not None else None for p in r.paper_x])}", ""]
    for idx, label, pm, tm, pok, tok, fails in r.per_case:
        L += ["[[tune.cases]]", f"index = {idx}", f"label = {_tv(label)}", f"paper = {_tv(float(pm))}",
              f"tuned = {_tv(float(tm))}", f"paper_passed = {_tv(pok)}", f"tuned_passed = {_tv(tok)}"]
        if fails:
            L.append(f"tuned_failures = {_tv(fails)}")
    return "\n".join(L) + "\n"


def write_report(r: TuneResult, out_dir) -> list[Path]:
    from kafsim.terminal import save_figure
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)

    def conv(fig):
        ax = fig.subplots()
        ev = [h[0] for h in r.history]
        ax.plot(ev, [min(h[1], 1e9) for h in r.history], marker="o", label="best so far (tuned)")
        ax.axhline(r.paper_f, color="grey", ls="--", label="the scenario's values (paper)")
        ax.set_xlabel("candidates evaluated")
        ax.set_ylabel(f"{r.aggregate} {r.metric} (+{PENALTY:g} per failed expectation)")
        ax.set_yscale("log" if max(h[1] for h in r.history) > 10 * r.best_f else "linear")
        ax.legend()
        ax.set_title(f"kafsim tune {r.scenario}: convergence")

    def cases(fig):
        ax = fig.subplots()
        k = np.arange(len(r.per_case))
        ax.bar(k - 0.2, [c[2] for c in r.per_case], 0.4, label="paper")
        ax.bar(k + 0.2, [c[3] for c in r.per_case], 0.4, label="tuned")
        ax.set_xticks(k, [c[1] or f"case {c[0]}" for c in r.per_case], rotation=20, ha="right")
        ax.set_ylabel(r.metric)
        ax.legend()
        ax.set_title("the metric over the population, before and after")
    save_figure(d / "convergence.png", conv)
    save_figure(d / "population.png", cases)
    return [d / "convergence.png", d / "population.png"]


def print_progress(gen, n, best, x, vary, stream=sys.stderr):
    vals = "" if x is None else "; " + ", ".join(f"{k} = {v:.5g}" for (k, _, _), v in zip(vary, x))
    print(f"  generation {gen}: {n} candidates, best {best:.6g}{vals}", file=stream, flush=True)
