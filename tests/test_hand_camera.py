"""The wrist camera: its mount in both engines, the view stream, ``look`` in the domain, episodes."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from unified_planning.engines import SequentialPlanValidator, ValidationResultStatus
from unified_planning.environment import Environment, get_environment
from unified_planning.plans import ActionInstance, SequentialPlan

from boxels.errors import SceneError
from boxels.geometry import AABB
from boxels.hand_camera import HAND_CAMERA, parse_cameras, unseeing_camera
from boxels.partition import build_partition
from experiments.episodes import EpisodeConfig, EpisodeConfigError, run_episode
from experiments.results import Cell
from planning.agent.model import WorldModel
from planning.belief import Belief
from planning.motion.grasps import sample_grasps
from planning.motion.ik import ArmIK
from planning.motion.views import SelfCollision, sightlines_clear, view_clear
from planning.task.domain import BoxelDomain
from planning.task.fd import FastDownward, FDConfig, FDStatus
from planning.task.planner import PlannerConfig, TaskPlanner
from planning.task.problem import GoalSpec, task_facts, to_up_problem
from planning.task.scene import PlanningScene
from planning.task.search import LazyConfig, LazySolver
from planning.task.streams import thesis_streams, view_streams
from sim.engines.registry import make_backend
from sim.perception.oracle import quat_to_matrix
from sim.scenes import generate_scene
from sim.world import SimWorld

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


def _forward(cam) -> np.ndarray:
    d = np.subtract(cam.target, cam.pos)
    return d / np.linalg.norm(d)


# --- the camera ---------------------------------------------------------------------


def test_the_mjcf_camera_and_both_engines_agree_on_the_hand_camera():
    scene = generate_scene("holding", 2, 0)
    cams = {}
    for name in ("mujoco", "pybullet"):
        be = make_backend(name, scene)
        try:
            pos, quat = be.gripper_pose()
            cams[name] = HAND_CAMERA.camera_at_site(pos, quat_to_matrix(quat))
            if name == "mujoco":
                cid = mujoco.mj_name2id(be.model, mujoco.mjtObj.mjOBJ_CAMERA, "hand")
                mj_pos = be.data.cam_xpos[cid]
                mj_forward = -be.data.cam_xmat[cid].reshape(3, 3)[:, 2]
        finally:
            be.close()
    for cam in cams.values():
        np.testing.assert_allclose(cam.pos, mj_pos, atol=1e-6)
        np.testing.assert_allclose(_forward(cam), mj_forward, atol=1e-6)
    # at home the camera is 55 cm over the table, looking down and 20 deg forward
    np.testing.assert_allclose(cams["mujoco"].pos, [0.357, 0.0, 0.5503], atol=1e-3)
    assert math.degrees(math.acos(-_forward(cams["mujoco"])[2])) == pytest.approx(20.0, abs=0.1)
    assert (HAND_CAMERA.fovy, HAND_CAMERA.near, HAND_CAMERA.far) == (58.0, 0.07, 0.5)


def test_site_pose_puts_the_camera_where_asked():
    forward = np.array([1.0, 0.2, -1.0]) / np.linalg.norm([1.0, 0.2, -1.0])
    side = np.cross(forward, (0, 0, 1))
    site, rot = HAND_CAMERA.site_pose((0.3, 0.1, 0.3), forward, side)
    cam = HAND_CAMERA.camera_at_site(site, rot)
    np.testing.assert_allclose(cam.pos, (0.3, 0.1, 0.3), atol=1e-12)
    np.testing.assert_allclose(_forward(cam), forward, atol=1e-12)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)


def test_camera_settings_are_checked():
    assert parse_cameras("front") == (True, False)
    assert parse_cameras("hand") == (False, True)
    assert parse_cameras("front,hand") == (True, True)
    with pytest.raises(
        SceneError, match="cameras: must be one of front, hand, front,hand, got 'back'"
    ):
        parse_cameras("back")
    with pytest.raises(EpisodeConfigError, match="cameras: 'hand,front' is not allowed"):
        EpisodeConfig("holding", 2, 0, cameras="hand,front")
    with pytest.raises(EpisodeConfigError, match="the hand camera works with --perception oracle"):
        EpisodeConfig("holding", 2, 0, cameras="front,hand", perception="depth")
    assert Cell("holding", 2, 0, cameras="front,hand").key() == (
        "holding|semantic|d2|s0|mujoco|cameras=front,hand"
    )
    assert Cell("holding", 2, 0).key() == "holding|semantic|d2|s0|mujoco"


def test_the_unseeing_camera_leaves_the_whole_workspace_unseen():
    scene = generate_scene("holding", 2, 0).with_objects([])
    blind = scene.__class__(**{**scene.__dict__, "cameras": (unseeing_camera(scene),)})
    part = build_partition(blind)
    ws = AABB(scene.workspace.lo, scene.workspace.hi)
    assert part.counts["free_space"] == 0
    assert sum(b.box.volume for b in part.shadows) == pytest.approx(ws.volume)


# --- views ----------------------------------------------------------------------------


def test_sightlines_clear_and_blocked():
    box = (np.array([0.4, -0.05, 0.0]), np.array([0.5, 0.05, 0.1]))
    pts = np.array([[0.6, 0.0, 0.05], [0.6, 0.2, 0.05]])
    assert not sightlines_clear((0.3, 0.0, 0.05), pts, [box])  # the first passes through it
    assert sightlines_clear((0.3, 0.0, 0.05), pts[1:], [box])
    assert sightlines_clear((0.3, 0.0, 0.05), pts, [])


def test_self_collision_sees_the_arm_folded():
    check = SelfCollision()
    assert not check.touches(HOME)
    folded = [0.79, -0.81, -2.66, -3.02, 1.82, 3.42, 0.62]  # inside the joint limits
    assert check.touches(folded)


@pytest.fixture(scope="module")
def immovable_belief():
    scene = generate_scene("holding", 2, 0, family="immovable")
    vis = scene.visible_only()
    target = scene.goal["target"]
    belief = Belief.from_partition(
        build_partition(vis, "semantic"), vis, hidden={target: scene.object(target).size}
    )
    return scene, belief


def test_immovable_occluders_cannot_be_picked():
    for seed in range(3):
        scene = generate_scene("holding", 3, seed, family="immovable")
        assert scene == generate_scene("holding", 3, seed, family="immovable")
        for o in scene.objects:
            if o.role == "occluder":
                assert not o.movable or not list(sample_grasps(o)), o


def test_the_planner_looks_when_occluders_cannot_move(immovable_belief):
    scene, belief = immovable_belief
    with TaskPlanner(PlannerConfig()) as fixed:
        res = fixed.solve(None, belief, HOME, scene.goal)
    assert res.status.value == "no_plan"
    with TaskPlanner(PlannerConfig(hand_camera=True)) as hand:
        res = hand.solve(None, belief, HOME, scene.goal)
    assert res.status.value == "solved", res.message
    names = [a.name for a in res.plan]
    assert names[:2] == ["move", "look"] and names[-1] == "pick"
    look = res.plan[1]
    camera = HAND_CAMERA.camera_at_site(*ArmIK().forward(look.q))
    known = [o for o in scene.visible_only().objects]
    lo, hi = look.box
    assert view_clear(camera, lo, hi, known, 0.0)
    assert res.stream_calls["sample-view"] >= 1 and res.stream_calls["test-view-clear"] >= 1


def test_look_grounds_as_fast_downwards_translator_does(immovable_belief):
    scene, belief = immovable_belief
    env = Environment()
    env.credits_stream = None
    domain = BoxelDomain.build(env)
    goal = GoalSpec.from_dict(scene.goal)
    ps = PlanningScene(belief)
    streams = thesis_streams(ps, set(goal.on)) + view_streams(ps)
    solver = LazySolver(
        domain, task_facts(belief, goal), streams, ps.initial_state(), HOME, None, LazyConfig(), ps
    )
    tf, _ = solver._problem(0)
    assert any(f[0] == "view_config" for f in tf.init)
    assert any(f[0] == "view_clear_from" for f in tf.init)
    with (
        FastDownward(env, FDConfig(translator="boxel")) as ours,
        FastDownward(env, FDConfig(translator="fast-downward")) as theirs,
    ):
        mine, ref = ours.solve_facts(domain, tf), theirs.solve_facts(domain, tf)
    assert mine.status is ref.status is FDStatus.SOLVED
    assert [n for n, _ in mine.actions] == [n for n, _ in ref.actions]
    assert "look" in [n for n, _ in mine.actions]
    genv = get_environment()
    genv.credits_stream = None
    problem = to_up_problem(BoxelDomain.build(genv), tf)
    objs = {o.name: o for o in problem.all_objects}
    plan = SequentialPlan(
        [ActionInstance(problem.action(n), [objs[a] for a in args]) for n, args in mine.actions],
        environment=genv,
    )
    with SequentialPlanValidator(environment=genv) as validator:
        assert validator.validate(problem, plan).status is ValidationResultStatus.VALID


def test_without_a_fixed_camera_there_is_no_sense():
    env = Environment()
    env.credits_stream = None
    assert "sense" not in BoxelDomain.build(env, fixed_camera=False).actions
    assert "look" in BoxelDomain.build(env, fixed_camera=False).actions


# --- the belief ----------------------------------------------------------------------


def test_looked_boxes_leave_the_shadows():
    scene = generate_scene("holding", 3, 1)
    model = WorldModel(scene)
    model.update(list(scene.visible_only().objects))
    model.refresh()
    before = sum(b.box.volume for b in model.partition.shadows)
    seen = model.partition.shadows[0].box
    model.looked.append(seen)
    assert model.refresh() == "stale"
    after = model.partition.shadows
    assert sum(b.box.volume for b in after) == pytest.approx(before - seen.volume)
    assert not any(b.box.overlaps(seen) for b in after)


# --- episodes ------------------------------------------------------------------------


def test_an_immovable_episode_needs_the_hand_camera():
    hand = run_episode(EpisodeConfig("holding", 2, 0, family="immovable", cameras="front,hand"))
    assert hand.success, hand.message
    assert hand.looks >= 1 and hand.cameras == "front,hand"
    assert hand.to_dict()["looks"] == hand.looks
    assert any(p.startswith("(look ") for p in hand.plan)


def test_sim_world_looks_through_the_hand_camera():
    scene = generate_scene("holding", 2, 0, family="immovable")
    be = make_backend("mujoco", scene)
    try:
        world = SimWorld(be, scene.cameras, hand_camera=True)
        cam = world.hand_camera_now()
        assert cam.name == "hand"
        # 40-45 cm under the camera at home: in range, nothing there
        rep = world.look_region((0.45, -0.05, 0.1), (0.55, 0.05, 0.15), None, set())
        assert (rep.status, rep.visible_fraction, rep.blocked_by) == ("empty", 1.0, ())
        # on the table, partly beyond its 0.5 m range: not seen, never empty
        lo, hi = (0.4, -0.05, 0.0), (0.5, 0.05, 0.05)
        rep = world.look_region(lo, hi, None, set())
        assert rep.status == "blocked" and rep.blocked_by == ()
        assert rep.visible_fraction == pytest.approx(1 / 24)
        with pytest.raises(Exception, match="look_region needs the hand camera"):
            SimWorld(be, scene.cameras).look_region(lo, hi, None, set())
    finally:
        be.close()


def test_the_clis_take_cameras(capsys):
    from experiments.episode import main as episode_main
    from experiments.headline import build_parser, cells_from_args

    args = build_parser().parse_args(
        "--cameras front,hand --goals holding --variants semantic --seeds 1 --difficulties 2".split()
    )
    assert [c.key() for c in cells_from_args(args)] == [
        "holding|semantic|d2|s0|mujoco|cameras=front,hand"
    ]
    argv = "--goal holding --difficulty 2 --seed 0 --cameras hand --perception depth".split()
    assert episode_main(argv) == 2
    assert capsys.readouterr().err.strip() == (
        "error: --cameras: 'hand' is not allowed; the hand camera works with --perception oracle only"
    )
