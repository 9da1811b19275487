import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from partition_checks import check_conservative, check_true_partition

from boxels.examples import thesis_like_scene
from boxels.freespace import (
    AXIS_ORDERS,
    REMAINDER_ORDERS,
    exact_remainder,
    leaf_remainder,
    octree_free_cells,
    octree_leaf_cells_estimate,
    uniform_cell_count,
)
from boxels.geometry import AABB, GeometryError, arrays_to_boxes, boxes_to_arrays, overlap_matrix
from boxels.partition import (
    AUTO_MARGIN,
    BoxelKind,
    Partition,
    PartitionError,
    PartitionSettings,
    auto_leaf,
    build_partition,
)
from boxels.scene import CameraSpec, ObjectSpec, SceneError, SceneSpec, Workspace

WS = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
FRONT = CameraSpec("front", (1.35, 0.0, 0.60), (0.5, 0.0, 0.0), fovy=50)


def _scene(objects, cameras=(FRONT,)):
    return SceneSpec(workspace=WS, table_height=0.0, cameras=tuple(cameras), objects=tuple(objects))


@st.composite
def scenes(draw):
    n = draw(st.integers(0, 3))
    objs = []
    for i in range(n):
        s = draw(st.tuples(st.floats(0.03, 0.1), st.floats(0.03, 0.1), st.floats(0.03, 0.12)))
        x, y = draw(st.floats(0.35, 0.7)), draw(st.floats(-0.25, 0.25))
        z = s[2] / 2 + draw(st.sampled_from([0.0, 0.0, 0.0, 0.04]))
        objs.append(
            ObjectSpec(
                f"o{i}",
                s,
                (x, y, z),
                yaw=draw(st.floats(-math.pi, math.pi)),
                movable=draw(st.booleans()),
            )
        )
    cams = [FRONT]
    if draw(st.booleans()):
        pos = draw(st.tuples(st.floats(0.9, 1.6), st.floats(-0.8, 0.8), st.floats(0.1, 1.0)))
        cams.append(CameraSpec("side", pos, (0.5, 0.0, 0.0)))
    try:
        return _scene(objs, cams)
    except SceneError:  # e.g. a camera inside an object
        return _scene(objs[:0], cams)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes(), st.sampled_from(["semantic", "uniform", "maximal", "largest"]))
def test_random_scenes_partition_properties(scene, strategy):
    free_merge = "maximal" if strategy == "maximal" else "faces"
    leaf_rule = "largest" if strategy == "largest" else "smallest"
    strategy = "semantic" if strategy in ("maximal", "largest") else strategy
    p = build_partition(scene, strategy, free_merge=free_merge, leaf_rule=leaf_rule)
    check_true_partition(p, scene)
    check_conservative(p, scene)
    # tight object boxels: the AABB of each (rotated) object whose AABB overlaps no other's
    aabbs = {o.name: AABB.from_object(o) for o in scene.objects}
    for o in scene.objects:
        if not any(aabbs[o.name].overlaps(b) for n, b in aabbs.items() if n != o.name):
            assert p.object_boxel(o.name).box == aabbs[o.name]
    # ids and determinism
    assert [b.id for b in p.boxels] == [f"b{i}" for i in range(len(p.boxels))]
    again = build_partition(scene, strategy, free_merge=free_merge, leaf_rule=leaf_rule)
    assert again.to_dict() == p.to_dict()
    free = p.free_cells
    if strategy == "semantic":  # merged to a fixed point
        for i, a in enumerate(free):
            assert all(a.box.shared_face_axis(b.box) is None for b in free[i + 1 :])
    else:
        assert all(np.all(b.box.size <= p.leaf + 1e-12) for b in free)


def test_thesis_scene_counts_and_conservative():
    scene = thesis_like_scene(4, 3)
    detected = scene.visible_only()
    sem = build_partition(detected)
    uni = build_partition(detected, "uniform")
    check_true_partition(sem, detected)
    check_true_partition(uni, detected)
    check_conservative(sem, detected)
    assert sem.counts["object"] == 4
    assert sem.counts["free_space"] * 4 <= uni.counts["free_space"]  # the bench reports the ratio
    # every hidden cube lies inside the shadow/object boxels
    occ = [b.box for b in sem.boxels if b.kind is not BoxelKind.FREE_SPACE]
    for o in scene.objects:
        if o.hidden:
            corners = o.corners()
            assert all(any(b.contains_point(c, 1e-9) for b in occ) for c in corners)


def test_auto_leaf_and_floor():
    a = ObjectSpec("a", (0.06, 0.08, 0.05), (0.5, 0.0, 0.025))
    b = ObjectSpec("b", (0.07, 0.07, 0.07), (0.4, 0.2, 0.035), yaw=math.pi / 4)
    scene = _scene([a, b])
    assert auto_leaf(scene) == pytest.approx(0.07 * math.sqrt(2) + AUTO_MARGIN)  # the AABB's side
    assert auto_leaf(_scene([])) == 0.10
    assert PartitionSettings(leaf=0.01).effective_leaf(scene) == 0.01
    assert PartitionSettings(leaf=0.01, min_boxel_size=0.05).effective_leaf(scene) == 0.05
    assert PartitionSettings(leaf="auto", min_boxel_size=0.5).effective_leaf(scene) == 0.5
    assert build_partition(scene, leaf=0.05).leaf == 0.05


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"strategy": "voxel"}, "strategy"),
        ({"leaf": -0.1}, "leaf"),
        ({"leaf": float("nan")}, "leaf"),
        ({"leaf": 1e-6}, "leaf"),
        ({"leaf": "fine"}, "leaf"),
        ({"min_boxel_size": 0.0}, "min_boxel_size"),
        ({"free_merge": "glue"}, "free_merge"),
        ({"leaf_rule": "median"}, "leaf_rule"),
        ({"n_slabs": 0}, "n_slabs"),
        ({"waste": -1.0}, "waste"),
    ],
)
def test_bad_requests_raise_typed_errors(kwargs, field):
    with pytest.raises(PartitionError) as exc:
        build_partition(_scene([]), **kwargs)
    assert exc.value.field == field
    assert field in str(exc.value)


def test_empty_scene_is_one_free_cell():
    p = build_partition(_scene([]))
    assert p.counts == {"object": 0, "shadow": 0, "free_space": 1}
    assert p.boxels[0].box == AABB(WS.lo, WS.hi)
    assert p.blocks_view_at == ()


def test_json_contract_round_trip():
    scene = thesis_like_scene(2, 0).visible_only()
    p = build_partition(scene)
    d = json.loads(p.to_json())
    assert {"leaf", "strategy", "boxels", "blocks_view_at", "counts"} <= set(d)
    assert set(d["boxels"][0]) == {"id", "kind", "lo", "hi", "object", "occluders", "out_of_view"}
    assert d["counts"] == p.counts
    shadow = next(b for b in d["boxels"] if b["kind"] == "shadow" and b["occluders"])
    assert shadow["object"] is None
    again = Partition.from_dict(d)
    assert again == p
    assert again.to_dict() == p.to_dict()
    with pytest.raises(PartitionError, match=r"boxels\[0\].kind: unknown kind 'rock'"):
        Partition.from_dict({**d, "boxels": [{**d["boxels"][0], "kind": "rock"}]})
    with pytest.raises(PartitionError, match="strategy: missing required key"):
        Partition.from_dict({"leaf": 0.1, "boxels": []})


def test_repartition_after_a_move():
    scene = thesis_like_scene(2, 1).visible_only()
    moved = scene.with_objects(
        [scene.objects[0].moved((0.36, 0.27, scene.objects[0].pos[2]))] + list(scene.objects[1:])
    )
    p = build_partition(moved)
    check_true_partition(p, moved)
    check_conservative(p, moved)
    assert p.object_boxel(scene.objects[0].name).box.lo[0] < 0.36


def test_overlapping_object_aabbs_still_partition():
    # two cubes at 45 deg, 9.9 cm apart along their own x axis: the boxes are
    # 1.9 cm apart, their axis-aligned bounding boxes overlap
    a = ObjectSpec("a", (0.08, 0.08, 0.08), (0.5, 0.0, 0.04), yaw=math.pi / 4)
    b = ObjectSpec("b", (0.08, 0.08, 0.08), (0.57, 0.07, 0.04), yaw=math.pi / 4)
    assert AABB.from_object(a).overlaps(AABB.from_object(b))
    scene = _scene([a, b])
    p = build_partition(scene)
    check_true_partition(p, scene)
    check_conservative(p, scene)
    assert p.object_boxel("a").box == AABB.from_object(a)
    b_boxes = [x.box for x in p.objects if x.object == "b"]
    assert all(AABB.from_object(b).contains(x) for x in b_boxes)
    assert not any(x.overlaps(AABB.from_object(a)) for x in b_boxes)
    assert sum(x.volume for x in b_boxes) < AABB.from_object(b).volume


def test_locate_and_lookup():
    p = build_partition(thesis_like_scene(2, 0).visible_only())
    b = p.boxels[0]
    assert p.locate(b.box.center) == b
    assert p.boxel(b.id) == b
    with pytest.raises(KeyError, match="no boxel 'b999'"):
        p.boxel("b999")
    with pytest.raises(KeyError, match="outside the workspace"):
        p.locate((5.0, 0.0, 0.0))


def test_one_millimetre_leaf_finishes():
    scene = thesis_like_scene(2, 0).visible_only()
    p = build_partition(scene, leaf=0.001)
    check_true_partition(p, scene)
    assert p.leaf == 0.001
    assert p.stats["octree"]["raw_cells"] > 1000


def test_leaf_rule_smallest_stops_at_the_thin_side():
    # a flat 1 x 1 x 0.1 m workspace, one box inside, leaf 0.2 m: the root's
    # smallest side (0.1) is already <= the leaf, so "smallest" keeps the root
    # as a leaf cell (its exact remainder: at most 6 boxes); "largest" halves
    # the 0.1 m side until x and y reach 0.2 m (8 raw levels deep: 3 levels)
    ws = AABB((0.0, 0.0, 0.0), (1.0, 1.0, 0.1))
    hole = AABB((0.4, 0.45, 0.0), (0.5, 0.55, 0.05))
    free_volume = ws.volume - hole.volume
    lo, hi, st_small = octree_free_cells(ws, [hole], 0.2, merge=False, leaf_rule="smallest")
    assert st_small.levels == 1 and st_small.raw_cells <= 6
    assert np.prod(hi - lo, axis=1).sum() == pytest.approx(free_volume)
    lo, hi, st_large = octree_free_cells(ws, [hole], 0.2, merge=False, leaf_rule="largest")
    assert st_large.levels >= 3 and st_large.raw_cells > st_small.raw_cells
    assert np.prod(hi - lo, axis=1).sum() == pytest.approx(free_volume)
    assert np.min(hi - lo) < 0.2 / 8  # the thin side was halved below an eighth of the leaf
    with pytest.raises(GeometryError, match="leaf rule"):
        octree_free_cells(ws, [hole], 0.2, leaf_rule="median")


def test_leaf_still_matters_below_auto():
    # the sweep's premise: a 1 cm floor refines free space that auto leaves whole
    scene = thesis_like_scene(3, 2).visible_only()
    auto = build_partition(scene)
    fine = build_partition(scene, leaf=0.01)
    check_true_partition(fine, scene)
    assert auto.stats["octree"]["leaf_rule"] == "smallest"
    assert fine.counts["free_space"] > 1.5 * auto.counts["free_space"]
    assert fine.counts["shadow"] == auto.counts["shadow"]


def test_maximal_recover_is_fewer_and_leaf_independent():
    scene = thesis_like_scene(4, 1).visible_only()
    faces = build_partition(scene)
    maximal = build_partition(scene, free_merge="maximal")
    check_true_partition(maximal, scene)
    assert maximal.counts["free_space"] < faces.counts["free_space"]
    assert maximal.counts["shadow"] == faces.counts["shadow"]
    fine = build_partition(scene, leaf=0.02, free_merge="maximal")
    assert fine.counts == maximal.counts


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 0.9), st.floats(0.0, 0.9), st.floats(0.0, 0.9), st.floats(0.05, 0.6)
        ),
        min_size=1,
        max_size=4,
    ),
    st.sampled_from(AXIS_ORDERS),
)
def test_leaf_remainder_in_any_order_is_the_exact_remainder(holes, order):
    cells = [k for o in AABB((0, 0, 0), (1, 1, 1)).octants() for k in o.octants()]
    lo, hi = boxes_to_arrays(cells)
    boxes = [
        AABB((x, y, z), (min(1.0, x + s), min(1.0, y + s), min(1.0, z + s))) for x, y, z, s in holes
    ]
    olo, ohi = boxes_to_arrays(boxes)
    rlo, rhi = leaf_remainder(lo, hi, olo, ohi, order)
    elo, ehi = exact_remainder(lo, hi, olo, ohi)
    assert np.prod(rhi - rlo, axis=1).sum() == pytest.approx(np.prod(ehi - elo, axis=1).sum())
    pieces = arrays_to_boxes(rlo, rhi)
    assert not np.any(np.triu(overlap_matrix(rlo, rhi, rlo, rhi), 1))  # disjoint interiors
    assert not np.any(overlap_matrix(rlo, rhi, olo, ohi))  # outside every box
    assert all(any(c.contains(p) for c in cells) for p in pieces)  # inside the cells


def test_remainder_order_search_is_never_worse_and_deterministic(monkeypatch):
    import boxels.freespace as freespace

    for seed in range(3):
        scene = thesis_like_scene(4, seed).visible_only()
        best = build_partition(scene)
        check_true_partition(best, scene)
        assert build_partition(scene).to_dict() == best.to_dict()
        monkeypatch.setattr(freespace, "REMAINDER_ORDERS", REMAINDER_ORDERS[:1])
        xyz_only = build_partition(scene)
        monkeypatch.undo()
        check_true_partition(xyz_only, scene)
        assert best.counts["free_space"] <= xyz_only.counts["free_space"]
        assert best.counts["shadow"] == xyz_only.counts["shadow"]


def _remainders_every_box(lo, hi, pc, pb, occ_lo, occ_hi, axis_orders):
    """The leaves' remainders as they were built before the rounds: every box cuts every leaf cell."""
    hit = np.unique(pb)
    return [leaf_remainder(lo, hi, occ_lo[hit], occ_hi[hit], order) for order in axis_orders]


def _hidden_voxel_boxes(seed: int, n: int = 60) -> list[tuple[AABB, frozenset[str]]]:
    """Disjoint 2 cm voxel boxes, like the depth pipeline's hidden set (many per leaf cell)."""
    rng = np.random.default_rng(seed)
    ijk = {tuple(int(v) for v in rng.integers((0, 0, 0), (27, 35, 12))) for _ in range(n)}
    lo, top = np.asarray(WS.lo), np.asarray(WS.hi)
    return [
        (
            AABB(
                tuple(lo + 0.02 * np.array(c)),
                tuple(np.minimum(lo + 0.02 * (np.array(c) + 1), top)),
            ),
            frozenset(),
        )
        for c in sorted(ijk)
    ]


@pytest.mark.parametrize(
    "n_occ, seed, leaf, voxels",
    [(4, 0, None, 0), (3, 1, 0.02, 0), (2, 2, 0.01, 0), (4, 3, None, 80), (2, 4, 0.03, 150)],
)
def test_paired_remainder_gives_the_same_partition(monkeypatch, n_occ, seed, leaf, voxels):
    import boxels.freespace as freespace

    scene = thesis_like_scene(n_occ, seed).visible_only()
    hidden = _hidden_voxel_boxes(seed, voxels) if voxels else None
    rounds = build_partition(scene, leaf=leaf, hidden=hidden)
    monkeypatch.setattr(freespace, "_paired_remainders", _remainders_every_box)
    plain = build_partition(scene, leaf=leaf, hidden=hidden)
    assert json.dumps(rounds.to_dict()) == json.dumps(plain.to_dict())
    check_true_partition(rounds, scene)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_cut_by_pairs_gives_the_pieces_of_the_exact_remainder(seed):
    from boxels.freespace import _paired_remainders

    rng = np.random.default_rng(seed)
    cells = [k for o in AABB((0, 0, 0), (1, 1, 1)).octants() for k in o.octants()]
    lo, hi = boxes_to_arrays(cells)
    olo = rng.integers(0, 8, (12, 3)) / 8.0
    ohi = olo + rng.integers(1, 3, (12, 3)) / 8.0
    keep = ~np.triu(overlap_matrix(olo, ohi, olo, ohi), 1).any(
        axis=0
    )  # disjoint, as in a partition
    olo, ohi = olo[keep], ohi[keep]
    pc, pb = np.nonzero(overlap_matrix(lo, hi, olo, ohi))
    every = _paired_remainders(lo, hi, pc, pb, olo, ohi, AXIS_ORDERS)  # all orders in one go
    for order, pieces in zip(AXIS_ORDERS, every, strict=True):
        got = set(map(tuple, np.hstack(pieces)))
        want = set(map(tuple, np.hstack(leaf_remainder(lo, hi, olo, ohi, order))))
        assert got == want


# --- issue 13 item 6: a cell budget, checked before building ----------------------


@pytest.mark.parametrize("leaf", [0.01, 0.005, 0.002])
def test_octree_estimate_is_near_the_cells_built(leaf):
    scene = thesis_like_scene(4, 0).visible_only()
    p = build_partition(scene, leaf=leaf)
    occupied = [b.box for b in p.boxels if b.kind is not BoxelKind.FREE_SPACE]
    est = octree_leaf_cells_estimate(AABB(WS.lo, WS.hi), occupied, leaf)
    assert 0.5 < p.stats["octree"]["raw_cells"] / est < 2.0


@pytest.mark.parametrize(
    "strategy, leaf, figure",
    [("semantic", 0.0001, "would build about "), ("uniform", 0.001, "has 154,000,000 cells")],
)
def test_over_budget_is_refused_before_building(monkeypatch, strategy, leaf, figure):
    import boxels.partition as partition

    def no_build(*a, **k):
        raise AssertionError("built free space over the budget")

    monkeypatch.setattr(partition, "octree_free_cells", no_build)
    monkeypatch.setattr(partition, "uniform_free_cells", no_build)
    with pytest.raises(PartitionError) as exc:
        build_partition(thesis_like_scene(4, 0).visible_only(), strategy, leaf)
    assert exc.value.field == "leaf" and exc.value.value == leaf
    assert figure in str(exc.value) and "over the budget of " in str(exc.value)


def test_suggested_leaf_fits_the_budget():
    scene = thesis_like_scene(2, 0).visible_only()
    s = PartitionSettings(leaf=0.002, cell_budget=20_000)
    with pytest.raises(PartitionError) as exc:
        build_partition(scene, settings=s)
    fits = float(str(exc.value).split("a leaf of ")[1].split(" m")[0])
    p = build_partition(scene, settings=PartitionSettings(leaf=fits, cell_budget=20_000))
    assert p.stats["octree"]["raw_cells"] < 2 * 20_000
    with pytest.raises(PartitionError, match="over the budget of 2,000 "):
        build_partition(scene, settings=PartitionSettings("uniform", fits, cell_budget=20_000))


def test_uniform_cell_count_is_exact():
    ws = AABB(WS.lo, WS.hi)
    p = build_partition(_scene([]), "uniform", 0.05)
    assert uniform_cell_count(ws, 0.05) == 11 * 14 * 8 == p.counts["free_space"]
