"""What the sense-plan-act loop needs from a world, as ``typing.Protocol``\\ s.

The loop (:mod:`planning.agent.loop`) never imports a simulator. A world is
anything that satisfies :class:`World` structurally: the simulated one
(``sim.world.SimWorld`` over MuJoCo or PyBullet), a real robot with its
cameras, or a ten-line fake in a test. It offers three things:

- a :class:`Perception`: the objects some camera sees now, and what looking
  into a box of space shows (:class:`RegionObservation`);
- an :class:`Executor`: the arm's measured configuration, what the gripper
  holds, and the four primitives a plan is made of (move, pick, place,
  stack), each answering with an :class:`ActionOutcome`;
- a :class:`GoalCheck`: whether the goal holds physically, and a snapshot of
  the final state for the record.

Joint values are radians, positions metres, in the world frame of the scene
(robot base at the origin). Waypoint arrays have shape (N, 7).
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import StrEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np

from boxels.scene import ObjectSpec

__all__ = [
    "SenseStatus",
    "RegionObservation",
    "HandLook",
    "ActionOutcome",
    "GoalVerdict",
    "Perception",
    "Executor",
    "GoalCheck",
    "World",
    "sees_everything",
    "pose_margin",
    "checked_margin",
    "MAX_POSE_MARGIN",
]

#: Largest margin [m] a world may declare (:func:`pose_margin`): beyond it its boxes are not boxes.
MAX_POSE_MARGIN = 0.05


class SenseStatus(StrEnum):
    """What looking into a region showed.

    ``found``: the sought object is there. ``revealed``: objects not known
    before are there. ``empty``: every sightline into it arrived, nothing is
    there. ``occupied``: the view is clear and only known objects other than
    the sought one are there. ``blocked``: objects outside the region hide part
    of it, so nothing can be concluded about that part.
    """

    FOUND = "found"
    EMPTY = "empty"
    REVEALED = "revealed"
    BLOCKED = "blocked"
    OCCUPIED = "occupied"


class RegionObservation(Protocol):
    """The answer of :meth:`Perception.sense_region`.

    Attributes:
        status: one of :class:`SenseStatus` (a plain string compares equal).
        revealed: names of objects seen in the region that were not known.
        blocked_by: names of objects outside the region that hide part of it.
        visible_fraction: share of the region some camera sees, in [0, 1].
    """

    @property
    def status(self) -> str: ...

    @property
    def revealed(self) -> Sequence[str]: ...

    @property
    def blocked_by(self) -> Sequence[str]: ...

    @property
    def visible_fraction(self) -> float: ...


class ActionOutcome(Protocol):
    """What executing one primitive did physically.

    Attributes:
        success: the physical outcome the primitive promised holds.
        reason: ``ok`` or why not, in a word (``missed_grasp``, ``tracking``...).
        collisions: unintended contacts seen, as sorted name pairs.
        disturbed: names of other objects that moved noticeably.
    """

    @property
    def success(self) -> bool: ...

    @property
    def reason(self) -> str: ...

    @property
    def collisions(self) -> Sequence[tuple[str, str]]: ...

    @property
    def disturbed(self) -> Sequence[str]: ...


class GoalVerdict(Protocol):
    """The answer of :meth:`GoalCheck.goal_holds`: ``ok`` and the reason in words."""

    @property
    def ok(self) -> bool: ...

    @property
    def reason(self) -> str: ...


@runtime_checkable
class Perception(Protocol):
    """Detection and region sensing; never reports what no camera saw."""

    def detect(self) -> list[ObjectSpec]:
        """The objects some camera sees now, at their measured poses."""
        ...

    def sense_region(
        self,
        lo: Sequence[float],
        hi: Sequence[float],
        sought: str | None,
        known: set[str],
    ) -> RegionObservation:
        """Look into the box ``[lo, hi]`` [m] for ``sought``; ``known`` names the objects known."""
        ...


@runtime_checkable
class HandLook(Protocol):
    """A wrist camera: what looking into a box from where the arm is now shows.

    Needed only when the agent plans looks (``AgentConfig.hand_camera``).
    """

    def look_region(
        self,
        lo: Sequence[float],
        hi: Sequence[float],
        sought: str | None,
        known: set[str],
    ) -> RegionObservation:
        """As :meth:`Perception.sense_region`, through the hand camera at the arm's pose."""
        ...

    def hand_detect(self) -> list[ObjectSpec]:
        """The objects the hand camera sees now, at their measured poses."""
        ...


@runtime_checkable
class Executor(Protocol):
    """The arm: proprioception and the four plan primitives."""

    def arm_q(self) -> np.ndarray:
        """The arm's measured joint configuration (7,) [rad]."""
        ...

    def held_object(self) -> str | None:
        """The object the gripper holds now, or None."""
        ...

    def move(self, path: np.ndarray) -> ActionOutcome:
        """Follow joint waypoints (N, 7) [rad] from about the current configuration."""
        ...

    def pick(
        self, obj: str, approach: np.ndarray, descend: np.ndarray, lift: np.ndarray | None = None
    ) -> ActionOutcome:
        """Open, follow ``approach``, descend to ``obj``, close, lift (``lift``, or
        ``descend`` reversed when None; the loop passes it only for side grasps)."""
        ...

    def place(
        self, approach: np.ndarray, descend: np.ndarray, retreat: np.ndarray | None = None
    ) -> ActionOutcome:
        """Carry the held object along ``approach``, descend, release on the table, retreat
        (``retreat``, or ``descend`` reversed when None)."""
        ...

    def stack(
        self,
        support: str,
        approach: np.ndarray,
        descend: np.ndarray,
        retreat: np.ndarray | None = None,
    ) -> ActionOutcome:
        """As :meth:`place`, releasing the held object on top of ``support``."""
        ...


@runtime_checkable
class GoalCheck(Protocol):
    """The physical truth at the end of an episode."""

    def goal_holds(self, goal: dict[str, Any]) -> GoalVerdict:
        """Whether ``goal`` (the scene's goal dict) holds physically now."""
        ...

    def final_state(self) -> dict[str, Any]:
        """A JSON-serialisable snapshot of the world for the episode record."""
        ...


@runtime_checkable
class World(Perception, Executor, GoalCheck, Protocol):
    """Everything the sense-plan-act loop asks of a world."""


def sees_everything(world: object) -> bool:
    """Whether ``world`` declares ``sees_everything = True``: its perception hides nothing.

    Only a clairvoyant baseline (the true scene, hidden objects included)
    declares it; the agent then partitions without shadows. A world that
    does not declare it is treated as seeing only what its cameras see.
    """
    return getattr(world, "sees_everything", False) is True


def pose_margin(world: object) -> float:
    """How far [m] an object may reach beyond the box ``world.detect()`` reports for it.

    A world whose perception fits boxes to images (depth perception)
    declares ``pose_margin``: the agent grows every detected footprint by it
    in the partition (:class:`planning.agent.model.WorldModel`'s
    ``object_margin``), so no part of an object, nor the space it hides, is
    taken for free space. A world that does not declare it reports true
    boxes (0).

    Raises:
        ValueError: a declared margin that is not a length in [0, 0.05] m.
    """
    return checked_margin(getattr(world, "pose_margin", 0.0), f"{type(world).__name__}.pose_margin")


def checked_margin(value: object, what: str) -> float:
    """``value`` as a margin [m] in [0, :data:`MAX_POSE_MARGIN`], else ValueError naming ``what``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not 0 <= value <= MAX_POSE_MARGIN
    ):
        raise ValueError(f"{what} must be a length in [0, {MAX_POSE_MARGIN}] m, got {value!r}")
    return float(value)
