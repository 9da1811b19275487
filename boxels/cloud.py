"""Objects from one or more depth frames: table plane, segments, oriented boxes, colour labels.

Pure numpy/scipy; the simulator is never asked anything (no segmentation
image, no names). Steps, each a function:

- :func:`fit_table`: RANSAC over the back-projected points for the dominant
  near-horizontal plane (the table), refined by least squares on its inliers.
- :func:`colour_labels`: each pixel's nearest colour class by chromaticity
  (``rgb / sum(rgb)``, unchanged by shading), with a confidence; the table's
  wood and the robot's white/grey are classes too, so they are never objects.
- :func:`segment`: connected components over the pixels above the table and
  inside the workspace, joining 4-neighbours only across small 3-D steps and
  equal colour labels (so touching or stacked objects of different colours,
  and objects at different depths, come apart).
- :func:`fit_box`: an oriented box resting on the table (or on the detection
  under it): yaw and footprint from the minimum-area rectangle of the points'
  footprint, height from the top points to the table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from boxels.depth import DepthError, NoiseBound
from boxels.scene import ObjectSpec, Workspace

__all__ = [
    "PALETTE",
    "NON_OBJECT_COLOURS",
    "COLOUR_ROLES",
    "TablePlane",
    "BoxDetection",
    "fit_table",
    "colour_labels",
    "segment",
    "fit_box",
    "min_area_rectangle",
]

#: Colour classes of objects [0-1 rgb]: what the engines paint each role
#: (``sim.engines.mujoco.ROLE_COLOURS``; a test keeps the two equal).
PALETTE: dict[str, tuple[float, float, float]] = {
    "orange": (0.85, 0.55, 0.15),
    "cyan": (0.1, 0.75, 0.85),
    "blue": (0.3, 0.45, 0.9),
    "red": (0.9, 0.25, 0.3),
    "grey": (0.35, 0.35, 0.4),
    "green": (0.3, 0.7, 0.35),
}
#: Surfaces that are never objects: the table's wood and the robot's white.
NON_OBJECT_COLOURS: dict[str, tuple[float, float, float]] = {
    "wood": (0.7, 0.58, 0.44),
    "white": (1.0, 1.0, 1.0),
}
#: The scene role each colour class stands for (the engines' painting, inverted).
COLOUR_ROLES = {
    "orange": "occluder",
    "cyan": "target",
    "blue": "hidden",
    "red": "visible",
    "grey": "tray",
    "green": "cube",
}
UNKNOWN = "unknown"
_MAX_CHROMA_DIST = 0.06  # a pixel farther than this from every class is unlabelled
_MIN_BRIGHTNESS = 0.08  # sum(rgb) / 3 below this: too dark for a colour


@dataclass(frozen=True)
class TablePlane:
    """The table top ``normal . p = offset`` (unit normal pointing up).

    Attributes:
        normal: (3,) unit normal, z > 0.
        offset: [m].
        inliers: points within the fit threshold.
        rms: root-mean-square residual of the inliers [m].
    """

    normal: np.ndarray = field(repr=False)
    offset: float
    inliers: int
    rms: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height above the plane [m] of points (..., 3)."""
        return np.asarray(points, float) @ self.normal - self.offset

    def z_at(self, x: float, y: float) -> float:
        """The table's z [m] under (x, y)."""
        n = self.normal
        return float((self.offset - n[0] * x - n[1] * y) / n[2])


@dataclass(frozen=True)
class BoxDetection:
    """One object seen: an oriented box on the table, world frame, metres.

    Attributes:
        pos: box centre (3,) [m].
        size: full extents (3,) [m], x along ``yaw``.
        yaw: rotation about z [rad], in (-pi/2, pi/2].
        colour: colour class (a :data:`PALETTE` key, or ``unknown`` without colour).
        confidence: colour confidence in [0, 1].
        pixels: pixels the box was fitted to (all cameras).
        points: the fitted points (n, 3) [m] (not compared or printed).
    """

    pos: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float
    colour: str
    confidence: float
    pixels: int
    points: np.ndarray = field(default=None, compare=False, repr=False)  # type: ignore[assignment]

    def to_dict(self) -> dict:
        return {
            "pos": [round(v, 5) for v in self.pos],
            "size": [round(v, 5) for v in self.size],
            "yaw": round(self.yaw, 5),
            "colour": self.colour,
            "confidence": round(self.confidence, 3),
        }

    def to_object_spec(self, name: str) -> ObjectSpec:
        """As a scene object (``tray`` for grey, which is fixed; ``cube`` otherwise)."""
        tray = self.colour == "grey"
        return ObjectSpec(
            name=name,
            size=self.size,
            pos=self.pos,
            yaw=self.yaw,
            movable=not tray,
            role="tray" if tray else "cube",
        )

    def footprint(self) -> np.ndarray:
        """The 4 footprint corners (4, 2) [m]."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hx, hy = self.size[0] / 2, self.size[1] / 2
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(self.pos[:2])


# --- table ---------------------------------------------------------------------------


def _plane_from(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[-1]
    if n[2] < 0:
        n = -n
    d = float(n @ centre)
    rms = float(np.sqrt(np.mean((points @ n - d) ** 2)))
    return n, d, rms


def fit_table(
    points: np.ndarray,
    *,
    threshold: float = 0.006,
    max_tilt_deg: float = 15.0,
    iterations: int = 80,
    min_inliers: int = 500,
    seed: int = 0,
) -> TablePlane:
    """The table plane among world points (n, 3) [m] (RANSAC, then least squares).

    Only planes within ``max_tilt_deg`` of horizontal are candidates; the one
    with most inliers (within ``threshold`` [m]) wins.

    Raises:
        DepthError: no horizontal plane with ``min_inliers`` points ("no table in view").
    """
    pts = np.asarray(points, float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < min_inliers:
        raise DepthError(
            f"no table in view: only {len(pts)} valid depth points (need >= {min_inliers})",
            len(pts),
        )
    rng = np.random.default_rng(seed)
    sample = pts[rng.choice(len(pts), size=min(len(pts), 4000), replace=False)]
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    best, best_count = None, 0
    for _ in range(iterations):
        a, b, c = sample[rng.choice(len(sample), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        if abs(n[2]) < cos_tilt:
            continue
        n = n if n[2] > 0 else -n
        count = int((np.abs(sample @ n - n @ a) < threshold).sum())
        if count > best_count:
            best, best_count = (n, float(n @ a)), count
    if best is None:
        raise DepthError("no table in view: no horizontal plane among the depth points", None)
    n, d = best
    for _ in range(2):  # refine on all points
        inl = pts[np.abs(pts @ n - d) < threshold]
        if len(inl) < min_inliers:
            break
        n, d, _ = _plane_from(inl)
    inl = np.abs(pts @ n - d) < threshold
    count = int(inl.sum())
    if count < min_inliers or abs(n[2]) < cos_tilt:
        raise DepthError(
            f"no table in view: the best horizontal plane has {count} points (need >= {min_inliers})",
            count,
        )
    rms = float(np.sqrt(np.mean((pts[inl] @ n - d) ** 2)))
    return TablePlane(n, d, count, rms)


# --- colour --------------------------------------------------------------------------


def _chroma(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, float)
    return rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-9)


def colour_labels(
    rgb: np.ndarray | None,
    shape: tuple[int, int],
    palette: Mapping[str, tuple[float, float, float]] = PALETTE,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Per-pixel colour class index, confidence, and the class names.

    Indices: ``0..len(palette)-1`` are object classes, then the
    :data:`NON_OBJECT_COLOURS`; -1 is unlabelled (too dark, or near no class).
    Without an image every pixel gets the single class ``unknown``
    (index 0, confidence 0), so segmentation runs on depth alone.
    """
    if rgb is None:
        return np.zeros(shape, int), np.zeros(shape), [UNKNOWN]
    img = np.asarray(rgb)
    if img.shape[:2] != tuple(shape) or img.ndim != 3 or img.shape[2] < 3:
        raise DepthError(f"colour image has shape {img.shape}; expected {(*shape, 3)}", img.shape)
    img = img[..., :3].astype(float)
    if img.max() > 1.0:
        img = img / 255.0
    names = list(palette) + list(NON_OBJECT_COLOURS)
    refs = _chroma(np.array([*palette.values(), *NON_OBJECT_COLOURS.values()], float))
    ch = _chroma(img)
    dist = np.linalg.norm(ch[..., None, :] - refs, axis=-1)  # (H, W, K)
    order = np.argsort(dist, axis=-1)
    d1 = np.take_along_axis(dist, order[..., :1], -1)[..., 0]
    d2 = np.take_along_axis(dist, order[..., 1:2], -1)[..., 0]
    label = order[..., 0].copy()
    conf = np.clip(1.0 - d1 / np.maximum(d2, 1e-9), 0.0, 1.0)
    bad = (d1 > _MAX_CHROMA_DIST) | (img.mean(axis=-1) < _MIN_BRIGHTNESS)
    label[bad] = -1
    conf[bad] = 0.0
    return label, conf, names


# --- segmentation --------------------------------------------------------------------


def segment(
    points: np.ndarray,
    candidate: np.ndarray,
    colour: np.ndarray,
    depth: np.ndarray,
    noise: NoiseBound,
    *,
    jump: float = 0.012,
    min_pixels: int = 12,
) -> list[np.ndarray]:
    """Connected components of candidate pixels: flat pixel indices per segment.

    Two 4-neighbours join when both are candidates, carry the same colour
    label, and their points are closer than ``jump + 6 sigma(depth)`` [m].
    Components under ``min_pixels`` are dropped.
    """
    h, w = candidate.shape
    idx = np.arange(h * w).reshape(h, w)
    tol = jump + 2.0 * noise(depth)
    rows, cols = [], []
    for da, db in (
        ((slice(None), slice(0, -1)), (slice(None), slice(1, None))),
        ((slice(0, -1), slice(None)), (slice(1, None), slice(None))),
    ):
        ok = candidate[da] & candidate[db] & (colour[da] == colour[db])
        gap = np.linalg.norm(points[da] - points[db], axis=-1)
        ok &= gap < np.minimum(tol[da], tol[db])
        rows.append(idx[da][ok])
        cols.append(idx[db][ok])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), bool), (r, c)), shape=(h * w, h * w))
    _, comp = connected_components(graph, directed=False)
    comp = np.where(candidate.reshape(-1), comp, -1)
    valid = comp >= 0
    if not valid.any():
        return []
    ids, inverse, counts = np.unique(comp[valid], return_inverse=True, return_counts=True)
    order = np.argsort(inverse, kind="stable")
    flat = np.nonzero(valid)[0][order]
    splits = np.cumsum(counts)[:-1]
    groups = np.split(flat, splits)
    return [g for g in groups if len(g) >= min_pixels]


# --- boxes ---------------------------------------------------------------------------


def min_area_rectangle(xy: np.ndarray) -> tuple[float, np.ndarray]:
    """Yaw [rad] of the minimum-area rectangle around points (n, 2), and its axes (2, 2)."""
    pts = np.asarray(xy, float)
    try:
        hull = pts[ConvexHull(pts).vertices]
    except (QhullError, ValueError):
        hull = pts
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), math.pi / 2))
    if len(angles) == 0:
        angles = np.array([0.0])
    best, best_area = 0.0, np.inf
    for a in angles:
        c, s = math.cos(a), math.sin(a)
        local = hull @ np.array([[c, -s], [s, c]])
        ext = local.max(axis=0) - local.min(axis=0)
        area = float(ext[0] * ext[1])
        if area < best_area:
            best, best_area = float(a), area
    if best > math.pi / 4:  # report yaw in (-pi/4, pi/4]
        best -= math.pi / 2
    c, s = math.cos(best), math.sin(best)
    return best, np.array([[c, s], [-s, c]])


def fit_box(
    points: np.ndarray,
    table: TablePlane,
    *,
    bottom: float = 0.0,
    trim: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """An oriented box on the table around points (n, 3) [m].

    Args:
        points: the segment's points.
        table: the fitted table.
        bottom: height of the box bottom above the table [m] (0: on it).
        trim: percent of points trimmed at each side of each footprint axis
            (noise outliers).

    Returns:
        centre (3,), size (3,), yaw, top height and lowest point height [m]
        above the table.
    """
    heights = table.height(points)
    top = float(np.percentile(heights, 98))
    low = float(np.percentile(heights, 2))
    yaw, axes = min_area_rectangle(points[:, :2])
    local = points[:, :2] @ axes.T
    lo = np.percentile(local, trim, axis=0)
    hi = np.percentile(local, 100 - trim, axis=0)
    centre_xy = ((lo + hi) / 2) @ axes
    size_z = max(top - bottom, 1e-3)
    z0 = table.z_at(*centre_xy)
    centre = np.array([centre_xy[0], centre_xy[1], z0 + bottom + size_z / 2])
    size = np.array([max(hi[0] - lo[0], 1e-3), max(hi[1] - lo[1], 1e-3), size_z])
    return centre, size, yaw, top, low


def inside_workspace(points: np.ndarray, workspace: Workspace, margin: float = 0.0) -> np.ndarray:
    """(...,) bool: points inside the workspace box grown by ``margin`` [m]."""
    lo = np.asarray(workspace.lo) - margin
    hi = np.asarray(workspace.hi) + margin
    with np.errstate(invalid="ignore"):
        return np.all((points >= lo) & (points <= hi), axis=-1)
