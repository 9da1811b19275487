"""Checks shared by the partition tests: a true partition, conservative shadows."""

import numpy as np
import pytest

from boxels.boxel import BoxelKind
from boxels.geometry import AABB, boxes_to_arrays, overlap_matrix
from boxels.partition import Partition
from boxels.render import project_points
from boxels.scene import CameraSpec, SceneSpec
from boxels.shadows import points_hidden


def _boxes(p: Partition, kinds=None):
    return [b.box for b in p.boxels if kinds is None or b.kind in kinds]


def check_true_partition(p: Partition, scene: SceneSpec):
    ws = AABB(scene.workspace.lo, scene.workspace.hi)
    boxes = _boxes(p)
    assert all(ws.contains(b) and not b.is_empty for b in boxes)
    lo, hi = boxes_to_arrays(boxes)
    m = overlap_matrix(lo, hi, lo, hi)
    np.fill_diagonal(m, False)
    assert not m.any(), "boxel interiors overlap"
    assert sum(b.volume for b in boxes) == pytest.approx(ws.volume, rel=1e-9)


def camera_looks_at(cam: CameraSpec, pts: np.ndarray, table_height: float) -> np.ndarray:
    """Ground truth, by pinhole projection: in the image, in depth range, on the camera's side of the table."""
    uv, depth = project_points(cam, pts)
    in_image = (
        (uv[:, 0] >= 0) & (uv[:, 0] <= cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] <= cam.height)
    )
    in_range = (depth >= cam.near) & (depth <= cam.far)
    side = np.sign(pts[:, 2] - table_height) == np.sign(cam.pos[2] - table_height)
    return in_image & in_range & (side | (pts[:, 2] == table_height))


def check_conservative(p: Partition, scene: SceneSpec, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    ws = AABB(scene.workspace.lo, scene.workspace.hi)
    pts = [np.asarray(ws.lo) + rng.random((n, 3)) * ws.size]
    c = np.asarray(scene.cameras[0].pos)
    for o in scene.objects:  # rays from the camera through the object, past it
        q = o.corners()[rng.integers(0, 8, n // 4)] * 0.999 + np.asarray(o.pos) * 0.001
        pts.append(c + (1 + 3 * rng.random((n // 4, 1))) * (q - c))
    pts = np.vstack(pts)
    pts = pts[np.all((pts >= ws.lo) & (pts <= ws.hi), axis=1)]
    hidden = np.ones(len(pts), bool)
    for cam in scene.cameras:
        hidden &= points_hidden(pts, cam.pos, scene.objects) | ~camera_looks_at(
            cam, pts, scene.table_height
        )
    occ = _boxes(p, {BoxelKind.OBJECT, BoxelKind.SHADOW})
    if not hidden.any():
        return
    lo, hi = boxes_to_arrays(occ)
    inside = (pts[hidden, None, :] >= lo[None] - 1e-12) & (pts[hidden, None, :] <= hi[None] + 1e-12)
    assert inside.all(axis=2).any(axis=1).all(), "a hidden point lies in no shadow/object boxel"
