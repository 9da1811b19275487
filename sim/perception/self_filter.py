"""Robot self-filter: which depth pixels image the robot itself.

A real RGB-D pipeline removes the robot from its clouds by posing the robot's
model at the measured joint angles (proprioception) and dropping the points
inside it. :class:`RobotSelfFilter` does that with the Panda's collision
primitives (capsules and boxes of ``assets/panda_mjcf/panda.xml``, posed by
MuJoCo's forward kinematics at the backend's arm and finger joints),
inflated by a margin for the visual meshes. No segmentation image and no
object pose is read. The pixels it marks are kept for the hidden set (what
is behind the arm stays unknown) and left out of object segmentation (a grey
arm link over the grey tray is not a tall tray).
"""

from __future__ import annotations

import mujoco
import numpy as np

from boxels.geometry import row_norms
from sim.engines.base import PhysicsBackend
from sim.engines.panda import ARM_JOINTS, FINGER_JOINTS, ROBOT_GEOM_GROUP, load_model

__all__ = ["RobotSelfFilter"]

_MARGIN = 0.015  # [m] visual meshes stick out of the collision primitives by up to about this


class RobotSelfFilter:
    """Marks the points of a cloud that lie on the robot (see the module doc).

    Args:
        margin: inflation of every collision primitive [m].
        base_z: height of the robot's base above the world origin [m]
            (the engines mount it at the scene's table height).
    """

    def __init__(self, margin: float = _MARGIN, base_z: float = 0.0):
        self.margin = float(margin)
        self.base_z = float(base_z)
        self.model = load_model()
        self.data = mujoco.MjData(self.model)
        self.geoms = np.flatnonzero(self.model.geom_group == ROBOT_GEOM_GROUP)
        self._arm_adr = [self.model.jnt_qposadr[self.model.joint(n).id] for n in ARM_JOINTS]
        self._finger_adr = [self.model.jnt_qposadr[self.model.joint(n).id] for n in FINGER_JOINTS]

    def pose(self, arm_q: np.ndarray, opening: float) -> None:
        """Pose the model at the arm's joints [rad] and the finger opening [m]."""
        self.data.qpos[self._arm_adr] = np.asarray(arm_q, float)
        self.data.qpos[self._finger_adr] = float(opening) / 2.0
        mujoco.mj_kinematics(self.model, self.data)

    def pose_from(self, backend: PhysicsBackend) -> None:
        """Pose the model as the backend's robot stands now (proprioception)."""
        self.pose(backend.arm_q(), backend.gripper_opening())

    def contains(self, points: np.ndarray, where: np.ndarray | None = None) -> np.ndarray:
        """Which points (..., 3) [m] lie within the posed robot, inflated by the margin.

        ``where`` (...) bool limits the test to those points (the others are False).
        """
        pts = np.asarray(points, float)
        sel = np.ones(pts.shape[:-1], bool) if where is None else np.asarray(where, bool)
        idx = np.flatnonzero(sel.reshape(-1))
        flat = pts.reshape(-1, 3)[idx] - (0.0, 0.0, self.base_z)
        m = self.margin
        geoms = []
        for g in self.geoms:
            size = self.model.geom_size[g]
            capsule = self.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
            reach = size[0] + size[1] + m if capsule else float(np.linalg.norm(size)) + m
            geoms.append((g, capsule, size, reach))
        centres = self.data.geom_xpos[self.geoms]
        reaches = np.array([r for *_, r in geoms])
        # only points within some primitive's reach can be inside it: test those alone
        pad = reaches[:, None] + 1e-6  # a hair wider than any primitive's own test rounds to
        lo, hi = (centres - pad).min(axis=0), (centres + pad).max(axis=0)
        cand = np.flatnonzero(np.all((flat >= lo) & (flat <= hi), axis=1))
        flat = flat[cand]
        out = np.zeros(len(flat), bool)
        for g, capsule, size, reach in geoms:
            centre = self.data.geom_xpos[g]
            rot = self.data.geom_xmat[g].reshape(3, 3)
            near = np.flatnonzero(np.all(np.abs(flat - centre) <= reach, axis=1) & ~out)
            if not len(near):
                continue
            local = (flat[near] - centre) @ rot  # (n, 3) in the geom's frame
            if capsule:
                axial = np.clip(local[:, 2], -size[1], size[1])
                radial = row_norms(local - np.c_[0 * axial, 0 * axial, axial])
                inside = radial <= size[0] + m
            else:
                inside = np.all(np.abs(local) <= size[:3] + m, axis=1)
            out[near[inside]] = True
        idx = idx[cand]
        full = np.zeros(sel.size, bool)
        full[idx[out]] = True
        return full.reshape(sel.shape)
