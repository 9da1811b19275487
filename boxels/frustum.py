"""What a camera can see at all: its view frustum, and the workspace outside it.

A camera sees only points in front of it, between its near and far depths,
within its horizontal and vertical fields of view: a convex frustum, the
intersection of six half-spaces. Space outside every camera's frustum is
unknown, like a shadow, whatever the objects are.

The workspace outside one frustum is covered by boxes, conservatively: from
one cell spanning the workspace, a cell inside the frustum (all six
half-spaces hold on the whole cell; exact, both are convex) is seen; a cell
wholly beyond one of the planes is unseen; any other cell is halved along
each side longer than ``view_cell`` and, once no side is, counted as unseen
whole. So the unseen boxes contain every point outside the frustum, and at
most a ``view_cell``-thick staircase of seen space besides. They are then
merged across shared faces. A workspace inside the frustum gives no box.

The table top is opaque, and its extent unknown: taken as the whole plane
``z = table_height`` (the conservative choice), it hides the workspace below
it from a camera above it and everything above it from a camera below it
(a camera in the plane sees neither side).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from boxels.freespace import best_merge
from boxels.geometry import AABB, arrays_to_boxes
from boxels.scene import CameraSpec

__all__ = ["ViewFrustum", "out_of_view_boxes", "unseen_boxes"]


@dataclass(frozen=True)
class ViewFrustum:
    """A camera's view frustum as six half-spaces ``normals @ x <= offsets``.

    Attributes:
        camera: the camera's name.
        normals: outward plane normals, shape (6, 3): left, right, bottom,
            top, near, far.
        offsets: plane offsets [m], shape (6,).
    """

    camera: str
    normals: np.ndarray = field(repr=False, compare=False)
    offsets: np.ndarray = field(repr=False, compare=False)

    @classmethod
    def from_camera(cls, cam: CameraSpec) -> ViewFrustum:
        right, up, forward = cam.frame()
        th, tv = cam.tan_half_fov
        normals = np.array(
            [
                -right - th * forward,  # x_cam >= -th * depth
                right - th * forward,  # x_cam <= th * depth
                -up - tv * forward,
                up - tv * forward,
                -forward,  # depth >= near
                forward,  # depth <= far
            ]
        )
        p = np.asarray(cam.pos, float)
        offsets = normals @ p
        offsets[4] -= cam.near
        offsets[5] += cam.far
        return cls(cam.name, normals, offsets)

    def contains_points(self, points: np.ndarray) -> np.ndarray:
        """Which points [m] lie in the closed frustum: bool (n,)."""
        p = np.asarray(points, float).reshape(-1, 3)
        return np.all(p @ self.normals.T <= self.offsets, axis=1)

    def classify(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boxes wholly inside the frustum, and boxes wholly beyond one of its planes.

        Args:
            lo, hi: boxes, shape (n, 3) [m].

        Returns:
            ``(inside, outside)``: bool (n,) each; a box may be neither.
        """
        centre = (lo + hi) / 2.0
        half = (hi - lo) / 2.0
        c = centre @ self.normals.T  # (n, 6)
        r = half @ np.abs(self.normals).T  # (n, 6)
        inside = np.all(c + r <= self.offsets, axis=1)
        outside = np.any(c - r > self.offsets, axis=1)
        return inside, outside


def out_of_view_boxes(frustum: ViewFrustum, workspace: AABB, view_cell: float) -> list[AABB]:
    """Boxes covering the part of ``workspace`` outside ``frustum`` (conservative, merged).

    Args:
        frustum: one camera's frustum.
        workspace: the workspace box [m].
        view_cell: side [m] below which a straddling cell is not split further.

    Returns:
        Boxes with disjoint interiors, sorted by (lo, hi); empty when the
        frustum contains the whole workspace.
    """
    lo = np.array([workspace.lo], float)
    hi = np.array([workspace.hi], float)
    unseen_lo, unseen_hi = [], []
    while len(lo):
        inside, outside = frustum.classify(lo, hi)
        small = np.all(hi - lo <= view_cell, axis=1)
        unseen = ~inside & (outside | small)
        unseen_lo.append(lo[unseen])
        unseen_hi.append(hi[unseen])
        split = ~inside & ~unseen
        lo, hi = _halve_long_sides(lo[split], hi[split], view_cell)
    ulo, uhi = np.concatenate(unseen_lo), np.concatenate(unseen_hi)
    if not len(ulo):
        return []
    ulo, uhi, _ = best_merge(ulo, uhi)
    return arrays_to_boxes(ulo, uhi)


def _halve_long_sides(lo: np.ndarray, hi: np.ndarray, view_cell: float):
    """Split each cell in two along every side longer than ``view_cell`` (2, 4 or 8 children)."""
    for axis in range(3):
        long = hi[:, axis] - lo[:, axis] > view_cell
        mid = (lo[long, axis] + hi[long, axis]) / 2.0
        lo_a, hi_a = lo[long].copy(), hi[long].copy()
        hi_a[:, axis] = mid
        lo_b, hi_b = lo[long].copy(), hi[long].copy()
        lo_b[:, axis] = mid
        lo = np.concatenate([lo[~long], lo_a, lo_b])
        hi = np.concatenate([hi[~long], hi_a, hi_b])
    return lo, hi


def unseen_boxes(
    cam: CameraSpec, workspace: AABB, table_height: float, view_cell: float
) -> list[AABB]:
    """Boxes covering the workspace that ``cam`` cannot see whatever is moved.

    That is the workspace outside its frustum (:func:`out_of_view_boxes`)
    and the part on the far side of the table plane.

    Args:
        cam: the camera.
        workspace: the workspace box [m].
        table_height: z of the table top [m].
        view_cell: side [m] below which a straddling cell is not split further.

    Returns:
        Boxes with disjoint interiors; empty when the camera can look at the
        whole workspace.
    """
    lo, hi = list(workspace.lo), list(workspace.hi)
    z = cam.pos[2]
    below = AABB(tuple(lo), (hi[0], hi[1], min(hi[2], table_height)))
    above = AABB((lo[0], lo[1], max(lo[2], table_height)), tuple(hi))
    near_side, far_side = (above, [below]) if z > table_height else (below, [above])
    if z == table_height:
        near_side, far_side = None, [below, above]
    out = [b for b in far_side if not b.is_empty]
    if near_side is not None and not near_side.is_empty:
        out.extend(out_of_view_boxes(ViewFrustum.from_camera(cam), near_side, view_cell))
    return sorted(out)
