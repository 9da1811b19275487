"""Collision model of the robot's belief: the Panda, the table and the believed boxes.

:class:`CollisionWorld` compiles one MuJoCo model (built with ``mujoco.MjSpec``)
from the Panda of ``assets/panda_mjcf/panda.xml`` and the objects of the
belief (``boxels.scene.ObjectSpec``, never the simulator's hidden ground
truth), then answers "is arm configuration q collision-free?" with one
``mj_kinematics`` + ``mj_collision`` on a reused ``MjData``.

Collision filtering uses contype/conaffinity bits so that only the pairs that
matter are ever tested: robot geoms (and the held object) have
``contype = ROBOT_BIT, conaffinity = 0``; world geoms (table, boxes) have
``contype = 0, conaffinity = ROBOT_BIT``. Robot-robot and world-world pairs
therefore never register (self-collision is left to the joint limits, as in
the thesis). The fixed base ``link0`` is not checked.

* Objects are mocap bodies: :meth:`CollisionWorld.set_object_pose` moves one
  without rebuilding the model. :meth:`CollisionWorld.add_object` (an object
  revealed later) rebuilds it.
* Every object has a disabled twin geom on the hand; :meth:`CollisionWorld.attach`
  places the twin at the grasp's pose in the hand, enables it and disables
  the object's world copy, so a held object is checked against the world.
* :meth:`CollisionWorld.exclude` removes objects from checks (the target at a
  pick pose, where contact is intended).

Example:
    >>> from boxels.scene import ObjectSpec
    >>> box = ObjectSpec("occ0", size=(0.08, 0.08, 0.08), pos=(0.5, 0.0, 0.04))
    >>> world = CollisionWorld([box], table_height=0.0)
    >>> world.check(world.home)        # True: the home posture is collision-free
    True
    >>> with world.context(exclude=["occ0"]):
    ...     world.excluded
    frozenset({'occ0'})
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from boxels.scene import ObjectSpec, Workspace
from planning.errors import PlanningError
from planning.motion.grasps import Grasp

__all__ = [
    "stub_visual_meshes",
    "ARM_JOINTS",
    "PANDA_XML",
    "ROBOT_BIT",
    "Attachment",
    "CollisionError",
    "CollisionWorld",
    "yaw_quat",
]

PANDA_XML = Path(__file__).resolve().parents[2] / "assets" / "panda_mjcf" / "panda.xml"
"""The project's Panda model (see docs/architecture.md, "Shared names")."""
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_joint1", "finger_joint2")
ROBOT_BIT = 1
"""contype bit of robot (and held-object) geoms; world geoms only accept it."""
TWIN_PREFIX = "held:"
DEFAULT_WORKSPACE = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
TABLE_THICKNESS = 0.05
TABLE_BORDER = 0.25
"""How far the table extends beyond the workspace footprint [m]."""
TABLE_NEAR_X = -0.30
"""The table's edge behind the robot [m]: the base stands on the table, as in
``assets/panda_mjcf/scene.xml``; ``link0`` is not checked and ``link1`` stays
above z = 0.12 m, so only links that really dip below the top touch it."""


class CollisionError(PlanningError, ValueError):
    """A collision-world request is malformed (unknown object, bad shape, ...)."""


#: A tetrahedron standing in for a visual mesh (its vertices [m]).
_STUB_MESH = [0.0, 0.0, 0.0, 1e-3, 0.0, 0.0, 0.0, 1e-3, 0.0, 0.0, 0.0, 1e-3]


def stub_visual_meshes(spec: mujoco.MjSpec) -> None:
    """Replace every mesh of ``spec`` by a tiny tetrahedron, before compiling.

    The robot file's meshes are visual only (class ``visual``: contype and
    conaffinity 0, no mass), so planning models never need them; reading and
    compiling 58k faces cost ~100 ms per model. Kinematics and collision
    results are unchanged (the collision geoms are primitives).
    """
    for mesh in spec.meshes:
        mesh.file = ""
        mesh.uservert = _STUB_MESH


def yaw_quat(yaw: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw`` [rad] about world z."""
    return np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])


def _mat_to_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, dtype=float).reshape(9))
    return quat


@dataclass(frozen=True)
class Attachment:
    """A held object's pose in the gripper-site frame.

    Attributes:
        object_name: the held object (must be in the world).
        pos: object centre in the gripper frame [m], shape (3,).
        rot: object orientation in the gripper frame, shape (3, 3).
        finger_gap: distance between the finger pads while holding [m].
    """

    object_name: str
    pos: tuple[float, float, float]
    rot: tuple[tuple[float, float, float], ...]
    finger_gap: float

    @classmethod
    def from_grasp(cls, obj: ObjectSpec, grasp: Grasp) -> Attachment:
        """The attachment that ``grasp`` of ``obj`` produces once closed."""
        if grasp.object_name != obj.name:
            raise CollisionError(
                f"grasp is for {grasp.object_name!r}, not for object {obj.name!r}", grasp
            )
        pos, _ = grasp.object_in_gripper(obj)
        r_wg = grasp.rotation(obj)
        c, s = math.cos(obj.yaw), math.sin(obj.yaw)
        r_wo = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        r_go = r_wg.T @ r_wo
        return cls(
            obj.name,
            tuple(float(v) for v in pos),
            tuple(tuple(float(v) for v in row) for row in r_go),
            grasp.width,
        )


class CollisionWorld:
    """MuJoCo collision model of the Panda among the believed boxes.

    Args:
        objects: believed boxes (detections), each a world obstacle.
        table_height: z of the table top [m].
        workspace: the workspace box; the table covers its footprint plus a
            border, and the area under the robot base.
        robot_xml: the Panda MJCF.
        margin: safety distance [m] between robot (or held object) and the
            world; closer counts as colliding. A few mm keep plans valid
            between the planner's discrete edge checks.

    Attributes:
        model, data: the compiled ``MjModel`` and the reused ``MjData``.
        lower, upper: arm joint limits (7,) [rad].
        home: the ``home`` keyframe's arm configuration (7,) [rad].
    """

    def __init__(
        self,
        objects: Sequence[ObjectSpec] = (),
        table_height: float = 0.0,
        workspace: Workspace | None = None,
        *,
        robot_xml: str | Path = PANDA_XML,
        margin: float = 0.005,
    ):
        if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 0):
            raise CollisionError(f"margin must be a finite number >= 0 m, got {margin!r}", margin)
        if not math.isfinite(table_height):
            raise CollisionError(f"table_height must be finite, got {table_height!r}", table_height)
        self.robot_xml = Path(robot_xml)
        if not self.robot_xml.is_file():
            raise CollisionError(
                f"robot model {str(self.robot_xml)!r} does not exist", str(self.robot_xml)
            )
        self.table_height = float(table_height)
        self.workspace = workspace or DEFAULT_WORKSPACE
        self._margin = float(margin)
        self._compiled_margin = float(margin)
        self._objects: dict[str, ObjectSpec] = {}
        for obj in objects:
            if obj.name in self._objects:
                raise CollisionError(f"duplicate object name {obj.name!r}", obj.name)
            self._objects[obj.name] = obj
        self._attachment: Attachment | None = None
        self._excluded: frozenset[str] = frozenset()
        self._build()

    # -- model construction ----------------------------------------------------
    def _build(self) -> None:
        spec = mujoco.MjSpec.from_file(str(self.robot_xml))
        stub_visual_meshes(spec)
        base_names = {"link0"}
        for body in spec.bodies:
            for geom in body.geoms:
                if geom.contype == 0 and geom.conaffinity == 0:
                    continue
                if body.name in base_names:
                    geom.contype, geom.conaffinity = 0, 0
                else:
                    geom.contype, geom.conaffinity = ROBOT_BIT, 0
                    # Compiled in: the bounding-volume tree of multi-geom bodies
                    # is built with it, so a runtime margin may only be lower.
                    geom.margin = self._compiled_margin
        wb = spec.worldbody
        lo, hi = np.asarray(self.workspace.lo), np.asarray(self.workspace.hi)
        x0 = min(TABLE_NEAR_X, lo[0] - TABLE_BORDER)
        x1 = hi[0] + TABLE_BORDER
        y0, y1 = lo[1] - TABLE_BORDER, hi[1] + TABLE_BORDER
        wb.add_geom(
            name="table",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(x1 - x0) / 2, (y1 - y0) / 2, TABLE_THICKNESS / 2],
            pos=[(x0 + x1) / 2, (y0 + y1) / 2, self.table_height - TABLE_THICKNESS / 2],
            contype=0,
            conaffinity=ROBOT_BIT,
        )
        hand = spec.body("hand")
        if hand is None:
            raise CollisionError(
                f"robot model {self.robot_xml} has no body 'hand'", str(self.robot_xml)
            )
        for obj in self._objects.values():
            body = wb.add_body(
                name=obj.name, mocap=True, pos=list(obj.pos), quat=list(yaw_quat(obj.yaw))
            )
            body.add_geom(
                name=obj.name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=list(obj.half_extents),
                contype=0,
                conaffinity=ROBOT_BIT,
            )
            twin = hand.add_body(name=TWIN_PREFIX + obj.name)
            # Compiled enabled so the body-level filter admits it; disabled at run time below.
            twin.add_geom(
                name=TWIN_PREFIX + obj.name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=list(obj.half_extents),
                contype=ROBOT_BIT,
                conaffinity=0,
                margin=self._compiled_margin,
            )
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._index_model()
        self._apply_margin()
        self._apply_state()

    def _index_model(self) -> None:
        m = self.model
        qadr = []
        for name in ARM_JOINTS:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise CollisionError(f"robot model has no joint {name!r}", name)
            qadr.append(m.jnt_qposadr[jid])
        self._arm_qadr = np.asarray(qadr)
        self._arm_slice = (
            slice(qadr[0], qadr[0] + 7) if qadr == list(range(qadr[0], qadr[0] + 7)) else None
        )
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINTS]
        self.lower = m.jnt_range[jids, 0].copy()
        self.upper = m.jnt_range[jids, 1].copy()
        self._finger_qadr = [
            m.jnt_qposadr[j]
            for j in (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in FINGER_JOINTS)
            if j >= 0
        ]
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        self.home = m.key_qpos[key][self._arm_qadr].copy() if key >= 0 else np.zeros(7)
        self._geom_id = {
            n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in self._objects
        }
        self._twin_geom = {
            n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, TWIN_PREFIX + n)
            for n in self._objects
        }
        self._twin_body = {
            n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, TWIN_PREFIX + n)
            for n in self._objects
        }
        self._mocap = {
            n: m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)]
            for n in self._objects
        }
        self._world_geoms = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table"),
            *self._geom_id.values(),
        ]
        self._hand_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand")
        self._gripper_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "gripper")
        if self._gripper_site < 0:
            raise CollisionError("robot model has no site 'gripper'", str(self.robot_xml))
        # Pose of the gripper site in the hand frame (fixed), from kinematics at qpos0.
        d = self.data
        mujoco.mj_kinematics(m, d)
        r_wh = d.xmat[self._hand_body].reshape(3, 3)
        r_ws = d.site_xmat[self._gripper_site].reshape(3, 3)
        self._site_rot_in_hand = r_wh.T @ r_ws
        self._site_pos_in_hand = r_wh.T @ (
            d.site_xpos[self._gripper_site] - d.xpos[self._hand_body]
        )
        self._open_fingers = 0.04
        self._geom_names = [self._geom_label(g) for g in range(m.ngeom)]

    def _geom_label(self, g: int) -> str:
        name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g)
        if name:
            return name
        body = (
            mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, self.model.geom_bodyid[g])
            or "world"
        )
        return f"{body}/geom{g}"

    def _apply_margin(self) -> None:
        m = self.model
        robot = m.geom_contype == ROBOT_BIT
        m.geom_margin[:] = 0.0
        m.geom_margin[robot] = self._margin
        m.geom_margin[list(self._twin_geom.values())] = self._margin

    def _apply_state(self) -> None:
        m, d = self.model, self.data
        for name, obj in self._objects.items():
            self._write_pose(name, obj.pos, obj.yaw)
            g = self._geom_id[name]
            active = name not in self._excluded and (
                self._attachment is None or self._attachment.object_name != name
            )
            m.geom_conaffinity[g] = ROBOT_BIT if active else 0
            t = self._twin_geom[name]
            m.geom_contype[t] = 0
        gap = self._open_fingers
        if self._attachment is not None:
            att = self._attachment
            t, b = self._twin_geom[att.object_name], self._twin_body[att.object_name]
            rot_go = np.asarray(att.rot)
            m.body_pos[b] = self._site_pos_in_hand + self._site_rot_in_hand @ np.asarray(att.pos)
            m.body_quat[b] = _mat_to_quat(self._site_rot_in_hand @ rot_go)
            m.geom_contype[t] = ROBOT_BIT
            gap = min(self._open_fingers, att.finger_gap / 2.0)
        for adr in self._finger_qadr:
            d.qpos[adr] = gap

    def _write_pose(self, name: str, pos: Sequence[float], yaw: float) -> None:
        mid = self._mocap[name]
        self.data.mocap_pos[mid] = pos
        self.data.mocap_quat[mid] = yaw_quat(yaw)

    # -- belief updates ----------------------------------------------------------
    @property
    def objects(self) -> dict[str, ObjectSpec]:
        """The believed objects with their current poses (a copy)."""
        return dict(self._objects)

    def _require(self, name: str) -> None:
        if name not in self._objects:
            raise CollisionError(
                f"no object {name!r} in the collision world; objects: {sorted(self._objects)}", name
            )

    def set_object_pose(self, name: str, pos: Sequence[float], yaw: float | None = None) -> None:
        """Move an object (e.g. after a place) without rebuilding the model.

        Args:
            name: the object.
            pos: new box centre [m], shape (3,).
            yaw: new yaw [rad]; None keeps the current one.
        """
        self._require(name)
        p = np.asarray(pos, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise CollisionError(f"pos of {name!r} must be 3 finite numbers, got {pos!r}", pos)
        obj = self._objects[name].moved(tuple(p), yaw)
        self._objects[name] = obj
        self._write_pose(name, obj.pos, obj.yaw)

    def add_object(self, obj: ObjectSpec) -> None:
        """Add a newly revealed object (rebuilds the model; state is kept)."""
        if obj.name in self._objects:
            raise CollisionError(
                f"object {obj.name!r} is already in the world; use set_object_pose", obj.name
            )
        self._objects[obj.name] = obj
        self._build()

    def remove_object(self, name: str) -> None:
        """Remove an object (rebuilds the model)."""
        self._require(name)
        if self._attachment is not None and self._attachment.object_name == name:
            raise CollisionError(f"cannot remove {name!r} while it is attached", name)
        del self._objects[name]
        self._excluded = self._excluded - {name}
        self._build()

    # -- query state -------------------------------------------------------------
    @property
    def attachment(self) -> Attachment | None:
        return self._attachment

    @property
    def excluded(self) -> frozenset[str]:
        return self._excluded

    def attach(self, attachment: Attachment | None) -> None:
        """Hold an object (None: hold nothing); its world copy is disabled while held."""
        if attachment is not None:
            self._require(attachment.object_name)
        self._attachment = attachment
        self._apply_state()

    def detach(self, pos: Sequence[float] | None = None, yaw: float | None = None) -> None:
        """Release the held object, optionally at a new pose (its world copy returns)."""
        att = self._attachment
        self._attachment = None
        if att is not None and pos is not None:
            self.set_object_pose(att.object_name, pos, yaw)
        self._apply_state()

    def exclude(self, names: Iterable[str]) -> None:
        """Ignore exactly these objects in checks (replaces the previous set)."""
        names = frozenset(names)
        for n in names:
            self._require(n)
        self._excluded = names
        self._apply_state()

    @contextmanager
    def context(
        self, attachment: Attachment | None = None, exclude: Iterable[str] = ()
    ) -> Iterator[CollisionWorld]:
        """Temporarily hold ``attachment`` and ignore ``exclude``; restores the previous state."""
        prev = (self._attachment, self._excluded)
        try:
            self._attachment = None
            self.exclude(exclude)
            self.attach(attachment)
            yield self
        finally:
            self._attachment, self._excluded = prev
            self._apply_state()

    @contextmanager
    def margin(self, margin: float) -> Iterator[CollisionWorld]:
        """Temporarily use another safety margin [m], at most the one the world was built with."""
        if not (0.0 <= margin <= self._compiled_margin):
            raise CollisionError(
                f"margin must be in [0, {self._compiled_margin}] m (the built-in margin), got {margin!r}",
                margin,
            )
        prev = self._margin
        try:
            self._margin = float(margin)
            self._apply_margin()
            self._apply_state()
            yield self
        finally:
            self._margin = prev
            self._apply_margin()
            self._apply_state()

    # -- checks ----------------------------------------------------------------
    def _collide(self, q: np.ndarray) -> None:
        d = self.data
        if self._arm_slice is not None:
            d.qpos[self._arm_slice] = q
        else:
            d.qpos[self._arm_qadr] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)

    def check(self, q: np.ndarray) -> bool:
        """True when arm configuration ``q`` (7,) [rad] is collision-free.

        Fast path: no input validation (call :meth:`validate` at entry points).
        """
        self._collide(q)
        return self.data.ncon == 0

    def validate(self, q: Sequence[float]) -> np.ndarray:
        """``q`` as a float array (7,), or :class:`CollisionError` saying what is wrong."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (7,) or not np.all(np.isfinite(arr)):
            raise CollisionError(f"an arm configuration is 7 finite angles [rad], got {q!r}", q)
        return arr

    def colliding_pairs(self, q: Sequence[float]) -> list[tuple[str, str]]:
        """Every colliding (robot-or-held geom, world geom) pair at ``q``, sorted."""
        self._collide(self.validate(q))
        d = self.data
        pairs = set()
        for i in range(d.ncon):
            a, b = self._geom_names[d.contact.geom1[i]], self._geom_names[d.contact.geom2[i]]
            g1 = d.contact.geom1[i]
            if self.model.geom_contype[g1] == 0:  # put the robot side first
                a, b = b, a
            pairs.add((a, b))
        return sorted(pairs)

    def held_pose(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray] | None:
        """World centre (3,) [m] and rotation (3, 3) of the held object at ``q`` (None if nothing held)."""
        if self._attachment is None:
            return None
        self.data.qpos[self._arm_qadr] = self.validate(q)
        mujoco.mj_kinematics(self.model, self.data)
        g = self._twin_geom[self._attachment.object_name]
        return self.data.geom_xpos[g].copy(), self.data.geom_xmat[g].reshape(3, 3).copy()

    def colliding_pair(self, q: Sequence[float]) -> tuple[str, str] | None:
        """One colliding pair at ``q`` (the first in sorted order), or None when free."""
        pairs = self.colliding_pairs(q)
        return pairs[0] if pairs else None

    def gripper_pose(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) [m] and rotation (3, 3) of the ``gripper`` site at ``q``."""
        self.data.qpos[self._arm_qadr] = self.validate(q)
        mujoco.mj_kinematics(self.model, self.data)
        s = self._gripper_site
        return self.data.site_xpos[s].copy(), self.data.site_xmat[s].reshape(3, 3).copy()
