"""mink IK streams: reachability, limits, determinism, stacking heights, descent."""

from __future__ import annotations

import math

import numpy as np
import pytest

from boxels.scene import ObjectSpec
from planning.motion.collision import CollisionWorld
from planning.motion.grasps import gripper_rotation, sample_grasps
from planning.motion.ik import ArmIK, IKConfig, IKError
from planning.motion.kinematics import (
    compute_kin,
    compute_stack_kin,
    descent,
    lift_path,
    placement_on_boxel,
    placement_on_support,
    placement_positions,
    top_down_in_reach,
)


@pytest.fixture(scope="module")
def ik():
    return ArmIK()


def _cube(name, pos, size=0.05, yaw=0.0):
    return ObjectSpec(name, size=(size, size, size), pos=pos, yaw=yaw)


def _assert_at(ik, q, pos, rot):
    p, r = ik.forward(q)
    assert np.linalg.norm(p - pos) <= 1e-3
    c = (np.trace(rot.T @ r) - 1) / 2
    assert math.acos(min(1.0, c)) <= 0.01
    assert np.all(q >= ik.lower) and np.all(q <= ik.upper)


def test_reachable_table_targets_all_solve(ik):
    rng = np.random.default_rng(3)
    failures = []
    for _ in range(60):
        pos = np.array([rng.uniform(0.3, 0.75), rng.uniform(-0.3, 0.3), rng.uniform(0.05, 0.25)])
        yaw = float(rng.uniform(-math.pi, math.pi))
        sols = list(ik.solutions(pos, yaw))
        if not sols:
            failures.append((pos, yaw))
            continue
        for s in sols:
            _assert_at(ik, s.q, pos, gripper_rotation(yaw))
    assert not failures


def test_unreachable_target_reports_failure(ik):
    far = np.array([1.4, 0.0, 0.1])
    assert list(ik.solutions(far, 0.0)) == []
    res = ik.solve(far, gripper_rotation(0.0), ik.home)
    assert not res.success
    assert res.pos_error > 0.3
    assert res.iterations == ik.config.max_iters


def test_solutions_are_distinct_and_deterministic(ik):
    cube = _cube("c", (0.55, -0.12, 0.025))
    g = next(sample_grasps(cube))
    a = [s.q for s in compute_kin(ik, cube, g, cube.aabb())]
    b = [s.q for s in compute_kin(ArmIK(), cube, g, cube.aabb())]
    assert len(a) >= 2
    assert len(a) == len(b)
    for qa, qb in zip(a, b, strict=True):
        np.testing.assert_array_equal(qa, qb)
    for i in range(len(a)):
        for j in range(i):
            assert np.max(np.abs(a[i] - a[j])) >= ik.config.distinct_tol


def test_joint_limit_violations_are_rejected():
    ik = ArmIK()
    pos = np.array([0.5, 0.0, 0.15])
    free = next(ik.solutions(pos, -math.pi / 2))
    # Narrow joint 4's accepted range to exclude what the solver finds: it must refuse it.
    ik.upper[3] = free.q[3] - 0.2
    res = ik.solve(pos, gripper_rotation(-math.pi / 2), free.q)
    assert res.pos_error <= 1e-3 and not res.success


def test_pick_solution_records_target_exclusion(ik):
    cube = _cube("t", (0.5, 0.1, 0.025))
    g = next(sample_grasps(cube))
    sol = next(compute_kin(ik, cube, g, cube.aabb()))
    assert sol.kind == "pick"
    assert sol.exclude == frozenset({"t"})
    assert sol.attachment.object_name == "t"
    np.testing.assert_allclose(sol.approach_pos, [0.5, 0.1, 0.125])
    _assert_at(ik, sol.q, sol.approach_pos, sol.rotation)


def test_place_on_a_free_boxel(ik):
    cube = _cube("p", (0.5, 0.1, 0.025), yaw=0.3)
    boxel = (np.array([0.4, -0.2, 0.0]), np.array([0.5, -0.1, 0.12]))
    g = next(sample_grasps(cube))
    sol = next(compute_kin(ik, cube, g, boxel))
    assert sol.kind == "place"
    assert sol.exclude == frozenset()
    np.testing.assert_allclose(sol.object_pos, [0.45, -0.15, 0.025])
    np.testing.assert_allclose(placement_on_boxel(cube, boxel), sol.object_pos)
    assert sol.object_yaw == 0.0  # set down square to the axes: placement_yaw(0.3)
    assert sol.grasp.closing_yaw(cube, 0.0) == pytest.approx(g.closing_yaw(cube) - 0.3)
    _assert_at(ik, sol.q, sol.approach_pos, sol.rotation)


def test_a_far_cell_is_placed_at_its_spot_in_reach(ik):
    # a free cell at the table's far corner (clutter, 12 occluders): its centre is
    # 0.83 m out, past the arm's top-down reach; most of its floor is not
    cube = _cube("p", (0.5, 0.1, 0.025))
    boxel = (np.array([0.675, 0.098, 0.0]), np.array([0.85, 0.581, 0.3]))
    centre, near = placement_positions(cube, boxel)
    np.testing.assert_allclose(centre, placement_on_boxel(cube, boxel))
    assert not list(ik.solutions(centre + [0, 0, 0.1], 0.0))
    assert np.hypot(*near[:2]) < np.hypot(*centre[:2]) - 0.1
    assert np.all(near[:2] - 0.025 >= boxel[0][:2] - 1e-9)  # the footprint stays in the cell
    assert np.all(near[:2] + 0.025 <= boxel[1][:2] + 1e-9)
    assert near[2] == pytest.approx(0.025)
    sols = list(compute_kin(ik, cube, next(sample_grasps(cube)), boxel))
    assert sols and all(s.kind == "place" for s in sols)
    np.testing.assert_allclose(sols[0].object_pos, near)
    _assert_at(ik, sols[0].q, sols[0].approach_pos, sols[0].rotation)
    # a cell in reach is tried at its centre first; a rotated footprint stays inside
    box2 = (np.array([0.3, 0.0, 0.0]), np.array([0.42, 0.2, 0.3]))
    slab = ObjectSpec("s", size=(0.1, 0.04, 0.05), pos=(0.5, 0.1, 0.025), yaw=1.5)
    spots = placement_positions(slab, box2)
    np.testing.assert_allclose(spots[0], placement_on_boxel(slab, box2))
    for spot in spots:  # turned a quarter: 0.04 along x, 0.1 along y
        assert box2[0][0] + 0.02 - 1e-9 <= spot[0] <= box2[1][0] - 0.02 + 1e-9
        assert box2[0][1] + 0.05 - 1e-9 <= spot[1] <= box2[1][1] - 0.05 + 1e-9
    first = next(compute_kin(ik, slab, next(sample_grasps(slab)), box2))
    np.testing.assert_allclose(first.object_pos, spots[0])


def test_top_down_reach_table_matches_the_solver(ik):
    from planning.motion.kinematics import (
        REACH_MARGIN_M,
        REACH_NEAR_MARGIN_M,
        TOP_DOWN_REACH,
        measure_top_down_reach,
    )

    for row, again in zip(
        [TOP_DOWN_REACH[4], TOP_DOWN_REACH[18]],
        measure_top_down_reach(ik, [0.1, 0.45]),
        strict=True,
    ):
        assert again == pytest.approx(row, abs=0.003)
    # what top_down_in_reach refuses, the solver cannot reach, at any azimuth and yaw
    for k in range(2, 14, 3):
        z, _, r_max = TOP_DOWN_REACH[k]
        near = TOP_DOWN_REACH[k - 1 : k + 2]  # a row's height is judged with its neighbours
        lo = min(row[1] for row in near) - REACH_NEAR_MARGIN_M - 0.002
        hi = max(row[2] for row in near) + REACH_MARGIN_M + 0.002
        for phi in (-2.0, -0.6, 0.4, 1.7):
            for r in (hi, lo):
                pos = [r * math.cos(phi), r * math.sin(phi), z]
                assert not top_down_in_reach(pos)
                for yaw in (0.0, 1.0):
                    assert next(ik.solutions(pos, yaw), None) is None, (pos, yaw)
            inside = [(r_max - 0.01) * math.cos(phi), (r_max - 0.01) * math.sin(phi), z]
            assert top_down_in_reach(inside)
            assert next(ik.solutions(inside, phi), None) is not None
    # between rows too (r_min jumps from 0.10 to 0.22 m between 2.5 and 5 cm)
    for z in (0.0375, 0.2625):
        for r in [0.02 * k for k in range(1, 15)] + [0.78 + 0.02 * k for k in range(5)]:
            pos = [r, 0.0, z]
            if not top_down_in_reach(pos):
                assert next(ik.solutions(pos, ik.natural_closing_yaw(pos)), None) is None, pos
    assert top_down_in_reach([2.0, 0.0, 0.8])  # above the table's range: nothing known
    with pytest.raises(IKError, match="3 finite numbers"):
        top_down_in_reach([0.5, math.nan, 0.1])


def test_placement_yaw_is_the_nearest_quarter_turn():
    from planning.motion.kinematics import placement_yaw

    assert placement_yaw(0.3) == 0.0
    assert placement_yaw(1.0) == pytest.approx(math.pi / 2)
    assert placement_yaw(-0.8) == pytest.approx(-math.pi / 2)
    assert abs(placement_yaw(-2.5)) == pytest.approx(math.pi)  # a half turn either way


@pytest.mark.parametrize("height", [1, 2, 3, 4, 5])
def test_stack_places_exactly_on_the_current_top(ik, height):
    size = 0.05
    tower = [_cube(f"s{i}", (0.55, 0.05, size / 2 + i * size), yaw=0.1) for i in range(height)]
    held = _cube("h", (0.45, -0.2, 0.025), size=0.045, yaw=-0.4)
    g = next(sample_grasps(held))
    sol = next(compute_stack_kin(ik, held, tower[-1], g))
    assert sol.kind == "stack" and sol.support == tower[-1].name
    top = height * size
    assert sol.object_pos[2] - 0.045 / 2 == pytest.approx(top)
    np.testing.assert_allclose(sol.object_pos[:2], [0.55, 0.05])
    # The yaw follows the support's faces.
    assert abs(math.remainder(sol.object_yaw - 0.1, math.pi / 2)) < 1e-9
    # At contact the held box's bottom face rests on the top face, checked through the world.
    world = CollisionWorld([*tower, held])
    d = descent(ik, sol, world)
    assert d.ok, d.reason
    world.attach(sol.attachment)
    centre, rot = world.held_pose(d.contact_q)
    assert centre[2] - 0.045 / 2 == pytest.approx(top, abs=1.5e-3)
    np.testing.assert_allclose(centre[:2], [0.55, 0.05], atol=1.5e-3)
    assert (
        abs(math.remainder(math.atan2(rot[1, 0], rot[0, 0]) - sol.object_yaw, math.pi / 2)) < 0.01
    )
    assert placement_on_support(held, tower[-1])[0][2] == pytest.approx(sol.object_pos[2])


def test_descent_is_straight_continuous_and_reaches_contact(ik):
    cube = _cube("c", (0.6, -0.15, 0.03), size=0.06)
    g = next(sample_grasps(cube))
    sol = next(compute_kin(ik, cube, g, cube.aabb()))
    d = descent(ik, sol)
    assert d.ok
    np.testing.assert_array_equal(d.waypoints[0], sol.q)
    np.testing.assert_array_equal(d.waypoints[-1], d.contact_q)
    assert np.max(np.abs(np.diff(d.waypoints, axis=0))) < 0.25
    _assert_at(ik, d.contact_q, sol.contact_pos, sol.rotation)
    for w in d.waypoints:
        p, _ = ik.forward(w)
        # Every waypoint on the vertical line through the grasp point.
        assert np.linalg.norm(p[:2] - sol.contact_pos[:2]) <= 1e-3


def test_descent_blocked_by_a_neighbour(ik):
    cube = _cube("c", (0.5, 0.0, 0.025))
    g = next(sample_grasps(cube))  # closes along the natural yaw
    axis = np.array([math.cos(g.closing_yaw(cube)), math.sin(g.closing_yaw(cube))])
    # A neighbour right where one open finger comes down.
    n_pos = np.r_[np.array(cube.pos[:2]) + axis * 0.06, 0.025]
    neighbour = _cube("n", tuple(n_pos), size=0.04)
    world = CollisionWorld([cube, neighbour])
    sol = next(compute_kin(ik, cube, g, cube.aabb()))
    d = descent(ik, sol, world)
    assert not d.ok
    assert d.colliding_pair is not None and d.colliding_pair[1] == "n"
    assert "collision" in d.reason
    # The sampler, told about the neighbour, offers only grasps that avoid it, and those descend.
    g2 = next(sample_grasps(cube, [neighbour]))
    sol2 = next(compute_kin(ik, cube, g2, cube.aabb()))
    assert descent(ik, sol2, world).ok


def test_errors(ik):
    cube = _cube("c", (0.5, 0.0, 0.025))
    other = _cube("o", (0.5, 0.2, 0.025))
    g = next(sample_grasps(cube))
    with pytest.raises(IKError, match="grasp is for 'c'"):
        next(compute_kin(ik, other, g, other.aabb()))
    with pytest.raises(IKError, match="stacked on itself"):
        next(compute_stack_kin(ik, cube, cube, g))
    with pytest.raises(IKError, match="3 finite numbers"):
        next(ik.solutions([0.5, math.nan, 0.1], 0.0))
    with pytest.raises(IKError, match="a boxel is"):
        placement_on_boxel(cube, ([0, 0, 0], [1, 1]))
    with pytest.raises(IKError, match="n_seeds"):
        IKConfig(n_seeds=0)


def test_home_seeds_alone_also_solve_table_targets():
    plain = ArmIK(config=IKConfig(seed_table=False))
    rng = np.random.default_rng(11)
    for _ in range(15):
        pos = np.array([rng.uniform(0.35, 0.7), rng.uniform(-0.25, 0.25), rng.uniform(0.08, 0.2)])
        yaw = plain.natural_closing_yaw(pos) + float(rng.uniform(-1.2, 1.2))
        seeds = plain.seeds(pos, yaw)
        assert len(seeds) == plain.config.n_seeds
        sol = next(plain.solutions(pos, yaw))
        _assert_at(plain, sol.q, pos, gripper_rotation(yaw))


def test_seed_table_gives_a_near_solution_first(ik):
    pos = np.array([0.52, 0.13, 0.117])
    yaw = ik.natural_closing_yaw(pos) + 0.4
    seeds = ik.seeds(pos, yaw)
    assert len(seeds) == ik.config.n_seeds + 1
    p, _ = ik.forward(seeds[0])
    assert np.linalg.norm(p - pos) < 0.01
    res = ik.solve(pos, gripper_rotation(yaw), seeds[0])
    assert res.success and res.iterations <= 3


def test_grasp_preference_matches_the_arm(ik):
    # The sampler's wrist-friendly yaw is the model's home closing yaw turned to the target.
    from planning.motion.grasps import preferred_closing_yaw

    for pos in ([0.5, 0.0, 0.1], [0.4, 0.3, 0.1], [0.6, -0.25, 0.05]):
        d = math.remainder(preferred_closing_yaw(pos) - ik.natural_closing_yaw(pos), 2 * math.pi)
        assert abs(d) < 1e-3


def _finger_in_cube(ik, cube):
    """An arm configuration with one finger inside ``cube`` (closing axis along world y)."""
    rot = gripper_rotation(math.pi / 2)
    for dy in (0.04, -0.04):
        res = ik.solve((cube.pos[0], cube.pos[1] + dy, cube.pos[2] + 0.005), rot, HOME_Q)
        if res.success:
            return res.q
    raise AssertionError("no IK solution next to the cube")


HOME_Q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


def test_lift_path_rises_straight_until_clear(ik):
    cube = _cube("c", (0.5, 0.1, 0.025))
    world = CollisionWorld([cube])
    q = _finger_in_cube(ik, cube)
    assert not world.check(q)  # the finger is inside the cube
    path = lift_path(ik, q, world)
    assert path is not None and len(path) >= 2
    np.testing.assert_array_equal(path[0], q)
    assert world.check(path[-1]) and not any(world.check(w) for w in path[1:-1])
    start, _ = ik.forward(q)
    heights = []
    for w in path:
        p, r = ik.forward(w)
        assert np.linalg.norm(p[:2] - start[:2]) <= 1.5e-3  # straight up
        heights.append(p[2])
    assert np.all(np.diff(heights) > 0.005) and heights[-1] - heights[0] <= 0.15 + 1e-3
    assert np.max(np.abs(np.diff(path, axis=0))) < 0.25


def test_lift_path_without_a_world_reaches_the_full_lift_and_fails_when_buried(ik):
    cube = _cube("c", (0.5, 0.1, 0.025))
    q = _finger_in_cube(ik, cube)
    path = lift_path(ik, q, None, max_lift=0.05, step=0.01)
    assert len(path) == 6
    rise = ik.forward(path[-1])[0][2] - ik.forward(q)[0][2]
    assert rise == pytest.approx(0.05, abs=1.5e-3)
    tall = ObjectSpec("tall", (0.05, 0.05, 0.6), (0.5, 0.14, 0.3))  # a pillar around the finger
    assert lift_path(ik, q, CollisionWorld([tall]), max_lift=0.1) is None
