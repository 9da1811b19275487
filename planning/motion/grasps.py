"""Top-down grasps for boxes: the ``sample-grasp`` stream.

A :class:`Grasp` is defined relative to the object (so it survives the object
being moved): the gripper points straight down (its approach axis along world
-z), its fingers close along an axis at ``yaw_in_object`` from the object's x
axis, and the grasp point (the ``gripper`` site, midway between the
fingertips) sits ``depth`` below the object's top face. The approach pose is
the thesis's: the grasp point 0.10 m above the object's centre; execution
lowers the arm from there to the contact pose.

Beyond the thesis's single grasp, :func:`sample_grasps` yields candidates
aligned with the box faces whose extent along the closing axis fits the
Panda's 8 cm finger opening, best first, and then further candidates
(shallower grasps, small yaw offsets) when asked for more. Candidates whose
open fingers would sweep into a neighbouring box are skipped.

Example:
    >>> from boxels.scene import ObjectSpec
    >>> cube = ObjectSpec("c", size=(0.05, 0.05, 0.05), pos=(0.5, 0.0, 0.025))
    >>> g = next(sample_grasps(cube))
    >>> g.contact_position(cube).round(3).tolist()
    [0.5, 0.0, 0.025]
    >>> g.approach_position(cube).round(3).tolist()
    [0.5, 0.0, 0.125]
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from boxels.scene import ObjectSpec
from planning.errors import PlanningError

__all__ = [
    "APPROACH_CLEARANCE",
    "FINGER_OPENING",
    "MAX_GRASP_DEPTH",
    "Grasp",
    "GraspError",
    "gripper_rotation",
    "preferred_closing_yaw",
    "sample_grasps",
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
HAND_HALF_LENGTH = 0.102
"""Half extent of the hand along the closing axis [m]."""
HAND_HALF_WIDTH = 0.031
"""Half extent of the hand across the closing axis [m]."""


class GraspError(PlanningError, ValueError):
    """A grasp request is malformed (e.g. a non-finite object pose)."""


def _wrap(angle: float) -> float:
    """Angle wrapped into [-pi, pi) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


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


@dataclass(frozen=True)
class Grasp:
    """A top-down grasp of a box, relative to the object.

    Attributes:
        object_name: the grasped object.
        yaw_in_object: finger closing axis relative to the object's x axis [rad].
        depth: grasp point below the object's top face [m].
        width: the box's extent along the closing axis [m] (closed finger gap).
        approach_clearance: grasp point above the object's centre at the
            approach pose [m].
        rank: position in the generator's order (0 = best).
    """

    object_name: str
    yaw_in_object: float
    depth: float
    width: float
    approach_clearance: float = APPROACH_CLEARANCE
    rank: int = 0

    @property
    def opening_margin(self) -> float:
        """Free opening beside the box with the fingers open [m]."""
        return FINGER_OPENING - self.width

    def closing_yaw(self, obj: ObjectSpec, yaw: float | None = None) -> float:
        """World yaw of the finger closing axis for the object at ``yaw`` [rad]."""
        return _wrap((obj.yaw if yaw is None else yaw) + self.yaw_in_object)

    def contact_offset(self, obj: ObjectSpec) -> float:
        """Height of the grasp point above the object's centre at contact [m]."""
        return obj.size[2] / 2.0 - self.depth

    def contact_position(self, obj: ObjectSpec, pos: Sequence[float] | None = None) -> np.ndarray:
        """World grasp point at contact for the object centred at ``pos`` [m], shape (3,)."""
        p = np.asarray(obj.pos if pos is None else pos, dtype=float)
        return p + np.array([0.0, 0.0, self.contact_offset(obj)])

    def approach_position(self, obj: ObjectSpec, pos: Sequence[float] | None = None) -> np.ndarray:
        """World grasp point at the approach pose [m], shape (3,)."""
        p = np.asarray(obj.pos if pos is None else pos, dtype=float)
        return p + np.array([0.0, 0.0, self.approach_clearance])

    def rotation(self, obj: ObjectSpec, yaw: float | None = None) -> np.ndarray:
        """World rotation of the gripper frame for this grasp, shape (3, 3)."""
        return gripper_rotation(self.closing_yaw(obj, yaw))

    def object_in_gripper(self, obj: ObjectSpec) -> tuple[np.ndarray, float]:
        """The held object's pose in the gripper frame.

        Returns:
            (position [m] of the object's centre in the gripper frame, shape (3,),
            yaw [rad] of the object's x axis about the gripper's approach axis,
            measured in the world's horizontal plane: object yaw = closing yaw - yaw_in_object).
        """
        # The centre lies straight below the grasp point, i.e. along gripper +z.
        return np.array([0.0, 0.0, self.contact_offset(obj)]), -self.yaw_in_object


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
    axis = np.array([math.cos(closing_yaw), math.sin(closing_yaw)])
    centre = np.asarray(obj.pos[:2], dtype=float)
    offset = FINGER_OPENING / 2.0 + FINGER_THICKNESS / 2.0
    half = np.array([FINGER_THICKNESS / 2.0, FINGER_WIDTH / 2.0])  # along, across closing axis
    # (footprint corners, z range) of each finger and of the hand above them
    parts = [
        (
            _rect_corners(centre + sign * offset * axis, half, closing_yaw),
            site_z - FINGERTIP_BELOW_SITE,
            site_z + HAND_ABOVE_SITE,
        )
        for sign in (-1.0, 1.0)
    ]
    hand = _rect_corners(centre, np.array([HAND_HALF_LENGTH, HAND_HALF_WIDTH]), closing_yaw)
    parts.append((hand, site_z + HAND_ABOVE_SITE, math.inf))
    for other in obstacles:
        if other.name == obj.name:
            continue
        o_lo, o_hi = other.pos[2] - other.size[2] / 2.0, other.pos[2] + other.size[2] / 2.0
        rect = _rect_corners(
            np.asarray(other.pos[:2], dtype=float), np.asarray(other.size[:2]) / 2.0, other.yaw
        )
        for corners, z_lo, z_hi in parts:
            if o_hi > z_lo and o_lo < z_hi and _rects_overlap(corners, rect):
                return True
    return False


def _candidates(obj: ObjectSpec, preferred: float) -> list[tuple[float, float, float, int]]:
    """(yaw_in_object, width, depth, level) of every candidate, in the order yielded."""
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


def sample_grasps(
    obj: ObjectSpec,
    obstacles: Sequence[ObjectSpec] = (),
    *,
    preferred_yaw: float | None = None,
) -> Iterator[Grasp]:
    """Top-down grasps of a box, best first (the ``sample-grasp`` stream).

    Yields face-aligned grasps whose closing-axis extent fits the finger
    opening (those within 90 deg of ``preferred_yaw`` first, as the wrist's
    range favours them, then narrower first, then nearest), then the same at
    a shallower depth, then small yaw offsets from the faces. Grasps whose open
    fingers would sweep into one of ``obstacles`` (boxes, e.g. the believed
    neighbours) are skipped. A box too wide on both horizontal axes yields
    nothing.

    Args:
        obj: the box to grasp (pose as believed).
        obstacles: other boxes that the fingers must not sweep into; ``obj``
            itself may be among them (it is ignored).
        preferred_yaw: world closing yaw to prefer [rad]; default
            :func:`preferred_closing_yaw` of the object's position.

    Yields:
        :class:`Grasp` candidates, each yielded once, deterministic.
    """
    if not all(math.isfinite(v) for v in (*obj.pos, obj.yaw)):
        raise GraspError(f"object {obj.name!r} has a non-finite pose {obj.pos}, yaw {obj.yaw}", obj)
    preferred = preferred_closing_yaw(obj.pos) if preferred_yaw is None else float(preferred_yaw)
    rank = 0
    for rel, width, depth, _level in _candidates(obj, preferred):
        if _fingers_blocked(obj, _wrap(obj.yaw + rel), depth, obstacles):
            continue
        yield Grasp(obj.name, _wrap(rel), depth, width, APPROACH_CLEARANCE, rank)
        rank += 1
