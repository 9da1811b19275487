"""The MuJoCo physics backend: the Panda at the table plus the scene's objects.

Built with :class:`mujoco.MjSpec` from ``assets/panda_mjcf/scene.xml`` (robot,
then scene), then the task: each scene object becomes a body named after it
with one geom of the same name and the object's shape (box, cylinder,
convex mesh; ``boxels.shapes``) (movable objects get a free joint; the tray
is static), plus one inactive weld ``grasp_<name>`` from the hand to every
movable object. ``attach`` switches that weld on at the current relative pose
(the thesis's constraint grasp); ``detach`` switches it off.

Ray casts (``mj_multiRay``) see only geom group 0: the table and the objects.
Images come from :class:`mujoco.Renderer` (``MUJOCO_GL=egl`` by default);
without GL a software depth camera casts one ray per pixel.
"""

from __future__ import annotations

import math
import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from boxels import shapes  # noqa: E402
from boxels.scene import CameraSpec, ObjectSpec, SceneSpec  # noqa: E402
from sim.engines import panda  # noqa: E402
from sim.engines.base import (  # noqa: E402
    CameraImages,
    PhysicsBackend,
    RayHit,
    TrackingReport,
)
from sim.errors import BackendStateError, SimError  # noqa: E402, F401

__all__ = ["MujocoBackend", "camera_xyaxes", "ROLE_COLOURS", "OBJECT_DENSITY"]

OBJECT_DENSITY = 600.0  # [kg/m^3] painted wood: a 5 cm cube weighs 75 g
ROLE_COLOURS = {
    "occluder": (0.85, 0.55, 0.15, 1.0),
    "target": (0.1, 0.75, 0.85, 1.0),
    "hidden": (0.3, 0.45, 0.9, 1.0),
    "visible": (0.9, 0.25, 0.3, 1.0),
    "tray": (0.35, 0.35, 0.4, 1.0),
    "cube": (0.3, 0.7, 0.35, 1.0),
    "distractor": (0.8, 0.25, 0.7, 1.0),
}
_WORLD_GROUPS = np.array([1, 0, 0, 0, 0, 0], np.uint8)  # ray casts: group 0 only
SMOOTHING_WINDOW = 0.1  # [s] moving-average window of the joint reference
_REST_SPEED = 2e-3  # [m/s] and [rad/s]: an object below this is at rest


def camera_xyaxes(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """MJCF ``xyaxes`` (camera right and up vectors, (6,)) for a camera at ``pos`` looking at ``target``."""
    pos, target = np.asarray(pos, float), np.asarray(target, float)
    forward = target - pos
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:  # looking straight down/up: pick +y as image up
        right = np.cross(forward, (0.0, 1.0, 0.0))
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    return np.concatenate([right, cam_up])


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _shape_geom(spec: mujoco.MjSpec, geom, obj: ObjectSpec) -> None:
    """Give ``geom`` the object's true shape: a box, an upright cylinder, or its convex mesh
    (vertices in the body frame, the bounding box centred; MuJoCo takes the mass from the volume)."""
    if obj.shape == "cylinder":
        geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        geom.size = [obj.radius, obj.size[2] / 2, 0.0]
    elif obj.shape == "mesh":
        verts, faces = shapes.local_mesh(obj)
        spec.add_mesh(
            name=f"{obj.name}_mesh",
            uservert=verts.reshape(-1).tolist(),
            userface=faces.reshape(-1).tolist(),
        )
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = f"{obj.name}_mesh"
    else:
        geom.type = mujoco.mjtGeom.mjGEOM_BOX
        geom.size = list(obj.half_extents)


class MujocoBackend(PhysicsBackend):
    """MuJoCo world from a scene spec.

    Args:
        scene: the ground-truth scene.
        timestep: physics step [s].
        grasp: ``"weld"`` (attach welds the object to the hand) or
            ``"friction"`` (attach only records the object: the fingers hold it).
        model_path: the robot+table MJCF to build on.
        software_camera: force the ray-cast depth camera (no GL).
        extra_cameras: more cameras to build in (e.g. an overview for
            pictures); they are not scene cameras, so perception ignores them.
    """

    name = "mujoco"

    def __init__(
        self,
        scene: SceneSpec,
        *,
        timestep: float = 0.002,
        grasp: str = "weld",
        model_path=panda.SCENE_XML,
        software_camera: bool = False,
        extra_cameras: tuple[CameraSpec, ...] = (),
    ) -> None:
        if grasp not in ("weld", "friction"):
            raise BackendStateError(f"grasp must be 'weld' or 'friction', got {grasp!r}", grasp)
        if not timestep > 0:
            raise BackendStateError(f"timestep must be > 0 s, got {timestep!r}", timestep)
        self.scene = scene
        self.grasp_mode = grasp
        self.software_camera = software_camera
        self._cameras = {c.name: c for c in tuple(scene.cameras) + tuple(extra_cameras)}
        spec = panda.load_spec(model_path)
        spec.option.timestep = timestep
        self._add_objects(spec, scene)
        self._add_cameras(spec, tuple(self._cameras.values()))
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._index()
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key("home").id)
        for obj in scene.objects:  # the keyframe holds the spec's object poses; make sure
            if obj.movable:
                adr = self._obj_qpos[obj.name]
                self.data.qpos[adr : adr + 3] = obj.pos
                self.data.qpos[adr + 3 : adr + 7] = _yaw_quat(obj.yaw)
        mujoco.mj_forward(self.model, self.data)
        self._held: str | None = None
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._gl_error: str | None = None

    # -- construction ----------------------------------------------------------------
    @staticmethod
    def _add_objects(spec: mujoco.MjSpec, scene: SceneSpec) -> None:
        for obj in scene.objects:
            body = spec.worldbody.add_body(
                name=obj.name, pos=list(obj.pos), quat=_yaw_quat(obj.yaw)
            )
            if obj.movable:
                body.add_freejoint(name=f"{obj.name}_free")
            geom = body.add_geom(
                name=obj.name,
                rgba=list(ROLE_COLOURS.get(obj.role, (0.6, 0.6, 0.6, 1.0))),
                group=panda.WORLD_GEOM_GROUP,
                friction=[1.0, 0.005, 0.0001],
                condim=4,
            )
            _shape_geom(spec, geom, obj)
            geom.density = OBJECT_DENSITY
            if obj.movable:
                spec.add_equality(
                    type=mujoco.mjtEq.mjEQ_WELD,
                    name=f"grasp_{obj.name}",
                    objtype=mujoco.mjtObj.mjOBJ_BODY,
                    name1="hand",
                    name2=obj.name,
                    active=False,
                    solref=[0.01, 1.0],
                )

    @staticmethod
    def _add_cameras(spec: mujoco.MjSpec, cameras: tuple[CameraSpec, ...]) -> None:
        existing = {c.name: c for c in spec.cameras}
        for cam in cameras:
            mj_cam = existing.get(cam.name) or spec.worldbody.add_camera(name=cam.name)
            mj_cam.pos = list(cam.pos)
            mj_cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
            mj_cam.alt.xyaxes = list(camera_xyaxes(cam.pos, cam.target))
            mj_cam.fovy = cam.fovy

    def _index(self) -> None:
        m = self.model
        self._arm_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in panda.ARM_JOINTS])
        self._arm_dof = np.array([m.jnt_dofadr[m.joint(j).id] for j in panda.ARM_JOINTS])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in panda.FINGER_JOINTS])
        self._finger_dof = np.array([m.jnt_dofadr[m.joint(j).id] for j in panda.FINGER_JOINTS])
        self._arm_act = np.array([m.actuator(a).id for a in panda.ARM_ACTUATORS])
        self._grip_act = m.actuator(panda.GRIPPER_ACTUATOR).id
        self._site = m.site(panda.GRIPPER_SITE).id
        self._hand = m.body("hand").id
        self._robot_bodies = {m.body(b).id for b in panda.LINK_BODIES}
        self._gripper_bodies = {m.body(b).id for b in ("hand", "left_finger", "right_finger")}
        self._robot_mask = np.zeros(m.nbody, bool)
        self._robot_mask[list(self._robot_bodies)] = True
        self._gripper_mask = np.zeros(m.nbody, bool)
        self._gripper_mask[list(self._gripper_bodies)] = True
        self._names = [o.name for o in self.scene.objects]
        self._obj_body = {n: m.body(n).id for n in self._names}
        self._obj_geom = {n: m.geom(n).id for n in self._names}
        self._obj_qpos, self._obj_dof, self._weld = {}, {}, {}
        for o in self.scene.objects:
            if o.movable:
                jid = m.joint(f"{o.name}_free").id
                self._obj_qpos[o.name] = m.jnt_qposadr[jid]
                self._obj_dof[o.name] = m.jnt_dofadr[jid]
                self._weld[o.name] = m.equality(f"grasp_{o.name}").id
        self._geom_label = np.full(m.ngeom, -1, np.int32)
        for i, n in enumerate(self._names):
            self._geom_label[self._obj_geom[n]] = i
        # position servo: force = kp (ctrl - q) - kv qdot, so ctrl = q_ref + (kv / kp) qdot_ref
        self._lag = -m.actuator_biasprm[self._arm_act, 2] / m.actuator_gainprm[self._arm_act, 0]
        self._arm_lo = m.jnt_range[[m.joint(j).id for j in panda.ARM_JOINTS], 0]
        self._arm_hi = m.jnt_range[[m.joint(j).id for j in panda.ARM_JOINTS], 1]

    # -- robot state ---------------------------------------------------------------
    def arm_q(self) -> np.ndarray:
        return self.data.qpos[self._arm_qpos].copy()

    def set_arm_q(self, q: np.ndarray) -> None:
        q = self._check_q(q, "q")
        held_rel = self._held_relative_pose()
        self.data.qpos[self._arm_qpos] = q
        self.data.qvel[self._arm_dof] = 0.0
        self.data.ctrl[self._arm_act] = q
        mujoco.mj_kinematics(self.model, self.data)
        if held_rel is not None:  # carry the held object along with the teleported hand
            self._place_held(*held_rel)
        mujoco.mj_forward(self.model, self.data)

    def gripper_opening(self) -> float:
        return float(self.data.qpos[self._finger_qpos].sum())

    def gripper_pose(self) -> tuple[np.ndarray, np.ndarray]:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[self._site])
        return self.data.site_xpos[self._site].copy(), quat

    # -- motion --------------------------------------------------------------------
    def follow_trajectory(
        self,
        waypoints: np.ndarray,
        *,
        max_joint_speed: float = 1.0,
        settle_time: float = 0.3,
        tolerance: float = 2e-3,
    ) -> TrackingReport:
        """Drive the arm through joint waypoints with the position servos.

        The reference moves linearly between waypoints, each segment timed so
        no joint exceeds ``max_joint_speed``, then is smoothed by a 0.1 s
        moving average (continuous velocity; a corner where the joint velocity
        changes by dv [rad/s] is rounded by at most dv * 0.1 / 8 rad, and the
        motion takes 0.1 s longer); the servos get the reference velocity fed
        forward. After the last waypoint they hold it until the error is
        below ``tolerance`` or ``settle_time`` has passed.

        Args:
            waypoints: (N, 7) joint configurations [rad]; the first may be the
                current configuration.
            max_joint_speed: reference speed limit [rad/s].
            settle_time: longest hold at the end [s].
            tolerance: end error at which the hold stops early [rad].

        Returns:
            TrackingReport: max joint error against the (smoothed) reference and
            final error against the last waypoint [rad], unintended contacts
            (robot or held object against anything else), simulated time [s].

        Raises:
            BackendStateError: bad shape, non-finite values, or a waypoint
                outside the joint limits.
        """
        wp = np.asarray(waypoints, float)
        if wp.ndim != 2 or wp.shape[1] != 7 or len(wp) == 0:
            raise BackendStateError(f"waypoints must have shape (N, 7), got {wp.shape}", wp.shape)
        for i, q in enumerate(wp):
            self._check_q(q, f"waypoints[{i}]")
        if not max_joint_speed > 0:
            raise BackendStateError(
                f"max_joint_speed must be > 0 rad/s, got {max_joint_speed!r}", max_joint_speed
            )
        dt = self.model.opt.timestep
        raw = self._reference(self.arm_q(), wp, max_joint_speed, dt)
        smooth, vel, _ = self._smoothed(raw, dt)
        max_err, t0 = 0.0, self.data.time
        contacts: set[tuple[str, str]] = set()
        for ref, v in zip(smooth, vel, strict=True):
            # feed the reference velocity forward: the servo's damping term then tracks it
            self.data.ctrl[self._arm_act] = ref + self._lag * v
            mujoco.mj_step(self.model, self.data)
            max_err = max(max_err, float(np.max(np.abs(self.data.qpos[self._arm_qpos] - ref))))
            self._collect_contacts(contacts)
        ref_prev = wp[-1]
        self.data.ctrl[self._arm_act] = ref_prev
        hold_steps = max(1, int(round(settle_time / dt)))
        for _ in range(hold_steps):
            mujoco.mj_step(self.model, self.data)
            self._collect_contacts(contacts)
            if float(np.max(np.abs(self.data.qpos[self._arm_qpos] - ref_prev))) < tolerance:
                break
        final = float(np.max(np.abs(self.data.qpos[self._arm_qpos] - ref_prev)))
        return TrackingReport(
            max_error=max(max_err, final),
            final_error=final,
            contacts=tuple(sorted(contacts)),
            duration=float(self.data.time - t0),
        )

    @staticmethod
    def _reference(q0: np.ndarray, wp: np.ndarray, speed: float, dt: float) -> np.ndarray:
        """The planned path sampled every step: straight joint-space segments, each timed so
        no joint exceeds ``speed``. Shape (T, 7)."""
        rows, prev = [q0[None]], q0
        for q_next in wp:
            span = float(np.max(np.abs(q_next - prev)))
            steps = max(1, math.ceil(span / speed / dt))
            frac = np.arange(1, steps + 1)[:, None] / steps
            rows.append(prev + (q_next - prev) * frac)
            prev = q_next
        return np.concatenate(rows)

    @staticmethod
    def _smoothed(raw: np.ndarray, dt: float, window: float = SMOOTHING_WINDOW):
        """Moving average of the reference (start and end held): velocity becomes continuous,
        corners are rounded by at most speed-change x window / 8.

        Returns:
            (smoothed reference, its velocity, the unsmoothed reference on the same clock),
            each (T + window / dt, 7).
        """
        h = max(1, int(round(window / dt / 2)))
        padded = np.concatenate(
            [np.repeat(raw[:1], 2 * h, axis=0), raw, np.repeat(raw[-1:], 2 * h, axis=0)]
        )
        csum = np.cumsum(np.vstack([np.zeros((1, 7)), padded]), axis=0)
        smooth = (csum[2 * h + 1 :] - csum[: -2 * h - 1]) / (2 * h + 1)  # centred on padded[h:-h]
        target = padded[h:-h]
        vel = np.gradient(smooth, dt, axis=0)
        return smooth, vel, target

    def _move_fingers(self, target: float, max_time: float) -> float:
        self.data.ctrl[self._grip_act] = target
        dt = self.model.opt.timestep
        still = 0
        for i in range(int(max_time / dt)):
            mujoco.mj_step(self.model, self.data)
            speed = float(np.abs(self.data.qvel[self._finger_dof]).max())
            still = still + 1 if (i > 10 and speed < 1e-3) else 0
            if still >= 10:
                break
        return self.gripper_opening()

    def open_gripper(self) -> float:
        return self._move_fingers(panda.MAX_OPENING, 1.0)

    def close_gripper(self) -> float:
        return self._move_fingers(0.0, 1.0)

    def attach(self, obj: str) -> None:
        self._check_object(obj)
        if obj not in self._weld:
            raise BackendStateError(
                f"object {obj!r} is fixed and cannot be attached; movable: {sorted(self._weld)}",
                obj,
            )
        if self._held is not None and self._held != obj:
            raise BackendStateError(
                f"already holding {self._held!r}; detach it before attaching {obj!r}", obj
            )
        self._held = obj
        if self.grasp_mode == "friction":
            return
        eid = self._weld[obj]
        rel_pos, rel_quat = self._relative_pose(obj)
        self.model.eq_data[eid][0:3] = 0.0
        self.model.eq_data[eid][3:6] = rel_pos
        self.model.eq_data[eid][6:10] = rel_quat
        self.data.eq_active[eid] = 1

    def detach(self) -> str | None:
        held, self._held = self._held, None
        if held is not None and held in self._weld:
            self.data.eq_active[self._weld[held]] = 0
        return held

    def held_object(self) -> str | None:
        return self._held

    def settle(self, seconds: float = 0.5) -> float:
        """Step with the arm servos holding their targets until objects rest.

        Stops early once every free object has moved slower than 2 mm/s (and
        2 mrad/s) for 50 ms; at least 20 ms are simulated.

        Returns:
            The simulated time spent [s].
        """
        dt = self.model.opt.timestep
        t0 = self.data.time
        calm = 0
        need = max(1, int(0.05 / dt))
        for i in range(max(1, int(seconds / dt))):
            mujoco.mj_step(self.model, self.data)
            calm = calm + 1 if self._objects_at_rest() else 0
            if i * dt >= 0.02 and calm >= need:
                break
        return float(self.data.time - t0)

    def step(self, n: int = 1) -> None:
        """Advance physics ``n`` steps with the current controls."""
        mujoco.mj_step(self.model, self.data, nstep=int(n))

    # -- world state ---------------------------------------------------------------
    def object_names(self) -> list[str]:
        return list(self._names)

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        self._check_object(name)
        b = self._obj_body[name]
        return self.data.xpos[b].copy(), self.data.xquat[b].copy()

    def set_object_pose(self, name: str, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        """Teleport a movable object (position [m], quaternion wxyz), zero its velocity."""
        self._check_object(name)
        if name not in self._obj_qpos:
            raise BackendStateError(
                f"object {name!r} is fixed; movable: {sorted(self._obj_qpos)}", name
            )
        adr, dof = self._obj_qpos[name], self._obj_dof[name]
        quat = np.asarray(quat, float)
        self.data.qpos[adr : adr + 3] = pos
        self.data.qpos[adr + 3 : adr + 7] = quat / np.linalg.norm(quat)
        self.data.qvel[dof : dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def contacts(self) -> list[tuple[str, str]]:
        """Current contact pairs as sorted (name, name); objects by name, the table as ``table``,
        robot parts by body name."""
        pairs = set()
        for c in self.data.contact[: self.data.ncon]:
            pairs.add(tuple(sorted((self._geom_owner(c.geom1), self._geom_owner(c.geom2)))))
        return sorted(pairs)

    def ray_cast(self, origins: np.ndarray, ends: np.ndarray) -> list[RayHit]:
        origins = np.atleast_2d(np.asarray(origins, float))
        ends = np.atleast_2d(np.asarray(ends, float))
        if origins.shape != ends.shape or origins.shape[1] != 3:
            raise BackendStateError(
                f"origins and ends must both be (N, 3), got {origins.shape} and {ends.shape}",
                origins.shape,
            )
        n = len(origins)
        geom = np.full(n, -1, np.int32)
        frac = np.full(n, -1.0)
        # group rays by origin: cameras cast many rays from one point (mj_multiRay)
        keys, inverse = np.unique(origins, axis=0, return_inverse=True)
        for k, pnt in enumerate(keys):
            idx = np.flatnonzero(inverse.reshape(-1) == k)
            vec = np.ascontiguousarray((ends[idx] - pnt).reshape(-1))
            g = np.zeros(len(idx), np.int32)
            d = np.zeros(len(idx))
            mujoco.mj_multiRay(
                self.model, self.data, pnt, vec, _WORLD_GROUPS, 1, -1, g, d, None, len(idx), 1e6
            )
            geom[idx], frac[idx] = g, d
        out = []
        for g, f in zip(geom, frac, strict=True):
            if g < 0 or f < 0 or f > 1.0:
                out.append(RayHit(None, 1.0))
            else:
                out.append(RayHit(self._geom_owner(int(g)), float(f)))
        return out

    # -- images --------------------------------------------------------------------
    def render(self, camera: str, *, rgb: bool = True, segmentation: bool = True) -> CameraImages:
        """RGB (H, W, 3) uint8, depth (H, W) [m, along the optical axis], segmentation (H, W).

        Uses the GL renderer when it works; otherwise (or with
        ``software_camera``) a ray-cast depth camera: depth and segmentation
        of the table and objects, no RGB.
        """
        if camera not in self._cameras:
            raise BackendStateError(
                f"unknown camera {camera!r}; cameras: {sorted(self._cameras)}", camera
            )
        cam = self._cameras[camera]
        if not self.software_camera and self._gl_error is None:
            try:
                return self._render_gl(cam, rgb, segmentation)
            except Exception as exc:  # no GL context here: fall back to rays
                self._gl_error = f"{type(exc).__name__}: {exc}"
        return self.render_software(camera)

    @property
    def gl_error(self) -> str | None:
        """Why GL rendering is unavailable (None while it works)."""
        return self._gl_error

    def _renderer(self, width: int, height: int) -> mujoco.Renderer:
        key = (width, height)
        if key not in self._renderers:
            self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
            self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
            self._renderers[key] = mujoco.Renderer(self.model, height=height, width=width)
        return self._renderers[key]

    def _render_gl(self, cam: CameraSpec, rgb: bool, segmentation: bool) -> CameraImages:
        r = self._renderer(cam.width, cam.height)
        r.update_scene(self.data, camera=cam.name)
        colour = r.render().copy() if rgb else None
        r.enable_depth_rendering()
        r.update_scene(self.data, camera=cam.name)
        depth = r.render().copy()
        r.disable_depth_rendering()
        seg, labels = None, {}
        if segmentation:
            r.enable_segmentation_rendering()
            r.update_scene(self.data, camera=cam.name)
            raw = r.render().copy()
            r.disable_segmentation_rendering()
            ids, types = raw[..., 0], raw[..., 1]
            seg = np.full(ids.shape, -1, np.int32)
            is_geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
            seg[is_geom] = self._geom_label[ids[is_geom]]
            labels = dict(enumerate(self._names))
        return CameraImages(rgb=colour, depth=depth, segmentation=seg, labels=labels)

    def camera_rays(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """Per-pixel unit ray directions (H, W, 3) in the world and the optical axis (3,)."""
        cam = self._cameras[camera]
        xy = camera_xyaxes(cam.pos, cam.target)
        right, up = xy[:3], xy[3:]
        forward = np.cross(up, right)
        t = math.tan(math.radians(cam.fovy) / 2)
        u = (2 * (np.arange(cam.width) + 0.5) / cam.width - 1) * t * cam.width / cam.height
        v = (1 - 2 * (np.arange(cam.height) + 0.5) / cam.height) * t
        uu, vv = np.meshgrid(u, v)
        dirs = uu[..., None] * right + vv[..., None] * up + forward
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        return dirs, forward

    def render_software(self, camera: str, max_range: float = 10.0) -> CameraImages:
        """Depth and segmentation by casting one ray per pixel (no GL needed).

        Depth is along the optical axis [m]; pixels that hit nothing get
        ``inf``. Only the table and objects are seen (geom group 0).
        """
        cam = self._cameras[camera]
        dirs, forward = self.camera_rays(camera)
        flat = dirs.reshape(-1, 3)
        pnt = np.asarray(cam.pos, float)
        vec = np.ascontiguousarray((flat * max_range).reshape(-1))
        n = len(flat)
        g = np.zeros(n, np.int32)
        d = np.zeros(n)
        mujoco.mj_multiRay(
            self.model, self.data, pnt, vec, _WORLD_GROUPS, 1, -1, g, d, None, n, 1e6
        )
        hit = (g >= 0) & (d >= 0)
        dist = np.where(hit, d * max_range, np.inf)
        depth = (dist * (flat @ forward)).reshape(cam.height, cam.width)
        seg = np.full(n, -1, np.int32)
        seg[hit] = self._geom_label[g[hit]]
        return CameraImages(
            rgb=None,
            depth=depth,
            segmentation=seg.reshape(cam.height, cam.width),
            labels=dict(enumerate(self._names)),
        )

    def close(self) -> None:
        for r in self._renderers.values():
            try:
                r.close()
            except Exception:  # noqa: BLE001 - best effort at teardown
                pass
        self._renderers.clear()

    # -- internals -----------------------------------------------------------------
    def _check_q(self, q, what: str) -> np.ndarray:
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise BackendStateError(
                f"{what} must be 7 finite joint angles [rad], got {q.tolist()}", q
            )
        bad = np.flatnonzero((q < self._arm_lo - 1e-6) | (q > self._arm_hi + 1e-6))
        if len(bad):
            j = int(bad[0])
            raise BackendStateError(
                f"{what}: joint{j + 1} = {q[j]:.4f} rad outside its limits [{self._arm_lo[j]}, {self._arm_hi[j]}]",
                q,
            )
        return q

    def _check_object(self, name: str) -> None:
        if name not in self._obj_body:
            raise BackendStateError(f"no object named {name!r}; objects: {self._names}", name)

    def _geom_owner(self, g: int) -> str:
        b = int(self.model.geom_bodyid[g])
        if b == 0:
            return self.model.geom(g).name or "world"
        return self.model.body(b).name

    def _relative_pose(self, obj: str) -> tuple[np.ndarray, np.ndarray]:
        """Pose of ``obj`` in the hand frame (position, quaternion)."""
        h, b = self._hand, self._obj_body[obj]
        rot = self.data.xmat[h].reshape(3, 3)
        rel_pos = rot.T @ (self.data.xpos[b] - self.data.xpos[h])
        inv = np.zeros(4)
        mujoco.mju_negQuat(inv, self.data.xquat[h])
        rel_quat = np.zeros(4)
        mujoco.mju_mulQuat(rel_quat, inv, self.data.xquat[b])
        return rel_pos, rel_quat

    def _held_relative_pose(self):
        if self._held is None or self._held not in self._obj_qpos:
            return None
        return self._relative_pose(self._held)

    def _place_held(self, rel_pos: np.ndarray, rel_quat: np.ndarray) -> None:
        h = self._hand
        rot = self.data.xmat[h].reshape(3, 3)
        pos = self.data.xpos[h] + rot @ rel_pos
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, self.data.xquat[h], rel_quat)
        adr, dof = self._obj_qpos[self._held], self._obj_dof[self._held]
        self.data.qpos[adr : adr + 3] = pos
        self.data.qpos[adr + 3 : adr + 7] = quat
        self.data.qvel[dof : dof + 6] = 0.0

    def _collect_contacts(self, out: set[tuple[str, str]]) -> None:
        """Add the unintended contacts of this step to ``out`` (vectorised: called every step)."""
        n = self.data.ncon
        if n == 0:
            return
        geoms = self.data.contact.geom[:n]  # (n, 2)
        bodies = self.model.geom_bodyid[geoms]  # (n, 2)
        keep = self._robot_mask[bodies].any(axis=1)
        held_body = self._obj_body.get(self._held) if self._held else None
        if held_body is not None:
            held = (bodies == held_body).any(axis=1)
            grasp = held & self._gripper_mask[bodies].any(axis=1)  # the intended grasp
            keep = (keep | held) & ~grasp
        # objects resting on each other or on the table are not reported
        for g1, g2 in geoms[keep]:
            out.add(tuple(sorted((self._geom_owner(int(g1)), self._geom_owner(int(g2))))))

    def _objects_at_rest(self) -> bool:
        for name, dof in self._obj_dof.items():
            if name == self._held:
                continue
            if np.abs(self.data.qvel[dof : dof + 6]).max() > _REST_SPEED:
                return False
        return True
