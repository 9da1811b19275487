"""Know-If belief over Boxels: what the robot knows about where each object is.

One Know-If value per (object, boxel) (thesis Section 4.2): KNOWN_AT, KNOWN_NOT_AT
or UNKNOWN. Detected objects are known at their own OBJECT boxel and known not
to be anywhere else. A hidden object (named by the goal, not yet seen) is
UNKNOWN at every SHADOW boxel that has not been observed, and KNOWN_NOT_AT
everywhere else (free space is visible, so known empty; an object boxel is
taken by its object).

Observed regions are remembered as boxes in the world frame, not as boxel ids,
so they survive a re-partition: after :meth:`Belief.rebind` a new shadow is
observed only if observed boxes cover it completely (never declared empty
without being seen).

The belief holds the ``boxels.Partition`` itself (or reads one from the
partition JSON) and adds the planner's queries over it: boxels by id, the
boxels resting on the table, and which objects fit which boxel (minus the
cells where putting an object down failed, :attr:`Belief.excluded_fits`).

The belief is plain data: :meth:`Belief.to_dict` / :meth:`Belief.from_dict`
round-trip through JSON.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field, replace
from typing import Any

from boxels.partition import Boxel, Partition
from boxels.visibility import on_surface
from planning.errors import PlanningError

__all__ = [
    "BeliefError",
    "KnowIf",
    "ObjectBelief",
    "Belief",
    "box_covered",
    "as_partition",
    "OBSERVED_SLACK",
]

_COVER_TOL = 1e-9  # [m^3] slack when comparing covered volume
_FIT_TOL = 1e-9  # [m] slack when fitting an object's extents into a boxel
# [m] A shadow counts as observed when the boxes observed so far cover it except
# for a shell this thin at its faces. The same region re-partitioned after an
# object moved by a fraction of a millimetre otherwise keeps a 10-100 um sliver
# "unknown" and is sensed again and again. Sound for the sought objects (4 cm
# and up): an object inside the shadow would reach into the observed core.
OBSERVED_SLACK = 0.002


class BeliefError(PlanningError, ValueError):
    """A belief query or update names something the belief does not hold."""


class KnowIf(enum.Enum):
    """Know-If value of ``obj_at_boxel(o, b)``."""

    KNOWN_AT = "known-at"
    KNOWN_NOT_AT = "known-not-at"
    UNKNOWN = "unknown"


@dataclass(frozen=True)
class ObjectBelief:
    """What the robot believes about one object.

    Attributes:
        name: object name (also its geom name in the worlds).
        size: full extents [m], (3,).
        pos: box centre [m] in the world frame, or None while hidden.
        yaw: rotation about z [rad].
        movable: whether the robot may pick it.
        is_tray: whether it is the tray (a support, never picked).
        boxel: id of its OBJECT boxel in the current partition; None while
            hidden, held, or stacked (a stacked object's boxel is itself).
        shape: ``box``, ``cylinder`` or ``mesh`` as perceived (``size`` is its
            bounding box either way); radius and mesh as in ``boxels.scene.ObjectSpec``.
    """

    name: str
    size: tuple[float, float, float]
    pos: tuple[float, float, float] | None = None
    yaw: float = 0.0
    movable: bool = True
    is_tray: bool = False
    boxel: str | None = None
    shape: str = "box"
    radius: float | None = None
    mesh: str | None = None

    @property
    def pose_known(self) -> bool:
        return self.pos is not None

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "size": list(self.size),
            "pos": None if self.pos is None else list(self.pos),
            "yaw": self.yaw,
            "movable": self.movable,
            "is_tray": self.is_tray,
            "boxel": self.boxel,
            "shape": self.shape,
            "radius": self.radius,
            "mesh": self.mesh,
        }

    @classmethod
    def from_dict(cls, d: dict) -> ObjectBelief:
        pos = d.get("pos")
        return cls(
            name=str(d["name"]),
            size=tuple(float(v) for v in d["size"]),
            pos=None if pos is None else tuple(float(v) for v in pos),
            yaw=float(d.get("yaw", 0.0)),
            movable=bool(d.get("movable", True)),
            is_tray=bool(d.get("is_tray", False)),
            boxel=d.get("boxel"),
            shape=str(d.get("shape", "box")),
            radius=None if d.get("radius") is None else float(d["radius"]),
            mesh=d.get("mesh"),
        )


Box = tuple[tuple[float, float, float], tuple[float, float, float]]


def _volume(lo, hi) -> float:
    return math.prod(max(0.0, b - a) for a, b in zip(lo, hi, strict=True))


def _subtract(box: Box, cut: Box) -> list[Box]:
    """Disjoint pieces of ``box`` outside ``cut`` (at most 6 boxes)."""
    lo, hi = list(box[0]), list(box[1])
    clo, chi = cut
    if any(chi[i] <= lo[i] or clo[i] >= hi[i] for i in range(3)):
        return [box]
    pieces: list[Box] = []
    for axis in range(3):
        if clo[axis] > lo[axis]:
            p_hi = list(hi)
            p_hi[axis] = clo[axis]
            pieces.append((tuple(lo), tuple(p_hi)))
            lo[axis] = clo[axis]
        if chi[axis] < hi[axis]:
            p_lo = list(lo)
            p_lo[axis] = chi[axis]
            pieces.append((tuple(p_lo), tuple(hi)))
            hi[axis] = chi[axis]
    return [p for p in pieces if _volume(*p) > 0.0]


def box_covered(box: Box, covers: list[Box], slack: float = 0.0) -> bool:
    """Whether the union of ``covers`` contains ``box`` (exact box arithmetic).

    With ``slack`` > 0 [m], only ``box`` shrunk by ``slack`` on every side must
    be covered (a box thinner than ``2 * slack`` is covered trivially).
    """
    if slack > 0:
        lo = tuple(v + slack for v in box[0])
        hi = tuple(v - slack for v in box[1])
        if any(h <= v for v, h in zip(lo, hi, strict=True)):
            return True
        box = (lo, hi)
    remaining = [box]
    for cut in covers:
        remaining = [piece for r in remaining for piece in _subtract(r, cut)]
        if not remaining:
            return True
    return sum(_volume(*r) for r in remaining) <= _COVER_TOL


def as_partition(partition: Partition | dict) -> Partition:
    """The partition itself, or one read from its JSON dict (``boxels.Partition.from_dict``).

    Raises:
        BeliefError: neither a Partition nor a dict.
        boxels.PartitionError: a malformed partition document (names the key).
    """
    if isinstance(partition, Partition):
        return partition
    if isinstance(partition, dict):
        return Partition.from_dict(partition)
    raise BeliefError(
        f"a partition must be a boxels.Partition or its JSON dict, got {type(partition).__name__}",
        partition,
    )


@dataclass
class Belief:
    """Know-If belief over the boxels of one partition.

    Attributes:
        partition: the partition the boxel ids refer to.
        objects: every object the robot knows of, detected or sought.
        excluded_fits: (object, boxel) pairs kept out of :meth:`fits` (a place
            there failed physically).
        observed: ids of SHADOW boxels whose contents have been observed.
        observed_boxes: world boxes [m] of every region ever observed.
        held: name of the object in the gripper, or None.
        on: stacking state, top object -> support object.
        held_grasp: the ``planning.motion.grasps.Grasp`` holding it, when known (plans
            from a held object carry it on with this grasp).
        offered: the unknown shadows the next planner call may sense, or None
            for all of them (:mod:`planning.agent.focus`). Never a statement
            about the world: the others stay unknown.
    """

    partition: Partition
    objects: dict[str, ObjectBelief]
    excluded_fits: frozenset[tuple[str, str]] = frozenset()
    observed: set[str] = field(default_factory=set)
    observed_boxes: list[Box] = field(default_factory=list)
    held: str | None = None
    on: dict[str, str] = field(default_factory=dict)
    held_grasp: Any = None
    offered: frozenset[str] | None = None

    # --- construction ---------------------------------------------------------

    @classmethod
    def from_partition(
        cls,
        partition: Any,
        detections: Any,
        hidden: dict[str, tuple[float, float, float]] | None = None,
        held: str | None = None,
        on: dict[str, str] | None = None,
    ) -> Belief:
        """Belief right after detection: every shadow unknown for every hidden object.

        Args:
            partition: a ``boxels.Partition`` or its JSON dict.
            detections: detected objects: a ``SceneSpec`` (its ``objects``) or
                an iterable of ``ObjectSpec``.
            hidden: sought objects not yet seen, name -> full size [m].
            held: object in the gripper, if any.
            on: known stacking state, top -> support.

        Raises:
            BeliefError: a hidden name is also detected, or held/on name unknown objects.
        """
        view = as_partition(partition)
        specs = list(getattr(detections, "objects", detections))
        objects: dict[str, ObjectBelief] = {}
        for spec in specs:
            objects[spec.name] = ObjectBelief(
                name=spec.name,
                size=tuple(float(v) for v in spec.size),
                pos=tuple(float(v) for v in spec.pos),
                yaw=float(spec.yaw),
                movable=bool(spec.movable) and spec.role != "tray",
                is_tray=spec.role == "tray",
                shape=getattr(spec, "shape", "box"),
                radius=getattr(spec, "radius", None),
                mesh=getattr(spec, "mesh", None),
            )
        for name, size in (hidden or {}).items():
            if name in objects:
                raise BeliefError(f"hidden object {name!r} is also detected", name)
            objects[name] = ObjectBelief(name=name, size=tuple(float(v) for v in size))
        belief = cls(partition=view, objects=objects, held=held, on=dict(on or {}))
        belief._check_names()
        belief._assign_boxels()
        return belief

    def _check_names(self) -> None:
        names = set(self.objects)
        if self.held is not None and self.held not in names:
            raise BeliefError(
                f"held object {self.held!r} unknown; known: {sorted(names)}", self.held
            )
        for top, support in self.on.items():
            for n in (top, support):
                if n not in names:
                    raise BeliefError(f"stacking names {n!r}; known: {sorted(names)}", n)

    def _assign_boxels(self) -> None:
        """Point each visible, free-standing object at its OBJECT boxel."""
        by_object = {b.object: b.id for b in self.partition.boxels if b.kind == "object"}
        for name, ob in list(self.objects.items()):
            boxel = None
            if ob.pose_known and name != self.held and name not in self.on:
                boxel = by_object.get(name)
            self.objects[name] = replace(ob, boxel=boxel)

    # --- queries -------------------------------------------------------------

    def object(self, name: str) -> ObjectBelief:
        """The belief about one object. Raises BeliefError naming the known objects."""
        try:
            return self.objects[name]
        except KeyError:
            raise BeliefError(
                f"unknown object {name!r}; known: {sorted(self.objects)}", name
            ) from None

    @property
    def hidden(self) -> list[str]:
        """Objects whose pose is still unknown (sorted)."""
        return sorted(n for n, o in self.objects.items() if not o.pose_known)

    @property
    def boxels(self) -> dict[str, Boxel]:
        """The partition's boxels by id, in the partition's order."""
        cached = self.__dict__.get("_by_id")
        if cached is None or cached[0] is not self.partition:
            cached = (self.partition, {b.id: b for b in self.partition.boxels})
            self.__dict__["_by_id"] = cached
        return cached[1]

    def surface_ids(self) -> frozenset[str]:
        """Ids of the boxels whose floor is the table top or a fixed object's top face.

        A fixed object (not movable, not a tray, square to the axes: a shelf
        board) holds up what stands on it: a boxel whose floor lies on its top
        face, inside its footprint, is a surface. Scenes without fixed objects
        have the table's boxels only.
        """
        cached = self.__dict__.get("_surface")
        if cached is not None and cached[0] is self.partition:
            return cached[1]
        th = self.partition.table_height
        tops = [
            (o.pos[2] + o.size[2] / 2, _footprint(o))
            for o in self.objects.values()
            if not o.movable and not o.is_tray and o.pose_known and _square(o.yaw)
        ]
        ids = frozenset(
            b.id
            for b in self.partition.boxels
            if on_surface(b.box, th) or any(_rests_on(b.box, z, fp) for z, fp in tops)
        )
        self.__dict__["_surface"] = (self.partition, ids)
        return ids

    def fits(self, obj: str, boxel: str) -> bool:
        """Whether ``obj`` fits ``boxel``: its footprint inside the boxel's, its height
        inside the free column on it (:meth:`free_column_height`; a hidden
        object: inside the boxel itself).

        ``compute-kin`` sets an object down square to the axes, at the multiple of
        pi/2 nearest its yaw (``planning.motion.kinematics.placement_yaw``), so a
        known object must fit that way round: its size, or swapped for an odd
        multiple. A hidden object's yaw is unknown: either way round. Pairs in
        :attr:`excluded_fits` never fit.
        """
        if (obj, boxel) in self.excluded_fits:
            return False
        b = self.boxels[boxel].box.size
        o = self.object(obj)
        sx, sy, sz = o.size
        t = _FIT_TOL
        if o.pose_known:
            if round(o.yaw / (math.pi / 2)) % 2:
                sx, sy = sy, sx
            fits_xy = sx <= b[0] + t and sy <= b[1] + t
            return fits_xy and sz <= self.free_column_height(boxel) + t
        fits_xy = (sx <= b[0] + t and sy <= b[1] + t) or (sy <= b[0] + t and sx <= b[1] + t)
        return fits_xy and sz <= b[2] + t

    def free_column_height(self, boxel: str) -> float:
        """Height [m] of free space standing on ``boxel``'s footprint, from its floor.

        A FREE_SPACE boxel on the table carries the free boxels stacked
        directly on it that cover its whole footprint, up to the first that
        does not: an object taller than the boxel itself, set down in it,
        reaches into them, and they were seen empty like it. The octree cuts
        free space into layers (about 0.1 m at clutter's leaf), so without
        the column a 14 cm occluder fitted no cell of a cluttered table.
        ``blocks_view_at`` tests such a place up to the object's height
        (:func:`boxels.visibility.blocks_view_facts`). Any other boxel: its own height.
        """
        cached = self.__dict__.get("_columns")
        if cached is None or cached[0] is not self.partition:
            cached = (self.partition, _free_columns(self.partition))
            self.__dict__["_columns"] = cached
        box = self.boxels[boxel].box
        return cached[1].get(boxel, float(box.size[2]))

    @property
    def shadows(self) -> list[str]:
        return sorted(b.id for b in self.partition.boxels if b.kind == "shadow")

    @property
    def unknown_shadows(self) -> list[str]:
        """Shadows not yet observed while some object is still hidden (sorted)."""
        if not self.hidden:
            return []
        return [s for s in self.shadows if s not in self.observed]

    @property
    def candidate_shadows(self) -> list[str]:
        """The unknown shadows the planner is offered (:attr:`offered`; all when None)."""
        unknown = self.unknown_shadows
        if self.offered is None:
            return unknown
        return [s for s in unknown if s in self.offered]

    def kif(self, obj: str, boxel: str) -> KnowIf:
        """Know-If value of ``obj_at_boxel(obj, boxel)``."""
        ob = self.object(obj)
        if boxel not in self.boxels and boxel not in self.objects:
            raise BeliefError(f"unknown boxel {boxel!r}", boxel)
        if ob.pose_known:
            return KnowIf.KNOWN_AT if self.location(obj) == boxel else KnowIf.KNOWN_NOT_AT
        record = self.boxels.get(boxel)
        if record is not None and record.kind == "shadow" and boxel not in self.observed:
            return KnowIf.UNKNOWN
        return KnowIf.KNOWN_NOT_AT

    def location(self, obj: str) -> str | None:
        """The boxel ``obj_at_boxel`` holds for ``obj``: its OBJECT boxel, itself when
        stacked, None when held or hidden."""
        ob = self.object(obj)
        if obj == self.held or not ob.pose_known:
            return None
        if obj in self.on:
            return obj
        return ob.boxel

    def clear(self, obj: str) -> bool:
        """Nothing is stacked on ``obj``."""
        return obj not in self.on.values()

    # --- updates after execution and observation --------------------------------

    def observe_region(
        self, region: str, found: dict[str, tuple[tuple, float]] | None = None
    ) -> None:
        """Record that ``region``'s contents were observed.

        Args:
            region: SHADOW boxel id that was sensed.
            found: objects seen there, name -> (pos [m] (3,), yaw [rad]); a
                name not yet in the belief is added as a new object (give its
                size with :meth:`add_object` first, or it is taken as a 5 cm cube).

        Raises:
            BeliefError: ``region`` is not a shadow of the partition.
        """
        record = self._shadow(region)
        self.observed.add(region)
        self.observed_boxes.append((record.lo, record.hi))
        for name, (pos, yaw) in (found or {}).items():
            self.object_found(name, pos, yaw)

    def add_object(self, name: str, size, pos=None, yaw: float = 0.0, movable: bool = True) -> None:
        """Add an object revealed by sensing (or sought); re-partition to give it a boxel."""
        self.objects[name] = ObjectBelief(
            name=name,
            size=tuple(float(v) for v in size),
            pos=None if pos is None else tuple(float(v) for v in pos),
            yaw=float(yaw),
            movable=movable,
        )

    def object_found(self, name: str, pos, yaw: float = 0.0) -> None:
        """An observation located ``name`` at ``pos`` [m] with ``yaw`` [rad]."""
        if name not in self.objects:
            self.add_object(name, (0.05, 0.05, 0.05))
        self.objects[name] = replace(
            self.objects[name], pos=tuple(float(v) for v in pos), yaw=float(yaw), boxel=None
        )

    def picked(self, name: str, grasp: Any = None) -> None:
        """The gripper now holds ``name`` (with ``grasp``, if known); a support under it becomes clear."""
        if self.held is not None:
            raise BeliefError(f"cannot pick {name!r}: already holding {self.held!r}", name)
        self.object(name)
        self.held = name
        self.held_grasp = grasp
        self.on.pop(name, None)
        self.objects[name] = replace(self.objects[name], boxel=None)

    def placed(self, name: str, pos, yaw: float = 0.0, support: str | None = None) -> None:
        """``name`` was released at ``pos`` [m]: on the table, or on ``support``."""
        if self.held != name:
            raise BeliefError(f"cannot place {name!r}: holding {self.held!r}", name)
        if support is not None:
            self.object(support)
            self.on[name] = support
        self.held = None
        self.held_grasp = None
        self.objects[name] = replace(
            self.objects[name], pos=tuple(float(v) for v in pos), yaw=float(yaw), boxel=None
        )

    def rebind(self, partition: Any) -> None:
        """Switch to a new partition (after re-partitioning), keeping what was observed.

        A new shadow counts as observed only if the boxes observed so far cover
        it entirely, up to a shell of ``OBSERVED_SLACK`` at its faces. Objects
        get their new OBJECT boxels.
        """
        self.partition = as_partition(partition)
        self.observed = {
            s
            for s in self.shadows
            if box_covered(self._box(s), self.observed_boxes, OBSERVED_SLACK)
        }
        self._assign_boxels()

    def _shadow(self, region: str) -> Boxel:
        record = self.boxels.get(region)
        if record is None or record.kind != "shadow":
            raise BeliefError(f"{region!r} is not a shadow boxel; shadows: {self.shadows}", region)
        return record

    def _box(self, boxel: str) -> Box:
        r = self.boxels[boxel]
        return (r.lo, r.hi)

    # --- JSON -------------------------------------------------------------------

    def to_dict(self) -> dict:
        """JSON-serialisable form (includes the partition view)."""
        return {
            "partition": self.partition.to_dict(),
            "excluded_fits": sorted([list(p) for p in self.excluded_fits]),
            "objects": [o.to_dict() for o in self.objects.values()],
            "observed": sorted(self.observed),
            "observed_boxes": [[list(lo), list(hi)] for lo, hi in self.observed_boxes],
            "held": self.held,
            "on": dict(self.on),
            "held_grasp": None if self.held_grasp is None else dataclasses.asdict(self.held_grasp),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Belief:
        belief = cls(
            partition=as_partition(d["partition"]),
            excluded_fits=frozenset((str(o), str(b)) for o, b in d.get("excluded_fits", [])),
            objects={o["name"]: ObjectBelief.from_dict(o) for o in d["objects"]},
            observed=set(d.get("observed", [])),
            observed_boxes=[
                (tuple(float(v) for v in lo), tuple(float(v) for v in hi))
                for lo, hi in d.get("observed_boxes", [])
            ],
            held=d.get("held"),
            on=dict(d.get("on", {})),
        )
        if d.get("held_grasp"):
            from planning.motion.grasps import Grasp

            belief.held_grasp = Grasp(**d["held_grasp"])
        belief._check_names()
        return belief


_SURFACE_TOL = 1e-6  # [m] a boxel's floor on a fixed top face


def _square(yaw: float) -> bool:
    """True when ``yaw`` is a multiple of pi/2 (the footprint is an axis-aligned box)."""
    q = yaw / (math.pi / 2)
    return abs(q - round(q)) < 1e-6


def _footprint(o: ObjectBelief) -> tuple[float, float, float, float]:
    sx, sy = o.size[0], o.size[1]
    if round(o.yaw / (math.pi / 2)) % 2:
        sx, sy = sy, sx
    return (o.pos[0] - sx / 2, o.pos[1] - sy / 2, o.pos[0] + sx / 2, o.pos[1] + sy / 2)


def _rests_on(box: Any, z: float, fp: tuple[float, float, float, float]) -> bool:
    """True when ``box``'s floor lies at ``z`` inside footprint ``fp``."""
    t = _SURFACE_TOL
    return (
        abs(box.lo[2] - z) <= t
        and box.lo[0] >= fp[0] - t
        and box.lo[1] >= fp[1] - t
        and box.hi[0] <= fp[2] + t
        and box.hi[1] <= fp[3] + t
    )


def _free_columns(partition: Any) -> dict[str, float]:
    """FREE_SPACE boxel on the table -> height of the free column standing on it [m]."""
    th = partition.table_height
    free = [b for b in partition.boxels if b.kind == "free_space"]
    eps = 1e-9
    out: dict[str, float] = {}
    for b in free:
        lo, hi = b.box.lo, b.box.hi
        if not on_surface(b.box, th):
            continue
        top = float(hi[2])
        while True:
            above = next(
                (
                    c
                    for c in free
                    if abs(c.box.lo[2] - top) <= eps
                    and c.box.hi[2] > top + eps  # a flat cell would hold the column still
                    and c.box.lo[0] <= lo[0] + eps
                    and c.box.lo[1] <= lo[1] + eps
                    and c.box.hi[0] >= hi[0] - eps
                    and c.box.hi[1] >= hi[1] - eps
                ),
                None,
            )
            if above is None:
                break
            top = float(above.box.hi[2])
        out[b.id] = top - float(lo[2])
    return out
