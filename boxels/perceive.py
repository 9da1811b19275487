"""Detections and a conservative partition from depth (and colour) frames.

The whole image pipeline, engine-free, so a saved frame from a real camera
goes through the same code as a simulated one:

1. cloud: check each depth image (:func:`boxels.depth.check_depth`),
   back-project it, fit the table plane over all cameras' points
   (:func:`boxels.cloud.fit_table`);
2. segmentation: colour classes per pixel, connected components of the
   pixels above the table inside the workspace (:func:`boxels.cloud.segment`);
3. fitting: segments of the same colour close together across cameras are
   fused, each gets an oriented box (:func:`boxels.cloud.fit_box`); a box
   whose points rest on another detection's top sits on it;
4. partition: the hidden set from the depth images as boxes
   (:func:`boxels.depth.hidden_regions`), fed to
   :func:`boxels.partition.build_partition` with the detections.

A segment within 2 px of the image border may belong to an object that
leaves the image: it is not reported (a warning says so), and the space
around it stays unknown (the hidden set treats everything outside the
image, and everything behind the measured surface, as hidden).

:func:`from_depth_files` reads a saved frame (``.npy`` float metres, or a
16-bit PNG in millimetres; 0 = no return), intrinsics and pose JSON and an
optional colour PNG: the function behind ``python -m boxels from-depth``.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from threadpoolctl import ThreadpoolController

from boxels.cloud import (
    MAX_FOOTPRINT,
    MAX_HEIGHT,
    PALETTE,
    UNKNOWN,
    BoxDetection,
    TablePlane,
    colour_labels,
    fit_box,
    fit_table,
    grow_segments,
    inside_workspace,
    min_area_rectangle,
    segment,
    surface_breaks,
)
from boxels.depth import (
    CameraModel,
    DepthError,
    NoiseBound,
    VisibilityBound,
    VoxelGrid,
    check_depth,
    hidden_regions,
    visibility_bound,
)
from boxels.geometry import AABB
from boxels.partition import Partition, build_partition
from boxels.scene import CameraSpec, ObjectSpec, SceneSpec, Workspace

__all__ = [
    "DepthFrame",
    "DepthConfig",
    "FramePerception",
    "perceive_frames",
    "partition_from_frames",
    "default_names",
    "camera_spec_of",
    "fit_into_workspace",
    "load_depth_image",
    "load_rgb_image",
    "from_depth_files",
]

_BORDER = 2  # [px] a segment this close to the image border may be cut by it


@functools.cache
def _blas() -> ThreadpoolController:
    return ThreadpoolController()  # the BLAS libraries loaded by now (numpy's, scipy's)


def _one_blas_thread(fn: Callable) -> Callable:
    """Run ``fn`` with BLAS on one thread (same results; the thread count is restored after).

    The pipeline's products are small (a frame's points by 3, thousands of
    points by 80 plane hypotheses): BLAS's own threads cost more than they
    save there, and on a shared 2-core machine they wait for each other
    (cloud, segmentation and fitting took about twice as long with 2 threads
    at load average 6).
    """

    @functools.wraps(fn)
    def run(*args, **kwargs):
        with _blas().limit(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return run


@dataclass(frozen=True)
class DepthFrame:
    """One camera's frame: its model, depth (H, W) [m, 0 = no return], colour (H, W, 3) or None.

    ``robot`` (H, W) bool, optional, marks the pixels that image the robot
    itself (a self-filter from its joint angles): they are never objects, and
    what lies behind them stays hidden.
    """

    camera: CameraModel
    depth: np.ndarray = field(repr=False)
    rgb: np.ndarray | None = field(default=None, repr=False)
    robot: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class DepthConfig:
    """Settings of the depth pipeline, carried whole.

    Attributes:
        noise: the sensor's depth-noise bound (sigma0 at 1 m, k sigmas).
        voxel: hidden-set voxel size [m] (x, y, z or one number).
        min_pixels: smallest segment reported [px].
        min_confidence: smallest colour confidence reported.
        table_tolerance: a point this close to the table plane [m] (plus
            3 sigma of its noise along the normal) is table.
        refine: levels of refinement of the hidden voxels (each halves the
            voxel at the hidden set only; 2: 5 mm from 2 cm).
        shadow_boxes: the most boxes covering the hidden set (before the
            object boxes are cut out of them).
        split_gain: the least volume a cut of a shadow box must save [m^3]
            (see :func:`boxels.depth.split_cover`).
        surface_breaks: cut segments where the surface breaks between
            pixels of one colour (:func:`boxels.cloud.surface_breaks`: a
            concave crease or an unexplained depth step), so two objects of
            one colour standing close come apart.
        strategy, leaf: partition strategy and leaf (see ``build_partition``).
    """

    noise: NoiseBound = NoiseBound()
    voxel: float | tuple[float, float, float] = 0.02
    min_pixels: int = 12
    min_confidence: float = 0.5
    table_tolerance: float = 0.004
    refine: int = 2
    shadow_boxes: int = 48
    split_gain: float = 1e-5
    surface_breaks: bool = True
    strategy: str = "semantic"
    leaf: float | str | None = None


@dataclass
class FramePerception:
    """What the frames showed.

    Attributes:
        detections: the objects, in a stable order (by colour, then x, then y).
        table: the fitted table plane.
        bounds: per camera, what its frame proves seen (owners index ``detections``).
        warnings: one line per thing worth knowing (objects cut by the border).
        timings: seconds per stage: ``cloud`` (checks, back-projection, table),
            ``segmentation``, ``fitting`` (boxes), ``hidden`` (seen bounds here;
            voxels and boxes added by :func:`partition_from_frames`) and
            ``partition``.
    """

    detections: list[BoxDetection]
    table: TablePlane
    bounds: list[VisibilityBound]
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)


@dataclass
class _Segment:
    camera: int
    pixels: np.ndarray  # flat indices
    points: np.ndarray  # (n, 3)
    colour: str
    confidence: float
    cut: bool


def _interior(labels: np.ndarray) -> np.ndarray:
    """Pixels whose 4 neighbours carry their label (anti-aliased edges are not)."""
    pad = np.pad(labels, 1, constant_values=-2)
    c = pad[1:-1, 1:-1]
    return (
        (pad[:-2, 1:-1] == c) & (pad[2:, 1:-1] == c) & (pad[1:-1, :-2] == c) & (pad[1:-1, 2:] == c)
    )


def _frame_segments(
    k: int,
    frame: DepthFrame,
    depth: np.ndarray,
    points: np.ndarray,
    table: TablePlane,
    workspace: Workspace,
    config: DepthConfig,
) -> tuple[list[_Segment], np.ndarray]:
    """Segments of one frame, and its table mask."""
    cam = frame.camera
    valid = (depth > 0) & np.isfinite(depth)
    # the cloud is finite (no-return pixels sit at the camera): no need to mask it first
    heights = np.where(valid, table.height(points), np.nan)
    rays = cam.rays()
    along = np.abs(rays @ table.normal) / cam.ray_lengths()
    finite = np.where(valid, depth, 0.0)
    tau = config.table_tolerance + 3.0 * config.noise.sigma0 * finite**2 * along
    with np.errstate(invalid="ignore"):
        is_table = valid & (np.abs(heights) < np.where(valid, tau, 0.0))
        above = valid & (heights >= np.where(valid, tau, 0.0))
    inws = above & inside_workspace(points, workspace, 0.01)
    if frame.robot is not None:
        if np.shape(frame.robot) != depth.shape:
            raise DepthError(
                f"robot mask has shape {np.shape(frame.robot)}; expected {depth.shape}",
                np.shape(frame.robot),
            )
        inws &= ~np.asarray(frame.robot, bool)
    label, conf, names = colour_labels(frame.rgb, depth.shape, where=inws)
    n_object = len(PALETTE) if frame.rgb is not None else 1
    objectish = (label >= 0) & (label < n_object)
    candidate = inws & objectish & _interior(label)
    if config.surface_breaks:
        candidate &= ~surface_breaks(
            finite, candidate, label, config.noise, surface=inws & objectish
        )
    groups = segment(points, candidate, label, finite, config.noise, min_pixels=config.min_pixels)
    h, w = depth.shape
    groups = grow_segments(groups, points, inws, 0.012 + 2.0 * config.noise(finite))
    out = []
    for g in groups:
        rows, cols = np.divmod(g, w)
        cut = bool(
            rows.min() <= _BORDER
            or cols.min() <= _BORDER
            or rows.max() >= h - 1 - _BORDER
            or cols.max() >= w - 1 - _BORDER
        )
        own = label.reshape(-1)[g]
        lab = int(np.bincount(own[own >= 0]).argmax())
        out.append(
            _Segment(
                camera=k,
                pixels=g,
                points=points.reshape(-1, 3)[g],
                colour=names[lab],
                confidence=float(np.mean(conf.reshape(-1)[g][own == lab]))
                if frame.rgb is not None
                else 0.0,
                cut=cut,
            )
        )
    return out, is_table


def _fuse(
    segments: list[_Segment], near: float = 0.01, share: float = 0.15
) -> list[list[_Segment]]:
    """Group segments of one colour seen by different cameras on the same object.

    Two views of one box share footprint: at least ``share`` of one segment's
    points lie within ``near`` [m] (horizontally) of the other's. Distinct
    objects stand ``GRASP_CLEARANCE`` (3.5 cm) apart, so they never do.
    """
    groups: list[list[_Segment]] = []
    trees: list[cKDTree] = []
    for s in segments:
        xy = s.points[:, :2]
        home = None
        for k, (g, tree) in enumerate(zip(groups, trees, strict=True)):
            if g[0].colour != s.colour or any(o.camera == s.camera for o in g):
                continue
            d, _ = tree.query(xy, distance_upper_bound=near)
            if np.mean(np.isfinite(d)) >= share:
                home = k
                break
            other = np.vstack([o.points[:, :2] for o in g])
            d, _ = cKDTree(xy).query(other, distance_upper_bound=near)
            if np.mean(np.isfinite(d)) >= share:
                home = k
                break
        if home is None:
            groups.append([s])
            trees.append(cKDTree(xy))
        else:
            groups[home].append(s)
            trees[home] = cKDTree(np.vstack([o.points[:, :2] for o in groups[home]]))
    return groups


def _footprint_side(points: np.ndarray) -> float:
    """Longest side [m] of the minimum-area rectangle around points' footprint."""
    _, axes = min_area_rectangle(points[:, :2])
    local = points[:, :2] @ axes.T
    hi, lo = np.percentile(local, [99, 1], axis=0)
    return float(np.max(hi - lo))


def _join_pieces(groups: list[list[_Segment]]) -> list[list[_Segment]]:
    """Join groups of one colour whose points together fit that colour's largest footprint.

    An object partly hidden by something in front of it (the tray under a
    cube) falls apart into pieces; two distinct objects of one colour never
    fit in one footprint of that class (:data:`boxels.cloud.MAX_FOOTPRINT`).
    """
    out = [list(g) for g in groups]
    joined = True
    while joined:
        joined = False
        for i in range(len(out)):
            limit = MAX_FOOTPRINT.get(out[i][0].colour)
            if limit is None:
                continue
            for j in range(i + 1, len(out)):
                if out[j][0].colour != out[i][0].colour:
                    continue
                pts = np.vstack([s.points for s in out[i] + out[j]])
                if _footprint_side(pts) <= limit:
                    out[i] = out[i] + out[j]
                    del out[j]
                    joined = True
                    break
            if joined:
                break
    return out


def _split_layers(group: list[_Segment], table: TablePlane) -> list[list[_Segment]]:
    """A segment group of a class taller than the class allows, cut into equal layers.

    Identical cubes stacked into a tower show no depth or colour edge between
    them; a tower of ``n`` is ``n`` layers of equal height (the stack goal's
    cubes share one size). Other groups are returned whole.
    """
    limit = MAX_HEIGHT.get(group[0].colour)
    if limit is None:
        return [group]
    heights = [table.height(seg.points) for seg in group]
    every = np.concatenate(heights)
    # measured from its own lowest point: a cube on the tray stands higher, not taller
    low, top = (float(v) for v in np.percentile(every, [2, 98]))
    n = math.ceil((top - low) / limit) if top - low > limit else 1
    if n < 2:
        return [group]
    edges = np.linspace(low, top, n + 1)
    edges[0], edges[-1] = -np.inf, np.inf
    layers = []
    for i in range(n):
        layer = []
        for seg, h in zip(group, heights, strict=True):
            sel = (h >= edges[i]) & (h < edges[i + 1])
            if sel.any():
                layer.append(replace(seg, pixels=seg.pixels[sel], points=seg.points[sel]))
        if layer:
            layers.append(layer)
    return layers


def _towers_footprints(final: list[tuple[BoxDetection, Any]]) -> list[tuple[BoxDetection, Any]]:
    """Identical cubes in a tower share the footprint of the one on top.

    A cube with another of its class (:data:`boxels.cloud.MAX_HEIGHT`) resting
    on it shows only its sides: its top face is covered, so its own points
    fit a skewed footprint. It takes the footprint of the cube on it (whose
    top face is seen), from the top of the tower down.
    """
    dets = [d for d, _ in final]
    order = sorted(range(len(dets)), key=lambda i: -dets[i].pos[2])
    for i in order:
        d = dets[i]
        if d.colour not in MAX_HEIGHT:
            continue
        top = d.pos[2] + d.size[2] / 2
        above = [
            j
            for j, u in enumerate(dets)
            if j != i
            and u.colour == d.colour
            and abs(u.pos[2] - u.size[2] / 2 - top) < 0.01
            and math.dist(u.pos[:2], d.pos[:2]) < max(d.size[:2]) / 2 + 0.02
        ]
        if above:
            u = dets[min(above, key=lambda j: math.dist(dets[j].pos[:2], d.pos[:2]))]
            dets[i] = replace(
                d,
                pos=(u.pos[0], u.pos[1], d.pos[2]),
                size=(u.size[0], u.size[1], d.size[2]),
                yaw=u.yaw,
            )
    return [(d, g) for d, (_, g) in zip(dets, final, strict=True)]


def _rests_on(
    det: BoxDetection, low: float, others: list[tuple[BoxDetection, float]], reach: float = 0.02
) -> float:
    """Height [m] of the top of a detection under ``det``, else 0 (on the table).

    Under means: its top is no higher than ``det``'s lowest point + 1 cm, and
    ``det``'s centre lies within ``reach`` [m] of its footprint (a support
    partly hidden by what stands on it is seen smaller than it is).
    """
    best = 0.0
    c = np.asarray(det.pos[:2])
    for other, top in others:
        if other is det or top > low + 0.01:
            continue
        ang = other.yaw
        local = np.array([[math.cos(ang), math.sin(ang)], [-math.sin(ang), math.cos(ang)]]) @ (
            c - np.asarray(other.pos[:2])
        )
        if np.all(np.abs(local) <= np.asarray(other.size[:2]) / 2 + reach):
            best = max(best, top)
    return best


@_one_blas_thread
def perceive_frames(
    frames: Sequence[DepthFrame], workspace: Workspace, config: DepthConfig = DepthConfig()
) -> FramePerception:
    """Detections and per-camera visibility from depth (and colour) frames.

    Raises:
        DepthError: a bad frame (shape, NaNs, colour shape) or no table in view.
    """
    if not frames:
        raise DepthError("no depth frames given", frames)
    t0 = time.perf_counter()
    depths, clouds = [], []
    for f in frames:
        d = check_depth(f.depth, f.camera)
        depths.append(d)
        finite = np.where(np.isfinite(d), d, 0.0)
        clouds.append(f.camera.back_project(finite))
    # every other row and column is plenty for the plane (and 4x cheaper)
    pool = np.concatenate(
        [
            c[::2, ::2][((d > 0) & np.isfinite(d))[::2, ::2]]
            for c, d in zip(clouds, depths, strict=True)
        ]
    )
    table = fit_table(pool)
    t1 = time.perf_counter()
    segments, tables, warnings = [], [], []
    for k, f in enumerate(frames):
        segs, is_table = _frame_segments(k, f, depths[k], clouds[k], table, workspace, config)
        segments.extend(segs)
        tables.append(is_table)
    t2 = time.perf_counter()
    fitted: list[tuple[BoxDetection, float, float, list[_Segment]]] = []
    groups = [layer for g in _join_pieces(_fuse(segments)) for layer in _split_layers(g, table)]
    for group in groups:
        if all(s.cut for s in group):
            c = np.median(np.vstack([s.points for s in group]), axis=0)
            cam = frames[group[0].camera].camera.name
            warnings.append(
                f"object cut by the image border of camera {cam!r} near "
                f"({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m: not detected, its space stays unknown"
            )
            continue
        pts = np.vstack([s.points for s in group])
        n = sum(len(s.pixels) for s in group)
        conf = sum(s.confidence * len(s.pixels) for s in group) / n
        if group[0].colour != UNKNOWN and conf < config.min_confidence:
            continue
        main = frames[max(group, key=lambda s: len(s.pixels)).camera].camera
        view = {"view": main.position, "sigma0": config.noise.sigma0, "pixel": 1.0 / main.fy}
        centre, size, yaw, top, low = fit_box(pts, table, **view)
        if top < 0.005:
            continue
        det = BoxDetection(
            tuple(float(v) for v in centre),
            tuple(float(v) for v in size),
            float(yaw),
            group[0].colour,
            float(conf),
            int(n),
            pts,
        )
        fitted.append((det, top, low, group))
    tops = [(d, top) for d, top, _, _ in fitted]
    final = []
    for det, _top, low, group in fitted:
        base = _rests_on(det, low, tops)
        if base > 0:
            main = frames[max(group, key=lambda s: len(s.pixels)).camera].camera
            view = {"view": main.position, "sigma0": config.noise.sigma0, "pixel": 1.0 / main.fy}
            centre, size, yaw, _, _ = fit_box(det.points, table, bottom=base, **view)
            det = BoxDetection(
                tuple(float(v) for v in centre),
                tuple(float(v) for v in size),
                float(yaw),
                det.colour,
                det.confidence,
                det.pixels,
                det.points,
            )
        final.append((det, group))
    final = _towers_footprints(final)
    final.sort(key=lambda dg: (dg[0].colour, round(dg[0].pos[0], 3), round(dg[0].pos[1], 3)))
    detections = [d for d, _ in final]
    owners = [np.full(d.shape, -1, int) for d in depths]
    for i, (_, group) in enumerate(final):
        for s in group:
            owners[s.camera].reshape(-1)[s.pixels] = i
    t3 = time.perf_counter()
    bounds = [
        visibility_bound(f.camera, depths[k], tables[k], owners[k], config.noise)
        for k, f in enumerate(frames)
    ]
    t4 = time.perf_counter()
    timings = {"cloud": t1 - t0, "segmentation": t2 - t1, "fitting": t3 - t2, "hidden": t4 - t3}
    return FramePerception(detections, table, bounds, warnings, timings)


def default_names(detections: Sequence[BoxDetection]) -> list[str]:
    """``<colour><k>`` per detection, counting per colour in order."""
    seen: dict[str, int] = {}
    out = []
    for d in detections:
        k = seen.get(d.colour, 0)
        seen[d.colour] = k + 1
        out.append(f"{d.colour}{k}")
    return out


def camera_spec_of(cam: CameraModel) -> CameraSpec:
    """A scene camera with the model's pose (look-at one metre ahead) and vertical FOV."""
    fovy = math.degrees(2 * math.atan(cam.height / (2 * cam.fy)))
    target = cam.position + cam.rotation[:, 2]
    return CameraSpec(cam.name, tuple(cam.position), tuple(target), fovy, cam.width, cam.height)


def fit_into_workspace(obj: ObjectSpec, ws: Workspace) -> ObjectSpec | None:
    """The object shifted up onto the workspace floor and shrunk to fit inside it (None if it cannot).

    A box fitted down to a table plane a fraction of a millimetre below the
    workspace floor would otherwise make an invalid scene.
    """
    lo, hi = obj.aabb()
    wlo, whi = np.asarray(ws.lo), np.asarray(ws.hi)
    pos, size = np.array(obj.pos), np.array(obj.size)
    if lo[2] < wlo[2]:
        pos[2] += wlo[2] - lo[2]
    top = pos[2] + size[2] / 2
    if top > whi[2]:
        size[2] -= top - whi[2]
        pos[2] -= (top - whi[2]) / 2
    over = np.maximum(wlo[:2] - lo[:2], 0) + np.maximum(hi[:2] - whi[:2], 0)
    if np.any(over > 0):
        shift = np.maximum(wlo[:2] - lo[:2], 0) - np.maximum(hi[:2] - whi[:2], 0)
        pos[:2] += shift / 2
        size[:2] -= over.max() * 2
    if np.any(size <= 1e-3):
        return None
    fixed = ObjectSpec(obj.name, tuple(size), tuple(pos), obj.yaw, obj.movable, obj.role)
    flo, fhi = fixed.aabb()
    if np.any(flo < wlo - 1e-7) or np.any(fhi > whi + 1e-7):
        return None
    return fixed


@_one_blas_thread
def partition_from_frames(
    perception: FramePerception,
    workspace: Workspace,
    cameras: Sequence[CameraSpec] | None = None,
    names: Sequence[str] | None = None,
    config: DepthConfig = DepthConfig(),
    goal: dict | None = None,
) -> tuple[Partition, SceneSpec]:
    """The partition of the perceived scene, with the hidden set from the depth frames.

    Args:
        perception: the output of :func:`perceive_frames`.
        workspace: the workspace box.
        cameras: the scene's cameras (default: from the camera models).
        names: one name per detection (default :func:`default_names`).
        config: voxel size, strategy and leaf.
        goal: the scene goal to carry into the perceived scene.

    Returns:
        The partition and the perceived scene (detections as objects).
    """
    t0 = time.perf_counter()
    names = list(default_names(perception.detections) if names is None else names)
    if len(names) != len(perception.detections):
        raise DepthError(f"{len(names)} names for {len(perception.detections)} detections", names)
    cams = tuple(cameras) if cameras else tuple(camera_spec_of(b.camera) for b in perception.bounds)
    table_z = perception.table.z_at(*(np.add(workspace.lo, workspace.hi)[:2] / 2))
    table_z = float(np.clip(table_z, workspace.lo[2], workspace.hi[2]))
    objects = []
    for d, n in zip(perception.detections, names, strict=True):
        obj = fit_into_workspace(d.to_object_spec(n), workspace)
        if obj is not None and not any(
            np.all(np.asarray(c.pos) >= obj.aabb()[0])
            and np.all(np.asarray(c.pos) <= obj.aabb()[1])
            for c in cams
        ):
            objects.append(obj)
    scene = SceneSpec(workspace, table_z, cams, tuple(objects), goal or {})
    ws = AABB(workspace.lo, workspace.hi)
    # the object boxels cover their own space: the shadows need not
    solid = [b for b in (AABB.from_object(o).intersection(ws) for o in objects) if b is not None]
    t1 = time.perf_counter()
    grid = VoxelGrid.over(workspace, config.voxel)
    regions = hidden_regions(
        grid,
        perception.bounds,
        names,
        levels=config.refine,
        max_boxes=config.shadow_boxes,
        min_gain=config.split_gain,
        solid=solid,
    )
    t2 = time.perf_counter()
    clipped = [(b.intersection(ws), who) for b, who in regions]
    part = build_partition(
        scene,
        config.strategy,
        config.leaf,
        hidden=[(b, who) for b, who in clipped if b is not None],
    )
    t3 = time.perf_counter()
    perception.timings["hidden"] = perception.timings.get("hidden", 0.0) + t2 - t1
    perception.timings["partition"] = t3 - t2 + t1 - t0
    return part, scene


# --- saved frames ----------------------------------------------------------------------


def load_depth_image(path: str | Path) -> np.ndarray:
    """A depth image [m] from ``.npy`` (float metres) or a 16-bit PNG (millimetres); 0 = no return.

    Raises:
        DepthError: unreadable file or unsupported format.
    """
    path = Path(path)
    try:
        if path.suffix.lower() == ".npy":
            return np.asarray(np.load(path, allow_pickle=False), float)
        if path.suffix.lower() == ".png":
            from PIL import Image

            with Image.open(path) as im:
                arr = np.asarray(im)
            if arr.dtype != np.uint16 and arr.dtype != np.int32:
                raise DepthError(
                    f"depth PNG {str(path)!r} has dtype {arr.dtype}; expected 16-bit millimetres",
                    arr.dtype,
                )
            return arr.astype(float) / 1000.0
    except DepthError:
        raise
    except Exception as exc:  # noqa: BLE001 - any read failure is one line for the user
        raise DepthError(f"cannot read depth image {str(path)!r}: {exc}", str(path)) from None
    raise DepthError(
        f"depth image {str(path)!r}: expected .npy (metres) or .png (16-bit mm)", str(path)
    )


def load_rgb_image(path: str | Path) -> np.ndarray:
    """A colour image (H, W, 3) uint8 from any format PIL reads."""
    try:
        from PIL import Image

        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except Exception as exc:  # noqa: BLE001
        raise DepthError(f"cannot read colour image {str(path)!r}: {exc}", str(path)) from None


def from_depth_files(
    depth_path: str | Path,
    intrinsics_path: str | Path,
    workspace: Workspace,
    rgb_path: str | Path | None = None,
    config: DepthConfig = DepthConfig(),
) -> dict[str, Any]:
    """Detections and partition JSON from one saved frame (``python -m boxels from-depth``).

    Args:
        depth_path: ``.npy`` float metres or 16-bit ``.png`` millimetres.
        intrinsics_path: JSON of :meth:`boxels.depth.CameraModel.from_dict`.
        workspace: the workspace box.
        rgb_path: optional colour image of the same size.
        config: pipeline settings.

    Returns:
        ``{"detections": [...], "partition": {...}, "warnings": [...]}``.

    Raises:
        DepthError: unreadable or inconsistent input, or no table in view.
    """
    try:
        doc = json.loads(Path(intrinsics_path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DepthError(
            f"cannot read intrinsics {str(intrinsics_path)!r}: {exc}", str(intrinsics_path)
        ) from None
    cam = CameraModel.from_dict(doc)
    rgb = load_rgb_image(rgb_path) if rgb_path is not None else None
    frame = DepthFrame(cam, load_depth_image(depth_path), rgb)
    perception = perceive_frames([frame], workspace, config)
    part, _ = partition_from_frames(perception, workspace, config=config)
    return {
        "detections": [d.to_dict() for d in perception.detections],
        "partition": part.to_dict(),
        "warnings": perception.warnings,
    }
