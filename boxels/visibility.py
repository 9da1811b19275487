"""View corridors and the planner-facing facts ``blocks_view_at``, ``boxel_fits``, ``on_surface``.

The view corridor from a camera at ``c`` to a region box ``r`` is the convex
hull of ``c`` and ``r``: every sightline from the camera to a point of ``r``
lies in it, so an object whose box does not meet the corridor can never
block the view of ``r``. The corridor-box test is exact: both are convex
polytopes, so they are disjoint iff some axis separates them, and the
candidate axes are the face normals of both and the cross products of their
edge directions. The box's normals and edges are the coordinate axes; the
corridor's edges are the axes and the 8 directions ``corner - c``, and its
faces through ``c`` are spanned by one axis and one such direction. So the
3 axes plus the 24 products ``e_i x (corner_j - c)`` suffice.

"Intersects" means a positive-volume intersection (projections overlap by
more than ``1e-9`` m on every candidate axis); touching along a face does
not count.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from boxels.boxel import Boxel, BoxelKind
from boxels.geometry import AABB
from boxels.scene import ObjectSpec

__all__ = [
    "SEPARATION_TOL",
    "corridor_axes",
    "corridor_intersects",
    "corridors_intersect",
    "blocks_view_facts",
    "boxel_fits",
    "on_surface",
]

SEPARATION_TOL = 1e-9  # [m]
_EYE = np.eye(3)
_CORNER_HI = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], dtype=bool)


def corridor_axes(camera: Sequence[float], region: AABB) -> np.ndarray:
    """The 27 candidate separating axes of the corridor hull(camera, region) vs boxes: (27, 3)."""
    d = region.corners() - np.asarray(camera, float)  # (8, 3)
    zero = np.zeros(len(d))
    ex = np.stack([zero, -d[:, 2], d[:, 1]], axis=1)  # e_x x d
    ey = np.stack([d[:, 2], zero, -d[:, 0]], axis=1)  # e_y x d
    ez = np.stack([-d[:, 1], d[:, 0], zero], axis=1)  # e_z x d
    return np.vstack([_EYE, ex, ey, ez])


def corridor_intersects(
    camera: Sequence[float], region: AABB, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Which boxes meet the view corridor from ``camera`` to ``region`` (exact SAT).

    Args:
        camera: camera position [m], shape (3,).
        region: the viewed region [m].
        lo, hi: candidate boxes, shape (n, 3) [m].

    Returns:
        bool (n,): True when box i and the corridor share positive volume.
    """
    lo = np.asarray(lo, float).reshape(-1, 3)
    hi = np.asarray(hi, float).reshape(-1, 3)
    if len(lo) == 0:
        return np.zeros(0, bool)
    axes = corridor_axes(camera, region)  # (27, 3)
    verts = np.vstack([region.corners(), np.asarray(camera, float)[None]])  # (9, 3)
    proj = verts @ axes.T  # (9, 27)
    h_min, h_max = proj.min(axis=0), proj.max(axis=0)
    centre = (lo + hi) / 2.0
    half = (hi - lo) / 2.0
    c_proj = centre @ axes.T  # (n, 27)
    radius = half @ np.abs(axes).T  # (n, 27)
    norms = np.linalg.norm(axes, axis=1)
    tol = SEPARATION_TOL * np.where(norms > 0, norms, 1.0)
    degenerate = norms < 1e-12  # e.g. an axis parallel to a direction: no information
    separated = ((c_proj + radius <= h_min + tol) | (c_proj - radius >= h_max - tol)) & ~degenerate
    return ~separated.any(axis=1)


def corridors_intersect(
    camera: Sequence[float],
    region_lo: np.ndarray,
    region_hi: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    chunk: int = 64,
) -> np.ndarray:
    """:func:`corridor_intersects` for many regions at once (same arithmetic, same answers).

    Args:
        camera: camera position [m], shape (3,).
        region_lo, region_hi: the viewed regions, shape (S, 3) [m].
        lo, hi: candidate boxes, shape (n, 3) [m].
        chunk: regions per numpy batch (bounds memory at ``chunk * n * 27`` floats).

    Returns:
        bool (S, n): True when box j and the corridor to region k share positive volume.
    """
    cam = np.asarray(camera, float)
    r_lo = np.asarray(region_lo, float).reshape(-1, 3)
    r_hi = np.asarray(region_hi, float).reshape(-1, 3)
    lo = np.asarray(lo, float).reshape(-1, 3)
    hi = np.asarray(hi, float).reshape(-1, 3)
    out = np.zeros((len(r_lo), len(lo)), bool)
    if len(lo) == 0 or len(r_lo) == 0:
        return out
    centre = (lo + hi) / 2.0
    half = (hi - lo) / 2.0
    for s in range(0, len(r_lo), chunk):
        corners = np.where(_CORNER_HI[None], r_hi[s : s + chunk, None], r_lo[s : s + chunk, None])
        m = len(corners)
        d = corners - cam  # (m, 8, 3)
        zero = np.zeros(d.shape[:2])
        ex = np.stack([zero, -d[..., 2], d[..., 1]], axis=2)
        ey = np.stack([d[..., 2], zero, -d[..., 0]], axis=2)
        ez = np.stack([-d[..., 1], d[..., 0], zero], axis=2)
        axes = np.concatenate([np.broadcast_to(_EYE, (m, 3, 3)), ex, ey, ez], axis=1)  # (m, 27, 3)
        axes_t = np.ascontiguousarray(axes.transpose(0, 2, 1))  # (m, 3, 27)
        verts = np.concatenate([corners, np.broadcast_to(cam, (m, 1, 3))], axis=1)  # (m, 9, 3)
        proj = verts @ axes_t  # (m, 9, 27)
        h_min, h_max = proj.min(axis=1), proj.max(axis=1)  # (m, 27)
        c_proj = np.matmul(centre[None], axes_t)  # (m, n, 27)
        radius = np.matmul(half[None], np.abs(axes_t))  # (m, n, 27)
        norms = np.linalg.norm(axes, axis=2)  # (m, 27)
        tol = SEPARATION_TOL * np.where(norms > 0, norms, 1.0)
        degenerate = norms < 1e-12
        separated = (
            (c_proj + radius <= (h_min + tol)[:, None])
            | (c_proj - radius >= (h_max - tol)[:, None])
        ) & ~degenerate[:, None]
        out[s : s + chunk] = ~separated.any(axis=2)
    return out


def blocks_view_facts(
    boxels: Sequence[Boxel],
    objects: Sequence[ObjectSpec],
    cameras: Sequence[Sequence[float]],
    table_height: float | None = None,
    camera_names: Sequence[str] | None = None,
) -> list[tuple[str, str, str]]:
    """All ``(object, boxel_id, shadow_id)`` triples: o at b blocks the view of shadow r.

    Rule. Each shadow ``r`` gets one *designated* camera: among the cameras
    that look at ``r`` (not in its ``out_of_view``; all cameras when none
    does), the one whose corridor to ``r`` meets the fewest object boxels
    (ties: the first camera).
    The facts say what must be clear for that camera to see all of ``r``:

    * ``(o, object boxel of o, r)`` for every object ``o`` that is one of
      ``r``'s occluders or whose object boxel meets the designated corridor;
    * ``(o, b, r)`` for every movable object ``o`` and every free-space boxel
      ``b`` where ``o`` could meet the designated corridor. With
      ``table_height`` given, an object set down in a free cell that rests on
      the table occupies the cell's footprint up to its own height, so that
      box is tested (a low cube in a tall cell under the sightlines does not
      block; a tall object in a low cell is tested up to its top, where the
      free cells stacked on the cell hold it); other cells are tested whole.

    So "no fact holds" implies the designated camera sees ``r``: sound (never
    optimistic) for any number of cameras, for every shadow some camera looks
    at. A shadow whose ``out_of_view`` lists every camera cannot be seen
    whatever is moved; its facts say nothing about that, so whoever plans
    to look into it must check ``out_of_view`` first. With one camera this is exactly
    "blocked by some object in the corridor". With several cameras it is
    stricter than "blocked for every camera", which a flat fact list cannot
    express (that would need an AND over cameras of ORs over blockers).

    Args:
        boxels: the partition's boxels.
        objects: the detected objects (``movable`` and ``size`` are read).
        cameras: camera positions [m].
        table_height: table top [m]; None tests free cells whole.
        camera_names: the cameras' names, in the order of ``cameras``, to
            match shadows' ``out_of_view``; None: every camera looks everywhere.

    Returns:
        Sorted, duplicate-free triples.
    """
    obj_boxels = [b for b in boxels if b.kind is BoxelKind.OBJECT]
    free = [b for b in boxels if b.kind is BoxelKind.FREE_SPACE]
    shadows = [b for b in boxels if b.kind is BoxelKind.SHADOW]
    o_lo = np.array([b.box.lo for b in obj_boxels]).reshape(-1, 3)
    o_hi = np.array([b.box.hi for b in obj_boxels]).reshape(-1, 3)
    f_lo = np.array([b.box.lo for b in free]).reshape(-1, 3)
    f_hi = np.array([b.box.hi for b in free]).reshape(-1, 3)
    # per movable height, the part of each free cell an object of that height can occupy
    by_height: dict[float, list[str]] = {}
    for o in objects:
        if o.movable:
            by_height.setdefault(
                float(o.size[2]) if table_height is not None else np.inf, []
            ).append(o.name)
    reach = {}
    for h in by_height:
        top = f_hi.copy()
        if np.isfinite(h) and len(free):
            on_table = np.abs(f_lo[:, 2] - table_height) <= 1e-9
            # exactly the height the mover fills: below a tall cell's top, or above a low
            # cell's top when the free cells stacked on it hold the rest of the object
            top[on_table, 2] = table_height + h
        reach[h] = top
    if not shadows:
        return []
    s_lo = np.array([r.box.lo for r in shadows])
    s_hi = np.array([r.box.hi for r in shadows])
    # every camera's corridor to every shadow against every object boxel at once: (cams, S, n)
    cams = [np.asarray(c, float) for c in cameras]
    obj_hits = np.stack([corridors_intersect(c, s_lo, s_hi, o_lo, o_hi) for c in cams])
    counts = obj_hits.sum(axis=2)  # (cams, S)
    names = camera_names or [None] * len(cams)
    if len(names) != len(cams):
        raise ValueError(f"camera_names: need one name per camera ({len(cams)}), got {len(names)}")
    designated = np.empty(len(shadows), int)
    for k, r in enumerate(shadows):
        looking = [i for i, name in enumerate(names) if name not in r.out_of_view]
        cand = looking or list(range(len(cams)))
        designated[k] = min(cand, key=lambda i: counts[i, k])  # ties: the first camera
    facts: set[tuple[str, str, str]] = set()
    obj_names = [b.object for b in obj_boxels]
    for k, r in enumerate(shadows):
        hit = obj_hits[designated[k], k]
        blockers = set(r.occluders)
        blockers.update(obj_names[j] for j in np.flatnonzero(hit))
        facts.update((b.object, b.id, r.id) for b in obj_boxels if b.object in blockers)
    free_ids = [b.id for b in free]
    shadow_ids = [r.id for r in shadows]
    # a cell whose tested part is the whole cell for every mover (off the table, or as
    # tall as every mover's height exactly) is tested once per camera, not once per height
    whole = np.ones(len(free), bool)
    for top in reach.values():
        whole &= top[:, 2] == f_hi[:, 2]
    part = ~whole
    for i, cam in enumerate(cams):
        rows = np.flatnonzero(designated == i)
        if not len(rows) or not len(free):
            continue
        meets_whole = corridors_intersect(cam, s_lo[rows], s_hi[rows], f_lo[whole], f_hi[whole])
        for h, movers in by_height.items():
            meets = np.zeros((len(rows), len(free)), bool)
            meets[:, whole] = meets_whole
            if part.any():
                meets[:, part] = corridors_intersect(
                    cam, s_lo[rows], s_hi[rows], f_lo[part], reach[h][part]
                )
            ks, js = np.nonzero(meets)
            rids = [shadow_ids[k] for k in rows[ks].tolist()]
            bids = [free_ids[j] for j in js.tolist()]
            for o in movers:
                facts.update(zip(itertools.repeat(o), bids, rids))
    return sorted(facts)


def on_surface(box: AABB, table_height: float, tol: float = 1e-9) -> bool:
    """True when the box's bottom lies at table height (within ``tol`` [m])."""
    return abs(box.lo[2] - table_height) <= tol


def boxel_fits(obj: ObjectSpec, box: AABB, table_height: float, tol: float = 1e-9) -> bool:
    """Whether ``obj`` can be set down inside ``box`` on the table.

    True when the box rests on the table and admits the object's footprint at
    yaw 0 or 90 degrees (``size[0] x size[1]`` or swapped, within the box's
    x/y extents) and its height ``size[2]``.
    """
    if not on_surface(box, table_height, tol):
        return False
    bx, by, bz = box.size
    sx, sy, sz = obj.size
    fits_xy = (sx <= bx + tol and sy <= by + tol) or (sy <= bx + tol and sx <= by + tol)
    return bool(fits_xy and sz <= bz + tol)
