"""Depth images as geometry: pinhole cameras, what each pixel proves seen, and the hidden set as boxes.

A depth pixel proves that the segment from the camera to the surface it
measured is empty; everything farther along its rays, outside the image, or
on a pixel without a return is unknown. This module turns that into the
conservative hidden set of a workspace (pure numpy and scipy, no simulator):

- :class:`CameraModel`: intrinsics (fx, fy, cx, cy) and pose, from a scene
  :class:`~boxels.scene.CameraSpec` or a JSON document; projection and
  back-projection. Camera axes follow OpenCV: x right, y down, z forward;
  depth is measured along z [m]; pixel ``(row i, col j)`` covers
  ``[j, j + 1) x [i, i + 1)`` in image coordinates.
- :class:`VisibilityBound`: per pixel, the depth up to which every point on
  any ray through that pixel is certainly seen (the measured depth minus the
  noise bound, eroded over the 3x3 neighbourhood so rays between pixel
  centres are covered; 0 on dropout; infinite where the whole neighbourhood
  sees the fitted table, since then everything above the table is seen).
- :func:`hidden_voxels`: a voxel is hidden for a camera when any of its points
  could be hidden: some corner lies behind the camera, its projected
  footprint leaves the image, or its farthest corner lies beyond the bound of
  some cell between pixel centres that the footprint touches (a range-minimum
  query over :attr:`VisibilityBound.cells`). With several cameras a voxel is
  hidden when it is hidden for every one of them.
- :func:`refined_hidden`: the same test on voxels halved at the hidden set's
  boundary only (2 cm to 5 mm by default).
- :func:`split_cover`: the hidden voxels as few disjoint boxes, by the cuts
  that save the most volume (height-stepped boxes behind each occluder),
  within a budget of boxes; :func:`hidden_regions` puts it together, with
  the object boxes' faces as grid planes and the detections in front of each
  box. :func:`cover_boxes` is the plain greedy cover by density.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from scipy import ndimage

from boxels.errors import BoxelError
from boxels.geometry import AABB, row_norms, subtract_all
from boxels.scene import CameraSpec, Workspace

__all__ = [
    "DepthError",
    "NoiseBound",
    "CameraModel",
    "VisibilityBound",
    "VoxelGrid",
    "check_depth",
    "visibility_bound",
    "points_seen",
    "hidden_voxels",
    "HiddenSet",
    "refined_hidden",
    "split_cover",
    "cover_boxes",
    "hidden_regions",
]

_NEAR = 1e-3  # [m] a corner this close to the camera plane (or behind it) may be anywhere


class DepthError(BoxelError, ValueError):
    """Bad depth input (shape, NaNs, intrinsics); the message names the problem.

    Attributes:
        value: the offending value.
    """


@dataclass(frozen=True)
class NoiseBound:
    """How far a measured depth may lie behind the true surface [m].

    ``bound(d) = k * sigma0 * (d / 1 m)^2 + floor``: ``k`` standard deviations
    of a structured-light camera's depth noise, plus the quantisation floor
    (1 mm for depth stored in millimetres).
    """

    sigma0: float = 0.002
    k: float = 3.0
    floor: float = 0.001

    def __call__(self, depth: np.ndarray) -> np.ndarray:
        d = np.asarray(depth, float)
        return self.k * self.sigma0 * d * d + self.floor


def _look_at_rotation(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world rotation (columns: x right, y down, z forward), +z world up.

    The same image axes as the MuJoCo backend's ``camera_xyaxes`` (looking
    straight down, image up is world +y).
    """
    forward = target - pos
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    if np.linalg.norm(right) < 1e-9:
        right = np.cross(forward, (0.0, 1.0, 0.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.stack([right, -up, forward], axis=1)


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera: intrinsics [px] and pose (world frame, metres).

    Attributes:
        name: camera name.
        width, height: image size [px].
        fx, fy: focal lengths [px]; cx, cy: principal point [px].
        position: camera centre (3,) [m].
        rotation: camera-to-world rotation (3, 3), columns = camera x, y, z.
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: np.ndarray = field(compare=False, repr=False)
    rotation: np.ndarray = field(compare=False, repr=False)

    @classmethod
    def from_spec(cls, cam: CameraSpec) -> CameraModel:
        """The model of a scene camera (vertical FOV ``fovy``, square pixels, centred axis)."""
        f = cam.height / (2.0 * math.tan(math.radians(cam.fovy) / 2.0))
        pos = np.asarray(cam.pos, float)
        rot = _look_at_rotation(pos, np.asarray(cam.target, float))
        return cls(cam.name, cam.width, cam.height, f, f, cam.width / 2, cam.height / 2, pos, rot)

    @classmethod
    def from_dict(cls, d: Any) -> CameraModel:
        """Read intrinsics and pose: ``width, height, fx, fy, cx, cy, pos`` and
        ``target`` (look-at, world +z up) or ``rotation`` (3x3 camera-to-world,
        OpenCV axes). ``fovy`` [deg] may replace ``fx, fy, cx, cy``."""
        if not isinstance(d, dict):
            raise DepthError(f"intrinsics: expected a JSON object, got {type(d).__name__}", d)
        name = str(d.get("name", "camera"))
        try:
            width, height = int(d["width"]), int(d["height"])
            if "fovy" in d and "fx" not in d:
                spec = CameraSpec(
                    name, tuple(d["pos"]), tuple(d["target"]), float(d["fovy"]), width, height
                )
                return cls.from_spec(spec)
            fx, fy, cx, cy = (float(d[k]) for k in ("fx", "fy", "cx", "cy"))
            pos = np.asarray(d["pos"], float).reshape(3)
            if "rotation" in d:
                rot = np.asarray(d["rotation"], float).reshape(3, 3)
            else:
                rot = _look_at_rotation(pos, np.asarray(d["target"], float).reshape(3))
        except KeyError as exc:
            raise DepthError(
                f"intrinsics: missing key {exc.args[0]!r} (need width, height, fx, fy, cx, cy, "
                f"pos and target or rotation; present: {sorted(d)})",
                d,
            ) from None
        except (TypeError, ValueError) as exc:
            raise DepthError(f"intrinsics: bad value ({exc})", d) from None
        if width <= 0 or height <= 0 or fx <= 0 or fy <= 0:
            raise DepthError(
                f"intrinsics: width, height, fx, fy must be > 0, got {width}, {height}, {fx}, {fy}",
                d,
            )
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6):
            raise DepthError("intrinsics: rotation is not orthonormal", d)
        return cls(name, width, height, fx, fy, cx, cy, pos, rot)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "pos": self.position.tolist(),
            "rotation": self.rotation.tolist(),
        }

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) in camera coordinates (..., 3)."""
        return (np.asarray(points, float) - self.position) @ self.rotation

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image coordinates ``u`` (column), ``v`` (row) [px] and depth ``z`` [m] of world points."""
        pc = self.to_camera(points)
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.cx + self.fx * pc[..., 0] / z
            v = self.cy + self.fy * pc[..., 1] / z
        return u, v, z

    def rays(self) -> np.ndarray:
        """World directions (H, W, 3) through the pixel centres, scaled to camera depth 1 (read-only)."""
        return self._rays

    @cached_property
    def _rays(self) -> np.ndarray:
        j = (np.arange(self.width) + 0.5 - self.cx) / self.fx
        i = (np.arange(self.height) + 0.5 - self.cy) / self.fy
        jj, ii = np.meshgrid(j, i)
        local = np.stack([jj, ii, np.ones_like(jj)], axis=-1)
        out = local @ self.rotation.T
        out.flags.writeable = False
        return out

    def ray_lengths(self) -> np.ndarray:
        """Lengths (H, W) of :meth:`rays` (read-only, computed once)."""
        return self._ray_lengths

    @cached_property
    def _ray_lengths(self) -> np.ndarray:
        out = row_norms(self._rays)
        out.flags.writeable = False
        return out

    def back_project(self, depth: np.ndarray) -> np.ndarray:
        """World points (H, W, 3) [m] of a depth image (H, W) [m, along camera z]."""
        out = np.asarray(depth, float)[..., None] * self.rays()
        out += self.position  # in place: a third of the time of ``position + ...``, same floats
        return out


def check_depth(depth: Any, camera: CameraModel) -> np.ndarray:
    """A depth image as float metres, checked: shape (height, width), no NaNs, no negatives.

    0 means no return (dropout); +inf means nothing within range.

    Raises:
        DepthError: naming the problem in one line.
    """
    d = np.asarray(depth)
    if d.ndim != 2 or d.shape != (camera.height, camera.width):
        raise DepthError(
            f"depth image of camera {camera.name!r} has shape {d.shape}; "
            f"expected ({camera.height}, {camera.width}) (height, width)",
            d.shape,
        )
    if not np.issubdtype(d.dtype, np.number):
        raise DepthError(f"depth image has non-numeric dtype {d.dtype}", d.dtype)
    d = d.astype(float)
    nan = int(np.isnan(d).sum())
    if nan:
        raise DepthError(
            f"depth image of camera {camera.name!r} has {nan} NaN pixels; mark missing returns with 0",
            nan,
        )
    neg = int((d < 0).sum())
    if neg:
        raise DepthError(f"depth image of camera {camera.name!r} has {neg} negative pixels", neg)
    return d


@dataclass(frozen=True)
class VisibilityBound:
    """What one depth frame proves seen.

    Attributes:
        camera: the camera.
        seen: (H, W) [m]: every point on a ray through this pixel with camera
            depth below ``seen`` is certainly seen (0: nothing; inf: all of the
            ray above the table).
        owner: (H, W) int: index of the detection whose surface the pixel
            measured, -1 for none (table, background, unknown, dropout).
        ray: (H, W) [m]: the same bound for the ray through the pixel centre
            only (not eroded; small holes filled; inf on table pixels), as a
            ray cast to a point would see it.
    """

    camera: CameraModel
    seen: np.ndarray = field(repr=False)
    owner: np.ndarray = field(repr=False)
    ray: np.ndarray | None = field(default=None, repr=False)

    @cached_property
    def cells(self) -> np.ndarray:
        """(H + 1, W + 1) [m]: per cell between four neighbouring pixel centres, the depth up
        to which every ray through the cell is seen: the least ``ray`` bound of its four
        corners (0 for the cells along the border, whose outer corners are off the image).

        Cell ``[i, j]`` spans image coordinates ``[j - 1/2, j + 1/2) x [i - 1/2, i + 1/2)``.
        Sound for volumes as long as no object is so small in the image that it fits
        between four neighbouring pixel centres; the 3x3-eroded ``seen`` bound takes the
        same minimum over every cell a whole pixel touches.
        """
        r = np.pad(self.ray if self.ray is not None else self.seen, 1, constant_values=0.0)
        return np.minimum(np.minimum(r[:-1, :-1], r[1:, :-1]), np.minimum(r[:-1, 1:], r[1:, 1:]))

    def range_min(self, rows: int, cols: int) -> _RangeMin:
        """Range-minimum queries over :attr:`cells` for spans up to ``rows`` x ``cols``
        (kept and reused; rebuilt larger when a query needs it)."""
        rmq = self.__dict__.get("_range_min")
        if rmq is None or rmq.max_rows < rows or rmq.max_cols < cols:
            old = (rmq.max_rows, rmq.max_cols) if rmq is not None else (1, 1)
            rmq = _RangeMin(self.cells, max(rows, old[0]), max(cols, old[1]))
            self.__dict__["_range_min"] = rmq
        return rmq

    @cached_property
    def near_owner(self) -> np.ndarray:
        """(H, W): a detection owning this pixel or one of its 8 neighbours (the largest index), else -1."""
        return ndimage.maximum_filter(self.owner, size=3, mode="nearest")


def visibility_bound(
    camera: CameraModel,
    depth: np.ndarray,
    table: np.ndarray,
    owner: np.ndarray | None = None,
    noise: NoiseBound = NoiseBound(),
) -> VisibilityBound:
    """The per-pixel seen bound of a checked depth image.

    Args:
        camera: the camera.
        depth: (H, W) [m], 0 = no return.
        table: (H, W) bool, pixels measuring the fitted table plane.
        owner: (H, W) detection index per pixel (-1 none); default all -1.
        noise: the sensor's noise bound.
    """
    valid = depth > 0
    lower = np.where(valid, depth - noise(np.where(np.isfinite(depth), depth, 0.0)), 0.0)
    lower = np.where(np.isinf(depth), np.inf, np.maximum(lower, 0.0))
    lower, valid, table = _fill_dropout(lower, valid, table & valid)
    seen = _min_3x3(lower)
    clear = _erode_3x3(table & valid)
    seen[clear] = np.inf
    own = np.full(depth.shape, -1, int) if owner is None else np.asarray(owner, int)
    ray = np.where(table & valid, np.inf, lower)
    return VisibilityBound(camera, seen, own, ray)


def _fill_dropout(
    lower: np.ndarray, valid: np.ndarray, table: np.ndarray, passes: int = 2, min_valid: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Give a dropout pixel the nearest bound among its valid 8-neighbours (if >= ``min_valid``).

    The same assumption as the 3x3 erosion of the bound: no object is
    thinner than a few pixels, so a surface nearer than every neighbour's
    cannot hide in a small hole. A filled pixel is table when all its valid
    neighbours are. Larger holes stay unknown (bound 0).
    """
    h, w = valid.shape
    lower = np.array(lower, float)
    # the 8 neighbours (and the pixel) of a pixel, as flat offsets into the image padded by 1
    offsets = [dr * (w + 2) + dc for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
    for _ in range(passes):
        hole = np.flatnonzero(~valid)
        if not len(hole):
            break
        at = (hole // w + 1) * (w + 2) + hole % w + 1  # the holes in the padded image
        pad_valid = _pad1(valid).reshape(-1)
        pad_table = _pad1(table).reshape(-1)
        n_valid = sum(pad_valid[at + o].astype(int) for o in offsets if o)
        n_table = sum(pad_table[at + o].astype(int) for o in offsets if o)
        fill = n_valid >= min_valid
        if not fill.any():
            break
        # nearest bound in the 3x3 window (the hole itself counts as inf, outside the image as 0)
        pad_lower = _pad1(np.where(valid, lower, np.inf)).reshape(-1)
        near = np.min(np.stack([pad_lower[at[fill] + o] for o in offsets]), axis=0)
        lower.reshape(-1)[hole[fill]] = near
        table = table.copy()
        table.reshape(-1)[hole[fill & (n_table == n_valid)]] = True
        valid = valid.copy()
        valid.reshape(-1)[hole[fill]] = True
    return lower, valid, table


def _pad1(a: np.ndarray) -> np.ndarray:
    """``a`` (H, W) with a border of one zero (False) pixel (``np.pad(a, 1)``, without its overhead)."""
    out = np.zeros((a.shape[0] + 2, a.shape[1] + 2), a.dtype)
    out[1:-1, 1:-1] = a
    return out


def _min_3x3(a: np.ndarray) -> np.ndarray:
    """Minimum over each pixel's 3x3 window, 0 outside the image (``ndimage.minimum_filter``'s values)."""
    pad = _pad1(a)
    rows = np.minimum(np.minimum(pad[:-2], pad[1:-1]), pad[2:])
    return np.minimum(np.minimum(rows[:, :-2], rows[:, 1:-1]), rows[:, 2:])


def _erode_3x3(mask: np.ndarray) -> np.ndarray:
    """Pixels whose whole 3x3 window is set, False at the border (``ndimage.binary_erosion``)."""
    pad = _pad1(mask)
    rows = pad[:-2] & pad[1:-1] & pad[2:]
    return rows[:, :-2] & rows[:, 1:-1] & rows[:, 2:]


def points_seen(
    bound: VisibilityBound, points: np.ndarray, *, ray: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Whether each world point (n, 3) is certainly seen, and a detection at or next to its pixel (-1 none).

    The neighbour counts because the seen bound is eroded over 3x3 pixels: a
    point just behind an object's silhouette is unseen because of that object.
    With ``ray`` the point is judged by its pixel centre's ray alone (like a
    ray cast to a sample point; region sensing), not by the eroded bound that
    guards whole volumes.
    """
    cam = bound.camera
    u, v, z = cam.project(np.asarray(points, float).reshape(-1, 3))
    ok = (z > _NEAR) & np.isfinite(u) & np.isfinite(v)
    j = np.floor(np.where(ok, u, -1)).astype(int)
    i = np.floor(np.where(ok, v, -1)).astype(int)
    ok &= (j >= 0) & (j < cam.width) & (i >= 0) & (i < cam.height)
    seen = np.zeros(len(z), bool)
    owner = np.full(len(z), -1, int)
    table = bound.ray if ray and bound.ray is not None else bound.seen
    seen[ok] = z[ok] <= table[i[ok], j[ok]]
    owner[ok] = bound.near_owner[i[ok], j[ok]]
    return seen, owner


@dataclass(frozen=True)
class VoxelGrid:
    """A grid over the workspace: cell edges per axis [m] (the last cell may be shorter)."""

    edges: tuple[np.ndarray, np.ndarray, np.ndarray]

    @classmethod
    def over(cls, workspace: Workspace | AABB, voxel: float | Sequence[float]) -> VoxelGrid:
        sizes = np.broadcast_to(np.asarray(voxel, float), (3,))
        if not np.all(sizes > 0) or not np.all(np.isfinite(sizes)):
            raise DepthError(f"voxel size must be > 0 m, got {voxel!r}", voxel)
        edges = []
        for lo, hi, s in zip(workspace.lo, workspace.hi, sizes, strict=True):
            n = max(1, math.ceil((hi - lo) / s - 1e-9))
            e = lo + s * np.arange(n + 1)
            e[-1] = hi
            edges.append(e)
        return cls(tuple(edges))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(len(e) - 1 for e in self.edges)  # type: ignore[return-value]

    def nodes(self) -> np.ndarray:
        """Grid corner points (nx+1, ny+1, nz+1, 3) [m]."""
        return np.stack(np.meshgrid(*self.edges, indexing="ij"), axis=-1)

    def centres(self) -> np.ndarray:
        mids = [(e[:-1] + e[1:]) / 2 for e in self.edges]
        return np.stack(np.meshgrid(*mids, indexing="ij"), axis=-1)


class _RangeMin:
    """2-D range-minimum queries over an image (sparse table, levels up to the largest query)."""

    def __init__(self, a: np.ndarray, max_rows: int, max_cols: int):
        h, w = a.shape
        kr = max(1, int(math.floor(math.log2(max(1, min(max_rows, h))))) + 1)
        kc = max(1, int(math.floor(math.log2(max(1, min(max_cols, w))))) + 1)
        #: the largest spans the levels answer [px]
        self.max_rows, self.max_cols = min(h, (1 << kr) - 1), min(w, (1 << kc) - 1)
        # float32 halves the memory traffic; rounding down keeps every bound conservative
        table = np.full((kr, kc, h, w), np.inf, np.float32)
        table[0, 0] = np.nextafter(a.astype(np.float32), np.float32(-np.inf))
        for i in range(1, kr):
            s = 1 << (i - 1)
            table[i, 0, : h - 2 * s + 1] = np.minimum(
                table[i - 1, 0, : h - 2 * s + 1], table[i - 1, 0, s : h - s + 1]
            )
        for j in range(1, kc):
            s = 1 << (j - 1)
            table[:, j, :, : w - 2 * s + 1] = np.minimum(
                table[:, j - 1, :, : w - 2 * s + 1], table[:, j - 1, :, s : w - s + 1]
            )
        self.table = table

    def query(self, r0, r1, c0, c1) -> np.ndarray:
        """Minimum over rows r0..r1 and columns c0..c1 (inclusive, arrays of one shape)."""
        kr = np.floor(np.log2(r1 - r0 + 1)).astype(int)
        kc = np.floor(np.log2(c1 - c0 + 1)).astype(int)
        t = self.table
        ra, rb = r0, r1 - (1 << kr) + 1
        ca, cb = c0, c1 - (1 << kc) + 1
        return np.minimum(
            np.minimum(t[kr, kc, ra, ca], t[kr, kc, rb, ca]),
            np.minimum(t[kr, kc, ra, cb], t[kr, kc, rb, cb]),
        )


_CORNERS = np.array([[dx, dy, dz] for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)], float)


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners (n, 8, 3) of boxes ``[lo, hi]`` (n, 3)."""
    sel = np.array([[dx, dy, dz] for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)], bool)
    return np.where(sel[None], hi[:, None, :], lo[:, None, :])


def _camera_hidden(
    lo: np.ndarray, hi: np.ndarray, bound: VisibilityBound, owners: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """One camera: which boxes ``[lo, hi]`` (n, 3) may hold a hidden point, and per box the
    bitmask of detections in front of it (zeros unless ``owners``).

    A box is certainly seen only when all its corners lie in front of the
    camera, its projected footprint (the pixel bounding box of its corners,
    which contains the projection of the whole convex box) lies inside the
    image, and its farthest corner is nearer than the seen bound of every
    pixel of that footprint. Anything else is hidden: sound for any box size.
    """
    cam = bound.camera
    n = len(lo)
    hidden = np.ones(n, bool)
    mask = np.zeros(n, np.int64)
    if n == 0:
        return hidden, mask
    # corners in camera coordinates, (8, n) each: the lower corner plus the box's edges
    base = (lo - cam.position) @ cam.rotation  # (n, 3)
    size = hi - lo
    x, y, z = (
        base[None, :, k]
        + _CORNERS[:, 0, None] * (size[:, 0] * cam.rotation[0, k])[None]
        + _CORNERS[:, 1, None] * (size[:, 1] * cam.rotation[1, k])[None]
        + _CORNERS[:, 2, None] * (size[:, 2] * cam.rotation[2, k])[None]
        for k in range(3)
    )
    zmin, zmax = np.minimum.reduce(z), np.maximum.reduce(z)
    front = zmin > _NEAR
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cam.cx + cam.fx * x / z
        v = cam.cy + cam.fy * y / z
    uu = np.where(np.isfinite(u), u, 0.0)
    vv = np.where(np.isfinite(v), v, 0.0)
    umin, umax = np.minimum.reduce(uu), np.maximum.reduce(uu)
    vmin, vmax = np.minimum.reduce(vv), np.maximum.reduce(vv)
    inside = front & (umin >= 0) & (vmin >= 0) & (umax < cam.width) & (vmax < cam.height)
    if inside.any():
        q = np.nonzero(inside)[0]
        # the cells between pixel centres that the footprint touches (bound.cells)
        cq0 = np.floor(umin[q] + 0.5).astype(int)
        cq1 = np.floor(umax[q] + 0.5).astype(int)
        rq0 = np.floor(vmin[q] + 0.5).astype(int)
        rq1 = np.floor(vmax[q] + 0.5).astype(int)
        rmq = bound.range_min(int((rq1 - rq0).max()) + 1, int((cq1 - cq0).max()) + 1)
        hidden[q] = zmax[q] > rmq.query(rq0, rq1, cq0, cq1)
    if owners and (bound.owner >= 0).any() and hidden.any():
        h = np.nonzero(hidden)[0]
        probes = np.concatenate(
            [((lo[h] + hi[h]) / 2)[:, None, :], _box_corners(lo[h], hi[h])], axis=1
        )  # (m, 9, 3): centre and corners
        pu, pv, pz = cam.project(probes)
        ok = (pz > _NEAR) & np.isfinite(pu) & np.isfinite(pv)
        j = np.clip(np.floor(np.where(ok, pu, 0)).astype(int), 0, cam.width - 1)
        i = np.clip(np.floor(np.where(ok, pv, 0)).astype(int), 0, cam.height - 1)
        own = bound.owner[i, j]
        hit = ok & (own >= 0) & (own < 63) & (bound.seen[i, j] < zmax[None, h].T)
        bits = np.where(hit, np.left_shift(np.int64(1), np.clip(own, 0, 62)), 0)
        mask[h] = np.bitwise_or.reduce(bits, axis=1)
    return hidden, mask


def _cell_bounds(grid: VoxelGrid) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (nx, ny, nz, 3) of every grid cell [m]."""
    lo = np.stack(np.meshgrid(*(e[:-1] for e in grid.edges), indexing="ij"), axis=-1)
    hi = np.stack(np.meshgrid(*(e[1:] for e in grid.edges), indexing="ij"), axis=-1)
    return lo, hi


def hidden_voxels(
    grid: VoxelGrid, bounds: Sequence[VisibilityBound]
) -> tuple[np.ndarray, np.ndarray]:
    """Voxels hidden from every camera, and per voxel the bitmask of detections in front of it.

    Args:
        grid: the voxel grid over the workspace.
        bounds: one :class:`VisibilityBound` per camera (at least one).

    Returns:
        ``hidden`` (nx, ny, nz) bool and ``occluders`` (nx, ny, nz) int64:
        bit ``k`` set when detection ``k`` lies in front of the voxel for some
        camera.
    """
    if not bounds:
        raise DepthError("hidden_voxels needs at least one camera's depth frame", bounds)
    lo, hi = (a.reshape(-1, 3) for a in _cell_bounds(grid))
    hidden = np.ones(len(lo), bool)
    mask = np.zeros(len(lo), np.int64)
    for b in bounds:
        idx = np.nonzero(hidden)[0]  # a voxel seen by one camera is seen
        h, m = _camera_hidden(lo[idx], hi[idx], b)
        hidden[idx] = h
        mask[idx] |= m
    return hidden.reshape(grid.shape), np.where(hidden, mask, 0).reshape(grid.shape)


@dataclass(frozen=True)
class HiddenSet:
    """The hidden voxels of a refined grid.

    Attributes:
        grid: the fine grid (each coarse cell split ``2**levels`` times per axis).
        hidden: (nx, ny, nz) bool on the fine grid: the voxel may hold a point
            no camera sees (every fine voxel not marked is certainly seen).
        occluders: int64 on the *coarse* grid (``2**levels`` times fewer
            cells per axis): the bitmask of the detections in front of each
            hidden coarse voxel (0 elsewhere).
        levels: refinement levels below the coarse grid.
    """

    grid: VoxelGrid
    hidden: np.ndarray = field(repr=False)
    occluders: np.ndarray = field(repr=False)
    levels: int = 0


def _children(a: np.ndarray) -> np.ndarray:
    """Each cell of a 3-D array repeated over its 2 x 2 x 2 children."""
    nx, ny, nz = a.shape
    b = np.broadcast_to(a[:, None, :, None, :, None], (nx, 2, ny, 2, nz, 2))
    return b.reshape(2 * nx, 2 * ny, 2 * nz)


def _split_edges(e: np.ndarray, k: int) -> np.ndarray:
    """Each interval of ``e`` cut into ``k`` equal parts."""
    t = np.arange(k) / k
    inner = (e[:-1, None] + (e[1:] - e[:-1])[:, None] * t[None]).ravel()
    return np.append(inner, e[-1])


def refined_hidden(
    grid: VoxelGrid, bounds: Sequence[VisibilityBound], levels: int = 2
) -> HiddenSet:
    """The hidden set on ``grid`` refined ``levels`` times at the hidden voxels only.

    A coarse voxel proven seen has every sub-voxel seen, so only hidden voxels
    are split in 8, down to ``voxel / 2**levels``; the cost follows the hidden
    set's surface, not the workspace's volume: the children of a hidden voxel
    on the hidden set's boundary are tested again by the same sound test as the
    coarse ones (:func:`hidden_voxels`), those of a hidden voxel whose 26
    neighbours are all hidden stay hidden untested (conservative).

    Raises:
        DepthError: no frame, or ``levels`` outside 0-4.
    """
    if not bounds:
        raise DepthError("refined_hidden needs at least one camera's depth frame", bounds)
    if not isinstance(levels, int) or not 0 <= levels <= 4:
        raise DepthError(f"refinement levels must be an integer 0-4, got {levels!r}", levels)
    coarse, mask = hidden_voxels(grid, bounds)
    k = 1 << levels
    fine = VoxelGrid(tuple(_split_edges(e, k) for e in grid.edges))
    cur = coarse
    cube = np.ones((3, 3, 3), bool)
    for level in range(1, levels + 1):
        step = 1 << (levels - level)  # fine cells per cell of this level
        # a hidden cell amid hidden cells keeps its children hidden untested (sound either way)
        boundary = cur & ~ndimage.binary_erosion(cur, cube, border_value=0)
        nxt = _children(cur)
        kids = np.argwhere(_children(boundary))
        f0 = kids * step
        lo = np.stack([fine.edges[a][f0[:, a]] for a in range(3)], axis=1)
        hi = np.stack([fine.edges[a][f0[:, a] + step] for a in range(3)], axis=1)
        keep = np.ones(len(kids), bool)
        for b in bounds:
            sel = np.nonzero(keep)[0]
            keep[sel] = _camera_hidden(lo[sel], hi[sel], b, owners=False)[0]
        nxt[tuple(kids[~keep].T)] = False
        cur = nxt
    return HiddenSet(fine, cur, mask, levels)


def _first_last(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of a 2-D bool array: first and last True column (n and -1 where none)."""
    n = m.shape[1]
    anyr = m.any(axis=1)
    first = np.where(anyr, m.argmax(axis=1), n)
    last = np.where(anyr, n - 1 - m[:, ::-1].argmax(axis=1), -1)
    return first, last


def _tight(need: np.ndarray, box: tuple[int, ...]) -> tuple[int, ...] | None:
    """The bounding index box of the True voxels of ``need`` inside ``box`` (None if none)."""
    x0, x1, y0, y1, z0, z1 = box
    sub = need[x0:x1, y0:y1, z0:z1]
    xy = sub.any(axis=2)
    profiles = (xy.any(axis=1), xy.any(axis=0), sub.any(axis=(0, 1)))
    out = []
    for prof, start in zip(profiles, (x0, y0, z0), strict=True):
        nz = np.flatnonzero(prof)
        if len(nz) == 0:
            return None
        out += [start + int(nz[0]), start + int(nz[-1]) + 1]
    return tuple(out)


def _box_volume(edges, box) -> float:
    x0, x1, y0, y1, z0, z1 = box
    ex, ey, ez = edges
    return float((ex[x1] - ex[x0]) * (ey[y1] - ey[y0]) * (ez[z1] - ez[z0]))


def _best_split(need: np.ndarray, edges, box) -> tuple[float, int, int]:
    """The axis-aligned cut of a tight box that most reduces the volume of the two tight halves.

    Returns ``(gain [m^3], axis, cut index)``; gain 0 and axis -1 when no cut saves volume.
    """
    lo = box[0::2]
    hi = box[1::2]
    sub = need[box[0] : box[1], box[2] : box[3], box[4] : box[5]]
    whole = _box_volume(edges, box)
    best = (0.0, -1, -1)
    proj = [sub.any(axis=c) for c in range(3)]  # the three 2-D shadows of the box's voxels
    for a in range(3):
        na = hi[a] - lo[a]
        if na < 2:
            continue
        others = [b for b in range(3) if b != a]
        ea = edges[a][lo[a] : hi[a] + 1] - edges[a][lo[a]]
        ext = []  # per other axis: the left and right halves' extents [m] for each cut
        for b in others:
            c = 3 - a - b
            prof = proj[c] if a < b else proj[c].T  # (na, nb)
            first, last = _first_last(prof)
            eb = edges[b][lo[b] : hi[b] + 1]
            lf = np.minimum.accumulate(first)[:-1]
            ll = np.maximum.accumulate(last)[:-1]
            rf = np.minimum.accumulate(first[::-1])[::-1][1:]
            rl = np.maximum.accumulate(last[::-1])[::-1][1:]
            ext.append((eb[ll + 1] - eb[lf], eb[rl + 1] - eb[rf]))
        filled = prof.any(axis=1)
        idx = np.arange(na)
        last_l = np.maximum.accumulate(np.where(filled, idx, -1))[:-1]
        first_r = np.minimum.accumulate(np.where(filled, idx, na)[::-1])[::-1][1:]
        vol = (
            ea[last_l + 1] * ext[0][0] * ext[1][0] + (ea[-1] - ea[first_r]) * ext[0][1] * ext[1][1]
        )
        k = int(np.argmin(vol))
        gain = whole - float(vol[k])
        if gain > best[0]:
            best = (gain, a, lo[a] + k + 1)
    return best


def split_cover(
    need: np.ndarray,
    edges,
    max_boxes: int = 48,
    min_gain: float = 1e-5,
    pieces: Callable[[tuple[int, ...]], int] | None = None,
) -> list[tuple[int, int, int, int, int, int]]:
    """Disjoint voxel-index boxes ``(x0, x1, y0, y1, z0, z1)`` covering every True voxel of ``need``.

    Starts from the bounding box of ``need`` and splits, one box at a time,
    at the axis-aligned cut that saves the most volume (each half shrunk to
    the bounding box of its own voxels), as long as that saving is at least
    ``min_gain`` [m^3] and the count stays within ``max_boxes``: first cuts
    that cost nothing of the budget, then those saving the most volume per
    box added. A box that costs more than 6 (one that spans several
    objects) is split whatever the budget.
    Behind an occluder the hidden wedge's height falls with distance: cuts
    across it give height-stepped boxes; cuts through gaps separate shadows.

    Args:
        need: (nx, ny, nz) bool, the voxels to cover.
        edges: the grid's cell edges per axis [m].
        max_boxes: the budget, counted by ``pieces``.
        min_gain: the least volume a cut must save [m^3].
        pieces: what one box costs of the budget (default 1; e.g. the
            boxels it becomes once the object boxes are cut out of it).
    """
    import heapq

    cost = pieces or (lambda box: 1)
    crowded = 6  # a box this many pieces or more is always split: it spans several objects
    root = _tight(need, (0, need.shape[0], 0, need.shape[1], 0, need.shape[2]))
    if root is None:
        return []
    heap: list = []
    done = []
    tie = 0

    def halves(box, axis, cut):
        out = []
        for side in (0, 1):
            b = list(box)
            b[2 * axis + (1 - side)] = cut
            kid = _tight(need, tuple(b))
            if kid is not None:
                out.append((kid, cost(kid)))
        return out

    def push(box, n):
        # splits that cost no boxels of the budget first, then the most volume per boxel
        nonlocal tie
        gain, axis, cut = _best_split(need, edges, box)
        if axis < 0 or gain < min_gain:
            done.append(box)
            return
        kids = halves(box, axis, cut)
        extra = sum(k for _, k in kids) - n
        rank = 0 if n > crowded else 1 if extra <= 0 else 2
        heapq.heappush(heap, ((rank, -gain / max(extra, 1)), tie, box, kids, extra, n))
        tie += 1

    total = cost(root)
    push(root, total)
    while heap:
        _, _, box, kids, extra, n = heapq.heappop(heap)
        if total + extra > max_boxes and n <= crowded:
            done.append(box)
            continue
        total += extra
        for kid, k in kids:
            push(kid, k)
    return sorted(done)


def cover_boxes(
    grid: VoxelGrid, hidden: np.ndarray, density: float = 0.75
) -> list[tuple[int, int, int, int, int, int]]:
    """Disjoint voxel-index boxes ``(x0, x1, y0, y1, z0, z1)`` covering every hidden voxel.

    Greedy: from each uncovered hidden voxel, grow a box one slice at a time
    in the direction adding most hidden voxels, while the slice is uncovered,
    at least ``density`` of it hidden and the whole box stays at least that
    dense. Boxes may include some voxels that are not hidden (that keeps the
    count low); they never leave a hidden voxel uncovered.
    """
    free = np.ones(hidden.shape, bool)
    shape = hidden.shape
    out = []
    for x, y, z in zip(*np.nonzero(hidden), strict=True):
        if not free[x, y, z]:
            continue
        b = [x, x + 1, y, y + 1, z, z + 1]
        count, vol = 1, 1
        grown = True
        while grown:
            grown = False
            best = None
            for axis in range(3):
                for side in (0, 1):
                    lo, hi = b[2 * axis], b[2 * axis + 1]
                    at = hi if side else lo - 1
                    if at < 0 or at >= shape[axis]:
                        continue
                    sl = [slice(b[0], b[1]), slice(b[2], b[3]), slice(b[4], b[5])]
                    sl[axis] = slice(at, at + 1)
                    sl = tuple(sl)
                    if not free[sl].all():
                        continue
                    n = int(hidden[sl].sum())
                    size = free[sl].size
                    if n < density * size or count + n < density * (vol + size):
                        continue
                    if best is None or n > best[0]:
                        best = (n, size, axis, side)
            if best is not None:
                n, size, axis, side = best
                if side:
                    b[2 * axis + 1] += 1
                else:
                    b[2 * axis] -= 1
                count, vol = count + n, vol + size
                grown = True
        free[b[0] : b[1], b[2] : b[3], b[4] : b[5]] = False
        out.append(tuple(int(v) for v in b))
    return out


def _with_faces(edges: np.ndarray, faces: Sequence[float]) -> np.ndarray:
    """Grid edges with extra edges at ``faces`` (those strictly inside the range)."""
    inner = [f for f in faces if edges[0] < f < edges[-1]]
    return np.unique(np.concatenate([edges, np.asarray(inner, float)]))


def hidden_regions(
    grid: VoxelGrid,
    bounds: Sequence[VisibilityBound],
    names: Sequence[str],
    *,
    levels: int = 2,
    max_boxes: int = 48,
    min_gain: float = 1e-5,
    solid: Sequence[AABB] = (),
) -> list[tuple[AABB, frozenset[str]]]:
    """The hidden set as disjoint boxes with the names of the detections in front of them.

    The input of :func:`boxels.partition.build_partition`'s ``hidden``: the
    hidden voxels of ``grid`` refined ``levels`` times (:func:`refined_hidden`),
    covered by :func:`split_cover`. The ``solid`` boxes (the object boxels,
    which cover their own space) need no cover: their faces become grid
    planes and their voxels are left out of the cover, so the boxes end on
    their faces; the budget counts the boxels left once they are cut out. A box lists every detection in front of
    (for some camera) any hidden voxel of ``grid`` that it overlaps.
    """
    hs = refined_hidden(grid, bounds, levels)
    fe = hs.grid.edges
    # each solid face a grid plane: a voxel is then wholly inside or outside each solid
    ae = tuple(_with_faces(fe[a], [f for b in solid for f in (b.lo[a], b.hi[a])]) for a in range(3))
    parent = [np.searchsorted(fe[a], ae[a][:-1], side="right") - 1 for a in range(3)]
    need = hs.hidden[np.ix_(*parent)]
    for box in solid:
        lo = [int(np.searchsorted(ae[a], box.lo[a])) for a in range(3)]
        hi = [int(np.searchsorted(ae[a], box.hi[a])) for a in range(3)]
        need[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = False

    def aabb(b: tuple[int, ...]) -> AABB:
        return AABB(
            (float(ae[0][b[0]]), float(ae[1][b[2]]), float(ae[2][b[4]])),
            (float(ae[0][b[1]]), float(ae[1][b[3]]), float(ae[2][b[5]])),
        )

    def pieces(b: tuple[int, ...]) -> int:
        return max(1, len(subtract_all(aabb(b), solid)))

    out = []
    for b in split_cover(need, ae, max_boxes, min_gain, pieces):
        x0, x1, y0, y1, z0, z1 = b
        # the 2 cm voxels the box overlaps
        lv = hs.levels
        cx, cy, cz = (
            (int(parent[0][x0]) >> lv, (int(parent[0][x1 - 1]) >> lv) + 1),
            (int(parent[1][y0]) >> lv, (int(parent[1][y1 - 1]) >> lv) + 1),
            (int(parent[2][z0]) >> lv, (int(parent[2][z1 - 1]) >> lv) + 1),
        )
        occ = hs.occluders[cx[0] : cx[1], cy[0] : cy[1], cz[0] : cz[1]]
        bits = int(np.bitwise_or.reduce(occ, axis=None))
        who = frozenset(n for k, n in enumerate(names) if k < 63 and bits >> k & 1)
        out.append((aabb(b), who))
    return out
