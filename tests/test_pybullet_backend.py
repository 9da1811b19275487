"""Tests of sim.engines.pybullet.PyBulletBackend against hand-computed expectations."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from boxels.scene import CameraSpec, ObjectSpec, SceneSpec, Workspace
from sim.engines.pybullet import (
    ARM_LIMITS,
    GRIPPER_SITE_OFFSET,
    HOME_ARM_Q,
    PyBulletBackend,
)
from sim.engines.registry import make_backend
from sim.errors import BackendStateError, SimError

CAMERA = CameraSpec("front", (1.35, 0.0, 0.60), (0.50, 0.0, 0.0), 50.0, 160, 120)
WORKSPACE = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))


def make_scene(objects, table_height: float = 0.0) -> SceneSpec:
    ws = Workspace((0.25, -0.35, table_height), (0.80, 0.35, table_height + 0.4))
    return SceneSpec(ws, table_height, (CAMERA,), tuple(objects))


def two_cubes() -> SceneSpec:
    return make_scene(
        [
            ObjectSpec("occ0", (0.08, 0.08, 0.08), (0.55, 0.0, 0.04), yaw=0.3, role="occluder"),
            ObjectSpec("t0", (0.05, 0.05, 0.05), (0.45, 0.15, 0.025), role="target"),
        ]
    )


@pytest.fixture
def world():
    with PyBulletBackend(two_cubes()) as backend:
        yield backend


def top_down_q(backend: PyBulletBackend, pos, yaw: float = 0.0) -> np.ndarray:
    """Arm configuration putting the gripper site at ``pos``, pointing down (PyBullet IK)."""
    pb, robot, hand = backend._pb, backend._robot, backend._hand_link
    quat = pb.getQuaternionFromEuler([math.pi, 0.0, yaw])  # hand y-axis = finger direction
    target = np.asarray(pos, float) + np.array([0.0, 0.0, GRIPPER_SITE_OFFSET])
    saved = backend.arm_q()
    lower = [-2.9, -1.76, -2.9, -3.07, -2.9, -0.0175, -2.9]
    upper = [2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9]
    for _ in range(5):
        sol = pb.calculateInverseKinematics(
            robot,
            hand,
            target.tolist(),
            quat,
            lowerLimits=lower + [0, 0],
            upperLimits=upper + [0.04, 0.04],
            jointRanges=[u - lo for u, lo in zip(upper, lower, strict=True)] + [0.04, 0.04],
            restPoses=HOME_ARM_Q.tolist() + [0.04, 0.04],
            maxNumIterations=200,
            residualThreshold=1e-6,
        )
        backend.set_arm_q(np.array(sol[:7]))
    q = backend.arm_q()
    backend.set_arm_q(saved)
    return q


def test_world_is_built_from_the_scene(world):
    assert world.name == "pybullet"
    assert world.object_names() == ["occ0", "t0"]
    pos, quat = world.object_pose("occ0")
    np.testing.assert_allclose(pos, [0.55, 0.0, 0.04], atol=1e-9)
    np.testing.assert_allclose(quat, [math.cos(0.15), 0.0, 0.0, math.sin(0.15)], atol=1e-9)
    np.testing.assert_allclose(world.arm_q(), HOME_ARM_Q, atol=1e-12)
    assert world.gripper_opening() == pytest.approx(0.08)
    assert world.held_object() is None


def test_make_backend_builds_pybullet():
    backend = make_backend("pybullet", two_cubes())
    try:
        assert isinstance(backend, PyBulletBackend)
    finally:
        backend.close()


def test_each_instance_owns_its_client():
    a, b = PyBulletBackend(two_cubes()), PyBulletBackend(two_cubes())
    try:
        assert a._client._client != b._client._client
        a.set_object_pose("t0", [0.45, 0.15, 0.3])
        a.settle(0.1)
        assert a.object_pose("t0")[0][2] < 0.29  # falling in a
        np.testing.assert_allclose(b.object_pose("t0")[0], [0.45, 0.15, 0.025], atol=1e-9)
    finally:
        a.close()
        b.close()
    assert not pybullet.isConnected(physicsClientId=a._client._client)


def test_closed_backend_refuses_work(world):
    world.close()
    with pytest.raises(SimError, match="closed"):
        world.arm_q()


def test_unknown_options_and_names_are_explained(world):
    with pytest.raises(ValueError, match="allowed: .*timestep"):
        PyBulletBackend(two_cubes(), time_step=0.01)
    with pytest.raises(BackendStateError, match=r"objects: \['occ0', 't0'\]"):
        world.object_pose("nope")
    with pytest.raises(BackendStateError, match=r"cameras: \['front'\]"):
        world.render("side")
    with pytest.raises(BackendStateError, match="7 finite joint angles"):
        world.set_arm_q(np.zeros(6))
    with pytest.raises(
        BackendStateError, match=r"joint4 = 0.5000 rad outside its limits \[-3.0718, -0.0698\]"
    ):
        world.follow_trajectory(np.array([[0, 0, 0, 0.5, 0, 1, 0]]))
    with pytest.raises(BackendStateError, match=r"\(N, 7\)"):
        world.follow_trajectory(np.zeros((3, 6)))


def test_set_arm_q_round_trip_and_gripper_site_on_hand_axis(world):
    q = HOME_ARM_Q + np.array([0.3, 0.2, -0.1, 0.4, 0.2, -0.3, 0.5])
    world.set_arm_q(q)
    np.testing.assert_allclose(world.arm_q(), q, atol=1e-12)
    site, site_quat = world.gripper_pose()
    hand, hand_quat = world.link_pose("hand")
    np.testing.assert_allclose(site_quat, hand_quat, atol=1e-12)
    w, x, y, z = hand_quat
    hand_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    np.testing.assert_allclose(site - hand, GRIPPER_SITE_OFFSET * hand_z, atol=1e-6)


def test_home_pose_points_the_gripper_down(world):
    site, quat = world.gripper_pose()
    w, x, y, z = quat
    approach = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    np.testing.assert_allclose(approach, [0, 0, -1], atol=1e-3)
    # Franka's home flange height: link0 0.333 + 0.316 - 0.107 ... the site sits ~0.49 m up
    assert 0.45 < site[2] < 0.52 and 0.28 < site[0] < 0.33 and abs(site[1]) < 1e-6


def test_follow_trajectory_tracks_and_reports(world):
    goal = HOME_ARM_Q + np.array([0.4, 0.3, 0.0, 0.3, 0.0, -0.2, 0.0])
    report = world.follow_trajectory(np.array([goal]), max_joint_speed=1.0)
    assert report.final_error < 2e-3
    assert report.max_error < 0.05
    assert report.duration >= 0.4 - 1e-9  # 0.4 rad at 1 rad/s
    assert report.contacts == ()
    np.testing.assert_allclose(world.arm_q(), goal, atol=2e-3)


def test_trajectory_into_a_cube_reports_the_contact(world):
    above = top_down_q(world, [0.45, 0.15, 0.12])
    into = top_down_q(world, [0.45, 0.15, 0.0])
    world.follow_trajectory(np.array([above]))
    report = world.follow_trajectory(np.array([into]), max_joint_speed=0.5)
    touched = {name for pair in report.contacts for name in pair}
    assert "t0" in touched


def test_gripper_opens_closes_and_stops_on_a_cube(world):
    assert world.close_gripper() == pytest.approx(0.0, abs=1e-3)
    assert world.open_gripper() == pytest.approx(0.08, abs=1e-3)
    world.set_arm_q(top_down_q(world, [0.45, 0.15, 0.025]))
    width = world.close_gripper()
    assert width == pytest.approx(0.05, abs=3e-3)


def test_attach_carries_the_cube_and_detach_drops_it(world):
    world.set_arm_q(top_down_q(world, [0.45, 0.15, 0.025]))
    world.close_gripper()
    world.attach("t0")
    assert world.held_object() == "t0"
    with pytest.raises(SimError, match="already holding 't0'"):
        world.attach("occ0")
    site0 = world.gripper_pose()[0]
    obj0 = world.object_pose("t0")[0]
    lifted = top_down_q(world, [0.45, 0.15, 0.2])
    report = world.follow_trajectory(np.array([lifted]))
    offset = world.object_pose("t0")[0] - world.gripper_pose()[0]
    np.testing.assert_allclose(offset, obj0 - site0, atol=2e-3)
    assert world.object_pose("t0")[0][2] > 0.15
    assert ("t0", "table") not in report.contacts
    assert world.detach() == "t0"
    assert world.detach() is None
    world.open_gripper()
    world.settle(1.0)
    pos, quat = world.object_pose("t0")
    assert pos[2] == pytest.approx(0.025, abs=2e-3)


def test_teleporting_the_arm_carries_the_held_object(world):
    world.set_arm_q(top_down_q(world, [0.45, 0.15, 0.025]))
    world.close_gripper()
    world.attach("t0")
    before = world.object_pose("t0")[0] - world.gripper_pose()[0]
    world.set_arm_q(top_down_q(world, [0.5, -0.1, 0.2]))
    after = world.object_pose("t0")[0] - world.gripper_pose()[0]
    np.testing.assert_allclose(after, before, atol=1e-6)


def test_settle_brings_a_dropped_cube_to_rest_on_the_table(world):
    world.set_object_pose("t0", [0.45, 0.15, 0.08])
    world.settle(1.0)
    pos, quat = world.object_pose("t0")
    assert pos[2] == pytest.approx(0.025, abs=1e-3)
    np.testing.assert_allclose(pos[:2], [0.45, 0.15], atol=1e-3)


def test_ray_cast_sees_objects_and_table_but_not_the_robot(world):
    origins = np.array([[0.45, 0.15, 1.0], [0.9, 0.3, 1.0], [1.0, 0.0, 0.5], [0.307, 0.0, 1.0]])
    ends = np.array([[0.45, 0.15, -0.5], [0.9, 0.3, -0.5], [1.0, 0.0, 0.9], [0.307, 0.0, -0.5]])
    hits = world.ray_cast(origins, ends)
    assert hits[0].body == "t0" and hits[0].fraction == pytest.approx((1.0 - 0.05) / 1.5, abs=1e-6)
    assert hits[1].body == "table" and hits[1].fraction == pytest.approx(1.0 / 1.5, abs=1e-6)
    assert hits[2].body is None and hits[2].fraction == 1.0
    assert hits[3].body == "table"  # straight through the hand at home
    with pytest.raises(BackendStateError, match=r"must both be \(N, 3\)"):
        world.ray_cast(origins, ends[:2])


def test_ray_cast_handles_more_rays_than_one_batch(world):
    n = pybullet.MAX_RAY_INTERSECTION_BATCH_SIZE + 10
    origins = np.tile([0.45, 0.15, 1.0], (n, 1))
    ends = np.tile([0.45, 0.15, -0.5], (n, 1))
    hits = world.ray_cast(origins, ends)
    assert len(hits) == n and {h.body for h in hits} == {"t0"}


def test_render_depth_matches_geometry_and_segmentation_names_objects(world):
    images = world.render("front")
    h, w = CAMERA.height, CAMERA.width
    assert images.rgb.shape == (h, w, 3) and images.rgb.dtype == np.uint8
    assert images.depth.shape == (h, w) and images.segmentation.shape == (h, w)
    assert images.labels == {0: "occ0", 1: "t0"}
    # the optical axis hits the table at the look-at target unless occ0 is in the way
    axis = np.subtract(CAMERA.target, CAMERA.pos)
    hit = world.ray_cast(np.array([CAMERA.pos]), np.array([CAMERA.target]))[0]
    centre_depth = images.depth[h // 2, w // 2]
    assert centre_depth == pytest.approx(hit.fraction * np.linalg.norm(axis), rel=0.02)
    seen = {images.labels[i] for i in np.unique(images.segmentation) if i >= 0}
    assert seen == {"occ0", "t0"}
    depth_only = world.render("front", rgb=False, segmentation=False)
    assert depth_only.rgb is None and depth_only.segmentation is None


def test_hidden_cube_is_absent_from_segmentation():
    scene = make_scene(
        [
            ObjectSpec("occ0", (0.09, 0.09, 0.09), (0.55, 0.0, 0.045), role="occluder"),
            ObjectSpec("h0", (0.04, 0.04, 0.04), (0.48, 0.0, 0.02), role="hidden", hidden=True),
        ]
    )
    with PyBulletBackend(scene) as backend:
        images = backend.render("front", rgb=False)
    seen = {images.labels[i] for i in np.unique(images.segmentation) if i >= 0}
    assert seen == {"occ0"}


def test_raised_table_moves_everything_up():
    scene = make_scene([ObjectSpec("c", (0.05, 0.05, 0.05), (0.5, 0.0, 0.125))], table_height=0.1)
    with PyBulletBackend(scene) as backend:
        backend.settle(0.5)
        assert backend.object_pose("c")[0][2] == pytest.approx(0.125, abs=1e-3)
        assert backend.link_pose("link0")[0][2] == pytest.approx(0.1)


def test_fixed_tray_does_not_move_and_cannot_be_attached():
    scene = make_scene(
        [ObjectSpec("tray", (0.2, 0.2, 0.02), (0.5, 0.0, 0.01), movable=False, role="tray")]
    )
    with PyBulletBackend(scene) as backend:
        with pytest.raises(SimError, match="fixed"):
            backend.attach("tray")
        with pytest.raises(BackendStateError, match=r"'tray' is fixed; movable: \[\]"):
            backend.set_object_pose("tray", [0.5, 0.0, 0.2])
        backend.settle(0.2)
        np.testing.assert_allclose(backend.object_pose("tray")[0], [0.5, 0.0, 0.01], atol=1e-12)


def test_same_actions_give_identical_worlds():
    def run() -> np.ndarray:
        with PyBulletBackend(two_cubes()) as backend:
            backend.set_object_pose(
                "t0", [0.45, 0.15, 0.1], [math.cos(0.2), 0.1, 0.0, math.sin(0.2)]
            )
            backend.follow_trajectory(np.array([HOME_ARM_Q + 0.2]))
            backend.settle(0.5)
            return np.concatenate(
                [backend.object_pose("t0")[0], backend.object_pose("t0")[1], backend.arm_q()]
            )

    np.testing.assert_array_equal(run(), run())


# Franka's published kinematics (modified DH, Craig): (a, d, alpha) per joint [m, m, rad].
FRANKA_DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
]
FLANGE_D = 0.107


def franka_dh_frames(q: np.ndarray) -> list[np.ndarray]:
    """4x4 world frames of links 1..7 and the hand (flange turned -45 deg about z)."""

    def modified_dh(a, d, alpha, theta):
        ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
        return np.array(
            [
                [ct, -st, 0, a],
                [st * ca, ct * ca, -sa, -d * sa],
                [st * sa, ct * sa, ca, d * ca],
                [0, 0, 0, 1],
            ]
        )

    frames, t = [], np.eye(4)
    for (a, d, alpha), theta in zip(FRANKA_DH, q, strict=True):
        t = t @ modified_dh(a, d, alpha, theta)
        frames.append(t)
    hand = t @ modified_dh(0.0, FLANGE_D, 0.0, -math.pi / 4)
    frames.append(hand)
    return frames


def test_forward_kinematics_matches_franka_dh(world):
    rng = np.random.default_rng(0)
    for q in rng.uniform(ARM_LIMITS[:, 0], ARM_LIMITS[:, 1], size=(20, 7)):
        world.set_arm_q(q)
        frames = franka_dh_frames(q)
        for i, name in enumerate([f"link{k}" for k in range(1, 8)] + ["hand"]):
            pos, quat = world.link_pose(name)
            np.testing.assert_allclose(pos, frames[i][:3, 3], atol=1e-6, err_msg=name)
            w, x, y, z = quat
            rot = np.array(
                [
                    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                ]
            )
            np.testing.assert_allclose(rot, frames[i][:3, :3], atol=1e-6, err_msg=name)
        site = world.gripper_pose()[0]
        np.testing.assert_allclose(
            site, frames[-1][:3, 3] + GRIPPER_SITE_OFFSET * frames[-1][:3, 2], atol=1e-6
        )


def test_settle_stops_early_once_objects_rest(world):
    spent = world.settle(2.0)
    assert 0.02 <= spent < 0.2  # everything already rests on the table
    world.set_object_pose("t0", [0.45, 0.15, 0.1])
    assert world.settle(2.0) > spent


def test_contacts_name_objects_table_and_links(world):
    world.settle(0.05)
    pairs = world.contacts()
    assert ("occ0", "table") in pairs and ("t0", "table") in pairs
    world.set_arm_q(top_down_q(world, [0.45, 0.15, 0.025]))
    world.close_gripper()
    assert {("left_finger", "t0"), ("right_finger", "t0")} <= set(world.contacts())


def test_attaching_the_held_object_again_re_welds_it(world):
    world.set_arm_q(top_down_q(world, [0.45, 0.15, 0.025]))
    world.close_gripper()
    world.attach("t0")
    world.attach("t0")
    assert world.held_object() == "t0"
    assert world.detach() == "t0" and world.held_object() is None


def test_friction_grasp_lifts_a_cube_without_a_weld():
    with PyBulletBackend(two_cubes(), grasp="friction") as backend:
        backend.set_arm_q(top_down_q(backend, [0.45, 0.15, 0.025]))
        backend.close_gripper()
        backend.attach("t0")
        assert backend._weld is None
        start = backend.object_pose("t0")[0]
        backend.follow_trajectory(
            np.array([top_down_q(backend, [0.45, 0.15, 0.12])]), max_joint_speed=0.5
        )
        lifted = backend.object_pose("t0")[0] - start
        assert lifted[2] > 0.07  # carried by the fingers alone
        assert backend.detach() == "t0"
        backend.open_gripper()
        backend.settle(1.0)
        assert backend.object_pose("t0")[0][2] == pytest.approx(0.025, abs=2e-3)
    with pytest.raises(BackendStateError, match="grasp must be 'weld' or 'friction'"):
        PyBulletBackend(two_cubes(), grasp="glue")


def finger_positions_after_closing_beside_a_post(**options) -> tuple[float, float]:
    # a fixed post 2.5 cm to one side of the hand's centre stops one finger only
    scene = make_scene(
        [ObjectSpec("post", (0.04, 0.01, 0.08), (0.45, 0.175, 0.04), movable=False, role="tray")]
    )
    with PyBulletBackend(scene, **options) as backend:
        backend.set_arm_q(top_down_q(backend, [0.45, 0.15, 0.05]))
        backend.close_gripper()
        q1, q2 = backend._joint_positions(backend._finger_joints)
    return float(q1), float(q2)


def test_fingers_stay_symmetric_when_one_is_blocked():
    q1, q2 = finger_positions_after_closing_beside_a_post()
    assert q1 == pytest.approx(q2, abs=2e-3)  # as panda.xml's finger equality keeps them
    assert 0.02 < q1 < 0.03
    free = finger_positions_after_closing_beside_a_post(finger_sync_force=0.0)
    assert abs(free[0] - free[1]) > 0.015  # without the gear the other finger closes on


def test_rays_grazing_a_box_edge_still_hit_it(world):
    # Bullet rounds box edges by the collision margin; ours is 1e-5 m, so a sightline
    # hitting the top face 0.2 mm inside its far edge is blocked, as the geometry says.
    world.set_object_pose("t0", [0.45, 0.15, 0.025])
    camera = np.array([1.35, 0.15, 0.45])
    near_edge = np.array([0.45 - 0.025 + 2e-4, 0.15, 0.05])
    end = camera + 1.1 * (near_edge - camera)
    hit = world.ray_cast(camera[None], end[None])[0]
    assert hit.body == "t0"
    assert hit.fraction == pytest.approx(1 / 1.1, abs=1e-4)


def test_joint_limits_hold_and_a_hair_past_them_is_clipped(world):
    at_limit = HOME_ARM_Q.copy()
    at_limit[6] = ARM_LIMITS[6, 1]
    world.follow_trajectory(np.array([at_limit]), max_joint_speed=2.5)
    world.settle(0.2)
    assert (
        world.arm_q()[6] <= ARM_LIMITS[6, 1] + 5e-4
    )  # the published limit, not the URDF's wider one
    past = at_limit.copy()
    past[6] += 1e-3  # e.g. a measured configuration that overshot
    report = world.follow_trajectory(np.array([past]))
    assert report.final_error < 2e-3
    past[6] += 0.01
    with pytest.raises(BackendStateError, match="joint7 = 2.9083 rad outside its limits"):
        world.follow_trajectory(np.array([past]))


def test_exact_entry_of_a_segment_parallel_to_a_face_beside_the_box_is_a_miss(world):
    # t0 is at yaw 0: a segment with direction exactly 0 along y, 2 cm beside its y faces,
    # used to "enter" it wherever x and z overlapped (the empty y range read as all of y)
    body = world._object_body("t0")
    beside = world._box_entry_fractions(
        body, np.array([(0.30, 0.195, 0.025)]), np.array([(0.60, 0.195, 0.025)])
    )
    through = world._box_entry_fractions(
        body, np.array([(0.30, 0.15, 0.025)]), np.array([(0.60, 0.15, 0.025)])
    )
    assert np.isinf(beside[0])
    assert through[0] == pytest.approx((0.425 - 0.30) / 0.30, abs=1e-6)
