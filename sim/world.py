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

from boxels.scene import CameraSpec, ObjectSpec
from sim import checks
from sim.engines.base import PhysicsBackend
from sim.execution import (
    ExecutionResult,
    PickMotion,
    PlaceMotion,
    execute_move,
    execute_pick,
    execute_place,
    execute_stack,
)
from sim.perception.oracle import detect, sense_region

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

    def detect(self) -> list[ObjectSpec]:
        """Objects some camera sees now, at their measured poses."""
        return [d.to_object_spec() for d in detect(self.backend, self.cameras)]

    def sense_region(
        self, lo: Sequence[float], hi: Sequence[float], sought: str | None, known: set[str]
    ) -> RegionReport:
        """Look into ``[lo, hi]`` [m] for ``sought`` (see :func:`sim.perception.oracle.sense_region`)."""
        obs = sense_region(self.backend, lo, hi, sought, known=known, cameras=self.cameras)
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
        cameras: the cameras perception looks through (the scene's).
        perception: what detects objects and senses regions (anything with
            ``detect()`` and ``sense_region(lo, hi, sought, known)``); default
            :class:`OraclePerception` over ``backend`` and ``cameras``.
    """

    def __init__(
        self,
        backend: PhysicsBackend,
        cameras: Sequence[CameraSpec],
        perception: Any = None,
    ):
        self.backend = backend
        self.cameras = tuple(cameras)
        self.perception = perception or OraclePerception(backend, self.cameras)

    @property
    def sees_everything(self) -> bool:
        """True when the perception sees all of the world (the clairvoyant baseline)."""
        return getattr(self.perception, "sees_everything", False) is True

    # -- perception --------------------------------------------------------------
    def detect(self) -> list[ObjectSpec]:
        """Objects some camera sees now, at their measured poses."""
        return self.perception.detect()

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

    def pick(self, obj: str, approach: np.ndarray, descend: np.ndarray) -> ExecutionResult:
        return execute_pick(self.backend, obj, PickMotion(approach, descend))

    def place(self, approach: np.ndarray, descend: np.ndarray) -> ExecutionResult:
        return execute_place(self.backend, PlaceMotion(approach, descend))

    def stack(self, support: str, approach: np.ndarray, descend: np.ndarray) -> ExecutionResult:
        return execute_stack(self.backend, support, PlaceMotion(approach, descend))

    # -- goal check --------------------------------------------------------------
    def goal_holds(self, goal: dict[str, Any]) -> GoalReport:
        verdict = checks.goal_satisfied(self.backend, goal)
        return GoalReport(bool(verdict.ok), f"{verdict.reason} {verdict.details}")

    def final_state(self) -> dict[str, Any]:
        return checks.final_state(self.backend)
