"""OMPL motion streams: direct paths, RRT-Connect around a wall, typed failures, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from boxels.scene import ObjectSpec
from planning.motion.collision import Attachment, CollisionWorld
from planning.motion.grasps import sample_grasps
from planning.motion.ik import ArmIK
from planning.motion.kinematics import compute_kin
from planning.motion.paths import (
    START_LIMIT_TOL,
    MotionConfig,
    MotionError,
    MotionPlanner,
    MotionStatus,
    interpolate_path,
    path_is_free,
    plan_motion,
)

FINE = 0.005  # [rad] re-check resolution, 10x finer than the planner's 0.05


@pytest.fixture(scope="module")
def ik():
    return ArmIK()


def _cube(name, pos, size=0.05):
    return ObjectSpec(name, size=(size, size, size), pos=pos)


def _approach(ik, obj):
    g = next(sample_grasps(obj))
    return next(compute_kin(ik, obj, g, obj.aabb()))


def _recheck(world, traj, attachment=None, exclude=()):
    with world.context(attachment=attachment, exclude=exclude), world.margin(0.0):
        return path_is_free(world.check, traj, FINE)


@pytest.fixture(scope="module")
def wall_scene(ik):
    left = _cube("left", (0.5, 0.22, 0.025))
    right = _cube("right", (0.5, -0.22, 0.025))
    wall = ObjectSpec("wall", size=(0.3, 0.04, 0.35), pos=(0.5, 0.0, 0.175), movable=False)
    world = CollisionWorld([left, right, wall])
    return world, _approach(ik, left), _approach(ik, right)


def test_direct_path_when_free(ik):
    a, b = _cube("a", (0.5, 0.2, 0.025)), _cube("b", (0.5, -0.2, 0.025))
    world = CollisionWorld([a, b])
    qa, qb = _approach(ik, a), _approach(ik, b)
    res = plan_motion(world, qa.q, qb.q)
    assert res.ok and res.direct
    np.testing.assert_array_equal(res.trajectory, np.vstack([qa.q, qb.q]))
    assert _recheck(world, res.trajectory)


def test_motion_around_a_wall(wall_scene):
    world, qa, qb = wall_scene
    planner = MotionPlanner(world.check, world.lower, world.upper)
    assert not planner.segment_is_free(qa.q, qb.q), "the wall blocks the straight path"
    res = plan_motion(world, qa.q, qb.q)
    assert res.ok and not res.direct, res.reason
    traj = res.trajectory
    assert traj.shape[1] == 7 and len(traj) >= 3
    np.testing.assert_array_equal(traj[0], qa.q)
    np.testing.assert_array_equal(traj[-1], qb.q)
    assert np.all(traj >= world.lower - 1e-9) and np.all(traj <= world.upper + 1e-9)
    assert _recheck(world, traj)


def test_motion_is_deterministic(wall_scene):
    world, qa, qb = wall_scene
    a = plan_motion(world, qa.q, qb.q)
    b = plan_motion(world, qa.q, qb.q)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    c = plan_motion(world, qa.q, qb.q, config=MotionConfig(seed=7))
    assert c.ok


def test_start_and_goal_in_collision(ik):
    cube = _cube("c", (0.5, 0.0, 0.025))
    blocker = ObjectSpec(
        "blk", size=(0.3, 0.3, 0.02), pos=(0.5, 0.0, 0.12)
    )  # a slab across the approach pose
    far = _cube("f", (0.45, -0.25, 0.025))
    world = CollisionWorld([cube, blocker, far])
    q_in = _approach(ik, cube).q
    q_ok = _approach(ik, far).q
    res = plan_motion(world, q_in, q_ok)
    assert res.status is MotionStatus.START_IN_COLLISION and not res.ok
    assert res.colliding_pair is not None and res.colliding_pair[1] == "blk"
    assert "blk" in res.reason
    res = plan_motion(world, q_ok, q_in)
    assert res.status is MotionStatus.GOAL_IN_COLLISION
    assert res.trajectory is None


def test_pick_target_is_excluded_at_its_pick_pose(ik):
    # A tall target reaches into the approach pose's fingers: without exclusion the goal collides.
    tall = ObjectSpec("tall", size=(0.05, 0.05, 0.2), pos=(0.5, 0.1, 0.1))
    other = _cube("o", (0.45, -0.2, 0.025))
    world = CollisionWorld([tall, other])
    sol = _approach(ik, tall)
    sol_low = _approach(ik, other)
    g = sol.grasp
    contact = sol.contact_pos
    assert contact[2] < 0.2  # fingers inside the target's volume at contact
    with world.context(exclude=sol.exclude):
        assert world.check(sol.q)
    res = plan_motion(world, sol_low.q, sol.q, exclude=sol.exclude)
    assert res.ok, res.reason
    assert g.object_name == "tall"


def test_attached_object_colliding(ik):
    held = ObjectSpec("held", size=(0.05, 0.05, 0.05), pos=(0.45, -0.2, 0.025))
    a, b = _cube("a", (0.5, 0.2, 0.025)), _cube("b", (0.5, -0.05, 0.025))
    # A low bar between the two approach poses: the bare arm passes above it, the held box does not.
    world = CollisionWorld([held, a, b])
    qa, qb = _approach(ik, a), _approach(ik, b)
    att = Attachment.from_grasp(held, next(sample_grasps(held)))
    pts = []
    for q in (qa.q, qb.q):
        p, _ = world.gripper_pose(q)
        pts.append(p)
    mid = (pts[0] + pts[1]) / 2
    bar_top = mid[2] - 0.02  # below the fingertips, above the held box's bottom
    world.add_object(
        ObjectSpec("bar", size=(0.3, 0.03, bar_top), pos=(mid[0], mid[1], bar_top / 2))
    )
    bare = plan_motion(world, qa.q, qb.q)
    assert bare.ok and bare.direct
    loaded = plan_motion(world, qa.q, qb.q, attachment=att)
    assert loaded.ok and not loaded.direct, loaded.reason
    assert _recheck(world, loaded.trajectory, attachment=att)
    assert not _recheck(world, bare.trajectory, attachment=att)
    assert world.attachment is None, "the query restores the world's state"


def test_no_path_within_budget():
    lo, hi = -np.ones(7) * 2.0, np.ones(7) * 2.0

    def split(q):  # a slab across joint 1 splits the space in two
        return not (-0.2 < q[0] < 0.2)

    planner = MotionPlanner(split, lo, hi, MotionConfig(time_budget=0.05))
    res = planner.plan(np.r_[-1.0, np.zeros(6)], np.r_[1.0, np.zeros(6)])
    assert res.status is MotionStatus.NO_PATH and res.trajectory is None
    assert res.time_s < 1.0
    # The check budget ends the search long before a generous time budget.
    calls = [0]

    def counted(q):
        calls[0] += 1
        return split(q)

    planner = MotionPlanner(counted, lo, hi, MotionConfig(time_budget=30.0, max_checks=3000))
    res = planner.plan(np.r_[-1.0, np.zeros(6)], np.r_[1.0, np.zeros(6)])
    assert res.status is MotionStatus.NO_PATH
    assert 3000 <= calls[0] < 3000 + 200


def test_invalid_queries_raise():
    lo, hi = -np.ones(7), np.ones(7)
    planner = MotionPlanner(lambda q: True, lo, hi)
    with pytest.raises(MotionError, match=r"start must have shape \(7,\)"):
        planner.plan(np.zeros(6), np.zeros(7))
    with pytest.raises(MotionError, match=r"goal\[2\] = 1.5000 rad lies outside"):
        planner.plan(np.zeros(7), np.r_[0, 0, 1.5, 0, 0, 0, 0])
    with pytest.raises(MotionError, match=r"start\[6\] = 1.0200 rad lies outside"):
        planner.plan(np.r_[0, 0, 0, 0, 0, 0, 1.02], np.zeros(7))
    with pytest.raises(MotionError, match=r"goal\[6\] = 1.0001 rad lies outside"):
        planner.plan(np.zeros(7), np.r_[0, 0, 0, 0, 0, 0, 1.0001])


def test_a_measured_start_a_hair_past_a_limit_is_clipped():
    # PyBullet let joint 7 read a hair (< 1e-4 rad) past its limit: the start is clipped, not refused
    lo, hi = -np.ones(7), np.ones(7)
    planner = MotionPlanner(lambda q: True, lo, hi)
    start = np.r_[0, 0, 0, 0, 0, 0, 1.0 + 0.5 * START_LIMIT_TOL]
    res = planner.plan(start, np.zeros(7))
    assert res.status is MotionStatus.SUCCESS
    assert res.trajectory[0][6] == 1.0 and np.all(np.abs(res.trajectory) <= 1.0)
    with pytest.raises(MotionError, match="finite"):
        planner.plan(np.full(7, np.nan), np.zeros(7))
    with pytest.raises(MotionError, match="resolution"):
        MotionConfig(resolution=0.0)
    with pytest.raises(MotionError, match="upper > lower"):
        MotionPlanner(lambda q: True, hi, lo)


def test_interpolate_path_keeps_waypoints_and_step():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.35]])
    dense = interpolate_path(path, 0.1)
    assert np.max(np.linalg.norm(np.diff(dense, axis=0), axis=1)) <= 0.1 + 1e-12
    for p in path:
        assert np.any(np.all(np.isclose(dense, p), axis=1))
