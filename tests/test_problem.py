"""Tests of planning.task.problem: facts from partition + belief, goals, the explicit-facts problem."""

from __future__ import annotations

import pytest
from unified_planning.environment import Environment
from unified_planning.io import PDDLWriter

from boxels.partition import build_partition
from planning.belief import Belief
from planning.task.domain import BoxelDomain
from planning.task.problem import (
    ExplicitInitProblem,
    GoalError,
    GoalSpec,
    task_facts,
    to_up_problem,
)
from sim.scenes import generate_scene


@pytest.fixture(scope="module")
def domain():
    env = Environment()
    env.credits_stream = None
    return BoxelDomain.build(env)


def _belief(goal, difficulty, seed, strategy="semantic"):
    scene = generate_scene(goal, difficulty, seed)
    vis = scene.visible_only()
    target = scene.goal.get("target")
    hidden = {target: scene.object(target).size} if target and scene.object(target).hidden else {}
    return scene, Belief.from_partition(build_partition(vis, strategy), vis, hidden=hidden)


def test_holding_facts_describe_belief_and_goal():
    scene, belief = _belief("holding", 3, 0)
    tf = task_facts(belief, GoalSpec.from_dict(scene.goal))
    target = scene.goal["target"]
    assert tf.goal == [("holding", target)]
    assert ("handempty",) in tf.init and ("at_config", "q0") in tf.init
    for ob in scene.visible_only().objects:
        where = belief.location(ob.name)
        assert {
            ("obj_at_boxel", ob.name, where),
            ("obj_at_boxel_KIF", ob.name, where),
            ("obj_pose_known", ob.name),
        } <= tf.init
        assert ("on_table", ob.name) in tf.init and ("clear", ob.name) in tf.init
    assert ("obj_pose_known", target) not in tf.init
    assert not any(f[0] == "obj_at_boxel_KIF" and f[1] == target for f in tf.init)  # all unknown
    kinds = {f[0] for f in tf.init}
    assert {
        "is_object",
        "is_shadow",
        "is_free_space",
        "blocks_view_at",
        "boxel_fits",
        "on_surface",
    } <= kinds


def test_observed_shadows_drop_their_view_facts():
    scene, belief = _belief("holding", 3, 0)
    goal = GoalSpec.from_dict(scene.goal)
    before = {f for f in task_facts(belief, goal).init if f[0] == "blocks_view_at"}
    region = belief.shadows[0]
    belief.observe_region(region)
    tf = task_facts(belief, goal)
    after = {f for f in tf.init if f[0] == "blocks_view_at"}
    assert ("obj_at_boxel_KIF", scene.goal["target"], region) in tf.init
    assert after == {f for f in before if f[3] != region}


def test_stack_and_tray_goals():
    scene, belief = _belief("find-and-tray-stack", 2, 0)
    tf = task_facts(belief, GoalSpec.from_dict(scene.goal))
    assert tf.goal == [("on", a, b) for a, b in scene.goal["on"]]
    assert ("is_tray", scene.goal["tray"]) in tf.init
    assert not any(
        f[0] == "boxel_fits" and f[1] == scene.goal["tray"] for f in tf.init
    )  # never placed


def test_goal_errors_say_what_is_allowed():
    with pytest.raises(GoalError, match="allowed"):
        GoalSpec.from_dict({"kind": "juggle"})
    with pytest.raises(GoalError, match="needs 'target'"):
        GoalSpec.from_dict({"kind": "holding"})
    _, belief = _belief("holding", 2, 0)
    with pytest.raises(GoalError, match="unknown objects"):
        task_facts(belief, GoalSpec("holding", "ghost"))


def test_up_problem_holds_only_explicit_facts_and_writes_them(domain, tmp_path):
    scene, belief = _belief("holding", 3, 0, "uniform")
    tf = task_facts(belief, GoalSpec.from_dict(scene.goal))
    assert len(belief.boxels) > 250  # uniform scale
    problem = to_up_problem(domain, tf)
    assert isinstance(problem, ExplicitInitProblem)
    assert len(problem.initial_values) == len(tf.init)  # nothing grounded beyond the facts
    PDDLWriter(problem).write_problem(str(tmp_path / "p.pddl"))
    text = (tmp_path / "p.pddl").read_text()
    for fact in sorted(tf.init)[:50]:
        assert f"({' '.join(fact)})" in text


def test_a_stacked_object_still_blocks_the_views_its_boxel_blocks():
    # find-and-tray-stack: the base cube on the tray sits at itself (obj_at_boxel b b);
    # the partition's view facts name its object boxel, so they are moved onto it
    scene = generate_scene("find-and-tray-stack", 3, 0)
    base, tray = scene.goal["base"], scene.goal["tray"]
    t = scene.object(tray)
    b = scene.object(base)
    top = t.pos[2] + t.size[2] / 2
    on_tray = b.moved((t.pos[0], t.pos[1], top + b.size[2] / 2))
    vis = scene.visible_only().with_objects(
        [on_tray if o.name == base else o for o in scene.visible_only().objects]
    )
    part = build_partition(vis, "semantic")
    hidden = {o.name: o.size for o in scene.objects if o.hidden}
    belief = Belief.from_partition(part, vis, hidden=hidden, on={base: tray})
    assert belief.location(base) == base
    own = part.object_boxel(base).id
    mine = [r for o, bx, r in part.blocks_view_at if o == base and bx == own]
    live = set(belief.unknown_shadows)
    tf = task_facts(belief, GoalSpec.from_dict(scene.goal))
    moved = {f[3] for f in tf.init if f[0] == "blocks_view_at" and f[1:3] == (base, base)}
    assert moved and moved == {r for r in mine if r in live}
    assert not any(f[0] == "blocks_view_at" and f[1:3] == (base, own) for f in tf.init)
