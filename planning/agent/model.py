"""What the agent knows of its world: detections, the partition and the belief.

A :class:`WorldModel` is fed only by perception (the detections a world
reports) and proprioception (what the gripper holds). From them it keeps

- the known objects at their measured poses, and the sought ones no camera
  has seen yet (with an assumed size);
- the partition of the workspace, rebuilt when it is stale (an object moved,
  appeared or was picked: shadows move with the objects);
- the Know-If belief over that partition, rebuilt every time, with every box
  ever observed remembered as geometry so it survives re-partitioning (a
  shadow is known empty only when observed boxes cover it).

It never reads a simulator: the scene frame gives it the workspace, cameras
and goal, not the hidden objects.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from boxels.geometry import AABB, subtract_all
from boxels.partition import Partition, build_partition
from boxels.scene import ObjectSpec, SceneSpec
from boxels.settings import PartitionSettings, auto_leaf
from planning.agent.world import checked_margin
from planning.belief import Belief

__all__ = [
    "WORKSPACE_NUDGE",
    "STACK_GAP_TOL",
    "SOUGHT_SIZE",
    "WorldModel",
    "sought_objects",
]

#: Largest distance [m] a detected object may poke out of the workspace and be nudged in.
WORKSPACE_NUDGE = 0.01
#: Largest gap [m] between an object's bottom and another's top for it to count as on it.
STACK_GAP_TOL = 0.01
#: Size assumed for a sought object no camera has seen [m]: the largest hidden cube.
SOUGHT_SIZE = (0.056, 0.056, 0.056)


def sought_objects(goal: dict[str, Any]) -> dict[str, tuple[float, float, float]]:
    """Objects the goal names, each with the assumed size of an unseen object [m]."""
    names = set()
    if goal.get("target"):
        names.add(goal["target"])
    for pair in goal.get("on", ()):
        names.update(pair)
    return {n: SOUGHT_SIZE for n in sorted(names)}


def _overlap(boxel: Any, box: Any, share: float = 0.5) -> bool:
    """True when ``box`` (lo, hi) covers at least ``share`` of ``boxel``'s volume."""
    lo = np.maximum(np.asarray(boxel.lo), np.asarray(box[0]))
    hi = np.minimum(np.asarray(boxel.hi), np.asarray(box[1]))
    inter = float(np.prod(np.clip(hi - lo, 0.0, None)))
    vol = float(np.prod(np.subtract(boxel.hi, boxel.lo)))
    return vol > 0 and inter >= share * vol


class WorldModel:
    """Known objects, partition and belief of one episode.

    Args:
        frame: the scene (workspace, table, cameras, goal); of its objects only the
            fixtures (role ``fixture``, not movable: the robot's map) are read.
        settings: how partitions are built (carried unchanged to the octree);
            default ``PartitionSettings()`` (semantic, automatic leaf).
        sees_everything: the world's perception sees all space (a clairvoyant
            baseline, ``planning.agent.world.sees_everything``): partitions
            then have no shadows.
        object_margin: how far [m] an object may reach beyond the box its
            detection reports (``planning.agent.world.pose_margin``): each
            detected object's footprint is grown by it in the partition (its
            boxel and the shadow it casts), so that a box fitted a little
            short of the true object leaves no part of it, or of the space
            behind it, in a free cell. The belief keeps the detected boxes
            (grasps, placements and motions use them). 0 (the default) for
            a perception that reports true boxes.
    """

    def __init__(
        self,
        frame: SceneSpec,
        settings: PartitionSettings | None = None,
        *,
        sees_everything: bool = False,
        object_margin: float = 0.0,
    ):
        self.frame = frame.with_objects([])
        self.sees_everything = sees_everything
        self.object_margin = checked_margin(object_margin, "object_margin")
        settings = settings or PartitionSettings()
        self.settings = settings
        # what objects occupy or hide is always measured on the semantic partition
        self._semantic = replace(settings, strategy="semantic")
        # fixtures (a shelf's boards and walls) are known a priori, as a map: they are in the
        # partition, cast shadows and bound motions even where no camera sees them
        self.known: dict[str, ObjectSpec] = {
            o.name: o for o in frame.objects if o.role == "fixture" and not o.movable
        }
        self.sought = sought_objects(frame.goal)
        self.held: str | None = None
        self.held_grasp: Any = None
        self.partition: Partition | None = None
        self.belief: Belief | None = None
        self.revealed: set[str] = set()
        self.bad_places: list[tuple[str, Any]] = []
        #: boxes the hand camera saw (every look's visible part): no shadow covers them
        self.looked: list[AABB] = []
        self._partition_key: Any = None

    # -- detections ----------------------------------------------------------------
    def update(self, detections: list[ObjectSpec]) -> None:
        """Take in what perception reports now (visible objects only)."""
        for spec in detections:
            if self.known.get(spec.name, spec).role == "fixture":
                continue  # the map's pose of a fixture stands
            if spec.name not in self.known and self.partition is not None:
                self.revealed.add(spec.name)
            self.known[spec.name] = spec
        for name in list(self.sought):
            if name in self.known:
                del self.sought[name]

    def take_revealed(self) -> set[str]:
        """Objects first seen since the last call (then forgotten as news)."""
        out, self.revealed = self.revealed, set()
        return out

    def detections_scene(self, include_held: bool = False, *, widen: bool = True) -> SceneSpec:
        """The partition's input: the known objects at their current poses.

        Each detected object's footprint is grown by ``object_margin``
        (fixtures, the map's, are not; nor anything with ``widen=False``).

        Resting objects that poke out of the workspace by settling noise
        (a fraction of a millimetre into the table) are nudged inside; the
        held object is left out unless asked for, and only when inside.
        """
        objs = []
        for name, o in sorted(self.known.items()):
            if name == self.held and not include_held:
                continue
            inside = self._nudged_inside(o)
            if inside is not None:
                if widen and self.object_margin and inside.role != "fixture":
                    # grown past the workspace's side, it is nudged in (by up to the margin's
                    # reach beyond a turned box's corner more than the settling nudge)
                    reach = WORKSPACE_NUDGE + math.sqrt(2.0) * self.object_margin
                    inside = (
                        self._nudged_inside(inside.widened(self.object_margin), reach) or inside
                    )
                objs.append(inside)
        return self.frame.with_objects(objs)

    def _nudged_inside(self, obj: ObjectSpec, limit: float = WORKSPACE_NUDGE) -> ObjectSpec | None:
        """``obj`` moved inside the workspace when it pokes out by <= ``limit`` [m] (default
        1 cm), else None if outside."""
        lo, hi = obj.aabb()
        ws_lo, ws_hi = np.asarray(self.frame.workspace.lo), np.asarray(self.frame.workspace.hi)
        shift = np.maximum(0.0, ws_lo - lo) - np.maximum(0.0, hi - ws_hi)
        if np.all(shift == 0.0):
            return obj
        if np.max(np.abs(shift)) > limit:
            return None
        return obj.moved(tuple(np.asarray(obj.pos) + shift + np.sign(shift) * 1e-7))

    def _pose_key(self) -> tuple:
        poses = tuple(
            (n, tuple(round(v, 3) for v in o.pos), round(o.yaw, 2))
            for n, o in sorted(self.known.items())
            if n != self.held
        )
        return poses, len(self.looked)  # a look shrinks the shadows: re-partition

    # -- partition and belief --------------------------------------------------------
    def invalidate(self) -> None:
        """Forget the partition's freshness: the next :meth:`refresh` re-partitions."""
        self._partition_key = None

    def _settings_for(self, settings: PartitionSettings, include_held: bool) -> PartitionSettings:
        """``settings`` with the automatic leaf taken from the detected boxes, not the grown
        ones: the margin covers what the boxes may leave out, it does not coarsen the cells
        (the leaf is the largest footprint + 1 cm, :func:`boxels.settings.auto_leaf`)."""
        if not self.object_margin or settings.leaf is not None:
            return settings
        return replace(settings, leaf=auto_leaf(self.detections_scene(include_held, widen=False)))

    def _partition(self, scene: SceneSpec, settings: PartitionSettings) -> Partition:
        # nothing is hidden from a perception that sees everything: no shadows
        return build_partition(
            scene, settings=settings, hidden=[] if self.sees_everything else None
        )

    def _looked_partition(self, scene: SceneSpec, settings: PartitionSettings) -> Partition:
        """The partition whose shadows are what every view so far left unseen.

        The fixed cameras' shadows minus every box a look of the hand camera
        saw (at the time of that look, with the objects where they were then):
        the intersection of the unseen sets of all the views taken.
        """
        partition = self._partition(scene, settings)
        if not self.looked:
            return partition
        hidden = [
            (piece, frozenset(b.occluders))
            for b in partition.shadows
            for piece in subtract_all(b.box, self.looked)
        ]
        return build_partition(scene, settings=settings, hidden=hidden)

    def refresh(self) -> str | None:
        """Re-partition if stale, then rebuild the belief from what is known now.

        Returns:
            ``"initial"`` or ``"stale"`` when a partition was built, else None.
        """
        observed = [] if self.partition is None else list(self.belief.observed_boxes)
        why = None
        if self._pose_key() != self._partition_key:
            why = "initial" if self.partition is None else "stale"
            settings = self._settings_for(self.settings, include_held=False)
            partition = self._looked_partition(self.detections_scene(), settings)
            self.partition = partition
            self._partition_key = self._pose_key()
            # Free space is seen by the camera and holds no detection: known empty.
            observed.extend((b.lo, b.hi) for b in self._visible_free_cells(partition))
        belief = Belief.from_partition(
            self.partition,
            [o for _, o in sorted(self.known.items())],
            hidden=dict(self.sought),
            held=self.held,
            on=self.stacking(),
        )
        belief.observed_boxes = observed
        belief.held_grasp = self.held_grasp if self.held is not None else None
        belief.rebind(self.partition)
        self.belief = belief
        self._exclude_bad_places()
        return why

    def _exclude_bad_places(self) -> None:
        """Keep cells where placing an object failed out of its ``boxel_fits``."""
        if not self.bad_places:
            return
        belief = self.belief
        excluded = set()
        for name in belief.objects:
            for b in belief.partition.boxels:
                if any(n == name and _overlap(b, box) for n, box in self.bad_places):
                    excluded.add((name, b.id))
        belief.excluded_fits = frozenset(excluded)

    def _visible_free_cells(self, partition: Partition) -> list:
        """Free cells of ``partition`` that no object hides now, the held one included."""
        if self.held is None or self.held not in self.known:
            return list(partition.free_cells)
        hidden = self.hidden_now()
        visible = []
        for cell in partition.free_cells:
            visible.extend(self.visible_part(cell.box, hidden))
        return visible

    def stacking(self) -> dict[str, str]:
        """Top -> support for the known objects resting on another one (measured poses)."""
        on: dict[str, str] = {}
        for a, oa in self.known.items():
            if a == self.held:
                continue
            alo, ahi = oa.aabb()
            for b, ob in self.known.items():
                if b in (a, self.held):
                    continue
                blo, bhi = ob.aabb()
                over = blo[0] <= oa.pos[0] <= bhi[0] and blo[1] <= oa.pos[1] <= bhi[1]
                if over and abs(alo[2] - bhi[2]) <= STACK_GAP_TOL:
                    on[a] = b
        return on

    def search_exhausted(self) -> bool:
        """Every shadow observed, a sought object still unseen, and the hand free."""
        return bool(self.belief.hidden) and not self.belief.unknown_shadows and self.held is None

    # -- observed geometry -------------------------------------------------------------
    def hidden_now(self) -> list[AABB]:
        """Boxes that detected objects occupy or hide now, the held one included."""
        scene = self.detections_scene(include_held=True)
        fresh = self._partition(scene, self._settings_for(self._semantic, include_held=True))
        return [b.box for b in fresh.boxels if b.kind.value != "free_space"]

    def visible_part(self, region: AABB, hidden: list[AABB] | None = None) -> list[AABB]:
        """Boxes of ``region`` that no detected object occupies or hides now."""
        return subtract_all(region, self.hidden_now() if hidden is None else hidden)

    def visible_from(self, region: AABB, camera: Any) -> list[AABB]:
        """Boxes of ``region`` that ``camera`` sees now: in its frustum, hidden by no detected object."""
        scene = replace(self.detections_scene(include_held=True), cameras=(camera,))
        fresh = self._partition(scene, self._settings_for(self._semantic, include_held=True))
        return subtract_all(region, [b.box for b in fresh.boxels if b.kind.value != "free_space"])

    def observe(self, boxes: list[AABB]) -> None:
        """Remember ``boxes`` as observed (they survive re-partitioning)."""
        self.belief.observed_boxes.extend((b.lo, b.hi) for b in boxes)
