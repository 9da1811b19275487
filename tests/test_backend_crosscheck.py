"""Cross-checks between the MuJoCo and PyBullet backends.

Both engines are built from the same scene spec; they must agree on the arm's
forward kinematics (the project's MJCF against pybullet_data's Panda URDF),
on which objects the camera sees in generated scenes, and on the outcome of a
fixed scripted pick-and-place run through ``sim.execution``.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from boxels.scene import CameraSpec, ObjectSpec, SceneSpec, Workspace
from sim.engines.pybullet import PyBulletBackend

PANDA_XML = Path(__file__).resolve().parent.parent / "assets" / "panda_mjcf" / "panda.xml"
ROBOT_BODIES = [f"link{k}" for k in range(1, 8)] + ["hand", "left_finger", "right_finger"]
EMPTY_SCENE = SceneSpec(
    Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40)),
    0.0,
    (CameraSpec("front", (1.35, 0.0, 0.60), (0.50, 0.0, 0.0), 50.0, 160, 120),),
)


def quat_angle(qa: np.ndarray, qb: np.ndarray) -> float:
    """Angle between two unit quaternions (wxyz) [rad]; chord form, exact near zero."""
    chord = min(np.linalg.norm(qa - qb), np.linalg.norm(qa + qb))
    return 4.0 * float(np.arcsin(min(1.0, chord / 2.0)))


@pytest.fixture(scope="module")
def pybullet_world():
    with PyBulletBackend(EMPTY_SCENE) as backend:
        yield backend


def test_forward_kinematics_agree_below_a_millimetre(pybullet_world):
    model = mujoco.MjModel.from_xml_path(str(PANDA_XML))
    data = mujoco.MjData(model)
    arm = [model.joint(f"joint{k}").id for k in range(1, 8)]
    lo, hi = model.jnt_range[arm, 0], model.jnt_range[arm, 1]
    fingers = [model.joint(f"finger_joint{k}").qposadr[0] for k in (1, 2)]
    rng = np.random.default_rng(7)
    worst_pos, worst_angle = 0.0, 0.0
    for q in rng.uniform(lo, hi, size=(60, 7)):
        opening = float(rng.uniform(0.0, 0.08))
        data.qpos[[model.joint(j).qposadr[0] for j in arm]] = q
        data.qpos[fingers] = opening / 2
        mujoco.mj_kinematics(model, data)
        pybullet_world.set_arm_q(q)
        pybullet_world.set_gripper_opening(opening)
        for name in ROBOT_BODIES:
            pos, quat = pybullet_world.link_pose(name)
            worst_pos = max(worst_pos, float(np.linalg.norm(data.body(name).xpos - pos)))
            worst_angle = max(worst_angle, quat_angle(data.body(name).xquat, quat))
        site_quat = np.zeros(4)
        mujoco.mju_mat2Quat(site_quat, data.site("gripper").xmat)
        pos, quat = pybullet_world.gripper_pose()
        worst_pos = max(worst_pos, float(np.linalg.norm(data.site("gripper").xpos - pos)))
        worst_angle = max(worst_angle, quat_angle(site_quat, quat))
        assert pybullet_world.gripper_opening() == pytest.approx(opening, abs=1e-9)
    assert worst_pos < 1e-3, f"FK differs by {1000 * worst_pos:.3f} mm"
    assert worst_angle < 1e-3, f"FK orientation differs by {worst_angle:.2e} rad"


# --- camera: generated scenes look the same on both engines ---------------------------

CAMERA_CASES = [
    (goal, seed) for goal in ("holding", "stack", "find-and-tray-stack") for seed in (0, 1, 2)
]


def pixel_counts(images) -> dict[str, int]:
    return {name: int((images.segmentation == i).sum()) for i, name in images.labels.items()}


@pytest.mark.parametrize(("goal", "seed"), CAMERA_CASES)
def test_camera_sees_the_same_objects(goal, seed):
    from sim.engines.mujoco import MujocoBackend
    from sim.perception.oracle import detect
    from sim.scenes import generate_scene

    scene = generate_scene(goal, 3, seed)
    camera = scene.cameras[0].name
    mj, pb = MujocoBackend(scene), PyBulletBackend(scene)
    try:
        mj_images = mj.render(camera)
        if mj.gl_error is not None:
            pytest.skip(f"no GL for MuJoCo's renderer here: {mj.gl_error}")
        pb_images = pb.render(camera)
        assert mj_images.labels == pb_images.labels
        mj_px, pb_px = pixel_counts(mj_images), pixel_counts(pb_images)
        # an object covering more than a sliver on one engine shows on the other too (a
        # hidden cube's edge can peek out by a few pixels on one rasteriser only: 5 px vs 0
        # for holding d3 seed 0 at fovy 56)
        assert {n for n, c in mj_px.items() if c >= 8} <= {n for n, c in pb_px.items() if c >= 1}
        assert {n for n, c in pb_px.items() if c >= 8} <= {n for n, c in mj_px.items() if c >= 1}
        for name, count in mj_px.items():
            assert abs(count - pb_px[name]) <= max(8, 0.06 * count), (name, count, pb_px[name])
        same = mj_images.segmentation == pb_images.segmentation
        assert same.mean() > 0.99
        on_objects = same & (mj_images.segmentation >= 0)
        depth_gap = np.abs(mj_images.depth - pb_images.depth)[on_objects]
        assert np.median(depth_gap) < 5e-3
        # the ray-cast oracle (what the planner is told) agrees exactly
        assert [d.name for d in detect(mj)] == [d.name for d in detect(pb)]
        hidden = {o.name for o in scene.objects if o.hidden}
        assert not hidden & {d.name for d in detect(pb)}
    finally:
        mj.close()
        pb.close()


# --- a fixed scripted pick-and-place: the same joint trajectories on both engines ------

CUBE_A = ObjectSpec("a", (0.05, 0.05, 0.05), (0.50, -0.12, 0.025))
CUBE_B = ObjectSpec("b", (0.05, 0.05, 0.05), (0.50, 0.12, 0.025))
PNP_SCENE = SceneSpec(
    Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40)),
    0.0,
    (CameraSpec("front", (1.35, 0.0, 0.45), (0.50, 0.0, 0.0), 50.0, 160, 120),),
    (CUBE_A, CUBE_B),
)


@pytest.fixture(scope="module")
def stack_plan():
    """Joint trajectories (from the planner's own IK) that put cube a on cube b."""
    from planning.motion.grasps import sample_grasps
    from planning.motion.ik import ArmIK
    from planning.motion.kinematics import compute_kin, compute_stack_kin, descent

    ik = ArmIK()
    grasp = next(sample_grasps(CUBE_A, [CUBE_B]))
    pick = next(compute_kin(ik, CUBE_A, grasp))
    stack = next(compute_stack_kin(ik, CUBE_A, CUBE_B, grasp))
    pick_down, stack_down = descent(ik, pick), descent(ik, stack)
    assert pick_down.ok and stack_down.ok
    return pick.q, pick_down.waypoints, stack.q, stack_down.waypoints


def run_stack_plan(backend, plan) -> dict:
    """Pick a, then stack it on b, with sim.execution's primitives; what an observer checks."""
    from sim import checks
    from sim.execution import PickMotion, PlaceMotion, execute_pick, execute_stack

    pick_q, pick_down, stack_q, stack_down = plan
    pick = execute_pick(backend, "a", PickMotion(approach=np.array([pick_q]), descend=pick_down))
    lifted_z = float(backend.object_pose("a")[0][2])
    stack = execute_stack(
        backend, "b", PlaceMotion(approach=np.array([stack_q]), descend=stack_down)
    )
    goal = checks.goal_satisfied(backend, {"kind": "stack", "on": [["a", "b"]]})
    return {
        "pick": pick,
        "stack": stack,
        "lifted_z": lifted_z,
        "goal": goal,
        "a": backend.object_pose("a")[0],
        "b": backend.object_pose("b")[0],
    }


@pytest.mark.parametrize("grasp", ["weld", "friction"])
def test_scripted_pick_and_place_has_the_same_outcome(stack_plan, grasp):
    from sim.engines.mujoco import MujocoBackend

    outcomes = {}
    for backend in (MujocoBackend(PNP_SCENE, grasp=grasp), PyBulletBackend(PNP_SCENE, grasp=grasp)):
        try:
            outcomes[backend.name] = run_stack_plan(backend, stack_plan)
        finally:
            backend.close()
    mj, pb = outcomes["mujoco"], outcomes["pybullet"]
    for name, out in outcomes.items():
        pick, stack = out["pick"], out["stack"]
        assert (pick.success, pick.reason) == (True, "ok"), (name, pick.to_dict())
        assert pick.opening == pytest.approx(0.05, abs=2e-3)  # fingers stop on the 5 cm cube
        assert pick.collisions == () and pick.disturbed == ()
        assert out["lifted_z"] > 0.1  # carried clear of the table
        assert (stack.success, stack.reason) == (True, "ok"), (name, stack.to_dict())
        assert stack.held is None and stack.disturbed == ()
        assert out["goal"].ok, (name, out["goal"])
        assert pick.max_tracking_error < 0.05 and stack.max_tracking_error < 0.05
    # same verdicts, same numbers behind them (within a few mm)
    assert mj["stack"].details.keys() == pb["stack"].details.keys()
    assert mj["stack"].details["gap"] == pytest.approx(pb["stack"].details["gap"], abs=3e-3)
    assert np.linalg.norm(mj["a"] - pb["a"]) < 5e-3
    assert np.linalg.norm(mj["b"] - pb["b"]) < 3e-3
    np.testing.assert_allclose(pb["b"], CUBE_B.pos, atol=2e-3)  # the support did not move


ORACLE_CASES = [(g, d) for g in ("holding", "stack", "find-and-tray-stack") for d in (2, 3, 4)]


@pytest.mark.parametrize(("goal", "difficulty"), ORACLE_CASES)
def test_ray_cast_oracle_agrees_on_every_corner_sightline(goal, difficulty):
    """Every camera-to-corner ray of every object hits the same body on both engines
    (generated hidden cubes sit a fraction of a millimetre behind occluder edges)."""
    from sim.engines.mujoco import MujocoBackend
    from sim.perception.oracle import corner_aims, detect
    from sim.scenes import generate_scene

    for seed in range(4):
        scene = generate_scene(goal, difficulty, seed)
        mj, pb = MujocoBackend(scene), PyBulletBackend(scene)
        try:
            aims = np.concatenate(
                [
                    corner_aims(np.asarray(o.size) / 2, *mj.object_pose(o.name))
                    for o in scene.objects
                ]
            )
            for cam in scene.cameras:
                origins = np.repeat(np.asarray(cam.pos, float)[None], len(aims), axis=0)
                mj_hits, pb_hits = mj.ray_cast(origins, aims), pb.ray_cast(origins, aims)
                assert [h.body for h in mj_hits] == [h.body for h in pb_hits], (
                    goal,
                    difficulty,
                    seed,
                )
                gaps = [abs(a.fraction - b.fraction) for a, b in zip(mj_hits, pb_hits, strict=True)]
                assert max(gaps) < 1e-6  # PyBullet fractions are exact slab entries
            assert [d.name for d in detect(mj)] == [d.name for d in detect(pb)]
        finally:
            mj.close()
            pb.close()


def test_scripted_pick_and_place_on_the_table_lands_the_same():
    from planning.motion.grasps import sample_grasps
    from planning.motion.ik import ArmIK
    from planning.motion.kinematics import compute_kin, descent
    from sim import checks
    from sim.engines.mujoco import MujocoBackend
    from sim.execution import PickMotion, PlaceMotion, execute_pick, execute_place

    ik = ArmIK()
    grasp = next(sample_grasps(CUBE_B, [CUBE_A]))
    pick = next(compute_kin(ik, CUBE_B, grasp))
    spot = (np.array([0.60, -0.03, 0.0]), np.array([0.66, 0.03, 0.1]))  # a free table patch
    place = next(compute_kin(ik, CUBE_B, grasp, spot))
    assert place.kind == "place"
    pick_down, place_down = descent(ik, pick).waypoints, descent(ik, place).waypoints
    final = {}
    for backend in (MujocoBackend(PNP_SCENE), PyBulletBackend(PNP_SCENE)):
        try:
            got = execute_pick(
                backend, "b", PickMotion(approach=np.array([pick.q]), descend=pick_down)
            )
            assert got.success, (backend.name, got.to_dict())
            put = execute_place(
                backend, PlaceMotion(approach=np.array([place.q]), descend=place_down)
            )
            assert (put.success, put.reason) == (True, "ok"), (backend.name, put.to_dict())
            assert checks.resting(backend, "b")
            final[backend.name] = backend.object_pose("b")[0]
            np.testing.assert_allclose(
                backend.object_pose("a")[0], CUBE_A.pos, atol=2e-3
            )  # untouched
        finally:
            backend.close()
    np.testing.assert_allclose(final["pybullet"][:2], [0.63, 0.0], atol=0.01)
    assert final["pybullet"][2] == pytest.approx(0.025, abs=2e-3)
    assert np.linalg.norm(final["mujoco"] - final["pybullet"]) < 3e-3
