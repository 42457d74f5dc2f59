"""Session metrics shared by the run summary and ``kafsim inspect`` (one implementation, so they agree).

Example
-------
>>> import numpy as np
>>> ref = np.zeros((4, 4)); meas = np.full((4, 4), np.radians(2.0))
>>> {k: round(v, 9) for k, v in rms_tracking_error_deg(ref, meas).items()}
{'theta': 2.0, 'phi': 2.0, 'alpha': 2.0}
"""

from __future__ import annotations

import numpy as np

__all__ = ["TRACKED_JOINTS", "rms_tracking_error_deg"]

#: the motor-driven joints whose tracking is scored (psi is passive)
TRACKED_JOINTS = ("theta", "phi", "alpha")


def rms_tracking_error_deg(ref, measured) -> dict[str, float]:
    """Root-mean-square tracking error of theta, phi and alpha over all rows, in degrees.

    Parameters
    ----------
    ref, measured : (n, 3) or (n, 4) array
        Reference and measured joint angles, rad, columns theta, phi, alpha[, psi]; same shape.

    Returns
    -------
    dict
        ``{"theta": e, "phi": e, "alpha": e}`` with ``e = degrees(sqrt(mean((ref - measured)**2)))``
        per column; NaN for all three if there are no rows.

    Raises
    ------
    ValueError
        Shapes differ or are not (n, 3) / (n, 4).
    """
    ref = np.asarray(ref, dtype=np.float64)
    measured = np.asarray(measured, dtype=np.float64)
    if ref.shape != measured.shape or ref.ndim != 2 or ref.shape[1] not in (3, 4):
        raise ValueError(f"ref {ref.shape} and measured {measured.shape} must both be (n, 3) or (n, 4)")
    if ref.shape[0] == 0:
        return {j: float("nan") for j in TRACKED_JOINTS}
    err = ref[:, :3] - measured[:, :3]
    rms = np.degrees(np.sqrt(np.mean(err * err, axis=0)))
    return {j: float(v) for j, v in zip(TRACKED_JOINTS, rms)}
