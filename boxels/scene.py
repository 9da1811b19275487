"""Scene specification: workspace, cameras, objects and goal, with JSON I/O.

The same format serves the ground-truth scene (from ``sim.scenes``) and the
robot's detections (the partition's input): a detection list is a scene whose
``objects`` holds only what some camera sees. Units are metres and radians in
the world frame; the table top is the plane ``z = table_height``.

Every loader validates what it reads and raises :class:`SceneError` naming the
offending field (a dotted path such as ``objects[2].size``) and what is
allowed, so a malformed file never half-loads.
"""

from __future__ import annotations

import json
import math
import reprlib
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from boxels.errors import BoxelError, SceneError
from boxels.meshes import mesh_catalogue, resolve_mesh

__all__ = [
    "BoxelError",
    "SceneError",
    "Workspace",
    "CameraSpec",
    "ObjectSpec",
    "SceneSpec",
    "ROLES",
    "GOAL_KINDS",
    "SHAPES",
    "CORNER_SIGNS",
    "DEFAULT_NEAR",
    "DEFAULT_FAR",
    "OVERLAP_TOL",
    "overlap_depth",
    "SceneWarning",
    "load_scene",
    "save_scene",
]

#: ``distractor``: clutter that hides nothing in particular; ``fixture``: a fixed part of the
#: world the robot knows a priori (a map), such as a shelf's boards and walls.
ROLES = ("occluder", "target", "hidden", "visible", "tray", "cube", "distractor", "fixture")
GOAL_KINDS = ("holding", "stack", "find-and-tray-stack")
#: Signs of a box's 8 corners from its centre, (8, 3), in the order of ``ObjectSpec.corners``.
DEFAULT_NEAR = 0.05  # [m] nearest depth a camera sees
DEFAULT_FAR = 10.0  # [m] farthest depth a camera sees
MAX_PIXELS = 100_000  # [px] largest accepted image side
OVERLAP_TOL = 1e-3  # [m] interpenetration allowed between objects (settling in a stack)
CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


ROOT_KEYS = ("workspace", "table_height", "cameras", "objects", "goal", "seed", "difficulty")
WORKSPACE_KEYS = ("lo", "hi")
CAMERA_KEYS = ("name", "pos", "target", "fovy", "width", "height", "near", "far")
OBJECT_KEYS = ("name", "size", "pos", "yaw", "movable", "role", "hidden", "shape", "radius", "mesh")
#: Object shapes a scene may hold; ``size`` is always the shape's bounding box.
SHAPES = ("box", "cylinder", "mesh")
#: Optional identity cues any goal may carry for perception from images (name -> palette
#: colour, name -> [x, y, z] size in m; see docs/depth_perception.md, "Identity").
GOAL_CUES = ("colours", "sizes")
GOAL_KEYS = {
    "holding": ("kind", "target", *GOAL_CUES),
    "stack": ("kind", "on", *GOAL_CUES),
    "find-and-tray-stack": ("kind", "tray", "base", "target", "on", *GOAL_CUES),
}
MAX_ID = 2**63  # seeds and difficulties are integers of magnitude below this


class SceneWarning(UserWarning):
    """A scene document holds something that is ignored (an unknown key)."""


# --- validation helpers -------------------------------------------------------


def _known_keys(d: dict, allowed: tuple[str, ...], where: str, strict: bool) -> None:
    """Warn about (or, strict, refuse) keys that are not in ``allowed``."""
    for key in sorted(set(d) - set(allowed), key=str):
        path = f"{where}.{key}" if where else str(key)
        message = f"unknown key {_show(key)}; allowed: {', '.join(allowed)}"
        if strict:
            raise SceneError(path, message, key)
        warnings.warn(f"{path}: {message} (ignored)", SceneWarning, stacklevel=4)


def _check_goal_cues(goal: dict) -> None:
    """``goal["colours"]``: name -> colour name; ``goal["sizes"]``: name -> 3 sizes > 0 [m]."""
    for key, ok, wanted in (
        ("colours", lambda v: isinstance(v, str) and bool(v), "a colour name"),
        (
            "sizes",
            lambda v: (
                isinstance(v, (list, tuple))
                and len(v) == 3
                and all(
                    isinstance(x, (int, float))
                    and not isinstance(x, bool)
                    and math.isfinite(x)
                    and x > 0
                    for x in v
                )
            ),
            "[x, y, z]: three positive numbers in m",
        ),
    ):
        if key not in goal:
            continue
        cues = goal[key]
        if not isinstance(cues, dict):
            raise SceneError(
                f"goal.{key}", f"must map goal names to {wanted}, got {_show(cues)}", cues
            )
        for name, v in cues.items():
            if not ok(v):
                raise SceneError(f"goal.{key}.{name}", f"must be {wanted}, got {_show(v)}", v)


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict = 3, 6, 6
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 60, 60, 40


def _show(value: Any) -> str:
    """A short repr for messages: a bad value may be a 10**400 or a list nested 900 deep."""
    return _REPR.repr(value)


def _as_float(value: int | float) -> float:
    """``float(value)``, or inf for an integer beyond the float range (e.g. 10**400)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def _require(d: dict, key: str, where: str) -> Any:
    if not isinstance(d, dict):
        raise SceneError(where or "<root>", f"expected a JSON object, got {type(d).__name__}", d)
    if key not in d:
        path = f"{where}.{key}" if where else key
        raise SceneError(path, f"missing required key (present keys: {sorted(d)})")
    return d[key]


def _vec(value: Any, where: str, n: int = 3) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise SceneError(where, f"expected a list of {n} numbers, got {_show(value)}", value)
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SceneError(f"{where}[{i}]", f"expected a number, got {_show(v)}", v)
        if not math.isfinite(_as_float(v)):
            raise SceneError(f"{where}[{i}]", f"must be finite, got {_show(v)}", v)
        out.append(float(v))
    return tuple(out)


def _num(value: Any, where: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(where, f"expected a number, got {_show(value)}", value)
    if not math.isfinite(_as_float(value)):
        raise SceneError(where, f"must be finite, got {_show(value)}", value)
    if positive and value <= 0:
        raise SceneError(where, f"must be > 0, got {_show(value)}", value)
    return float(value)


# --- dataclasses -------------------------------------------------------------


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned workspace box [m]; every boxel lies inside it."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo = _vec(list(self.lo), "workspace.lo")
        hi = _vec(list(self.hi), "workspace.hi")
        for i, axis in enumerate("xyz"):
            if hi[i] <= lo[i]:
                raise SceneError(
                    f"workspace.hi[{i}]",
                    f"workspace is degenerate along {axis}: hi={hi[i]} must exceed lo={lo[i]}",
                    hi[i],
                )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def size(self) -> np.ndarray:
        return np.subtract(self.hi, self.lo)

    def to_dict(self) -> dict:
        return {"lo": list(self.lo), "hi": list(self.hi)}

    @classmethod
    def from_dict(cls, d: Any, where: str = "workspace", strict: bool = False) -> Workspace:
        _require(d, "lo", where)
        _known_keys(d, WORKSPACE_KEYS, where, strict)
        return cls(
            _vec(_require(d, "lo", where), f"{where}.lo"),
            _vec(_require(d, "hi", where), f"{where}.hi"),
        )


@dataclass(frozen=True)
class CameraSpec:
    """A fixed pinhole camera.

    Attributes:
        name: unique camera name.
        pos: optical centre [m].
        target: a point on the optical axis [m] (the camera looks at it).
        fovy: vertical field of view [deg], in (0, 180).
        width, height: image size [px]; the horizontal field of view follows
            from the aspect ratio, as in MuJoCo.
        near, far: range of depths along the optical axis the camera sees
            [m], ``0 < near < far``.
    """

    name: str
    pos: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy: float = 45.0
    width: int = 320
    height: int = 240
    near: float = DEFAULT_NEAR
    far: float = DEFAULT_FAR

    def __post_init__(self) -> None:
        where = f"cameras[{self.name}]"
        pos = _vec(list(self.pos), f"{where}.pos")
        target = _vec(list(self.target), f"{where}.target")
        if np.allclose(pos, target):
            raise SceneError(
                f"{where}.target", "camera target must differ from its position", target
            )
        fovy = _num(self.fovy, f"{where}.fovy", positive=True)
        if fovy >= 180:
            raise SceneError(f"{where}.fovy", f"must be in (0, 180) degrees, got {fovy}", fovy)
        for key in ("width", "height"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 < v <= MAX_PIXELS:
                raise SceneError(
                    f"{where}.{key}",
                    f"must be an integer in [1, {MAX_PIXELS}] px, got {_show(v)}",
                    v,
                )
        near = _num(self.near, f"{where}.near", positive=True)
        far = _num(self.far, f"{where}.far", positive=True)
        if far <= near:
            raise SceneError(f"{where}.far", f"must exceed near={near} m, got {far}", far)
        object.__setattr__(self, "pos", pos)
        object.__setattr__(self, "target", target)
        object.__setattr__(self, "fovy", fovy)
        object.__setattr__(self, "near", near)
        object.__setattr__(self, "far", far)

    def frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit ``(right, up, forward)`` axes in the world frame, as MuJoCo's ``xyaxes`` place the camera.

        Image up is world +z projected; a camera looking straight down or up
        takes world +y as image up.
        """
        forward = np.subtract(self.target, self.pos)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, (0.0, 0.0, 1.0))
        if np.linalg.norm(right) < 1e-9:
            right = np.cross(forward, (0.0, 1.0, 0.0))
        right /= np.linalg.norm(right)
        return right, np.cross(right, forward), forward

    @property
    def tan_half_fov(self) -> tuple[float, float]:
        """Tangents of the half fields of view, horizontal and vertical."""
        tv = math.tan(math.radians(self.fovy) / 2.0)
        return tv * self.width / self.height, tv

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "pos": list(self.pos),
            "target": list(self.target),
            "fovy": self.fovy,
            "width": self.width,
            "height": self.height,
            "near": self.near,
            "far": self.far,
        }

    @classmethod
    def from_dict(cls, d: Any, where: str, strict: bool = False) -> CameraSpec:
        name = _require(d, "name", where)
        _known_keys(d, CAMERA_KEYS, where, strict)
        if not isinstance(name, str) or not name:
            raise SceneError(
                f"{where}.name", f"must be a non-empty string, got {_show(name)}", name
            )
        return cls(
            name=name,
            pos=_vec(_require(d, "pos", where), f"{where}.pos"),
            target=_vec(_require(d, "target", where), f"{where}.target"),
            fovy=_num(d.get("fovy", 45.0), f"{where}.fovy", positive=True),
            width=d.get("width", 320),
            height=d.get("height", 240),
            near=_num(d.get("near", DEFAULT_NEAR), f"{where}.near", positive=True),
            far=_num(d.get("far", DEFAULT_FAR), f"{where}.far", positive=True),
        )


@dataclass(frozen=True)
class ObjectSpec:
    """An object: bounding-box extents ``size`` [m], centre ``pos`` [m], ``yaw`` [rad].

    ``shape`` is ``box`` (the default), ``cylinder`` (upright; ``radius`` [m],
    at most half the smaller footprint side, defaults to it) or ``mesh``
    (``mesh`` names the mesh file, see ``docs/scene-and-partition.md``). For
    every shape ``size`` is the full extent of the yaw-rotated bounding box's
    local axes, so code that reads boxes keeps working: the box bounds the shape.
    """

    name: str
    size: tuple[float, float, float]
    pos: tuple[float, float, float]
    yaw: float = 0.0
    movable: bool = True
    role: str = "cube"
    hidden: bool = False
    shape: str = "box"
    radius: float | None = None
    mesh: str | None = None

    def __post_init__(self) -> None:
        where = f"objects[{self.name}]"
        if not isinstance(self.name, str) or not self.name:
            raise SceneError(f"{where}.name", f"must be a non-empty string, got {_show(self.name)}")
        size = _vec(list(self.size), f"{where}.size")
        for i, s in enumerate(size):
            if s <= 0:
                raise SceneError(f"{where}.size[{i}]", f"sizes must be > 0 m, got {s}", s)
        pos = _vec(list(self.pos), f"{where}.pos")
        yaw = _num(self.yaw, f"{where}.yaw")
        if self.role not in ROLES:
            raise SceneError(
                f"{where}.role",
                f"unknown role {_show(self.role)}; allowed: {', '.join(ROLES)}",
                self.role,
            )
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "pos", pos)
        object.__setattr__(self, "yaw", yaw)
        self._check_shape(where)

    def _check_shape(self, where: str) -> None:
        if self.shape not in SHAPES:
            raise SceneError(
                f"{where}.shape",
                f"unknown shape {_show(self.shape)}; allowed: {', '.join(SHAPES)}",
                self.shape,
            )
        if self.shape == "cylinder":
            limit = min(self.size[0], self.size[1]) / 2.0
            radius = limit if self.radius is None else _num(self.radius, f"{where}.radius")
            if not 0 < radius <= limit + 1e-9:
                raise SceneError(
                    f"{where}.radius",
                    f"a cylinder's radius must be in (0, {limit:g}] m (half its smaller footprint side), got {radius}",
                    radius,
                )
            object.__setattr__(self, "radius", float(radius))
        elif self.radius is not None:
            raise SceneError(
                f"{where}.radius", f"only cylinders have a radius, not {self.shape}s", self.radius
            )
        if self.shape == "mesh":
            if not isinstance(self.mesh, str) or not self.mesh:
                raise SceneError(
                    f"{where}.mesh",
                    f"a mesh object needs a mesh file name, got {_show(self.mesh)}",
                    self.mesh,
                )
            if resolve_mesh(self.mesh) is None:
                raise SceneError(
                    f"{where}.mesh",
                    f"unknown mesh {_show(self.mesh)}; catalogue: {', '.join(mesh_catalogue())} "
                    "(or the path of an .obj file)",
                    self.mesh,
                )
        elif self.mesh is not None:
            raise SceneError(
                f"{where}.mesh", f"only mesh objects name a mesh, not {self.shape}s", self.mesh
            )

    @property
    def half_extents(self) -> np.ndarray:
        return np.asarray(self.size) / 2.0

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Tight axis-aligned bounds of the yaw-rotated box: (lo, hi) [m]."""
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        hx, hy, hz = self.half_extents
        ext = np.array([c * hx + s * hy, s * hx + c * hy, hz])
        p = np.asarray(self.pos)
        return p - ext, p + ext

    def corners(self) -> np.ndarray:
        """The 8 corners of the (rotated) box, shape (8, 3) [m]."""
        hx, hy, hz = self.half_extents
        local = CORNER_SIGNS * np.array([hx, hy, hz])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return local @ rot.T + np.asarray(self.pos)

    def moved(self, pos: tuple[float, float, float], yaw: float | None = None) -> ObjectSpec:
        return replace(
            self, pos=tuple(float(v) for v in pos), yaw=self.yaw if yaw is None else float(yaw)
        )

    def widened(self, margin: float) -> ObjectSpec:
        """This object with its footprint grown by ``margin`` [m] on every side (its own axes).

        Height and bottom stay (it still stands where it stood). A cylinder's
        radius grows with it; a mesh becomes its grown bounding box. For what
        a perception's boxes may leave out of the true object (see
        ``planning.agent.model.WorldModel``'s ``object_margin``).

        Raises:
            SceneError: ``margin`` negative or not a finite number.
        """
        m = _num(margin, f"object {self.name!r} margin")
        if m < 0:
            raise SceneError(f"object {self.name!r} margin", f"must be >= 0 m, got {m}", margin)
        if m == 0:
            return self
        size = (self.size[0] + 2 * m, self.size[1] + 2 * m, self.size[2])
        if self.shape == "cylinder":
            return replace(self, size=size, radius=self.radius + m)
        return replace(self, size=size, shape="box", radius=None, mesh=None)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "size": list(self.size),
            "pos": list(self.pos),
            "yaw": self.yaw,
            "movable": self.movable,
            "role": self.role,
            "hidden": self.hidden,
            **self._shape_dict(),
        }

    def _shape_dict(self) -> dict:
        """The shape keys, written only for non-box shapes (box scenes read as before)."""
        if self.shape == "box":
            return {}
        out: dict = {"shape": self.shape}
        if self.radius is not None:
            out["radius"] = self.radius
        if self.mesh is not None:
            out["mesh"] = self.mesh
        return out

    @classmethod
    def from_dict(cls, d: Any, where: str, strict: bool = False) -> ObjectSpec:
        name = _require(d, "name", where)
        _known_keys(d, OBJECT_KEYS, where, strict)
        if not isinstance(name, str) or not name:
            raise SceneError(
                f"{where}.name", f"must be a non-empty string, got {_show(name)}", name
            )
        size = _vec(_require(d, "size", where), f"{where}.size")
        for i, s in enumerate(size):
            if s <= 0:
                raise SceneError(f"{where}.size[{i}]", f"sizes must be > 0 m, got {s}", s)
        movable = d.get("movable", True)
        hidden = d.get("hidden", False)
        for key, v in (("movable", movable), ("hidden", hidden)):
            if not isinstance(v, bool):
                raise SceneError(f"{where}.{key}", f"must be true or false, got {_show(v)}", v)
        return cls(
            name=name,
            size=size,
            pos=_vec(_require(d, "pos", where), f"{where}.pos"),
            yaw=_num(d.get("yaw", 0.0), f"{where}.yaw"),
            movable=movable,
            role=d.get("role", "cube"),
            hidden=hidden,
            shape=d.get("shape", "box"),
            radius=d.get("radius"),
            mesh=d.get("mesh"),
        )


def _validate_goal(goal: Any) -> dict:
    if goal is None:
        return {}
    if not isinstance(goal, dict):
        raise SceneError("goal", f"expected a JSON object, got {_show(goal)}", goal)
    if not goal:
        return {}
    kind = _require(goal, "kind", "goal")
    if kind not in GOAL_KINDS:
        raise SceneError(
            "goal.kind", f"unknown goal {_show(kind)}; allowed: {', '.join(GOAL_KINDS)}", kind
        )
    return dict(goal)


def overlap_depth(a: ObjectSpec, b: ObjectSpec) -> float:
    """How deep two objects' true boxes interpenetrate [m]: 0 when they are apart or touch.

    Both boxes turn about z only, so they are disjoint iff one of five axes
    separates them (z and each box's two horizontal axes); the depth is the
    smallest overlap of their projections over those axes.
    """
    axes = [np.array([0.0, 0.0, 1.0])]
    for o in (a, b):
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        axes += [np.array([c, s, 0.0]), np.array([-s, c, 0.0])]
    ca, cb = a.corners(), b.corners()
    depth = math.inf
    for axis in axes:
        pa, pb = ca @ axis, cb @ axis
        depth = min(depth, min(pa.max(), pb.max()) - max(pa.min(), pb.min()))
        if depth <= 0.0:
            return 0.0
    return float(depth)


def _check_overlaps(objects: tuple[ObjectSpec, ...]) -> None:
    """Refuse objects that interpenetrate by more than ``OVERLAP_TOL`` (a stack touches at a face)."""
    boxes = [o.aabb() for o in objects]
    for j in range(len(objects)):
        for i in range(j):
            (alo, ahi), (blo, bhi) = boxes[i], boxes[j]
            if np.any(np.minimum(ahi, bhi) - np.maximum(alo, blo) <= OVERLAP_TOL):
                continue  # AABBs apart or within tolerance: the true boxes are too
            depth = overlap_depth(objects[i], objects[j])
            if depth > OVERLAP_TOL:
                a, b = objects[i].name, objects[j].name
                raise SceneError(
                    f"objects[{j}]",
                    f"objects {a!r} and {b!r} overlap by {depth * 1000:.1f} mm; objects may "
                    f"only touch (a stack rests on a face; up to {OVERLAP_TOL * 1000:g} mm of "
                    f"settling is allowed)",
                    (a, b),
                )


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene: the contract between generator, simulator and partition.

    Goal specs (``goal``):
        holding: ``{"kind": "holding", "target": name}``;
        stack: ``{"kind": "stack", "on": [[top, support], ...]}``;
        find-and-tray-stack: ``{"kind": "find-and-tray-stack", "tray": name,
        "base": visible cube, "target": hidden cube, "on": [[base, tray], [target, base]]}``.
    """

    workspace: Workspace
    table_height: float
    cameras: tuple[CameraSpec, ...]
    objects: tuple[ObjectSpec, ...] = ()
    goal: dict = field(default_factory=dict)
    seed: int | None = None
    difficulty: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "objects", tuple(self.objects))
        if not self.cameras:
            raise SceneError("cameras", "at least one camera is required")
        cam_names = [c.name for c in self.cameras]
        if len(set(cam_names)) != len(cam_names):
            raise SceneError("cameras", f"camera names must be unique, got {cam_names}")
        names = [o.name for o in self.objects]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise SceneError("objects", f"object names must be unique; duplicated: {dup}")
        th = _num(self.table_height, "table_height")
        lo, hi = np.asarray(self.workspace.lo), np.asarray(self.workspace.hi)
        if not (lo[2] - 1e-9 <= th <= hi[2]):
            raise SceneError(
                "table_height",
                f"must lie within the workspace's z range [{lo[2]}, {hi[2]}], got {th}",
                th,
            )
        tol = 1e-6
        for i, o in enumerate(self.objects):
            olo, ohi = o.aabb()
            if np.any(olo < lo - tol) or np.any(ohi > hi + tol):
                raise SceneError(
                    f"objects[{i}].pos",
                    f"object {o.name!r} (AABB {np.round(olo, 4).tolist()}..{np.round(ohi, 4).tolist()}) "
                    f"lies outside the workspace {list(self.workspace.lo)}..{list(self.workspace.hi)}",
                    list(o.pos),
                )
        for cam in self.cameras:
            p = np.asarray(cam.pos)
            for o in self.objects:
                olo, ohi = o.aabb()
                if np.all(p >= olo) and np.all(p <= ohi):
                    raise SceneError(
                        f"cameras[{cam.name}].pos",
                        f"camera lies inside object {o.name!r}; cameras must be outside every object",
                        list(cam.pos),
                    )
        object.__setattr__(self, "goal", _validate_goal(self.goal))

    # -- access ----------------------------------------------------------------
    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"no object named {_show(name)}; objects: {[o.name for o in self.objects]}")

    @property
    def object_names(self) -> list[str]:
        return [o.name for o in self.objects]

    def check_overlaps(self) -> None:
        """Refuse objects that interpenetrate by more than 1 mm (a stack touching at a face is fine).

        Scene documents (``from_dict``, ``load_scene``) and ground-truth scenes
        handed to an episode are checked; a scene of *detections* is not, since
        noisy detections of touching objects may overlap (the partition then
        trims the later object boxel).

        Raises:
            SceneError: naming both objects and the depth of the overlap.
        """
        _check_overlaps(self.objects)

    def with_objects(self, objects: list[ObjectSpec] | tuple[ObjectSpec, ...]) -> SceneSpec:
        """The same scene with another object list (e.g. only the detected objects)."""
        return replace(self, objects=tuple(objects))

    def visible_only(self) -> SceneSpec:
        """Ground truth minus objects flagged ``hidden`` (a detection-like view)."""
        return self.with_objects([o for o in self.objects if not o.hidden])

    # -- JSON ------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "workspace": self.workspace.to_dict(),
            "table_height": self.table_height,
            "cameras": [c.to_dict() for c in self.cameras],
            "objects": [o.to_dict() for o in self.objects],
            "goal": dict(self.goal),
            "seed": self.seed,
            "difficulty": self.difficulty,
        }

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, d: Any, strict: bool = False) -> SceneSpec:
        """Read and validate a scene document.

        Args:
            d: the parsed JSON.
            strict: refuse unknown keys (a :class:`SceneError`) instead of
                warning about them (a :class:`SceneWarning`) and ignoring them.
        """
        if not isinstance(d, dict):
            raise SceneError("<root>", f"expected a JSON object, got {type(d).__name__}", d)
        _known_keys(d, ROOT_KEYS, "", strict)
        workspace = Workspace.from_dict(_require(d, "workspace", ""), strict=strict)
        cams_raw = _require(d, "cameras", "")
        if not isinstance(cams_raw, list):
            raise SceneError(
                "cameras", f"expected a list of cameras, got {_show(cams_raw)}", cams_raw
            )
        cameras = tuple(
            CameraSpec.from_dict(c, f"cameras[{i}]", strict) for i, c in enumerate(cams_raw)
        )
        objs_raw = d.get("objects", [])
        if not isinstance(objs_raw, list):
            raise SceneError(
                "objects", f"expected a list of objects, got {_show(objs_raw)}", objs_raw
            )
        objects = tuple(
            ObjectSpec.from_dict(o, f"objects[{i}]", strict) for i, o in enumerate(objs_raw)
        )
        seed = d.get("seed")
        difficulty = d.get("difficulty")
        for key, v in (("seed", seed), ("difficulty", difficulty)):
            if v is not None and (
                isinstance(v, bool) or not isinstance(v, int) or abs(v) >= MAX_ID
            ):
                raise SceneError(
                    key, f"must be an integer of magnitude < 2**63 or null, got {_show(v)}", v
                )
        goal = d.get("goal") or {}
        if isinstance(goal, dict) and goal.get("kind") in GOAL_KEYS:
            allowed = GOAL_KEYS[goal["kind"]]
            _known_keys(goal, allowed, "goal", strict)
            goal = {k: v for k, v in goal.items() if k in allowed}
            _check_goal_cues(goal)
        scene = cls(
            workspace=workspace,
            table_height=_num(_require(d, "table_height", ""), "table_height"),
            cameras=cameras,
            objects=objects,
            goal=goal,
            seed=seed,
            difficulty=difficulty,
        )
        scene.check_overlaps()
        return scene

    @classmethod
    def from_json(cls, text: str, strict: bool = False) -> SceneSpec:
        """Parse and validate a scene JSON text (see :meth:`from_dict`)."""
        try:
            data = json.loads(text)
        except RecursionError:
            raise SceneError(
                "<root>", "not readable: arrays or objects nested too deeply"
            ) from None
        except ValueError as exc:  # JSONDecodeError, or an integer of over 4300 digits
            raise SceneError("<root>", f"not valid JSON: {exc}") from None
        try:
            return cls.from_dict(data, strict)
        except RecursionError:  # a value nested too deeply to inspect
            raise SceneError("<root>", "a value is nested too deeply") from None


def load_scene(path: str | Path, strict: bool = False) -> SceneSpec:
    """Read and validate a scene JSON file (UTF-8).

    Args:
        path: the file.
        strict: refuse unknown keys instead of warning about them.

    Raises:
        SceneError: the file cannot be read, is not UTF-8, not JSON, or not
            a valid scene; one line naming the problem.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SceneError("<file>", f"cannot read scene file {str(path)!r}: {exc.strerror}") from exc
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark is allowed
    except UnicodeDecodeError as exc:
        raise SceneError(
            "<file>",
            f"scene file {str(path)!r} is not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start}",
        ) from None
    return SceneSpec.from_json(text, strict)


def save_scene(scene: SceneSpec, path: str | Path) -> None:
    """Write a scene as JSON (atomically: a temp file, then rename)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(scene.to_json())
    tmp.replace(path)
