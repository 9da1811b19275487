"""Free space: an adaptive octree with exact leaves, the face merge, a uniform grid.

Both strategies return cells as ``(lo, hi)`` arrays of shape (n, 3) [m] that,
together with the occupied boxes, tile the workspace exactly (disjoint
interiors, union = workspace): cells are only ever produced by halving a
cell, by subtracting an occupied box from it, by merging cells whose union
is a box, or (optionally, :func:`maximal_recover`) by re-covering the same
union with other boxes on the grid of the cells' own coordinates.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from boxels.errors import GeometryError
from boxels.geometry import (
    AABB,
    boxes_to_arrays,
    merge_shared_faces,
    subtract_box_from_cells,
    subtract_pairs,
)

__all__ = [
    "FreeSpaceStats",
    "octree_free_cells",
    "uniform_free_cells",
    "exact_remainder",
    "leaf_remainder",
    "best_merge",
    "maximal_recover",
    "AXIS_ORDERS",
    "REMAINDER_ORDERS",
    "LEAF_RULES",
    "octree_leaf_cells_estimate",
    "uniform_cell_count",
]


@dataclass(frozen=True)
class FreeSpaceStats:
    """What building the free space cost.

    Attributes:
        levels: octree levels visited (1 for the uniform grid).
        raw_cells: free cells before merging.
        merge_rounds: merge rounds run (the last merged nothing); 0 if not merged.
    """

    levels: int
    raw_cells: int
    merge_rounds: int


def _check_leaf(leaf: float) -> float:
    if (
        isinstance(leaf, bool)
        or not isinstance(leaf, (int, float))
        or not math.isfinite(leaf)
        or leaf <= 0
    ):
        raise GeometryError(f"leaf size must be a finite number > 0 m, got {leaf!r}", leaf)
    return float(leaf)


def exact_remainder(lo: np.ndarray, hi: np.ndarray, occ_lo: np.ndarray, occ_hi: np.ndarray):
    """Cells minus every occupied box, as cells with disjoint interiors.

    Args:
        lo, hi: cells, shape (n, 3) [m].
        occ_lo, occ_hi: occupied boxes, shape (k, 3) [m].

    Returns:
        ``(lo, hi)`` of the free pieces.
    """
    for j in range(len(occ_lo)):
        if len(lo) == 0:
            break
        lo, hi = subtract_box_from_cells(lo, hi, occ_lo[j], occ_hi[j])
    return lo, hi


def _split_octants(lo: np.ndarray, hi: np.ndarray):
    mid = (lo + hi) / 2.0
    n = len(lo)
    clo = np.empty((n, 8, 3))
    chi = np.empty((n, 8, 3))
    for k in range(8):
        for axis, bit in enumerate(((k >> 2) & 1, (k >> 1) & 1, k & 1)):
            clo[:, k, axis] = mid[:, axis] if bit else lo[:, axis]
            chi[:, k, axis] = hi[:, axis] if bit else mid[:, axis]
    return clo.reshape(-1, 3), chi.reshape(-1, 3)


def _intersection_volumes(lo, hi, occ_lo, occ_hi) -> np.ndarray:
    """Volume [m^3] of each cell's intersection with each occupied box: (n, k)."""
    out = np.empty((len(lo), len(occ_lo)))
    for j in range(len(occ_lo)):
        d = np.minimum(hi, occ_hi[j]) - np.maximum(lo, occ_lo[j])
        np.maximum(d, 0.0, out=d)
        out[:, j] = d[:, 0] * d[:, 1] * d[:, 2]
    return out


def _covered_exactly(lo, hi, hits, occ_lo, occ_hi) -> np.ndarray:
    """Which cells the occupied boxes they hit cover completely (exact box difference): bool (n,)."""
    plo, phi, owner = lo, hi, np.arange(len(lo))
    for j in np.flatnonzero(hits.any(axis=0)):
        plo, phi, src = subtract_box_from_cells(plo, phi, occ_lo[j], occ_hi[j], return_index=True)
        owner = owner[src]
        if not len(plo):
            break
    covered = np.ones(len(lo), bool)
    covered[owner] = False
    return covered


def _drop_covered(lo, hi, ivol, occ_lo, occ_hi):
    """Drop cells covered by the union of the occupied boxes (disjoint, so volumes add)."""
    cvol = np.prod(hi - lo, axis=1)
    cand = np.flatnonzero(ivol.sum(axis=1) >= cvol * (1.0 - 1e-9))
    if len(cand) == 0:
        return lo, hi, ivol
    single = (ivol[cand] > 0).sum(axis=1) == 1  # inside one box: no need to check exactly
    drop = np.zeros(len(lo), bool)
    drop[cand[single]] = True
    multi = cand[~single]
    if len(multi):
        drop[multi] = _covered_exactly(lo[multi], hi[multi], ivol[multi] > 0, occ_lo, occ_hi)
    keep = ~drop
    return lo[keep], hi[keep], ivol[keep]


def _pair_volumes(lo, hi, cell, box, occ_lo, occ_hi) -> np.ndarray:
    """Intersection volume [m^3] of cell ``cell[i]`` with box ``box[i]``, for each pair i."""
    d = np.minimum(hi[cell], occ_hi[box]) - np.maximum(lo[cell], occ_lo[box])
    np.maximum(d, 0.0, out=d)
    return d[:, 0] * d[:, 1] * d[:, 2]


def octree_free_cells(
    workspace: AABB,
    occupied: Sequence[AABB],
    leaf: float,
    merge: bool = True,
    maximal: bool = False,
    leaf_rule: str = "smallest",
) -> tuple[np.ndarray, np.ndarray, FreeSpaceStats]:
    """Free cells of the workspace by an adaptive octree, then merged.

    From one cell spanning the workspace: a cell overlapping no occupied box
    is free; a cell covered by the occupied boxes is dropped; any other cell
    larger than the leaf splits into its 8 octants; a cell at leaf size keeps
    its exact free remainder (box difference). Free cells are then merged
    across exactly shared full faces until a round merges nothing.

    "Larger than the leaf" is read per ``leaf_rule``: ``"smallest"`` (the
    default) splits a cell only while every side exceeds the leaf, so the
    leaf is a true minimum boxel size (no octant is thinner than half the
    leaf); ``"largest"`` splits while any side exceeds it, which on a flat
    workspace keeps halving the already-thin side and leaves more, thinner
    cells (the rule of boxel-tamp <= 0.1.0; kept for comparison).

    Greedy merging depends on how the remainders were sliced and in which
    order the axes are swept, so the merge runs on the remainders sliced x,
    y, z (all 6 sweep orders, :func:`best_merge`) and on those sliced in each
    other order of :data:`REMAINDER_ORDERS` (swept in that same order); the
    fewest cells win, the first on ties. Every candidate tiles the same free
    space and is merged to a fixed point, so the result is too.

    Each cell carries the list of occupied boxes its parent overlapped (a
    child can only overlap those), so a level costs O(cells), not
    O(cells x boxes): a 1 mm leaf stays a matter of seconds.

    Args:
        workspace: the workspace [m].
        occupied: object and shadow boxes [m] (disjoint interiors).
        leaf: leaf size [m] (> 0).
        merge: merge free cells (the partition always does).
        maximal: after the merge, re-cover the free space with greedy
            maximal boxes when that is fewer (:func:`maximal_recover`).

    Returns:
        ``(lo, hi, stats)`` with cells of shape (n, 3) [m].
    """
    leaf = _check_leaf(leaf)
    if leaf_rule not in LEAF_RULES:
        raise GeometryError(
            f"unknown leaf rule {leaf_rule!r}; allowed: {', '.join(LEAF_RULES)}", leaf_rule
        )
    side = np.min if leaf_rule == "smallest" else np.max
    occ_lo, occ_hi = boxes_to_arrays(list(occupied))
    k = len(occ_lo)
    lo = np.array([workspace.lo], float)
    hi = np.array([workspace.hi], float)
    pc = np.zeros(k, np.int64)  # pairs (cell, box) still to test
    pb = np.arange(k, dtype=np.int64)
    free_lo, free_hi = [], []
    # leaf cells keeping an exact remainder, with their (cell, box) pairs
    leaf_lo, leaf_hi, leaf_pc, leaf_pb = [], [], [], []
    n_leaf = 0
    levels = 0
    while len(lo):
        levels += 1
        n = len(lo)
        pv = _pair_volumes(lo, hi, pc, pb, occ_lo, occ_hi)
        pos = pv > 0
        pc, pb, pv = pc[pos], pb[pos], pv[pos]
        nhit = np.bincount(pc, minlength=n)
        free = nhit == 0
        free_lo.append(lo[free])
        free_hi.append(hi[free])
        # covered by the union of the boxes it meets (disjoint boxes: volumes add)
        cvol = np.prod(hi - lo, axis=1)
        covered = ~free & (np.bincount(pc, weights=pv, minlength=n) >= cvol * (1.0 - 1e-9))
        multi = np.flatnonzero(covered & (nhit > 1))
        if len(multi):
            sel = np.isin(pc, multi)
            covered[multi] = _covered_exactly_pairs(lo, hi, multi, pc[sel], pb[sel], occ_lo, occ_hi)
        live = ~free & ~covered
        at_leaf = live & (side(hi - lo, axis=1) <= leaf)
        if at_leaf.any():
            leaf_lo.append(lo[at_leaf])
            leaf_hi.append(hi[at_leaf])
            leaf_id = np.cumsum(at_leaf) - 1 + n_leaf
            mine = at_leaf[pc]
            leaf_pc.append(leaf_id[pc[mine]])
            leaf_pb.append(pb[mine])
            n_leaf += int(at_leaf.sum())
        split = live & ~at_leaf
        # renumber the cells that split; their children inherit their pairs
        new_id = np.full(n, -1, np.int64)
        new_id[split] = np.arange(int(split.sum()))
        keep = split[pc]
        pc, pb = new_id[pc[keep]], pb[keep]
        lo, hi = _split_octants(lo[split], hi[split])
        pc = (pc[:, None] * 8 + np.arange(8)[None, :]).reshape(-1)
        pb = np.repeat(pb, 8)
    whole_lo = np.concatenate(free_lo) if free_lo else np.zeros((0, 3))
    whole_hi = np.concatenate(free_hi) if free_hi else np.zeros((0, 3))

    leaves = bool(leaf_lo)
    if leaves:
        leaf_lo, leaf_hi = np.concatenate(leaf_lo), np.concatenate(leaf_hi)
        leaf_pc, leaf_pb = np.concatenate(leaf_pc), np.concatenate(leaf_pb)

        orders = REMAINDER_ORDERS if merge else REMAINDER_ORDERS[:1]
        pieces = _paired_remainders(leaf_lo, leaf_hi, leaf_pc, leaf_pb, occ_lo, occ_hi, orders)
        remainders = dict(zip(orders, pieces, strict=True))

    def cells_for(order):
        if not leaves:
            return whole_lo, whole_hi
        rlo, rhi = remainders[order]
        return np.concatenate([whole_lo, rlo]), np.concatenate([whole_hi, rhi])

    flo, fhi = cells_for(REMAINDER_ORDERS[0])
    raw = len(flo)
    rounds = 0
    if merge and raw:
        flo, fhi, rounds = best_merge(flo, fhi)
        for order in REMAINDER_ORDERS[1:] if leaves else ():
            res = merge_shared_faces(*cells_for(order), axis_order=order)
            if len(res[0]) < len(flo):
                flo, fhi, rounds = res
        if maximal:
            flo, fhi = maximal_recover(flo, fhi)
            order = np.lexsort((fhi[:, 2], fhi[:, 1], fhi[:, 0], flo[:, 2], flo[:, 1], flo[:, 0]))
            flo, fhi = flo[order], fhi[order]
    return flo, fhi, FreeSpaceStats(levels=levels, raw_cells=raw, merge_rounds=rounds)


def leaf_remainder(lo, hi, occ_lo, occ_hi, axis_order=(0, 1, 2)):
    """Exact free remainder of cells minus boxes, slicing the axes in ``axis_order``.

    Like :func:`exact_remainder`, but each subtraction cuts along
    ``axis_order`` (a permutation of 0, 1, 2) instead of x, y, z: the union
    of the pieces is the same for every order, their shapes are not.

    Args:
        lo, hi: cells, shape (n, 3) [m].
        occ_lo, occ_hi: boxes to remove, shape (k, 3) [m].
        axis_order: slicing order.

    Returns:
        ``(lo, hi)`` of the free pieces.
    """
    order = list(axis_order)
    inv = np.argsort(order)
    plo, phi = exact_remainder(lo[:, order], hi[:, order], occ_lo[:, order], occ_hi[:, order])
    return plo[:, inv], phi[:, inv]


def _paired_remainders(lo, hi, pc, pb, occ_lo, occ_hi, axis_orders):
    """The pieces :func:`leaf_remainder` gives in each of ``axis_orders``, from every overlap.

    ``(pc[i], pb[i])`` lists every (cell, box) pair that overlaps. Each cell is
    cut by its own boxes in index order, as :func:`leaf_remainder` cuts it (a
    box that misses a cell cannot cut it or its pieces), every slicing order
    at once (the cells and boxes stacked once per order, axes permuted); see
    :func:`_cut_by_pairs`. Same pieces, in another order; the face merge sorts
    its input, so the partition is the same.

    Returns:
        One ``(lo, hi)`` of pieces per order.
    """
    n, k = len(lo), len(occ_lo)
    perms = [list(order) for order in axis_orders]
    plo, phi, owner = _cut_by_pairs(
        np.concatenate([lo[:, p] for p in perms]),
        np.concatenate([hi[:, p] for p in perms]),
        np.concatenate([pc + q * n for q in range(len(perms))]),
        np.concatenate([pb + q * k for q in range(len(perms))]),
        np.concatenate([occ_lo[:, p] for p in perms]),
        np.concatenate([occ_hi[:, p] for p in perms]),
    )
    which = owner // n if n else owner
    out = []
    for q, p in enumerate(perms):
        inv = np.argsort(p)
        mine = which == q
        out.append((plo[mine][:, inv], phi[mine][:, inv]))
    return out


def _cut_by_pairs(lo, hi, pc, pb, occ_lo, occ_hi):
    """Cells minus their paired boxes (cell ``pc[i]`` meets box ``pb[i]``), each in box order.

    Round ``r`` cuts every piece by the ``r``-th box of its cell, all cells at
    once, so the cost is a few vectorised rounds (the most boxes one cell
    meets), not one pass over every piece per box.

    Returns:
        ``(lo, hi, owner)``: the pieces and, for each, the index of its cell.
    """
    srt = np.lexsort((pb, pc))  # pairs by cell, then box index
    pc, pb = pc[srt], pb[srt]
    nbox = np.bincount(pc, minlength=len(lo))
    first = np.searchsorted(pc, np.arange(len(lo)))  # each cell's first pair
    done = nbox == 0
    out_lo, out_hi, out_own = [lo[done]], [hi[done]], [np.flatnonzero(done)]
    owner = np.flatnonzero(~done)
    plo, phi = lo[owner], hi[owner]
    r = 0
    while len(owner):
        box = pb[first[owner] + r]
        plo, phi, src = subtract_pairs(plo, phi, occ_lo[box], occ_hi[box])
        owner = owner[src]
        r += 1
        last = nbox[owner] <= r
        out_lo.append(plo[last])
        out_hi.append(phi[last])
        out_own.append(owner[last])
        more = ~last
        plo, phi, owner = plo[more], phi[more], owner[more]
    return np.concatenate(out_lo), np.concatenate(out_hi), np.concatenate(out_own)


def _covered_exactly_pairs(lo, hi, cells, pc, pb, occ_lo, occ_hi) -> np.ndarray:
    """For each of ``cells``: do its paired boxes cover it completely (exact)? bool (len(cells),)."""
    sel = np.isin(pc, cells)
    local = np.full(len(lo), -1, np.int64)
    local[cells] = np.arange(len(cells))
    _, _, owner = _cut_by_pairs(lo[cells], hi[cells], local[pc[sel]], pb[sel], occ_lo, occ_hi)
    left = np.zeros(len(cells), bool)
    left[owner] = True
    return ~left


AXIS_ORDERS = tuple(itertools.permutations(range(3)))
# Slicing orders tried for the leaves' exact remainders: every order that does
# not cut the vertical axis first (a vertical-first cut leaves thin caps under
# the octree's horizontal planes, which merge with nothing; measured: never fewer).
LEAF_RULES = ("smallest", "largest")  # which cell side is compared with the leaf
REMAINDER_ORDERS = tuple(o for o in AXIS_ORDERS if o[0] != 2)


def best_merge(lo: np.ndarray, hi: np.ndarray):
    """Face-merge to a fixed point under each of the 6 axis orders; keep the fewest cells.

    Greedy merging depends on the order in which axes are swept; trying all
    six is cheap (vectorised) and deterministic (ties keep the first order).

    Returns:
        ``(lo, hi, rounds)`` as :func:`boxels.geometry.merge_shared_faces`.
    """
    best = None
    for order in AXIS_ORDERS:
        res = merge_shared_faces(lo, hi, axis_order=order)
        if best is None or len(res[0]) < len(best[0]):
            best = res
    return best


def maximal_recover(lo: np.ndarray, hi: np.ndarray):
    """Re-cover a free space with greedily grown maximal boxes, if that gives fewer cells.

    The cells' coordinates define a grid in which every cell is a block of
    grid cells. Seeds are taken in grid order; each box grows as far as the
    free, unclaimed grid cells allow along one axis, then the second, then
    the third. All 6 axis orders are tried and the fewest boxes kept (then
    face-merged to a fixed point); the input is returned if nothing is
    fewer. The union is unchanged, so the result still tiles the free space.

    Args:
        lo, hi: free cells with disjoint interiors, shape (n, 3) [m].

    Returns:
        ``(lo, hi)`` of the new cells.
    """
    if len(lo) < 2:
        return lo, hi
    axes = [np.unique(np.concatenate([lo[:, a], hi[:, a]])) for a in range(3)]
    shape = tuple(len(x) - 1 for x in axes)
    free = np.zeros(shape, bool)
    ilo = [np.searchsorted(axes[a], lo[:, a]) for a in range(3)]
    ihi = [np.searchsorted(axes[a], hi[:, a]) for a in range(3)]
    for c in range(len(lo)):
        free[ilo[0][c] : ihi[0][c], ilo[1][c] : ihi[1][c], ilo[2][c] : ihi[2][c]] = True
    best = (lo, hi)
    for order in AXIS_ORDERS:
        boxes = _grow_boxes(free.copy(), order)
        if len(boxes) < len(best[0]):
            b = np.array(boxes)  # (m, 2, 3) grid indices
            blo = np.stack([axes[a][b[:, 0, a]] for a in range(3)], axis=1)
            bhi = np.stack([axes[a][b[:, 1, a]] for a in range(3)], axis=1)
            best = (blo, bhi)
    if best[0] is lo:
        return lo, hi
    mlo, mhi, _ = merge_shared_faces(*best)
    return mlo, mhi


def _grow_boxes(free: np.ndarray, order: tuple[int, ...]) -> list:
    """Greedy maximal boxes over a boolean grid (consumed), growing axes in ``order``."""
    out = []
    perm = np.transpose(free, order[::-1])  # seeds in order: last grown axis slowest
    while True:
        idx = np.argwhere(perm)
        if not len(idx):
            break
        seed = idx[0][::-1]  # back to (order[0], order[1], order[2]) positions
        start = [0, 0, 0]
        for pos, a in enumerate(order):
            start[a] = int(seed[pos])
        end = [s + 1 for s in start]
        for a in order:
            while end[a] < free.shape[a]:
                sl = [slice(start[i], end[i]) for i in range(3)]
                sl[a] = slice(end[a], end[a] + 1)
                if not free[tuple(sl)].all():
                    break
                end[a] += 1
        free[start[0] : end[0], start[1] : end[1], start[2] : end[2]] = False
        out.append((start, end))
    return out


def uniform_free_cells(
    workspace: AABB, occupied: Sequence[AABB], cell: float
) -> tuple[np.ndarray, np.ndarray, FreeSpaceStats]:
    """Free space as a uniform grid of ``cell``-sized cells, clipped exactly.

    The grid starts at the workspace's ``lo`` corner; the last cell on each
    axis is cut at the workspace bound, and each cell overlapping an occupied
    box keeps its exact free remainder (never merged).

    Returns:
        ``(lo, hi, stats)`` with cells of shape (n, 3) [m].
    """
    cell = _check_leaf(cell)
    edges = []
    for axis in range(3):
        a, b = workspace.lo[axis], workspace.hi[axis]
        n = max(1, math.ceil((b - a) / cell - 1e-9))
        e = a + cell * np.arange(n + 1, dtype=float)
        e[-1] = b
        edges.append(e)
    gx, gy, gz = np.meshgrid(
        np.arange(len(edges[0]) - 1),
        np.arange(len(edges[1]) - 1),
        np.arange(len(edges[2]) - 1),
        indexing="ij",
    )
    ix, iy, iz = gx.ravel(), gy.ravel(), gz.ravel()
    lo = np.stack([edges[0][ix], edges[1][iy], edges[2][iz]], axis=1)
    hi = np.stack([edges[0][ix + 1], edges[1][iy + 1], edges[2][iz + 1]], axis=1)
    occ_lo, occ_hi = boxes_to_arrays(list(occupied))
    if len(occ_lo):
        ivol = _intersection_volumes(lo, hi, occ_lo, occ_hi)
        lo, hi, ivol = _drop_covered(lo, hi, ivol, occ_lo, occ_hi)
        lo, hi = exact_remainder(lo, hi, occ_lo, occ_hi)
    order = np.lexsort((hi[:, 2], hi[:, 1], hi[:, 0], lo[:, 2], lo[:, 1], lo[:, 0]))
    return lo[order], hi[order], FreeSpaceStats(levels=1, raw_cells=len(lo), merge_rounds=0)


def octree_leaf_cells_estimate(
    workspace: AABB, occupied: Sequence[AABB], leaf: float, leaf_rule: str = "smallest"
) -> int:
    """About how many leaf-size cells :func:`octree_free_cells` will make, without making them.

    The octree splits every cell an occupied box's face cuts through down to
    leaf size, so the leaf cells are about the cells of the leaf-level grid
    that the faces cross (a face on the workspace's boundary or on a grid
    plane crosses none). Overlaps between faces are counted twice: an upper
    estimate, in O(boxes).

    Returns:
        The estimated number of leaf cells (>= 0).
    """
    leaf = _check_leaf(leaf)
    ws_lo, size = np.asarray(workspace.lo), np.asarray(workspace.size)
    side = size.min() if leaf_rule == "smallest" else size.max()
    depth = max(0, math.ceil(math.log2(side / leaf) - 1e-12))
    cell = size / 2.0**depth  # (3,) leaf-level cell sides
    n_cells = 2**depth
    occ_lo, occ_hi = boxes_to_arrays(list(occupied))
    lo = np.maximum(occ_lo, ws_lo)
    hi = np.minimum(occ_hi, np.asarray(workspace.hi))
    inside = np.all(hi > lo, axis=1)  # the boxes' parts in the workspace (positive volume)
    lo = (lo[inside] - ws_lo) / cell  # in leaf-cell units
    hi = (hi[inside] - ws_lo) / cell
    first = np.maximum(0, np.floor(lo + 1e-9)).astype(np.int64)  # (k, 3) cells a box spans
    last = np.minimum(n_cells, np.ceil(hi - 1e-9)).astype(np.int64)
    span = last - first
    total = 0
    for axis in range(3):
        i, j = [k for k in range(3) if k != axis]
        for c in (lo[:, axis], hi[:, axis]):
            off_plane = (
                np.abs(c - np.round(c)) >= 1e-9
            )  # on a grid plane (or a workspace face): none
            total += int((span[off_plane, i] * span[off_plane, j]).sum())
    return int(total)


def uniform_cell_count(workspace: AABB, cell: float) -> int:
    """The number of grid cells :func:`uniform_free_cells` starts from (exact)."""
    cell = _check_leaf(cell)
    n = 1
    for axis in range(3):
        n *= max(1, math.ceil((workspace.hi[axis] - workspace.lo[axis]) / cell - 1e-9))
    return n
