"""Tests of planning.task.search: the focused stream algorithm and the TaskPlanner entry point.

Every plan is checked with unified-planning's sequential plan validator over
the real facts the streams certified. Real Fast Downward, mink IK and OMPL.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from boxels.partition import build_partition
from planning.belief import Belief
from planning.errors import PlanningError
from planning.task.fd import FDStatus
from planning.task.plan import PlanStatus
from planning.task.planner import PlannerConfig, TaskPlanner
from planning.task.problem import GoalSpec, task_facts
from planning.task.scene import PlanningScene
from planning.task.search import LazyConfig, LazySolver, validate_plan
from planning.task.streams import (
    ContextSampler,
    GraspSampler,
    KinSampler,
    Stream,
    thesis_streams,
)
from sim.scenes import generate_scene

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@pytest.fixture(scope="module")
def planner():
    with TaskPlanner(PlannerConfig(budget_s=60.0)) as tp:
        yield tp


def _setup(goal, difficulty, seed, family="thesis"):
    scene = generate_scene(goal, difficulty, seed, family=family)
    vis = scene.visible_only()
    target = scene.goal.get("target")
    hidden = {target: scene.object(target).size} if target and scene.object(target).hidden else {}
    part = build_partition(vis, "semantic")
    return scene, part, Belief.from_partition(part, vis, hidden=hidden)


def _names(result):
    return [a.name for a in result.plan]


def test_hidden_target_plan_senses_before_it_picks(planner):
    scene, part, belief = _setup("holding", 3, 0)
    target = scene.goal["target"]
    res = planner.solve(part, belief, HOME, scene.goal)
    assert res.status is PlanStatus.SOLVED, res.message
    assert validate_plan(planner.domain, res)
    steps = [(a.name, a.object) for a in res.plan]
    assert steps.index(("sense", target)) < steps.index(("pick", target))
    assert res.plan[-1].name == "pick" and res.plan[-1].object == target
    manipulations = [a for a in res.plan if a.name != "sense"]
    for prev, act in zip(manipulations, manipulations[1:], strict=False):
        if prev.name == "move":
            assert act.name in ("pick", "place", "stack")  # never two moves in a row
            assert np.allclose(prev.trajectory[-1], act.q)  # the move ends where the action starts
    assert res.planner_calls >= 1 and res.init_facts[0] > 0 and res.planning_time_s > 0


def test_blocked_view_moves_the_blocker_first_and_keeps_unknown_shadows_visible(planner):
    scene, part, belief = _setup("holding", 2, 4)
    res = planner.solve(part, belief, HOME, scene.goal)
    assert res.status is PlanStatus.SOLVED, res.message
    assert validate_plan(planner.domain, res)
    sense = next(i for i, a in enumerate(res.plan) if a.name == "sense")
    region = res.plan[sense].boxel
    blockers = {o for o, b, r in part.blocks_view_at if r == region and belief.location(o) == b}
    assert blockers, "the sensed region starts out blocked"
    picked_before = {a.object for a in res.plan[:sense] if a.name == "pick"}
    assert blockers <= picked_before
    live = set(belief.unknown_shadows)
    for a in res.plan:
        if a.name == "place":
            assert not any(
                o == a.object and b == a.boxel and r in live for o, b, r in part.blocks_view_at
            )


@pytest.mark.parametrize("height", [2, 3, 4, 5])
def test_towers(planner, height):
    scene, part, belief = _setup("stack", height, 0)
    res = planner.solve(part, belief, HOME, scene.goal)
    assert res.status is PlanStatus.SOLVED, res.message
    assert validate_plan(planner.domain, res)
    stacks = [(a.object, a.boxel) for a in res.plan if a.name == "stack"]
    assert sorted(stacks) == sorted(tuple(p) for p in scene.goal["on"])
    assert len(stacks) == height - 1


def test_find_and_tray_stack(planner):
    scene, part, belief = _setup("find-and-tray-stack", 2, 0)
    res = planner.solve(part, belief, HOME, scene.goal)
    assert res.status is PlanStatus.SOLVED, res.message
    assert validate_plan(planner.domain, res)
    names = _names(res)
    assert names.index("sense") < len(names) - 1 and names[-1] == "stack"


def test_impossible_goal_is_no_plan_not_a_hang(planner):
    scene, part, belief = _setup("find-and-tray-stack", 2, 0)
    start = time.monotonic()
    res = planner.solve(part, belief, HOME, {"kind": "holding", "target": scene.goal["tray"]})
    assert res.status is PlanStatus.NO_PLAN
    assert "no plan" in res.message
    assert time.monotonic() - start < 30.0


def test_deadline_in_the_past_times_out(planner):
    scene, part, belief = _setup("holding", 2, 0)
    res = planner.solve(part, belief, HOME, scene.goal, deadline=time.monotonic() - 1.0)
    assert res.status is PlanStatus.TIMED_OUT


class _FailFirstGrasp(GraspSampler):
    """The thesis grasp sampler, except that its first attempt fails."""

    def samples(self, inputs):
        yield None
        yield from super().samples(inputs)


class _FailFirstMotion(ContextSampler):
    """The thesis motion sampler, except that the first motion it is asked for fails."""

    max_attempts = 3

    def __init__(self, inner):
        self.inner = inner
        self.failed = None

    def relevant(self, inputs):
        return self.inner.relevant(inputs)

    def describe(self, inputs):
        return self.inner.describe(inputs)

    def sample(self, inputs, state, attempt):
        if self.failed is None:
            self.failed = inputs
            return None
        return self.inner.sample(inputs, state, attempt)


def _solver(planner, scene, belief, replace_stream, config=None):
    goal = GoalSpec.from_dict(scene.goal)
    ps = PlanningScene(belief)
    streams = tuple(replace_stream(s, ps) for s in thesis_streams(ps, set(goal.on)))
    return LazySolver(
        planner.domain,
        task_facts(belief, goal),
        streams,
        ps.initial_state(),
        HOME,
        planner.fd,
        LazyConfig() if config is None else config,
        ps,
    )


def test_failed_grasp_is_retried_at_a_higher_effort(planner):
    scene, _, belief = _setup("holding", 2, 0)

    def swap(s, ps):
        if s.name != "sample-grasp":
            return s
        return Stream(s.name, s.inputs, s.domain, s.outputs, s.certified, _FailFirstGrasp(ps))

    res = _solver(planner, scene, belief, swap).solve(time.monotonic() + 60)
    assert res.status is PlanStatus.SOLVED, res.message
    assert res.effort >= 1 and res.planner_calls >= 3
    assert validate_plan(planner.domain, res)


def _fail_first_grasp(s, ps):
    if s.name != "sample-grasp":
        return s
    return Stream(s.name, s.inputs, s.domain, s.outputs, s.certified, _FailFirstGrasp(ps))


def test_max_effort_zero_stops_where_new_samples_would_be_needed(planner):
    scene, _, belief = _setup("holding", 2, 0)
    solver = _solver(planner, scene, belief, _fail_first_grasp, LazyConfig(max_effort=0))
    res = solver.solve(time.monotonic() + 60)
    # the only grasp effort 0 offers failed: no plan, and no sampling beyond effort 0
    assert res.status is PlanStatus.NO_PLAN, res.message
    assert res.effort == 0 and "effort 0" in res.message


def test_give_up_when_stuck_ends_a_long_call_at_the_top_effort_with_no_plan(planner):
    scene, _, belief = _setup("holding", 2, 0)
    # every call after the first is limited to 1 ms: the second call cannot finish
    tight = {"max_effort": 0, "call_timeout_factor": 1e-6, "min_call_timeout_s": 1e-3}
    # a quick caller's floor is stuck_call_timeout_s, not min_call_timeout_s (60 s here)
    quick = LazyConfig(
        **{**tight, "min_call_timeout_s": 60.0}, give_up_when_stuck=True, stuck_call_timeout_s=1e-3
    )
    stuck = _solver(planner, scene, belief, _fail_first_grasp, quick).solve(time.monotonic() + 60)
    assert stuck.status is PlanStatus.NO_PLAN
    assert stuck.message.startswith("gave up at effort 0") and stuck.planner_calls == 2
    # without it the top effort's calls run to the deadline: the same search ends in NO_PLAN
    # by proof (Fast Downward finds the problem unsolvable), not by giving up
    patient = _solver(planner, scene, belief, _fail_first_grasp, LazyConfig(**tight)).solve(
        time.monotonic() + 60
    )
    assert patient.status is PlanStatus.NO_PLAN and "gave up" not in patient.message


def _same(s, ps):
    return s


def test_give_up_when_stuck_limits_the_first_call_too(planner):
    scene, _, belief = _setup("holding", 2, 0)
    # a first call limited to 1 ms cannot finish: a quick caller gives up at once
    quick = LazyConfig(max_effort=0, give_up_when_stuck=True, first_call_timeout_s=1e-3)
    stuck = _solver(planner, scene, belief, _same, quick).solve(time.monotonic() + 60)
    assert stuck.status is PlanStatus.NO_PLAN and stuck.planner_calls == 1
    assert stuck.message.startswith("gave up at effort 0") and "first call's limit" in stuck.message
    # the limit binds only a quick caller: the patient search solves the same problem
    patient = LazyConfig(max_effort=0, first_call_timeout_s=1e-3)
    res = _solver(planner, scene, belief, _same, patient).solve(time.monotonic() + 60)
    assert res.status is PlanStatus.SOLVED, res.message
    with pytest.raises(PlanningError, match="first_call_timeout_s must be a positive"):
        LazyConfig(first_call_timeout_s=0)
    with pytest.raises(PlanningError, match="stuck_call_timeout_s must be a positive"):
        LazyConfig(stuck_call_timeout_s=-1.0)
    with pytest.raises(PlanningError, match="stuck_call_timeout_s must be a positive"):
        LazyConfig(stuck_call_timeout_s=True)  # not a number of seconds


def test_solve_passes_a_calls_effort_overrides_and_refuses_bad_ones(planner):
    scene, part, belief = _setup("holding", 2, 0)
    res = planner.solve(part, belief, HOME, scene.goal, max_effort=0, give_up_when_stuck=True)
    assert res.status is PlanStatus.SOLVED and res.effort == 0
    assert validate_plan(planner.domain, res)
    with pytest.raises(PlanningError, match="max_effort must be an int >= 0"):
        planner.solve(part, belief, HOME, scene.goal, max_effort=-1)


def test_failed_motions_are_retried_with_new_attempts(planner):
    scene, _, belief = _setup("holding", 2, 0)

    def swap(s, ps):
        if s.name != "plan-motion":
            return s
        return Stream(
            s.name, s.inputs, s.domain, s.outputs, s.certified, _FailFirstMotion(s.sampler)
        )

    solver = _solver(planner, scene, belief, swap)
    res = solver.solve(time.monotonic() + 60)
    assert res.status is PlanStatus.SOLVED, res.message
    moves = [a for a in res.plan if a.name == "move"]
    assert res.planner_calls >= 2 and res.stream_calls["plan-motion"] > len(moves)
    # every solved Fast Downward call but the last found a plan some stream refuted
    solved = sum(r.status is FDStatus.SOLVED for r in solver.fd_results)
    assert res.refuted.get("plan-motion", 0) >= 1
    assert sum(res.refuted.values()) == solved - 1
    assert res.to_dict()["refuted"] == res.refuted
    assert all(a.trajectory is not None and a.trajectory.shape[1] == 7 for a in moves)
    assert validate_plan(planner.domain, res)


class _NoKinForFirstGrasp(KinSampler):
    """The thesis compute-kin, except that the target's first grasp finds no configuration."""

    target = ""

    def samples(self, inputs):
        obj, _, grasp = inputs
        if obj == self.target and grasp.rank == 0:
            return
        yield from super().samples(inputs)


def test_an_ik_that_finds_nothing_asks_the_grasp_stream_for_another_grasp(planner):
    """compute-kin is context-free: when it fails for every cell of a grasp, the grasp's
    sampler is asked again at the next effort (it was not before: its grasp had worked)."""
    scene, _, belief = _setup("holding", 2, 0)
    target = scene.goal["target"]

    def swap(s, ps):
        if s.name != "compute-kin":
            return s
        kin = _NoKinForFirstGrasp(s.sampler.scene, s.sampler.place_boxels)
        kin.target = target
        return Stream(s.name, s.inputs, s.domain, s.outputs, s.certified, kin)

    res = _solver(planner, scene, belief, swap).solve(time.monotonic() + 60)
    assert res.status is PlanStatus.SOLVED, res.message
    pick = next(a for a in res.plan if a.name == "pick" and a.object == target)
    assert pick.grasp.rank >= 1 and res.effort >= 1
    assert res.refuted.get("compute-kin", 0) >= 1  # the plans with the first grasp
    assert validate_plan(planner.domain, res)


def test_eager_mode_agrees_and_evaluates_more(planner):
    scene, part, belief = _setup("holding", 2, 0)
    lazy = planner.solve(part, belief, HOME, scene.goal)
    with TaskPlanner(PlannerConfig(eager=True)) as eager_planner:
        eager = eager_planner.solve(part, belief, HOME, scene.goal)
    assert lazy.status is eager.status is PlanStatus.SOLVED
    assert validate_plan(planner.domain, eager)
    assert sum(eager.stream_calls.values()) > sum(lazy.stream_calls.values())


def test_when_every_free_cell_blocks_a_shadow_the_plan_says_so(planner):
    """A partition where each cell an occluder fits in blocks some unknown shadow."""
    scene, part, _ = _setup("holding", 3, 0)
    doc = part.to_dict()
    shadows = [b["id"] for b in doc["boxels"] if b["kind"] == "shadow"]
    free = [b["id"] for b in doc["boxels"] if b["kind"] == "free_space"]
    occluders = [o.name for o in scene.visible_only().objects]
    doc["blocks_view_at"] += [
        [o, b, shadows[i % len(shadows)]] for o in occluders for i, b in enumerate(free)
    ]
    vis = scene.visible_only()
    target = scene.goal["target"]
    belief = Belief.from_partition(doc, vis, hidden={target: scene.object(target).size})
    res = planner.solve(None, belief, HOME, scene.goal)  # the belief read doc already
    assert res.status is PlanStatus.SOLVED, res.message
    assert res.views_protected is False
    assert res.planner_calls >= 2  # the protected search was tried first
    names = _names(res)
    assert names[-1] == "pick" and "sense" in names
    from planning.task.domain import BoxelDomain

    relaxed = BoxelDomain.build(planner.env, protect_unknown_views=False)
    assert validate_plan(relaxed, res)


def test_replanning_while_holding_carries_on_with_the_held_grasp(planner):
    scene, part, belief = _setup("holding", 3, 0)
    first = planner.solve(part, belief, HOME, scene.goal)
    pick = next(a for a in first.plan if a.name == "pick")
    belief.picked(pick.object, pick.grasp)
    res = planner.solve(part, belief, pick.q, scene.goal)
    assert res.status is PlanStatus.SOLVED, res.message
    assert validate_plan(planner.domain, res)
    placed = [a for a in res.plan if a.name in ("place", "stack")]
    assert placed[0].object == pick.object and placed[0].grasp == pick.grasp
    assert res.plan[-1].name == "pick" and res.plan[-1].object == scene.goal["target"]


def _reference_problem(solver, level):
    """The fixpoint of _problem before it skipped unchanged streams (for equality)."""
    tf = solver.base.copy()
    for name, t in solver.values.type.items():
        if (
            name != solver.q0
            and not solver.values.optimistic(name)
            and name not in solver.values.contextual
        ):
            tf.add_object(t, name)
    optimistic, seen, changed = {}, set(), True
    while changed:
        changed = False
        for stream in solver.streams:
            for inputs in list(solver._bindings(stream, tf.objects, tf.init)):
                if (stream.name, inputs) in seen:
                    continue
                seen.add((stream.name, inputs))
                changed = True
                inst = solver._instance(stream, inputs)
                if not stream.context_dependent:
                    for outs in inst.results:
                        tf.extend(stream.certified_facts(inputs, outs))
                if inst.offering(level):
                    outs = solver._placeholders(inst)
                    for (_, t), n in zip(stream.outputs, outs, strict=True):
                        if n not in tf.objects[t]:
                            tf.add_object(t, n)
                    for fact in stream.certified_facts(inputs, outs):
                        if fact not in tf.init:
                            tf.init.add(fact)
                            optimistic[fact] = inst
    return tf, optimistic


class _CheckedSolver(LazySolver):
    """Checks every problem handed to Fast Downward against the reference fixpoint."""

    checked = 0

    def _problem(self, level):
        tf, optimistic = super()._problem(level)
        ref_tf, ref_optimistic = _reference_problem(self, level)  # same state, after tf's
        assert tf.init == ref_tf.init and tf.objects == ref_tf.objects and tf.goal == ref_tf.goal
        assert optimistic == ref_optimistic  # same facts from the same instances
        self.checked += 1
        return tf, optimistic


@pytest.mark.parametrize(
    ("goal", "difficulty", "seed", "fail", "calls", "family"),
    [
        ("holding", 2, 0, "grasp", 3, "thesis"),
        # a failed motion pair, left out at level 0 and offered again from level 1
        ("holding", 2, 0, "grasp+motion", 3, "thesis"),
        ("stack", 3, 1, "", 1, "thesis"),
        ("holding", 8, 2, "", 1, "clutter"),  # wide, side-grasped objects; many pairs
    ],
)
def test_problem_skipping_unchanged_streams_equals_the_full_fixpoint(
    planner, goal, difficulty, seed, fail, calls, family
):
    scene, _, belief = _setup(goal, difficulty, seed, family)
    g = GoalSpec.from_dict(scene.goal)
    ps = PlanningScene(belief)
    streams = thesis_streams(ps, set(g.on))
    motion = None
    if "grasp" in fail:  # raises the effort: problems at levels 0-2, with failed instances
        streams = tuple(
            Stream(s.name, s.inputs, s.domain, s.outputs, s.certified, _FailFirstGrasp(ps))
            if s.name == "sample-grasp"
            else s
            for s in streams
        )
    if "motion" in fail:  # plan-motion keeps its shared placeholder: the bulk path
        swapped = []
        for s in streams:
            if s.name == "plan-motion":
                motion = _FailFirstMotion(s.sampler)
                s = Stream(
                    s.name,
                    s.inputs,
                    s.domain,
                    s.outputs,
                    s.certified,
                    motion,
                    shared_placeholders=True,
                )
                assert LazySolver._pairwise(s)
            swapped.append(s)
        streams = tuple(swapped)
    solver = _CheckedSolver(
        planner.domain,
        task_facts(belief, g),
        streams,
        ps.initial_state(),
        HOME,
        planner.fd,
        LazyConfig(),
        ps,
    )
    res = solver.solve(time.monotonic() + 60)
    assert res.status is PlanStatus.SOLVED, res.message
    assert solver.checked == res.planner_calls >= calls
    if motion is not None:  # the failed pair: left out at level 0, offered from level 1
        (inst,) = [
            i
            for (name, _), i in solver.instances.items()
            if name == "plan-motion"
            and all(
                solver._input_value(n) is v for n, v in zip(i.inputs, motion.failed, strict=True)
            )
        ]
        assert inst.failures >= 1 and 1 in inst.offers  # offered again after failing once
