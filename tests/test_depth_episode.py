"""One sense-plan-act episode seen only through depth images (DepthSimWorld)."""

from __future__ import annotations

import time

import pytest

from planning.agent.loop import AgentConfig, SensePlanActAgent
from sim.engines.mujoco import MujocoBackend
from sim.perception.bodies import DepthSimWorld
from sim.scenes import generate_scene


@pytest.mark.slow
def test_holding_episode_succeeds_on_depth_perception():
    scene = generate_scene("holding", 2, 0)
    with MujocoBackend(scene) as backend:
        world = DepthSimWorld(backend, scene.cameras)
        agent = SensePlanActAgent(world, scene, AgentConfig())
        report = agent.run(time.monotonic() + 120)
    assert report.exit_reason.value == "success", report.message
    # the agent only ever knew perceived names: goal names and colour-class names
    assert all(not n.startswith("occ") for n in agent.model.known)
