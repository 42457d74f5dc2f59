"""Robot foot-plate kinematics, design vector and cost of the S/P-axis problem (eq. 1-3).

The robot turns the foot plate by A/A ``phi`` about Z, P/D ``alpha`` about X (both through
the ankle point ``B'``) and S/P ``psi`` about a Y axis a distance ``L`` below ``B'`` (paper
section 3, Figure 2b). A plate point with neutral coordinates ``P'_0`` moves to (eq. 1)::

    P' = Rz(phi) Rx(alpha) ( Ry(psi) (P'_0 - c) + c ),   c = (0, 0, -L)

The 34 design variables are ``W = [L, phi_1..11, alpha_1..11, psi_1..11]`` (eq. 2) and the
cost is the eq. 3 sum of the three marker distances averaged over the eleven design points::

    f(W) = 1/11 * sum_i ( |P_i - P'_i| + |M_i - M'_i| + |N_i - N'_i| )

Note that eq. 3 divides by 11 only, so ``f`` is three times the mean distance per marker
point; :func:`marker_error` gives the latter. Everything is in SI units (m, rad); ``W``
holds ``L`` in metres. Positive ``L`` is below the ankle, positive ``phi`` adduction,
``alpha`` dorsiflexion and ``psi`` supination (right leg).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kafsim.errors import InputError

__all__ = [
    "N_POINTS", "N_VARIABLES", "PHI_RANGE", "ALPHA_RANGE", "PSI_RANGE", "L_RANGE_M",
    "rot_x", "rot_y", "rot_z", "robot_point", "robot_points", "pack", "unpack",
    "design_bounds", "AxisProblem", "marker_error",
]

#: design points per marker (eq. 2-3)
N_POINTS = 11
#: length of the design vector W (eq. 2)
N_VARIABLES = 1 + 3 * N_POINTS
#: robot ROM (paper section 3), rad: phi +-60 deg, alpha 70 deg plantar to 60 deg dorsal,
#: psi +-50 deg
PHI_RANGE = (np.deg2rad(-60.0), np.deg2rad(60.0))
ALPHA_RANGE = (np.deg2rad(-70.0), np.deg2rad(60.0))
PSI_RANGE = (np.deg2rad(-50.0), np.deg2rad(50.0))
#: search range of L, m: from 50 mm above the ankle to 100 mm below it, i.e. past the sole
#: (0.039 H = 55-82 mm below the ankle for H = 1.4-2.1 m), so both hypotheses of section 3
#: (S/P through the ankle [24], through the sole [40]) lie well inside.
L_RANGE_M = (-0.050, 0.100)


def rot_x(a) -> np.ndarray:
    """Rotation about X by ``a`` rad (eq. 1, P/D), shape ``a.shape + (3, 3)``."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(a.shape + (3, 3))


def rot_y(a) -> np.ndarray:
    """Rotation about Y by ``a`` rad (eq. 1, S/P), shape ``a.shape + (3, 3)``."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(a.shape + (3, 3))


def rot_z(a) -> np.ndarray:
    """Rotation about Z by ``a`` rad (eq. 1, A/A), shape ``a.shape + (3, 3)``."""
    a = np.asarray(a, dtype=float)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(a.shape + (3, 3))


def robot_point(p0, length: float, phi: float, alpha: float, psi: float) -> np.ndarray:
    """Eq. 1 for one plate point and one posture, written with the paper's matrices.

    Parameters
    ----------
    p0 : array_like, shape (3,)
        Neutral coordinates ``P'_0``, m.
    length : float
        ``L``, m below the ankle point.
    phi, alpha, psi : float
        A/A, P/D, S/P angles, rad.

    Returns
    -------
    numpy.ndarray
        Shape ``(3,)``, m.
    """
    c = np.array([0.0, 0.0, -length])
    return rot_z(phi) @ rot_x(alpha) @ (rot_y(psi) @ (np.asarray(p0, float) - c) + c)


def robot_points(p0, length, phi, alpha, psi) -> np.ndarray:
    """Eq. 1 vectorised over a population and the design points.

    Parameters
    ----------
    p0 : array_like, shape (m, 3)
        Neutral coordinates of the plate markers, m.
    length : array_like, shape (n,)
        ``L`` of each individual, m.
    phi, alpha, psi : array_like, shape (n, k)
        Angles of each individual at the ``k`` design points, rad.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, k, m, 3)``, m.
    """
    p0 = np.asarray(p0, dtype=float)
    length = np.asarray(length, dtype=float)[:, None, None]
    cphi, sphi = np.cos(phi)[..., None], np.sin(phi)[..., None]
    ca, sa = np.cos(alpha)[..., None], np.sin(alpha)[..., None]
    cp, sp = np.cos(psi)[..., None], np.sin(psi)[..., None]
    x0, y0, z0 = p0[:, 0], p0[:, 1], p0[:, 2] + length  # P'_0 - c, c = (0, 0, -L)
    # Ry(psi), then + c
    x1 = cp * x0 + sp * z0
    y1 = np.broadcast_to(y0, x1.shape)
    z1 = -sp * x0 + cp * z0 - length
    # Rx(alpha)
    y2 = ca * y1 - sa * z1
    z2 = sa * y1 + ca * z1
    # Rz(phi)
    x3 = cphi * x1 - sphi * y2
    y3 = sphi * x1 + cphi * y2
    return np.stack([x3, y3, z2], axis=-1)


def pack(length: float, phi, alpha, psi) -> np.ndarray:
    """Build the design vector of eq. 2, ``[L, phi_1..k, alpha_1..k, psi_1..k]`` (m, rad)."""
    return np.concatenate([[float(length)], np.ravel(phi), np.ravel(alpha), np.ravel(psi)])


def unpack(w) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Split design vectors (eq. 2), shape ``(..., 1 + 3k)``, into ``L, phi, alpha, psi``."""
    w = np.asarray(w, dtype=float)
    k = (w.shape[-1] - 1) // 3
    if w.shape[-1] != 1 + 3 * k:
        raise InputError("design vector length", w.shape[-1], "1 + 3k")
    return w[..., 0], w[..., 1:1 + k], w[..., 1 + k:1 + 2 * k], w[..., 1 + 2 * k:]


def design_bounds(n_points: int = N_POINTS, l_range=L_RANGE_M) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds ``lb, ub`` of the design variables (eq. 3 constraints).

    ``L`` in ``l_range`` (m); the angles within the robot's ROM (section 3), rad.
    """
    lo = pack(l_range[0], [PHI_RANGE[0]] * n_points, [ALPHA_RANGE[0]] * n_points,
              [PSI_RANGE[0]] * n_points)
    hi = pack(l_range[1], [PHI_RANGE[1]] * n_points, [ALPHA_RANGE[1]] * n_points,
              [PSI_RANGE[1]] * n_points)
    return lo, hi


def marker_error(cost: float) -> float:
    """Mean distance per marker point, ``cost / 3`` (eq. 3 sums the three markers)."""
    return cost / 3.0


@dataclass(frozen=True)
class AxisProblem:
    """The S/P-axis design problem of eq. 3 for given targets.

    Attributes
    ----------
    targets : numpy.ndarray
        Shape ``(k, m, 3)``: the target points ``P_i, M_i, N_i``, m.
    p0 : numpy.ndarray
        Shape ``(m, 3)``: the plate markers in the neutral posture, m.
    l_range : tuple of float
        Search range of ``L``, m.
    """

    targets: np.ndarray
    p0: np.ndarray
    l_range: tuple[float, float] = L_RANGE_M

    @property
    def n_points(self) -> int:
        """Number of design points ``k`` (eleven in the paper)."""
        return self.targets.shape[0]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lb, ub)`` of the design vector, m and rad."""
        return design_bounds(self.n_points, self.l_range)

    def design_points(self, w) -> np.ndarray:
        """Robot marker positions (eq. 1) for design vectors ``w`` of shape ``(..., 34)``."""
        w = np.asarray(w, dtype=float)
        flat = w.reshape(-1, w.shape[-1])
        length, phi, alpha, psi = unpack(flat)
        pts = robot_points(self.p0, length, phi, alpha, psi)
        return pts.reshape(w.shape[:-1] + pts.shape[1:])

    def cost(self, w) -> np.ndarray | float:
        """Eq. 3 cost, m, vectorised: ``w`` of shape ``(34,)`` or ``(n, 34)``."""
        w = np.asarray(w, dtype=float)
        d = np.linalg.norm(self.design_points(w) - self.targets, axis=-1)
        f = d.sum(axis=(-2, -1)) / self.n_points
        return float(f) if w.ndim == 1 else f

    def cost_loop(self, w) -> float:
        """Eq. 3 for one individual with plain loops and eq. 1's matrices (reference)."""
        length, phi, alpha, psi = unpack(w)
        total = 0.0
        for i in range(self.n_points):
            for j in range(self.p0.shape[0]):
                p = robot_point(self.p0[j], length, phi[i], alpha[i], psi[i])
                total += float(np.linalg.norm(self.targets[i, j] - p))
        return total / self.n_points
