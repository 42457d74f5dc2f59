"""Reference trajectories with analytic derivatives, for inverse dynamics (paper sec. 4.1).

``sine``: eq. 17, the sample trajectory of the torque estimate: the right leg moves between knee
flexed + inversion and knee extended + eversion with a 15 s period.
(The controller's own reference generator lives in the firmware core, fmus/controller/core;
tests check that its ``sine`` mode equals this one.)
"""

from __future__ import annotations

import numpy as np

__all__ = ["EQ17_AMPLITUDES_DEG", "EQ17_PERIOD_S", "TRAJECTORIES", "sine_eq17"]

#: eq. 17 amplitudes (deg): theta = 45(1 - cos), phi = 15 cos, alpha = -20 cos, psi = 10 cos
EQ17_AMPLITUDES_DEG = (45.0, 15.0, -20.0, 10.0)
EQ17_PERIOD_S = 15.0


def sine_eq17(t, period: float = EQ17_PERIOD_S, psi_coupling: float | None = None):
    """Eq. 17 at times ``t`` (s): arrays q, qd, qdd of shape (len(t), 4) in rad, rad/s, rad/s^2.

    With ``psi_coupling`` the psi column is replaced by ``psi_coupling * phi`` (eq. 18), the
    constraint of the reduced model.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    w = 2 * np.pi / period
    a = np.radians(EQ17_AMPLITUDES_DEG)
    c, s = np.cos(w * t)[:, None], np.sin(w * t)[:, None]
    sign = np.array([-1.0, 1.0, 1.0, 1.0])          # theta has the (1 - cos) form
    offset = np.array([a[0], 0.0, 0.0, 0.0])
    q = offset + sign * a * c
    qd = -sign * a * w * s
    qdd = -sign * a * w * w * c
    if psi_coupling is not None:
        q[:, 3], qd[:, 3], qdd[:, 3] = psi_coupling * q[:, 1], psi_coupling * qd[:, 1], psi_coupling * qdd[:, 1]
    return q, qd, qdd


TRAJECTORIES = {"sine": sine_eq17}
