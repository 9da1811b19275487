"""The planning scene the streams work in, and the values they produce.

:class:`PlanningScene` holds the belief's objects as specs, the IK solver and
the belief's collision world (never the simulator's truth); :class:`PlanState`
is where a plan has put the objects at one step; :class:`ConfigValue` and
:class:`TrajectoryValue` are the continuous values the streams bind.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from boxels.scene import ObjectSpec
from planning.belief import Belief
from planning.motion.collision import Attachment, CollisionWorld
from planning.motion.grasps import Grasp, sample_grasps
from planning.motion.ik import ArmIK, IKConfig
from planning.motion.kinematics import KinSolution
from planning.motion.paths import MotionConfig

__all__ = ["PARK_POS", "ConfigValue", "TrajectoryValue", "PlanState", "PlanningScene"]

PARK_POS = (0.0, 0.0, -5.0)  # [m] where a hidden object's collision box waits, out of reach


@dataclass(frozen=True)
class ConfigValue:
    """A named arm configuration and what it is for.

    Attributes:
        kind: ``initial``, ``pick``, ``place`` or ``stack``.
        object: the object grasped / carried (None for ``initial``).
        boxel: the boxel (pick/place) or support object (stack) it serves.
        q: arm configuration (7,) [rad], None while optimistic.
        solution: the IK stream's record (grasp, object pose, exclusions), if any.
    """

    kind: str
    object: str | None = None
    boxel: str | None = None
    q: np.ndarray | None = field(default=None, compare=False)
    solution: KinSolution | None = field(default=None, compare=False)


@dataclass(frozen=True)
class TrajectoryValue:
    """A collision-free arm path (N, 7) [rad] between two configurations."""

    path: np.ndarray | None = field(default=None, compare=False)
    direct: bool = False


@dataclass(frozen=True)
class PlanState:
    """Where the plan has put things at one step.

    Attributes:
        poses: object -> (centre [m] (3,), yaw [rad]) of every object not held.
        held: the held object and its grasp, or None.
        on: top -> support.
    """

    poses: tuple[tuple[str, tuple[float, float, float], float], ...]
    held: tuple[str, Grasp] | None = None
    on: tuple[tuple[str, str], ...] = ()

    def pose(self, name: str) -> tuple[tuple[float, float, float], float] | None:
        for n, p, y in self.poses:
            if n == name:
                return p, y
        return None

    def key(self) -> tuple:
        held = None if self.held is None else (self.held[0], self.held[1])
        return (
            tuple((n, tuple(round(v, 5) for v in p), round(y, 5)) for n, p, y in self.poses),
            held,
        )

    def moved(self, name: str, pos, yaw: float) -> PlanState:
        rest = [(n, p, y) for n, p, y in self.poses if n != name]
        rest.append((name, tuple(float(v) for v in pos), float(yaw)))
        return replace(self, poses=tuple(sorted(rest)))

    def lifted(self, name: str, grasp: Grasp) -> PlanState:
        return replace(
            self,
            poses=tuple((n, p, y) for n, p, y in self.poses if n != name),
            held=(name, grasp),
            on=tuple((a, b) for a, b in self.on if a != name),
        )

    def released(self, pos, yaw: float, support: str | None = None) -> PlanState:
        name = self.held[0]
        state = replace(self, held=None).moved(name, pos, yaw)
        if support is not None:
            state = replace(state, on=tuple(sorted((*state.on, (name, support)))))
        return state


# --- the planning scene the samplers work in --------------------------------------------


class PlanningScene:
    """The belief's objects as specs, the IK solver and the collision world.

    Built once per planner call from the belief (never the simulator's truth).
    A hidden object is assumed at a shadow's floor centre when a plan senses
    it there; its collision box is parked out of reach until then.

    Args:
        belief: the robot's belief.
        ik_config: IK settings.
        motion_config: motion-planning settings (attempt k multiplies the
            time budget by 2**k and changes the seed).
        ik: an IK solver to reuse (stateless), or None for a new one.
        world: a collision world to reuse when it holds the same boxes (names,
            sizes, table height); it is reset to the belief's poses. Otherwise
            a new one is built.
    """

    def __init__(
        self,
        belief: Belief,
        ik_config: IKConfig | None = None,
        motion_config: MotionConfig | None = None,
        ik: ArmIK | None = None,
        world: CollisionWorld | None = None,
    ):
        self.belief = belief
        self.specs: dict[str, ObjectSpec] = {}
        for name, ob in belief.objects.items():
            pos = ob.pos if ob.pos is not None else PARK_POS
            self.specs[name] = ObjectSpec(
                name,
                ob.size,
                pos,
                ob.yaw,
                movable=ob.movable,
                role="tray" if ob.is_tray else "cube",
                shape=ob.shape,
                radius=ob.radius,
                mesh=ob.mesh,
            )
        self.ik = ik or ArmIK(config=ik_config)
        table = belief.partition.table_height
        if world is not None and _same_boxes(world, self.specs, table):
            # compiling a MuJoCo model costs ~5 ms; the objects of a replan are
            # mostly the same boxes elsewhere, which set_object_pose handles
            world.attach(None)
            world.exclude(())
            for spec in self.specs.values():
                world.set_object_pose(spec.name, spec.pos, spec.yaw)
            self.world = world
        else:
            self.world = CollisionWorld(list(self.specs.values()), table_height=table)
        self.motion_config = motion_config or MotionConfig()
        self.pickable = self._pickable_boxels()

    def _pickable_boxels(self) -> dict[str, set[str]]:
        """Object -> boxels it can be picked from now or after a sense (table-level shadows)."""
        out: dict[str, set[str]] = {}
        # A hidden cube rests on the table, so it meets a shadow whose floor is the table.
        surface = self.belief.surface_ids()
        unknown = {s for s in self.belief.candidate_shadows if s in surface}
        for name, ob in self.belief.objects.items():
            where = self.belief.location(name)
            boxels = {where} if where is not None else set()
            if not ob.pose_known:
                boxels |= unknown
            out[name] = boxels
        return out

    def assumed_spec(self, name: str, boxel: str | None = None) -> ObjectSpec:
        """The object's spec, placed at a shadow's floor centre if it is hidden there."""
        spec = self.specs[name]
        if self.belief.objects[name].pose_known or boxel is None:
            return spec
        r = self.belief.boxels[boxel]
        pos = (0.5 * (r.lo[0] + r.hi[0]), 0.5 * (r.lo[1] + r.hi[1]), r.lo[2] + spec.size[2] / 2.0)
        return spec.moved(pos)

    def initial_state(self) -> PlanState:
        poses = []
        for name, ob in self.belief.objects.items():
            if ob.pos is not None and name != self.belief.held:
                poses.append((name, tuple(ob.pos), ob.yaw))
        held = None
        if self.belief.held is not None:  # planning from a held object (a replan mid-carry)
            name = self.belief.held
            grasp = getattr(self.belief, "held_grasp", None) or next(
                sample_grasps(self.specs[name]), None
            )
            held = None if grasp is None else (name, grasp)
        return PlanState(tuple(sorted(poses)), held, tuple(sorted(self.belief.on.items())))

    def apply_state(self, state: PlanState) -> Attachment | None:
        """Move the collision world's boxes to ``state``; return the held object's attachment."""
        present = {n for n, _, _ in state.poses}
        for n, p, y in state.poses:
            self.world.set_object_pose(n, p, y)
        for n in self.specs:
            if n not in present and (state.held is None or state.held[0] != n):
                self.world.set_object_pose(n, PARK_POS, 0.0)
        if state.held is None:
            return None
        name, grasp = state.held
        return Attachment.from_grasp(self.specs[name], grasp)

    def spec_in(self, name: str, state: PlanState) -> ObjectSpec:
        pose = state.pose(name)
        spec = self.specs[name]
        return spec if pose is None else spec.moved(pose[0], pose[1])


def _same_boxes(world: CollisionWorld, specs: dict[str, ObjectSpec], table_height: float) -> bool:
    """Whether ``world`` holds exactly boxes of these names and sizes over this table."""
    if world.table_height != float(table_height):
        return False
    boxes = world.objects
    return boxes.keys() == specs.keys() and all(
        tuple(boxes[n].size) == tuple(spec.size) for n, spec in specs.items()
    )
