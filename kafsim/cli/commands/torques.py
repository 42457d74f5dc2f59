"""``kafsim torques``: motor torques for the eq. 17 trajectory by inverse dynamics (sec. 4.1).

Full 4-coordinate model, no motors (eq. 16 solved for T_theta, T_phi, T_alpha, T_psi).
CSV columns, the unit in each name: t_s, theta_deg, phi_deg, alpha_deg, psi_deg, T_theta_Nm,
T_phi_Nm, T_alpha_Nm, T_psi_Nm. The paper's figure (sec. 5.3: "about 29 Nm", from its Figure 9
simulation with the Table 1 parameters: 65 kg, 1.7 m, subject 2) is compared only for that
subject; other subjects show "-" with the reason.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from kafsim.errors import InputError, check_range
from kafsim.terminal import atomic_write_text, print_table, save_figure

__all__ = ["register", "compute_torques", "PAPER_PEAKS_NM"]

#: paper sec. 5.3: "the required theta-motor torque was about 29 Nm" (Figure 9 otherwise unquoted); Figure 9
#: is the simulation of sec. 4.1 with Table 1's system, "an average person with 1.7 m height and 65 Kg mass"
PAPER_PEAKS_NM = {"T_theta": 29.0}
#: the subject the paper's figures belong to: (mass kg, height m) of Table 1 (= subject preset 2)
PAPER_SUBJECT = (65.0, 1.7)
COLUMNS = ["t", "theta", "phi", "alpha", "psi", "T_theta", "T_phi", "T_alpha", "T_psi"]
#: the CSV header: each column with its unit
CSV_HEADER = ["t_s", "theta_deg", "phi_deg", "alpha_deg", "psi_deg", "T_theta_Nm", "T_phi_Nm", "T_alpha_Nm",
              "T_psi_Nm"]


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
        lines = [",".join(CSV_HEADER)] + [",".join(f"{v:.9g}" for v in r) for r in rows]
        atomic_write_text(args.out, "\n".join(lines) + "\n")
    from kafsim.fmus.plant.model import subject_mass_height
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mass, height = subject_mass_height(args.subject, args.mass, args.height)
    who = _subject_words(args.subject, args.mass, args.height, mass, height)
    paper_subject = (mass, height) == PAPER_SUBJECT
    peaks = np.abs(T).max(axis=0)
    at = t[np.abs(T).argmax(axis=0)]
    table = []
    for j, name in enumerate(COLUMNS[5:]):
        paper = PAPER_PEAKS_NM.get(name) if paper_subject else None
        if paper:
            ref, diff = f"{paper:.0f}", f"{100 * (peaks[j] / paper - 1):+.1f}%"
        elif name in PAPER_PEAKS_NM:
            ref, diff = "-", "- (the paper's figure is the 65 kg, 1.7 m Table 1 subject's)"
        else:
            ref, diff = "-", "- (the paper gives no figure)"
        table.append([name, f"{peaks[j]:.2f}", f"{at[j]:.2f}", ref, diff])
    print_table(f"Peak joint torques, eq. 17 trajectory, {who}",
                ["torque", "peak |T| (N m)", "at t (s)", "paper (N m)", "difference"], table, left=("difference",))
    if args.out:
        print(f"wrote {args.out}")
    if args.plot:
        save_figure(args.plot, lambda fig: _plot(fig, t, T, who, paper_subject))
        print(f"wrote {args.plot}")
    return 0


def _subject_words(subject, mass_arg, height_arg, mass, height) -> str:
    """``subject 2 (65 kg, 1.7 m)``, or ``custom subject 80 kg, 1.7 m`` when --mass or --height is given."""
    if mass_arg is None and height_arg is None:
        return f"subject {subject} ({mass:g} kg, {height:g} m)"
    return f"subject {subject} with {mass:g} kg, {height:g} m"


def _plot(fig, t, T, who="", paper_subject=True):
    axes = fig.subplots(2, 2, sharex=True)
    titles = ["(a) $T_\\theta$", "(b) $T_\\varphi$", "(c) $T_\\alpha$", "(d) $T_\\psi$"]
    for j, ax in enumerate(axes.flat):
        ax.plot(t, T[:, j], lw=1.5, label="kafsim (Lagrange, eq. 16)")
        name = COLUMNS[5 + j]
        if name in PAPER_PEAKS_NM and paper_subject:
            ax.axhline(PAPER_PEAKS_NM[name], color="C3", ls="--", lw=1, label="paper: about 29 N m")
            ax.legend(fontsize=8)
        ax.set_title(titles[j])
        ax.set_ylabel("torque (N m)")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"Required joint torques for the eq. 17 trajectory, {who} (cf. paper Figure 9)")
