"""The engine-neutral physics backend interface.

Everything that executes a plan or observes the world talks to a
:class:`PhysicsBackend`; MuJoCo (``sim.engines.mujoco``) and PyBullet
(``sim.engines.pybullet``) implement it. The planner never touches a backend:
it plans on its own MuJoCo model built from the belief, so the same plan runs
on either engine.

Conventions: metres, radians, seconds; quaternions are (w, x, y, z); the arm
has 7 joints ``joint1..joint7``; the gripper opening is the distance between
the fingers (0 to 0.08 m).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from boxels.scene import SceneSpec
from sim.errors import BackendUnavailable, SimError  # noqa: F401  (raised by engines)

__all__ = [
    "TrackingReport",
    "CameraImages",
    "RayHit",
    "PhysicsBackend",
]


@dataclass(frozen=True)
class TrackingReport:
    """What happened while following a joint trajectory.

    Attributes:
        max_error: largest joint-space tracking error seen [rad].
        final_error: joint-space error at the end [rad].
        contacts: sorted unique (body_a, body_b) name pairs that touched,
            excluding intended gripper-to-held-object and resting contacts.
        duration: simulated time spent [s].
    """

    max_error: float
    final_error: float
    contacts: tuple[tuple[str, str], ...] = ()
    duration: float = 0.0


@dataclass(frozen=True)
class CameraImages:
    """One camera frame. rgb (H, W, 3) uint8; depth (H, W) [m]; segmentation
    (H, W) int32 of object indices (-1 = none) with ``labels`` naming them."""

    rgb: np.ndarray | None
    depth: np.ndarray
    segmentation: np.ndarray | None = None
    labels: dict[int, str] = field(default_factory=dict)


@dataclass(frozen=True)
class RayHit:
    """First hit of a ray segment: the body name (None = nothing) and the
    fraction of the segment travelled before the hit (1.0 when nothing)."""

    body: str | None
    fraction: float


class PhysicsBackend(ABC):
    """A physics world built from a :class:`~boxels.scene.SceneSpec`.

    Implementations keep the scene they were built from in ``self.scene``
    (the concrete helpers below and ``sim.perception.oracle`` read object sizes and
    cameras from it).
    """

    name: str = "abstract"
    scene: SceneSpec

    @abstractmethod
    def __init__(self, scene: SceneSpec, **options) -> None: ...

    # -- robot state ---------------------------------------------------------
    @abstractmethod
    def arm_q(self) -> np.ndarray:
        """Current arm configuration, shape (7,) [rad]."""

    @abstractmethod
    def set_arm_q(self, q: np.ndarray) -> None:
        """Teleport the arm (and its actuator targets) to ``q`` (7,) [rad]."""

    @abstractmethod
    def gripper_opening(self) -> float:
        """Distance between the fingers [m]."""

    @abstractmethod
    def gripper_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Grasp-point position (3,) [m] and orientation quaternion (4,) wxyz."""

    # -- motion --------------------------------------------------------------
    @abstractmethod
    def follow_trajectory(
        self, waypoints: np.ndarray, *, max_joint_speed: float = 1.0
    ) -> TrackingReport:
        """Drive the arm through ``waypoints`` (N, 7) with its actuators, stepping physics."""

    @abstractmethod
    def open_gripper(self) -> float:
        """Open the fingers fully; returns the final opening [m]."""

    @abstractmethod
    def close_gripper(self) -> float:
        """Close the fingers until they stop; returns the final opening [m]."""

    @abstractmethod
    def attach(self, obj: str) -> None:
        """Rigidly attach ``obj`` to the hand at its current relative pose (weld)."""

    @abstractmethod
    def detach(self) -> str | None:
        """Release the held object (if any); returns its name."""

    @abstractmethod
    def held_object(self) -> str | None:
        """Name of the attached object, or None."""

    @abstractmethod
    def settle(self, seconds: float = 0.5) -> None:
        """Step physics with the arm holding position so objects come to rest."""

    # -- world state ---------------------------------------------------------
    @abstractmethod
    def object_names(self) -> list[str]:
        """Names of the scene's objects (cubes, tray), in scene order."""

    @abstractmethod
    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) [m] and quaternion (4,) wxyz of an object's centre."""

    @abstractmethod
    def ray_cast(self, origins: np.ndarray, ends: np.ndarray) -> list[RayHit]:
        """First hit along each segment origins[i] -> ends[i] (arrays (N, 3)).

        Only objects and the table count as hits; the robot does not block
        views unless ``include_robot`` semantics are added by a backend.
        """

    @abstractmethod
    def render(self, camera: str, *, rgb: bool = True, segmentation: bool = True) -> CameraImages:
        """Images from a named camera of the scene."""

    # -- concrete helpers (optional overrides) ----------------------------------------
    def object_size(self, name: str) -> np.ndarray:
        """Full box extents (3,) [m] of a scene object (from ``self.scene``)."""
        try:
            return np.asarray(self.scene.object(name).size, float)
        except KeyError as exc:
            raise SimError(f"no object named {name!r}; objects: {self.scene.object_names}") from exc

    def object_movable(self, name: str) -> bool:
        """False for fixed objects (the tray)."""
        try:
            return bool(self.scene.object(name).movable)
        except KeyError as exc:
            raise SimError(f"no object named {name!r}; objects: {self.scene.object_names}") from exc

    def set_object_pose(
        self, name: str, pos: np.ndarray, quat: np.ndarray = (1.0, 0.0, 0.0, 0.0)
    ) -> None:
        """Teleport a movable object (for tests and constructed states)."""
        raise NotImplementedError(f"{type(self).__name__} does not support set_object_pose")

    def contacts(self) -> list[tuple[str, str]]:
        """Current contact pairs (sorted names: objects, ``table``, robot body names)."""
        raise NotImplementedError(f"{type(self).__name__} does not report contacts")

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release engine resources."""

    def __enter__(self) -> PhysicsBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
