"""Two-hinge ankle-foot model, robot kinematics (eq. 1-3) and the DE solvers (eq. 4)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kafsim.design.ankle_foot import (
    FootMotion, N_TARGETS, axis_rotation, sole_points, target_trajectories, two_hinge_model,
    two_hinge_points,
)
from kafsim.design.axis_search import anatomical_problem, planted_problem, solve
from kafsim.design.differential_evolution import DESettings, _two_others, paper_de, scipy_de
from kafsim.design.robot_axis import (
    ALPHA_RANGE, AxisProblem, L_RANGE_M, N_VARIABLES, PHI_RANGE, PSI_RANGE, design_bounds,
    pack, robot_point, robot_points, rot_x, rot_y, rot_z, unpack,
)
from kafsim.errors import InputError

RNG = np.random.default_rng(12345)
deg = np.deg2rad


# ----------------------------------------------------------------- robot kinematics, eq. 1


@pytest.mark.parametrize("rot", [rot_x, rot_y, rot_z])
def test_rotations_are_proper(rot):
    r = rot(RNG.uniform(-3, 3, size=7))
    assert r.shape == (7, 3, 3)
    assert np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3))
    assert np.allclose(np.linalg.det(r), 1.0)


def test_rotation_signs_follow_the_conventions():
    toe = np.array([0.0, 0.1, 0.0])
    assert (rot_x(deg(10)) @ toe)[2] > 0          # +alpha: toes up = dorsiflexion
    assert (rot_z(deg(10)) @ toe)[0] < 0          # +phi: toes medial (-x) = adduction
    lateral_sole = np.array([0.04, 0.0, -0.06])
    assert (rot_y(deg(10)) @ lateral_sole)[2] < -0.06  # +psi: lateral border down = supination


def test_vectorised_eq1_matches_the_matrix_form():
    p0 = sole_points(1.7)
    n, k = 4, 11
    length = RNG.uniform(*L_RANGE_M, size=n)
    phi, alpha, psi = (RNG.uniform(-1, 1, size=(n, k)) for _ in range(3))
    out = robot_points(p0, length, phi, alpha, psi)
    assert out.shape == (n, k, 3, 3)
    for a in range(n):
        for i in range(k):
            for j in range(3):
                ref = robot_point(p0[j], length[a], phi[a, i], alpha[a, i], psi[a, i])
                assert np.allclose(out[a, i, j], ref, atol=1e-15)


def test_points_on_the_sp_axis_do_not_move_under_psi():
    length = 0.012
    on_axis = np.array([[0.0, -0.05, -length], [0.0, 0.13, -length]])
    moved = robot_points(on_axis, [length], np.zeros((1, 5)), np.zeros((1, 5)),
                         deg(np.linspace(-40, 40, 5))[None])
    assert np.allclose(moved, on_axis, atol=1e-15)
    off_axis = robot_points(on_axis + [0, 0, 0.01], [length], np.zeros((1, 1)),
                            np.zeros((1, 1)), deg([[20.0]]))
    assert not np.allclose(off_axis[0, 0], on_axis + [0, 0, 0.01])


def test_with_l_zero_the_robot_is_a_ball_joint_at_b():
    p0 = sole_points(1.8)
    out = robot_points(p0, [0.0], *RNG.uniform(-0.8, 0.8, size=(3, 1, 11)))
    assert np.allclose(np.linalg.norm(out, axis=-1), np.linalg.norm(p0, axis=-1))
    out_l = robot_points(p0, [0.03], *RNG.uniform(-0.8, 0.8, size=(3, 1, 11)))
    assert not np.allclose(np.linalg.norm(out_l, axis=-1), np.linalg.norm(p0, axis=-1))


# ------------------------------------------------------------- design vector and cost, eq. 2-3


def test_design_vector_layout_and_bounds():
    phi, alpha, psi = (RNG.uniform(-1, 1, 11) for _ in range(3))
    w = pack(0.004, phi, alpha, psi)
    assert w.shape == (N_VARIABLES,) == (34,)
    length, p, a, s = unpack(w)
    assert length == 0.004 and np.array_equal(p, phi) and np.array_equal(a, alpha)
    assert np.array_equal(s, psi)
    lo, hi = design_bounds()
    assert (lo[0], hi[0]) == L_RANGE_M
    assert np.allclose(np.rad2deg([lo[1], hi[1]]), [-60, 60]) and lo[1] == PHI_RANGE[0]
    assert np.allclose(np.rad2deg([lo[12], hi[12]]), [-70, 60]) and hi[22] == ALPHA_RANGE[1]
    assert np.allclose(np.rad2deg([lo[23], hi[33]]), [-50, 50]) and hi[33] == PSI_RANGE[1]
    with pytest.raises(InputError):
        unpack(np.zeros(33))


def test_cost_is_eq3_and_vectorised_equals_loop():
    problem = anatomical_problem()
    pop = RNG.uniform(*problem.bounds, size=(20, 34))
    vec = problem.cost(pop)
    assert vec.shape == (20,)
    assert np.allclose(vec, [problem.cost_loop(w) for w in pop], rtol=1e-12)
    assert isinstance(problem.cost(pop[0]), float)
    # a rigid shift d of every target by |d| = 2 mm costs 3 markers * 2 mm (eq. 3 / 11)
    shifted = AxisProblem(problem.design_points(pop[0]) + [0.0, 0.0012, 0.0016], problem.p0)
    assert shifted.cost(pop[0]) == pytest.approx(3 * 0.002, rel=1e-12)


def test_planted_targets_have_zero_cost_at_the_truth():
    problem, w_true = planted_problem(0.012)
    assert problem.cost(w_true) < 1e-15
    w = w_true.copy()
    w[0] += 0.0005
    assert problem.cost(w) > 1e-5  # 0.5 mm off in L is visible (> 0.01 mm)


# ---------------------------------------------------------------- two-hinge ankle-foot model


def _projection_angles(e):
    return (np.degrees(np.arctan2(-e[2], e[0])), np.degrees(np.arctan2(-e[1], e[0])))


def test_inman_axes_have_the_published_inclinations():
    m = two_hinge_model(1.7, "inman")
    assert np.allclose(_projection_angles(m.talocrural.direction), [8.0, 6.0])
    e = m.subtalar.direction
    assert np.degrees(np.arctan2(e[2], e[1])) == pytest.approx(42.0)   # from horizontal
    assert np.degrees(np.arctan2(-e[0], e[1])) == pytest.approx(23.0)  # medial of the foot
    assert np.allclose(m.talocrural.point, 0.0)                        # through B
    assert np.allclose(np.linalg.norm([m.talocrural.direction, e], axis=1), 1.0)


def test_gait2392_axes_and_subtalar_position_scale_with_height():
    a, b = two_hinge_model(1.5, "gait2392"), two_hinge_model(1.8, "gait2392")
    assert np.allclose(b.subtalar.point * 1e3, [7.92, -48.77, -41.95])
    assert np.allclose(a.subtalar.point, b.subtalar.point * 1.5 / 1.8)
    assert np.allclose(a.subtalar.direction, b.subtalar.direction)
    with pytest.raises(InputError, match="preset"):
        two_hinge_model(1.7, "unknown")


def test_sole_points_follow_winter_proportions():
    p = sole_points(1.7)
    assert np.allclose(p[:, 2], -0.039 * 1.7)                  # ankle height
    assert p[2, 0] - p[1, 0] == pytest.approx(0.055 * 1.7)     # foot width
    assert p[1, 1] - p[0, 1] == pytest.approx(0.725 * 0.152 * 1.7)
    assert p[1, 0] < 0 < p[2, 0]                               # M medial, N lateral
    assert np.allclose(sole_points(2.0), sole_points(1.7) * 2.0 / 1.7)
    for bad in (1.39, 2.11, float("nan"), "tall"):
        with pytest.raises(InputError, match="height"):
            sole_points(bad)


@pytest.mark.parametrize("preset", ["inman", "gait2392"])
def test_two_hinge_motion_is_rigid_and_fixes_its_axes(preset):
    m = two_hinge_model(1.7, preset)
    p0 = sole_points(1.7)
    tc, st_ = deg(np.linspace(-30, 20, 7)), deg(np.linspace(25, -15, 7))
    moved = two_hinge_points(p0, tc, st_, m)
    pair = lambda p: np.linalg.norm(p[..., :, None, :] - p[..., None, :, :], axis=-1)  # noqa
    assert np.allclose(pair(moved), pair(p0))
    # points on the TC axis do not move under a pure TC rotation
    tc_line = m.talocrural.point + np.outer([-0.04, 0.05], m.talocrural.direction)
    assert np.allclose(two_hinge_points(tc_line, tc, np.zeros(7), m), tc_line)
    # points on the ST axis do not move under a pure ST rotation
    st_line = m.subtalar.point + np.outer([-0.03, 0.07], m.subtalar.direction)
    assert np.allclose(two_hinge_points(st_line, np.zeros(7), st_, m), st_line)
    # the ST axis is carried by the talus: foot = R_tc (S + R_st (p0 - S)), which is not
    # the same as turning about the ST axis left where it was in the neutral posture
    s, r_tc = m.subtalar.point, axis_rotation(m.talocrural.direction, tc[0])
    r_st = axis_rotation(m.subtalar.direction, st_[0])
    carried = (r_tc @ (s + (p0 - s) @ r_st.T).T).T
    assert np.allclose(moved[0], carried)
    fixed_axis = s + ((p0 @ r_tc.T) - s) @ r_st.T
    assert not np.allclose(moved[0], fixed_axis, atol=1e-3)


@pytest.mark.parametrize("preset", ["inman", "gait2392"])
def test_two_hinge_signs_dorsiflexion_and_inversion(preset):
    m = two_hinge_model(1.7, preset)
    p0 = sole_points(1.7)
    up = two_hinge_points(p0, [deg(15)], [0.0], m)[0]
    assert up[1, 2] > p0[1, 2] and up[0, 2] < p0[0, 2]        # toes up, heel down
    inv = two_hinge_points(p0, [0.0], [deg(15)], m)[0]
    assert inv[1, 2] - inv[2, 2] > p0[1, 2] - p0[2, 2]          # medial border raised
    assert inv[1, 0] < p0[1, 0]                                 # forefoot turns medially


def test_target_trajectories_shape_and_end_points():
    motion = FootMotion()
    targets, p0 = target_trajectories(1.7, motion)
    assert targets.shape == (N_TARGETS, 3, 3) == (11, 3, 3)
    tc, st_ = motion.angles()
    assert tc[0] == pytest.approx(deg(15)) and st_[-1] == pytest.approx(deg(20))
    m = two_hinge_model(1.7)
    assert np.allclose(targets[-1], two_hinge_points(p0, tc[-1:], st_[-1:], m)[0])
    still, _ = target_trajectories(1.7, FootMotion(0.0, 0.0, 0.0, 0.0))
    assert np.allclose(still, p0)


def test_axis_rotation_is_rodrigues():
    e = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    r = axis_rotation(e, [0.4, -1.1])
    assert np.allclose(r @ e, e)
    assert np.allclose(axis_rotation([1, 0, 0], 0.7), rot_x(0.7))
    assert np.allclose(axis_rotation([0, 1, 0], 0.7), rot_y(0.7))


# ------------------------------------------------------------------------------ DE, eq. 4


@settings(max_examples=40, deadline=None)
@given(n=st.integers(5, 40), best=st.integers(0, 39), seed=st.integers(0, 2**32 - 1))
def test_r1_r2_differ_from_each_other_i_and_best(n, best, seed):
    best %= n
    r1, r2 = _two_others(np.random.default_rng(seed), n, best)
    i = np.arange(n)
    assert np.all(r1 != r2) and np.all(r1 != i) and np.all(r2 != i)
    assert np.all(r1 != best) and np.all(r2 != best)


def _sphere(x):
    return np.sum((x - 0.3) ** 2, axis=-1)


@pytest.mark.parametrize("solver", [paper_de, scipy_de])
def test_de_is_deterministic_bounded_and_converges(solver):
    lo, hi = -np.ones(6), np.ones(6)
    a = solver(_sphere, (lo, hi), generations=150, seed=7)
    b = solver(_sphere, (lo, hi), generations=150, seed=7)
    c = solver(_sphere, (lo, hi), generations=150, seed=8)
    assert np.array_equal(a.x, b.x) and a.cost == b.cost
    assert not np.array_equal(a.x, c.x)
    assert np.all((a.x >= lo) & (a.x <= hi))
    assert a.cost < 1e-8 and np.allclose(a.x, 0.3, atol=1e-4)
    assert a.generations == 150 and a.evaluations == 100 * 151
    assert a.history.shape == (151,) and np.all(np.diff(a.history) <= 0)
    assert a.history[-1] == a.cost


def test_paper_de_stops_at_the_target_cost_and_on_callback():
    lo, hi = -np.ones(4), np.ones(4)
    r = paper_de(_sphere, (lo, hi), generations=500, seed=1, target_cost=1e-3)
    assert r.cost <= 1e-3 and r.generations < 500
    seen = []
    r = paper_de(_sphere, (lo, hi), generations=500, seed=1,
                 callback=lambda g, f: seen.append((g, f)) or g >= 10)
    assert r.generations == 10 and [g for g, _ in seen] == list(range(1, 11))


def test_de_rejects_bad_settings():
    with pytest.raises(InputError, match="generations"):
        paper_de(_sphere, (-np.ones(2), np.ones(2)), generations=0)
    with pytest.raises(InputError, match="seed"):
        scipy_de(_sphere, (-np.ones(2), np.ones(2)), generations=5, seed=1.5)
    with pytest.raises(InputError, match="pop_size"):
        DESettings(pop_size=3)
    with pytest.raises(InputError, match="crossover"):
        DESettings(crossover=1.5)


# ----------------------------------------------------------------- planted answer (issue 7)


@pytest.mark.parametrize("solver", ["paper", "scipy"])
def test_planted_answer_is_recovered(solver):
    problem, w_true = planted_problem(0.012)
    r = solve(problem, solver, generations=400, seed=3)
    assert abs(r.length_mm - 12.0) < 0.5
    assert r.cost_mm < 0.1
    assert np.allclose(r.de.x[1:], w_true[1:], atol=deg(0.1))  # and the angles


#: docs/kinematics.md, table of the searches: L (mm) of the paper's DE after 3000 generations
DOCUMENTED_L_MM = {"inman": -8.76, "gait2392": 2.98}


def test_anatomical_search_beats_the_ball_joint_at_b():
    """The optimum is at least as good as putting the S/P axis through B (L = 0) with the
    best angles, and the two presets give different optima (docs/kinematics.md)."""
    costs = {}
    for axes in ("inman", "gait2392"):
        problem = anatomical_problem(axes=axes)
        free = solve(problem, "paper", generations=600, seed=0)
        through_b = AxisProblem(problem.targets, problem.p0, l_range=(0.0, 1e-12))
        fixed = solve(through_b, "paper", generations=600, seed=0)
        assert free.cost_mm <= fixed.cost_mm + 1e-6
        # the documented optima (docs/kinematics.md, 3000 generations): not merely inside the
        # search range, which the search cannot leave
        assert free.length_mm == pytest.approx(DOCUMENTED_L_MM[axes], abs=1.0)
        costs[axes] = free.cost_mm
    assert costs["gait2392"] < costs["inman"]
