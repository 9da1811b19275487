"""The wrist RGB-D camera on the Panda's hand: its intrinsics, range and mount.

Modelled on the Intel RealSense D405 (the short-range wrist camera often
mounted on Franka hands): depth field of view 87 x 58 deg, ideal range
0.07 to 0.5 m, 1280 x 720 depth at most. Our pinhole cameras place image
up by the world's vertical, not by the hand's roll, so the hand camera is
modelled with the D405's vertical field of view in both directions (58 x 58
deg, 240 x 240 px): a frustum inside the real one whatever the roll, so
whatever it sees the real camera sees too.

Mount: on the hand's +x side, 5 cm off the gripper axis and 4 cm above the
flange, looking along the fingers tilted 20 deg outwards, so the fingers
(at x = 0, 6-11 cm down the hand) stay outside its field of view and do not
hide what it looks at. The MJCF camera ``hand`` on the ``hand`` body
(``assets/panda_mjcf/panda.xml``) has the same pose; PyBullet takes it from
the hand link's pose. Both engines' ``link_pose("hand")`` give the MJCF
hand frame, and the planner reaches it through the ``gripper`` site
(:data:`SITE_IN_HAND`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from boxels.errors import SceneError
from boxels.scene import CameraSpec, SceneSpec

__all__ = [
    "HAND_CAMERA",
    "HandCamera",
    "SITE_IN_HAND",
    "CAMERA_SETTINGS",
    "parse_cameras",
    "unseeing_camera",
]

#: The gripper site's position in the hand frame [m] (panda.xml: site ``gripper``).
SITE_IN_HAND = (0.0, 0.0, 0.105)

#: The allowed ``--cameras`` values: the fixed camera, the hand camera, or both.
CAMERA_SETTINGS = ("front", "hand", "front,hand")

_TILT = math.radians(20.0)


@dataclass(frozen=True)
class HandCamera:
    """A camera rigidly mounted on the hand.

    Attributes:
        name: camera name (``hand``).
        fovy: field of view [deg], used in both image directions.
        width, height: image size [px].
        near, far: the range of depths it measures [m].
        mount_pos: optical centre in the hand frame [m].
        mount_forward: optical axis in the hand frame (unit).
    """

    name: str = "hand"
    fovy: float = 58.0
    width: int = 240
    height: int = 240
    near: float = 0.07
    far: float = 0.5
    mount_pos: tuple[float, float, float] = (0.05, 0.0, 0.04)
    mount_forward: tuple[float, float, float] = (math.sin(_TILT), 0.0, math.cos(_TILT))

    def camera_at(self, hand_pos, hand_rot) -> CameraSpec:
        """The camera (a :class:`CameraSpec`) when the hand frame is at ``hand_pos``, ``hand_rot``.

        Args:
            hand_pos: hand frame origin (3,) [m].
            hand_rot: hand frame rotation (3, 3), columns the hand's axes in the world.
        """
        rot = np.asarray(hand_rot, float).reshape(3, 3)
        pos = np.asarray(hand_pos, float) + rot @ np.asarray(self.mount_pos)
        forward = rot @ np.asarray(self.mount_forward)
        return self.looking(pos, forward)

    def camera_at_site(self, site_pos, site_rot) -> CameraSpec:
        """The camera when the ``gripper`` site is at ``site_pos``, ``site_rot`` (the planner's FK)."""
        rot = np.asarray(site_rot, float).reshape(3, 3)
        hand = np.asarray(site_pos, float) - rot @ np.asarray(SITE_IN_HAND)
        return self.camera_at(hand, rot)

    def looking(self, pos, forward) -> CameraSpec:
        """The camera at ``pos`` [m] looking along ``forward``."""
        pos = np.asarray(pos, float)
        forward = np.asarray(forward, float) / np.linalg.norm(forward)
        return CameraSpec(
            self.name,
            tuple(float(v) for v in pos),
            tuple(float(v) for v in pos + 0.3 * forward),
            fovy=self.fovy,
            width=self.width,
            height=self.height,
            near=self.near,
            far=self.far,
        )

    def site_pose(self, cam_pos, forward, side) -> tuple[np.ndarray, np.ndarray]:
        """The ``gripper`` site pose that puts the camera at ``cam_pos`` looking along ``forward``.

        Args:
            cam_pos: optical centre (3,) [m].
            forward: optical axis (3,), unit.
            side: the hand's y axis (finger closing direction), perpendicular to ``forward``.

        Returns:
            site position (3,) [m] and rotation (3, 3) (the hand's).
        """
        f = np.asarray(forward, float) / np.linalg.norm(forward)
        y = np.asarray(side, float)
        y = y - f * float(f @ y)
        y /= np.linalg.norm(y)
        # camera frame in hand coordinates: forward, the hand's y, and their cross product
        fh = np.asarray(self.mount_forward)
        yh = np.array([0.0, 1.0, 0.0])
        in_hand = np.column_stack([fh, yh, np.cross(fh, yh)])
        in_world = np.column_stack([f, y, np.cross(f, y)])
        rot = in_world @ in_hand.T
        hand = np.asarray(cam_pos, float) - rot @ np.asarray(self.mount_pos)
        return hand + rot @ np.asarray(SITE_IN_HAND), rot


#: The one hand camera of the Panda (RealSense D405 numbers, see the module doc).
HAND_CAMERA = HandCamera()


def parse_cameras(value: str) -> tuple[bool, bool]:
    """``front``, ``hand`` or ``front,hand`` -> (uses the fixed camera, uses the hand camera).

    Raises:
        SceneError: any other value (the message lists the allowed ones).
    """
    if value not in CAMERA_SETTINGS:
        raise SceneError(
            "cameras", f"must be one of {', '.join(CAMERA_SETTINGS)}, got {value!r}", value
        )
    parts = value.split(",")
    return "front" in parts, "hand" in parts


def unseeing_camera(scene: SceneSpec) -> CameraSpec:
    """A camera that sees none of ``scene``'s workspace: 1 m under the table, looking down.

    With the hand camera alone the partition still needs a camera; this one
    leaves every box of the workspace unseen (the table hides it), so only
    looks make space known.
    """
    lo, hi = np.asarray(scene.workspace.lo), np.asarray(scene.workspace.hi)
    centre = 0.5 * (lo + hi)
    pos = (float(centre[0]), float(centre[1]), float(scene.table_height) - 1.0)
    return CameraSpec("none", pos, (pos[0], pos[1], pos[2] - 1.0))
