"""Conservative shadow boxes: the volumes detected objects hide from the cameras.

Geometry. For a convex box ``K`` (an object's AABB) and a camera at ``c``,
the hidden set is ``S = {c + t (q - c) : q in K, t >= 1}``, which is convex.
Inside the workspace ``W`` the parameter ``t`` is bounded: when the camera
is above ``K``'s top, a point below ``K`` with height >= ``W.lo_z`` has
``t <= (c_z - W.lo_z) / (c_z - q_z)``, largest on ``K``'s top face; in any
case ``t <= D / dist(c, K)`` with ``D`` the farthest workspace corner from
``c``. With ``T`` the smaller bound, ``S ∩ W`` lies in the convex hull ``P``
of ``K``'s corners and their images ``c + T (q - c)`` (the union of the
homothets of ``K`` about ``c`` with ratio in ``[1, T]``), and ``P`` restricted
to ``z >= W.lo_z`` is exactly ``S`` there.

The hull is sliced by height into ``n_slabs`` slabs. The AABB of ``P ∩ slab``
is exactly the AABB of the hull points inside the slab plus the points where
the segments between all hull-point pairs cross the slab planes (every vertex
of ``P ∩ slab`` is one of these, and all of them lie in ``P ∩ slab``). Each
slab box, clipped to ``W``, therefore contains every hidden point of its slab:
the cover is conservative by construction, and much tighter than one box per
object (the shadow is a wedge that falls to the table).

Several objects: a camera's hidden set is the union of its per-object sets,
split into disjoint fragments carrying every object whose box contains them.
Several cameras: a point is hidden only if every camera is blocked, so the
hidden set is the intersection over cameras of those unions. A camera also
misses everything outside its view frustum (:mod:`boxels.frustum` gives the
boxes); :func:`hidden_regions` adds those to the camera's union before the
intersection, so a region is hidden when each camera is blocked or does not
look there. Object boxes are subtracted last, and fragments with the same
reasons (occluders, cameras that do not look there) that share a full face
are merged.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from boxels.errors import GeometryError
from boxels.geometry import (
    AABB,
    arrays_to_boxes,
    box_distance,
    boxes_to_arrays,
    overlay,
    subtract_all,
)
from boxels.scene import ObjectSpec

__all__ = [
    "DEFAULT_SLABS",
    "DEFAULT_WASTE",
    "Occluder",
    "hidden_hull_points",
    "coalesce",
    "shadow_slab_boxes",
    "camera_hidden_fragments",
    "HiddenRegion",
    "hidden_regions",
    "hidden_fragments",
    "points_hidden",
    "shadow_tightness",
]

log = logging.getLogger(__name__)

DEFAULT_SLABS = 1
DEFAULT_WASTE = 0.5


@dataclass(frozen=True)
class Occluder:
    """A convex occluding object: its name, bounding box and vertices.

    Attributes:
        name: the object's name.
        box: its axis-aligned bounding box [m] (its OBJECT boxel).
        vertices: the vertices of the convex solid [m], shape (n, 3); for a
            yaw-rotated box its 8 true corners, so shadows follow the real
            box rather than its larger AABB.
    """

    name: str
    box: AABB
    vertices: np.ndarray = field(compare=False, repr=False)

    @classmethod
    def from_object(cls, obj: ObjectSpec) -> Occluder:
        return cls(obj.name, AABB.from_object(obj), obj.corners())

    @classmethod
    def from_box(cls, name: str, box: AABB) -> Occluder:
        return cls(name, box, box.corners())


def hidden_hull_points(
    occluder: Occluder, camera: Sequence[float], workspace: AABB
) -> np.ndarray | None:
    """Vertices of a convex hull containing everything ``occluder`` hides from ``camera`` in ``workspace``.

    Args:
        occluder: the occluding solid.
        camera: camera position [m], shape (3,).
        workspace: the workspace box [m].

    Returns:
        Points of shape (2n, 3) [m] whose convex hull contains ``S ∩ W``, or
        None when the camera touches the occluder's box (then anything may be hidden).
    """
    c = np.asarray(camera, float)
    box = occluder.box
    dist = box_distance(box, c)  # <= distance to the solid itself: a safe (larger) bound on t
    if dist <= 0.0:
        return None
    wc = workspace.corners()
    t_max = float(np.max(np.linalg.norm(wc - c, axis=1))) / dist
    if c[2] > box.hi[2]:
        t_max = min(t_max, (c[2] - workspace.lo[2]) / (c[2] - box.hi[2]))
    t_max = max(t_max, 1.0)
    q = np.asarray(occluder.vertices, float)
    return np.vstack([q, c + t_max * (q - c)])


def _slab_aabb(points: np.ndarray, z0: float, z1: float) -> AABB | None:
    """Exact AABB of (hull of ``points``) ∩ {z0 <= z <= z1}, or None if empty."""
    z = points[:, 2]
    cand = [points[(z >= z0) & (z <= z1)]]
    n = len(points)
    ii, jj = np.triu_indices(n, k=1)
    a, b = points[ii], points[jj]
    dz = b[:, 2] - a[:, 2]
    nz = dz != 0.0
    for h in (z0, z1):
        s = np.full(len(a), -1.0)
        s[nz] = (h - a[nz, 2]) / dz[nz]
        ok = nz & (s >= 0.0) & (s <= 1.0)
        if ok.any():
            p = a[ok] + s[ok, None] * (b[ok] - a[ok])
            p[:, 2] = h
            cand.append(p)
    pts = np.vstack(cand)
    if len(pts) == 0:
        return None
    return AABB(tuple(pts.min(axis=0)), tuple(pts.max(axis=0)))


def shadow_slab_boxes(
    occluder: Occluder, camera: Sequence[float], workspace: AABB, n_slabs: int = DEFAULT_SLABS
) -> list[AABB]:
    """Boxes covering everything ``occluder`` hides from ``camera`` within ``workspace``.

    The boxes are stacked height slabs (disjoint interiors) clipped to the
    workspace; they include the occluder itself (``t = 1``).

    Args:
        occluder: the occluding solid.
        camera: camera position [m].
        workspace: workspace box [m].
        n_slabs: number of height slabs (>= 1); more is tighter but more boxes.

    Returns:
        Up to ``n_slabs`` boxes [m] of positive volume.
    """
    if isinstance(n_slabs, bool) or not isinstance(n_slabs, int) or n_slabs < 1:
        raise GeometryError(f"n_slabs must be an integer >= 1, got {n_slabs!r}", n_slabs)
    pts = hidden_hull_points(occluder, camera, workspace)
    if pts is None:
        return [workspace]
    z_lo = max(workspace.lo[2], float(pts[:, 2].min()))
    z_hi = min(workspace.hi[2], float(pts[:, 2].max()))
    if z_hi <= z_lo:
        return []
    edges = np.linspace(z_lo, z_hi, n_slabs + 1)
    edges[0], edges[-1] = z_lo, z_hi
    out = []
    for z0, z1 in zip(edges[:-1], edges[1:], strict=True):
        slab = _slab_aabb(pts, float(z0), float(z1))
        if slab is None:
            continue
        clipped = slab.intersection(workspace)
        if clipped is not None:
            out.append(clipped)
    return out


def coalesce(pieces: list[AABB], obstacles: Sequence[AABB], waste: float) -> list[AABB]:
    """Greedily replace two pieces by their hull while that stays cheap and clear.

    Two pieces merge when their hull overlaps no obstacle and no other piece,
    and adds at most ``waste`` times the pieces' volume. The result covers
    the input (a superset: shadows stay conservative) with disjoint interiors.
    """
    pieces = sorted(pieces)
    merged = True
    while merged and len(pieces) > 1:
        merged = False
        best = None
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                a, b = pieces[i], pieces[j]
                h = a.hull(b)
                base = a.volume + b.volume
                extra = h.volume - base
                if extra > waste * base + 1e-15:
                    continue
                if any(h.overlaps(o) for o in obstacles):
                    continue
                if any(h.overlaps(p) for k, p in enumerate(pieces) if k not in (i, j)):
                    continue
                if best is None or extra < best[0]:
                    best = (extra, i, j, h)
        if best is not None:
            _, i, j, h = best
            pieces = sorted([p for k, p in enumerate(pieces) if k not in (i, j)] + [h])
            merged = True
    return pieces


def camera_hidden_fragments(
    occluders: Sequence[Occluder],
    camera: Sequence[float],
    workspace: AABB,
    n_slabs: int = DEFAULT_SLABS,
    waste: float = DEFAULT_WASTE,
) -> list[tuple[AABB, frozenset[str]]]:
    """Disjoint fragments covering what one camera cannot see, outside every object box.

    Each occluder's slab boxes minus all object boxes are coalesced
    (:func:`coalesce`), then overlapping occluders' pieces are split into
    fragments labelled with every occluder whose pieces contain them.
    """
    obstacles = [o.box for o in occluders]
    labelled = []
    for occ in sorted(occluders, key=lambda o: o.name):
        pieces = []
        for b in shadow_slab_boxes(occ, camera, workspace, n_slabs):
            pieces.extend(subtract_all(b, obstacles))
        if waste > 0:
            pieces = coalesce(pieces, obstacles, waste)
        labelled.extend((p, frozenset([occ.name])) for p in pieces)
    return overlay(labelled)


def _merge_same_labels(frags: list[tuple[AABB, frozenset]]) -> list[tuple[AABB, frozenset]]:
    """Merge fragments with equal labels that share a full face, to a fixed point.

    Fragments are sorted by (labels, lo, hi); then, again and again, the
    first pair (i, j) in that order that shares a full face becomes one box
    at i. Pairs of different labels never merge, so each label's run is
    merged on its own (:func:`_merge_run`).
    """
    frags = sorted(frags, key=lambda f: (sorted(f[1]), f[0].lo, f[0].hi))
    out: list[tuple[AABB, frozenset]] = []
    start = 0
    while start < len(frags):
        end = start
        while end < len(frags) and frags[end][1] == frags[start][1]:
            end += 1
        labels = frags[start][1]
        out.extend((box, labels) for box in _merge_run([f[0] for f in frags[start:end]]))
        start = end
    return out


def _merge_run(boxes: list[AABB]) -> list[AABB]:
    """Repeatedly merge the first pair (i, j), i < j, sharing a full face, into position i.

    The same result as scanning all pairs again after every merge, faster:
    no pair (a, b) with a < p can merge (p: the scan position), and a merge
    changes only the box it keeps, so only that box's pairs are looked at
    again, earlier partners first (they come first in the order).
    """
    lo, hi = boxes_to_arrays(boxes)
    p = 0
    while p < len(lo):
        m, j = p, _first_partner(lo, hi, p, after=True)
        while j is not None:
            lo, hi = _merged(lo, hi, m, j)  # j > m: the kept box stays at m
            e = _first_partner(lo, hi, m, after=False)
            while e is not None:
                lo, hi = _merged(lo, hi, e, m)
                m, e = e, _first_partner(lo, hi, e, after=False)
            j = _first_partner(lo, hi, m, after=True)
        p = m + 1
    return arrays_to_boxes(lo, hi)


def _merged(lo: np.ndarray, hi: np.ndarray, keep: int, drop: int):
    """Box ``keep`` becomes the union with box ``drop``, which is removed."""
    lo, hi = lo.copy(), hi.copy()
    lo[keep] = np.minimum(lo[keep], lo[drop])
    hi[keep] = np.maximum(hi[keep], hi[drop])
    return np.delete(lo, drop, axis=0), np.delete(hi, drop, axis=0)


def _first_partner(lo: np.ndarray, hi: np.ndarray, m: int, after: bool) -> int | None:
    """The first box after (or before) ``m`` sharing a full face with it (exact), or None."""
    base = m + 1 if after else 0
    cand_lo, cand_hi = (lo[m + 1 :], hi[m + 1 :]) if after else (lo[:m], hi[:m])
    same = (cand_lo == lo[m]) & (cand_hi == hi[m])  # (k, 3)
    hit = np.zeros(len(cand_lo), bool)
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        touch = (cand_lo[:, axis] == hi[m, axis]) | (cand_hi[:, axis] == lo[m, axis])
        hit |= same[:, others].all(axis=1) & touch
    found = np.flatnonzero(hit)
    return int(base + found[0]) if len(found) else None


@dataclass(frozen=True)
class HiddenRegion:
    """A box no camera sees, and why.

    Attributes:
        box: the box [m].
        occluders: objects whose shadow, for some camera, contains it.
        out_of_view: cameras whose view frustum may leave (part of) it out;
            empty when every camera could see it but for the occluders. A
            camera that does not look at a box never names occluders for it.
    """

    box: AABB
    occluders: frozenset[str]
    out_of_view: frozenset[str] = frozenset()


_OBJECT, _CAMERA = "object", "camera"  # label kinds while fragments are combined


def hidden_regions(
    occluders: Sequence[Occluder],
    cameras: Sequence[Sequence[float]],
    workspace: AABB,
    n_slabs: int = DEFAULT_SLABS,
    waste: float = DEFAULT_WASTE,
    out_of_view: Sequence[tuple[str, Sequence[AABB]]] | None = None,
) -> list[HiddenRegion]:
    """What no camera sees: for every camera, hidden by an object or outside its view.

    A camera misses the union of its objects' shadows (:func:`camera_hidden_fragments`)
    and, when ``out_of_view`` is given, the boxes outside its view frustum;
    a point is hidden when every camera misses it, so the result is the
    intersection over cameras of those unions, outside every object box.

    Args:
        occluders: the detected objects as occluders.
        cameras: camera positions [m], at least one.
        workspace: workspace box [m].
        n_slabs: height slabs per object shadow.
        waste: allowed extra volume when coalescing an object's pieces
            (0 disables coalescing), as a share of the merged pieces' volume.
        out_of_view: per camera, in the order of ``cameras``: its name and the
            boxes covering the workspace outside its frustum; None: every
            camera sees the whole workspace.

    Returns:
        Regions with disjoint interiors, sorted by (lo, hi).
    """
    if not cameras:
        raise GeometryError("hidden_regions needs at least one camera", cameras)
    if out_of_view is not None and len(out_of_view) != len(cameras):
        raise GeometryError(
            f"out_of_view has {len(out_of_view)} entries for {len(cameras)} cameras", out_of_view
        )
    views = out_of_view or [("", ())] * len(cameras)
    obstacles = [o.box for o in occluders]
    frags = None
    for cam, (name, unseen) in zip(cameras, views, strict=True):
        mine = [
            (box, frozenset((_OBJECT, n) for n in labels))
            for box, labels in (
                camera_hidden_fragments(occluders, cam, workspace, n_slabs, waste)
                if occluders
                else []
            )
        ]
        if unseen:  # where the camera does not look, that is the reason, not the objects
            mine = [(p, labels) for box, labels in mine for p in subtract_all(box, unseen)]
            label = frozenset([(_CAMERA, name)])
            mine += [(p, label) for b in unseen for p in subtract_all(b, obstacles)]
        frags = mine if frags is None else _intersect(frags, mine)
    regions = []
    for box, labels in _merge_same_labels(frags):
        occ = frozenset(n for k, n in labels if k == _OBJECT)
        regions.append(HiddenRegion(box, occ, frozenset(n for k, n in labels if k == _CAMERA)))
    return sorted(regions, key=lambda r: (r.box.lo, r.box.hi))


def _intersect(a: list, b: list) -> list:
    """Pairwise intersections of two fragment lists, labels united."""
    out = []
    for box_a, la in a:
        for box_b, lb in b:
            inter = box_a.intersection(box_b)
            if inter is not None:
                out.append((inter, la | lb))
    return out


def hidden_fragments(
    occluders: Sequence[Occluder],
    cameras: Sequence[Sequence[float]],
    workspace: AABB,
    n_slabs: int = DEFAULT_SLABS,
    waste: float = DEFAULT_WASTE,
) -> list[tuple[AABB, frozenset[str]]]:
    """Shadow fragments hidden by objects from every camera, outside every object box.

    :func:`hidden_regions` for cameras that see the whole workspace, as
    ``(box, occluders)`` pairs: disjoint interiors, each with the set of
    objects that hide it from some camera, sorted by (lo, hi).
    """
    return [
        (r.box, r.occluders) for r in hidden_regions(occluders, cameras, workspace, n_slabs, waste)
    ]


def points_hidden(
    points: np.ndarray, camera: Sequence[float], objects: Sequence[ObjectSpec]
) -> np.ndarray:
    """Exact ray test: is the segment from each point to the camera blocked by an object?

    Uses the objects' true (yaw-rotated) boxes, independent of the shadow
    construction, so it can check it.

    Args:
        points: shape (n, 3) [m].
        camera: camera position [m].
        objects: the occluders.

    Returns:
        bool array (n,): True when the closed segment meets some object box.
    """
    p = np.asarray(points, float).reshape(-1, 3)
    c = np.asarray(camera, float)
    hidden = np.zeros(len(p), bool)
    for o in objects:
        cy, sy = np.cos(o.yaw), np.sin(o.yaw)
        rot = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        a = (p - np.asarray(o.pos)) @ rot  # local start points (n, 3)
        b = (c - np.asarray(o.pos)) @ rot  # local camera (3,)
        d = b - a
        h = o.half_extents
        t0 = np.zeros(len(p))
        t1 = np.ones(len(p))
        ok = np.ones(len(p), bool)
        for i in range(3):
            di = d[:, i]
            par = np.abs(di) < 1e-15
            ok &= ~par | (np.abs(a[:, i]) <= h[i])
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = (-h[i] - a[:, i]) / di
                tb = (h[i] - a[:, i]) / di
            lo = np.where(par, -np.inf, np.minimum(ta, tb))
            hi = np.where(par, np.inf, np.maximum(ta, tb))
            t0 = np.maximum(t0, lo)
            t1 = np.minimum(t1, hi)
        hidden |= ok & (t0 <= t1)
    return hidden


def shadow_tightness(
    shadow_boxes: Sequence[AABB],
    objects: Sequence[ObjectSpec],
    cameras: Sequence[Sequence[float]],
    n_samples: int = 4000,
    seed: int = 0,
) -> float:
    """Share of shadow volume that is really hidden from every camera (Monte Carlo).

    Samples points uniformly by volume over the shadow boxes and ray-tests
    them against the objects' true boxes.

    Returns:
        A fraction in [0, 1]; 1.0 when there is no shadow volume.
    """
    vols = np.array([b.volume for b in shadow_boxes])
    if len(vols) == 0 or vols.sum() <= 0:
        return 1.0
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(vols), size=n_samples, p=vols / vols.sum())
    lo = np.array([shadow_boxes[i].lo for i in idx])
    hi = np.array([shadow_boxes[i].hi for i in idx])
    pts = lo + rng.random((n_samples, 3)) * (hi - lo)
    hidden = np.ones(n_samples, bool)
    for cam in cameras:
        hidden &= points_hidden(pts, cam, objects)
    return float(hidden.mean())
