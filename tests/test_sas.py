"""Tests of planning.task.sas: our facts grounded straight into SAS+ agree with FD's translator."""

from __future__ import annotations

import numpy as np
import pytest
from unified_planning.engines import SequentialPlanValidator, ValidationResultStatus
from unified_planning.environment import Environment, get_environment
from unified_planning.plans import ActionInstance, SequentialPlan

from boxels.partition import build_partition
from planning.belief import Belief
from planning.errors import PlanningError
from planning.task.domain import BoxelDomain
from planning.task.fd import FastDownward, FDConfig, FDStatus
from planning.task.problem import GoalSpec, TaskFacts, task_facts, to_up_problem
from planning.task.sas import boxel_sas_task
from planning.task.scene import PlanningScene
from planning.task.search import LazyConfig, LazySolver
from planning.task.streams import thesis_streams
from sim.scenes import generate_scene

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@pytest.fixture(scope="module")
def env():
    env = Environment()
    env.credits_stream = None
    return env


@pytest.fixture(scope="module")
def engines(env):
    with (
        FastDownward(env, FDConfig(translator="boxel")) as ours,
        FastDownward(env, FDConfig(translator="fast-downward")) as theirs,
    ):
        yield ours, theirs


def _valid(tf: TaskFacts, actions, protect: bool) -> bool:
    """Whether unified-planning's validator accepts ``actions`` for ``tf``."""
    env = get_environment()  # UP 1.3's grounder builds actions in the global environment
    env.credits_stream = None
    problem = to_up_problem(BoxelDomain.build(env, protect), tf)
    objs = {o.name: o for o in problem.all_objects}
    plan = SequentialPlan(
        [ActionInstance(problem.action(n), [objs[a] for a in args]) for n, args in actions],
        environment=env,
    )
    with SequentialPlanValidator(environment=env) as validator:
        return validator.validate(problem, plan).status is ValidationResultStatus.VALID


def _first_call_facts(
    domain, goal: str, difficulty: int, seed: int, family: str = "thesis"
) -> TaskFacts:
    """The facts of a planner's first Fast Downward call on a generated scene (optimistic streams)."""
    scene = generate_scene(goal, difficulty, seed, family=family)
    vis = scene.visible_only()
    target = scene.goal.get("target")
    hidden = {target: scene.object(target).size} if target and scene.object(target).hidden else {}
    belief = Belief.from_partition(build_partition(vis, "semantic"), vis, hidden=hidden)
    g = GoalSpec.from_dict(scene.goal)
    ps = PlanningScene(belief)
    solver = LazySolver(
        domain,
        task_facts(belief, g),
        thesis_streams(ps, set(g.on)),
        ps.initial_state(),
        HOME,
        None,
        LazyConfig(),
        ps,
    )
    tf, _ = solver._problem(0)
    return tf


def _unstack_facts() -> TaskFacts:
    """Cube a on cube b; the goal is to hold b: pick a first (which clears b), put it down."""
    tf = TaskFacts()
    tf.objects.update(
        Boxel=["ba", "bb", "bf"],
        Obj=["a", "b"],
        Config=["q0", "qa", "qb", "qf"],
        Grasp=["g"],
        Trajectory=["t"],
    )
    tf.init |= {
        ("is_object", "ba"), ("is_object", "bb"), ("is_free_space", "bf"), ("on_surface", "bf"),
        ("obj_at_boxel", "a", "a"), ("obj_at_boxel_KIF", "a", "a"), ("on", "a", "b"),
        ("obj_at_boxel", "b", "bb"), ("obj_at_boxel_KIF", "b", "bb"), ("on_table", "b"),
        ("obj_pose_known", "a"), ("obj_pose_known", "b"), ("clear", "a"), ("handempty",),
        ("at_config", "q0"), ("boxel_fits", "a", "bf"),
        ("config_for_boxel", "qa", "a"), ("config_for_boxel", "qb", "bb"),
        ("config_for_boxel", "qf", "bf"),
        ("kin_solution", "a", "a", "g", "qa"), ("kin_solution", "a", "bf", "g", "qf"),
        ("kin_solution", "b", "bb", "g", "qb"),
    }  # fmt: skip
    for q1 in ("q0", "qa", "qb", "qf"):
        for q2 in ("qa", "qb", "qf"):
            if q1 != q2:
                tf.init.add(("motion", q1, q2, "t"))
    tf.goal = [("holding", "b")]
    return tf


def test_conditional_effects_of_pick_clear_the_support(env, engines):
    ours, _ = engines
    domain = BoxelDomain.build(env)
    tf = _unstack_facts()
    res = ours.solve_facts(domain, tf)
    assert res.status is FDStatus.SOLVED, res.message
    assert [n for n, _ in res.actions] == ["move", "pick", "move", "place", "move", "pick"]
    assert _valid(tf, res.actions, True)
    tf.init.discard(("kin_solution", "a", "bf", "g", "qf"))  # nowhere to put a down
    assert ours.solve_facts(domain, tf).status is FDStatus.UNSOLVABLE


@pytest.mark.parametrize("protect", [True, False])
@pytest.mark.parametrize(
    "goal,difficulty,seed",
    [("holding", 4, 0), ("holding", 4, 1), ("holding", 3, 2), ("stack", 3, 0),
     ("find-and-tray-stack", 4, 0), ("find-and-tray-stack", 5, 3)],
)  # fmt: skip
def test_agrees_with_fast_downwards_translator(env, engines, goal, difficulty, seed, protect):
    ours, theirs = engines
    domain = BoxelDomain.build(env, protect)
    tf = _first_call_facts(domain, goal, difficulty, seed)
    mine, ref = ours.solve_facts(domain, tf), theirs.solve_facts(domain, tf)
    assert mine.status is ref.status
    if mine.status is FDStatus.SOLVED:
        assert _valid(tf, mine.actions, protect)
        assert mine.init_facts == ref.init_facts == len(tf.init)


@pytest.mark.parametrize(
    ("goal", "difficulty", "seed", "family"),
    [("holding", 4, 0, "thesis"), ("holding", 8, 2, "clutter"), ("stack", 4, 1, "tower")],
)
def test_fast_move_operators_are_the_general_builders_text(
    env, monkeypatch, goal, difficulty, seed, family
):
    """The direct writing of moves gives byte for byte the task the general operator builder
    gives, real motions (own trajectories) among the optimistic ones."""
    import functools

    import planning.task.sas as sas

    tf = _first_call_facts(BoxelDomain.build(env, True), goal, difficulty, seed, family)
    motions = sorted(f for f in tf.init if f[0] == "motion")
    assert len(motions) > 20
    for i, f in enumerate(motions[::3]):  # some real trajectories, as the search draws them
        tf.init.discard(f)
        tf.init.add(("motion", f[1], f[2], f"t{i + 1}"))
    tf.init.add(("motion", motions[0][1], motions[0][1], "t0"))  # a motion to itself, too
    for protect in (True, False):
        fast = boxel_sas_task(tf, protect)
        monkeypatch.setattr(sas, "_add_moves", functools.partial(sas._add_moves, fast=False))
        general = boxel_sas_task(tf, protect)
        monkeypatch.undo()
        assert fast.text == general.text
        assert fast.operators == general.operators > len(motions)


def test_protected_views_refuse_the_only_cell(env, engines):
    ours, theirs = engines
    tf = _unstack_facts()
    # a hidden cube whose pose is unknown, maybe in shadow s, which b hides until it is held
    tf.objects["Obj"].append("h")
    tf.objects["Boxel"].append("s")
    tf.init |= {
        ("is_shadow", "s"),
        ("blocks_view_at", "a", "bf", "s"),
        ("blocks_view_at", "b", "bb", "s"),
    }
    for protect, expected in ((True, FDStatus.UNSOLVABLE), (False, FDStatus.SOLVED)):
        domain = BoxelDomain.build(env, protect)
        assert ours.solve_facts(domain, tf).status is expected
        assert theirs.solve_facts(domain, tf).status is expected


def test_task_size_and_bad_names():
    task = boxel_sas_task(_unstack_facts())
    assert task.text.startswith("begin_version\n3\nend_version")
    assert task.operators == 9 + 3 + 1  # a move per motion, a pick per kin_solution, 1 place
    tf = _unstack_facts()
    tf.objects["Obj"].append("bad name")
    with pytest.raises(PlanningError, match="'bad name'"):
        boxel_sas_task(tf)


def test_timeout_and_bad_search_are_statuses(env):
    domain = BoxelDomain.build(env)
    with FastDownward(env, FDConfig(search="no_such_search()")) as fd:
        res = fd.solve_facts(domain, _unstack_facts())
        assert res.status is FDStatus.ERROR and res.message
    with FastDownward(env) as fd:
        assert fd.solve_facts(domain, _unstack_facts(), timeout_s=0.001).status is FDStatus.TIMEOUT


def test_a_grasp_blocking_neighbour_must_move_first(env, engines):
    """b's every grasp is in a's fingers' way while a stands at ba: a goes first."""
    tf = _unstack_facts()
    tf.init -= {("on", "a", "b"), ("obj_at_boxel", "a", "a"), ("obj_at_boxel_KIF", "a", "a")}
    tf.init |= {
        ("obj_at_boxel", "a", "ba"),
        ("obj_at_boxel_KIF", "a", "ba"),
        ("on_table", "a"),
        ("clear", "b"),
        ("kin_solution", "a", "ba", "g", "qa"),
        ("config_for_boxel", "qa", "ba"),
    }
    domain = BoxelDomain.build(env)
    for fd in engines:
        assert fd.solve_facts(domain, tf).actions == (
            ("move", ("q0", "qb", "bb", "t")),
            ("pick", ("b", "bb", "g", "qb")),
        )
    tf.init.add(("grasp_blocked_by", "b", "bb", "a", "ba"))
    for fd in engines:
        res = fd.solve_facts(domain, tf)
        assert res.status is FDStatus.SOLVED
        assert [(n, args[0]) for n, args in res.actions if n != "move"] == [
            ("pick", "a"),
            ("place", "a"),
            ("pick", "b"),
        ]
        assert _valid(tf, res.actions, True)
