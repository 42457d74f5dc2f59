"""``kafsim torques``: motor torques for the eq. 17 trajectory by inverse dynamics (sec. 4.1).

Full 4-coordinate model, no motors (eq. 16 solved for T_theta, T_phi, T_alpha, T_psi).
CSV columns: t,theta,phi,alpha,psi,T_theta,T_phi,T_alpha,T_psi (s, deg, N m).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from kafsim.errors import InputError, check_range
from kafsim.terminal import atomic_write_text, print_table, save_figure

__all__ = ["register", "compute_torques", "PAPER_PEAKS_NM"]

#: paper sec. 5.3: "the required theta-motor torque was about 29 Nm" (Figure 9 otherwise unquoted)
PAPER_PEAKS_NM = {"T_theta": 29.0}
COLUMNS = ["t", "theta", "phi", "alpha", "psi", "T_theta", "T_phi", "T_alpha", "T_psi"]


def register(sub):
    p = sub.add_parser("torques", help="torques needed for the eq. 17 trajectory (inverse dynamics)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--subject", type=int, default=2, help="subject preset 1, 2 or 3 (default 2)")
    p.add_argument("--mass", type=float, help="subject mass, kg (overrides the preset's)")
    p.add_argument("--height", type=float, help="subject height, m (1.6-1.9, overrides the preset's)")
    p.add_argument("--params", help="TOML plant parameter file (see docs/model.md)")
    p.add_argument("--trajectory", choices=["sine"], default="sine", help="eq. 17 (default)")
    p.add_argument("--rate", type=float, default=100.0, help="samples per second (default 100)")
    p.add_argument("--out", help="CSV file to write")
    p.add_argument("--plot", help="PNG file: Figure 9-like torque plot")
    p.set_defaults(func=run)


def compute_torques(subject=2, mass=None, height=None, overrides=None, rate=100.0, trajectory="sine"):
    """Return (t, q, T) over one period of the trajectory; q in rad, T in N m."""
    from kafsim.fmus.plant.model import PlantModel, plant_parameters
    from kafsim.fmus.plant.trajectories import EQ17_PERIOD_S, TRAJECTORIES

    rate = check_range("rate", rate, 0.0, 100000.0, lo_open=True, unit="Hz")
    n = int(round(EQ17_PERIOD_S * rate))
    if n < 2:
        raise InputError("rate", rate, f">= {2 / EQ17_PERIOD_S:g} Hz (at least two samples a period)")
    model = PlantModel(plant_parameters(subject, mass, height, overrides, reduced=False))
    t = np.arange(n + 1) / rate                      # t = k / rate, never summed
    q, qd, qdd = TRAJECTORIES[trajectory](t)
    T = np.array([model.inverse_dynamics(q[k], qd[k], qdd[k]) for k in range(len(t))])
    return t, q, T


def run(args) -> int:
    from kafsim.fmus.plant.model import load_parameter_file

    overrides = load_parameter_file(args.params) if args.params else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t, q, T = compute_torques(args.subject, args.mass, args.height, overrides, args.rate, args.trajectory)
    for w in caught:
        print(f"kafsim torques: warning: {w.message}")
    rows = np.column_stack([t, np.degrees(q), T])
    if args.out:
        lines = [",".join(COLUMNS)] + [",".join(f"{v:.9g}" for v in r) for r in rows]
        atomic_write_text(args.out, "\n".join(lines) + "\n")
    peaks = np.abs(T).max(axis=0)
    at = t[np.abs(T).argmax(axis=0)]
    table = []
    for j, name in enumerate(COLUMNS[5:]):
        paper = PAPER_PEAKS_NM.get(name)
        table.append([name, f"{peaks[j]:.2f}", f"{at[j]:.2f}",
                      f"{paper:.0f}" if paper else "-",
                      f"{100 * (peaks[j] / paper - 1):+.1f}%" if paper else "-"])
    print_table(f"Peak joint torques, eq. 17 trajectory, subject {args.subject}"
                if args.mass is None and args.height is None else "Peak joint torques, eq. 17 trajectory",
                ["torque", "peak |T| (N m)", "at t (s)", "paper (N m)", "difference"], table)
    if args.out:
        print(f"wrote {args.out}")
    if args.plot:
        save_figure(args.plot, lambda fig: _plot(fig, t, T))
        print(f"wrote {args.plot}")
    return 0


def _plot(fig, t, T):
    axes = fig.subplots(2, 2, sharex=True)
    titles = ["(a) $T_\\theta$", "(b) $T_\\varphi$", "(c) $T_\\alpha$", "(d) $T_\\psi$"]
    for j, ax in enumerate(axes.flat):
        ax.plot(t, T[:, j], lw=1.5, label="kafsim (Lagrange, eq. 16)")
        name = COLUMNS[5 + j]
        if name in PAPER_PEAKS_NM:
            ax.axhline(PAPER_PEAKS_NM[name], color="C3", ls="--", lw=1, label="paper: about 29 N m")
            ax.legend(fontsize=8)
        ax.set_title(titles[j])
        ax.set_ylabel("torque (N m)")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle("Required joint torques for the eq. 17 trajectory (cf. paper Figure 9)")
