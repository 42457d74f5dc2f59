"""The S/P-axis search end to end: build a problem, run a solver, report L and the cost.

Glue between :mod:`kafsim.design.ankle_foot` (targets), :mod:`kafsim.design.robot_axis` (eq. 1-3) and
:mod:`kafsim.design.differential_evolution` (eq. 4 and scipy), shared by the ``kafsim
optimize-axis`` command, the benchmarks and the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kafsim.design.ankle_foot import DEFAULT_AXES, DEFAULT_HEIGHT_M, FootMotion, sole_points, target_trajectories
from kafsim.design.differential_evolution import Callback, DEResult, DESettings, paper_de, scipy_de
from kafsim.design.robot_axis import AxisProblem, N_POINTS, marker_error, pack, robot_points
from kafsim.errors import InputError

__all__ = ["SOLVERS", "AXIS_PRESETS", "AxisResult", "anatomical_problem", "planted_problem",
           "planted_angles", "solve"]

#: solver name -> function with the :func:`kafsim.design.differential_evolution.paper_de` signature
SOLVERS = {"paper": paper_de, "scipy": scipy_de}
#: sources of the two-hinge axis orientations (:func:`kafsim.design.ankle_foot.two_hinge_model`)
AXIS_PRESETS = ("gait2392", "inman")


@dataclass
class AxisResult:
    """A solved S/P-axis problem.

    Attributes
    ----------
    problem : AxisProblem
        The problem (targets, neutral markers, bounds).
    de : DEResult
        The solver's outcome; ``de.x`` is the design vector of eq. 2 (m, rad).
    """

    problem: AxisProblem
    de: DEResult

    @property
    def length_mm(self) -> float:
        """``L``, mm below the ankle point (negative = above)."""
        return float(self.de.x[0]) * 1e3

    @property
    def cost_mm(self) -> float:
        """Eq. 3 cost, mm."""
        return self.de.cost * 1e3

    @property
    def marker_error_mm(self) -> float:
        """Mean distance per marker point, mm (eq. 3 cost / 3)."""
        return marker_error(self.de.cost) * 1e3

    def summary(self) -> dict:
        """The ``--json`` record: solver, L_mm, cost_mm, generations, evaluations, wall_s,
        seed."""
        return {"solver": self.de.solver, "L_mm": self.length_mm, "cost_mm": self.cost_mm,
                "generations": int(self.de.generations),
                "evaluations": int(self.de.evaluations), "wall_s": float(self.de.wall_s),
                "seed": int(self.de.seed)}


def anatomical_problem(height: float = DEFAULT_HEIGHT_M, axes: str = DEFAULT_AXES,
                       motion: FootMotion | None = None) -> AxisProblem:
    """The paper's problem: the robot plate markers must follow the two-hinge targets.

    Parameters
    ----------
    height : float
        Stature, m (1.4-2.1).
    axes : {"gait2392", "inman"}
        Source of the axes (default :data:`~kafsim.design.ankle_foot.DEFAULT_AXES`).
    motion : FootMotion, optional
        The combined P/D and I/E motion.
    """
    if axes not in AXIS_PRESETS:
        raise InputError("axes", axes, " or ".join(repr(a) for a in AXIS_PRESETS))
    targets, p0 = target_trajectories(height, motion, axes)
    return AxisProblem(targets, p0)


def planted_angles(n: int = N_POINTS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Known robot angles (rad) for the planted-answer check: an I/E-like sweep.

    A/A from 10 deg abduction to 20 deg adduction, P/D from 15 deg dorsiflexion to 25 deg
    plantarflexion, S/P from 12 deg pronation to 20 deg supination, all within the ROM.
    """
    s = np.linspace(0.0, 1.0, n)
    return (np.deg2rad(-10.0 + 30.0 * s), np.deg2rad(15.0 - 40.0 * s),
            np.deg2rad(-12.0 + 32.0 * s))


def planted_problem(length: float = 0.012, angles=None,
                    height: float = DEFAULT_HEIGHT_M) -> tuple[AxisProblem, np.ndarray]:
    """A problem whose targets the robot kinematics (eq. 1) itself generates.

    Parameters
    ----------
    length : float
        The planted ``L``, m below the ankle.
    angles : tuple of array_like, optional
        ``(phi, alpha, psi)``, rad, each of shape ``(k,)``; :func:`planted_angles` by default.
    height : float
        Stature for the neutral sole markers, m.

    Returns
    -------
    problem : AxisProblem
        Zero cost at the planted answer.
    w_true : numpy.ndarray
        The planted design vector (eq. 2).
    """
    phi, alpha, psi = (np.asarray(a, float) for a in (angles or planted_angles()))
    p0 = sole_points(height)
    targets = robot_points(p0, [length], phi[None], alpha[None], psi[None])[0]
    return AxisProblem(targets, p0), pack(length, phi, alpha, psi)


def solve(problem: AxisProblem, solver: str = "paper", *, generations: int = 2000,
          seed: int = 0, settings: DESettings | None = None,
          target_cost: float | None = None, callback: Callback | None = None) -> AxisResult:
    """Minimise the eq. 3 cost of ``problem`` with the named solver.

    Parameters
    ----------
    problem : AxisProblem
    solver : {"paper", "scipy"}
    generations : int
        Maximum number of generations.
    seed : int
        Seed (same seed, same result).
    settings : DESettings, optional
        DE control parameters (the paper's by default).
    target_cost : float, optional
        Stop once the cost (m) is at or below this value.
    callback : callable, optional
        ``callback(generation, best_cost_m)`` after each generation.
    """
    if solver not in SOLVERS:
        raise InputError("solver", solver, " or ".join(repr(s) for s in SOLVERS))
    de = SOLVERS[solver](problem.cost, problem.bounds, generations=generations, seed=seed,
                         settings=settings, target_cost=target_cost, callback=callback)
    return AxisResult(problem, de)
