"""Side grasps executed with real physics in both engines: pick under a board, place upright."""

from __future__ import annotations

import pytest

from experiments.bench.grasps import pick_and_place, trial_scene
from planning.motion.ik import ArmIK
from sim import checks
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
