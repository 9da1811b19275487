"""Tests of planning.task.streams: declarations, relevance, and the bound thesis streams."""

from __future__ import annotations

import numpy as np
import pytest

from boxels.partition import build_partition
from planning.belief import Belief
from planning.task.scene import PARK_POS, ConfigValue, PlanningScene
from planning.task.streams import (
    Atom,
    ContextFreeSampler,
    Stream,
    StreamError,
    grasp_clear,
    release_clear,
    thesis_streams,
)
from sim.scenes import generate_scene


def _planning_scene(goal, difficulty, seed, family="thesis", with_target=True):
    """A seeded scene, the belief of its first partition (the target hidden, or left
    out), and the planning scene over it."""
    scene = generate_scene(goal, difficulty, seed, family=family)
    vis = scene.visible_only()
    target = scene.goal["target"]
    hidden = {"hidden": {target: scene.object(target).size}} if with_target else {}
    belief = Belief.from_partition(build_partition(vis, "semantic"), vis, **hidden)
    return scene, belief, PlanningScene(belief)


def _sampler(ps, name, **kwargs):
    return next(s for s in thesis_streams(ps, set(), **kwargs) if s.name == name).sampler


@pytest.fixture(scope="module")
def setup():
    scene, belief, ps = _planning_scene("holding", 3, 0)
    return scene, belief, ps, {s.name: s for s in thesis_streams(ps, set())}


def test_declarations_match_listing_a2(setup):
    *_, streams = setup
    assert list(streams) == ["sample-grasp", "compute-kin", "compute-stack-kin", "plan-motion"]
    kin = streams["compute-kin"]
    assert kin.inputs == (("?o", "Obj"), ("?b", "Boxel"), ("?g", "Grasp"))
    assert kin.domain == (Atom("valid_grasp", ("?o", "?g")),)
    assert kin.certified_facts(("o", "b", "g"), ("q",)) == [
        ("kin_solution", "o", "b", "g", "q"),
        ("config_for_boxel", "q", "b"),
    ]
    assert streams["plan-motion"].certified == (Atom("motion", ("?q1", "?q2", "?t")),)
    assert streams["plan-motion"].context_dependent and not kin.context_dependent


def test_declaration_errors_name_the_bad_parameter():
    with pytest.raises(StreamError, match="non-inputs"):
        Stream("s", (("?a", "Obj"),), (Atom("p", ("?z",)),), (), (), ContextFreeSampler())
    with pytest.raises(StreamError, match="unknown"):
        Stream(
            "s",
            (("?a", "Obj"),),
            (),
            (("?b", "Grasp"),),
            (Atom("p", ("?a", "?c")),),
            ContextFreeSampler(),
        )


def test_certified_facts_ground_inputs_outputs_and_constants(setup):
    streams = thesis_streams(setup[2], set())
    custom = Stream(
        "s",
        (("?a", "Obj"), ("?b", "Boxel")),
        (),
        (("?g", "Grasp"),),
        (Atom("p", ("?b", "table", "?g", "?a")), Atom("flag", ())),
        ContextFreeSampler(),
    )
    for stream in (*streams, custom):
        inputs = tuple(f"in{i}" for i in range(len(stream.inputs)))
        outputs = tuple(f"out{i}" for i in range(len(stream.outputs)))
        binding = {
            p: v for (p, _), v in zip(stream.inputs + stream.outputs, inputs + outputs, strict=True)
        }
        want = [a.ground(binding) for a in stream.certified]
        assert stream.certified_facts(inputs, outputs) == want
    assert custom.certified_facts(("o", "b3"), ("g1",)) == [
        ("p", "b3", "table", "g1", "o"),
        ("flag",),
    ]
    with pytest.raises(StreamError, match="2 inputs and 1 outputs"):
        custom.certified_facts(("o",), ("g1",))


def test_kin_relevance_skips_cells_that_block_unknown_shadows(setup):
    _, belief, ps, streams = setup
    kin = streams["compute-kin"].sampler
    live = set(belief.unknown_shadows)
    for obj, cells in kin.place_boxels.items():
        assert cells, f"{obj} has somewhere to go"
        for o, b, r in belief.partition.blocks_view_at:
            if o == obj and r in live:
                assert b not in cells
        for b in cells:
            assert kin.relevant((obj, b, None))
    occ = next(iter(kin.place_boxels))
    assert kin.relevant((occ, belief.location(occ), None))  # where it is: a pick
    shadow = belief.shadows[0]
    assert not kin.relevant((occ, shadow, None))  # a visible object is never picked from a shadow
    assert kin.relevant((belief.hidden[0], shadow, None))  # the hidden target may be there


def test_motion_relevance_follows_pick_place_structure(setup):
    *_, streams = setup
    rel = streams["plan-motion"].sampler.relevant
    q0 = ConfigValue("initial")
    pick_a, place_a, pick_b = (
        ConfigValue("pick", "a", "b1"),
        ConfigValue("place", "a", "b2"),
        ConfigValue("pick", "b", "b3"),
    )
    assert rel((q0, pick_a)) and not rel((q0, place_a))
    assert rel((pick_a, place_a)) and not rel((pick_a, pick_b))
    assert rel((place_a, pick_b)) and not rel((place_a, pick_a))
    assert not rel((pick_a, q0))


def test_samplers_make_real_grasps_configs_and_paths(setup):
    scene, belief, ps, streams = setup
    occ = next(iter(streams["compute-kin"].sampler.place_boxels))
    (grasp,) = next(streams["sample-grasp"].sampler.samples((occ,)))
    assert grasp.object_name == occ
    here = belief.location(occ)
    (pick,) = next(s for s in streams["compute-kin"].sampler.samples((occ, here, grasp)) if s)
    assert pick.kind == "pick" and pick.q.shape == (7,)
    cell = sorted(streams["compute-kin"].sampler.place_boxels[occ])[0]
    (place,) = next(s for s in streams["compute-kin"].sampler.samples((occ, cell, grasp)) if s)
    assert place.kind == "place"
    box = belief.boxels[cell]
    assert np.all(place.solution.object_pos[:2] >= np.array(box.lo[:2])) and np.all(
        place.solution.object_pos[:2] <= np.array(box.hi[:2])
    )
    state = ps.initial_state()
    q0 = ConfigValue("initial", q=ps.world.home)
    motion = streams["plan-motion"].sampler
    (to_pick,) = motion.sample((q0, pick), state, 0)
    assert np.allclose(to_pick.path[0], ps.world.home) and np.allclose(to_pick.path[-1], pick.q)
    held = state.lifted(occ, grasp)
    (carry,) = motion.sample((pick, place), held, 0)
    assert carry.path.shape[1] == 7


def test_hidden_object_is_parked_until_assumed_in_a_shadow(setup):
    _, belief, ps, _ = setup
    target = belief.hidden[0]
    assert ps.specs[target].pos == PARK_POS
    shadow = belief.boxels[belief.shadows[0]]
    spec = ps.assumed_spec(target, shadow.id)
    assert shadow.lo[0] <= spec.pos[0] <= shadow.hi[0] and spec.pos[2] == pytest.approx(
        shadow.lo[2] + spec.size[2] / 2
    )


def test_grasp_clearance_depends_on_where_neighbours_are(setup):
    _, belief, ps, streams = setup
    occ = next(iter(streams["compute-kin"].sampler.place_boxels))
    grasp = next(streams["sample-grasp"].sampler.samples((occ,)))[0]
    state = ps.initial_state()
    assert grasp_clear(ps, occ, grasp, state)
    (pos, yaw) = state.pose(occ)
    other = next(n for n, _, _ in state.poses if n != occ)
    offset = (
        np.array([np.cos(yaw + grasp.yaw_in_object), np.sin(yaw + grasp.yaw_in_object), 0.0]) * 0.06
    )
    crowded = state.moved(other, tuple(np.asarray(pos) + offset), yaw)
    assert not grasp_clear(ps, occ, grasp, crowded)


def test_release_clearance_keeps_the_opened_fingers_off_neighbours(setup):
    _, belief, ps, streams = setup
    kin = streams["compute-kin"].sampler
    occ = next(iter(kin.place_boxels))
    grasp = next(streams["sample-grasp"].sampler.samples((occ,)))[0]
    cell = sorted(kin.place_boxels[occ])[0]
    (place,) = next(s for s in kin.samples((occ, cell, grasp)) if s)
    sol = place.solution
    held = ps.initial_state().lifted(occ, grasp)
    assert release_clear(ps, sol, held)
    # a neighbour 6 cm along the closing axis stands in an open finger, not in the object
    axis = grasp.closing_yaw(ps.specs[occ].moved(tuple(sol.object_pos), sol.object_yaw))
    other = next(n for n, _, _ in held.poses if n != occ)
    beside = np.asarray(sol.object_pos) + 0.06 * np.array([np.cos(axis), np.sin(axis), 0.0])
    beside[2] = ps.specs[other].size[2] / 2.0
    crowded = held.moved(other, tuple(beside), 0.0)
    assert not release_clear(ps, sol, crowded)
    motion = streams["plan-motion"].sampler
    pick = next(s for s in kin.samples((occ, belief.location(occ), grasp)) if s)[0]
    assert motion.sample((pick, place), crowded, 0) is None


def test_grasp_blocking_facts_name_a_neighbour_in_every_grasps_way(setup):
    from planning.task.streams import grasp_blocking_facts

    _, belief, ps, _ = setup
    state = ps.initial_state()
    assert grasp_blocking_facts(ps, state) == set()  # this scene's cubes stand apart
    known = [n for n, _, _ in state.poses if belief.objects[n].movable]
    o, x = known[0], known[1]
    pos = np.asarray(state.pose(o)[0]) + np.array([0.01, 0.01, 0.0])
    crowded = state.moved(x, tuple(pos), 0.0)  # x overlaps o: no finger clears it
    facts = grasp_blocking_facts(ps, crowded)
    assert ("grasp_blocked_by", o, belief.location(o), x, belief.location(x)) in facts


def test_a_planning_scene_reuses_a_world_with_the_same_boxes(setup):
    import copy

    _, belief, ps, _ = setup
    name = next(iter(ps.specs))
    ps.world.set_object_pose(name, (0.6, 0.3, 0.2), 1.0)  # left moved by an earlier search
    ps.world.exclude([name])
    again = PlanningScene(belief, world=ps.world)
    assert again.world is ps.world and again.world.excluded == frozenset()
    assert np.allclose(again.world.objects[name].pos, ps.specs[name].pos)
    q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    assert again.world.check(q) == PlanningScene(belief).world.check(q)
    grown = copy.copy(belief)
    grown.objects = dict(belief.objects)
    grown.add_object("extra", (0.05, 0.05, 0.05), pos=(0.5, 0.3, 0.025))
    assert PlanningScene(grown, world=ps.world).world is not ps.world  # a new box: rebuilt


def test_a_target_under_a_board_is_offered_reachable_side_grasps_only():
    import dataclasses

    from boxels.scene import ObjectSpec
    from planning.task.streams import grasp_blocking_facts

    target = ObjectSpec("target", (0.09, 0.05, 0.08), (0.52, 0.08, 0.04), 0.1, role="target")
    board = ObjectSpec(
        "board", (0.16, 0.30, 0.02), (0.55, 0.08, 0.16), 0.0, movable=False, role="occluder"
    )
    scene = dataclasses.replace(
        generate_scene("holding", 1, 0).with_objects([target, board]),
        goal={"kind": "holding", "target": "target"},
    )
    belief = Belief.from_partition(build_partition(scene, "semantic"), scene, hidden={})
    ps = PlanningScene(belief)
    sampler = thesis_streams(ps, set())[0].sampler
    offered = [s[0] for s in sampler.samples(("target",)) if s is not None]
    kinds = [g.kind for g in offered]
    n_side = kinds.count("side")
    # reachable side grasps first; then the top grasps the board blocks (a neighbour might move)
    assert n_side >= 1 and kinds == ["side"] * n_side + ["top"] * (len(kinds) - n_side)
    assert not any(grasp_clear(ps, "target", g, ps.initial_state()) for g in offered[n_side:])
    first = offered[0]
    assert first.approach == pytest.approx((1.0, 0.0, 0.0)), "horizontal: the box is 8 cm tall"
    assert grasp_clear(ps, "target", first, ps.initial_state())
    assert grasp_blocking_facts(ps, ps.initial_state()) == set()  # the board is not movable


def _shelf_scene_planning(scene, roles=("occluder", "hidden", "target")):
    from planning.agent.model import WorldModel

    model = WorldModel(scene)
    model.update([o for o in scene.objects if o.role in roles])
    model.refresh()
    ps = PlanningScene(model.belief)
    return ps, {s.name: s for s in thesis_streams(ps, set())}


def test_compute_kin_keeps_link7_off_a_shelf_wall():
    """A top pick of a cube 3 cm from the back wall: the fingers meet the wall on the way down
    (the approach pose above is clear), so compute-kin yields nothing, and sample-grasp
    (which knows walls never move) offers a side grasp first; at the generator's 7.5-8.5 cm
    the top grasp comes first and compute-kin yields configurations."""
    from planning.motion.grasps import sample_grasps

    scene = generate_scene("holding", 4, 0, family="shelf")
    cube = scene.object("hid3")  # on the upper level, open above
    assert cube.pos[2] > 0.28
    yields, first = [], []
    for gap in (0.03, 0.70 - cube.pos[0]):
        moved = cube.moved((0.70 - gap, cube.pos[1], cube.pos[2]))
        ps, streams = _shelf_scene_planning(
            scene.with_objects([moved if o.name == "hid3" else o for o in scene.objects])
        )
        first.append(next(g for (g,) in streams["sample-grasp"].sampler.samples(("hid3",))).kind)
        top = next(g for g in sample_grasps(ps.specs["hid3"]) if g.kind == "top")
        kin = streams["compute-kin"].sampler
        out = list(kin.samples(("hid3", ps.belief.location("hid3"), top)))
        yields.append(sum(v is not None for v in out))
    assert yields[0] == 0 and yields[1] > 0
    assert first == ["side", "top"]


def test_a_hidden_object_gets_a_side_grasp_second():
    """Where it hides is unknown: under a shelf board only a side grasp takes it."""
    scene = generate_scene("holding", 4, 2, family="shelf")
    target = scene.goal["target"]
    ps, streams = _shelf_scene_planning(scene, roles=("occluder",))
    assert not ps.belief.objects[target].pose_known
    grasps = [g for (g,) in streams["sample-grasp"].sampler.samples((target,))]
    assert [g.kind for g in grasps[:3]] == ["top", "side", "top"]
    assert [g.rank for g in grasps] == list(range(len(grasps)))


def test_kin_relevance_skips_place_cells_out_of_top_down_reach():
    """A free cell whose every spot compute-kin tries lies past the arm's reach is no
    place for a top grasp; the solver agrees, and cells in reach stay offered."""
    from planning.motion.grasps import sample_grasps
    from planning.motion.kinematics import compute_kin

    _, belief, ps = _planning_scene("holding", 12, 0, family="clutter")
    kin = _sampler(ps, "compute-kin")
    judged = {"in": 0, "out": 0}
    for obj, cells in sorted(kin.place_boxels.items()):
        top = next((g for g in sample_grasps(ps.specs[obj]) if g.is_top), None)
        if top is None:
            continue  # too wide for a top grasp
        for b in sorted(cells):
            out = not kin.relevant((obj, b, top))
            judged["out" if out else "in"] += 1
            assert kin.relevant((obj, b, None))  # a placeholder grasp is not judged
            if out:
                r = belief.boxels[b]
                assert not list(compute_kin(ps.ik, ps.specs[obj], top, (r.lo, r.hi)))
                assert not list(kin.samples((obj, b, top)))
    # at 12 occluders the cells that keep the unknown shadows in view lie mostly at the
    # table's edge, out of reach (5 of 8; 5 of 5 before free columns let tall objects
    # into low cells); with the protection off most cells are in reach
    assert judged == {"in": 3, "out": 5}
    free = _sampler(ps, "compute-kin", protect_unknown_views=False)
    top = next(g for g in sample_grasps(ps.specs["occ0"]) if g.is_top)
    verdicts = [free.relevant(("occ0", b, top)) for b in sorted(free.place_boxels["occ0"])]
    assert sum(verdicts) > 2 * verdicts.count(False) > 0, verdicts


def test_every_thesis_place_cell_is_in_reach(setup):
    from planning.motion.grasps import sample_grasps

    _, _, ps, streams = setup
    kin = streams["compute-kin"].sampler
    for obj, cells in kin.place_boxels.items():
        top = next(g for g in sample_grasps(ps.specs[obj]) if g.is_top)
        assert all(kin.relevant((obj, b, top)) for b in cells)


def test_grasp_relevance_skips_objects_no_grasp_can_take():
    """Clutter has occluders too wide for the fingers from above whose side grasps are out
    of the arm's reach: sample-grasp is not offered for them, and would yield nothing."""
    scene, belief, ps = _planning_scene("find-and-tray-stack", 8, 1, family="clutter")
    target = scene.goal["target"]
    grasps = _sampler(ps, "sample-grasp")
    left_out = sorted(o for o in belief.objects if not grasps.relevant((o,)))
    assert left_out == ["occ5", "occ6", "tray"]
    for name in belief.objects:
        if name == "tray":
            continue
        offered = [g for (g,) in grasps.samples((name,))]
        assert bool(offered) == grasps.relevant((name,)), name
    assert grasps.relevant((target,))  # a hidden object is sought: always offered


def test_kin_configurations_of_known_objects_follow_their_straight_descent():
    """A top grasp's pick or place configuration is offered only when the straight descent
    the execution follows solves from it (a place that could not follow it stopped mid-air
    with the object in the hand, and no cell fitted it there)."""
    from planning.motion.grasps import sample_grasps
    from planning.motion.kinematics import descent

    _, belief, ps = _planning_scene("holding", 8, 5, family="clutter", with_target=False)
    kin = _sampler(ps, "compute-kin")
    offered = refused = 0
    for obj in ("occ1", "dis2"):
        top = next(g for g in sample_grasps(ps.specs[obj]) if g.is_top)
        cells = [belief.location(obj), *sorted(kin.place_boxels[obj])[:6]]
        for cell in cells:
            for sample in kin.samples((obj, cell, top)):
                if sample is None:
                    refused += 1
                    continue
                offered += 1
                assert descent(ps.ik, sample[0].solution).ok
    assert offered > 0 and refused > 0, (offered, refused)


def test_a_hidden_objects_pick_configurations_clear_the_shelfs_walls_and_boards():
    """A hidden object's pick is a placeholder, but a configuration that meets a wall or a
    board can never be moved to (plan-motion refused it in every state, one Fast Downward
    call each: shelf holding d4 s2 ran out of its 120 s budget that way)."""
    from planning.task.streams import _clear_of_fixed, _fixed_objects

    scene = generate_scene("holding", 4, 2, family="shelf")
    target = scene.goal["target"]
    ps, streams = _shelf_scene_planning(scene, roles=("occluder",))
    grasps = [g for (g,) in streams["sample-grasp"].sampler.samples((target,))][:2]
    kin = streams["compute-kin"].sampler
    fixed = set(_fixed_objects(ps))
    movable = sorted(n for n in ps.world.objects if n not in fixed)
    shadows = sorted(ps.pickable[target])
    yielded = refused = 0
    for r in shadows[::3]:
        for g in grasps:
            for out in kin.samples((target, r, g)):
                if out is None:
                    refused += 1
                    continue
                yielded += 1
                (cfg,) = out
                assert _clear_of_fixed(ps, cfg.solution)
                with ps.world.context(exclude=movable):
                    assert ps.world.check(cfg.q), (r, g.kind)
    assert yielded > 0 and refused > 0


def test_ungraspable_objects_are_remembered_per_pose_and_answer_the_same():
    from planning.task import streams as st

    _, belief, ps = _planning_scene("holding", 12, 0, family="clutter")
    st._USABLE_GRASP.clear()
    first = st.ungraspable(ps)
    entries = len(st._USABLE_GRASP)
    assert first and entries >= len(first)  # the clutter scene has wide occluders
    assert st.ungraspable(PlanningScene(belief, world=ps.world)) == first
    assert len(st._USABLE_GRASP) == entries  # asked again: answered from memory
    st._USABLE_GRASP.clear()
    assert st.ungraspable(ps) == first  # and memory changes no answer
    # an object moved is asked about anew: the pose is part of the key
    name = sorted(first)[0]
    spec = ps.specs[name]
    moved = spec.moved((spec.pos[0] - 0.01, spec.pos[1], spec.pos[2]))
    before = len(st._USABLE_GRASP)
    st._has_usable_grasp(ps, moved, [])
    assert len(st._USABLE_GRASP) == before + 1
    # a settled pose's physics jitter between planner calls (1e-9-1e-7 m) is the same key
    jittered = spec.moved((spec.pos[0] + 3e-8, spec.pos[1] - 2e-8, spec.pos[2]), spec.yaw + 1e-8)
    assert st._has_usable_grasp(ps, jittered, []) is (name not in first)
    assert len(st._USABLE_GRASP) == before + 1
