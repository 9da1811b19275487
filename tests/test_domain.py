"""Tests of planning.task.domain: names, costs, and the expanded visibility semantics.

UP 1.3 cannot read ``:derived`` predicates, so ``view_clear`` is a quantified
negative precondition. These tests check, on states constructed over a real
partition, that it agrees with the thesis's derived formulation evaluated in
Python, both in UP's sequential simulator and in Fast Downward's answers.
"""

from __future__ import annotations

import random

import pytest
from unified_planning.engines.sequential_simulator import (
    UPSequentialSimulator as SequentialSimulator,
)
from unified_planning.environment import get_environment

from boxels.partition import build_partition
from planning.belief import Belief
from planning.task.domain import ACTION_COSTS, BoxelDomain, derived_view_clear
from planning.task.fd import FastDownward, FDConfig, FDStatus
from planning.task.problem import TaskFacts, to_up_problem
from sim.scenes import generate_scene


@pytest.fixture(scope="module")
def domain():
    env = get_environment()  # UP's grounder (simulator) only works in the global environment
    env.credits_stream = None
    return BoxelDomain.build(env)


@pytest.fixture(scope="module")
def world():
    scene = generate_scene("holding", 3, 1)
    vis = scene.visible_only()
    part = build_partition(vis, "semantic")
    target = scene.goal["target"]
    belief = Belief.from_partition(part, vis, hidden={target: scene.object(target).size})
    return belief, target


def test_names_and_costs_follow_the_thesis(domain):
    assert set(domain.actions) == {"sense", "look", "move", "pick", "place", "stack"}
    assert ACTION_COSTS == {"sense": 1, "look": 1, "move": 1, "pick": 1, "place": 1, "stack": 2}
    for name in (
        "obj_at_boxel",
        "obj_at_boxel_KIF",
        "blocks_view_at",
        "on",
        "on_table",
        "clear",
        "is_tray",
    ):
        assert name in domain.fluents
    assert domain.parameter_names("move") == ("q1", "q2", "b", "t")
    assert ("kin_solution", ("o", "b", "g", "q")) in domain.precondition_atoms("pick")


def _random_states(belief, rng, n):
    """Object placements drawn from boxels that appear in blocks_view_at facts (and elsewhere)."""
    movable = sorted({o for o, _, _ in belief.partition.blocks_view_at})
    cells = sorted({b for _, b, _ in belief.partition.blocks_view_at})
    free = [b.id for b in belief.boxels.values() if b.kind == "free_space"]
    for _ in range(n):
        yield {o: rng.choice(cells + free) for o in movable if rng.random() < 0.8}


def _facts(belief, target, at):
    tf = TaskFacts()
    tf.objects["Boxel"] = list(belief.boxels)
    tf.objects["Obj"] = sorted(set(belief.objects))
    tf.objects["Config"] = ["q0"]
    for b in belief.boxels.values():
        tf.init.add((f"is_{b.kind}", b.id))
    for o, b in at.items():
        tf.init.add(("obj_at_boxel", o, b))
        tf.init.add(("obj_pose_known", o))
    tf.init.update(("blocks_view_at", *t) for t in belief.partition.blocks_view_at)
    tf.init.add(("handempty",))
    tf.init.add(("at_config", "q0"))
    return tf


def test_view_clear_matches_derived_semantics_in_the_simulator(domain, world):
    belief, target = world
    blocks = set(belief.partition.blocks_view_at)
    shadows = set(belief.shadows)
    rng = random.Random(0)
    agree = clear_seen = 0
    for at in _random_states(belief, rng, 12):
        tf = _facts(belief, target, at)
        tf.goal = [("holding", target)]
        problem = to_up_problem(domain, tf)
        sim = SequentialSimulator(problem)
        state = sim.get_initial_state()
        sense = problem.action("sense")
        h = problem.object(target)
        for r in sorted(belief.boxels)[:20]:
            expected = derived_view_clear(r, shadows, belief.objects, at.items(), blocks)
            applicable = sim.is_applicable(state, sense, (h, problem.object(r)))
            assert applicable == expected, (at, r)
            agree += 1
            clear_seen += expected
    assert agree > 100 and 0 < clear_seen < agree  # both outcomes were exercised


def test_fast_downward_agrees_with_derived_semantics():
    from unified_planning.environment import Environment

    scene = generate_scene("holding", 2, 3)
    vis = scene.visible_only()
    part = build_partition(vis, "semantic")
    target = scene.goal["target"]
    belief = Belief.from_partition(part, vis, hidden={target: scene.object(target).size})
    env = Environment()
    env.credits_stream = None
    domain = BoxelDomain.build(env)
    blocks = set(part.blocks_view_at)
    shadows = set(belief.shadows)
    rng = random.Random(1)
    outcomes = set()
    with FastDownward(env, FDConfig(timeout_s=20)) as fd:
        for at in _random_states(belief, rng, 3):
            for r in sorted(shadows)[:2]:
                tf = _facts(belief, target, at)
                tf.goal = [("obj_at_boxel_KIF", target, r)]  # only `sense` can reach it
                res = fd.solve(to_up_problem(domain, tf))
                expected = derived_view_clear(r, shadows, belief.objects, at.items(), blocks)
                assert (res.status is FDStatus.SOLVED) == expected, (at, r, res.status, res.message)
                outcomes.add(expected)
                if expected:
                    assert res.actions == (("sense", (target, r)),)
    assert outcomes == {True, False}
