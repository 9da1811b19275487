"""The simulated world the sense-plan-act loop acts in.

:class:`SimWorld` wraps one physics backend (MuJoCo or PyBullet) and offers
what ``planning.agent.world.World`` declares, structurally (``sim`` never
imports ``planning``): oracle perception through the backend's ray casts
(:mod:`sim.perception.oracle`), the execution primitives
(:mod:`sim.execution`) and the physics goal checks (:mod:`sim.checks`).
``experiments`` builds one per episode and hands it to the agent. A second
perception (depth images) or another robot plugs in as another such class.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from boxels.hand_camera import HAND_CAMERA
from boxels.scene import CameraSpec, ObjectSpec
from sim import checks
from sim.engines.base import PhysicsBackend
from sim.errors import SimError
from sim.execution import (
    ExecutionResult,
    PickMotion,
    PlaceMotion,
    execute_move,
    execute_pick,
    execute_place,
    execute_stack,
)
from sim.perception.oracle import detect, quat_to_matrix, sense_region

__all__ = ["RegionReport", "GoalReport", "OraclePerception", "SimWorld"]


@dataclass(frozen=True)
class RegionReport:
    """What sensing one region showed (see ``planning.agent.world.RegionObservation``).

    Attributes:
        status: ``found``, ``empty``, ``revealed``, ``occupied`` or ``blocked``.
        revealed: names of objects newly seen in the region.
        blocked_by: objects outside the region hiding part of it.
        visible_fraction: share of the region some camera sees, in [0, 1].
    """

    status: str
    revealed: tuple[str, ...] = ()
    blocked_by: tuple[str, ...] = ()
    visible_fraction: float = 1.0


@dataclass(frozen=True)
class GoalReport:
    """Whether the goal holds physically, and why (the check's numbers included)."""

    ok: bool
    reason: str


class OraclePerception:
    """Detection and region sensing by the backend's ray casts (:mod:`sim.perception.oracle`).

    Args:
        backend: the physics world.
        cameras: the cameras perception looks through (the scene's).
    """

    def __init__(self, backend: PhysicsBackend, cameras: Sequence[CameraSpec]):
        self.backend = backend
        self.cameras = tuple(cameras)

    def detect(self, cameras: Sequence[CameraSpec] | None = None) -> list[ObjectSpec]:
        """Objects some camera (default: the perception's) sees now, at their measured poses."""
        cams = self.cameras if cameras is None else tuple(cameras)
        return [d.to_object_spec() for d in detect(self.backend, cams)] if cams else []

    def sense_region(
        self,
        lo: Sequence[float],
        hi: Sequence[float],
        sought: str | None,
        known: set[str],
        cameras: Sequence[CameraSpec] | None = None,
    ) -> RegionReport:
        """Look into ``[lo, hi]`` [m] for ``sought`` (see :func:`sim.perception.oracle.sense_region`).

        ``cameras``: the cameras that look (default: the perception's).
        """
        cams = self.cameras if cameras is None else tuple(cameras)
        obs = sense_region(self.backend, lo, hi, sought, known=known, cameras=cams)
        return RegionReport(
            status=obs.status,
            revealed=tuple(d.name for d in obs.revealed),
            blocked_by=tuple(obs.blocked_by),
            visible_fraction=float(obs.visible_fraction),
        )


class SimWorld:
    """A physics backend seen through a perception and driven by the execution primitives.

    Args:
        backend: the physics world.
        cameras: the fixed cameras perception looks through (the scene's; may
            be empty when the hand camera is the only one).
        perception: what detects objects and senses regions (anything with
            ``detect()`` and ``sense_region(lo, hi, sought, known)``); default
            :class:`OraclePerception` over ``backend`` and ``cameras``.
        hand_camera: the wrist camera (:data:`boxels.hand_camera.HAND_CAMERA`):
            :meth:`look_region` and :meth:`hand_detect` look through it where
            the hand is; oracle perception only.
    """

    def __init__(
        self,
        backend: PhysicsBackend,
        cameras: Sequence[CameraSpec],
        perception: Any = None,
        hand_camera: bool = False,
    ):
        self.backend = backend
        self.cameras = tuple(cameras)
        self.perception = perception or OraclePerception(backend, self.cameras)
        self.hand_camera = hand_camera
        if hand_camera and not isinstance(self.perception, OraclePerception):
            raise SimError(
                f"the hand camera works with oracle perception only, got "
                f"{type(self.perception).__name__}"
            )

    @property
    def sees_everything(self) -> bool:
        """True when the perception sees all of the world (the clairvoyant baseline)."""
        return getattr(self.perception, "sees_everything", False) is True

    @property
    def pose_margin(self) -> float:
        """How far [m] an object may reach beyond its detected box (the perception's; 0 if none)."""
        return getattr(self.perception, "pose_margin", 0.0)

    # -- perception --------------------------------------------------------------
    def hand_camera_now(self) -> CameraSpec:
        """The wrist camera where the hand is now (from the gripper site's pose)."""
        pos, quat = self.backend.gripper_pose()
        return HAND_CAMERA.camera_at_site(pos, quat_to_matrix(quat))

    def detect(self) -> list[ObjectSpec]:
        """Objects some fixed camera sees now, at their measured poses."""
        return self.perception.detect()

    def hand_detect(self) -> list[ObjectSpec]:
        """Objects the hand camera sees now, at their measured poses."""
        if not self.hand_camera:
            raise SimError("hand_detect needs the hand camera (SimWorld(hand_camera=True))")
        return self.perception.detect([self.hand_camera_now()])

    def look_region(
        self, lo: Sequence[float], hi: Sequence[float], sought: str | None, known: set[str]
    ) -> RegionReport:
        """Look into ``[lo, hi]`` [m] for ``sought`` through the hand camera where it is now."""
        if not self.hand_camera:
            raise SimError("look_region needs the hand camera (SimWorld(hand_camera=True))")
        return self.perception.sense_region(lo, hi, sought, known, [self.hand_camera_now()])

    def sense_region(
        self, lo: Sequence[float], hi: Sequence[float], sought: str | None, known: set[str]
    ) -> RegionReport:
        """Look into ``[lo, hi]`` [m] for ``sought``; ``known`` names the objects known."""
        return self.perception.sense_region(lo, hi, sought, known)

    # -- the arm -----------------------------------------------------------------
    def arm_q(self) -> np.ndarray:
        return self.backend.arm_q()

    def held_object(self) -> str | None:
        return self.backend.held_object()

    def move(self, path: np.ndarray) -> ExecutionResult:
        return execute_move(self.backend, path)

    def pick(
        self, obj: str, approach: np.ndarray, descend: np.ndarray, lift: np.ndarray | None = None
    ) -> ExecutionResult:
        return execute_pick(self.backend, obj, PickMotion(approach, descend, lift))

    def place(
        self, approach: np.ndarray, descend: np.ndarray, retreat: np.ndarray | None = None
    ) -> ExecutionResult:
        return execute_place(self.backend, PlaceMotion(approach, descend, retreat))

    def stack(
        self,
        support: str,
        approach: np.ndarray,
        descend: np.ndarray,
        retreat: np.ndarray | None = None,
    ) -> ExecutionResult:
        return execute_stack(self.backend, support, PlaceMotion(approach, descend, retreat))

    # -- goal check --------------------------------------------------------------
    def goal_holds(self, goal: dict[str, Any]) -> GoalReport:
        verdict = checks.goal_satisfied(self.backend, goal)
        return GoalReport(bool(verdict.ok), f"{verdict.reason} {verdict.details}")

    def final_state(self) -> dict[str, Any]:
        return checks.final_state(self.backend)
