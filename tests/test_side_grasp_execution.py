"""Side grasps executed with real physics in both engines: pick under a board, place upright."""

from __future__ import annotations

import dataclasses

import pytest

from boxels.scene import ObjectSpec
from experiments.bench.grasps import pick_and_place, trial_scene
from experiments.episodes import EpisodeConfig, run_episode
from planning.motion.ik import ArmIK
from sim import checks, scenes
from sim.engines.registry import make_backend


@pytest.fixture(scope="module")
def ik():
    return ArmIK()


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_box_under_a_board_is_picked_from_the_side_and_placed_upright(engine, ik):
    scene, obj = trial_scene("box-under-board", 1)
    backend = make_backend(engine, scene)
    try:
        rec = pick_and_place(backend, obj, ik)
        assert rec == {"pick": True, "place": True, "kind": "side", "reason": ""}
        assert checks.resting(backend, obj.name)
        assert backend.held_object() is None
    finally:
        backend.close()


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_an_episode_holds_a_target_under_a_board_by_a_side_grasp(engine):
    base = scenes.generate_scene("holding", 1, 0)
    target = ObjectSpec("target", (0.09, 0.05, 0.08), (0.52, 0.08, 0.04), 0.1, role="target")
    board = ObjectSpec(
        "board", (0.16, 0.30, 0.02), (0.55, 0.08, 0.16), 0.0, movable=False, role="occluder"
    )
    scene = dataclasses.replace(
        base.with_objects([target, board]), goal={"kind": "holding", "target": "target"}
    )
    res = run_episode(EpisodeConfig("holding", 1, 0, backend=engine), scene)
    assert (res.success, res.exit_reason) == (True, "success"), res.message
    assert res.plan == ["(move q0 q3 b1 t1)", "(pick target b1 g1 q3)"]


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
@pytest.mark.parametrize(
    ("shape", "seed", "kind"),
    [("cylinder", 0, "top"), ("cylinder-under-board", 1, "side"), ("mesh", 1, "antipodal")],
)
def test_cylinders_and_meshes_are_picked_and_placed(engine, shape, seed, kind, ik):
    scene, obj = trial_scene(shape, seed)
    backend = make_backend(engine, scene)
    try:
        rec = pick_and_place(backend, obj, ik)
        assert rec == {"pick": True, "place": True, "kind": kind, "reason": ""}
    finally:
        backend.close()
