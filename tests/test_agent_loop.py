"""The sense-plan-act loop against a small fake world, through the world protocols only.

The planner is real (Fast Downward, mink, OMPL on the belief's model); the
world is a few lines of Python that report detections, answer looks and
follow the primitives, so each test pins one behaviour of the loop without a
physics engine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from boxels.scene import ObjectSpec, SceneSpec
from planning.agent.loop import MAX_SAME_FAILURES, SensePlanActAgent
from planning.agent.report import ExitReason
from planning.agent.world import World
from planning.motion.ik import ArmIK
from sim.scenes import DEFAULT_CAMERA, DEFAULT_WORKSPACE, TABLE_HEIGHT

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
BUDGET = 60.0  # [s]


def cube(name, x, y, s, h=None) -> ObjectSpec:
    h = s if h is None else h
    return ObjectSpec(name, (s, s, h), (x, y, TABLE_HEIGHT + h / 2), 0.0, True, "cube")


@dataclass(frozen=True)
class Outcome:
    success: bool = True
    reason: str = "ok"
    collisions: tuple = ()
    disturbed: tuple = ()


@dataclass(frozen=True)
class Look:
    status: str
    revealed: tuple = ()
    blocked_by: tuple = ()
    visible_fraction: float = 1.0


@dataclass(frozen=True)
class Verdict:
    ok: bool
    reason: str


class FakeWorld:
    """Objects on a table; a ``hidden`` one, (object, its occluder), is seen once a
    look covers its centre or its occluder has left its place."""

    def __init__(
        self, visible, hidden=(), *, picks_fail=False, goal_ok=True, unseen=(), stuck_once=()
    ):
        self.unseen = set(unseen)  # objects no camera sees once they have been put down
        # objects whose first pick fails (not lifted) and yet leaves them in the fingers
        self.stuck_once = set(stuck_once)
        self.placed: set[str] = set()
        self.objects = {o.name: o for o in visible}
        self.start = dict(self.objects)
        self.hidden = {o.name: (o, occluder) for o, occluder in hidden}
        self.picks_fail, self.goal_ok = picks_fail, goal_ok
        self.q, self.held, self.calls = HOME.copy(), None, []
        self.fk = ArmIK()

    def detect(self):
        for n, (_, occ) in list(self.hidden.items()):
            if self.objects[occ] != self.start[occ] or self.held == occ:
                self.objects[n] = self.hidden.pop(n)[0]
        if self.held is not None:  # seen in the hand
            x, y, z = self.fk.forward(self.q)[0]
            self.objects[self.held] = self.objects[self.held].moved((float(x), float(y), float(z)))
        out = self.unseen & self.placed
        return [o for n, o in sorted(self.objects.items()) if n not in out]

    def sense_region(self, lo, hi, sought, known):
        self.calls.append(("sense", sought))
        inside = [n for n, (o, _) in self.hidden.items() if np.all((lo <= o.pos) & (o.pos <= hi))]
        for n in inside:
            self.objects[n] = self.hidden.pop(n)[0]
        status = "found" if sought in inside else ("revealed" if inside else "empty")
        return Look(status, tuple(n for n in inside if n != sought))

    def arm_q(self):
        return self.q.copy()

    def held_object(self):
        return self.held

    def move(self, path):
        self.q = np.asarray(path[-1], float)
        return Outcome()

    def pick(self, obj, approach, descend):
        self.calls.append(("pick", obj))
        if self.picks_fail:
            return Outcome(False, "missed_grasp")
        self.held, self.q = obj, np.asarray(descend[0], float)
        if obj in self.stuck_once:
            self.stuck_once.discard(obj)
            return Outcome(False, "not_lifted")
        return Outcome()

    def _release(self, descend, z_bottom):
        x, y, _ = self.fk.forward(np.asarray(descend[-1], float))[0]
        o = self.objects[self.held]
        self.objects[self.held] = o.moved((float(x), float(y), z_bottom + o.size[2] / 2))
        self.placed.add(self.held)
        self.held, self.q = None, np.asarray(descend[0], float)
        return Outcome()

    def place(self, approach, descend):
        self.calls.append(("place", self.held))
        return self._release(descend, TABLE_HEIGHT)

    def stack(self, support, approach, descend):
        self.calls.append(("stack", self.held, support))
        s = self.objects[support]
        return self._release(descend, s.pos[2] + s.size[2] / 2)

    def goal_holds(self, goal):
        ok = self.goal_ok and self.held == goal.get("target")
        return Verdict(ok, "held" if ok else f"holding {self.held!r}")

    def final_state(self):
        return {"held": self.held}


def frame(goal) -> SceneSpec:
    return SceneSpec(DEFAULT_WORKSPACE, TABLE_HEIGHT, (DEFAULT_CAMERA,), (), goal, 0, 1)


def run(world: FakeWorld, goal):
    agent = SensePlanActAgent(world, frame(goal))
    return agent, agent.run(time.monotonic() + BUDGET)


def test_the_fake_satisfies_the_world_protocol():
    assert isinstance(FakeWorld([]), World)


def test_a_visible_target_is_picked_and_the_world_checks_the_goal():
    world = FakeWorld([cube("tgt", 0.5, 0.0, 0.045)])
    _, r = run(world, {"kind": "holding", "target": "tgt"})
    assert r.exit_reason is ExitReason.SUCCESS, (r.message, r.events)
    assert world.calls == [("pick", "tgt")]
    assert r.plan[-1].startswith("(pick tgt") and r.senses == 0
    assert r.final_state == {"held": "tgt"} and r.planner_calls == 1


def test_a_target_behind_an_occluder_is_found_by_moving_it_and_looking():
    world = FakeWorld(
        [cube("occ", 0.56, 0.0, 0.07, 0.09)], hidden=[(cube("tgt", 0.48, 0.0, 0.045), "occ")]
    )
    agent, r = run(world, {"kind": "holding", "target": "tgt"})
    assert r.exit_reason is ExitReason.SUCCESS, (r.message, r.events)
    assert world.calls[0] == ("pick", "occ") and world.calls[-1] == ("pick", "tgt")
    assert any("revealed" in e or "tgt seen at" in e for e in r.events), r.events
    assert world.held == "tgt" and "tgt" in agent.model.known
    assert r.repartitions >= 1  # occ moved, tgt appeared
    # found, but the rest of the plan used its assumed pose: one replan, for that reason
    assert r.replan_reasons == {"sense_found": 1} and r.planner_calls == 2
    assert r.fd_calls >= r.planner_calls


def test_a_pick_that_keeps_failing_ends_the_episode_without_looping():
    world = FakeWorld([cube("tgt", 0.5, 0.0, 0.045)], picks_fail=True)
    _, r = run(world, {"kind": "holding", "target": "tgt"})
    assert r.exit_reason is ExitReason.NO_PLAN_FOUND
    assert f"failed {MAX_SAME_FAILURES} times" in r.message and "missed_grasp" in r.message
    assert world.calls == [("pick", "tgt")] * MAX_SAME_FAILURES
    assert r.replan_reasons == {"execution_failed": MAX_SAME_FAILURES - 1}


def test_a_plan_that_ends_but_fails_the_physical_check_is_a_false_success():
    world = FakeWorld([cube("tgt", 0.5, 0.0, 0.045)], goal_ok=False)
    _, r = run(world, {"kind": "holding", "target": "tgt"})
    assert r.exit_reason is ExitReason.FALSE_SUCCESS
    assert "physics check failed: holding 'tgt'" in r.message


def test_a_target_that_is_nowhere_ends_search_exhausted_after_every_shadow_is_seen():
    world = FakeWorld([cube("occ", 0.56, 0.0, 0.07, 0.09)])
    agent, r = run(world, {"kind": "holding", "target": "ghost"})
    assert r.exit_reason is ExitReason.SEARCH_EXHAUSTED, (r.message, r.events)
    assert ("sense", "ghost") in world.calls
    assert agent.belief.unknown_shadows == [] and agent.belief.hidden == ["ghost"]
    assert sum(r.replan_reasons.values()) == r.planner_calls - 1
    assert set(r.replan_reasons) <= {"sense_empty", "sense_blocked", "unprotected_retry"}


def test_an_agent_without_any_camera_or_a_hand_camera_the_world_lacks_is_refused():
    import pytest

    from planning.agent.loop import AgentConfig
    from planning.errors import PlanningError

    world = FakeWorld([cube("tgt", 0.5, 0.0, 0.045)])
    goal = {"kind": "holding", "target": "tgt"}
    with pytest.raises(
        PlanningError, match="AgentConfig needs a sensor: fixed_camera, hand_camera"
    ):
        SensePlanActAgent(world, frame(goal), AgentConfig(fixed_camera=False))
    with pytest.raises(
        PlanningError, match="AgentConfig.hand_camera needs a world with look_region"
    ):
        SensePlanActAgent(world, frame(goal), AgentConfig(hand_camera=True))


def _target_behind_occ(**kwargs) -> FakeWorld:
    """A 9 cm occluder at 0.56 m with the target hidden behind it, nearer the robot."""
    return FakeWorld(
        [cube("occ", 0.56, 0.0, 0.07, 0.09)],
        hidden=[(cube("tgt", 0.48, 0.0, 0.045), "occ")],
        **kwargs,
    )


def test_an_object_put_down_out_of_sight_is_believed_where_the_hand_released_it():
    world = _target_behind_occ(unseen={"occ"})
    agent, r = run(world, {"kind": "holding", "target": "tgt"})
    assert r.exit_reason is ExitReason.SUCCESS, (r.message, r.events)
    assert any("occ is out of sight after (place occ" in e for e in r.events), r.events
    believed, true = agent.model.known["occ"].pos, world.objects["occ"].pos
    assert np.allclose(believed[:2], true[:2], atol=0.01), (believed, true)
    assert not np.allclose(believed[:2], (0.56, 0.0), atol=0.02)  # not its pose before the pick


def test_a_pick_that_failed_yet_left_the_object_in_the_fingers_is_released_and_replanned():
    """The gripper holds what the belief never had held (a pick reported not lifted): the
    plan carries on to its release, and the release replans instead of ending the
    episode in an error (clutter find-and-tray-stack d8 s3 did: BeliefError)."""
    world = _target_behind_occ(stuck_once={"occ"})
    _, r = run(world, {"kind": "holding", "target": "tgt"})
    assert r.exit_reason is ExitReason.SUCCESS, (r.message, r.events)
    assert any("occ released, but the belief never had it held" in e for e in r.events)
    assert world.calls[:2] == [("pick", "occ"), ("place", "occ")]
