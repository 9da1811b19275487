"""Object shapes: the mesh catalogue, true-shape volumes, aim points and ray entry.

Every scene object has a bounding box (``ObjectSpec.size`` about
``ObjectSpec.pos``, turned by ``yaw``); its ``shape`` says what fills it:

- ``box``: the whole box;
- ``cylinder``: an upright cylinder of ``radius`` and the box's height, on
  the box's axis;
- ``mesh``: a convex solid from the catalogue (``assets/meshes/<name>.obj``,
  stored in the unit box ``[-0.5, 0.5]^3``) stretched to the bounding box, so
  ``size`` is its bounding box and ``pos`` the box's centre. ``mesh`` may
  also be the path of an ``.obj`` file (absolute or relative to the working
  directory); its vertices' convex hull is then stretched the same way.

Pure geometry (numpy, scipy): engines build their geoms from
:func:`local_mesh`, perception aims at :func:`aim_points`, and
:func:`entry_fractions` is the exact ray test against the true shape.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from boxels.meshes import MESH_DIR, mesh_catalogue, resolve_mesh
from boxels.scene import CORNER_SIGNS, ObjectSpec

__all__ = [
    "MESH_DIR",
    "RIM_POINTS",
    "mesh_catalogue",
    "resolve_mesh",
    "unit_mesh",
    "local_mesh",
    "shape_volume",
    "aim_points",
    "local_aim_points",
    "entry_fractions",
    "slab_entry_fractions",
    "contains",
    "yaw_matrix",
]

RIM_POINTS = 12  # aim points on each rim of a cylinder (a 0.9 mm sag at r = 2.6 cm)
_MAX_MESH_AIMS = 24  # aim points on a mesh: its hull vertices, thinned to this many
_INSET = 1e-3  # [m] aim points lie this far inside the surface, towards the centre


@lru_cache(maxsize=64)
def _unit_hull(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(vertices (n, 3), faces (m, 3), planes (m, 4), volume) of the file's hull in the unit box."""
    points = []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if parts and parts[0] == "v":
            points.append([float(v) for v in parts[1:4]])
    pts = np.asarray(points, float)
    if len(pts) < 4:
        raise ValueError(f"mesh file {path!r} has {len(pts)} vertices; a solid needs at least 4")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    if np.any(hi - lo <= 0):
        raise ValueError(f"mesh file {path!r} is flat (bounding box {lo.tolist()}..{hi.tolist()})")
    unit = (pts - (lo + hi) / 2) / (hi - lo)
    hull = ConvexHull(unit)
    verts = unit[hull.vertices]
    index = {int(v): i for i, v in enumerate(hull.vertices)}
    faces = np.array([[index[int(v)] for v in s] for s in hull.simplices], np.int32)
    centre = verts.mean(axis=0)
    normal = np.cross(
        verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]]
    )
    inward = np.einsum("ij,ij->i", normal, verts[faces[:, 0]] - centre) < 0
    faces[inward] = faces[inward][:, [0, 2, 1]]  # outward winding
    return verts, faces, hull.equations.copy(), float(hull.volume)


def unit_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and outward triangles (m, 3) of a mesh in the unit box."""
    path = resolve_mesh(name)
    if path is None:
        raise ValueError(f"unknown mesh {name!r}; catalogue: {', '.join(mesh_catalogue())}")
    verts, faces, _, _ = _unit_hull(str(path))
    return verts.copy(), faces.copy()


def local_mesh(obj: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
    """A mesh object's vertices (n, 3) [m] in its own frame (bounding box centred) and triangles."""
    verts, faces = unit_mesh(obj.mesh)
    return verts * np.asarray(obj.size), faces


def _planes(obj: ObjectSpec) -> np.ndarray:
    """Outward face planes (m, 4) ``n . p + d <= 0`` of a mesh object in its frame [m]."""
    _, _, eq, _ = _unit_hull(str(resolve_mesh(obj.mesh)))
    normal = eq[:, :3] / np.asarray(obj.size)  # p = S u: n . u = (S^-1 n) . p
    norm = np.linalg.norm(normal, axis=1, keepdims=True)
    return np.hstack([normal / norm, eq[:, 3:] / norm])


def shape_volume(obj: ObjectSpec) -> float:
    """The true shape's volume [m^3] (masses come from it)."""
    sx, sy, sz = obj.size
    if obj.shape == "cylinder":
        return math.pi * obj.radius**2 * sz
    if obj.shape == "mesh":
        return _unit_hull(str(resolve_mesh(obj.mesh)))[3] * sx * sy * sz
    return sx * sy * sz


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def local_aim_points(obj: ObjectSpec, inset: float = _INSET) -> np.ndarray:
    """Points just inside the true surface (k, 3) [m], object frame: where sightlines aim.

    Box: its 8 corners; cylinder: :data:`RIM_POINTS` on each rim; mesh: its
    hull vertices (at most 24, spread by farthest-point thinning). Each is
    moved ``inset`` towards the centre (a mesh's: its vertices' mean), so a
    ray to it surely reaches the shape.
    """
    half = np.asarray(obj.size) / 2.0
    if obj.shape == "cylinder":
        a = 2 * math.pi * np.arange(RIM_POINTS) / RIM_POINTS
        ring = np.column_stack([obj.radius * np.cos(a), obj.radius * np.sin(a)])
        pts = np.vstack(
            [np.column_stack([ring, np.full(RIM_POINTS, z)]) for z in (-half[2], half[2])]
        )
    elif obj.shape == "mesh":
        verts, _ = local_mesh(obj)
        pts = _thin(verts, _MAX_MESH_AIMS)
    else:
        pts = CORNER_SIGNS * half
    # towards an interior point (a wedge's box centre lies on its slope): the vertices' mean
    towards = pts - pts.mean(axis=0) if obj.shape == "mesh" else pts
    norm = np.linalg.norm(towards, axis=1, keepdims=True)
    return pts - inset * towards / np.where(norm > 0, norm, 1.0)


def _thin(points: np.ndarray, k: int) -> np.ndarray:
    """At most ``k`` of ``points``, by farthest-point sampling from the first (deterministic)."""
    if len(points) <= k:
        return points
    chosen = [0]
    dist = np.linalg.norm(points - points[0], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(points - points[i], axis=1))
    return points[sorted(chosen)]


def aim_points(obj: ObjectSpec, pos=None, rot=None, inset: float = _INSET) -> np.ndarray:
    """:func:`local_aim_points` in the world (k, 3) [m], at the object's pose or at ``pos``/``rot``."""
    p = np.asarray(obj.pos if pos is None else pos, float)
    r = yaw_matrix(obj.yaw) if rot is None else np.asarray(rot, float)
    return local_aim_points(obj, inset) @ r.T + p


def entry_fractions(obj: ObjectSpec, origins, ends, pos=None, rot=None) -> np.ndarray:
    """Where each segment first enters the object's true shape, as a fraction of its length.

    Args:
        obj: the object (its shape and size).
        origins, ends: (N, 3) segment ends [m], world frame.
        pos, rot: the object's pose (centre (3,) [m], rotation (3, 3)); default
            its scene pose (``pos``, ``yaw``).

    Returns:
        (N,) fractions in [0, 1] (0 when a segment starts inside), ``inf``
        where it misses.
    """
    p = np.asarray(obj.pos if pos is None else pos, float)
    r = yaw_matrix(obj.yaw) if rot is None else np.asarray(rot, float)
    o = (np.atleast_2d(np.asarray(origins, float)) - p) @ r  # world -> object frame
    d = (np.atleast_2d(np.asarray(ends, float)) - np.atleast_2d(np.asarray(origins, float))) @ r
    half = np.asarray(obj.size) / 2.0
    if obj.shape == "cylinder":
        near, far = _cylinder_range(o, d, obj.radius, half[2])
    elif obj.shape == "mesh":
        near, far = _planes_range(o, d, _planes(obj))
    else:
        near, far = _slab_range(o, d, half)
    return _entry(near, far)


def slab_entry_fractions(o: np.ndarray, d: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Where each segment ``o + t d``, ``t`` in [0, 1] (box frame), first enters the box
    ``|p| <= half`` (0 when it starts inside, ``inf`` where it misses): the slab test of
    :func:`entry_fractions`, for callers that hold a box's frame themselves."""
    return _entry(*_slab_range(o, d, half))


def _entry(near: np.ndarray, far: np.ndarray) -> np.ndarray:
    hit = (near <= far) & (far >= 0.0) & (near <= 1.0)
    return np.where(hit, np.maximum(near, 0.0), np.inf)


def contains(obj: ObjectSpec, points, pos=None, rot=None) -> np.ndarray:
    """Which points (N, 3) [m] lie inside the object's true shape (its surface included).

    ``pos``, ``rot``: the object's pose, as for :func:`entry_fractions`
    (default its scene pose).
    """
    p = np.asarray(obj.pos if pos is None else pos, float)
    r = yaw_matrix(obj.yaw) if rot is None else np.asarray(rot, float)
    local = (np.atleast_2d(np.asarray(points, float)) - p) @ r  # world -> object frame
    half = np.asarray(obj.size) / 2.0
    if obj.shape == "cylinder":
        return (np.abs(local[:, 2]) <= half[2]) & (
            local[:, 0] ** 2 + local[:, 1] ** 2 <= obj.radius**2
        )
    if obj.shape == "mesh":
        planes = _planes(obj)
        return np.all(local @ planes[:, :3].T + planes[:, 3] <= 1e-12, axis=1)
    return np.all(np.abs(local) <= half, axis=1)


def _slab_range(o: np.ndarray, d: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameter range inside the slabs ``|p| <= half`` of the lines ``o + t d``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / d
        t2 = (half - o) / d
    near, far = np.minimum(t1, t2), np.maximum(t1, t2)
    # a line parallel to a slab is inside it everywhere or nowhere (an empty range)
    zero = d == 0.0
    inside = np.abs(o) <= half
    near = np.where(zero, np.where(inside, -np.inf, np.inf), near)
    far = np.where(zero, np.where(inside, np.inf, -np.inf), far)
    return np.max(near, axis=1), np.min(far, axis=1)


def _cylinder_range(o, d, radius: float, half_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Parameter range inside an upright cylinder: the z slab and the disc's quadratic."""
    zn, zf = _slab_range(o[:, 2:], d[:, 2:], np.array([half_z]))
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - radius**2
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        t1, t2 = (-b - root) / (2 * a), (-b + root) / (2 * a)
    vertical = a == 0.0  # parallel to the axis: inside the disc or never
    t1 = np.where(vertical, np.where(c <= 0, -np.inf, np.inf), np.where(disc < 0, np.inf, t1))
    t2 = np.where(vertical, np.where(c <= 0, np.inf, -np.inf), np.where(disc < 0, -np.inf, t2))
    return np.maximum(zn, t1), np.minimum(zf, t2)


def _planes_range(o, d, planes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameter range inside a convex polytope ``n . p + c <= 0`` (every plane clips the line)."""
    num = o @ planes[:, :3].T + planes[:, 3]  # (N, m): > 0 outside that plane at t = 0
    den = d @ planes[:, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -num / den
    entering = den < 0
    leaving = den > 0
    near = np.max(np.where(entering, t, -np.inf), axis=1)
    far = np.min(np.where(leaving, t, np.inf), axis=1)
    parallel_out = np.any((den == 0) & (num > 0), axis=1)
    return np.where(parallel_out, np.inf, near), far


# --- outlines for pictures -------------------------------------------------------


def outline(obj: ObjectSpec, pos=None, rot=None) -> np.ndarray:
    """Segments (k, 2, 3) [m] that draw the true shape: a box's 12 edges, a cylinder's
    rims and 4 sides, a mesh's feature edges (where its faces meet at an angle)."""
    half = np.asarray(obj.size) / 2.0
    if obj.shape == "cylinder":
        a = 2 * math.pi * np.arange(24) / 24
        ring = np.column_stack([obj.radius * np.cos(a), obj.radius * np.sin(a)])
        segs = []
        for z in (-half[2], half[2]):
            pts = np.column_stack([ring, np.full(24, z)])
            segs += [[pts[i], pts[(i + 1) % 24]] for i in range(24)]
        for i in range(0, 24, 6):
            segs.append([[*ring[i], -half[2]], [*ring[i], half[2]]])
        local = np.asarray(segs, float)
    elif obj.shape == "mesh":
        local = _feature_edges(*local_mesh(obj))
    else:
        corners = CORNER_SIGNS * half
        pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
        local = np.array([[corners[a], corners[b]] for a, b in pairs])
    p = np.asarray(obj.pos if pos is None else pos, float)
    r = yaw_matrix(obj.yaw) if rot is None else np.asarray(rot, float)
    return local @ r.T + p


def _feature_edges(verts: np.ndarray, faces: np.ndarray, angle: float = 1e-3) -> np.ndarray:
    normal = np.cross(
        verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]]
    )
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    sides: dict[tuple[int, int], list[int]] = {}
    for f, tri in enumerate(faces):
        for i in range(3):
            a, b = int(tri[i]), int(tri[(i + 1) % 3])
            sides.setdefault((min(a, b), max(a, b)), []).append(f)
    keep = [
        e for e, fs in sides.items() if len(fs) != 2 or normal[fs[0]] @ normal[fs[1]] < 1 - angle
    ]
    return np.array([[verts[a], verts[b]] for a, b in sorted(keep)])


def footprint(obj: ObjectSpec) -> np.ndarray:
    """The true shape's outline seen from above, a convex polygon (m, 2) [m], counter-clockwise."""
    pts = outline(obj)[:, 0, :2]
    hull = ConvexHull(pts)
    return pts[hull.vertices]
