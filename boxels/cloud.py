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
from boxels.geometry import row_norms
from boxels.scene import ObjectSpec, Workspace

__all__ = [
    "PALETTE",
    "NON_OBJECT_COLOURS",
    "COLOUR_ROLES",
    "MAX_FOOTPRINT",
    "MAX_HEIGHT",
    "TablePlane",
    "BoxDetection",
    "fit_table",
    "colour_labels",
    "segment",
    "grow_segments",
    "fit_box",
    "min_area_rectangle",
    "surface_breaks",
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
    "magenta": (0.8, 0.25, 0.7),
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
    "magenta": "distractor",
}
#: Largest footprint side [m] of each colour class, 5 mm over what the scenes make
#: (``sim.scenes``: occluders 6-7 cm, cubes 4-5.6 cm, stack cubes 5 cm, the tray 12 cm,
#: clutter's distractors up to 19.5 cm):
#: pieces of one colour that fit together within it are one object split by an occluder.
MAX_FOOTPRINT = {
    "orange": 0.075,
    "cyan": 0.061,
    "blue": 0.061,
    "red": 0.061,
    "grey": 0.125,
    "green": 0.061,
    "magenta": 0.2,
}
#: Tallest object of each colour class [m], 5 mm over what the scenes make (cubes
#: 4-5.6 cm): a segment of one of these classes taller than this is a tower of
#: several (identical cubes stacked show no depth or colour edge between them).
MAX_HEIGHT = {"cyan": 0.061, "blue": 0.061, "red": 0.061, "green": 0.061}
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


def _plane_from(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (unit normal up, offset [m]) of points (n, 3)."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[-1]
    if n[2] < 0:
        n = -n
    return n, float(n @ centre)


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
    finite = np.isfinite(pts)
    if not finite.all():
        pts = pts[np.all(finite, axis=1)]
    if len(pts) < min_inliers:
        raise DepthError(
            f"no table in view: only {len(pts)} valid depth points (need >= {min_inliers})",
            len(pts),
        )
    rng = np.random.default_rng(seed)
    sample = pts[rng.integers(0, len(pts), size=min(len(pts), 4000))]
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    # all hypotheses at once: (iterations, 3) normals from random triples, scored in one product
    a, b, c = (sample[rng.integers(0, len(sample), iterations)] for _ in range(3))
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals[ok] /= norms[ok, None]
    ok &= np.abs(normals[:, 2]) >= cos_tilt
    normals *= np.where(normals[:, 2:] < 0, -1.0, 1.0)
    offsets = np.einsum("ij,ij->i", normals, a)
    counts = np.count_nonzero(np.abs(sample @ normals.T - offsets) < threshold, axis=0)
    counts[~ok] = -1
    k = int(np.argmax(counts))
    best = (normals[k], float(offsets[k])) if counts[k] > 0 else None
    if best is None:
        raise DepthError("no table in view: no horizontal plane among the depth points", None)
    n, d = best
    refine = pts[rng.integers(0, len(pts), size=min(len(pts), 20000))]
    for _ in range(2):  # refine by least squares on (a sample of) the inliers
        inl = refine[np.abs(refine @ n - d) < threshold]
        if len(inl) < min(min_inliers, len(refine) // 20):
            break
        n, d = _plane_from(inl)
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
    where: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Per-pixel colour class index, confidence, and the class names.

    Indices: ``0..len(palette)-1`` are object classes, then the
    :data:`NON_OBJECT_COLOURS`; -1 is unlabelled (too dark, or near no class).
    ``where`` (H, W) bool limits the work to those pixels (others -1).
    Without an image every pixel gets the single class ``unknown``
    (index 0, confidence 0), so segmentation runs on depth alone.
    """
    if rgb is None:
        return np.zeros(shape, int), np.zeros(shape), [UNKNOWN]
    img = np.asarray(rgb)
    if img.shape[:2] != tuple(shape) or img.ndim != 3 or img.shape[2] < 3:
        raise DepthError(f"colour image has shape {img.shape}; expected {(*shape, 3)}", img.shape)
    img = img[..., :3]
    scale = img.max() > 1.0  # 0-255 (any dtype), else already 0-1
    names = list(palette) + list(NON_OBJECT_COLOURS)
    refs = _chroma(np.array([*palette.values(), *NON_OBJECT_COLOURS.values()], float))
    label = np.full(shape, -1, int)
    conf = np.zeros(shape)
    sel = np.ones(shape, bool) if where is None else np.asarray(where, bool)
    px = img[sel].astype(float)  # (n, 3): only the pixels asked about
    if scale:
        px = px / 255.0
    ch = _chroma(px)
    # (n, K) distances, a channel at a time: the floats of np.linalg.norm(ch[:, None] - refs, axis=-1)
    sq = np.zeros((len(ch), len(refs)))
    for k in range(3):
        diff = ch[:, k, None] - refs[:, k]
        diff *= diff
        sq += diff
    dist = np.sqrt(sq)
    rows = np.arange(len(dist))
    lab = np.argmin(dist, axis=1)
    d1 = dist[rows, lab]
    dist[rows, lab] = np.inf
    d2 = dist.min(axis=1)  # the second nearest class
    c = np.clip(1.0 - d1 / np.maximum(d2, 1e-9), 0.0, 1.0)
    bad = (d1 > _MAX_CHROMA_DIST) | (px.mean(axis=-1) < _MIN_BRIGHTNESS)
    lab[bad] = -1
    c[bad] = 0.0
    label[sel] = lab
    conf[sel] = c
    return label, conf, names


# --- segmentation --------------------------------------------------------------------


def _neighbours(flat: np.ndarray, h: int, w: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """For flat pixel indices, (which have it, its index) of the right and the lower neighbour."""
    col = flat % w
    right = (col < w - 1, flat + 1)
    down = (flat < (h - 1) * w, flat + w)
    return [right, down]


def _window_all(ok: np.ndarray, n: int, axis: int) -> np.ndarray:
    """Per position ``k`` along ``axis``: whether ``ok`` holds at ``k .. k + n - 1`` (False past the end)."""
    ok = np.moveaxis(ok, axis, 0)
    m = ok.shape[0]
    run = np.concatenate([np.zeros((1, *ok.shape[1:]), np.int32), np.cumsum(ok, 0, dtype=np.int32)])
    out = np.zeros(ok.shape, bool)
    if m >= n:
        out[: m - n + 1] = (run[n:] - run[: m - n + 1]) == n
    return np.moveaxis(out, 0, axis)


def _shifted(a: np.ndarray, by: int, axis: int) -> np.ndarray:
    """``a`` moved ``by`` pixels along ``axis`` (what was at ``k`` is at ``k + by``), False-filled."""
    out = np.zeros_like(a)
    if abs(by) >= a.shape[axis]:
        return out
    src = [slice(None)] * a.ndim
    dst = [slice(None)] * a.ndim
    if by >= 0:
        src[axis], dst[axis] = slice(0, a.shape[axis] - by), slice(by, None)
    else:
        src[axis], dst[axis] = slice(-by, None), slice(0, a.shape[axis] + by)
    out[tuple(dst)] = a[tuple(src)]
    return out


def surface_breaks(
    depth: np.ndarray,
    candidate: np.ndarray,
    label: np.ndarray,
    noise: NoiseBound,
    *,
    baseline: int = 3,
    min_bend: float = 0.002,
    min_step: float = 0.005,
    jump: float = 0.012,
    surface: np.ndarray | None = None,
) -> np.ndarray:
    """Pixels where one object of a colour meets another of that colour (H, W) bool.

    Two objects of one colour standing close show no colour edge, and where
    they nearly touch no depth jump that :func:`segment` would refuse. They
    still meet along a line where the surface breaks, seen along an image row
    or column as one of two things:

    - a *concave crease*: the depth's slope drops across the line (a top
      face rising away from the camera, then the upright face of the object
      behind it). A convex object has none: across each of its edges the
      slope grows. The link between neighbours ``k`` and ``k + 1`` is a
      crease when the slope over the ``baseline`` pixels after it, less the
      slope over the ``baseline`` pixels before it, lies below
      ``-(min_bend + 3 sigma)`` [m per pixel];
    - a *step*: the depth changes across the link by more than the slopes on
      either side explain (the side face of the nearer object against the
      face of the one behind): the step lies beyond both slopes by more than
      ``min_step + 3 sigma``. Across a convex edge it lies between them.

    sigma is each test's noise (from the sensor's sigma at that depth). Every
    pixel of the window must lie on ``surface`` (default ``candidate``; the
    pipeline passes every pixel with a depth and an object colour, since a
    candidate must also share its colour with its 4 neighbours, which a
    dropout next to it denies) with the link's colour, and its depth
    within ``jump`` plus twice the noise bound (of the farther of the two)
    of the next pixel's: about :func:`segment`'s join rule, measured in
    depth, so a window never reaches across an occlusion edge to another
    object far behind. Both pixels of a break and their
    neighbours along the line are marked, so that a line one noisy link
    short still parts the two sides. A non-convex object (a tray's rim
    before its floor) may break along its own lines; its pieces are joined
    again by footprint (``boxels.perceive``).
    """
    surface = candidate if surface is None else (surface | candidate)
    z = np.where(surface, depth, 0.0)
    b = int(baseline)
    if b < 1:
        raise DepthError(
            f"surface-break baseline must be at least 1 pixel, got {baseline!r}", baseline
        )
    sigma = noise.sigma0 * z * z
    # standard deviations, in units of one depth's: (slope after - slope before) 2 / b;
    # (step - one slope) sqrt(1 + (1 + 1/b)^2 + 1/b^2), 1.70 at b = 3
    bend_tol = min_bend + 3.0 * (2.0 / b) * sigma
    step_tol = min_step + 3.0 * math.sqrt(1.0 + (1.0 + 1.0 / b) ** 2 + 1.0 / b**2) * sigma
    out = np.zeros(depth.shape, bool)
    for axis in (0, 1):
        nxt = np.roll(z, -1, axis)
        # same[k]: pixels k and k + 1 are candidates of one colour, near in depth
        same = (
            surface
            & _shifted(surface, -1, axis)
            & (label == np.roll(label, -1, axis))
            & (np.abs(nxt - z) < jump + 2.0 * noise(np.maximum(z, nxt)))
        )
        # ok[k]: so is every successive pair of k - b .. k + 1 + b
        ok = _shifted(_window_all(same, 2 * b + 1, axis), b, axis)
        zs = np.moveaxis(z, axis, 0)
        bend = np.zeros_like(zs)
        excess = np.zeros_like(zs)
        k = np.arange(b, zs.shape[0] - 1 - b)
        before = (zs[k] - zs[k - b]) / b
        after = (zs[k + 1 + b] - zs[k + 1]) / b
        bend[k] = after - before
        step = zs[k + 1] - zs[k]
        # beyond both slopes (across a convex edge the step lies between them)
        excess[k] = np.maximum(step - np.maximum(before, after), np.minimum(before, after) - step)
        broken = ok & (
            (np.moveaxis(bend, 0, axis) < -bend_tol) | (np.moveaxis(excess, 0, axis) > step_tol)
        )
        mark = broken | _shifted(broken, 1, axis)
        other = 1 - axis
        out |= mark | _shifted(mark, 1, other) | _shifted(mark, -1, other)
    return out & candidate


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
    label, and their points are closer than ``jump`` plus twice the noise
    bound [m]. Components under ``min_pixels`` are dropped. Work is over the
    candidate pixels only.
    """
    h, w = candidate.shape
    cand = candidate.reshape(-1)
    flat = np.flatnonzero(cand)
    n = len(flat)
    if n == 0:
        return []
    where = np.full(h * w, -1, np.int64)
    where[flat] = np.arange(n)
    pts = points.reshape(-1, 3)[flat]
    col = colour.reshape(-1)[flat]
    tol = jump + 2.0 * noise(depth.reshape(-1)[flat])
    rows, cols = [], []
    for has, nb in _neighbours(flat, h, w):
        nb = np.where(has, nb, 0)
        j = np.where(has & cand[nb], where[nb], -1)
        i = np.nonzero(j >= 0)[0]
        j = j[i]
        ok = (col[i] == col[j]) & (row_norms(pts[i] - pts[j]) < np.minimum(tol[i], tol[j]))
        rows.append(i[ok])
        cols.append(j[ok])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), bool), (r, c)), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    order = np.argsort(comp, kind="stable")
    counts = np.bincount(comp)
    groups = np.split(flat[order], np.cumsum(counts)[:-1])
    return [g for g in groups if len(g) >= min_pixels]


def grow_segments(
    groups: list[np.ndarray],
    points: np.ndarray,
    allowed: np.ndarray,
    tol: np.ndarray,
    steps: int = 2,
) -> list[np.ndarray]:
    """Give each segment the allowed unassigned pixels next to it within ``tol`` [m] in 3-D.

    The colour test drops the anti-aliased rim of every object; depth there is
    still the object's, and the footprint needs it (one pixel at a grazing
    top face is most of a centimetre).
    """
    h, w = allowed.shape
    lab = np.full(h * w, -1, np.int64)
    for i, g in enumerate(groups):
        lab[g] = i
    pts = points.reshape(-1, 3)
    tol = tol.reshape(-1)
    allow = allowed.reshape(-1)
    for _ in range(steps):
        todo = np.flatnonzero(allow & (lab < 0))
        if len(todo) == 0:
            break
        col = todo % w
        new = np.full(len(todo), -1, np.int64)
        for has, nb in (
            (col < w - 1, todo + 1),
            (col > 0, todo - 1),
            (todo < (h - 1) * w, todo + w),
            (todo >= w, todo - w),
        ):
            nb = np.where(has, nb, 0)
            src = np.where(has, lab[nb], -1)
            ok = (new < 0) & (src >= 0)
            ok &= row_norms(pts[todo] - pts[nb]) < tol[todo]
            new[ok] = src[ok]
        got = new >= 0
        if not got.any():
            break
        lab[todo[got]] = new[got]
    order = np.argsort(lab, kind="stable")
    counts = np.bincount(lab[lab >= 0], minlength=len(groups))
    start = int((lab < 0).sum())
    return np.split(order[start:], np.cumsum(counts)[:-1]) if groups else []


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
    # every candidate rotation at once: (k, 2, 2) rotations, (k, m, 2) rotated hulls
    c, s = np.cos(angles), np.sin(angles)
    rot = np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=1)
    local = hull[None] @ rot
    ext = local.max(axis=1) - local.min(axis=1)
    area = ext[:, 0] * ext[:, 1]
    area[np.isnan(area)] = np.inf  # never chosen, as NaN < x is False
    k = int(np.argmin(area))  # the first of the smallest, as a strict-less scan keeps
    best = float(angles[k]) if area[k] < np.inf else 0.0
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
    view: np.ndarray | None = None,
    sigma0: float = 0.0,
    pixel: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """An oriented box on the table around points (n, 3) [m].

    Args:
        points: the segment's points.
        table: the fitted table.
        bottom: height of the box bottom above the table [m] (0: on it).
        trim: percent of points trimmed at each side of each footprint axis
            (noise outliers).
        view: the position [m] of the camera that saw most of the points.
        sigma0: its depth noise at 1 m [m]; with ``view``, the sides facing
            it are corrected for the spread noise gives them.
        pixel: its pixel's angular size [rad] (``1 / fy``); with ``view``, the
            far side is moved out by half a pixel's footprint.

    Returns:
        centre (3,), size (3,), yaw, top height and lowest point height [m]
        above the table.
    """
    heights = table.height(points)
    top, low = (float(v) for v in np.percentile(heights, [98, 2]))
    yaw, axes = min_area_rectangle(points[:, :2])
    local = points[:, :2] @ axes.T
    lo, hi = np.percentile(local, [trim, 100 - trim], axis=0)
    if view is not None:
        # noise spreads a camera-facing side's points along the rays, so its trimmed extreme
        # lies about two sigmas (projected on the axis) in front of the side: pull it back;
        # the far side is the top face's last pixel row, on average half a pixel short of the
        # edge (a pixel's footprint on the top face grows as 1 / sin(elevation)): push it out
        mid = points.mean(axis=0)
        ray = mid - np.asarray(view, float)
        dist = float(np.linalg.norm(ray))
        sigma = sigma0 * dist * dist
        grazing = max(abs(ray[2]) / dist, 0.1)
        half_pixel = 0.5 * pixel * dist / grazing
        for k in range(2):
            comp = float(ray[:2] @ axes[k]) / dist
            if comp > 0:
                lo[k] += 2.0 * sigma * comp
                hi[k] += half_pixel * comp
            else:
                hi[k] += 2.0 * sigma * comp
                lo[k] += half_pixel * comp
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
    pts = np.asarray(points)
    with np.errstate(invalid="ignore"):
        out = (pts[..., 0] >= lo[0]) & (pts[..., 0] <= hi[0])
        for k in (1, 2):  # an axis at a time: a third of the temporaries of one (..., 3) test
            out &= pts[..., k] >= lo[k]
            out &= pts[..., k] <= hi[k]
    return out
