"""An independent Newton-Euler formulation of the robot + leg chain, for checking the Lagrange
derivation (fmus/plant/derive.py). Plain numpy, written from the kinematics of docs/model.md, not
from the generated code: it shares only the parameter vector layout."""

from __future__ import annotations

import numpy as np


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rigid_body_torques(rb, q, qd, qdd):
    """Joint torques (theta, phi, alpha, psi) that produce qdd: inertia + Coriolis + gravity."""
    rb = np.asarray(rb, dtype=float)
    bodies = rb[:40].reshape(4, 10)
    z_b, g = rb[40], rb[41]
    gvec = np.array([0.0, 0.0, -g])
    R = [_rx(q[0])]
    R.append(R[0] @ _rz(q[1]))
    R.append(R[1] @ _rx(q[2]))
    R.append(R[2] @ _ry(q[3]))
    local_axes = [np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])]
    axes = [R[i] @ local_axes[i] for i in range(4)]
    b_local = np.array([0.0, 0.0, z_b])
    B = R[1] @ b_local                       # ankle point, fixed in ls (and on the phi axis line)
    pivots = [np.zeros(3), np.zeros(3), B, B]
    # COM positions in F
    c0 = [b[1:4] for b in bodies]
    com = [R[0] @ c0[0], R[1] @ c0[1],
           R[1] @ (b_local + _rx(q[2]) @ (c0[2] - b_local)),
           R[1] @ (b_local + _rx(q[2]) @ _ry(q[3]) @ (c0[3] - b_local))]
    # forward recursion: angular velocity and acceleration
    w, dw = np.zeros(3), np.zeros(3)
    ws, dws = [], []
    for i in range(4):
        dw = dw + qdd[i] * axes[i] + np.cross(w, qd[i] * axes[i])
        w = w + qd[i] * axes[i]
        ws.append(w)
        dws.append(dw)
    # linear accelerations: bodies 0, 1 rotate about O; B is a point of body 1; 2, 3 about B
    def point_acc(i, r):
        return np.cross(dws[i], r) + np.cross(ws[i], np.cross(ws[i], r))
    a_b = point_acc(1, B)
    acc = [point_acc(0, com[0]), point_acc(1, com[1]),
           a_b + point_acc(2, com[2] - B), a_b + point_acc(3, com[3] - B)]
    # inertial wrench of each body (about its COM)
    forces, moments = [], []
    for i, b in enumerate(bodies):
        m = b[0]
        Ib = np.array([[b[4], -b[7], -b[8]], [-b[7], b[5], -b[9]], [-b[8], -b[9], b[6]]])
        Iw = R[i] @ Ib @ R[i].T
        forces.append(m * (acc[i] - gvec))
        moments.append(Iw @ dws[i] + np.cross(ws[i], Iw @ ws[i]))
    tau = np.zeros(4)
    for i in range(4):
        total = np.zeros(3)
        for j in range(i, 4):
            total += moments[j] + np.cross(com[j] - pivots[i], forces[j])
        tau[i] = axes[i] @ total
    return tau
