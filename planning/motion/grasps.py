"""Grasps per shape: the ``sample-grasp`` stream.

A :class:`Grasp` is defined relative to the object (so it survives the object
being moved about z): the gripper's approach axis (its ``gripper`` site z
axis) and finger closing axis (site y) in the object frame, the grasp point
(the site, midway between the fingertips) in the object frame, and how the
hand gets there. Three kinds:

* ``top``: the gripper points straight down, its fingers close along an axis
  at ``yaw_in_object`` from the object's x axis, the grasp point ``depth``
  below the top face. The approach pose is the thesis's: the grasp point
  0.10 m above the object's centre; execution lowers the arm from there.
* ``side``: the gripper approaches horizontally (``approach``), the fingers
  close horizontally across the object, the grasp point ``depth`` past the
  near face at a height the hand clears the support. The pre-grasp pose is
  ``approach_clearance`` back along the approach and ``lift`` higher; the hand
  goes down ``lift``, in along the approach, closes, lifts ``lift`` and backs
  out to the pre-grasp pose (places mirror it), so a side-grasped object is
  carried and placed upright.
* ``antipodal``: a mesh object held between two surface points whose normals
  oppose each other within the friction cone; approached from above or from
  the side, like the other two.

:func:`sample_grasps` yields them best first, lazily: boxes top then side
(side grasps when no top grasp fits or every top grasp is blocked), upright
cylinders top across the diameter then side, meshes antipodal pairs sampled
on the surface with trimesh. Candidates whose fingers or hand would sweep
into a neighbouring box are skipped (:func:`grasp_blocked`).

Example:
    >>> from boxels.scene import ObjectSpec
    >>> cube = ObjectSpec("c", size=(0.05, 0.05, 0.05), pos=(0.5, 0.0, 0.025))
    >>> g = next(sample_grasps(cube))
    >>> g.kind, g.contact_position(cube).round(3).tolist()
    ('top', [0.5, 0.0, 0.025])
    >>> g.approach_position(cube).round(3).tolist()
    [0.5, 0.0, 0.125]
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from boxels.scene import ObjectSpec
from planning.errors import PlanningError

__all__ = [
    "APPROACH_CLEARANCE",
    "FINGER_OPENING",
    "GRASP_KINDS",
    "MAX_GRASP_DEPTH",
    "SIDE_BACKOFF",
    "SIDE_LIFT",
    "Grasp",
    "GraspError",
    "antipodal_grasps",
    "grasp_blocked",
    "object_mesh",
    "gripper_rotation",
    "preferred_closing_yaw",
    "sample_grasps",
    "side_grasps",
]

FINGER_OPENING = 0.08
"""Largest distance between the Panda's finger pads [m] (2 x 0.04 m slide)."""
APPROACH_CLEARANCE = 0.10
"""Height of the approach grasp point above the object's centre [m] (thesis)."""
MAX_GRASP_DEPTH = 0.03
"""Deepest grasp point below the object's top face [m]; shallower for small boxes."""
FIT_MARGIN = 0.006
"""Opening that must remain free beside the box when the fingers are open [m]."""
FINGER_WIDTH = 0.022
"""Extent of a finger across the closing axis [m] (Panda finger, approx.)."""
FINGER_THICKNESS = 0.027
"""Extent of a finger along the closing axis, outside its pad [m] (approx.)."""
FINGERTIP_BELOW_SITE = 0.012
"""How far the fingertips reach below the grasp point [m] (approx.)."""
HAND_ABOVE_SITE = 0.042
"""Height of the hand's underside above the grasp point [m]."""
TOP_CLEARANCE = 0.002
"""Distance a top grasp keeps its open fingers and hand from neighbours [m] (the servos
track to ~1 mm)."""
TOP_HAND_ABOVE_SITE = 0.039
"""Height of the hand's collision box (``hand_c0``) above the grasp point [m]: 3 mm lower
than ``HAND_ABOVE_SITE``; a neighbour that tall grazed the hand of a top grasp."""
HAND_HALF_LENGTH = 0.102
"""Half extent of the hand along the closing axis [m]."""
HAND_HALF_WIDTH = 0.031
"""Half extent of the hand across the closing axis [m]."""
HAND_DEPTH = 0.07
"""Extent of the hand (and wrist flange) behind its underside, along the approach [m]."""
SIDE_BACKOFF = 0.08
"""Distance back along the approach of a side grasp's pre-grasp pose [m]."""
SIDE_LIFT = 0.03
"""Height of a side grasp's pre-grasp pose above the grasp point [m] (the lift after closing)."""
SIDE_LIFTS = (SIDE_LIFT, 0.015)
"""Lifts tried, in order: a lower one fits under a board that blocks the first [m]."""
SIDE_SITE_MIN = HAND_HALF_WIDTH + 0.006
"""Lowest horizontal side grasp point above the object's bottom [m]: the hand clears the support."""
SIDE_PITCHES = (math.radians(35.0), math.radians(55.0))
"""Downward pitches of side approaches besides horizontal, in order [rad]."""
SIDE_FLAT_HEIGHT = 0.07
"""Lowest grasp point above the object's bottom [m] at which a horizontal approach comes first:
lower, the Panda's wrist (link 6, below a horizontal hand) meets the table, so pitched ones lead."""
SIDE_MAX_ANGLE = math.radians(75.0)
"""Largest angle between a side approach and the reach direction from the robot base [rad]."""
GRASP_KINDS = ("top", "side", "antipodal")
"""Kinds of :class:`Grasp`."""

Vec3 = tuple[float, float, float]


class GraspError(PlanningError, ValueError):
    """A grasp request is malformed (e.g. a non-finite object pose)."""


def _wrap(angle: float) -> float:
    """Angle wrapped into [-pi, pi) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def gripper_rotation(closing_yaw: float) -> np.ndarray:
    """World rotation of a top-down gripper frame, shape (3, 3).

    Columns are the gripper's axes in the world: x = the horizontal axis
    across the fingers, y = the finger closing axis at ``closing_yaw`` [rad],
    z = the approach axis, pointing down (world -z). Right-handed.
    """
    c, s = math.cos(closing_yaw), math.sin(closing_yaw)
    y = np.array([c, s, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def preferred_closing_yaw(position: Sequence[float]) -> float:
    """Most natural finger closing yaw for the Panda reaching a point [rad].

    The robot base is at the origin facing +x; reaching forward, the hand
    closes its fingers across the reach direction, as at the home posture.
    """
    return _wrap(math.atan2(float(position[1]), float(position[0])) - math.pi / 2.0)


def _vec3(v, what: str) -> Vec3 | None:
    if v is None:
        return None
    out = tuple(float(x) for x in v)
    if len(out) != 3 or not all(math.isfinite(x) for x in out):
        raise GraspError(f"Grasp.{what} must be 3 finite numbers, got {v!r}", v)
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class Grasp:
    """A grasp of an object, relative to the object (its frame: centre, yaw about z).

    Attributes:
        object_name: the grasped object.
        yaw_in_object: finger closing axis relative to the object's x axis
            (its horizontal projection) [rad].
        depth: ``top``: grasp point below the top face; ``side``: past the
            near face along the approach; ``antipodal``: below the top [m].
        width: the object's extent along the closing axis [m] (closed finger gap).
        approach_clearance: ``top``: grasp point above the object's centre at
            the approach pose; other kinds: distance back along the approach
            axis of the pre-grasp pose [m].
        rank: position in the generator's order (0 = best).
        kind: ``top``, ``side`` or ``antipodal``.
        approach: the gripper's approach axis (site z) in the object frame,
            unit; ``(0, 0, -1)`` for top grasps.
        closing: the finger closing axis (site y) in the object frame, unit,
            orthogonal to ``approach``; None for top grasps (horizontal at
            ``yaw_in_object``).
        contact: the grasp point in the object frame, relative to its centre
            [m]; None for top grasps (``depth`` below the top, on the axis).
        lift: height of the pre-grasp pose above the back-off line [m] (0 for
            top grasps: their approach is the straight descent).
    """

    object_name: str
    yaw_in_object: float
    depth: float
    width: float
    approach_clearance: float = APPROACH_CLEARANCE
    rank: int = 0
    kind: str = "top"
    approach: Vec3 = (0.0, 0.0, -1.0)
    closing: Vec3 | None = None
    contact: Vec3 | None = None
    lift: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in GRASP_KINDS:
            raise GraspError(
                f"Grasp.kind must be one of {', '.join(GRASP_KINDS)}, got {self.kind!r}", self.kind
            )
        # lists (a grasp read back from JSON) become tuples: grasps are hashable values
        object.__setattr__(self, "approach", _vec3(self.approach, "approach"))
        object.__setattr__(self, "closing", _vec3(self.closing, "closing"))
        object.__setattr__(self, "contact", _vec3(self.contact, "contact"))
        if self.kind != "top" and (self.closing is None or self.contact is None):
            raise GraspError(f"a {self.kind} grasp needs closing and contact vectors", self)

    @property
    def is_top(self) -> bool:
        """Whether the hand points straight down (the thesis's top-down grasp)."""
        return self.kind == "top"

    @property
    def opening_margin(self) -> float:
        """Free opening beside the object with the fingers open [m]."""
        return FINGER_OPENING - self.width

    def same_as(self, other: Grasp) -> bool:
        """The same hand pose on the object (every field but ``rank``)."""
        if self.kind != other.kind:
            return False
        if abs(self.yaw_in_object - other.yaw_in_object) > 1e-9:
            return False
        if abs(self.depth - other.depth) > 1e-9:
            return False
        if self.is_top:
            return True
        vecs = zip(
            (self.approach, self.closing, self.contact),
            (other.approach, other.closing, other.contact),
            strict=True,
        )
        return all(np.allclose(a, b, atol=1e-9) for a, b in vecs)

    def closing_yaw(self, obj: ObjectSpec, yaw: float | None = None) -> float:
        """World yaw of the finger closing axis for the object at ``yaw`` [rad]."""
        return _wrap((obj.yaw if yaw is None else yaw) + self.yaw_in_object)

    def contact_offset(self, obj: ObjectSpec) -> float:
        """Height of the grasp point above the object's centre at contact [m]."""
        if self.is_top:
            return obj.size[2] / 2.0 - self.depth
        return float(self.contact[2])

    def contact_position(self, obj: ObjectSpec, pos: Sequence[float] | None = None) -> np.ndarray:
        """World grasp point at contact for the object centred at ``pos`` [m], shape (3,)."""
        p = np.asarray(obj.pos if pos is None else pos, dtype=float)
        if self.is_top:
            return p + np.array([0.0, 0.0, self.contact_offset(obj)])
        return p + _yaw_matrix(obj.yaw) @ np.asarray(self.contact)

    def approach_axis(self, obj: ObjectSpec) -> np.ndarray:
        """World approach axis (gripper z) for the object's yaw, unit, shape (3,)."""
        return _yaw_matrix(obj.yaw) @ np.asarray(self.approach)

    def approach_position(self, obj: ObjectSpec, pos: Sequence[float] | None = None) -> np.ndarray:
        """World grasp point at the approach (pre-grasp) pose [m], shape (3,)."""
        p = np.asarray(obj.pos if pos is None else pos, dtype=float)
        if self.is_top:
            return p + np.array([0.0, 0.0, self.approach_clearance])
        back = self.contact_position(obj, p) - self.approach_clearance * self.approach_axis(obj)
        return back + np.array([0.0, 0.0, self.lift])

    def pick_points(self, obj: ObjectSpec, pos: Sequence[float] | None = None) -> list[np.ndarray]:
        """Grasp-point corners of the pick's way in: pre-grasp, (down), in to contact [m]."""
        a, c = self.approach_position(obj, pos), self.contact_position(obj, pos)
        if self.is_top or self.lift <= 0.0:
            return [a, c]
        return [a, a - np.array([0.0, 0.0, self.lift]), c]

    def lift_points(
        self, obj: ObjectSpec, pos: Sequence[float] | None = None
    ) -> list[np.ndarray] | None:
        """Corners of the way out after closing: up ``lift``, back to the pre-grasp pose [m].

        None for top grasps and grasps without lift: their way out is the way in reversed.
        """
        if self.is_top or self.lift <= 0.0:
            return None
        a, c = self.approach_position(obj, pos), self.contact_position(obj, pos)
        return [c, c + np.array([0.0, 0.0, self.lift]), a]

    def place_points(self, obj: ObjectSpec, pos: Sequence[float] | None = None) -> list[np.ndarray]:
        """Corners of a place's way in: pre-place pose, in along the approach, down ``lift`` [m]."""
        a, c = self.approach_position(obj, pos), self.contact_position(obj, pos)
        if self.is_top or self.lift <= 0.0:
            return [a, c]
        return [a, c + np.array([0.0, 0.0, self.lift]), c]

    def retreat_points(
        self, obj: ObjectSpec, pos: Sequence[float] | None = None
    ) -> list[np.ndarray] | None:
        """Corners of the way out after releasing: back along the approach, up [m].

        None for top grasps: their retreat is the descent reversed.
        """
        if self.is_top or self.lift <= 0.0:
            return None
        a, c = self.approach_position(obj, pos), self.contact_position(obj, pos)
        return [c, a - np.array([0.0, 0.0, self.lift]), a]

    def rotation(self, obj: ObjectSpec, yaw: float | None = None) -> np.ndarray:
        """World rotation of the gripper frame for this grasp, shape (3, 3)."""
        if self.is_top:
            return gripper_rotation(self.closing_yaw(obj, yaw))
        r = _yaw_matrix(obj.yaw if yaw is None else yaw)
        z = r @ np.asarray(self.approach)
        y = r @ np.asarray(self.closing)
        return np.column_stack([np.cross(y, z), y, z])

    def object_in_gripper(self, obj: ObjectSpec) -> tuple[np.ndarray, float]:
        """The held object's pose in the gripper frame.

        Returns:
            (position [m] of the object's centre in the gripper frame, shape (3,),
            yaw [rad] of the object's x axis about the gripper's approach axis,
            measured in the world's horizontal plane: object yaw = closing yaw - yaw_in_object).
        """
        if self.is_top:
            # The centre lies straight below the grasp point, i.e. along gripper +z.
            return np.array([0.0, 0.0, self.contact_offset(obj)]), -self.yaw_in_object
        r_g = self.rotation(obj)
        centre = -(_yaw_matrix(obj.yaw) @ np.asarray(self.contact))
        return r_g.T @ centre, -self.yaw_in_object


# --- collision of the hand with neighbours -------------------------------------------------


def _rect_corners(center: np.ndarray, half: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    return (signs * half) @ rot.T + center


def _rects_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex quads given by corners, shape (4, 2)."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


def _fingers_blocked(
    obj: ObjectSpec, closing_yaw: float, depth: float, obstacles: Sequence[ObjectSpec]
) -> bool:
    """Whether the open fingers, lowered to ``depth``, would sweep into an obstacle."""
    site_z = obj.pos[2] + obj.size[2] / 2.0 - depth
    return _top_blocked(obj, np.asarray(obj.pos[:2], dtype=float), site_z, closing_yaw, obstacles)


def _top_parts(
    centre: np.ndarray, site_z: float, closing_yaw: float
) -> tuple[list[tuple[np.ndarray, float, float]], float]:
    """(footprint corners, z range) of each open finger and of the hand above them, and the
    plan-view radius around ``centre`` that holds them all."""
    axis = np.array([math.cos(closing_yaw), math.sin(closing_yaw)])
    offset = FINGER_OPENING / 2.0 + FINGER_THICKNESS / 2.0
    c = TOP_CLEARANCE
    half = np.array([FINGER_THICKNESS / 2.0, FINGER_WIDTH / 2.0]) + c  # along, across closing axis
    hand_z = site_z + TOP_HAND_ABOVE_SITE - c
    parts = [
        (
            _rect_corners(centre + sign * offset * axis, half, closing_yaw),
            site_z - FINGERTIP_BELOW_SITE,
            hand_z,
        )
        for sign in (-1.0, 1.0)
    ]
    hand_half = np.array([HAND_HALF_LENGTH, HAND_HALF_WIDTH]) + c
    parts.append((_rect_corners(centre, hand_half, closing_yaw), hand_z, math.inf))
    radius = max(offset + math.hypot(*half), math.hypot(*hand_half))
    return parts, radius


def _parts_hit(parts: list[tuple[np.ndarray, float, float]], other: ObjectSpec) -> bool:
    """Whether a part of the open top-grasp hand overlaps ``other``'s box."""
    o_lo, o_hi = other.pos[2] - other.size[2] / 2.0, other.pos[2] + other.size[2] / 2.0
    rect = _rect_corners(
        np.asarray(other.pos[:2], dtype=float), np.asarray(other.size[:2]) / 2.0, other.yaw
    )
    return any(
        o_hi > z_lo and o_lo < z_hi and _rects_overlap(corners, rect)
        for corners, z_lo, z_hi in parts
    )


def _far_in_plan(centre: np.ndarray, radius: float, other: ObjectSpec) -> bool:
    """Whether ``other``'s footprint lies wholly outside the circle (centre, radius)."""
    gap = math.hypot(other.pos[0] - float(centre[0]), other.pos[1] - float(centre[1]))
    return gap > radius + 0.5 * math.hypot(other.size[0], other.size[1])


def _top_blocked(
    obj: ObjectSpec,
    centre: np.ndarray,
    site_z: float,
    closing_yaw: float,
    obstacles: Sequence[ObjectSpec],
) -> bool:
    parts, radius = _top_parts(centre, site_z, closing_yaw)
    for other in obstacles:
        if other.name == obj.name or _far_in_plan(centre, radius, other):
            continue  # most neighbours: beyond every part's reach
        if _parts_hit(parts, other):
            return True
    return False


def _obbs_overlap(
    ca: np.ndarray, ra: np.ndarray, ha: np.ndarray, cb: np.ndarray, rb: np.ndarray, hb: np.ndarray
) -> bool:
    """Separating-axis test of two oriented boxes (centre (3,), axes as columns (3, 3), half extents (3,)).

    Boxes farther apart than their circumscribed spheres are refused first (most
    neighbour pairs); the 15 axes are tested at once.
    """
    d = cb - ca
    reach = math.sqrt(float(ha @ ha)) + math.sqrt(float(hb @ hb))
    if float(d @ d) > reach * reach:
        return False
    cross = np.cross(ra.T[:, None, :], rb.T[None, :, :]).reshape(9, 3)
    axes = np.vstack([ra.T, rb.T, cross])
    norms = np.linalg.norm(axes, axis=1)
    keep = norms >= 1e-9
    axes = axes[keep] / norms[keep, None]
    pa = np.abs(axes @ ra) @ ha
    pb = np.abs(axes @ rb) @ hb
    return not bool(np.any(np.abs(axes @ d) >= pa + pb))


def _swept_hand_boxes(
    grasp: Grasp, obj: ObjectSpec
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Oriented boxes (centre, axes, half extents) the open hand sweeps on a non-top grasp.

    In the gripper frame at contact: the open fingers from the pre-grasp back-off
    to the fingertips, the hand behind them, both widened by the lift.
    """
    rot = grasp.rotation(obj)
    site = grasp.contact_position(obj)
    d, lift = grasp.approach_clearance, grasp.lift
    out = []
    # (x range, y half, z range) in the gripper frame; x is vertical for side grasps
    spans = [
        ((-FINGER_WIDTH / 2, FINGER_WIDTH / 2), FINGER_OPENING / 2 + FINGER_THICKNESS,
         (-HAND_ABOVE_SITE - d, FINGERTIP_BELOW_SITE)),
        ((-HAND_HALF_WIDTH, HAND_HALF_WIDTH), HAND_HALF_LENGTH,
         (-HAND_ABOVE_SITE - HAND_DEPTH - d, -HAND_ABOVE_SITE)),
    ]  # fmt: skip
    up = rot.T @ np.array([0.0, 0.0, lift])  # the lift, in the gripper frame
    for (x_lo, x_hi), y_half, (z_lo, z_hi) in spans:
        lo = np.array([x_lo, -y_half, z_lo])
        hi = np.array([x_hi, y_half, z_hi])
        lo, hi = np.minimum(lo, lo + up), np.maximum(hi, hi + up)
        centre = site + rot @ ((lo + hi) / 2.0)
        out.append((centre, rot, (hi - lo) / 2.0))
    return out


def grasp_blocked(grasp: Grasp, obj: ObjectSpec, obstacles: Sequence[ObjectSpec]) -> bool:
    """Whether the open hand of ``grasp`` on ``obj`` would sweep into one of ``obstacles``.

    Top grasps: the open fingers lowered to the grasp depth and the hand above
    them, against each obstacle's box. Other grasps: the fingers and hand swept
    from the pre-grasp pose to contact and up by the lift, as oriented boxes.
    Obstacles are boxes (their bounding boxes); ``obj`` itself is ignored.
    """
    if grasp.is_top:
        return _fingers_blocked(obj, grasp.closing_yaw(obj), grasp.depth, obstacles)
    others = [o for o in obstacles if o.name != obj.name]
    if not others:
        return False
    parts = _swept_hand_boxes(grasp, obj)
    for other in others:
        centre = np.asarray(other.pos, dtype=float)
        axes = _yaw_matrix(other.yaw)
        half = np.asarray(other.size, dtype=float) / 2.0
        if any(_obbs_overlap(c, r, h, centre, axes, half) for c, r, h in parts):
            return True
    return False


# --- candidates ----------------------------------------------------------------------


def _top_candidates(obj: ObjectSpec, preferred: float) -> list[tuple[float, float, float, int]]:
    """(yaw_in_object, width, depth, level) of every top candidate of a box, in order."""
    sx, sy, sz = obj.size
    base_depth = min(sz / 2.0, MAX_GRASP_DEPTH)
    levels: list[list[tuple[float, float, float]]] = []
    aligned = []
    for k in range(4):
        rel = k * math.pi / 2.0
        width = sx if k % 2 == 0 else sy
        aligned.append((rel, width))
    fit = [(rel, w) for rel, w in aligned if w <= FINGER_OPENING - FIT_MARGIN]

    def order(cands: list[tuple[float, float]]) -> list[tuple[float, float]]:
        # Wrist-friendly first (closing yaw within 90 deg of the natural one; the
        # half-turned twin needs the wrist near its limit), then narrower boxes
        # (more opening to spare), then the yaw nearest the natural one.
        def key(c: tuple[float, float]) -> tuple[bool, float, float, float]:
            dist = abs(_wrap(obj.yaw + c[0] - preferred))
            return (dist > math.pi / 2 + 1e-6, round(c[1], 4), dist, c[0])

        return sorted(cands, key=key)

    levels.append([(rel, w, base_depth) for rel, w in order(fit)])
    shallow = max(0.6 * base_depth, 0.01)
    if shallow < base_depth - 1e-9:
        levels.append([(rel, w, shallow) for rel, w in order(fit)])
    tilted = []
    for rel, _ in fit:
        for delta in (math.radians(12.0), -math.radians(12.0)):
            along = sx if round(rel / (math.pi / 2)) % 2 == 0 else sy
            across = sy if along == sx else sx
            width = along * abs(math.cos(delta)) + across * abs(math.sin(delta))
            if width <= FINGER_OPENING - FIT_MARGIN:
                tilted.append((rel + delta, width))
    levels.append([(rel, w, base_depth) for rel, w in order(tilted)])
    out = []
    for level, cands in enumerate(levels):
        out.extend((rel, w, d, level) for rel, w, d in cands)
    return out


def _cylinder_top_candidates(
    obj: ObjectSpec, preferred: float
) -> list[tuple[float, float, float, int]]:
    """Top grasps across a cylinder's diameter: the natural closing yaw, then turned away."""
    width = 2.0 * float(obj.radius)
    if width > FINGER_OPENING - FIT_MARGIN:
        return []
    depth = min(obj.size[2] / 2.0, MAX_GRASP_DEPTH)
    rel0 = _wrap(preferred - obj.yaw)
    deltas = [0.0, math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2 + 1e-9]
    return [(_wrap(rel0 + d), width, depth, 0) for d in deltas]


def _low_reach(pitch: float) -> float:
    """How far the open hand reaches below its grasp point at an approach pitched down ``pitch`` [m]."""
    c, sn = math.cos(pitch), math.sin(pitch)
    fingertip = FINGERTIP_BELOW_SITE * sn + FINGER_WIDTH / 2 * c
    hand = -HAND_ABOVE_SITE * sn + HAND_HALF_WIDTH * c
    return max(fingertip, hand)


def _side_height(obj: ObjectSpec, pitch: float = 0.0) -> float | None:
    """Grasp-point height above the object's centre for a side grasp, or None if too short.

    Pitched approaches: mid-height when the hand clears the support there, else
    as low as it clears; a horizontal one: as high as the finger pads stay on
    the object (the Panda's wrist hangs below a horizontal hand).
    """
    half = obj.size[2] / 2.0
    lo = -half + _low_reach(pitch) + 0.006
    hi = half - FINGER_WIDTH / 2.0
    if lo > hi + 1e-12:
        return None
    if (
        pitch == 0.0
    ):  # a horizontal hand: as high as the pads allow, to keep the wrist off the table
        return hi
    return min(max(0.0, lo), hi)


def _reach_yaw(obj: ObjectSpec) -> float:
    """Yaw of the horizontal direction from the robot base to the object [rad]."""
    return math.atan2(float(obj.pos[1]), float(obj.pos[0]))


def side_grasps(obj: ObjectSpec) -> list[Grasp]:
    """Side grasps of an upright box or cylinder, best first (unranked, unchecked).

    Horizontal approaches within :data:`SIDE_MAX_ANGLE` of the reach direction
    (boxes: along their faces whose across extent fits the opening; cylinders:
    the reach direction and 30/60 deg off it), the fingers closing
    horizontally, the grasp point mid-height where the hand clears the
    support. For each approach two hand rolls (the fingers swapped).
    """
    reach = _reach_yaw(obj)
    cands: list[
        tuple[float, float, float, float]
    ] = []  # (angle off reach, approach yaw, width, depth)
    if obj.shape == "cylinder":
        r = float(obj.radius)
        if 2 * r > FINGER_OPENING - FIT_MARGIN:
            return []
        for delta in (
            0.0,
            math.radians(30),
            -math.radians(30),
            math.radians(60),
            -math.radians(60),
        ):
            cands.append((abs(delta), _wrap(reach + delta - obj.yaw), 2 * r, r))
    else:
        sx, sy, _ = obj.size
        for k in range(4):
            rel = k * math.pi / 2.0  # approach direction in the object frame
            along, across = (sx, sy) if k % 2 == 0 else (sy, sx)
            if across > FINGER_OPENING - FIT_MARGIN:
                continue
            off = abs(_wrap(obj.yaw + rel - reach))
            if off > SIDE_MAX_ANGLE:
                continue
            cands.append((off, rel, across, min(along / 2.0, MAX_GRASP_DEPTH)))
    cands.sort(key=lambda c: (round(c[0], 6), round(c[2], 4), c[1]))
    out = []
    flat = _side_height(obj, 0.0)
    high = flat is not None and flat + obj.size[2] / 2.0 >= SIDE_FLAT_HEIGHT
    pitches = (0.0, *SIDE_PITCHES) if high else (*SIDE_PITCHES, 0.0)
    for (_, ayaw, width, depth), pitch, lift in itertools.product(cands, pitches, SIDE_LIFTS):
        z = _side_height(obj, pitch)
        if z is None:
            continue
        h = np.array([math.cos(ayaw), math.sin(ayaw), 0.0])
        a = math.cos(pitch) * h - np.array([0.0, 0.0, math.sin(pitch)])
        if obj.shape == "cylinder":
            near = -float(obj.radius)
        else:
            near = -(obj.size[0] if abs(h[0]) > 0.5 else obj.size[1]) / 2.0
        contact = h * (near + depth) + np.array([0.0, 0.0, z])
        for roll in (1.0, -1.0):
            closing = roll * np.array([-h[1], h[0], 0.0])
            out.append(
                Grasp(
                    obj.name,
                    _wrap(math.atan2(closing[1], closing[0])),
                    depth,
                    width,
                    SIDE_BACKOFF,
                    0,
                    "side",
                    tuple(a),
                    tuple(closing),
                    tuple(contact),
                    lift,
                )
            )
    return out


def _check_pose(obj: ObjectSpec) -> None:
    if not all(math.isfinite(v) for v in (*obj.pos, obj.yaw)):
        raise GraspError(f"object {obj.name!r} has a non-finite pose {obj.pos}, yaw {obj.yaw}", obj)


def _top_grasps(obj: ObjectSpec, preferred: float) -> list[tuple[Grasp, float]]:
    """Top grasps in order, each with its world closing yaw (as the finger check computes it)."""
    cands = (
        _cylinder_top_candidates(obj, preferred)
        if obj.shape == "cylinder"
        else _top_candidates(obj, preferred)
    )
    return [
        (Grasp(obj.name, _wrap(rel), d, w, APPROACH_CLEARANCE, 0), _wrap(obj.yaw + rel))
        for rel, w, d, _ in cands
    ]


def sample_grasps(
    obj: ObjectSpec,
    obstacles: Sequence[ObjectSpec] = (),
    *,
    preferred_yaw: float | None = None,
    mesh=None,
    side: bool = True,
) -> Iterator[Grasp]:
    """Grasps of an object, best first (the ``sample-grasp`` stream).

    Boxes: face-aligned top grasps whose closing-axis extent fits the finger
    opening (those within 90 deg of ``preferred_yaw`` first, as the wrist's
    range favours them, then narrower first, then nearest), then the same at a
    shallower depth, then small yaw offsets from the faces. Cylinders: top
    grasps across the diameter, the natural closing yaw first. Then, only when
    none of those is clear of ``obstacles`` (a top grasp is blocked, or the
    object is too wide or too tall for one): side grasps (:func:`side_grasps`).
    Meshes: :func:`antipodal_grasps` on ``mesh``. Grasps whose hand would
    sweep into one of ``obstacles`` are skipped (:func:`grasp_blocked`).

    Args:
        obj: the object to grasp (pose as believed).
        obstacles: other boxes that the hand must not sweep into; ``obj``
            itself may be among them (it is ignored).
        preferred_yaw: world closing yaw to prefer for top grasps [rad];
            default :func:`preferred_closing_yaw` of the object's position.
        mesh: a ``trimesh.Trimesh`` of a mesh object in its object frame
            (centred on its bounding box); default :func:`object_mesh`.
        side: also offer side grasps when no top grasp is clear.

    Yields:
        :class:`Grasp` candidates, ranked in order, each yielded once, deterministic.
    """
    _check_pose(obj)
    preferred = preferred_closing_yaw(obj.pos) if preferred_yaw is None else float(preferred_yaw)
    rank = 0
    if obj.shape == "mesh":
        if mesh is None:
            mesh = object_mesh(obj)
        for g in antipodal_grasps(obj, mesh):
            if not grasp_blocked(g, obj, obstacles):
                yield _ranked(g, rank)
                rank += 1
        return
    any_top = False
    for g, closing_yaw in _top_grasps(obj, preferred):
        if _fingers_blocked(obj, closing_yaw, g.depth, obstacles):
            continue
        any_top = True
        yield _ranked(g, rank)
        rank += 1
    if any_top or not side:
        return
    for g in side_grasps(obj):
        if not grasp_blocked(g, obj, obstacles):
            yield _ranked(g, rank)
            rank += 1


def _ranked(g: Grasp, rank: int) -> Grasp:
    return g if g.rank == rank else Grasp(**{**g.__dict__, "rank": rank})


# --- antipodal grasps on meshes ------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _catalogue_mesh(name: str, size: tuple[float, float, float]):
    import trimesh

    from boxels import shapes  # the mesh catalogue (how ``mesh`` names resolve to files)

    verts, faces = shapes.local_mesh(
        ObjectSpec("m", size, (0.0, 0.0, 0.0), shape="mesh", mesh=name)
    )
    return trimesh.Trimesh(verts, faces, process=False)


def object_mesh(obj: ObjectSpec):
    """A mesh object's ``trimesh.Trimesh`` in its object frame, from the mesh catalogue.

    Raises:
        GraspError: the catalogue (``boxels.shapes``) is missing or does not know the mesh.
    """
    try:
        return _catalogue_mesh(obj.mesh, tuple(float(v) for v in obj.size))
    except (ImportError, ValueError) as e:
        raise GraspError(
            f"mesh object {obj.name!r} ({obj.mesh!r}) has no mesh to grasp: {e}", obj.mesh
        ) from e


def _ray_hits(mesh, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Farthest hit distance (NaN if none) and its triangle (-1) of each ray with the mesh.

    Moller-Trumbore over all (ray, triangle) pairs in numpy (meshes here are
    small); the farthest hit is where a ray into a convex-ish body leaves it.
    """
    tri = np.asarray(mesh.triangles, dtype=float)  # (T, 3, 3)
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    out = np.full(len(origins), np.nan)
    faces = np.full(len(origins), -1)
    for i, (o, d) in enumerate(zip(origins, dirs, strict=True)):
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        t_vec = o - v0
        u = np.einsum("ij,ij->i", t_vec, p) * inv
        q = np.cross(t_vec, e1)
        v = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
        if hit.any():
            k = int(np.flatnonzero(hit)[np.argmax(t[hit])])
            out[i], faces[i] = float(t[k]), k
    return out, faces


def antipodal_grasps(
    obj: ObjectSpec,
    mesh,
    *,
    n_samples: int = 300,
    mu: float = 0.5,
    max_tilt: float = math.radians(25.0),
    seed: int = 0,
) -> list[Grasp]:
    """Antipodal grasps of a mesh object, best first (unranked, unchecked against neighbours).

    Samples ``n_samples`` surface points with trimesh (fixed ``seed``); from each
    casts a ray inward along its normal to the opposite surface. A pair is a
    grasp when both normals lie within the friction cone (half angle
    ``atan(mu)``) of the line joining them, the two points are at most the
    opening (minus a margin) apart, the line is within ``max_tilt`` of
    horizontal, and the fingertips stay above the object's bottom. Each pair
    gives a top approach (straight down, if the hand clears the mesh) and a
    side approach (horizontal, across the pair, away from the robot), scored
    by the friction angles and the height (lower pairs are steadier for a
    side grasp, higher ones clearer for a top grasp).

    Args:
        obj: the object (pose, bounding ``size``).
        mesh: ``trimesh.Trimesh`` in the object frame, centred on its bounding box [m].
        n_samples: surface samples.
        mu: friction coefficient of the cone.
        max_tilt: largest tilt of the closing line from horizontal [rad].
        seed: the sampler's seed.
    """
    import trimesh

    if not (isinstance(mu, (int, float)) and mu > 0):
        raise GraspError(f"mu must be a number > 0, got {mu!r}", mu)
    pts, faces = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
    normals = np.asarray(mesh.face_normals)[faces]
    dist, hit_faces = _ray_hits(mesh, pts - 1e-5 * normals, -normals)
    cone = math.atan(mu)
    bottom = -obj.size[2] / 2.0
    verts = np.asarray(mesh.vertices, dtype=float)
    reach = _reach_yaw(obj)
    scored: list[tuple[float, Grasp]] = []
    for p, n, t, hit in zip(pts, normals, dist, hit_faces, strict=True):
        if not math.isfinite(t) or t > FINGER_OPENING - FIT_MARGIN or t < 0.005:
            continue
        q = p - t * n
        d = (q - p) / t  # closing line, from p to q
        nq = np.asarray(mesh.face_normals)[int(hit)]  # the face the ray leaves through
        a_p = math.acos(min(1.0, max(-1.0, float(-n @ d))))
        a_q = math.acos(min(1.0, max(-1.0, float(nq @ d))))
        if a_p > cone or a_q > cone:
            continue
        tilt = math.asin(min(1.0, abs(float(d[2]))))
        if tilt > max_tilt:
            continue
        mid = (p + q) / 2.0
        closing = d if d[1] >= 0 or abs(d[1]) < 1e-9 and d[0] >= 0 else -d
        width = float(t)
        friction = (a_p + a_q) / (2 * cone)
        yaw = math.atan2(closing[1], closing[0])
        # top approach: straight down, projected orthogonal to the closing line
        down = np.array([0.0, 0.0, -1.0]) - closing * (-closing[2])
        down /= np.linalg.norm(down)
        if mid[2] - FINGERTIP_BELOW_SITE > bottom + 0.003 and _hand_clear(
            verts, mid, down, closing
        ):
            depth = obj.size[2] / 2.0 - float(mid[2])
            g = Grasp(obj.name, yaw, depth, width, APPROACH_CLEARANCE, 0, "antipodal",
                      tuple(down), tuple(closing), tuple(mid), 0.0)  # fmt: skip
            scored.append((friction + depth / max(obj.size[2], 1e-6), g))
        # side approach: horizontal, across the closing line, away from the robot
        horiz = np.cross(closing, [0.0, 0.0, 1.0])
        if np.linalg.norm(horiz) < 1e-6 or float(mid[2]) - bottom < SIDE_SITE_MIN:
            continue
        horiz /= np.linalg.norm(horiz)
        world = _yaw_matrix(obj.yaw) @ horiz
        if math.cos(reach) * world[0] + math.sin(reach) * world[1] < 0:
            horiz = -horiz
            world = -world
        off = abs(_wrap(math.atan2(world[1], world[0]) - reach))
        side_axis = horiz - closing * float(closing @ horiz)
        side_axis /= np.linalg.norm(side_axis)
        if off <= SIDE_MAX_ANGLE and _hand_clear(verts, mid, side_axis, closing):
            g = Grasp(obj.name, yaw, 0.0, width, SIDE_BACKOFF, 0, "antipodal",
                      tuple(side_axis), tuple(closing), tuple(mid), SIDE_LIFT)  # fmt: skip
            scored.append((1.0 + friction + off / SIDE_MAX_ANGLE, g))
    scored.sort(key=lambda s: s[0])
    out: list[Grasp] = []
    for _, g in scored:  # drop near-duplicates (same axes, contacts within 5 mm)
        if any(
            g.approach == h.approach
            and np.allclose(g.closing, h.closing, atol=0.05)
            and np.linalg.norm(np.subtract(g.contact, h.contact)) < 0.005
            for h in out
        ):
            continue
        out.append(g)
    return out


def _hand_clear(
    verts: np.ndarray, site: np.ndarray, approach: np.ndarray, closing: np.ndarray
) -> bool:
    """Whether no mesh vertex lies in the hand or the open fingers (gripper frame at ``site``)."""
    x = np.cross(closing, approach)
    rel = verts - site
    gx, gy, gz = rel @ x, rel @ closing, rel @ approach
    in_hand = (
        (gz < -HAND_ABOVE_SITE) & (np.abs(gy) < HAND_HALF_LENGTH) & (np.abs(gx) < HAND_HALF_WIDTH)
    )
    in_fingers = (
        (gz >= -HAND_ABOVE_SITE)
        & (gz <= FINGERTIP_BELOW_SITE)
        & (np.abs(gx) < FINGER_WIDTH / 2)
        & (np.abs(gy) >= FINGER_OPENING / 2)
        & (np.abs(gy) < FINGER_OPENING / 2 + FINGER_THICKNESS)
    )
    return not bool(in_hand.any() or in_fingers.any())
