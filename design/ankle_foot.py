"""Two-hinge-joint model of the ankle-foot complex and the optimisation targets (paper section 3).

The paper (Alipour et al., section 3, Figure 2a, after van den Bogert et al. [35] and Dul &
Johnson [50]) models the ankle-foot complex as three rigid bodies -- shank, talus and foot --
joined by two fixed hinges: the talocrural (TC) axis between shank and talus and the subtalar
(ST) axis between talus and foot. Three sole points ``P``, ``M`` and ``N`` locate the foot; their
trajectories about the fixed ankle point ``B`` during a combined P/D and I/E motion (Figure 3)
give the eleven target points per marker used by the cost of eq. 3.

Frame (right leg, neutral posture, foot perpendicular to the shank): x lateral, y anterior,
z up along the shank; the ankle point ``B`` is the origin. Lengths in metres, angles in radians.

Sources (see ``docs/kinematics.md``):

* axis orientations and positions, preset ``"gait2392"`` (default, :data:`DEFAULT_AXES`): the
  generic OpenSim gait2392 model (Delp et al. 1990), ankle_r and subtalar_r axes, rotated into
  this frame. One published model gives both the axes and the joint centres, so the two hinges
  are mutually consistent (docs/kinematics.md, "Why gait2392 is the default").
* axis orientations, preset ``"inman"`` (the alternative): Inman, *The Joints of the Ankle* (1976)
  mean values -- TC axis 8 deg below horizontal towards lateral in the frontal plane and
  6 deg posterior towards lateral in the transverse plane; ST axis rising 42 deg from the
  horizontal towards anterior and running 23 deg medial to the foot's long axis.
* ST axis position (both presets; Inman gives orientations only): the gait2392 subtalar joint
  centre, 48.77 mm posterior, 41.95 mm inferior and 7.92 mm lateral of the ankle centre for
  the model's 1.8 m stature, scaled by ``H / 1.8``. The TC axis passes through ``B``.
* sole points: Winter, *Biomechanics and Motor Control of Human Movement* (4th ed. 2009,
  Fig. 4.1): foot length 0.152 H, foot width 0.055 H, ankle height 0.039 H. Where along the
  foot the heel and metatarsal heads lie is not in Winter's figure; see
  :data:`HEEL_BEHIND_ANKLE` and :data:`MT1_FROM_HEEL` / :data:`MT5_FROM_HEEL`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kafsim.errors import InputError, check_range

__all__ = [
    "DEFAULT_AXES", "HEIGHT_RANGE_M", "DEFAULT_HEIGHT_M", "N_TARGETS", "MARKERS",
    "WINTER_FOOT_LENGTH", "WINTER_FOOT_WIDTH", "WINTER_ANKLE_HEIGHT",
    "HEEL_BEHIND_ANKLE", "MT1_FROM_HEEL", "MT5_FROM_HEEL",
    "HingeAxis", "TwoHingeModel", "FootMotion",
    "axis_from_projections", "axis_rotation", "two_hinge_model", "sole_points",
    "two_hinge_points", "target_trajectories",
]

#: the two-hinge preset used unless another is asked for: gait2392's axes *and* joint centres,
#: one self-consistent published model (docs/kinematics.md)
DEFAULT_AXES = "gait2392"

#: statures the model accepts, m (the robot itself fits 1.6-1.9 m, paper section 3)
HEIGHT_RANGE_M = (1.4, 2.1)
#: the paper's average subject, m (section 3, Figure 3)
DEFAULT_HEIGHT_M = 1.7
#: target points per trajectory (paper section 3: "eleven points from each trajectory")
N_TARGETS = 11
#: sole markers in the order used everywhere: heel, first and fifth metatarsal heads
MARKERS = ("P", "M", "N")

#: Winter (2009) Fig. 4.1 segment proportions, fraction of stature H
WINTER_FOOT_LENGTH = 0.152
WINTER_FOOT_WIDTH = 0.055
WINTER_ANKLE_HEIGHT = 0.039
#: back of the heel behind the ankle point, fraction of foot length. gait2392 places the
#: calcaneus origin (posterior heel) 48.77 mm behind the ankle centre of a 1.8 m model whose
#: Winter foot length is 0.152 * 1.8 = 273.6 mm: 48.77 / 273.6 = 0.178.
HEEL_BEHIND_ANKLE = 0.178
#: first / fifth metatarsal heads from the back of the heel, fraction of foot length
#: (the usual shoe-last proportions of the oblique metatarsophalangeal line).
MT1_FROM_HEEL = 0.725
MT5_FROM_HEEL = 0.635

#: gait2392 subtalar joint centre relative to the ankle centre, this frame, m, at 1.8 m
_GAIT2392_ST_POINT = np.array([0.00792, -0.04877, -0.04195])
_GAIT2392_HEIGHT = 1.8
# gait2392 axes, OpenSim frame (x anterior, y up, z lateral) -> this frame (x lat, y ant, z up)
_GAIT2392_TC_AXIS = np.array([0.97912632, -0.10501355, -0.17402245])
_GAIT2392_ST_AXIS = np.array([-0.12094949, 0.78717961, 0.60474746])


@dataclass(frozen=True)
class HingeAxis:
    """A fixed hinge: a point on the axis (m) and a unit direction.

    Positive rotation follows the right-hand rule about ``direction``.
    """

    point: np.ndarray
    direction: np.ndarray


@dataclass(frozen=True)
class TwoHingeModel:
    """The two hinges of the ankle-foot complex in the neutral posture.

    Attributes
    ----------
    talocrural : HingeAxis
        Shank -> talus. Positive rotation is dorsiflexion.
    subtalar : HingeAxis
        Talus -> foot, fixed in the talus. Positive rotation is inversion.
    preset : str
        Name of the source of the orientations.
    """

    talocrural: HingeAxis
    subtalar: HingeAxis
    preset: str


@dataclass(frozen=True)
class FootMotion:
    """A combined P/D and I/E motion sampled at ``n`` equally spaced instants.

    The joint angles (rad) run linearly from the start to the end values: by default from
    dorsiflexion with eversion to plantarflexion with inversion, within the human ROM the
    paper quotes (30 deg dorsiflexion, 40 deg plantarflexion) and the usual 2:1
    inversion/eversion ratio of the subtalar joint.

    Attributes
    ----------
    tc_start, tc_end : float
        Talocrural angle at the first and last sample, rad (positive = dorsiflexion).
    st_start, st_end : float
        Subtalar angle at the first and last sample, rad (positive = inversion).
    n : int
        Number of samples (the paper uses eleven).
    """

    tc_start: float = np.deg2rad(15.0)
    tc_end: float = np.deg2rad(-25.0)
    st_start: float = np.deg2rad(-10.0)
    st_end: float = np.deg2rad(20.0)
    n: int = N_TARGETS

    def angles(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the talocrural and subtalar angles, rad, each of shape ``(n,)``."""
        s = np.linspace(0.0, 1.0, self.n)
        return (self.tc_start + s * (self.tc_end - self.tc_start),
                self.st_start + s * (self.st_end - self.st_start))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def axis_from_projections(lateral: float = 0.0, anterior: float = 0.0, up: float = 0.0,
                          *, frontal: float | None = None, transverse: float | None = None,
                          sagittal: float | None = None) -> np.ndarray:
    """Unit axis direction from the angles of its projections on the anatomical planes.

    Parameters
    ----------
    lateral, anterior, up : float
        Sign (+1, -1) of the axis' main component and, for the others, the sign of each
        secondary component; the magnitudes follow from the projection angles.
    frontal : float, optional
        Angle (rad) of the projection on the frontal (x-z) plane from the x axis.
    transverse : float, optional
        Angle (rad) of the projection on the transverse (x-y) plane: from the x axis for a
        mainly lateral axis, from the y axis for a mainly anterior one.
    sagittal : float, optional
        Angle (rad) of the projection on the sagittal (y-z) plane from the y axis.

    Returns
    -------
    numpy.ndarray
        Unit vector, shape ``(3,)``.

    Examples
    --------
    Inman's talocrural axis: lateral, dipping 8 deg in the frontal plane and 6 deg backwards:

    >>> import numpy as np
    >>> e = axis_from_projections(lateral=1, anterior=-1, up=-1,
    ...                           frontal=np.deg2rad(8), transverse=np.deg2rad(6))
    >>> bool(e[0] > 0.98 and e[1] < 0 and e[2] < 0)
    True
    """
    if frontal is not None:  # mainly lateral axis: x = 1
        v = [lateral, anterior * np.tan(transverse or 0.0), up * np.tan(frontal)]
    else:  # mainly anterior axis: y = 1
        v = [lateral * np.tan(transverse or 0.0), anterior, up * np.tan(sagittal or 0.0)]
    return _unit(v)


def axis_rotation(direction, angle) -> np.ndarray:
    """Rotation matrices about a unit axis (Rodrigues' formula), vectorised over ``angle``.

    Parameters
    ----------
    direction : array_like, shape (3,)
        Unit axis.
    angle : array_like
        Angles, rad, any shape ``S``.

    Returns
    -------
    numpy.ndarray
        Shape ``S + (3, 3)``.
    """
    k = _unit(direction)
    a = np.asarray(angle, dtype=float)[..., None, None]
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(a) * kx + (1.0 - np.cos(a)) * (kx @ kx)


def _check_height(height: float) -> float:
    return check_range("height", height, *HEIGHT_RANGE_M, unit="m")


def two_hinge_model(height: float = DEFAULT_HEIGHT_M, preset: str = DEFAULT_AXES) -> TwoHingeModel:
    """The talocrural and subtalar axes for a subject of stature ``height``.

    Parameters
    ----------
    height : float
        Stature, m, in :data:`HEIGHT_RANGE_M`.
    preset : {"gait2392", "inman"}
        Source of the axis orientations (module docstring).

    Returns
    -------
    TwoHingeModel
    """
    h = _check_height(height)
    if preset == "inman":
        tc = axis_from_projections(lateral=1, anterior=-1, up=-1,
                                   frontal=np.deg2rad(8.0), transverse=np.deg2rad(6.0))
        st = axis_from_projections(lateral=-1, anterior=1, up=1,
                                   sagittal=np.deg2rad(42.0), transverse=np.deg2rad(23.0))
    elif preset == "gait2392":
        tc, st = _unit(_GAIT2392_TC_AXIS), _unit(_GAIT2392_ST_AXIS)
    else:
        raise InputError("preset", preset, "'gait2392' or 'inman'")
    st_point = _GAIT2392_ST_POINT * (h / _GAIT2392_HEIGHT)
    return TwoHingeModel(HingeAxis(np.zeros(3), tc), HingeAxis(st_point, st), preset)


def sole_points(height: float = DEFAULT_HEIGHT_M) -> np.ndarray:
    """Neutral-posture coordinates of the sole points P, M, N, m.

    ``P`` is the back of the heel, ``M`` the first (medial) and ``N`` the fifth (lateral)
    metatarsal head, all on the sole plane ``z = -0.039 H`` (Winter's ankle height); the
    metatarsal heads lie on the borders of the forefoot, ``x = -/+ 0.055 H / 2``.

    Parameters
    ----------
    height : float
        Stature, m, in :data:`HEIGHT_RANGE_M`.

    Returns
    -------
    numpy.ndarray
        Shape ``(3, 3)``: rows P, M, N; columns x, y, z.
    """
    h = _check_height(height)
    length, half_width = WINTER_FOOT_LENGTH * h, WINTER_FOOT_WIDTH * h / 2.0
    z = -WINTER_ANKLE_HEIGHT * h
    heel_y = -HEEL_BEHIND_ANKLE * length
    return np.array([
        [0.0, heel_y, z],
        [-half_width, heel_y + MT1_FROM_HEEL * length, z],
        [half_width, heel_y + MT5_FROM_HEEL * length, z],
    ])


def two_hinge_points(points, tc_angle, st_angle, model: TwoHingeModel) -> np.ndarray:
    """Positions of foot points after a talocrural and a subtalar rotation.

    The subtalar axis is fixed in the talus, so the foot point ``p0`` moves to
    ``T + R_tc (S + R_st (p0 - S) - T)`` with ``T``, ``S`` points on the two axes.

    Parameters
    ----------
    points : array_like, shape (m, 3)
        Foot points in the neutral posture, m.
    tc_angle, st_angle : array_like, shape (n,)
        Talocrural (positive = dorsiflexion) and subtalar (positive = inversion) angles, rad.
    model : TwoHingeModel
        The two hinges.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, m, 3)``, m.
    """
    p0 = np.asarray(points, dtype=float)
    tc, st = model.talocrural, model.subtalar
    r_tc = axis_rotation(tc.direction, np.atleast_1d(tc_angle))
    r_st = axis_rotation(st.direction, np.atleast_1d(st_angle))
    in_talus = np.einsum("nij,mj->nmi", r_st, p0 - st.point) + st.point
    return np.einsum("nij,nmj->nmi", r_tc, in_talus - tc.point) + tc.point


def target_trajectories(height: float = DEFAULT_HEIGHT_M, motion: FootMotion | None = None,
                        preset: str = DEFAULT_AXES) -> tuple[np.ndarray, np.ndarray]:
    """The paper's target points (Figure 3): P, M, N about the fixed ankle point B.

    Parameters
    ----------
    height : float
        Stature, m (default 1.7 m, the paper's subject).
    motion : FootMotion, optional
        The combined P/D and I/E motion (default :class:`FootMotion()`).
    preset : {"gait2392", "inman"}
        Source of the axis orientations.

    Returns
    -------
    targets : numpy.ndarray
        Shape ``(n, 3, 3)``: sample, marker (P, M, N), coordinate; m.
    p0 : numpy.ndarray
        Shape ``(3, 3)``: the markers in the neutral posture, m (eq. 1's ``P'_0``).
    """
    motion = motion or FootMotion()
    p0 = sole_points(height)
    tc, st = motion.angles()
    return two_hinge_points(p0, tc, st, two_hinge_model(height, preset)), p0
