"""Views of the hand camera: arm configurations whose wrist camera sees into a region.

A view of a region (a shadow boxel) puts the hand camera
(:data:`boxels.hand_camera.HAND_CAMERA`) where

- every sample point of the region lies in its view frustum (field of view,
  and the 0.07-0.5 m range of depths it measures);
- the straight sightlines from the camera to those points pass no known
  object's box (the belief's objects where they are, or where a plan puts
  them) and stay above the table;
- the arm reaches the camera pose (mink IK on the ``gripper`` site) in a
  configuration free of collisions in the belief.

The sample points are those the oracle looks at (a grid of at most 7 per
axis, 2 cm apart, strictly inside the region), so a view this module calls
clear is one the oracle finds clear, given the belief's objects.

Candidates go from the robot's side first: the shadows of the fixed camera
lie between their occluders and the robot, so a camera between the robot and
the shadow looks into it past the occluder.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

from boxels.frustum import ViewFrustum
from boxels.hand_camera import HAND_CAMERA, HandCamera
from boxels.scene import CameraSpec, ObjectSpec
from planning.motion.collision import ARM_JOINTS, PANDA_XML, CollisionWorld, stub_visual_meshes
from planning.motion.ik import ArmIK

__all__ = [
    "View",
    "region_samples",
    "sightlines_clear",
    "view_candidates",
    "sample_views",
    "SelfCollision",
]

#: Distances from the region's centre to the camera [m], nearest first.
VIEW_DISTANCES = (0.22, 0.3, 0.38)
#: Elevations of the camera above the region's centre [deg].
VIEW_ELEVATIONS = (55.0, 70.0, 40.0, 85.0)
#: Azimuths of the camera about the region, relative to "towards the robot" [deg].
VIEW_AZIMUTHS = (0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0)
#: IK solves one region's views may cost at most.
MAX_IK_SOLVES = 24
#: Lowest camera height above the table [m].
MIN_CAMERA_HEIGHT = 0.05


@dataclass(frozen=True)
class View:
    """One view: the arm configuration and the camera it puts where.

    Attributes:
        q: arm configuration (7,) [rad].
        camera: the hand camera at ``q``.
    """

    q: np.ndarray
    camera: CameraSpec


class SelfCollision:
    """Whether an arm configuration makes the robot touch itself (the belief's world does not check it).

    Top-down grasps never fold the arm onto itself; views from the side can
    (``link1`` against ``link6``), and the physics then stops the arm.
    The robot file's collision geoms with its own exclusions, fingers closed.
    """

    def __init__(self, robot_xml=PANDA_XML):
        spec = mujoco.MjSpec.from_file(str(robot_xml))
        stub_visual_meshes(spec)
        for group in (spec.actuators, spec.tendons, spec.equalities, spec.sensors):
            for el in list(group):
                spec.delete(el)
        for joint in list(spec.joints):
            if joint.name not in ARM_JOINTS:
                spec.delete(joint)
        for key in list(spec.keys):
            spec.delete(key)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)

    def touches(self, q) -> bool:
        """True when the robot at ``q`` (7,) [rad] touches itself."""
        self.data.qpos[:] = np.asarray(q, float)
        mujoco.mj_forward(self.model, self.data)
        return self.data.ncon > 0


def region_samples(lo, hi, table_height: float, spacing: float = 0.02, max_per_axis: int = 7):
    """The points a look into ``[lo, hi]`` checks, (n, 3) [m] (as the oracle samples them)."""
    lo = np.maximum(np.asarray(lo, float), [-np.inf, -np.inf, table_height + 1e-3])
    hi = np.asarray(hi, float)
    axes = []
    for a, b in zip(lo, hi, strict=True):
        n = int(min(max_per_axis, max(2, math.ceil((b - a) / spacing) + 1)))
        axes.append(
            np.linspace(a, b, n + 2)[1:-1]
            if n > 2
            else np.array([a + (b - a) * 0.25, a + (b - a) * 0.75])
        )
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def sightlines_clear(origin, points: np.ndarray, boxes: Iterable[tuple]) -> bool:
    """Whether every segment from ``origin`` to ``points`` (n, 3) misses every box (lo, hi)."""
    o = np.asarray(origin, float)
    d = np.asarray(points, float) - o  # (n, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
    for lo, hi in boxes:
        t1 = (np.asarray(lo) - o) * inv
        t2 = (np.asarray(hi) - o) * inv
        t1 = np.where(np.isnan(t1), -np.inf, t1)
        t2 = np.where(np.isnan(t2), np.inf, t2)
        near = np.max(np.minimum(t1, t2), axis=1)
        far = np.min(np.maximum(t1, t2), axis=1)
        if np.any((near <= far) & (far >= 0.0) & (near <= 1.0)):
            return False
    return True


def _sees(camera: CameraSpec, points: np.ndarray, boxes: list[tuple], table_height: float) -> bool:
    if camera.pos[2] < table_height + MIN_CAMERA_HEIGHT:
        return False
    if not np.all(ViewFrustum.from_camera(camera).contains_points(points)):
        return False
    return sightlines_clear(camera.pos, points, boxes)


def view_candidates(
    lo, hi, obstacles: Iterable[ObjectSpec], table_height: float, camera: HandCamera = HAND_CAMERA
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Camera positions and optical axes that see all of ``[lo, hi]`` past ``obstacles``.

    Yields:
        (position (3,) [m], forward (3,)) pairs, robot side and nearest first.
    """
    points = region_samples(lo, hi, table_height)
    boxes = [o.aabb() for o in obstacles]
    centre = 0.5 * (np.maximum(np.asarray(lo, float), [-9, -9, table_height]) + np.asarray(hi))
    towards_robot = math.atan2(-centre[1], -centre[0])
    for dist in VIEW_DISTANCES:
        for elev in VIEW_ELEVATIONS:
            for az in VIEW_AZIMUTHS:
                a, e = towards_robot + math.radians(az), math.radians(elev)
                offset = dist * np.array(
                    [math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]
                )
                pos = centre + offset
                forward = -offset / dist
                if _sees(camera.looking(pos, forward), points, boxes, table_height):
                    yield pos, forward


def view_clear(
    camera: CameraSpec, lo, hi, obstacles: Iterable[ObjectSpec], table_height: float
) -> bool:
    """Whether ``camera`` sees all of ``[lo, hi]`` past ``obstacles`` (in its frustum, sightlines clear)."""
    points = region_samples(lo, hi, table_height)
    return _sees(camera, points, [o.aabb() for o in obstacles], table_height)


def sample_views(
    ik: ArmIK,
    world: CollisionWorld,
    lo,
    hi,
    obstacles: list[ObjectSpec],
    table_height: float,
    camera: HandCamera = HAND_CAMERA,
    max_solves: int = MAX_IK_SOLVES,
    self_collision: SelfCollision | None = None,
) -> Iterator[View]:
    """Collision-free arm configurations whose hand camera sees all of ``[lo, hi]``.

    ``world`` must hold the objects where the view is taken (no attachment:
    looks are made with an empty hand). At most ``max_solves`` IK solves in
    all: a region no reachable camera pose sees costs a bounded time.
    ``self_collision`` (default: a new one) rejects arms folded onto themselves.
    """
    self_collision = self_collision or SelfCollision()
    solves = 0
    for pos, forward in view_candidates(lo, hi, obstacles, table_height, camera):
        side = np.cross(forward, (0.0, 0.0, 1.0))
        if np.linalg.norm(side) < 1e-6:
            side = np.array([0.0, 1.0, 0.0])
        for s in (side, -side):
            site, rot = camera.site_pose(pos, forward, s)
            closing_yaw = math.atan2(rot[1, 1], rot[0, 1])
            for i, seed in enumerate(ik.seeds(site, closing_yaw)[:2]):
                if solves >= max_solves:
                    return
                solves += 1
                res = ik.solve(site, rot, seed, seed_index=i)
                if res.success and world.check(res.q) and not self_collision.touches(res.q):
                    fk_pos, fk_rot = ik.forward(res.q)
                    yield View(res.q.copy(), camera.camera_at_site(fk_pos, fk_rot))
                    break
            else:
                continue
            break
