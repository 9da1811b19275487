"""PyBullet implementation of :class:`sim.engines.base.PhysicsBackend`.

The same :class:`~boxels.scene.SceneSpec` that builds the MuJoCo world builds
this one: a static table whose top is the plane ``z = table_height``, the
Panda of pybullet_data's ``franka_panda/panda.urdf`` fixed at the origin, and
one body per scene object (named after it) of the object's shape (a box, an
upright cylinder or a convex mesh, ``boxels.shapes``; mass from its volume,
inertial frame at the bounding box's centre). Each instance owns its own
DIRECT physics client, so several worlds can live in one process and none
touches PyBullet's global default client.

Conventions follow ``sim.engines.base``: metres, radians, seconds; quaternions
(w, x, y, z) at the interface (PyBullet uses (x, y, z, w) inside); the
gripper opening is the sum of the two finger joints (0 to 0.08 m); the grasp
point ("gripper site") lies on the hand's z-axis midway between the
fingertips. Link names are reported as in the project's MJCF: ``link0`` ..
``link7``, ``hand``, ``left_finger``, ``right_finger``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

from boxels import shapes
from boxels.scene import CameraSpec, ObjectSpec, SceneSpec
from sim.engines.base import (
    CameraImages,
    PhysicsBackend,
    RayHit,
    TrackingReport,
)
from sim.errors import BackendStateError, SimError  # noqa: E402, F401

__all__ = [
    "PyBulletBackend",
    "PyBulletOptions",
    "HOME_ARM_Q",
    "ARM_LIMITS",
    "OBJECT_DENSITY",
    "GRIPPER_SITE_OFFSET",
    "PANDA_URDF",
]

PANDA_URDF = "franka_panda/panda.urdf"
HOME_ARM_Q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
# Franka's published joint ranges [rad] (the URDF's soft safety limits; panda.xml uses them too)
ARM_LIMITS = np.array(
    [
        [-2.8973, 2.8973],
        [-1.7628, 1.7628],
        [-2.8973, 2.8973],
        [-3.0718, -0.0698],
        [-2.8973, 2.8973],
        [-0.0175, 3.7525],
        [-2.8973, 2.8973],
    ]
)
OBJECT_DENSITY = 600.0  # [kg/m^3], as the MuJoCo backend: a 5 cm cube weighs 75 g
# the MuJoCo backend's colours, so both engines' pictures read the same
ROLE_COLOURS = {
    "occluder": (0.85, 0.55, 0.15, 1.0),
    "target": (0.1, 0.75, 0.85, 1.0),
    "hidden": (0.3, 0.45, 0.9, 1.0),
    "visible": (0.9, 0.25, 0.3, 1.0),
    "tray": (0.35, 0.35, 0.4, 1.0),
    "cube": (0.3, 0.7, 0.35, 1.0),
    "distractor": (0.8, 0.25, 0.7, 1.0),
}
_LIMIT_SLACK = 2e-3  # [rad] a waypoint this far past a joint limit is clipped to it, not refused
_REST_SPEED = 2e-3  # [m/s] and [rad/s]: an object below this is at rest
# Grasp point along the hand's z-axis [m]: the URDF's panda_grasptarget, which
# the MJCF's ``gripper`` site copies (midway between the fingertip pads).
GRIPPER_SITE_OFFSET = 0.105
FINGER_MAX = 0.04  # per finger [m]
ARM_EFFORT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # [N m], URDF limits
_ROBOT_LINK_NAMES = {
    "panda_link0": "link0",
    "panda_link1": "link1",
    "panda_link2": "link2",
    "panda_link3": "link3",
    "panda_link4": "link4",
    "panda_link5": "link5",
    "panda_link6": "link6",
    "panda_link7": "link7",
    "panda_link8": "link8",
    "panda_hand": "hand",
    "panda_leftfinger": "left_finger",
    "panda_rightfinger": "right_finger",
    "panda_grasptarget": "grasptarget",
}
# Collision groups: rays only see the scene group, the robot is invisible to them.
_GROUP_SCENE = 1
_GROUP_ROBOT = 2
_MASK_ALL = 0xFFFF
# rayTestBatch silently drops rays beyond MAX_RAY_INTERSECTION_BATCH_SIZE - 1
_RAY_BATCH = 8192


@dataclass(frozen=True)
class PyBulletOptions:
    """Physics settings of a :class:`PyBulletBackend`.

    Attributes:
        timestep: physics step [s].
        grasp: ``"weld"`` (attach adds a JOINT_FIXED constraint) or
            ``"friction"`` (attach only records the object: the fingers hold it).
        solver_iterations: constraint solver iterations per step.
        object_density: density of movable boxes [kg/m^3].
        friction: lateral friction of objects and fingers [-].
        table_friction: lateral friction of the table [-].
        table_half_extents: half sizes of the table box [m] (as in scene.xml).
        table_center_xy: table centre in x, y [m]; its top is at table_height.
        box_margin: Bullet collision margin of the table and object boxes [m].
            Bullet rounds a box's edges by its margin in ray tests (default
            1 mm), which lets sightlines that graze an occluder's edge slip
            past it; at 1e-5 m ray hits are exact to 0.05 mm. (0 breaks rays.)
        floor_depth: a visual-only floor this far below the table top [m]
            (scene.xml has one; cameras see it past the table's edge).
        arm_position_gain: PyBullet POSITION_CONTROL position gain [-].
        arm_velocity_gain: PyBullet POSITION_CONTROL velocity gain [-].
        finger_force: maximum force of each finger motor [N].
        finger_speed: maximum finger speed [m/s].
        finger_sync_force: strength of the gear that keeps the fingers symmetric [N].
        near, far: camera clipping planes [m].
    """

    timestep: float = 1.0 / 240.0
    grasp: str = "weld"
    solver_iterations: int = 100
    object_density: float = OBJECT_DENSITY
    friction: float = 1.0
    table_friction: float = 0.8
    table_half_extents: tuple[float, float, float] = (0.7, 0.8, 0.025)
    table_center_xy: tuple[float, float] = (0.4, 0.0)
    floor_depth: float = 0.75
    box_margin: float = 1e-5
    arm_position_gain: float = 0.3
    arm_velocity_gain: float = 1.0
    finger_force: float = 40.0
    finger_speed: float = 0.1
    finger_sync_force: float = 200.0
    near: float = 0.01
    far: float = 10.0


# --- quaternion conventions ---------------------------------------------------


def wxyz_to_xyzw(q) -> list[float]:
    """Interface quaternion (w, x, y, z) to PyBullet's (x, y, z, w)."""
    w, x, y, z = (float(v) for v in q)
    return [x, y, z, w]


def xyzw_to_wxyz(q) -> np.ndarray:
    """PyBullet quaternion (x, y, z, w) to the interface's (w, x, y, z)."""
    x, y, z, w = q
    return np.array([w, x, y, z], float)


def yaw_to_xyzw(yaw: float) -> list[float]:
    """Rotation by ``yaw`` [rad] about world z, as PyBullet (x, y, z, w)."""
    return [0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)]


# --- the backend --------------------------------------------------------------


class PyBulletBackend(PhysicsBackend):
    """A PyBullet world built from a scene spec (DIRECT mode, one client per instance).

    Args:
        scene: the ground-truth scene.
        options: physics settings; keyword overrides of :class:`PyBulletOptions`
            fields are accepted too (``PyBulletBackend(scene, timestep=1/480)``).
    """

    name = "pybullet"

    def __init__(
        self, scene: SceneSpec, options: PyBulletOptions | None = None, **overrides
    ) -> None:
        base = options or PyBulletOptions()
        if overrides:
            allowed = sorted(PyBulletOptions.__dataclass_fields__)
            unknown = sorted(set(overrides) - set(allowed))
            if unknown:
                raise BackendStateError(
                    f"unknown PyBulletBackend options {unknown}; allowed: {', '.join(allowed)}",
                    unknown,
                )
            base = PyBulletOptions(**{**base.__dict__, **overrides})
        if not base.timestep > 0:
            raise BackendStateError(f"timestep must be > 0 s, got {base.timestep!r}", base.timestep)
        if base.grasp not in ("weld", "friction"):
            raise BackendStateError(
                f"grasp must be 'weld' or 'friction', got {base.grasp!r}", base.grasp
            )
        self.scene = scene
        self.options = base
        self._client = BulletClient(connection_mode=pybullet.DIRECT)
        self._pb = self._client
        self._pb.setAdditionalSearchPath(pybullet_data.getDataPath())
        self._pb.setGravity(0.0, 0.0, -9.81)
        self._pb.setPhysicsEngineParameter(
            fixedTimeStep=base.timestep,
            numSolverIterations=base.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        self._closed = False
        self._box_half_extents: dict[int, np.ndarray] = {}  # body -> half sizes [m]
        self._true_shapes: dict[int, ObjectSpec] = {}  # cylinder and mesh bodies
        self._table = self._build_table()
        self._robot = self._load_robot()
        self._objects: dict[str, int] = {}
        for obj in scene.objects:
            self._objects[obj.name] = self._build_object(obj)
        self._movable = {o.name for o in scene.objects if o.movable}
        self._body_names = {self._table: "table", **{b: n for n, b in self._objects.items()}}
        self._held: str | None = None
        self._weld: int | None = None
        self._weld_rel: tuple[np.ndarray, np.ndarray] | None = None  # object in hand-COM frame
        self._arm_target = HOME_ARM_Q.copy()
        self._finger_target = FINGER_MAX
        self.set_arm_q(HOME_ARM_Q)
        self._set_fingers(2 * FINGER_MAX)
        self._command()

    # -- construction ----------------------------------------------------------
    def _build_table(self) -> int:
        o = self.options
        half = list(o.table_half_extents)
        shape = self._pb.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        visual = self._pb.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[0.7, 0.58, 0.44, 1]
        )
        centre = [o.table_center_xy[0], o.table_center_xy[1], self.scene.table_height - half[2]]
        body = self._pb.createMultiBody(0.0, shape, visual, centre)
        self._box_half_extents[body] = np.asarray(half, float)
        self._pb.changeDynamics(
            body, -1, lateralFriction=o.table_friction, collisionMargin=o.box_margin
        )
        self._pb.setCollisionFilterGroupMask(body, -1, _GROUP_SCENE, _MASK_ALL)
        floor = self._pb.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=[3, 3, 0.01], rgbaColor=[0.35, 0.35, 0.38, 1]
        )
        self._pb.createMultiBody(
            0.0, -1, floor, [0, 0, self.scene.table_height - o.floor_depth - 0.01]
        )
        return body

    def _load_robot(self) -> int:
        flags = pybullet.URDF_ENABLE_CACHED_GRAPHICS_SHAPES
        robot = self._pb.loadURDF(
            PANDA_URDF, [0, 0, self.scene.table_height], useFixedBase=True, flags=flags
        )
        self._link_index: dict[str, int] = {"link0": -1}
        arm, fingers = [], []
        for j in range(self._pb.getNumJoints(robot)):
            info = self._pb.getJointInfo(robot, j)
            joint_name, link_name = info[1].decode(), info[12].decode()
            self._link_index[_ROBOT_LINK_NAMES.get(link_name, link_name)] = j
            if joint_name.startswith("panda_joint") and info[2] == pybullet.JOINT_REVOLUTE:
                arm.append(j)
            elif joint_name.startswith("panda_finger_joint"):
                fingers.append(j)
        if len(arm) != 7 or len(fingers) != 2:
            raise SimError(
                f"{PANDA_URDF} has {len(arm)} arm and {len(fingers)} finger joints; expected 7 and 2"
            )
        self._arm_joints, self._finger_joints = arm, fingers
        self._hand_link = self._link_index["hand"]
        self._grasp_link = self._link_index["grasptarget"]
        # joint frames are given relative to the parent's inertial frame
        offset = np.add(
            self._pb.getJointInfo(robot, self._grasp_link)[14],
            self._pb.getDynamicsInfo(robot, self._hand_link)[3],
        )
        if not np.allclose(offset, [0.0, 0.0, GRIPPER_SITE_OFFSET]):
            raise SimError(
                f"{PANDA_URDF}: grasp target at {offset.tolist()} in the hand frame, expected z = {GRIPPER_SITE_OFFSET}"
            )
        self._link_names = {i: n for n, i in self._link_index.items()}
        for link in [-1, *range(self._pb.getNumJoints(robot))]:
            self._pb.setCollisionFilterGroupMask(robot, link, _GROUP_ROBOT, _MASK_ALL)
            self._pb.changeDynamics(robot, link, linearDamping=0.0, angularDamping=0.0)
        for j, (lo, hi) in zip(arm, ARM_LIMITS, strict=True):  # the URDF's hard limits are wider
            self._pb.changeDynamics(robot, j, jointLowerLimit=float(lo), jointUpperLimit=float(hi))
        # the base sits on the table top: pairs that should never register
        for link in (-1, 0):
            self._pb.setCollisionFilterPair(robot, self._table, link, -1, 0)
        for j in fingers:
            self._pb.changeDynamics(robot, j, lateralFriction=self.options.friction)
        # The URDF's <mimic> is ignored by PyBullet: a gear keeps the fingers symmetric
        # (as panda.xml's joint equality does), so a grasp centres the object between them.
        gear = self._pb.createConstraint(
            robot,
            fingers[0],
            robot,
            fingers[1],
            pybullet.JOINT_GEAR,
            [1, 0, 0],
            [0, 0, 0],
            [0, 0, 0],
        )
        self._pb.changeConstraint(
            gear, gearRatio=-1, erp=0.1, maxForce=self.options.finger_sync_force
        )
        return robot

    def _build_object(self, obj: ObjectSpec) -> int:
        colour = list(ROLE_COLOURS.get(obj.role, (0.6, 0.6, 0.6, 1.0)))
        shape, visual = self._shape_of(obj, colour)
        volume = shapes.shape_volume(obj)
        mass = self.options.object_density * volume if obj.movable else 0.0
        # the inertial frame stays at the bounding box's centre (object_pose reads the base frame)
        body = self._pb.createMultiBody(mass, shape, visual, list(obj.pos), yaw_to_xyzw(obj.yaw))
        if obj.shape != "box":
            self._true_shapes[body] = obj
        if obj.shape == "box":
            self._box_half_extents[body] = obj.half_extents
        self._pb.changeDynamics(
            body,
            -1,
            lateralFriction=self.options.friction,
            restitution=0.0,
            spinningFriction=1e-3,
            rollingFriction=0.0,
            collisionMargin=self.options.box_margin,
        )
        self._pb.setCollisionFilterGroupMask(body, -1, _GROUP_SCENE, _MASK_ALL)
        return body

    # -- low-level state ---------------------------------------------------------
    def _shape_of(self, obj: ObjectSpec, colour: list[float]) -> tuple[int, int]:
        """Collision and visual shapes of the object's true shape (box, cylinder, convex mesh)."""
        pb = self._pb
        if obj.shape == "cylinder":
            h = float(obj.size[2])
            return (
                pb.createCollisionShape(pybullet.GEOM_CYLINDER, radius=obj.radius, height=h),
                pb.createVisualShape(
                    pybullet.GEOM_CYLINDER, radius=obj.radius, length=h, rgbaColor=colour
                ),
            )
        if obj.shape == "mesh":
            verts, faces = shapes.local_mesh(obj)
            return (
                pb.createCollisionShape(pybullet.GEOM_MESH, vertices=verts.tolist()),
                pb.createVisualShape(
                    pybullet.GEOM_MESH,
                    vertices=verts.tolist(),
                    indices=faces.reshape(-1).tolist(),
                    rgbaColor=colour,
                ),
            )
        half = list(obj.half_extents)
        return (
            pb.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half),
            pb.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=colour),
        )

    def _check_open(self) -> None:
        if self._closed:
            raise SimError("this PyBulletBackend was closed; build a new one")

    def _joint_positions(self, joints: list[int]) -> np.ndarray:
        return np.array([s[0] for s in self._pb.getJointStates(self._robot, joints)])

    def _set_fingers(self, opening: float) -> None:
        half = float(np.clip(opening / 2.0, 0.0, FINGER_MAX))
        self._pb.resetJointStatesMultiDof(
            self._robot, self._finger_joints, [[half], [half]], [[0.0], [0.0]]
        )
        self._finger_target = half

    def _command(self, arm_velocity: np.ndarray | None = None) -> None:
        """Send the current arm and finger targets to the POSITION_CONTROL motors.

        Args:
            arm_velocity: reference joint velocity (7,) [rad/s] fed forward
                while following a trajectory; None holds still.
        """
        o = self.options
        self._pb.setJointMotorControlArray(
            self._robot,
            self._arm_joints,
            pybullet.POSITION_CONTROL,
            targetPositions=list(self._arm_target),
            targetVelocities=[0.0] * 7 if arm_velocity is None else list(arm_velocity),
            forces=list(ARM_EFFORT),
            positionGains=[o.arm_position_gain] * 7,
            velocityGains=[o.arm_velocity_gain] * 7,
        )
        for j in self._finger_joints:
            self._pb.setJointMotorControl2(
                self._robot,
                j,
                pybullet.POSITION_CONTROL,
                targetPosition=self._finger_target,
                force=o.finger_force,
                maxVelocity=o.finger_speed,
            )

    def _link_frame(self, link: int) -> tuple[np.ndarray, np.ndarray]:
        """URDF frame of a robot link: position (3,) and PyBullet quaternion xyzw."""
        if link == -1:  # the base pose PyBullet reports is its inertial frame's
            com_pos, com_quat = self._pb.getBasePositionAndOrientation(self._robot)
            local_pos, local_quat = self._pb.getDynamicsInfo(self._robot, -1)[3:5]
            inv_pos, inv_quat = self._pb.invertTransform(local_pos, local_quat)
            pos, quat = self._pb.multiplyTransforms(com_pos, com_quat, inv_pos, inv_quat)
            return np.array(pos), np.array(quat)
        state = self._pb.getLinkState(self._robot, link, computeForwardKinematics=True)
        return np.array(state[4]), np.array(state[5])

    def _hand_com(self) -> tuple[list[float], list[float]]:
        state = self._pb.getLinkState(self._robot, self._hand_link, computeForwardKinematics=True)
        return list(state[0]), list(state[1])

    def _body_label(self, body: int, link: int) -> str:
        if body == self._robot:
            return self._link_names.get(link, f"robot_link{link}")
        return self._body_names.get(body, f"body{body}")

    def _object_body(self, name: str) -> int:
        if name not in self._objects:
            raise BackendStateError(
                f"no object named {name!r}; objects: {list(self._objects)}", name
            )
        return self._objects[name]

    # -- robot state ---------------------------------------------------------------
    def arm_q(self) -> np.ndarray:
        self._check_open()
        return self._joint_positions(self._arm_joints)

    def _check_q(self, q, what: str, slack: float = 1e-6) -> np.ndarray:
        """``q`` as (7,) within the joint limits (``slack`` [rad] beyond them is clipped)."""
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise BackendStateError(
                f"{what} must be 7 finite joint angles [rad], got {q.tolist()}", q
            )
        bad = np.flatnonzero((q < ARM_LIMITS[:, 0] - slack) | (q > ARM_LIMITS[:, 1] + slack))
        if len(bad):
            j = int(bad[0])
            raise BackendStateError(
                f"{what}: joint{j + 1} = {q[j]:.4f} rad outside its limits "
                f"[{ARM_LIMITS[j, 0]}, {ARM_LIMITS[j, 1]}]",
                q,
            )
        return np.clip(q, ARM_LIMITS[:, 0], ARM_LIMITS[:, 1])

    def set_arm_q(self, q: np.ndarray) -> None:
        self._check_open()
        q = self._check_q(q, "q")
        self._pb.resetJointStatesMultiDof(
            self._robot, self._arm_joints, [[float(v)] for v in q], [[0.0]] * len(self._arm_joints)
        )
        self._arm_target = q.copy()
        if self._held is not None:
            self._carry_held_object()
        self._command()

    def gripper_opening(self) -> float:
        self._check_open()
        return float(self._joint_positions(self._finger_joints).sum())

    def set_gripper_opening(self, opening: float) -> None:
        """Teleport the fingers to ``opening`` [m] (0 to 0.08) and hold them there."""
        self._check_open()
        if not 0.0 <= opening <= 2 * FINGER_MAX + 1e-9:
            raise BackendStateError(
                f"gripper opening must be in [0, {2 * FINGER_MAX}] m, got {opening}", opening
            )
        self._set_fingers(opening)
        self._command()

    def gripper_pose(self) -> tuple[np.ndarray, np.ndarray]:
        self._check_open()
        pos, quat = self._link_frame(self._grasp_link)
        return pos, xyzw_to_wxyz(quat)

    def link_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World pose of a robot link frame (MJCF names: ``link0``..``link7``, ``hand``,
        ``left_finger``, ``right_finger``): position (3,) [m], quaternion (4,) wxyz."""
        self._check_open()
        if name not in self._link_index:
            raise BackendStateError(
                f"no robot link {name!r}; links: {sorted(self._link_index)}", name
            )
        pos, quat = self._link_frame(self._link_index[name])
        return pos, xyzw_to_wxyz(quat)

    # -- motion ------------------------------------------------------------------
    def _step(self, contacts: set[tuple[str, str]] | None = None) -> None:
        self._pb.stepSimulation()
        if contacts is not None:
            self._collect_contacts(contacts)

    def _collect_contacts(self, out: set[tuple[str, str]]) -> None:
        """Contacts of the robot or the held object with anything else (not with each other)."""
        held = self._objects.get(self._held) if self._held else None
        for c in self._pb.getContactPoints(bodyA=self._robot):
            other = c[2]
            if other == self._robot or other == held:
                continue
            out.add(tuple(sorted((self._body_label(c[1], c[3]), self._body_label(other, c[4])))))
        if held is not None:
            for c in self._pb.getContactPoints(bodyA=held):
                if c[2] == self._robot:
                    continue
                out.add(tuple(sorted((self._held, self._body_label(c[2], c[4])))))

    def _touching(self, margin: float = 1e-3) -> set[tuple[str, str]]:
        """Pairs (as :meth:`_collect_contacts` names them) closer than ``margin`` [m] now.

        Computed from geometry (getClosestPoints), since PyBullet's contact cache
        is stale right after a collision-filter change or a teleport.
        """
        held = self._objects.get(self._held) if self._held else None
        others = [self._table, *(b for b in self._objects.values() if b != held)]
        out: set[tuple[str, str]] = set()
        for body in others:
            for c in self._pb.getClosestPoints(self._robot, body, margin):
                out.add(
                    tuple(
                        sorted((self._body_label(self._robot, c[3]), self._body_label(body, c[4])))
                    )
                )
            if held is not None and self._pb.getClosestPoints(held, body, margin):
                out.add(tuple(sorted((self._held, self._body_names[body]))))
        return out

    def follow_trajectory(
        self,
        waypoints: np.ndarray,
        *,
        max_joint_speed: float = 1.0,
        settle_time: float = 0.3,
        tolerance: float = 2e-3,
    ) -> TrackingReport:
        """Drive the arm through joint waypoints with POSITION_CONTROL motors, stepping physics.

        The reference starts at the current configuration and moves linearly
        between waypoints, each segment timed so no joint exceeds
        ``max_joint_speed``; after the last waypoint the motors hold it until
        the error is below ``tolerance`` or ``settle_time`` has passed (the
        MuJoCo backend's semantics).

        Args:
            waypoints: (N, 7) joint configurations [rad].
            max_joint_speed: reference speed limit [rad/s].
            settle_time: longest hold at the end [s].
            tolerance: end error at which the hold stops early [rad].

        Returns:
            TrackingReport: max/final largest absolute joint error [rad], the
            contacts of the robot or the held object with anything else
            (gripper-to-held-object excluded) that were not already touching
            when the motion began (so lifting a cube off the table is not a
            collision), and the simulated time [s].

        Raises:
            BackendStateError: bad shape, non-finite values, a waypoint more
                than 2 mrad outside the joint limits (closer ones are clipped to
                them: a path often starts at the measured configuration), or a
                non-positive speed.
        """
        self._check_open()
        wps = np.asarray(waypoints, float)
        if wps.ndim != 2 or wps.shape[1] != 7 or len(wps) == 0:
            raise BackendStateError(f"waypoints must have shape (N, 7), got {wps.shape}", wps.shape)
        # a path usually starts at the measured configuration, which the limit
        # constraints let sit a hair past a limit: clip within _LIMIT_SLACK
        wps = np.array(
            [self._check_q(q, f"waypoints[{i}]", _LIMIT_SLACK) for i, q in enumerate(wps)]
        )
        if not max_joint_speed > 0:
            raise BackendStateError(
                f"max_joint_speed must be > 0 rad/s, got {max_joint_speed!r}", max_joint_speed
            )
        dt = self.options.timestep
        resting = self._touching()
        contacts: set[tuple[str, str]] = set()
        max_err, steps = 0.0, 0
        start = self.arm_q()
        for goal in wps:
            n = max(1, math.ceil(np.max(np.abs(goal - start)) / max_joint_speed / dt))
            velocity = (goal - start) / (n * dt)
            for k in range(1, n + 1):
                self._arm_target = start + (goal - start) * (k / n)
                self._command(velocity)
                self._step(contacts)
                steps += 1
                max_err = max(max_err, float(np.max(np.abs(self.arm_q() - self._arm_target))))
            start = goal.copy()
        self._command()
        for _ in range(max(1, round(settle_time / dt))):
            self._step(contacts)
            steps += 1
            if float(np.max(np.abs(self.arm_q() - self._arm_target))) < tolerance:
                break
        final = float(np.max(np.abs(self.arm_q() - self._arm_target)))
        return TrackingReport(
            max_error=max(max_err, final),
            final_error=final,
            contacts=tuple(sorted(contacts - resting)),
            duration=steps * dt,
        )

    def _drive_fingers(self, target_half: float, max_time: float = 1.5) -> float:
        self._finger_target = target_half
        self._command()
        dt = self.options.timestep
        prev = self.gripper_opening()
        still = 0
        for _ in range(math.ceil(max_time / dt)):
            self._step()
            now = self.gripper_opening()
            still = still + 1 if abs(now - prev) < 1e-5 else 0
            prev = now
            if still >= 10 or abs(now - 2 * target_half) < 1e-4:
                break
        return prev

    def open_gripper(self) -> float:
        self._check_open()
        return self._drive_fingers(FINGER_MAX)

    def close_gripper(self) -> float:
        self._check_open()
        return self._drive_fingers(0.0)

    def attach(self, obj: str) -> None:
        """Weld ``obj`` to the hand at its current relative pose (a JOINT_FIXED constraint).

        With ``grasp="weld"`` (default) the fingers then hold their current
        opening, and collisions between the object and the robot are disabled
        while it is held, so the weld and the finger contacts never fight. With
        ``grasp="friction"`` only the name is recorded: the squeezing fingers
        hold the object.
        """
        self._check_open()
        body = self._object_body(obj)
        if self._held == obj:
            self.detach()  # re-attach at the current relative pose, as the MuJoCo weld does
        if self._held is not None:
            raise BackendStateError(
                f"already holding {self._held!r}; detach it before attaching {obj!r}", obj
            )
        if obj not in self._movable:
            movable = sorted(o.name for o in self.scene.objects if o.movable)
            raise BackendStateError(
                f"object {obj!r} is fixed and cannot be attached; movable: {movable}", obj
            )
        hand_pos, hand_quat = self._hand_com()
        obj_pos, obj_quat = self._pb.getBasePositionAndOrientation(body)
        inv_pos, inv_quat = self._pb.invertTransform(hand_pos, hand_quat)
        rel_pos, rel_quat = self._pb.multiplyTransforms(inv_pos, inv_quat, obj_pos, obj_quat)
        self._weld_rel = (np.array(rel_pos), np.array(rel_quat))
        self._held = obj
        if self.options.grasp == "friction":
            return
        self._weld = self._pb.createConstraint(
            self._robot,
            self._hand_link,
            body,
            -1,
            pybullet.JOINT_FIXED,
            [0, 0, 0],
            rel_pos,
            [0, 0, 0],
            rel_quat,
            [0, 0, 0, 1],
        )
        self._pb.changeConstraint(self._weld, maxForce=2000.0)
        for link in [-1, *range(self._pb.getNumJoints(self._robot))]:
            self._pb.setCollisionFilterPair(self._robot, body, link, -1, 0)
        self._finger_target = float(self._joint_positions(self._finger_joints).mean())
        self._command()

    def _carry_held_object(self) -> None:
        """Teleport the held object with the hand (after a teleport of the arm)."""
        hand_pos, hand_quat = self._hand_com()
        pos, quat = self._pb.multiplyTransforms(hand_pos, hand_quat, *self._weld_rel)
        self._pb.resetBasePositionAndOrientation(self._objects[self._held], pos, quat)
        self._pb.resetBaseVelocity(self._objects[self._held], [0, 0, 0], [0, 0, 0])

    def detach(self) -> str | None:
        self._check_open()
        if self._held is None:
            return None
        name, body = self._held, self._objects[self._held]
        if self._weld is not None:
            self._pb.removeConstraint(self._weld)
            for link in [-1, *range(self._pb.getNumJoints(self._robot))]:
                self._pb.setCollisionFilterPair(self._robot, body, link, -1, 1)
        self._held, self._weld, self._weld_rel = None, None, None
        return name

    def held_object(self) -> str | None:
        return self._held

    def settle(self, seconds: float = 0.5) -> float:
        """Step with the arm motors holding their targets until objects rest.

        Stops early once every free object (the held one excepted) has moved
        slower than 2 mm/s and 2 mrad/s for 50 ms; at least 20 ms are simulated.

        Returns:
            The simulated time spent [s].
        """
        self._check_open()
        if not seconds >= 0:
            raise BackendStateError(f"settle time must be >= 0 s, got {seconds!r}", seconds)
        self._command()
        dt = self.options.timestep
        need = max(1, round(0.05 / dt))
        calm, steps = 0, 0
        for i in range(max(1, int(seconds / dt))):
            self._step()
            steps += 1
            calm = calm + 1 if self._objects_at_rest() else 0
            if i * dt >= 0.02 and calm >= need:
                break
        return steps * dt

    def _objects_at_rest(self) -> bool:
        for name, body in self._objects.items():
            if name == self._held or name not in self._movable:
                continue
            lin, ang = self._pb.getBaseVelocity(body)
            if max(map(abs, lin)) > _REST_SPEED or max(map(abs, ang)) > _REST_SPEED:
                return False
        return True

    def contacts(self) -> list[tuple[str, str]]:
        """Current contact pairs as sorted (name, name): objects by name, the table as
        ``table``, robot parts by link name (as the MuJoCo backend reports them)."""
        self._check_open()
        pairs = set()
        for c in self._pb.getContactPoints():
            pairs.add(tuple(sorted((self._body_label(c[1], c[3]), self._body_label(c[2], c[4])))))
        return sorted(pairs)

    # -- world state ---------------------------------------------------------------
    def object_names(self) -> list[str]:
        return list(self._objects)

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        self._check_open()
        pos, quat = self._pb.getBasePositionAndOrientation(self._object_body(name))
        return np.array(pos), xyzw_to_wxyz(quat)

    def set_object_pose(self, name: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        """Teleport a movable object to ``pos`` (3,) [m] with quaternion ``quat`` (4,) wxyz, at rest."""
        self._check_open()
        body = self._object_body(name)
        if name not in self._movable:
            raise BackendStateError(
                f"object {name!r} is fixed; movable: {sorted(self._movable)}", name
            )
        q = np.asarray(quat, float)
        if q.shape != (4,) or not np.linalg.norm(q) > 0:
            raise BackendStateError(
                f"quat must be 4 numbers (w, x, y, z), not all zero; got {q.tolist()}", q
            )
        self._pb.resetBasePositionAndOrientation(
            body, [float(v) for v in pos], wxyz_to_xyzw(q / np.linalg.norm(q))
        )
        self._pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])

    def ray_cast(self, origins: np.ndarray, ends: np.ndarray) -> list[RayHit]:
        """First object or table hit along each segment; the robot is ignored.

        rayTestBatch decides which body each segment hits first; the fraction
        is then recomputed exactly against that body's box (a slab test at its
        current pose), because Bullet's convex cast can report a rotated box's
        surface up to ~2 mm early near its edges.
        """
        self._check_open()
        o = np.asarray(origins, float).reshape(-1, 3)
        e = np.asarray(ends, float).reshape(-1, 3)
        if o.shape != e.shape:
            raise BackendStateError(
                f"origins and ends must both be (N, 3), got {o.shape} and {e.shape}", o.shape
            )
        bodies = np.full(len(o), -1, int)
        fractions = np.ones(len(o))
        for i in range(0, len(o), _RAY_BATCH):
            results = self._pb.rayTestBatch(
                o[i : i + _RAY_BATCH].tolist(),
                e[i : i + _RAY_BATCH].tolist(),
                collisionFilterMask=_GROUP_SCENE,
            )
            for k, (body, _link, fraction, _pos, _normal) in enumerate(results):
                bodies[i + k], fractions[i + k] = body, fraction
        for body in np.unique(bodies[bodies >= 0]):
            rows = np.flatnonzero(bodies == body)
            exact = self._box_entry_fractions(int(body), o[rows], e[rows])
            ok = np.isfinite(exact)
            fractions[rows[ok]] = exact[ok]
        if self._true_shapes:
            self._exact_true_shapes(o, e, bodies, fractions)
        return [
            RayHit(None, 1.0)
            if b < 0
            else RayHit(self._body_names.get(int(b), f"body{b}"), float(f))
            for b, f in zip(bodies, fractions, strict=True)
        ]

    def _exact_true_shapes(self, o, e, bodies: np.ndarray, fractions: np.ndarray) -> None:
        """Bullet's convex cast misjudges rays grazing a cylinder or mesh by up to ~1 mm: there
        the first hit is decided by the exact tests against every object and the table."""
        doubtful = np.zeros(len(o), bool)
        for body in self._true_shapes:
            exact = self._box_entry_fractions(body, o, e)
            doubtful |= (bodies == body) & ~np.isfinite(exact)  # a hit beside the true shape
            doubtful |= np.isfinite(exact) & (bodies != body) & (exact < fractions)
        rows = np.flatnonzero(doubtful)
        if not len(rows):
            return
        candidates = [*self._box_half_extents, *self._true_shapes]
        table = np.stack([self._box_entry_fractions(b, o[rows], e[rows]) for b in candidates])
        first = np.argmin(table, axis=0)
        best = table[first, np.arange(len(rows))]
        hit = np.isfinite(best)
        bodies[rows] = np.where(hit, np.asarray(candidates)[first], -1)
        fractions[rows] = np.where(hit, best, 1.0)

    def _box_entry_fractions(self, body: int, origins: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Exact entry fraction of each segment into an object or table body (inf where it misses)."""
        half = self._box_half_extents.get(body)
        if half is None and body not in self._true_shapes:
            return np.full(len(origins), np.inf)
        pos, quat = self._pb.getBasePositionAndOrientation(body)
        rot = np.array(self._pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
        if half is None:  # a cylinder or a mesh: the exact test against its true shape
            return shapes.entry_fractions(self._true_shapes[body], origins, ends, pos, rot)
        local_o = (origins - np.asarray(pos)) @ rot  # (N, 3) in the box frame
        local_d = (ends - origins) @ rot
        return shapes.slab_entry_fractions(local_o, local_d, half)

    def _camera(self, name: str) -> CameraSpec:
        for cam in self.scene.cameras:
            if cam.name == name:
                return cam
        raise BackendStateError(
            f"unknown camera {name!r}; cameras: {[c.name for c in self.scene.cameras]}", name
        )

    def camera_matrices(self, camera: str) -> tuple[list[float], list[float]]:
        """PyBullet view and projection matrices (column-major, 16 floats each) of a camera."""
        cam = self._camera(camera)
        forward = np.subtract(cam.target, cam.pos)
        up = [0.0, 0.0, 1.0]
        if np.linalg.norm(np.cross(forward, up)) < 1e-9 * np.linalg.norm(forward):
            up = [1.0, 0.0, 0.0]  # looking straight down or up: any horizontal up works
        view = self._pb.computeViewMatrix(list(cam.pos), list(cam.target), up)
        proj = self._pb.computeProjectionMatrixFOV(
            cam.fovy, cam.width / cam.height, self.options.near, self.options.far
        )
        return view, proj

    def render(self, camera: str, *, rgb: bool = True, segmentation: bool = True) -> CameraImages:
        """TinyRenderer images: RGB (H, W, 3) uint8, depth along the optical axis (H, W) [m]
        (``far`` where nothing is hit), segmentation of object indices in scene order
        (-1 = table, robot or background)."""
        self._check_open()
        cam = self._camera(camera)
        view, proj = self.camera_matrices(camera)
        _, _, rgba, zbuf, seg = self._pb.getCameraImage(
            cam.width, cam.height, view, proj, renderer=pybullet.ER_TINY_RENDERER
        )
        h, w = cam.height, cam.width
        zbuf = np.asarray(zbuf, float).reshape(h, w)
        near, far = self.options.near, self.options.far
        depth = far * near / (far - (far - near) * zbuf)
        image = np.asarray(rgba, np.uint8).reshape(h, w, 4)[:, :, :3].copy() if rgb else None
        seg_out, labels = None, {}
        if segmentation:
            raw = np.asarray(seg, np.int64).reshape(h, w)
            seg_out = np.full((h, w), -1, np.int32)
            for index, (name, body) in enumerate(self._objects.items()):
                seg_out[raw == body] = index
                labels[index] = name
        return CameraImages(rgb=image, depth=depth, segmentation=seg_out, labels=labels)

    # -- lifetime ------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance physics ``n`` steps with the current motor targets."""
        self._check_open()
        for _ in range(int(n)):
            self._step()

    @property
    def timestep(self) -> float:
        """Physics step [s]."""
        return self.options.timestep

    def close(self) -> None:
        if not self._closed:
            self._client.disconnect()
            self._closed = True

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
