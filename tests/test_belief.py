"""Tests of planning.belief: Know-If values, observations, re-partition, JSON."""

from __future__ import annotations

import json

import pytest

from boxels.partition import build_partition
from planning.belief import OBSERVED_SLACK, Belief, BeliefError, KnowIf, box_covered
from sim.scenes import generate_scene


@pytest.fixture(scope="module")
def scene():
    return generate_scene("holding", 3, 0)


@pytest.fixture()
def belief(scene):
    vis = scene.visible_only()
    part = build_partition(vis, "semantic")
    target = scene.goal["target"]
    return Belief.from_partition(part, vis, hidden={target: scene.object(target).size})


def test_detected_objects_known_at_their_object_boxel(belief, scene):
    for ob in scene.visible_only().objects:
        where = belief.location(ob.name)
        assert belief.boxels[where].object == ob.name
        assert belief.kif(ob.name, where) is KnowIf.KNOWN_AT
        other = next(b for b in belief.boxels if b != where)
        assert belief.kif(ob.name, other) is KnowIf.KNOWN_NOT_AT


def test_hidden_target_unknown_exactly_at_unobserved_shadows(belief, scene):
    target = scene.goal["target"]
    assert belief.hidden == [target]
    for b in belief.boxels.values():
        expected = KnowIf.UNKNOWN if b.kind == "shadow" else KnowIf.KNOWN_NOT_AT
        assert belief.kif(target, b.id) is expected
    assert belief.unknown_shadows == belief.shadows


def test_observing_an_empty_region_makes_it_known_not_at(belief, scene):
    target = scene.goal["target"]
    region = belief.shadows[0]
    belief.observe_region(region)
    assert belief.kif(target, region) is KnowIf.KNOWN_NOT_AT
    assert region not in belief.unknown_shadows
    assert len(belief.unknown_shadows) == len(belief.shadows) - 1


def test_finding_the_target_gives_it_a_pose(belief, scene):
    target = scene.goal["target"]
    truth = scene.object(target)
    belief.observe_region(belief.shadows[0], {target: (truth.pos, truth.yaw)})
    assert belief.hidden == []
    assert belief.unknown_shadows == []
    assert belief.object(target).pos == pytest.approx(truth.pos)


def test_pick_and_place_update_holding_and_stacking(belief):
    name = belief.boxels[next(iter(belief.boxels))].object
    belief.picked(name)
    assert belief.held == name and belief.location(name) is None
    with pytest.raises(BeliefError, match="already holding"):
        belief.picked(name)
    other = next(n for n in belief.objects if n != name and belief.objects[n].pose_known)
    belief.placed(name, (0.5, 0.0, 0.2), 0.0, support=other)
    assert belief.on == {name: other}
    assert belief.location(name) == name  # a stacked object's boxel is itself
    assert not belief.clear(other)


def test_json_round_trip(belief, scene):
    belief.observe_region(belief.shadows[1])
    text = json.dumps(belief.to_dict())
    back = Belief.from_dict(json.loads(text))
    assert back.observed == belief.observed
    assert back.hidden == belief.hidden
    for n in belief.objects:
        for b in list(belief.boxels)[:10]:
            assert back.kif(n, b) is belief.kif(n, b)


def test_rebind_keeps_observed_regions_only_when_fully_covered(belief, scene):
    vis = scene.visible_only()
    for s in belief.shadows:
        belief.observe_region(s)
    belief.rebind(build_partition(vis, "semantic"))  # same detections: same shadows
    assert belief.unknown_shadows == []
    moved = vis.with_objects(
        [
            o.moved((o.pos[0] - 0.08, o.pos[1], o.pos[2])) if i == 0 else o
            for i, o in enumerate(vis.objects)
        ]
    )
    belief.rebind(build_partition(moved, "semantic"))
    assert belief.unknown_shadows, "a shadow cast from a new pose was never observed"


def test_box_covered_is_exact():
    box = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    halves = [((0.0, 0.0, 0.0), (0.5, 1.0, 1.0)), ((0.5, 0.0, 0.0), (1.0, 1.0, 1.0))]
    assert box_covered(box, halves)
    assert not box_covered(box, halves[:1])
    assert not box_covered(box, [((0.0, 0.0, 0.0), (1.0, 1.0, 0.999))])


def test_box_covered_with_slack_ignores_a_thin_shell_only():
    # the same shadow re-partitioned after a sub-millimetre move: a 40 um sliver is left
    shadow = ((0.553, -0.1585, 0.0), (0.6874, -0.1274, 0.0837))
    seen = ((0.553, -0.15846, 0.0), (0.6874, -0.1274, 0.0837))
    assert not box_covered(shadow, [seen])
    assert box_covered(shadow, [seen], OBSERVED_SLACK)
    # a gap a sought object (4 cm and up) could use is never ignored
    half = ((0.553, -0.1585, 0.0), (0.62, -0.1274, 0.0837))
    assert not box_covered(shadow, [half], OBSERVED_SLACK)
    gap = [((0.553, -0.1585, 0.0), (0.60, -0.1274, 0.0837))]
    gap += [((0.605, -0.1585, 0.0), (0.6874, -0.1274, 0.0837))]  # 5 mm slot in the middle
    assert not box_covered(shadow, gap, OBSERVED_SLACK)
    # a shadow thinner than twice the slack cannot hold a sought object
    assert box_covered(((0.0, 0.0, 0.0), (0.1, 0.003, 0.1)), [], OBSERVED_SLACK)


def test_bad_queries_name_what_is_allowed(belief):
    with pytest.raises(BeliefError, match="unknown object 'nope'; known"):
        belief.kif("nope", belief.shadows[0])
    free = next(b.id for b in belief.boxels.values() if b.kind == "free_space")
    with pytest.raises(BeliefError, match="is not a shadow boxel"):
        belief.observe_region(free)
    with pytest.raises(BeliefError, match="also detected"):
        Belief.from_partition(belief.partition.to_dict(), [], hidden={}).__class__.from_partition(
            belief.partition, [_spec("a")], hidden={"a": (0.05, 0.05, 0.05)}
        )


def _spec(name):
    from boxels.scene import ObjectSpec

    return ObjectSpec(name, (0.05, 0.05, 0.05), (0.5, 0.0, 0.025))


def test_a_known_object_fits_a_cell_the_way_round_place_sets_it_down(belief):
    import math

    cell = max(
        (b for b in belief.partition.boxels if b.kind == "free_space"),
        key=lambda b: abs(b.box.size[0] - b.box.size[1]),
    )
    bx, by, bz = cell.box.size
    assert bx != pytest.approx(by)  # a cell longer one way than the other
    size = (bx, by, min(bz, 0.04))
    belief.add_object("probe", size, pos=(0.5, 0.0, 0.02), yaw=0.3)
    assert belief.fits("probe", cell.id)  # set down at yaw 0: exactly the cell
    belief.object_found("probe", (0.5, 0.0, 0.02), yaw=1.0)
    assert not belief.fits("probe", cell.id)  # set down at 90 degrees: too long
    belief.object_found("probe", (0.5, 0.0, 0.02), yaw=-math.pi)
    assert belief.fits("probe", cell.id)  # a half turn: the same footprint
    belief.add_object("lost", (by, bx, size[2]))  # pose (and so yaw) unknown: either way round
    assert belief.fits("lost", cell.id)


def test_tall_objects_fit_the_free_column_on_a_low_cell():
    """Free space is cut into layers; an object taller than a table cell fits it when the
    free cells stacked on the cell cover its footprint up to the object's height."""
    from sim.scenes import generate_scene

    scene = generate_scene("holding", 8, 2, family="clutter")
    vis = scene.visible_only()
    belief = Belief.from_partition(build_partition(vis), vis)
    tall = belief.objects["occ1"]  # 13.6 cm tall
    free = {b.id: b for b in belief.partition.boxels if b.kind == "free_space"}
    table = [b for b in free.values() if b.id in belief.surface_ids()]
    fitting = [b for b in table if belief.fits("occ1", b.id)]
    low = [b for b in fitting if b.box.size[2] < tall.size[2]]
    assert len(low) >= 3 and len(low) > len(fitting) - len(low)  # most need their column
    for b in fitting:
        assert belief.free_column_height(b.id) >= tall.size[2]
        top, lo, hi = b.box.hi[2], b.box.lo, b.box.hi
        while top < b.box.lo[2] + tall.size[2]:  # a free cell on top covers the footprint
            above = [
                c
                for c in free.values()
                if abs(c.box.lo[2] - top) < 1e-9
                and all(c.box.lo[i] <= lo[i] + 1e-9 and c.box.hi[i] >= hi[i] - 1e-9 for i in (0, 1))
            ]
            assert above, b.id
            top = above[0].box.hi[2]
    shadow = next(b for b in belief.partition.boxels if b.kind == "shadow")
    assert belief.free_column_height(shadow.id) == shadow.box.size[2]
