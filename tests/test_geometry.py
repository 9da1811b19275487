import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from boxels.geometry import (
    AABB,
    GeometryError,
    arrays_to_boxes,
    box_distance,
    boxes_to_arrays,
    merge_shared_faces,
    overlap_matrix,
    overlay,
    subtract_all,
    subtract_box_from_cells,
)
from boxels.scene import ObjectSpec

UNIT = AABB((0, 0, 0), (1, 1, 1))


def test_measures():
    b = AABB((0, 0, 0), (1, 2, 3))
    assert b.volume == 6.0
    assert b.size.tolist() == [1, 2, 3]
    assert b.center.tolist() == [0.5, 1.0, 1.5]
    assert b.corners().shape == (8, 3)
    assert {tuple(c) for c in b.corners()} == {
        (x, y, z) for x in (0, 1) for y in (0, 2) for z in (0, 3)
    }


def test_invalid_box_names_axis_and_values():
    with pytest.raises(
        GeometryError, match=r"AABB.hi\[1\]: hi must be >= lo along y, got lo=1.0 hi=0.0"
    ):
        AABB((0, 1, 0), (1, 0, 1))
    with pytest.raises(GeometryError, match="finite"):
        AABB((0, 0, float("nan")), (1, 1, 1))
    with pytest.raises(GeometryError, match="expected 3 numbers"):
        AABB((0, 0), (1, 1, 1))


def test_intersection_touching_is_none():
    assert UNIT.intersection(AABB((1, 0, 0), (2, 1, 1))) is None
    assert not UNIT.overlaps(AABB((1, 0, 0), (2, 1, 1)))
    assert UNIT.intersection(AABB((0.5, 0.5, 0.5), (2, 2, 2))) == AABB((0.5, 0.5, 0.5), (1, 1, 1))


def test_contains():
    assert UNIT.contains(AABB((0.2, 0.2, 0.2), (1, 1, 1)))
    assert not UNIT.contains(AABB((0.2, 0.2, 0.2), (1.1, 1, 1)))
    assert UNIT.contains_point((1, 1, 1)) and not UNIT.contains_point((1.01, 0, 0))
    assert UNIT.contains_point((1.01, 0, 0), tol=0.02)


def test_subtract_cases():
    assert UNIT.subtract(AABB((2, 2, 2), (3, 3, 3))) == [UNIT]
    assert UNIT.subtract(AABB((-1, -1, -1), (2, 2, 2))) == []
    hole = AABB((0.25, 0.25, 0.25), (0.75, 0.75, 0.75))
    pieces = UNIT.subtract(hole)
    assert len(pieces) == 6
    assert sum(p.volume for p in pieces) == pytest.approx(1 - 0.125)
    half = UNIT.subtract(AABB((0.5, -1, -1), (2, 2, 2)))
    assert half == [AABB((0, 0, 0), (0.5, 1, 1))]


def test_octants():
    kids = UNIT.octants()
    assert len(kids) == 8
    assert all(k.volume == 0.125 for k in kids)
    lo, hi = boxes_to_arrays(kids)
    m = overlap_matrix(lo, hi, lo, hi)
    assert (m == np.eye(8, dtype=bool)).all()


def test_shared_face():
    right = AABB((1, 0, 0), (2, 1, 1))
    assert UNIT.shared_face_axis(right) == 0
    assert UNIT.merge(right) == AABB((0, 0, 0), (2, 1, 1))
    assert UNIT.shared_face_axis(AABB((0, 0, 1), (1, 1, 2))) == 2
    assert UNIT.shared_face_axis(AABB((1, 0, 0), (2, 0.5, 1))) is None  # partial face
    assert UNIT.shared_face_axis(AABB((1, 1, 0), (2, 2, 1))) is None  # edge only
    assert (
        UNIT.shared_face_axis(AABB((1.0000001, 0, 0), (2, 1, 1))) is None
    )  # a gap, exactly compared
    with pytest.raises(GeometryError, match="share no full face"):
        UNIT.merge(AABB((1, 0, 0), (2, 0.5, 1)))


def test_from_object_rotated_is_tight():
    o = ObjectSpec("a", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05), yaw=math.pi / 4)
    b = AABB.from_object(o)
    assert b.size[0] == pytest.approx(0.1 * math.sqrt(2))
    assert b.size[2] == pytest.approx(0.1)
    corners = o.corners()
    assert np.allclose(corners.min(axis=0), b.lo) and np.allclose(corners.max(axis=0), b.hi)


def test_box_distance():
    assert box_distance(UNIT, (0.5, 0.5, 0.5)) == 0.0
    assert box_distance(UNIT, (2, 1, 1)) == pytest.approx(1.0)
    assert box_distance(UNIT, (2, 2, 1)) == pytest.approx(math.sqrt(2))


def test_dict_round_trip():
    b = AABB((0, 0.1, 0.2), (1, 1.1, 1.2))
    assert AABB.from_dict(b.to_dict()) == b
    with pytest.raises(GeometryError, match="'lo' and 'hi'"):
        AABB.from_dict({"lo": [0, 0, 0]})


coord = st.integers(min_value=0, max_value=8).map(lambda v: v / 8.0)


@st.composite
def boxes(draw):
    lo = [draw(coord) for _ in range(3)]
    hi = [lo[i] + draw(st.integers(min_value=1, max_value=6)) / 8.0 for i in range(3)]
    return AABB(tuple(lo), tuple(hi))


def _pairwise_disjoint(bs):
    if len(bs) < 2:
        return True
    lo, hi = boxes_to_arrays(bs)
    m = overlap_matrix(lo, hi, lo, hi)
    np.fill_diagonal(m, False)
    return not m.any()


@settings(max_examples=60, deadline=None)
@given(boxes(), boxes())
def test_subtract_property(a, b):
    pieces = a.subtract(b)
    assert _pairwise_disjoint(pieces)
    assert all(a.contains(p) and not p.overlaps(b) for p in pieces)
    inter = a.intersection(b)
    covered = sum(p.volume for p in pieces) + (inter.volume if inter else 0.0)
    assert covered == pytest.approx(a.volume)
    lo, hi = subtract_box_from_cells(*boxes_to_arrays([a]), b.lo, b.hi)
    assert arrays_to_boxes(lo, hi) == pieces  # the vectorised version splits identically


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(boxes(), st.sampled_from("abcd")), min_size=1, max_size=5))
def test_overlay_property(items):
    frags = overlay([(b, frozenset(label)) for b, label in items])
    assert _pairwise_disjoint([f for f, _ in frags])
    union = 0.0
    seen = []
    for b, _ in items:
        union += sum(p.volume for p in subtract_all(b, seen))
        seen.append(b)
    assert sum(f.volume for f, _ in frags) == pytest.approx(union)
    rng = np.random.default_rng(0)
    for f, labels in frags:
        p = f.lo + rng.random(3) * f.size
        assert labels == frozenset(label for b, label in items if b.contains_point(p))


def test_merge_grid_to_one_cell():
    lo, hi = boxes_to_arrays(UNIT.octants())
    mlo, mhi, rounds = merge_shared_faces(lo, hi)
    assert arrays_to_boxes(mlo, mhi) == [UNIT]
    assert rounds == 2  # one round merges everything, the next merges nothing


@settings(max_examples=40, deadline=None)
@given(boxes(), st.lists(boxes(), max_size=3), st.permutations([0, 1, 2]))
def test_merge_property(cell, holes, order):
    # a free space made of octants minus holes, then merged
    lo, hi = boxes_to_arrays([k for o in cell.octants() for k in o.octants()])
    for h in holes:
        lo, hi = subtract_box_from_cells(lo, hi, h.lo, h.hi)
    vol = float(np.prod(hi - lo, axis=1).sum())
    mlo, mhi, _ = merge_shared_faces(lo, hi, axis_order=order)
    merged = arrays_to_boxes(mlo, mhi)
    assert _pairwise_disjoint(merged)
    assert sum(b.volume for b in merged) == pytest.approx(vol)
    for i, a in enumerate(merged):  # fixed point: no two cells still share a full face
        assert all(a.shared_face_axis(b) is None for b in merged[i + 1 :])
