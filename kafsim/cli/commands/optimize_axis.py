"""``kafsim optimize-axis``: locate the robot's S/P axis by Differential Evolution.

Thin layer over :mod:`kafsim.design.axis_search` (paper section 3, eq. 1-4): validates the input,
runs the chosen solver with a progress bar on stderr, prints L, the cost, generations and
time, and only then writes the ``--json`` record and the ``--plot`` figure (atomically, via
:mod:`kafsim.terminal`; missing parent directories are created).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from kafsim.design.ankle_foot import DEFAULT_AXES
from kafsim.errors import InputError, check_int, check_range
from kafsim.terminal import atomic_path, atomic_write_text

__all__ = ["register", "run", "DEFAULT_GENERATIONS", "PLOT_SUFFIXES"]

#: generations when ``--generations`` is not given (converged for H = 1.7 m, both presets)
DEFAULT_GENERATIONS = 2000
#: image formats ``--plot`` accepts
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``optimize-axis`` parser to ``subparsers`` and return it."""
    p = subparsers.add_parser(
        "optimize-axis", help="locate the robot's S/P axis (paper section 3, eq. 1-4)",
        description="Differential Evolution finds the distance L of the robot's S/P axis "
                    "below the ankle point so that the foot plate follows the two-hinge "
                    "ankle-foot model during a combined P/D and I/E motion.")
    # numbers are read as text and checked by kafsim.errors, so that bad values give
    # one clear line and exit status 2
    p.add_argument("--height", default="1.7", metavar="M",
                   help="subject stature, m, 1.4-2.1 (default 1.7)")
    p.add_argument("--generations", default=str(DEFAULT_GENERATIONS), metavar="N",
                   help=f"DE generations, >= 1 (default {DEFAULT_GENERATIONS})")
    p.add_argument("--seed", default="0", metavar="S",
                   help="seed, a whole number >= 0 (default 0)")
    p.add_argument("--solver", default="paper", metavar="{paper,scipy}",
                   help="the paper's DE variant (eq. 4) or scipy.optimize."
                        "differential_evolution (default paper)")
    p.add_argument("--axes", default=DEFAULT_AXES, metavar="{gait2392,inman}",
                   help=f"source of the ankle axes (default {DEFAULT_AXES}: gait2392's axes and joint "
                        "centres, one self-consistent model; inman: Inman's orientations with "
                        "gait2392's centres; see docs/kinematics.md)")
    p.add_argument("--json", metavar="FILE", help="write the result record as JSON")
    p.add_argument("--plot", metavar="FILE.png",
                   help="draw target/robot trajectories and the convergence curve")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def _output_path(field: str, value: str | None, suffixes=None) -> Path | None:
    if value is None:
        return None
    path = Path(value)
    if suffixes and path.suffix.lower() not in suffixes:
        raise InputError(field, value, "a file name ending in " + ", ".join(suffixes))
    if path.is_dir():
        raise InputError(field, value, "a file name, not a directory")
    return path


def run(args) -> int:
    """Run ``optimize-axis`` for parsed ``args``; return the exit status."""
    from kafsim.design.axis_search import AXIS_PRESETS, SOLVERS, anatomical_problem, solve

    height = check_range("--height", args.height, 1.4, 2.1, unit="m")
    generations = check_int("--generations", args.generations, lo=1)
    seed = check_int("--seed", args.seed, lo=0)
    if args.solver not in SOLVERS:
        raise InputError("--solver", args.solver, " or ".join(SOLVERS))
    if args.axes not in AXIS_PRESETS:
        raise InputError("--axes", args.axes, " or ".join(AXIS_PRESETS))
    json_path = _output_path("--json", args.json)
    plot_path = _output_path("--plot", args.plot, PLOT_SUFFIXES)

    problem = anatomical_problem(height, args.axes)
    result = _solve_with_progress(problem, args.solver, generations, seed, args.quiet, solve)

    print(f"S/P axis, {args.solver} DE, seed {seed}, H = {height:.2f} m, {args.axes} axes")
    print(f"  L           {result.length_mm:9.3f} mm below the ankle point (negative = above)")
    print(f"  cost (eq.3) {result.cost_mm:9.4f} mm  ({result.marker_error_mm:.4f} mm per "
          f"marker point)")
    print(f"  generations {result.de.generations:9d}      ({result.de.evaluations} evaluations)")
    print(f"  time        {result.de.wall_s:9.2f} s")

    if plot_path is not None:
        from kafsim.design.axis_plot import plot_axis_result
        with atomic_path(plot_path) as tmp:
            plot_axis_result(result, tmp, fmt=plot_path.suffix.lower().lstrip("."))
        print(f"  plot        {plot_path}")
    if json_path is not None:
        atomic_write_text(json_path, json.dumps(result.summary(), indent=2) + "\n")
        print(f"  json        {json_path}")
    return 0


def _solve_with_progress(problem, solver, generations, seed, quiet, solve):
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
    from rich.progress import TimeElapsedColumn

    console = Console(file=sys.stderr)
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                        MofNCompleteColumn(), TextColumn("best {task.fields[best]:.4f} mm"),
                        TimeElapsedColumn(), console=console,
                        disable=quiet or not console.is_terminal, transient=True)
    with progress:
        task = progress.add_task(f"{solver} DE", total=generations, best=float("nan"))

        def tick(generation: int, best_cost: float) -> None:
            progress.update(task, completed=generation, best=best_cost * 1e3)

        return solve(problem, solver, generations=generations, seed=seed, callback=tick)
