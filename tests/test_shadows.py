import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from boxels.geometry import AABB, GeometryError, boxes_to_arrays, overlap_matrix
from boxels.scene import ObjectSpec
from boxels.shadows import (
    Occluder,
    _merge_same_labels,
    coalesce,
    hidden_fragments,
    hidden_hull_points,
    points_hidden,
    shadow_slab_boxes,
    shadow_tightness,
)

WS = AABB((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
CAM = (1.35, 0.0, 0.60)


def behind_points(obj: ObjectSpec, camera, n: int, rng, t_max: float = 4.0) -> np.ndarray:
    """Points c + t (q - c), t >= 1, q in the object's true box: hidden by construction."""
    local = (rng.random((n, 3)) * 2 - 1) * obj.half_extents
    local[: n // 4] = np.sign(local[: n // 4]) * obj.half_extents  # exact corners: the cone's edge
    cy, sy = math.cos(obj.yaw), math.sin(obj.yaw)
    rot = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    q = local @ rot.T + np.asarray(obj.pos)
    t = 1.0 + rng.random((n, 1)) * (t_max - 1.0)
    c = np.asarray(camera, float)
    p = c + t * (q - c)
    inside = np.all((p >= np.array(WS.lo)) & (p <= np.array(WS.hi)), axis=1)
    return p[inside]


def covered(points, boxes) -> np.ndarray:
    lo, hi = boxes_to_arrays(boxes)
    tol = 1e-12
    inside = (points[:, None, :] >= lo[None] - tol) & (points[:, None, :] <= hi[None] + tol)
    return inside.all(axis=2).any(axis=1)


def test_points_hidden_simple():
    o = ObjectSpec("a", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05))
    cam = (1.5, 0.0, 0.05)
    pts = np.array([[0.3, 0.0, 0.05], [0.3, 0.2, 0.05], [0.7, 0.0, 0.05], [0.5, 0.0, 0.05]])
    assert points_hidden(pts, cam, [o]).tolist() == [True, False, False, True]


def test_hull_none_when_camera_touches_box():
    box = AABB((0.4, -0.05, 0.0), (0.5, 0.05, 0.1))
    assert hidden_hull_points(Occluder.from_box("a", box), (0.5, 0.0, 0.05), WS) is None
    assert shadow_slab_boxes(Occluder.from_box("a", box), (0.5, 0.0, 0.05), WS) == [WS]


def test_slabs_validated():
    occ = Occluder.from_box("a", AABB((0.4, -0.05, 0.0), (0.5, 0.05, 0.1)))
    with pytest.raises(GeometryError, match="n_slabs must be an integer >= 1, got 0"):
        shadow_slab_boxes(occ, CAM, WS, 0)


def test_shadow_lies_behind_and_below_top():
    o = ObjectSpec("a", (0.08, 0.08, 0.08), (0.5, 0.0, 0.04))
    boxes = shadow_slab_boxes(Occluder.from_object(o), CAM, WS, 3)
    assert len(boxes) == 3
    assert max(b.hi[2] for b in boxes) == pytest.approx(0.08)  # camera above: never above the top
    assert max(b.hi[0] for b in boxes) == pytest.approx(0.54)  # nothing in front of the object
    assert min(b.lo[0] for b in boxes) < 0.46 - 0.1  # reaches well behind it
    # lower slabs reach further: the shadow falls to the table
    assert boxes[0].lo[0] < boxes[1].lo[0] < boxes[2].lo[0]


cams = st.tuples(
    st.floats(0.9, 1.8), st.floats(-0.8, 0.8), st.floats(0.05, 1.2)
)  # includes cameras below object tops (unbounded shadows)


@st.composite
def objects(draw, name="a"):
    s = draw(st.tuples(st.floats(0.03, 0.12), st.floats(0.03, 0.12), st.floats(0.03, 0.15)))
    x = draw(st.floats(0.35, 0.7))
    y = draw(st.floats(-0.25, 0.25))
    z = s[2] / 2 + draw(st.sampled_from([0.0, 0.0, 0.05]))
    return ObjectSpec(name, s, (x, y, z), yaw=draw(st.floats(-math.pi, math.pi)))


@settings(max_examples=40, deadline=None)
@given(objects(), cams, st.integers(1, 4))
def test_slab_boxes_cover_the_hidden_cone(obj, cam, n_slabs):
    rng = np.random.default_rng(0)
    pts = behind_points(obj, cam, 3000, rng)
    boxes = shadow_slab_boxes(Occluder.from_object(obj), cam, WS, n_slabs)
    assert covered(pts, boxes).all()
    assert all(WS.contains(b) for b in boxes)


@settings(max_examples=25, deadline=None)
@given(objects("a"), objects("b"), cams, st.one_of(st.none(), cams), st.sampled_from([0.0, 0.5]))
def test_fragments_conservative_disjoint_labelled(a, b, cam1, cam2, waste):
    cameras = [cam1] if cam2 is None else [cam1, cam2]
    objs = [a, b]
    frags = hidden_fragments([Occluder.from_object(o) for o in objs], cameras, WS, 2, waste)
    boxes = [f for f, _ in frags]
    if boxes:
        lo, hi = boxes_to_arrays(boxes)
        m = overlap_matrix(lo, hi, lo, hi)
        np.fill_diagonal(m, False)
        assert not m.any()
    obj_boxes = [AABB.from_object(o) for o in objs]
    assert not any(f.overlaps(ob) for f in boxes for ob in obj_boxes)
    rng = np.random.default_rng(1)
    pts = np.vstack([behind_points(o, cam1, 1500, rng) for o in objs])
    hidden = np.ones(len(pts), bool)
    for c in cameras:
        hidden &= points_hidden(pts, c, objs)
    pts = pts[hidden & ~covered(pts, obj_boxes)]
    assert covered(pts, boxes).all()
    if len(cameras) == 1:  # each hidden point's fragment names the object hiding it
        for p in pts[:200]:
            who = {o.name for o in objs if points_hidden(p[None], cam1, [o])[0]}
            labels = set().union(*(lab for f, lab in frags if f.contains_point(p, 1e-12)))
            assert who <= labels


def test_two_cameras_hide_less_than_one():
    o = ObjectSpec("a", (0.08, 0.08, 0.08), (0.5, 0.0, 0.04))
    one = hidden_fragments([Occluder.from_object(o)], [CAM], WS)
    two = hidden_fragments([Occluder.from_object(o)], [CAM, (0.5, -1.0, 0.6)], WS)
    assert sum(f.volume for f, _ in two) < sum(f.volume for f, _ in one)


def test_coalesce_keeps_cover_and_disjointness():
    a = AABB((0, 0, 0), (1, 1, 1))
    b = AABB((0, 1, 0), (1, 1.5, 0.9))  # hull adds 0.05
    wall = AABB((2, 0, 0), (3, 1, 1))
    out = coalesce([a, b], [wall], waste=0.5)
    assert out == [AABB((0, 0, 0), (1, 1.5, 1))]
    assert coalesce([a, b], [wall], waste=0.0) == sorted([a, b])
    assert coalesce([a, b], [AABB((0.5, 1.2, 0.95), (0.6, 1.3, 0.99))], waste=0.5) == sorted([a, b])


def test_tightness_is_a_fraction():
    o = ObjectSpec("a", (0.08, 0.08, 0.08), (0.5, 0.0, 0.04))
    frags = hidden_fragments([Occluder.from_object(o)], [CAM], WS, 3)
    t = shadow_tightness([f for f, _ in frags], [o], [CAM], n_samples=2000)
    assert 0.3 < t <= 1.0
    assert shadow_tightness([], [o], [CAM]) == 1.0


def _merge_by_rescanning(frags):
    """Reference: after every merge, scan all pairs again from the start."""
    frags = sorted(frags, key=lambda f: (sorted(f[1]), f[0].lo, f[0].hi))
    changed = True
    while changed:
        changed = False
        for i in range(len(frags)):
            for j in range(i + 1, len(frags)):
                (a, la), (b, lb) = frags[i], frags[j]
                if la == lb and a.shared_face_axis(b) is not None:
                    frags[i] = (a.merge(b), la)
                    del frags[j]
                    changed = True
                    break
            if changed:
                break
    return frags


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(0, 19), min_size=3, max_size=7, unique=True),
    st.integers(0, 2**32 - 1),
)
def test_fast_label_merge_equals_rescanning(cuts, seed):
    rng = np.random.default_rng(seed)
    xs = sorted(c / 10 for c in cuts)
    frags = []
    for a in range(len(xs) - 1):
        for b in range(len(xs) - 1):
            for c in range(3):
                if rng.random() < 0.8:
                    labels = frozenset(
                        rng.choice(["o1", "o2", "c"], int(rng.integers(0, 3)), False)
                    )
                    box = AABB((xs[a], xs[b], float(c)), (xs[a + 1], xs[b + 1], float(c + 1)))
                    frags.append((box, labels))
    assert _merge_same_labels(list(frags)) == _merge_by_rescanning(list(frags))
