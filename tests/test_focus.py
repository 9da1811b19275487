"""Tests of planning.agent.focus: which unknown shadows a planner call is offered."""

from __future__ import annotations

import pytest

from boxels.partition import build_partition
from experiments.episodes import EpisodeConfig, run_episode
from planning.agent.focus import blockers_now, focus, shadow_key
from planning.agent.loop import AgentConfig, AgentError
from planning.belief import Belief
from planning.task.problem import GoalSpec, task_facts
from sim.scenes import generate_scene


def _belief(goal, difficulty, seed, family="thesis"):
    scene = generate_scene(goal, difficulty, seed, family=family)
    vis = scene.visible_only()
    hidden = {o.name: o.size for o in scene.objects if o.hidden}
    return scene, Belief.from_partition(build_partition(vis), vis, hidden=hidden)


@pytest.fixture(scope="module")
def clutter():
    return _belief("holding", 12, 0, family="clutter")


def test_clutter_focus_offers_whole_cheapest_groups(clutter):
    _, belief = clutter
    fo = focus(belief, size=16, min_unknown=32)
    assert fo.shadows is not None
    assert 16 <= len(fo.shadows) < len(fo.candidates)
    assert set(fo.shadows) <= set(fo.candidates) <= set(belief.unknown_shadows)
    blockers = fo.blockers
    worst_in = max(len(blockers[r]) for r in fo.shadows)
    surface = belief.surface_ids()
    # nothing left out is cheaper to uncover than what was offered
    left_out = [r for r in fo.candidates if r not in fo.shadows and r in surface]
    assert all(len(blockers[r]) >= min(len(blockers[s]) for s in fo.shadows) for r in left_out)
    assert worst_in <= min(len(blockers[r]) for r in left_out) + 1
    # whole groups: a shadow offered brings every surface shadow with the same blockers
    for r in fo.shadows:
        same = {s for s in left_out if blockers[s] == blockers[r]}
        assert not same
    assert focus(belief, size=16, min_unknown=32) == fo  # deterministic


def test_blockers_are_the_objects_at_their_boxels(clutter):
    _, belief = clutter
    blockers = blockers_now(belief)
    at = {(o, belief.location(o)) for o in belief.objects}
    for o, b, r in belief.partition.blocks_view_at:
        if r in blockers and (o, b) in at:
            assert o in blockers[r]
    assert set(blockers) == set(belief.unknown_shadows)


def test_few_unknown_shadows_are_not_focused():
    _, belief = _belief("holding", 4, 0)
    fo = focus(belief, min_unknown=32)
    assert fo.shadows is None
    assert fo.offered() == frozenset(fo.candidates)


def test_tried_shadows_rank_last(clutter):
    _, belief = clutter
    first = focus(belief, size=16, min_unknown=32)
    tried = frozenset(shadow_key(belief, r) for r in first.shadows)
    second = focus(belief, size=16, min_unknown=32, tried=tried)
    assert not (first.shadows & second.shadows)


def test_shelf_shadows_only_fixtures_hide_are_unseeable_without_a_hand_camera():
    scene, belief = _belief("holding", 4, 0, family="shelf")
    fixtures = {o.name for o in scene.objects if o.role == "fixture"}
    fo = focus(belief)
    assert fo.unseeable
    for r in fo.unseeable:
        box = belief.boxels[r]
        assert fo.blockers[r] & fixtures or (not box.occluders and box.out_of_view)
    assert not (fo.unseeable & set(fo.candidates))
    assert not focus(belief, hand_camera=True).unseeable  # a wrist camera looks past them


def test_shadows_only_ungraspable_objects_hide_are_unseeable(clutter):
    from planning.task.planner import TaskPlanner

    _, belief = clutter
    with TaskPlanner() as planner:
        stuck = planner.ungraspable(belief)
    assert stuck == {"occ8", "occ9", "occ10"}  # too wide from above, side grasps out of reach
    before = focus(belief)
    fo = focus(belief, ungraspable=stuck)
    assert fo.unseeable > before.unseeable  # out-of-view shadows were unseeable already
    for r in fo.unseeable - before.unseeable:
        assert fo.blockers[r] & stuck
    assert set(fo.candidates) == set(before.candidates) - fo.unseeable
    assert not focus(belief, ungraspable=stuck, hand_camera=True).unseeable


def test_offered_shadows_limit_the_planner_problem(clutter):
    scene, belief = clutter
    goal = GoalSpec.from_dict(scene.goal)
    target = scene.goal["target"]
    full = task_facts(belief, goal)
    fo = focus(belief, size=16, min_unknown=32)
    belief.offered = fo.shadows
    try:
        focused = task_facts(belief, goal)
    finally:
        belief.offered = None

    def unknown(tf):
        known_not = {f[2] for f in tf.init if f[0] == "obj_at_boxel_KIF" and f[1] == target}
        return set(belief.shadows) - known_not

    def view_facts(tf):
        return {f[3] for f in tf.init if f[0] == "blocks_view_at"}

    assert unknown(full) == set(belief.unknown_shadows)
    assert unknown(focused) == set(fo.shadows)
    assert view_facts(focused) <= set(fo.shadows)
    assert len(view_facts(focused)) < len(view_facts(full))
    assert belief.unknown_shadows == sorted(unknown(full))  # the belief itself is unchanged


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"focus": 0}, "AgentConfig.focus must be an int >= 1 or None, got 0"),
        ({"focus_min_unknown": -1}, "AgentConfig.focus_min_unknown must be an int >= 0, got -1"),
    ],
)
def test_bad_focus_settings_are_refused(kwargs, message):
    with pytest.raises(AgentError) as e:
        AgentConfig(**kwargs)
    assert str(e.value) == message


def test_clutter_episode_plans_with_focused_quick_calls():
    """A real clutter episode: its plans come from focused calls at effort 0."""
    rec = run_episode(
        EpisodeConfig(goal="holding", difficulty=8, seed=1, family="clutter", budget=120)
    )
    assert rec.success, rec.message
    assert rec.focused_calls >= 1 and rec.focused_calls <= rec.planner_calls
    focused = [e for e in rec.events if "(focused on" in e]
    assert focused and "effort 0" in " ".join(rec.events)
