"""Free space: an adaptive octree with exact leaves, the face merge, a uniform grid.

Both strategies return cells as ``(lo, hi)`` arrays of shape (n, 3) [m] that,
together with the occupied boxes, tile the workspace exactly (disjoint
interiors, union = workspace): cells are only ever produced by halving a
cell or by subtracting an occupied box from it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from boxels.geometry import (
    AABB,
    GeometryError,
    boxes_to_arrays,
    merge_shared_faces,
    overlap_matrix,
    subtract_box_from_cells,
)

__all__ = [
    "FreeSpaceStats",
    "octree_free_cells",
    "uniform_free_cells",
    "exact_remainder",
    "best_merge",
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


def _fully_covered(lo, hi, occ_lo, occ_hi) -> np.ndarray:
    """Cells lying inside a single occupied box: bool (n,)."""
    inside = np.all(lo[:, None, :] >= occ_lo[None], axis=2) & np.all(
        hi[:, None, :] <= occ_hi[None], axis=2
    )
    return inside.any(axis=1)


def octree_free_cells(
    workspace: AABB, occupied: Sequence[AABB], leaf: float, merge: bool = True
) -> tuple[np.ndarray, np.ndarray, FreeSpaceStats]:
    """Free cells of the workspace by an adaptive octree, then merged.

    From one cell spanning the workspace: a cell overlapping no occupied box
    is free; a cell inside one occupied box is dropped; any other cell whose
    largest side exceeds ``leaf`` splits into its 8 octants; a cell at leaf
    size keeps its exact free remainder (box difference). Free cells are then
    merged across exactly shared full faces until a round merges nothing.

    Args:
        workspace: the workspace [m].
        occupied: object and shadow boxes [m] (disjoint interiors).
        leaf: leaf size [m] (> 0).
        merge: merge free cells (the partition always does).

    Returns:
        ``(lo, hi, stats)`` with cells of shape (n, 3) [m].
    """
    leaf = _check_leaf(leaf)
    occ_lo, occ_hi = boxes_to_arrays(list(occupied))
    lo = np.array([workspace.lo], float)
    hi = np.array([workspace.hi], float)
    free_lo, free_hi = [], []
    levels = 0
    while len(lo):
        levels += 1
        if len(occ_lo) == 0:
            free_lo.append(lo)
            free_hi.append(hi)
            break
        hits = overlap_matrix(lo, hi, occ_lo, occ_hi)  # (n, k)
        any_hit = hits.any(axis=1)
        free_lo.append(lo[~any_hit])
        free_hi.append(hi[~any_hit])
        lo, hi, hits = lo[any_hit], hi[any_hit], hits[any_hit]
        if not len(lo):
            break
        keep = ~_fully_covered(lo, hi, occ_lo, occ_hi)
        lo, hi, hits = lo[keep], hi[keep], hits[keep]
        at_leaf = np.max(hi - lo, axis=1) <= leaf
        if at_leaf.any():
            llo, lhi, lhits = lo[at_leaf], hi[at_leaf], hits[at_leaf]
            for j in np.flatnonzero(lhits.any(axis=0)):
                llo, lhi = subtract_box_from_cells(llo, lhi, occ_lo[j], occ_hi[j])
            free_lo.append(llo)
            free_hi.append(lhi)
        lo, hi = _split_octants(lo[~at_leaf], hi[~at_leaf])
    flo = np.concatenate(free_lo) if free_lo else np.zeros((0, 3))
    fhi = np.concatenate(free_hi) if free_hi else np.zeros((0, 3))
    raw = len(flo)
    rounds = 0
    if merge and raw:
        flo, fhi, rounds = best_merge(flo, fhi)
    return flo, fhi, FreeSpaceStats(levels=levels, raw_cells=raw, merge_rounds=rounds)


AXIS_ORDERS = tuple(itertools.permutations(range(3)))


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
        hits = overlap_matrix(lo, hi, occ_lo, occ_hi)
        keep = ~(hits.any(axis=1) & _fully_covered(lo, hi, occ_lo, occ_hi))
        lo, hi = lo[keep], hi[keep]
        lo, hi = exact_remainder(lo, hi, occ_lo, occ_hi)
    order = np.lexsort((hi[:, 2], hi[:, 1], hi[:, 0], lo[:, 2], lo[:, 1], lo[:, 0]))
    return lo[order], hi[order], FreeSpaceStats(levels=1, raw_cells=len(lo), merge_rounds=0)
