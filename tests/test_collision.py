"""Collision world from the belief: filtering, exclusion, attachment, pose updates."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from boxels.scene import ObjectSpec
from planning.motion.collision import ROBOT_BIT, Attachment, CollisionError, CollisionWorld
from planning.motion.grasps import sample_grasps


def _box(name, pos, size=(0.05, 0.05, 0.05), yaw=0.0):
    return ObjectSpec(name, size=size, pos=pos, yaw=yaw)


@pytest.fixture(scope="module")
def world():
    # "a" is wider than the open fingers (8 cm), so at the grasp point it touches them.
    return CollisionWorld(
        [_box("a", (0.5, 0.0, 0.025), size=(0.12, 0.12, 0.05)), _box("b", (0.5, 0.25, 0.025))],
        table_height=0.0,
    )


def _gripper_point(world):
    pos, _ = world.gripper_pose(world.home)
    return pos


def test_home_is_free_and_box_at_the_hand_collides(world):
    assert world.check(world.home)
    assert world.colliding_pairs(world.home) == []
    p = _gripper_point(world)
    world.set_object_pose("a", p)
    try:
        assert not world.check(world.home)
        pairs = world.colliding_pairs(world.home)
        assert pairs and all(other == "a" for _, other in pairs)
        robot_side = {r for r, _ in pairs}
        assert robot_side & {
            "left_finger_pad",
            "right_finger_pad",
            "hand_c0",
            "left_finger_base",
            "right_finger_base",
        }
        assert world.colliding_pair(world.home) == pairs[0]
    finally:
        world.set_object_pose("a", (0.5, 0.0, 0.025))


def test_pose_update_does_not_rebuild(world):
    model = world.model
    world.set_object_pose("b", (0.6, -0.2, 0.025), yaw=0.5)
    assert world.model is model
    assert world.objects["b"].pos == (0.6, -0.2, 0.025)
    assert world.objects["b"].yaw == 0.5
    world.set_object_pose("b", (0.5, 0.25, 0.025), yaw=0.0)


def test_exclusion_and_context_restore(world):
    world.set_object_pose("a", _gripper_point(world))
    try:
        with world.context(exclude=["a"]):
            assert world.check(world.home)
            assert world.excluded == frozenset({"a"})
        assert world.excluded == frozenset()
        assert not world.check(world.home)
    finally:
        world.set_object_pose("a", (0.5, 0.0, 0.025))


def test_world_world_and_robot_robot_pairs_never_count():
    # Two interpenetrating boxes on an interpenetrating table: no robot involved.
    w = CollisionWorld([_box("x", (0.5, 0.0, 0.0)), _box("y", (0.51, 0.0, 0.0))], margin=0.0)
    assert w.check(w.home)
    m = w.model
    for g in range(m.ngeom):
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g])
        if m.geom_contype[g] == ROBOT_BIT:
            assert m.geom_conaffinity[g] == 0, body
    # Folding the hand onto the forearm (robot-robot) is not reported.
    q = w.home.copy()
    q[5] = w.lower[5]
    assert all(p[1] in {"table", "x", "y"} for p in w.colliding_pairs(q))


def test_table_collision():
    w = CollisionWorld([], table_height=0.0, margin=0.0)
    q = w.home.copy()
    q[1], q[3] = 1.2, -1.2  # lean forward: the hand goes through the table
    pos, _ = w.gripper_pose(q)
    assert pos[2] < 0
    assert not w.check(q)
    assert "table" in {p[1] for p in w.colliding_pairs(q)}


def test_margin_counts_near_misses():
    w = CollisionWorld([_box("a", (0.5, 0.0, 0.025), size=(0.2, 0.2, 0.05))], margin=0.01)
    p = _gripper_point(w)
    # A wide slab just below the fingertips (7.4 mm below the grasp point): 5 mm gap.
    tip = p[2] - 0.0074
    w.set_object_pose("a", (p[0], p[1], tip - 0.005 - 0.025))
    assert not w.check(w.home)
    with w.margin(0.0):
        assert w.check(w.home)
    assert not w.check(w.home)
    with pytest.raises(CollisionError, match=r"margin must be in \[0, 0.01\]"):
        with w.margin(0.02):
            pass


def test_attached_object_collides_with_the_world():
    cube = _box("held", (0.5, 0.0, 0.025), size=(0.05, 0.05, 0.12))
    w = CollisionWorld([cube, _box("obs", (0.5, 0.3, 0.025))], margin=0.0)
    g = next(sample_grasps(cube))
    att = Attachment.from_grasp(cube, g)
    p = _gripper_point(w)
    # An obstacle under the gripper, below the fingertips, where only a held tall box reaches.
    w.set_object_pose("obs", (p[0], p[1], p[2] - 0.09))
    assert w.check(w.home)
    w.attach(att)
    try:
        assert not w.check(w.home)
        assert ("held:held", "obs") in w.colliding_pairs(w.home)
        centre, rot = w.held_pose(w.home)
        np.testing.assert_allclose(centre, p + np.array([0, 0, -g.contact_offset(cube)]), atol=1e-9)
        np.testing.assert_allclose(rot[:, 2], [0, 0, 1], atol=1e-9)
    finally:
        w.detach()
    assert w.check(w.home)


def test_held_object_world_copy_is_disabled_and_returns_at_release():
    cube = _box("c", (0.5, 0.0, 0.025))
    w = CollisionWorld([cube], margin=0.0)
    p = _gripper_point(w)
    w.set_object_pose("c", p + np.array([0.0, 0.0, 0.04]))  # up into the hand's underside
    assert not w.check(w.home)
    w.attach(Attachment.from_grasp(w.objects["c"], next(sample_grasps(w.objects["c"]))))
    # The world copy no longer collides; the twin hangs at the fingers (robot-robot ignored).
    assert w.check(w.home)
    w.detach(pos=(0.6, 0.2, 0.025))
    assert w.objects["c"].pos == (0.6, 0.2, 0.025)
    assert w.check(w.home)


def test_add_object_rebuilds_and_keeps_state(world):
    w = CollisionWorld([_box("a", (0.5, 0.0, 0.025))])
    w.exclude(["a"])
    model = w.model
    w.add_object(_box("new", _gripper_point(w), size=(0.12, 0.12, 0.05)))
    assert w.model is not model
    assert w.excluded == frozenset({"a"})
    assert not w.check(w.home)
    assert w.colliding_pair(w.home)[1] == "new"
    w.remove_object("new")
    assert w.check(w.home)


def test_agrees_with_mj_forward_on_random_configurations():
    w = CollisionWorld(
        [_box("a", (0.45, 0.0, 0.1), size=(0.08, 0.08, 0.2)), _box("b", (0.6, -0.2, 0.04))]
    )
    rng = np.random.default_rng(0)
    d = mujoco.MjData(w.model)
    for _ in range(200):
        q = rng.uniform(w.lower, w.upper)
        free = w.check(q)
        d.qpos[:] = w.data.qpos
        d.mocap_pos[:] = w.data.mocap_pos
        d.mocap_quat[:] = w.data.mocap_quat
        mujoco.mj_forward(w.model, d)
        assert free == (d.ncon == 0)


def test_errors_name_the_offending_value(world):
    with pytest.raises(CollisionError, match=r"no object 'zzz'.*objects: \['a', 'b'\]"):
        world.set_object_pose("zzz", (0, 0, 0))
    with pytest.raises(CollisionError, match="7 finite angles"):
        world.colliding_pairs([0.0, 1.0])
    with pytest.raises(CollisionError, match="already in the world"):
        world.add_object(_box("a", (0.5, 0.0, 0.025)))
    with pytest.raises(CollisionError, match="margin"):
        CollisionWorld([], margin=-1.0)
    with pytest.raises(CollisionError, match="does not exist"):
        CollisionWorld([], robot_xml="/nonexistent/panda.xml")
