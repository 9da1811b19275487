"""The sense-plan-act agent in the simulated world: real MuJoCo, Fast Downward, mink, OMPL.

Each scene is built so one behaviour of the loop must happen (two senses with a
replan, a view blocked until a second cube moves, a revealed distractor, a
target that does not exist, a budget spent mid-plan); each test checks the
agent's report and the physical end state, not only the exit reason.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from boxels.scene import ObjectSpec, SceneSpec  # noqa: E402
from planning.agent.loop import AgentConfig, AgentError, SensePlanActAgent  # noqa: E402
from planning.agent.report import ExitReason  # noqa: E402
from sim.engines.registry import make_backend  # noqa: E402
from sim.scenes import DEFAULT_CAMERA, DEFAULT_WORKSPACE, TABLE_HEIGHT, is_hidden  # noqa: E402
from sim.world import SimWorld  # noqa: E402

BUDGET = 90.0  # [s] generous: the machine is shared


def cube(
    name: str,
    x: float,
    y: float,
    s: float,
    h: float | None = None,
    role: str = "cube",
    hidden: bool = False,
):
    h = s if h is None else h
    return ObjectSpec(name, (s, s, h), (x, y, TABLE_HEIGHT + h / 2), 0.0, True, role, hidden)


def scene(objects, goal) -> SceneSpec:
    s = SceneSpec(DEFAULT_WORKSPACE, TABLE_HEIGHT, (DEFAULT_CAMERA,), tuple(objects), goal, 0, 2)
    for o in s.objects:  # the scene means what it says: hidden cubes are hidden
        assert is_hidden(o, list(s.objects), s.cameras) == o.hidden, o.name
    return s


def run(s: SceneSpec, on_step=None, budget: float = BUDGET, **config):
    backend = make_backend("mujoco", s)
    agent = SensePlanActAgent(
        SimWorld(backend, s.cameras), s, AgentConfig(**config), on_step=on_step
    )
    report = agent.run(time.monotonic() + budget)
    return agent, backend, report


def executed(report, name: str) -> list[str]:
    return [a for a in report.plan if a.startswith(f"({name} ")]


def test_two_occluders_two_senses_one_replan():
    # tgt hides behind occB; the planner looks behind occA first, does not find
    # it, replans and looks behind occB.
    s = scene(
        [
            cube("occA", 0.56, 0.12, 0.07, 0.09, "occluder"),
            cube("occB", 0.56, -0.12, 0.07, 0.09, "occluder"),
            cube("tgt", 0.48, -0.132, 0.045, role="target", hidden=True),
        ],
        {"kind": "holding", "target": "tgt"},
    )
    agent, backend, r = run(s)
    assert r.exit_reason is ExitReason.SUCCESS, (r.message, r.events)
    senses = executed(r, "sense")
    assert len(senses) == 2, r.plan
    assert r.planner_calls >= 2 and r.repartitions >= 1
    sense_events = [e for e in r.events if "] sense tgt in" in e]
    assert "seen at" not in sense_events[0] and "tgt seen at" in sense_events[1], sense_events
    # sense needs an empty hand: occA is put down before the first look, which sees
    # the region behind it empty (no held object in the sightlines)
    assert ": empty;" in sense_events[0] and "blocked by" not in sense_events[0]
    assert r.replan_reasons.get("sense_empty", 0) >= 1
    assert not agent.senses_per_region or max(agent.senses_per_region.values()) == 1
    assert r.plan[-1].startswith("(pick tgt")
    assert backend.held_object() == "tgt"
    assert r.final_state["held"] == "tgt"
    assert r.counts["shadow"] >= 2 and r.init_facts > 0 and r.planning_time_s > 0


def test_view_blocked_until_a_second_cube_moves():
    # tgt is hidden by occA and, on its own, by the tall occF in front of it.
    # Moving occA clears only part of the shadow; the part occF still hides must
    # stay unknown (never declared empty unseen) until occF is moved too.
    s = scene(
        [
            cube("occA", 0.55, 0.0, 0.065, 0.09, "occluder"),
            cube("occF", 0.68, 0.0, 0.065, 0.14, "occluder"),
            cube("tgt", 0.47, 0.0, 0.045, role="target", hidden=True),
        ],
        {"kind": "holding", "target": "tgt"},
    )
    agent, backend, r = run(s)
    assert r.exit_reason is ExitReason.SUCCESS, (r.message, r.events)
    picks = [a.split()[1] for a in executed(r, "pick")]
    assert picks[-1] == "tgt" and {"occA", "occF"} <= set(picks[:-1]), r.plan
    # after the first occluder moved, shadows were still unknown: still blocked, not emptied
    repartitions = [e for e in r.events if "partition (stale)" in e]
    assert "0 shadow(s) unknown" not in repartitions[0], repartitions
    assert backend.held_object() == "tgt" and r.final_state["held"] == "tgt"


def test_revealed_distractor_is_added_and_partition_rebuilt():
    s = scene(
        [
            cube("occA", 0.56, 0.12, 0.07, 0.09, "occluder"),
            cube("occB", 0.56, -0.12, 0.07, 0.09, "occluder"),
            cube("dis", 0.48, 0.132, 0.045, role="hidden", hidden=True),
            cube("tgt", 0.48, -0.132, 0.045, role="target", hidden=True),
        ],
        {"kind": "holding", "target": "tgt"},
    )
    agent, backend, r = run(s)
    assert r.exit_reason is ExitReason.SUCCESS, (r.message, r.events)
    assert any("revealed ['dis']" in e for e in r.events), r.events
    assert "dis" in agent.model.known  # added to what the robot knows
    assert any(b.object == "dis" for b in agent.partition.objects)  # and it got its own boxel
    assert r.repartitions >= 1
    assert backend.held_object() == "tgt"


def test_missing_target_ends_search_exhausted_after_observing_every_shadow():
    # The goal names a cube that is nowhere: the search must end, and only after
    # every shadow was observed (never declared empty unseen).
    s = scene(
        [cube("occA", 0.55, 0.05, 0.07, 0.09, "occluder")],
        {"kind": "holding", "target": "ghost"},
    )
    agent, backend, r = run(s)
    assert r.exit_reason is ExitReason.SEARCH_EXHAUSTED, (r.message, r.events)
    assert r.senses >= 1
    assert agent.belief.hidden == ["ghost"] and agent.belief.unknown_shadows == []
    assert len(agent.belief.observed) == len(agent.belief.shadows)
    # occA was moved: it casts a fresh shadow at its new pose, known empty because
    # that volume had been seen before (free space), so the search ends
    moved = agent.model.known["occA"].pos
    assert np.linalg.norm(np.subtract(moved, s.object("occA").pos)) > 0.03
    assert any("occA" in b.occluders for b in agent.partition.shadows)
    assert "ghost" in r.message


def test_budget_spent_mid_plan_is_timed_out_with_partial_plan():
    s = scene(
        [
            cube("occA", 0.56, 0.0, 0.07, 0.09, "occluder"),
            cube("tgt", 0.48, 0.0, 0.045, role="target", hidden=True),
        ],
        {"kind": "holding", "target": "tgt"},
    )
    holder = {}

    def expire_after_first_action(partition, label):
        if label != "start":
            holder["agent"].deadline = time.monotonic() - 1e-3  # the budget runs out here

    backend = make_backend("mujoco", s)
    agent = SensePlanActAgent(SimWorld(backend, s.cameras), s, on_step=expire_after_first_action)
    holder["agent"] = agent
    r = agent.run(time.monotonic() + BUDGET)
    assert r.exit_reason is ExitReason.TIMED_OUT
    assert len(r.plan) == 1 and r.plan[0].startswith("(move")
    assert r.planner_calls == 1
    assert "budget spent before" in r.message
    assert r.final_state["held"] is None


def test_bad_goal_is_refused_with_the_value():
    s = scene([cube("occA", 0.55, 0.05, 0.07, 0.09, "occluder")], {})
    with pytest.raises(AgentError, match="holding, stack or find-and-tray-stack"):
        SensePlanActAgent(SimWorld(make_backend("mujoco", s), s.cameras), s)


def test_agent_never_reads_hidden_objects_from_the_scene():
    s = scene(
        [
            cube("occA", 0.56, 0.0, 0.07, 0.09, "occluder"),
            cube("tgt", 0.48, 0.0, 0.045, role="target", hidden=True),
        ],
        {"kind": "holding", "target": "tgt"},
    )
    agent = SensePlanActAgent(SimWorld(make_backend("mujoco", s), s.cameras), s)
    assert agent.model.frame.objects == ()
    assert set(agent.model.sought) == {"tgt"}
    agent.model.update(agent.world.detect())
    assert set(agent.model.known) == {"occA"}
    assert np.allclose(agent.model.known["occA"].pos, s.object("occA").pos, atol=1e-3)


def test_a_failed_place_keeps_its_cell_out_of_boxel_fits():
    s = scene(
        [cube("occA", 0.55, 0.05, 0.07, 0.09, "occluder"), cube("cubeB", 0.45, -0.15, 0.05)],
        {"kind": "stack", "on": [["cubeB", "occA"]]},
    )
    agent = SensePlanActAgent(SimWorld(make_backend("mujoco", s), s.cameras), s)
    agent.deadline = time.monotonic() + BUDGET
    agent.start()
    belief = agent.belief
    cells = [
        b
        for b in belief.boxels.values()
        if b.kind == "free_space" and b.id in belief.surface_ids() and belief.fits("cubeB", b.id)
    ]
    assert len(cells) >= 2
    bad = cells[0]
    agent.model.bad_places.append(("cubeB", (bad.lo, bad.hi)))
    agent.model.invalidate()  # a fresh partition: ids may change, geometry does not
    agent.refresh()
    fits = {("cubeB", b) for b in agent.belief.boxels if agent.belief.fits("cubeB", b)}
    same = [b.id for b in agent.belief.boxels.values() if (b.lo, b.hi) == (bad.lo, bad.hi)]
    assert same and ("cubeB", same[0]) not in fits
    other = [
        b.id for b in agent.belief.boxels.values() if (b.lo, b.hi) == (cells[1].lo, cells[1].hi)
    ]
    assert other and ("cubeB", other[0]) in fits  # the other cells stay usable


def test_an_arm_left_in_contact_is_lifted_clear_before_planning():
    # a released object leaning on the fingers leaves the arm's configuration
    # colliding in the belief: every motion would start in collision, so the
    # agent first lifts the hand straight up until it is clear
    from planning.motion.grasps import gripper_rotation
    from planning.task.scene import PlanningScene

    s = scene(
        [cube("cubeB", 0.5, 0.1, 0.05), cube("occA", 0.55, -0.15, 0.07, 0.09, "occluder")],
        {"kind": "holding", "target": "cubeB"},
    )
    backend = make_backend("mujoco", s)
    agent = SensePlanActAgent(SimWorld(backend, s.cameras), s)
    agent.deadline = time.monotonic() + BUDGET
    agent.start()
    assert agent.escape_contact() is False  # at home the arm is clear: nothing to do
    rot = gripper_rotation(np.pi / 2)
    res = agent.ik.solve((0.5, 0.14, 0.03), rot, backend.arm_q())
    assert res.success
    backend.set_arm_q(res.q)  # one finger now inside cubeB
    scene_now = PlanningScene(agent.belief, ik=agent.ik)
    assert not scene_now.world.check(backend.arm_q())
    z0 = backend.gripper_pose()[0][2]
    assert agent.escape_contact() is True
    assert any("escape:" in e and "cubeB" in e for e in agent.report.events)
    assert backend.gripper_pose()[0][2] > z0 + 0.005
    agent.refresh()
    assert PlanningScene(agent.belief, ik=agent.ik).world.check(backend.arm_q())
    assert agent.escape_contact() is False
