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
  some pixel of that footprint (a range-minimum query). With several cameras
  a voxel is hidden when it is hidden for every one of them.
- :func:`cover_boxes`: the hidden voxels, grouped by the set of objects in
  front of them, as disjoint boxes (greedy merge along z, then x, then y).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from scipy import ndimage

from boxels.errors import BoxelError
from boxels.geometry import AABB, row_norms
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


def _camera_hidden(grid: VoxelGrid, bound: VisibilityBound) -> tuple[np.ndarray, np.ndarray]:
    """One camera: hidden voxels (nx, ny, nz) and the bitmask of detections in front of each."""
    cam = bound.camera
    u, v, z = cam.project(grid.nodes())

    def corners(a: np.ndarray, op) -> np.ndarray:
        out = a[:-1, :-1, :-1]
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    out = op(
                        out,
                        a[
                            dx : a.shape[0] - 1 + dx,
                            dy : a.shape[1] - 1 + dy,
                            dz : a.shape[2] - 1 + dz,
                        ],
                    )
        return out

    zmin, zmax = corners(z, np.minimum), corners(z, np.maximum)
    front = zmin > _NEAR
    uu = np.where(np.isfinite(u), u, 0.0)
    vv = np.where(np.isfinite(v), v, 0.0)
    c0 = np.floor(corners(uu, np.minimum)).astype(int)
    c1 = np.floor(corners(uu, np.maximum)).astype(int)
    r0 = np.floor(corners(vv, np.minimum)).astype(int)
    r1 = np.floor(corners(vv, np.maximum)).astype(int)
    inside = front & (c0 >= 0) & (r0 >= 0) & (c1 < cam.width) & (r1 < cam.height)
    hidden = ~inside
    if inside.any():
        q = np.nonzero(inside)
        rq0, rq1, cq0, cq1 = r0[q], r1[q], c0[q], c1[q]
        rmq = _RangeMin(bound.seen, int((rq1 - rq0).max()) + 1, int((cq1 - cq0).max()) + 1)
        hidden[q] = zmax[q] > rmq.query(rq0, rq1, cq0, cq1)
    mask = np.zeros(hidden.shape, np.int64)
    if (bound.owner >= 0).any() and hidden.any():
        h = np.nonzero(hidden)
        nodes = grid.nodes()
        probes = [grid.centres()[h]]
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    probes.append(nodes[h[0] + dx, h[1] + dy, h[2] + dz])
        acc = np.zeros(len(h[0]), np.int64)
        for p in probes:
            pu, pv, pz = cam.project(p)
            ok = (pz > _NEAR) & np.isfinite(pu) & np.isfinite(pv)
            j = np.clip(np.floor(np.where(ok, pu, 0)).astype(int), 0, cam.width - 1)
            i = np.clip(np.floor(np.where(ok, pv, 0)).astype(int), 0, cam.height - 1)
            own = bound.owner[i, j]
            hit = ok & (own >= 0) & (own < 63) & (bound.seen[i, j] < zmax[h])
            acc |= np.where(hit, np.left_shift(np.int64(1), np.clip(own, 0, 62)), 0)
        mask[h] = acc
    return hidden, mask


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
    hidden = np.ones(grid.shape, bool)
    mask = np.zeros(grid.shape, np.int64)
    for b in bounds:
        h, m = _camera_hidden(grid, b)
        hidden &= h
        mask |= m
    return hidden, np.where(hidden, mask, 0)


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


def hidden_regions(
    grid: VoxelGrid,
    bounds: Sequence[VisibilityBound],
    names: Sequence[str],
    density: float = 0.75,
) -> list[tuple[AABB, frozenset[str]]]:
    """The hidden set as disjoint boxes with the names of the detections in front of them.

    The input of :func:`boxels.partition.build_partition`'s ``hidden``: a box
    lists every detection in front of any of its voxels for some camera.
    """
    hidden, mask = hidden_voxels(grid, bounds)
    ex, ey, ez = grid.edges
    out = []
    for x0, x1, y0, y1, z0, z1 in cover_boxes(grid, hidden, density):
        bits = int(np.bitwise_or.reduce(mask[x0:x1, y0:y1, z0:z1], axis=None))
        who = frozenset(n for k, n in enumerate(names) if k < 63 and bits >> k & 1)
        box = AABB(
            (float(ex[x0]), float(ey[y0]), float(ez[z0])),
            (float(ex[x1]), float(ey[y1]), float(ez[z1])),
        )
        out.append((box, who))
    return out
