"""MujocoBackend: construction, motion, gripper, weld attach/detach, settle, rays, images."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from boxels.scene import ObjectSpec
from sim import scenes
from sim.engines import panda
from sim.engines.mujoco import MujocoBackend
from sim.engines.registry import make_backend
from sim.errors import BackendStateError


def _scene(*objects: ObjectSpec):
    return scenes.generate_scene("stack", 2, 0).with_objects(list(objects))


CUBE = ObjectSpec("c0", (0.05, 0.05, 0.05), (0.55, 0.0, 0.025), yaw=0.3)
TRAY = ObjectSpec("tray", (0.12, 0.12, 0.015), (0.45, 0.25, 0.0075), movable=False, role="tray")
LIFT_Q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.7, 0.785])


def test_built_from_scene_with_named_bodies_and_poses():
    scene = scenes.generate_scene("find-and-tray-stack", 3, 4)
    with make_backend("mujoco", scene) as b:
        assert b.object_names() == scene.object_names
        for o in scene.objects:
            pos, quat = b.object_pose(o.name)
            np.testing.assert_allclose(pos, o.pos, atol=1e-9)
            assert b.model.geom(o.name).bodyid == b.model.body(o.name).id
            np.testing.assert_allclose(2 * b.model.geom(o.name).size, o.size)
        assert b.model.body("tray").jntnum == 0  # static
        np.testing.assert_allclose(b.arm_q(), panda.HOME_Q)
        assert b.gripper_opening() == pytest.approx(0.08)


def test_arm_state_roundtrip_and_limit_errors():
    b = MujocoBackend(_scene(CUBE))
    b.set_arm_q(LIFT_Q)
    np.testing.assert_allclose(b.arm_q(), LIFT_Q)
    pos, quat = b.gripper_pose()
    assert pos[2] > 0.2 and quat.shape == (4,)
    bad = LIFT_Q.copy()
    bad[3] = 0.5
    with pytest.raises(
        BackendStateError, match=r"joint4 = 0.5000 rad outside its limits \[-3.0718, -0.0698\]"
    ):
        b.set_arm_q(bad)
    with pytest.raises(BackendStateError, match=r"waypoints must have shape \(N, 7\)"):
        b.follow_trajectory(np.zeros((3, 6)))
    with pytest.raises(BackendStateError, match="no object named 'nope'; objects: \\['c0'\\]"):
        b.object_pose("nope")


def test_follow_trajectory_tracks_within_tolerance():
    b = MujocoBackend(_scene(CUBE))
    q1 = np.array([0.3, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
    q2 = np.array([-0.5, 0.2, 0.3, -1.8, 0.2, 2.2, 0.3])
    report = b.follow_trajectory(np.array([b.arm_q(), q1, q2]), max_joint_speed=1.0)
    assert report.max_error < 5e-3
    assert report.final_error < 3e-3
    assert report.contacts == ()
    assert report.duration > 1.0  # 1.25 rad at 1 rad/s, at least


def _grasp_cube_in_place(b: MujocoBackend, name: str) -> None:
    """Put the cube between the open fingers (no IK here) and close on it."""
    b.set_arm_q(LIFT_Q)
    pos, quat = b.gripper_pose()
    b.set_object_pose(name, pos, quat)


def test_attach_carries_object_and_detach_drops_it():
    b = MujocoBackend(_scene(CUBE))
    _grasp_cube_in_place(b, "c0")
    assert b.close_gripper() == pytest.approx(0.05, abs=2e-3)
    b.attach("c0")
    assert b.held_object() == "c0"
    rel0 = b._relative_pose("c0")[0]
    q_up = LIFT_Q + np.array([0.4, -0.2, 0.0, 0.2, 0.0, 0.0, 0.0])
    b.follow_trajectory(np.array([LIFT_Q, q_up]))
    np.testing.assert_allclose(b._relative_pose("c0")[0], rel0, atol=1e-3)
    assert b.detach() == "c0" and b.held_object() is None
    b.open_gripper()
    b.settle(2.0)
    pos, _ = b.object_pose("c0")
    assert pos[2] == pytest.approx(0.025, abs=2e-3)  # fell and rests on the table


@pytest.mark.parametrize("edge", [0.04, 0.056, 0.07])
def test_friction_grasp_holds_cubes_without_weld(edge):
    cube = ObjectSpec("c0", (edge, edge, edge), (0.55, 0.0, edge / 2))
    b = MujocoBackend(_scene(cube), grasp="friction")
    _grasp_cube_in_place(b, "c0")
    assert b.close_gripper() == pytest.approx(edge, abs=2e-3)
    b.attach("c0")
    start = b.object_pose("c0")[0]
    q_up = LIFT_Q + np.array([0.0, -0.25, 0.0, 0.25, 0.0, 0.0, 0.0])
    b.follow_trajectory(np.array([LIFT_Q, q_up]), max_joint_speed=0.5)
    assert b.object_pose("c0")[0][2] - start[2] > 0.02  # lifted by the fingers alone
    assert np.linalg.norm(b.object_pose("c0")[0] - b.gripper_pose()[0]) < 0.01


def test_attach_errors():
    other = ObjectSpec("c1", (0.05, 0.05, 0.05), (0.55, -0.2, 0.025))
    b = MujocoBackend(_scene(CUBE, other, TRAY))
    with pytest.raises(BackendStateError, match="object 'tray' is fixed and cannot be attached"):
        b.attach("tray")
    b.attach("c0")
    with pytest.raises(
        BackendStateError, match="already holding 'c0'; detach it before attaching 'c1'"
    ):
        b.attach("c1")


def test_settle_brings_a_dropped_cube_to_rest():
    b = MujocoBackend(_scene(CUBE))
    b.set_object_pose("c0", [0.55, 0.0, 0.08])
    spent = b.settle(2.0)
    assert spent < 2.0  # stopped early: at rest
    assert b.object_pose("c0")[0][2] == pytest.approx(0.025, abs=1e-3)
    assert b._objects_at_rest()


def test_ray_cast_sees_objects_and_table_not_the_robot():
    b = MujocoBackend(_scene(CUBE))
    hits = b.ray_cast(
        np.array([[0.55, 0.0, 0.5], [0.7, 0.3, 0.5], [0.7, 0.3, 0.5], [0.307, 0.0, 0.9]]),
        np.array([[0.55, 0.0, 0.0], [0.7, 0.3, -0.1], [0.7, 0.3, 0.2], [0.307, 0.0, -0.01]]),
    )
    assert hits[0].body == "c0" and hits[0].fraction == pytest.approx((0.5 - 0.05) / 0.5, abs=1e-6)
    assert hits[1].body == "table" and hits[1].fraction == pytest.approx(0.5 / 0.6, abs=1e-6)
    assert hits[2].body is None and hits[2].fraction == 1.0
    assert hits[3].body == "table"  # straight through the hand at home


def test_same_inputs_same_physics():
    scene = scenes.generate_scene("holding", 2, 3)
    runs = []
    for _ in range(2):
        b = MujocoBackend(scene)
        b.follow_trajectory(np.array([b.arm_q(), LIFT_Q]))
        b.settle(0.2)
        runs.append(b.data.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_render_rgb_depth_segmentation():
    scene = scenes.generate_scene("holding", 2, 1)
    b = MujocoBackend(scene)
    img = b.render("front")
    if b.gl_error is not None:
        pytest.skip(f"no OpenGL here ({b.gl_error}); software depth camera covered below")
    cam = scene.cameras[0]
    assert img.rgb.shape == (cam.height, cam.width, 3) and img.rgb.dtype == np.uint8
    assert img.rgb.std() > 5  # not a blank frame
    sw = b.render_software("front")
    mask = np.isfinite(sw.depth)
    assert mask.mean() > 0.5
    assert np.median(np.abs(sw.depth[mask] - img.depth[mask])) < 1e-3
    assert (sw.segmentation == img.segmentation).mean() > 0.98
    seen = {img.labels[i] for i in np.unique(img.segmentation) if i >= 0}
    assert seen == {o.name for o in scene.objects if not o.hidden}


def test_software_camera_without_gl():
    scene = scenes.generate_scene("stack", 3, 2)
    b = MujocoBackend(scene, software_camera=True)
    img = b.render("front")
    assert img.rgb is None and img.depth.shape == (240, 320)
    labels = {img.labels[i] for i in np.unique(img.segmentation) if i >= 0}
    assert labels == set(scene.object_names)
    with pytest.raises(BackendStateError, match="unknown camera 'top'; cameras: \\['front'\\]"):
        b.render("top")
