"""URDF of the robot + leg, and the joint transforms (TF) that animate it in Rerun.

Frames and axes follow ``docs/model.md``: x lateral (right leg), y anterior, z up along the
shank; all frames coincide at the zero pose (shank hanging, foot perpendicular to it).

========  ========  ======  ===========================  =======================================
joint     parent    child   axis                         origin (in the parent link)
========  ========  ======  ===========================  =======================================
theta     base      us      x (knee F/E)                 knee O = (0, 0, 0)
phi       us        ls      z (foot A/A)                 O = (0, 0, 0)
alpha     ls        ff      x (ankle P/D)                ankle B = (0, 0, z_B)
psi       ff        fp      y (foot S/P)                 (0, 0, 0) (ff's origin is already B)
========  ========  ======  ===========================  =======================================

Links: ``base`` (stationary: knee housing and the seated subject's thigh), ``us`` (upper shank
+ shank), ``ls`` (lower shank), ``ff`` (foot frame), ``fp`` (foot plate + foot). The visual
geometry is plain cylinders and boxes sized from the shank length ``-z_B`` (Winter's proportions:
shank 0.246 H, foot 0.152 H long, ankle 0.039 H high), so a 1.7 m subject gets a 0.26 m foot.

A TF message carries, per joint, the pose of the child link in the parent link:
translation = the joint origin, rotation = the joint angle about the joint axis. ``/tf_static``
carries ``world -> base`` (identity).
"""

from __future__ import annotations

import numpy as np

__all__ = ["JOINTS", "LINKS", "WORLD_FRAME", "robot_urdf", "tf_transforms", "joint_quaternions"]

#: the fixed frame ``/tf_static`` attaches ``base`` to
WORLD_FRAME = "world"

#: URDF links, root first
LINKS = ["base", "us", "ls", "ff", "fp"]

#: (joint, parent link, child link, unit axis) in the order of q = (theta, phi, alpha, psi)
JOINTS = [
    ("theta", "base", "us", (1.0, 0.0, 0.0)),
    ("phi", "us", "ls", (0.0, 0.0, 1.0)),
    ("alpha", "ls", "ff", (1.0, 0.0, 0.0)),
    ("psi", "ff", "fp", (0.0, 1.0, 0.0)),
]

_COLORS = {
    "robot": "0.55 0.58 0.62 1",
    "motor": "0.20 0.22 0.25 1",
    "skin": "0.93 0.76 0.64 1",
    "plate": "0.15 0.45 0.80 1",
}


def joint_origins(z_B: float) -> np.ndarray:
    """Joint origins in their parent links, m: (4, 3), rows theta, phi, alpha, psi."""
    return np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, float(z_B)], [0.0, 0.0, 0.0]])


def _check_z_B(z_B: float) -> float:
    z_B = float(z_B)
    if not (np.isfinite(z_B) and -1.0 < z_B < 0.0):
        raise ValueError(f"z_B = {z_B!r} m: the ankle must lie below the knee (-1 m < z_B < 0)")
    return z_B


def _visual(geometry: str, xyz, rpy=(0.0, 0.0, 0.0), color: str = "robot") -> str:
    f = " ".join(f"{v:.6g}" for v in xyz)
    r = " ".join(f"{v:.6g}" for v in rpy)
    return (f'    <visual>\n      <origin xyz="{f}" rpy="{r}"/>\n'
            f"      <geometry>{geometry}</geometry>\n"
            f'      <material name="{color}"><color rgba="{_COLORS[color]}"/></material>\n'
            f"    </visual>\n")


def _cyl(radius: float, length: float) -> str:
    return f'<cylinder radius="{radius:.6g}" length="{length:.6g}"/>'


def _box(x: float, y: float, z: float) -> str:
    return f'<box size="{x:.6g} {y:.6g} {z:.6g}"/>'


def robot_urdf(z_B: float) -> str:
    """Return the URDF (XML text) of the robot + leg for an ankle at ``(0, 0, z_B)``.

    Parameters
    ----------
    z_B : float
        z of the ankle point B below the knee O, m (negative; -0.246 H for a subject of height H).

    Returns
    -------
    str
        URDF with links :data:`LINKS` and revolute joints :data:`JOINTS`; no meshes.
    """
    z_B = _check_z_B(z_B)
    L = -z_B                                  # shank length, m
    H = L / 0.246                             # subject height implied by it, m
    foot_len, ankle_h = 0.152 * H, 0.039 * H
    foot_y = 0.25 * foot_len                  # the ankle sits 1/4 of the foot length from the heel
    half_pi = np.pi / 2
    x_bar = 0.085                             # lateral offset of the robot's shank bars
    split = 0.55 * L                          # upper/lower shank split below the knee
    links = {
        "base": (_visual(_cyl(0.04, 0.20), (0, 0, 0), (0, half_pi, 0), "motor")
                 + _visual(_cyl(0.065, 0.40 * L / 0.418), (0, -0.20 * L / 0.418, 0), (half_pi, 0, 0), "skin")
                 + _visual(_box(0.20, 0.30, 0.02), (0, -0.20, -0.075), color="robot")),
        "us": (_visual(_cyl(0.045, L), (0, 0, -L / 2), color="skin")
               + _visual(_box(0.02, 0.035, split), (x_bar, 0, -split / 2))
               + _visual(_box(0.02, 0.035, split), (-x_bar, 0, -split / 2))),
        "ls": (_visual(_cyl(0.10, 0.025), (0, 0, -split))
               + _visual(_box(0.02, 0.035, L - split), (x_bar, 0, -split - (L - split) / 2))
               + _visual(_box(0.02, 0.035, L - split), (-x_bar, 0, -split - (L - split) / 2))),
        "ff": (_visual(_cyl(0.025, 0.19), (0, 0, 0), (0, half_pi, 0), "motor")
               + _visual(_box(0.19, 0.03, 0.02), (0, -0.05, -ankle_h * 0.6))),
        "fp": (_visual(_box(0.085, foot_len, ankle_h * 0.9), (0, foot_y, -ankle_h * 0.55), color="skin")
               + _visual(_box(0.10, 0.26, 0.012), (0, foot_y, -ankle_h - 0.006), color="plate")),
    }
    out = ['<?xml version="1.0"?>\n', '<robot name="kafsim">\n']
    for name in LINKS:
        out.append(f'  <link name="{name}">\n{links[name]}  </link>\n')
    origins = joint_origins(z_B)
    for (name, parent, child, axis), origin in zip(JOINTS, origins):
        xyz = " ".join(f"{v:.9g}" for v in origin)
        ax = " ".join(f"{v:g}" for v in axis)
        out.append(f'  <joint name="{name}" type="revolute">\n'
                   f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
                   f'    <origin xyz="{xyz}" rpy="0 0 0"/>\n    <axis xyz="{ax}"/>\n'
                   f'    <limit lower="-3.14159" upper="3.14159" effort="100" velocity="10"/>\n'
                   f"  </joint>\n")
    out.append("</robot>\n")
    return "".join(out)


def joint_quaternions(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of each joint's rotation, shape (n, 4, 4).

    Parameters
    ----------
    q : (n, 4) array
        Joint angles theta, phi, alpha, psi, rad.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"q must have shape (n, 4), not {q.shape}")
    axes = np.array([j[3] for j in JOINTS])              # (4, 3)
    half = 0.5 * q
    out = np.empty((q.shape[0], 4, 4))
    out[:, :, :3] = np.sin(half)[:, :, None] * axes[None, :, :]
    out[:, :, 3] = np.cos(half)
    return out


def tf_transforms(q: np.ndarray, z_B: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint TF transforms (child link in parent link) for many poses at once.

    Parameters
    ----------
    q : (n, 4) array
        Joint angles theta, phi, alpha, psi, rad.
    z_B : float
        Ankle z below the knee, m.

    Returns
    -------
    translations : (n, 4, 3) array
        Joint origins, m (constant in time).
    quaternions : (n, 4, 4) array
        Rotations (x, y, z, w); TF frame_id = parent link, child_frame_id = child link of
        :data:`JOINTS`.
    """
    quat = joint_quaternions(q)
    trans = np.broadcast_to(joint_origins(_check_z_B(z_B)), (quat.shape[0], 4, 3)).copy()
    return trans, quat
