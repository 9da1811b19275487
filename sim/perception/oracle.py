"""Oracle perception through the backend's ray casts (thesis 4.4.3).

An object is *detected* when some camera's ray to some point of its true
surface (1 mm inside a box's corner, a cylinder's rim or a mesh's vertex,
:func:`boxels.shapes.local_aim_points`; inside that camera's view frustum)
reaches the object before any other object or the table: the oracle reads the
object's true pose and shape to know where to aim, but only the camera's
sightlines (the engine's ray casts against the true shapes) decide what is
reported. Detections report the bounding box and the shape. Everything the
planner learns about the world goes through :func:`detect` and
:func:`sense_region`, never through the simulator's hidden state.

``sense_region`` looks into a box of space (a boxel): when the camera's view
into it is clear it reports what is there (the object sought, other objects
newly revealed, or nothing); when objects outside the region block the view
it says so and names them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from boxels import shapes
from boxels.frustum import ViewFrustum
from boxels.scene import CORNER_SIGNS, CameraSpec, ObjectSpec, SceneSpec
from sim.engines.base import PhysicsBackend
from sim.errors import SimError

__all__ = [
    "PerceptionError",
    "Detection",
    "Observation",
    "FOUND",
    "EMPTY",
    "REVEALED",
    "BLOCKED",
    "OCCUPIED",
    "corner_aims",
    "quat_to_matrix",
    "detect",
    "detections_scene",
    "sense_region",
    "sense_status",
]

FOUND, EMPTY, REVEALED, BLOCKED, OCCUPIED = "found", "empty", "revealed", "blocked", "occupied"
_CORNER_INSET = 1e-3  # [m]
_UPRIGHT_COS = math.cos(math.radians(10.0))  # a body axis this close to vertical stands upright


class PerceptionError(SimError, ValueError):
    """Bad perception input (unknown camera, degenerate region).

    Attributes:
        value: the offending value.
    """


@dataclass(frozen=True)
class Detection:
    """One detected object.

    Attributes:
        name: object name.
        size: full box extents (3,) [m].
        pos: box centre (3,) [m].
        quat: orientation (4,) wxyz.
        yaw: rotation about world z [rad] (of the box's x axis).
        visible_corners: number of (camera, aim point) sightlines that reached it
            (aim points: a box's 8 corners, a cylinder's rims, a mesh's vertices).
        movable: False for fixed objects (the tray).
        shape, radius, mesh: the object's shape (``boxels.shapes``); ``size``
            and ``pos`` are its bounding box.
    """

    name: str
    size: tuple[float, float, float]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    yaw: float
    visible_corners: int
    movable: bool = True
    shape: str = "box"
    radius: float | None = None
    mesh: str | None = None

    def to_object_spec(self) -> ObjectSpec:
        """As a scene object (role ``cube``/``tray``; ground-truth roles are not perceived).

        A scene object turns about z only, so a toppled object is reported by
        a box that holds it: resting on another face (a body axis within 10
        deg of vertical), the box with its extents permuted (a fallen cylinder
        or mesh becomes that box); leaning, its axis-aligned bounding box.
        """
        size, yaw, shape = self.size, self.yaw, self.shape
        rot = quat_to_matrix(self.quat)
        k = int(np.argmax(np.abs(rot[2])))
        if k != 2 or abs(rot[2, 2]) < _UPRIGHT_COS:
            shape = "box"
            if abs(rot[2, k]) >= _UPRIGHT_COS:  # on another face: that axis is its height
                i, j = (a for a in range(3) if a != k)
                size = (self.size[i], self.size[j], self.size[k])
                yaw = _quantize(math.atan2(rot[1, i], rot[0, i]))
            else:
                lo, hi = self.aabb()
                size, yaw = tuple(float(v) for v in hi - lo), 0.0
        upright = shape == self.shape
        return ObjectSpec(
            name=self.name,
            size=size,
            pos=self.pos,
            yaw=yaw,
            movable=self.movable,
            role="cube" if self.movable else "tray",
            shape=shape,
            radius=self.radius if upright else None,
            mesh=self.mesh if upright else None,
        )

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds of the (possibly tilted) box: (lo, hi) [m]."""
        corners = _corners(np.asarray(self.size) / 2, np.asarray(self.pos), np.asarray(self.quat))
        return corners.min(axis=0), corners.max(axis=0)


@dataclass(frozen=True)
class Observation:
    """The result of sensing one region.

    Attributes:
        status: ``found`` (the sought object is in the region), ``revealed``
            (other, previously unknown objects are), ``empty`` (view clear,
            nothing there), ``occupied`` (view clear, only already known
            objects other than the sought one there) or ``blocked`` (objects outside the region hide part
            of it; nothing can be concluded about that part).
        region: (lo, hi) of the region [m].
        sought: the object looked for, if any.
        objects: every object detected in the region.
        revealed: those not in ``known`` and not the sought object.
        blocked_by: objects outside the region that block sightlines into it.
        visible_fraction: share of the region's sample points some camera sees
            (directly, or up to an object inside the region).
    """

    status: str
    region: tuple[tuple[float, float, float], tuple[float, float, float]]
    sought: str | None = None
    objects: tuple[Detection, ...] = ()
    revealed: tuple[Detection, ...] = ()
    blocked_by: tuple[str, ...] = ()
    visible_fraction: float = 1.0
    detections: tuple[Detection, ...] = field(default=(), repr=False)

    @property
    def found(self) -> bool:
        return self.status == FOUND

    @property
    def clear(self) -> bool:
        return self.status != BLOCKED

    def object(self, name: str) -> Detection | None:
        return next((d for d in self.objects if d.name == name), None)


# --- geometry ------------------------------------------------------------------------


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (w, x, y, z) (normalised first)."""
    q = np.asarray(q, float)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _corners(half: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    return (CORNER_SIGNS * half) @ quat_to_matrix(quat).T + pos


def corner_aims(
    half: np.ndarray, pos: np.ndarray, quat: np.ndarray, inset: float = _CORNER_INSET
) -> np.ndarray:
    """The 8 corners of a box moved ``inset`` [m] towards its centre, (8, 3)."""
    corners = _corners(np.asarray(half, float), np.asarray(pos, float), np.asarray(quat, float))
    d = np.asarray(pos, float) - corners
    return corners + inset * d / np.linalg.norm(d, axis=1, keepdims=True)


def _cameras_of(backend: PhysicsBackend, cameras) -> tuple[CameraSpec, ...]:
    scene: SceneSpec = backend.scene
    if cameras is None:
        return scene.cameras
    by_name = {c.name: c for c in scene.cameras}
    out = []
    for c in cameras:
        if isinstance(c, CameraSpec):
            out.append(c)
        elif c in by_name:
            out.append(by_name[c])
        else:
            raise PerceptionError(f"unknown camera {c!r}; cameras: {sorted(by_name)}", c)
    return tuple(out)


def _yaw_of(quat: np.ndarray) -> float:
    x_axis = quat_to_matrix(quat)[:, 0]
    return math.atan2(x_axis[1], x_axis[0])


# Detections are reported at a nanometre / nanoradian resolution: engines differ
# in round-off (PyBullet's quaternions sit ~1e-16 rad from MuJoCo's), and that
# noise alone used to flip exact face tests in the partition.
DETECTION_DECIMALS = 9


def _quantize(value: float) -> float:
    return round(float(value), DETECTION_DECIMALS) + 0.0  # + 0.0: no negative zero


# --- detection -----------------------------------------------------------------------


def detect(backend: PhysicsBackend, cameras=None) -> list[Detection]:
    """Objects some camera sees (a ray to a corner in its view frustum reaches them first), in scene order.

    Args:
        backend: the physics world.
        cameras: camera names or specs; default all the scene's cameras.

    Returns:
        Detections of the visible objects only; the held object counts too
        when a camera sees it.
    """
    cams = _cameras_of(backend, cameras)
    names = backend.object_names()
    aims, owners, poses = [], [], {}
    for i, name in enumerate(names):
        pos, quat = backend.object_pose(name)
        poses[name] = (pos, quat)
        points = _object_aims(backend, name, pos, quat)
        aims.append(points)
        owners.append(np.full(len(points), i))
    if not names:
        return []
    points = np.concatenate(aims)  # (K, 3): 8 per box
    owner = np.concatenate(owners)
    seen = np.zeros(len(names), int)
    for cam in cams:
        in_view = ViewFrustum.from_camera(cam).contains_points(points)  # (K,)
        origins = np.repeat(np.asarray(cam.pos, float)[None], len(points), axis=0)
        hits = backend.ray_cast(origins, points)
        for i, hit in enumerate(hits):
            if in_view[i] and hit.body == names[owner[i]]:
                seen[owner[i]] += 1
    out = []
    for i, name in enumerate(names):
        if seen[i] == 0:
            continue
        pos, quat = poses[name]
        spec = _scene_object(backend, name)
        out.append(
            Detection(
                name=name,
                size=tuple(float(s) for s in backend.object_size(name)),
                pos=tuple(_quantize(v) for v in pos),
                quat=tuple(float(v) for v in quat),
                yaw=_quantize(_yaw_of(quat)),
                visible_corners=int(seen[i]),
                movable=backend.object_movable(name),
                shape=spec.shape if spec else "box",
                radius=spec.radius if spec else None,
                mesh=spec.mesh if spec else None,
            )
        )
    return out


def _scene_object(backend: PhysicsBackend, name: str) -> ObjectSpec | None:
    try:
        return backend.scene.object(name)
    except KeyError:
        return None


def _object_aims(backend: PhysicsBackend, name: str, pos: np.ndarray, quat: np.ndarray):
    """Sightline targets on an object's true surface: a box's corners, a cylinder's rims, a mesh's vertices."""
    spec = _scene_object(backend, name)
    if spec is None or spec.shape == "box":
        return corner_aims(backend.object_size(name) / 2, pos, quat)
    return shapes.aim_points(spec, pos, quat_to_matrix(quat), inset=_CORNER_INSET)


def detections_scene(
    backend: PhysicsBackend, detections: list[Detection] | None = None
) -> SceneSpec:
    """The scene as the robot perceives it: workspace, cameras, goal and the detected objects.

    This is the partition's input (the same JSON contract as the ground
    truth, with only detected objects and no hidden flags).
    """
    dets = detect(backend) if detections is None else detections
    scene: SceneSpec = backend.scene
    return scene.with_objects([d.to_object_spec() for d in dets])


# --- region sensing ------------------------------------------------------------------


def _region_samples(
    lo: np.ndarray, hi: np.ndarray, spacing: float, max_per_axis: int
) -> np.ndarray:
    axes = []
    for a, b in zip(lo, hi, strict=True):
        n = int(min(max_per_axis, max(2, math.ceil((b - a) / spacing) + 1)))
        # keep samples strictly inside so a ray to one is a ray into the region
        axes.append(
            np.linspace(a, b, n + 2)[1:-1]
            if n > 2
            else np.array([a + (b - a) * 0.25, a + (b - a) * 0.75])
        )
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid


def _overlap_fraction(det: Detection, lo: np.ndarray, hi: np.ndarray) -> float:
    dlo, dhi = det.aabb()
    inter = np.clip(np.minimum(dhi, hi) - np.maximum(dlo, lo), 0.0, None)
    vol = float(np.prod(dhi - dlo))
    return float(np.prod(inter)) / vol if vol > 0 else 0.0


def sense_status(sought: str | None, inside: Iterable[str], all_seen: bool, revealed: bool) -> str:
    """The sound rule every perception decides a look by.

    Found when the sought object is in the region; otherwise blocked unless
    every sample of the region was seen (a region is never empty unless seen);
    then revealed (unknown objects there), found (nothing sought, something
    there), occupied (only known objects) or empty.
    """
    inside = set(inside)
    if sought is not None and sought in inside:
        return FOUND
    if not all_seen:
        return BLOCKED
    if revealed:
        return REVEALED
    if inside:
        return FOUND if sought is None else OCCUPIED
    return EMPTY


def sense_region(
    backend: PhysicsBackend,
    box_lo,
    box_hi,
    sought: str | None = None,
    *,
    known: set[str] | frozenset[str] = frozenset(),
    cameras=None,
    spacing: float = 0.02,
    max_per_axis: int = 7,
    min_overlap: float = 0.5,
) -> Observation:
    """Look into the region ``[box_lo, box_hi]`` with the cameras.

    Args:
        backend: the physics world.
        box_lo, box_hi: region corners (3,) [m].
        sought: the object the plan expects there (None: just look).
        known: names the caller already knows; detected objects in the region
            outside this set (and not ``sought``) are reported as revealed.
        cameras: camera names or specs (default: all).
        spacing: sample spacing inside the region [m] (at most
            ``max_per_axis`` samples per axis).
        min_overlap: share of a detected object's box that must lie in the
            region for it to count as in the region.

    Returns:
        Observation: see its fields. ``found`` wins whenever the sought
        object is detected in the region, even if part of the view is
        blocked; ``blocked`` is reported only when the sought object was
        not seen and some sightline into the region is stopped by an
        object outside it.

    Raises:
        PerceptionError: the region is degenerate or not finite.
    """
    lo, hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    if (
        lo.shape != (3,)
        or hi.shape != (3,)
        or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)))
    ):
        raise PerceptionError(
            f"region corners must be 3 finite numbers, got {lo.tolist()} and {hi.tolist()}",
            (lo, hi),
        )
    if np.any(hi <= lo):
        raise PerceptionError(
            f"region is empty: hi {hi.tolist()} must exceed lo {lo.tolist()} on every axis",
            (lo, hi),
        )
    cams = _cameras_of(backend, cameras)
    detections = detect(backend, cams)
    inside = [d for d in detections if _overlap_fraction(d, lo, hi) >= min_overlap]
    inside_names = {d.name for d in inside}
    all_names = set(backend.object_names())
    table_z = backend.scene.table_height
    samples = _region_samples(
        np.maximum(lo, [-np.inf, -np.inf, table_z + 1e-3]), hi, spacing, max_per_axis
    )

    # rays may stop at an object that lies (mostly) in the region: that is its content;
    # stopping at any other object before the sample means the view is blocked
    touching = set()
    for name in all_names:
        pos, quat = backend.object_pose(name)
        c = _corners(backend.object_size(name) / 2, pos, quat)
        clo, chi = c.min(axis=0), c.max(axis=0)
        inter = np.clip(np.minimum(chi, hi) - np.maximum(clo, lo), 0.0, None)
        if np.prod(inter) >= min_overlap * np.prod(chi - clo):
            touching.add(name)
    seen = np.zeros(len(samples), bool)
    blockers: set[str] = set()
    for cam in cams:
        # a camera sees only what lies in its view frustum (field of view, near, far)
        in_view = ViewFrustum.from_camera(cam).contains_points(samples)
        origins = np.repeat(np.asarray(cam.pos, float)[None], len(samples), axis=0)
        hits = backend.ray_cast(origins, samples)
        for i, hit in enumerate(hits):
            if not in_view[i]:
                continue
            if hit.body is None or hit.fraction >= 1.0 - 1e-9 or hit.body in touching:
                seen[i] = True
            elif hit.body in all_names:
                blockers.add(hit.body)
            # else the table (or another fixed body) is in the way: not seen
    visible_fraction = float(seen.mean()) if len(seen) else 1.0
    region = (tuple(float(v) for v in lo), tuple(float(v) for v in hi))
    revealed = tuple(d for d in inside if d.name != sought and d.name not in known)
    blocked_by = tuple(sorted(blockers)) if not seen.all() else ()
    status = sense_status(sought, inside_names, bool(seen.all()), bool(revealed))
    return Observation(
        status=status,
        region=region,
        sought=sought,
        objects=tuple(inside),
        revealed=revealed,
        blocked_by=blocked_by,
        visible_fraction=visible_fraction,
        detections=tuple(detections),
    )
