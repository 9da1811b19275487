"""Top grasps in clutter: the planner's hand model keeps the hand off neighbours in physics."""

from __future__ import annotations

import pytest

from planning.motion.grasps import sample_grasps
from planning.motion.ik import ArmIK
from planning.motion.kinematics import compute_kin, descent
from sim.engines.mujoco import MujocoBackend
from sim.execution import PickMotion, execute_pick
from sim.scenes import generate_scene


def _scene_and_neighbours(name):
    scene = generate_scene("holding", 8, 2, family="clutter")
    return scene, scene.object(name), [o for o in scene.objects if o.name != name]


def test_no_top_grasp_is_offered_under_a_hand_that_would_graze_a_neighbour():
    # clutter holding 8, seed 2: dis3's top grasps all put the hand (3 mm lower than the
    # model had it before TOP_HAND_ABOVE_SITE) on occ4; the first one grazed it in physics
    _, obj, others = _scene_and_neighbours("dis3")
    assert list(sample_grasps(obj, others, side=False)) == []
    assert len(list(sample_grasps(obj, [o for o in others if o.name != "occ4"], side=False))) == 4


@pytest.mark.parametrize("name", ["occ6"])
def test_a_clear_top_grasp_picks_without_touching_a_neighbour(name):
    # occ6's first grasp grazed dis0 with the hand before; its first clear one now does not
    scene, obj, others = _scene_and_neighbours(name)
    grasp = next(sample_grasps(obj, others, side=False))
    ik = ArmIK()
    sol = next(compute_kin(ik, obj, grasp))
    down = descent(ik, sol)
    assert down.ok
    with MujocoBackend(scene) as backend:
        backend.set_arm_q(sol.q)
        backend.open_gripper()
        backend.settle(0.2)
        res = execute_pick(backend, name, PickMotion(sol.q[None], down.waypoints[1:]))
    assert res.success and res.reason == "ok"
    assert res.collisions == () and res.disturbed == ()
