"""Axis-aligned boxes (AABBs) and the set operations the partition is built from.

Two layers:

* :class:`AABB`, an immutable box with exact set operations (intersection,
  subtraction into disjoint fragments, octant split, exact shared-face test,
  merge). The agent may use these directly for "already observed" bookkeeping.
* Array functions over many boxes at once, as a pair ``(lo, hi)`` of float
  arrays of shape ``(n, 3)`` [m]. The octree, the uniform grid and the face
  merge use them so a 1 mm leaf stays a numpy job, not a Python loop.

Boxes are closed sets, but "overlap" always means an intersection of positive
volume: boxes that only share a face, an edge or a corner do not overlap.
Coordinates are compared exactly (no tolerance) in the shared-face test:
the partition only ever produces coordinates by copying or halving, so equal
planes are bit-for-bit equal.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from boxels.errors import GeometryError
from boxels.scene import ObjectSpec

__all__ = [
    "GeometryError",
    "AABB",
    "subtract_all",
    "overlay",
    "boxes_to_arrays",
    "arrays_to_boxes",
    "overlap_matrix",
    "subtract_box_from_cells",
    "subtract_pairs",
    "row_norms",
    "merge_shared_faces",
    "box_distance",
]


Vec3 = tuple[float, float, float]


def _vec3(v: Any, what: str) -> Vec3:
    if type(v) is tuple and len(v) == 3 and all(type(x) is float and math.isfinite(x) for x in v):
        return v  # fast path: the partition builds many boxes from float tuples
    try:
        arr = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"{what}: expected 3 numbers, got {v!r}", v) from exc
    if arr.shape != (3,):
        raise GeometryError(f"{what}: expected 3 numbers, got {v!r}", v)
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{what}: coordinates must be finite, got {arr.tolist()}", v)
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True, order=True)
class AABB:
    """A closed axis-aligned box ``[lo, hi]`` [m], ``lo <= hi`` on every axis.

    Zero thickness is allowed (a face); operations that produce pieces drop
    pieces without positive volume.
    """

    lo: Vec3
    hi: Vec3

    def __post_init__(self) -> None:
        lo = _vec3(self.lo, "AABB.lo")
        hi = _vec3(self.hi, "AABB.hi")
        for i, axis in enumerate("xyz"):
            if hi[i] < lo[i]:
                raise GeometryError(
                    f"AABB.hi[{i}]: hi must be >= lo along {axis}, got lo={lo[i]} hi={hi[i]}",
                    (lo, hi),
                )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    # -- construction ----------------------------------------------------------
    @classmethod
    def from_points(cls, points: Any) -> AABB:
        """The tightest box around ``points`` of shape ``(n, 3)`` [m], n >= 1."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(pts) == 0:
            raise GeometryError("AABB.from_points: need at least one point", points)
        return cls(tuple(pts.min(axis=0)), tuple(pts.max(axis=0)))

    @classmethod
    def from_object(cls, obj: ObjectSpec) -> AABB:
        """The tight box of a (yaw-rotated) object: the AABB of the rotated box."""
        lo, hi = obj.aabb()
        return cls(tuple(lo), tuple(hi))

    @classmethod
    def from_dict(cls, d: Any) -> AABB:
        """Read ``{"lo": [x, y, z], "hi": [x, y, z]}``."""
        if not isinstance(d, dict) or "lo" not in d or "hi" not in d:
            raise GeometryError(f"expected a JSON object with 'lo' and 'hi', got {d!r}", d)
        return cls(d["lo"], d["hi"])

    def to_dict(self) -> dict:
        return {"lo": list(self.lo), "hi": list(self.hi)}

    # -- measures ----------------------------------------------------------------
    @property
    def size(self) -> np.ndarray:
        """Extents ``hi - lo`` [m], shape (3,)."""
        return np.subtract(self.hi, self.lo)

    @property
    def center(self) -> np.ndarray:
        """Centre [m], shape (3,)."""
        return (np.asarray(self.lo) + np.asarray(self.hi)) / 2.0

    @property
    def volume(self) -> float:
        """Volume [m^3]."""
        s = self.size
        return float(s[0] * s[1] * s[2])

    @property
    def is_empty(self) -> bool:
        """True when the box has no positive volume."""
        return any(h <= lo for lo, h in zip(self.lo, self.hi, strict=True))

    def corners(self) -> np.ndarray:
        """The 8 corners, shape (8, 3) [m]; index bit 2/1/0 selects hi in x/y/z."""
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        idx = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], dtype=bool)
        return np.where(idx, hi, lo)

    # -- predicates --------------------------------------------------------------
    def contains_point(self, p: Any, tol: float = 0.0) -> bool:
        """True when point ``p`` [m] lies in the closed box grown by ``tol`` [m]."""
        q = np.asarray(p, dtype=float)
        return bool(
            np.all(q >= np.asarray(self.lo) - tol) and np.all(q <= np.asarray(self.hi) + tol)
        )

    def contains(self, other: AABB, tol: float = 0.0) -> bool:
        """True when ``other`` lies inside this box (grown by ``tol`` [m])."""
        return all(
            self.lo[i] - tol <= other.lo[i] and other.hi[i] <= self.hi[i] + tol for i in range(3)
        )

    def overlaps(self, other: AABB) -> bool:
        """True when the intersection has positive volume (touching is not overlap)."""
        return all(max(self.lo[i], other.lo[i]) < min(self.hi[i], other.hi[i]) for i in range(3))

    # -- set operations ------------------------------------------------------------
    def intersection(self, other: AABB) -> AABB | None:
        """The common box, or None when the intersection has no positive volume."""
        lo = tuple(max(a, b) for a, b in zip(self.lo, other.lo, strict=True))
        hi = tuple(min(a, b) for a, b in zip(self.hi, other.hi, strict=True))
        if any(h <= lo_ for lo_, h in zip(lo, hi, strict=True)):
            return None
        return AABB(lo, hi)

    def subtract(self, other: AABB) -> list[AABB]:
        """``self`` minus ``other`` as at most 6 boxes with disjoint interiors.

        The pieces' union is the closure of ``self \\ other``; the pieces and
        ``self ∩ other`` tile ``self`` exactly. Split order: x slabs first,
        then y, then z, so the result is deterministic.
        """
        inter = self.intersection(other)
        if inter is None:
            return [] if self.is_empty else [self]
        pieces: list[AABB] = []
        lo, hi = list(self.lo), list(self.hi)
        for axis in range(3):
            if lo[axis] < inter.lo[axis]:
                plo, phi = list(lo), list(hi)
                phi[axis] = inter.lo[axis]
                pieces.append(AABB(tuple(plo), tuple(phi)))
            if inter.hi[axis] < hi[axis]:
                plo, phi = list(lo), list(hi)
                plo[axis] = inter.hi[axis]
                pieces.append(AABB(tuple(plo), tuple(phi)))
            lo[axis], hi[axis] = inter.lo[axis], inter.hi[axis]
        return pieces

    def octants(self) -> list[AABB]:
        """The 8 children split at the centre, ordered by (x, y, z) half."""
        lo, hi = self.lo, self.hi
        mid = tuple((lo[i] + hi[i]) / 2.0 for i in range(3))
        out = []
        for k in range(8):
            sel = ((k >> 2) & 1, (k >> 1) & 1, k & 1)
            clo = tuple(mid[i] if sel[i] else lo[i] for i in range(3))
            chi = tuple(hi[i] if sel[i] else mid[i] for i in range(3))
            out.append(AABB(clo, chi))
        return out

    def shared_face_axis(self, other: AABB) -> int | None:
        """The axis across which the two boxes share one exactly equal full face.

        Returns the axis (0, 1, 2) when the boxes have identical extents on the
        other two axes and touch on this one (``self.hi == other.lo`` or the
        reverse, compared exactly), else None. Exactly then their union is a box.
        """
        for axis in range(3):
            others = [i for i in range(3) if i != axis]
            if all(self.lo[i] == other.lo[i] and self.hi[i] == other.hi[i] for i in others):
                if self.hi[axis] == other.lo[axis] or other.hi[axis] == self.lo[axis]:
                    return axis
        return None

    def merge(self, other: AABB) -> AABB:
        """The union of two boxes sharing a full face (see :meth:`shared_face_axis`)."""
        if self.shared_face_axis(other) is None:
            raise GeometryError(f"boxes {self} and {other} share no full face; union is not a box")
        return self.hull(other)

    def hull(self, other: AABB) -> AABB:
        """The smallest box containing both."""
        return AABB(
            tuple(min(a, b) for a, b in zip(self.lo, other.lo, strict=True)),
            tuple(max(a, b) for a, b in zip(self.hi, other.hi, strict=True)),
        )

    def __repr__(self) -> str:
        lo = ", ".join(f"{v:.4g}" for v in self.lo)
        hi = ", ".join(f"{v:.4g}" for v in self.hi)
        return f"AABB([{lo}], [{hi}])"


# --- operations on collections of boxes ---------------------------------------


def subtract_all(box: AABB, others: Iterable[AABB]) -> list[AABB]:
    """``box`` minus the union of ``others``, as boxes with disjoint interiors."""
    pieces = [] if box.is_empty else [box]
    for other in others:
        nxt: list[AABB] = []
        for p in pieces:
            nxt.extend(p.subtract(other) if p.overlaps(other) else [p])
        pieces = nxt
        if not pieces:
            break
    return pieces


def overlay(labelled: Sequence[tuple[AABB, frozenset[str]]]) -> list[tuple[AABB, frozenset[str]]]:
    """Split overlapping labelled boxes into disjoint fragments carrying every label.

    Args:
        labelled: boxes with label sets (e.g. the objects casting a shadow).

    Returns:
        Fragments with disjoint interiors whose union equals the union of the
        input boxes; each fragment's labels are the union of the labels of all
        input boxes that contain it.
    """
    frags: list[tuple[AABB, frozenset[str]]] = []
    for box, labels in labelled:
        if box.is_empty:
            continue
        nxt: list[tuple[AABB, frozenset[str]]] = []
        rest = [box]
        for fbox, flabels in frags:
            inter = fbox.intersection(box)
            if inter is None:
                nxt.append((fbox, flabels))
                continue
            nxt.extend((p, flabels) for p in fbox.subtract(inter))
            nxt.append((inter, flabels | labels))
            rest = [q for r in rest for q in (r.subtract(inter) if r.overlaps(inter) else [r])]
        nxt.extend((r, frozenset(labels)) for r in rest)
        frags = nxt
    return frags


# --- vectorised array operations ------------------------------------------------


def row_norms(v: np.ndarray) -> np.ndarray:
    """Euclidean norms of vectors (..., k) along the last axis: ``np.linalg.norm(v, axis=-1)``.

    The same floats (squares summed left to right, then the square root),
    without the generic reduction over a short axis, which costs about ten
    times more on the (n, 3) clouds of a depth frame.
    """
    v = np.asarray(v, float)
    out = v[..., 0] * v[..., 0]
    for k in range(1, v.shape[-1]):
        out += v[..., k] * v[..., k]
    return np.sqrt(out)


def boxes_to_arrays(boxes: Sequence[AABB]) -> tuple[np.ndarray, np.ndarray]:
    """Stack boxes into ``(lo, hi)`` arrays of shape (n, 3) [m]."""
    if not boxes:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.array([b.lo for b in boxes], float), np.array([b.hi for b in boxes], float)


def arrays_to_boxes(lo: np.ndarray, hi: np.ndarray) -> list[AABB]:
    """The inverse of :func:`boxes_to_arrays`."""
    return [AABB(tuple(a), tuple(b)) for a, b in zip(lo.tolist(), hi.tolist(), strict=True)]


def overlap_matrix(lo_a, hi_a, lo_b, hi_b) -> np.ndarray:
    """Positive-volume overlap of every box in A with every box in B: bool (n_a, n_b)."""
    lo = np.maximum(lo_a[:, None, :], lo_b[None, :, :])
    hi = np.minimum(hi_a[:, None, :], hi_b[None, :, :])
    return np.all(lo < hi, axis=2)


def subtract_box_from_cells(
    lo: np.ndarray, hi: np.ndarray, box_lo, box_hi, return_index: bool = False
):
    """Subtract one box from many cells at once.

    Cells that do not overlap the box are kept unchanged (and first, in their
    order); each overlapping cell is replaced by its (at most 6) pieces, split
    in the same order as :meth:`AABB.subtract`, appended after them in cell
    order. The result is deterministic.

    Args:
        lo, hi: cells, shape (n, 3) [m].
        box_lo, box_hi: the box to remove, shape (3,) [m].
        return_index: also return, for each piece, the index of its cell.

    Returns:
        ``(lo, hi)`` of the remaining pieces, shape (m, 3), plus the (m,)
        source indices when ``return_index``.
    """
    box_lo = np.asarray(box_lo, float)
    box_hi = np.asarray(box_hi, float)
    hit = np.all((lo < box_hi) & (hi > box_lo), axis=1)
    if not hit.any():
        return (lo, hi, np.arange(len(lo))) if return_index else (lo, hi)
    out_lo, out_hi, src = subtract_pairs(
        lo, hi, np.broadcast_to(box_lo, lo.shape), np.broadcast_to(box_hi, hi.shape)
    )
    return (out_lo, out_hi, src) if return_index else (out_lo, out_hi)


def subtract_pairs(lo: np.ndarray, hi: np.ndarray, box_lo: np.ndarray, box_hi: np.ndarray):
    """Subtract box ``i`` from cell ``i``, for every row at once.

    Each cell's pieces are those of :func:`subtract_box_from_cells` (a cell
    the box misses stays whole); cells kept whole come first, then the pieces
    of the cut cells in cell order.

    Args:
        lo, hi: cells, shape (n, 3) [m].
        box_lo, box_hi: one box per cell, shape (n, 3) [m].

    Returns:
        ``(lo, hi, src)``: the pieces (m, 3) and the index of each one's cell (m,).
    """
    hit = np.all((lo < box_hi) & (hi > box_lo), axis=1)
    miss = ~hit
    clo, chi = lo[hit], hi[hit]
    ilo = np.maximum(clo, box_lo[hit])
    ihi = np.minimum(chi, box_hi[hit])
    n = len(clo)
    plo = np.empty((n, 6, 3))
    phi = np.empty((n, 6, 3))
    valid = np.empty((n, 6), bool)
    cur_lo, cur_hi = clo.copy(), chi.copy()
    for axis in range(3):
        k0, k1 = 2 * axis, 2 * axis + 1
        plo[:, k0], phi[:, k0] = cur_lo, cur_hi
        phi[:, k0, axis] = ilo[:, axis]
        valid[:, k0] = cur_lo[:, axis] < ilo[:, axis]
        plo[:, k1], phi[:, k1] = cur_lo, cur_hi
        plo[:, k1, axis] = ihi[:, axis]
        valid[:, k1] = ihi[:, axis] < cur_hi[:, axis]
        cur_lo[:, axis] = ilo[:, axis]
        cur_hi[:, axis] = ihi[:, axis]
    keep = valid.reshape(-1)
    out_lo = np.concatenate([lo[miss], plo.reshape(-1, 3)[keep]])
    out_hi = np.concatenate([hi[miss], phi.reshape(-1, 3)[keep]])
    src = np.concatenate([np.flatnonzero(miss), np.repeat(np.flatnonzero(hit), 6)[keep]])
    return out_lo, out_hi, src


def merge_shared_faces(
    lo: np.ndarray, hi: np.ndarray, axis_order: Sequence[int] = (0, 1, 2), max_rounds: int = 10_000
):
    """Merge cells that share an exactly equal full face until a round merges nothing.

    A round sweeps the axes in ``axis_order``; along each axis, cells with identical
    extents on the other two axes that touch end to end (``hi == lo``,
    compared exactly) form runs, and each run becomes one cell (the same
    result as repeated pairwise merges along that axis). Deterministic.

    Args:
        lo, hi: cells with disjoint interiors, shape (n, 3) [m].
        axis_order: the order in which a round sweeps the axes (a permutation of 0, 1, 2).
        max_rounds: safety bound; a partition converges long before it.

    Returns:
        ``(lo, hi, rounds)``: merged cells (sorted by lo) and the number of
        rounds run, the last of which merged nothing.
    """
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    rounds = 0
    while rounds < max_rounds:
        rounds += 1
        merged_any = False
        for axis in axis_order:
            if len(lo) < 2:
                break
            o1, o2 = [i for i in range(3) if i != axis]
            order = np.lexsort((lo[:, axis], hi[:, o2], lo[:, o2], hi[:, o1], lo[:, o1]))
            slo, shi = lo[order], hi[order]
            same = (
                (slo[1:, o1] == slo[:-1, o1])
                & (shi[1:, o1] == shi[:-1, o1])
                & (slo[1:, o2] == slo[:-1, o2])
                & (shi[1:, o2] == shi[:-1, o2])
                & (slo[1:, axis] == shi[:-1, axis])
            )
            if not same.any():
                continue
            merged_any = True
            starts = np.flatnonzero(np.concatenate(([True], ~same)))
            ends = np.concatenate((starts[1:], [len(slo)])) - 1
            new_lo = slo[starts].copy()
            new_hi = shi[starts].copy()
            new_hi[:, axis] = shi[ends, axis]
            lo, hi = new_lo, new_hi
        if not merged_any:
            break
    order = np.lexsort((hi[:, 2], hi[:, 1], hi[:, 0], lo[:, 2], lo[:, 1], lo[:, 0]))
    return lo[order], hi[order], rounds


def box_distance(box: AABB, p: Any) -> float:
    """Euclidean distance [m] from point ``p`` to the closed box (0 inside)."""
    q = np.asarray(p, float)
    d = np.maximum(np.maximum(np.asarray(box.lo) - q, q - np.asarray(box.hi)), 0.0)
    return float(math.sqrt(float(d @ d)))
