"""The paper's Differential Evolution variant (eq. 4) and scipy's DE on the same footing.

Paper section 3: DE/best/1 -- for every individual a perturbation vector

    V_i = W_best,G + F (W_r1 - W_r2)                                  (eq. 4)

with ``r1 != r2`` drawn from the population without ``i`` and ``best``, ``F = 0.6``; then a
random mutation with probability 0.1 "to prevent stagnation" [43]; then binomial crossover
of ``V_i`` with ``W_i,G`` with probability 0.8 gives the trial ``u_i``, which replaces
``W_i,G`` if its cost is smaller. ``NP = 100``; the run ends after the maximum number of
generations.

Interpretation of the parts the paper leaves open (documented in docs/kinematics.md):

* mutation: with probability ``p_mutation`` per trial vector, one randomly chosen component
  of ``V_i`` is redrawn uniformly within its bounds (random-reset mutation);
* bounds: a component of ``V_i`` outside ``[lb, ub]`` is put half-way between the base
  vector ``W_best`` and the violated bound;
* crossover: binomial, with one component (``j_rand``) always taken from ``V_i``;
* initial population: uniform in the bounds.

The whole population is handled as one ``(NP, D)`` array per generation, so the cost function
must accept ``(n, D)`` and return ``(n,)``.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import differential_evolution as _scipy_de

from kafsim.errors import check_int, check_range

__all__ = ["DESettings", "DEResult", "paper_de", "scipy_de", "uniform_population"]

#: ``callback(generation, best_cost) -> bool | None``; returning True stops the run
Callback = Callable[[int, float], "bool | None"]


@dataclass(frozen=True)
class DESettings:
    """Control parameters of the paper's DE (section 3).

    Attributes
    ----------
    pop_size : int
        ``NP``, individuals (paper: 100).
    f : float
        Amplification ``F`` of the differential variation (paper: 0.6).
    crossover : float
        Crossover probability (paper: 0.8).
    p_mutation : float
        Probability of the random mutation of a perturbation vector (paper: 0.1).
    """

    pop_size: int = 100
    f: float = 0.6
    crossover: float = 0.8
    p_mutation: float = 0.1

    def __post_init__(self):
        check_int("pop_size", self.pop_size, lo=5)
        check_range("f", self.f, 0.0, 2.0, lo_open=True)
        check_range("crossover", self.crossover, 0.0, 1.0)
        check_range("p_mutation", self.p_mutation, 0.0, 1.0)


@dataclass
class DEResult:
    """Outcome of a DE run.

    Attributes
    ----------
    x : numpy.ndarray
        Best design vector, shape ``(D,)``.
    cost : float
        Its cost (units of the cost function).
    generations : int
        Generations run (not counting the initial population).
    evaluations : int
        Cost-function evaluations (individuals), including the initial population.
    wall_s : float
        Wall-clock time of the run, s.
    history : numpy.ndarray
        Best cost after the initial population and after each generation,
        shape ``(generations + 1,)``.
    solver : str
        ``"paper"`` or ``"scipy"``.
    seed : int
        Seed of the run.
    """

    x: np.ndarray
    cost: float
    generations: int
    evaluations: int
    wall_s: float
    history: np.ndarray = field(repr=False)
    solver: str = "paper"
    seed: int = 0


def uniform_population(lo, hi, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` individuals drawn uniformly in the box ``[lo, hi]``, shape ``(n, D)``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo + rng.random((n, lo.size)) * (hi - lo)


def _two_others(rng: np.random.Generator, n: int, best: int) -> tuple[np.ndarray, np.ndarray]:
    """For each ``i``, two distinct indices ``r1, r2`` different from ``i`` and ``best``."""
    keys = rng.random((n, n))
    keys[np.arange(n), np.arange(n)] = np.inf
    keys[:, best] = np.inf
    pick = np.argpartition(keys, 2, axis=1)[:, :2]
    return pick[:, 0], pick[:, 1]


def _start(bounds, generations, seed, settings, init):
    """Both solvers' common start: checked counts, settings, start time, generator, bounds and
    the initial population (uniform in the bounds unless ``init`` is given)."""
    generations = check_int("generations", generations, lo=1)
    seed = check_int("seed", seed, lo=0)
    s = settings or DESettings()
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    lo, hi = (np.asarray(b, dtype=float) for b in bounds)
    pop = uniform_population(lo, hi, s.pop_size, rng) if init is None else np.array(init, dtype=float)
    return generations, seed, s, t0, rng, lo, hi, pop


def paper_de(func: Callable[[np.ndarray], np.ndarray], bounds, *, generations: int,
             seed: int = 0, settings: DESettings | None = None,
             target_cost: float | None = None, callback: Callback | None = None,
             init: np.ndarray | None = None) -> DEResult:
    """Minimise ``func`` with the paper's DE/best/1 variant (eq. 4).

    Parameters
    ----------
    func : callable
        Vectorised cost, ``func(X)`` with ``X`` of shape ``(n, D)`` returning shape ``(n,)``.
    bounds : tuple of array_like
        ``(lb, ub)``, each of shape ``(D,)``.
    generations : int
        Maximum number of generations (>= 1).
    seed : int
        Seed of the ``numpy.random.Generator`` (same seed, same result).
    settings : DESettings, optional
        Control parameters; the paper's by default.
    target_cost : float, optional
        Stop as soon as the best cost is at or below this value.
    callback : callable, optional
        ``callback(generation, best_cost)`` after each generation; returning True stops.
    init : numpy.ndarray, optional
        Initial population ``(NP, D)``; uniform in the bounds by default.

    Returns
    -------
    DEResult
    """
    generations, seed, s, t0, rng, lo, hi, pop = _start(bounds, generations, seed, settings, init)
    n, d = s.pop_size, lo.size
    cost = np.asarray(func(pop), dtype=float)
    evaluations = n
    history = [cost.min()]
    rows = np.arange(n)
    g = 0
    while g < generations and not (target_cost is not None and history[-1] <= target_cost):
        g += 1
        best = int(np.argmin(cost))
        r1, r2 = _two_others(rng, n, best)
        v = pop[best] + s.f * (pop[r1] - pop[r2])                      # eq. 4
        mutate = rng.random(n) < s.p_mutation                           # random mutation
        j_mut = rng.integers(0, d, size=n)
        fresh = lo[j_mut] + rng.random(n) * (hi[j_mut] - lo[j_mut])
        v[rows[mutate], j_mut[mutate]] = fresh[mutate]
        v = np.where(v < lo, 0.5 * (pop[best] + lo), v)                 # back inside bounds
        v = np.where(v > hi, 0.5 * (pop[best] + hi), v)
        cross = rng.random((n, d)) < s.crossover                        # binomial crossover
        cross[rows, rng.integers(0, d, size=n)] = True
        trial = np.where(cross, v, pop)
        trial_cost = np.asarray(func(trial), dtype=float)
        evaluations += n
        better = trial_cost < cost                                      # greedy selection
        pop[better], cost[better] = trial[better], trial_cost[better]
        history.append(cost.min())
        if callback is not None and callback(g, history[-1]):
            break
    best = int(np.argmin(cost))
    return DEResult(pop[best].copy(), float(cost[best]), g, evaluations,
                    time.perf_counter() - t0, np.asarray(history), "paper", seed)


def scipy_de(func: Callable[[np.ndarray], np.ndarray], bounds, *, generations: int,
             seed: int = 0, settings: DESettings | None = None,
             target_cost: float | None = None, callback: Callback | None = None,
             init: np.ndarray | None = None) -> DEResult:
    """Minimise ``func`` with :func:`scipy.optimize.differential_evolution`, same footing.

    Same control parameters as the paper (``best1bin``, ``F`` = mutation, crossover =
    recombination, exactly ``NP`` individuals through ``init``), vectorised evaluation,
    no convergence test (``tol = atol = 0``) and no final polishing, so both solvers run for
    the same number of generations and evaluations. scipy has no random-reset mutation;
    ``settings.p_mutation`` is not used. Parameters and result as :func:`paper_de`.
    """
    generations, seed, s, t0, rng, lo, hi, pop = _start(bounds, generations, seed, settings, init)
    history: list[float] = []
    state = {"g": 0}

    def observe(intermediate_result) -> bool:
        state["g"] += 1
        history.append(float(intermediate_result.fun))
        stop = target_cost is not None and history[-1] <= target_cost
        if callback is not None and callback(state["g"], history[-1]):
            stop = True
        return stop

    def vectorised(x: np.ndarray) -> np.ndarray:
        f = np.asarray(func(x.T), dtype=float)
        state["evaluations"] = state.get("evaluations", 0) + x.shape[1]
        if "first" not in state:  # scipy's first call evaluates the initial population
            state["first"] = float(f.min())
        return f

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "maxiter reached" style notices
        res = _scipy_de(vectorised, list(zip(lo, hi)), strategy="best1bin",
                        maxiter=generations, init=pop, mutation=s.f,
                        recombination=s.crossover, rng=rng, tol=0.0, atol=0.0,
                        polish=False, updating="deferred", vectorized=True,
                        callback=observe)
    hist = np.asarray([state["first"]] + history)
    # res.nfev counts calls of the vectorised function, not individuals
    return DEResult(np.asarray(res.x), float(res.fun), int(res.nit), state["evaluations"],
                    time.perf_counter() - t0, hist, "scipy", seed)
