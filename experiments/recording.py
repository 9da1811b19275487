"""Rerun recordings of an episode: what the robot saw, believed, planned and did.

Used by ``python -m experiments.episode --rerun FILE.rrd`` and by the
``--rerun-dir`` flag of the protocol CLIs. A :class:`RerunRecorder` is built
on the episode's physics backend and scene, bound to the agent, and called
once per executed step (the agent loop's ``on_step`` hook); it writes one
``.rrd`` file that the Rerun viewer opens (``rerun FILE.rrd``).

Entities (world frame: metres, z up):

- ``world/workspace``, ``world/table``: static boxes.
- ``world/cameras/<name>``: each camera's pose and pinhole, with ``rgb``
  (colour) and ``depth`` (metres along the optical axis) images per step.
- ``world/points/<name>``: each camera's depth image back-projected to
  world points (every 2nd pixel, returns up to 2.5 m), in the image's colours.
- ``world/boxels/{object,shadow,free_space}``: the partition, coloured by kind.
- ``world/belief/{unknown,known_empty,holds}``: the same boxels coloured by
  what the belief says (a shadow still unknown, known empty, holds an object;
  labels name the object).
- ``world/detections``: what perception reports (the agent's known objects);
  ``world/truth``: the simulator's object poses, for comparison.
- ``world/robot/<body>``: the Panda's links ``link0..link7``, ``hand`` and
  the fingers, each a transform (forward kinematics of the measured joints)
  over static visual meshes.
- ``world/commanded/hand_path``: at each motion's step, the path of the
  hand through the joint waypoints the agent commanded (forward kinematics;
  the measured poses are ``world/robot``).
- ``log/actions``, ``log/events``: executed actions and the agent's events
  (plans, sense results, replans) as text.
- ``planner/calls``, ``planner/time_s``, ``planner/call_time_s``: planner
  calls and their times (scalars).

Timelines: ``step`` (0 = the first partition, then one per executed action)
and ``episode_time`` (wall time since the recorder started [s]).

Nothing here reaches the network: the recording goes to a file sink only, no
viewer is spawned, Rerun's OpenTelemetry tracing is switched off
(``TELEMETRY_ENABLED=false``) and the ``rerun`` command-line tool is run with
analytics disabled (:func:`rerun_cli_env`).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from experiments.errors import ExperimentError

__all__ = [
    "RerunMissingError",
    "RerunRecorderError",
    "RerunRecorder",
    "BELIEF_COLOURS",
    "KIND_COLOURS",
    "import_rerun",
    "rerun_cli_env",
    "rerun_cli",
    "check_rerun_path",
    "belief_groups",
    "camera_axes",
    "depth_points",
]

#: Boxel kinds, RGBA 0-255 (object red, shadow grey, free cyan, as in the pictures).
KIND_COLOURS = {
    "object": (230, 40, 40, 200),
    "shadow": (120, 120, 120, 160),
    "free_space": (0, 200, 220, 60),
}
#: Belief of a boxel, RGBA 0-255.
BELIEF_COLOURS = {
    "unknown": (250, 160, 0, 200),  # a shadow not yet observed while something is hidden
    "known_empty": (60, 180, 75, 90),  # no object there, known
    "holds": (145, 30, 180, 220),  # the belief puts an object here (label names it)
}
_INSTALL_HINT = "pip install -e '.[viz]' (or pip install rerun-sdk)"
#: Farthest depth return kept in the point cloud [m] (the table's far edge is ~1.6 m away).
MAX_POINT_DEPTH = 2.5


class RerunRecorderError(ExperimentError):
    """A recording cannot be made as asked (``value``: the offending path or setting)."""


class RerunMissingError(RerunRecorderError, ImportError):
    """rerun-sdk is not installed (``value``: the import error's text)."""


def _switch_off_telemetry() -> None:
    # Rerun's Python tracing bridge only runs with TELEMETRY_ENABLED=true; make sure it never does.
    os.environ["TELEMETRY_ENABLED"] = "false"


def import_rerun() -> Any:
    """The ``rerun`` module, with its telemetry off.

    Raises:
        RerunMissingError: rerun-sdk is missing, with the command that installs it.
    """
    _switch_off_telemetry()
    try:
        import rerun as rr
    except ImportError as exc:
        raise RerunMissingError(
            f"Rerun recordings need rerun-sdk, which is not installed: {_INSTALL_HINT}", str(exc)
        ) from exc
    return rr


def rerun_cli_env() -> dict[str, str]:
    """Environment for running the ``rerun`` command-line tool with analytics off.

    The CLI turns its usage analytics off on continuous-integration machines
    (``CI`` set), without writing an analytics config; we use that switch
    rather than change the user's ``rerun analytics`` setting.
    """
    env = dict(os.environ)
    env["CI"] = "true"
    env["TELEMETRY_ENABLED"] = "false"
    return env


def rerun_cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run ``rerun ARGS...`` (the CLI that ships with rerun-sdk) with analytics off.

    Raises:
        RerunMissingError: no ``rerun`` executable on the PATH.
    """
    exe = shutil.which("rerun")
    if exe is None:
        raise RerunMissingError(f"no 'rerun' command on the PATH: {_INSTALL_HINT}", "rerun")
    return subprocess.run(
        [exe, *args], capture_output=True, text=True, timeout=timeout, env=rerun_cli_env()
    )


def check_rerun_path(path: str | Path) -> Path:
    """The recording file to write, checked before anything runs.

    Raises:
        RerunMissingError: rerun-sdk is missing.
        RerunRecorderError: the name does not end in ``.rrd``, is a directory,
            or its folder cannot be written.
    """
    path = Path(path)
    if path.suffix.lower() != ".rrd":
        raise RerunRecorderError(
            f"recording file {str(path)!r} must end in .rrd (Rerun's recording format)", str(path)
        )
    if path.is_dir():
        raise RerunRecorderError(f"recording file {str(path)!r} is a directory", str(path))
    import_rerun()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path.parent / f".{path.name}.{os.getpid()}.probe", "w"):
            pass
        (path.parent / f".{path.name}.{os.getpid()}.probe").unlink()
    except OSError as exc:
        raise RerunRecorderError(
            f"cannot write in {str(path.parent)!r}: {exc.strerror or exc}", str(path)
        ) from exc
    return path


def belief_groups(belief: Any, partition: Any) -> dict[str, list[tuple[Any, str]]]:
    """Each boxel of ``partition`` with what ``belief`` says about it.

    Returns:
        ``{"unknown": [(boxel, label)], "known_empty": [...], "holds": [...]}``:
        a boxel ``holds`` when the belief places some object there (known at),
        is ``unknown`` when it is a shadow some hidden object may be in
        (``Belief.kif`` unknown), else ``known_empty``. Labels name the object
        or the hidden objects that may be there.
    """
    out: dict[str, list[tuple[Any, str]]] = {"unknown": [], "known_empty": [], "holds": []}
    if belief is None or partition is None:
        return out
    names = list(belief.objects)
    at = {belief.location(n): n for n in names if belief.object(n).pose_known}
    for b in partition.boxels:
        if b.id in at:
            out["holds"].append((b, f"{b.id}: {at[b.id]}"))
            continue
        maybe = [n for n in names if _kif_value(belief, n, b.id) == "unknown"]
        if maybe:
            out["unknown"].append((b, f"{b.id}: {', '.join(maybe)}?"))
        else:
            out["known_empty"].append((b, f"{b.id}: empty"))
    return out


def _kif_value(belief: Any, obj: str, boxel: str) -> str:
    try:
        return str(belief.kif(obj, boxel).value)
    except Exception:  # a boxel the belief does not hold (stale partition)
        return "known-not-at"


def _boxes(boxes: list[tuple[Any, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """Centres and half sizes (N, 3) of (lo, hi) pairs."""
    if not boxes:
        return np.zeros((0, 3)), np.zeros((0, 3))
    lo = np.array([b[0] for b in boxes], float)
    hi = np.array([b[1] for b in boxes], float)
    return (lo + hi) / 2.0, (hi - lo) / 2.0


def camera_axes(cam: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera's right, down and forward unit vectors (3,) in the world (RDF convention)."""
    pos = np.asarray(cam.pos, float)
    fwd = np.asarray(cam.target, float) - pos
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:  # looking straight down
        right = np.array([0.0, -1.0, 0.0])
    right /= np.linalg.norm(right)
    return right, np.cross(fwd, right), fwd


def depth_points(
    cam: Any, depth: np.ndarray, stride: int = 2, max_depth: float = MAX_POINT_DEPTH
) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) [m] of a depth image, and their (row, column) pixels (N, 2).

    Args:
        cam: the ``CameraSpec`` (pinhole: pos, target, fovy [deg], width, height [px]).
        depth: (H, W) depth along the optical axis [m]; non-finite or <= 0 = no return.
        stride: keep every ``stride``-th row and column.
        max_depth: drop returns farther than this [m] (the floor beyond the table, the sky).
    """
    right, down, fwd = camera_axes(cam)
    h, w = depth.shape
    f = 0.5 * h / math.tan(math.radians(cam.fovy) / 2.0)
    rows, cols = np.mgrid[0:h:stride, 0:w:stride]
    d = depth[rows, cols]
    keep = np.isfinite(d) & (d > 0) & (d <= max_depth)
    rows, cols, d = rows[keep], cols[keep], d[keep]
    x = (cols + 0.5 - w / 2.0) / f  # pixel centres, in units of depth
    y = (rows + 0.5 - h / 2.0) / f
    rays = fwd + x[:, None] * right + y[:, None] * down  # (N, 3)
    return np.asarray(cam.pos, float) + d[:, None] * rays, np.stack([rows, cols], axis=1)


def _yaw_quat_xyzw(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)]


class _ArmModel:
    """The project's Panda MJCF: visual meshes per body and forward kinematics.

    Poses come from the measured joints (``arm_q``, ``gripper_opening``) of
    any backend, so MuJoCo and PyBullet episodes record alike.
    """

    def __init__(self) -> None:
        import mujoco

        from sim.engines import panda

        self._mj = mujoco
        self.model = panda.load_model()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.bodies = list(panda.LINK_BODIES)
        self._body_id = {b: m.body(b).id for b in self.bodies}
        self._arm_qpos = [m.jnt_qposadr[m.joint(j).id] for j in panda.ARM_JOINTS]
        self._finger_qpos = [m.jnt_qposadr[m.joint(j).id] for j in panda.FINGER_JOINTS]
        self.visual_group = panda.ROBOT_VISUAL_GROUP

    def table_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre (3,) and half extents (3,) [m] of the model's ``table`` geom."""
        g = self.model.geom("table")
        return self.model.geom_pos[g.id].copy(), self.model.geom_size[g.id].copy()

    def meshes(self, body: str) -> list[tuple[np.ndarray, np.ndarray, tuple[int, ...]]]:
        """Visual meshes of ``body`` in its frame: vertices (V, 3), faces (F, 3), RGBA 0-255."""
        m = self.model
        bid = self._body_id[body]
        out = []
        for g in range(m.ngeom):
            if m.geom_bodyid[g] != bid or m.geom_group[g] != self.visual_group:
                continue
            mesh = m.geom_dataid[g]
            if m.geom_type[g] != self._mj.mjtGeom.mjGEOM_MESH or mesh < 0:
                continue
            v0, nv = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
            f0, nf = m.mesh_faceadr[mesh], m.mesh_facenum[mesh]
            verts = m.mesh_vert[v0 : v0 + nv].astype(float)
            faces = m.mesh_face[f0 : f0 + nf].astype(np.uint32)
            rot = np.zeros(9)
            self._mj.mju_quat2Mat(rot, m.geom_quat[g])
            verts = verts @ rot.reshape(3, 3).T + m.geom_pos[g]  # (V, 3) in the body frame
            mat = m.geom_matid[g]
            rgba = m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g]
            out.append((verts, faces, tuple(int(round(255 * c)) for c in rgba)))
        return out

    def poses(self, q: np.ndarray, opening: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World position (3,) and quaternion wxyz (4,) of every body at joints ``q``."""
        self.data.qpos[self._arm_qpos] = np.asarray(q, float)
        self.data.qpos[self._finger_qpos] = max(0.0, float(opening)) / 2.0
        self._mj.mj_kinematics(self.model, self.data)
        return {
            b: (self.data.xpos[i].copy(), self.data.xquat[i].copy())
            for b, i in self._body_id.items()
        }


class _WatchedWorld:
    """A world whose arm motions are also recorded: the joint paths the agent commands.

    Everything is forwarded to ``world``; ``move``, ``pick``, ``place`` and
    ``stack`` first hand their joint waypoints to the recorder.
    """

    def __init__(self, world: Any, recorder: RerunRecorder):
        self._world = world
        self._recorder = recorder

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def move(self, path: Any) -> Any:
        self._recorder.commanded("move", path)
        return self._world.move(path)

    def pick(self, obj: str, approach: Any, descend: Any) -> Any:
        self._recorder.commanded(f"pick {obj}", approach, descend)
        return self._world.pick(obj, approach, descend)

    def place(self, approach: Any, descend: Any) -> Any:
        self._recorder.commanded("place", approach, descend)
        return self._world.place(approach, descend)

    def stack(self, support: str, approach: Any, descend: Any) -> Any:
        self._recorder.commanded(f"stack on {support}", approach, descend)
        return self._world.stack(support, approach, descend)


class RerunRecorder:
    """Writes one episode to a Rerun ``.rrd`` file, one step per executed action.

    Args:
        backend: the physics backend (camera images, measured joints, true poses).
        scene: the scene spec (workspace, table, cameras).
        path: the ``.rrd`` file (checked by :func:`check_rerun_path`).
        images: log the cameras' colour and depth images at each step.

    Call :meth:`bind` with the agent before it runs (belief, detections,
    events, planner calls are read from it), :meth:`capture` as the step hook,
    and :meth:`close` at the end.
    """

    def __init__(self, backend: Any, scene: Any, path: str | Path, *, images: bool = True):
        self.rr = import_rerun()
        self.path = check_rerun_path(path)
        self.backend = backend
        self.scene = scene
        self.images = images
        self.agent: Any = None
        self.steps = 0
        self._t0 = time.monotonic()
        self._events_seen = 0
        self._calls_seen = 0
        self._planning_seen = 0.0
        self.rec = self.rr.RecordingStream("boxel-tamp", recording_id=str(uuid.uuid4()))
        self.rec.save(str(self.path), default_blueprint=self.blueprint())
        self._arm = _ArmModel()
        self._log_static()

    def blueprint(self) -> Any:
        """The viewer's default layout: the world twice (boxels by kind, by belief), each
        camera's colour and depth, the text log and the planner's times."""
        rrb = self.rr.blueprint
        world = ["+ world/**", "- world/cameras/**"]
        cameras = []
        for cam in self.scene.cameras:
            base = f"world/cameras/{cam.name}"
            cameras += [
                rrb.Spatial2DView(
                    origin=base, contents=[f"+ {base}/rgb"], name=f"{cam.name}: colour"
                ),
                rrb.Spatial2DView(
                    origin=base, contents=[f"+ {base}/depth"], name=f"{cam.name}: depth [m]"
                ),
            ]
        # look at the table from the front left, above the camera
        eye = rrb.EyeControls3D(position=(1.45, -0.75, 0.85), look_target=(0.5, 0.0, 0.1))
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.Spatial3DView(
                        origin="world",
                        contents=[*world, "- world/belief/**"],
                        name="boxels by kind (red object, grey shadow, cyan free)",
                        eye_controls=eye,
                    ),
                    rrb.Spatial3DView(
                        origin="world",
                        contents=[*world, "- world/boxels/**"],
                        name="boxels by belief (orange unknown, green known empty, purple holds)",
                        eye_controls=eye,
                    ),
                ),
                rrb.Vertical(
                    rrb.Horizontal(*cameras)
                    if cameras
                    else rrb.TextDocumentView(origin="log/episode"),
                    rrb.TextLogView(origin="log", name="actions, events, planner calls"),
                    rrb.TimeSeriesView(origin="planner", name="planner calls and times [s]"),
                    row_shares=[2, 3, 2],
                ),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )

    # -- static parts ---------------------------------------------------------------
    def _log_static(self) -> None:
        rr, rec, scene = self.rr, self.rec, self.scene
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        ws = scene.workspace
        c, h = _boxes([(ws.lo, ws.hi)])
        rec.log(
            "world/workspace",
            rr.Boxes3D(
                centers=c,
                half_sizes=h,
                colors=[(200, 200, 200, 255)],
                labels=["workspace"],
                show_labels=False,
            ),
            static=True,
        )
        pos, half = self._arm.table_box()
        top = float(scene.table_height)
        rec.log(
            "world/table",
            rr.Boxes3D(
                centers=[[pos[0], pos[1], top - half[2]]],
                half_sizes=[half],
                colors=[(150, 120, 90, 255)],
                fill_mode="solid",
            ),
            static=True,
        )
        for cam in scene.cameras:
            self._log_camera(cam)
        for body in self._arm.bodies:
            for i, (verts, faces, rgba) in enumerate(self._arm.meshes(body)):
                rec.log(
                    f"world/robot/{body}/visual_{i}",
                    rr.Mesh3D(vertex_positions=verts, triangle_indices=faces, albedo_factor=rgba),
                    static=True,
                )
        goal = dict(scene.goal)
        rec.log(
            "log/episode",
            rr.TextDocument(
                f"goal {goal}\nseed {scene.seed}, difficulty {scene.difficulty}\n"
                f"cameras {[c.name for c in scene.cameras]}"
            ),
            static=True,
        )

    def _log_camera(self, cam: Any) -> None:
        rr = self.rr
        pos = np.asarray(cam.pos, float)
        right, down, fwd = camera_axes(cam)
        # RDF camera frame: x right, y down, z forward (the pinhole's convention)
        rot = np.stack([right, down, fwd], axis=1)  # columns: camera axes in the world
        f = 0.5 * cam.height / math.tan(math.radians(cam.fovy) / 2.0)
        base = f"world/cameras/{cam.name}"
        self.rec.log(base, rr.Transform3D(translation=pos, mat3x3=rot), static=True)
        self.rec.log(
            base,
            rr.Pinhole(
                focal_length=f,
                width=cam.width,
                height=cam.height,
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.15,
            ),
            static=True,
        )

    # -- per step -------------------------------------------------------------------
    def watch(self, world: Any) -> Any:
        """``world`` with its arm motions recorded (hand it to the agent instead)."""
        return _WatchedWorld(world, self)

    def commanded(self, what: str, *paths: Any) -> None:
        """Record the hand's path through the joint waypoints an action is about to follow.

        Logged at the step of that action as ``world/commanded/hand_path``: the
        forward kinematics of the commanded joints (the motion planner's path,
        or a pick's or place's approach and descent), not a measurement.
        """
        qs = [np.atleast_2d(np.asarray(p, float)) for p in paths if p is not None]
        qs = [q for q in qs if q.size]
        if not qs:
            return
        opening = self.backend.gripper_opening()
        points = [self._arm.poses(q, opening)["hand"][0] for q in np.concatenate(qs)]
        self.rec.set_time("step", sequence=self.steps)
        self.rec.set_time("episode_time", duration=time.monotonic() - self._t0)
        self.rec.log(
            "world/commanded/hand_path",
            self.rr.LineStrips3D(
                [np.asarray(points)], colors=[(255, 60, 200, 255)], radii=0.003, labels=[what]
            ),
        )

    def bind(self, agent: Any) -> None:
        """The agent whose belief, detections, events and planner calls are recorded."""
        self.agent = agent

    def capture(self, partition: Any, label: str) -> None:
        """Record the world, the belief and what happened since the last step."""
        rr, rec = self.rr, self.rec
        rec.set_time("step", sequence=self.steps)
        rec.set_time("episode_time", duration=time.monotonic() - self._t0)
        rec.log("log/actions", rr.TextLog(f"step {self.steps}: {label}", level="INFO"))
        self._log_events()
        self._log_planner()
        self._log_arm()
        self._log_objects()
        if partition is not None:
            self._log_partition(partition)
        if self.images:
            for cam in self.scene.cameras:
                self._log_images(cam)
        self.steps += 1

    def _log_events(self) -> None:
        report = getattr(self.agent, "report", None)
        if report is None:
            return
        events = list(report.events)
        for text in events[self._events_seen :]:
            level = "WARN" if ("abandon" in text or "failed" in text) else "INFO"
            self.rec.log("log/events", self.rr.TextLog(text, level=level))
        self._events_seen = len(events)

    def _log_planner(self) -> None:
        report = getattr(self.agent, "report", None)
        if report is None:
            return
        calls, spent = int(report.planner_calls), float(report.planning_time_s)
        if calls != self._calls_seen:
            new = calls - self._calls_seen
            dt = spent - self._planning_seen
            self.rec.log(
                "log/planner",
                self.rr.TextLog(
                    f"planner call(s) {self._calls_seen + 1}-{calls}: {dt:.3f} s"
                    if new > 1
                    else f"planner call {calls}: {dt:.3f} s",
                    level="INFO",
                ),
            )
            self.rec.log("planner/call_time_s", self.rr.Scalars(dt))
        self.rec.log("planner/calls", self.rr.Scalars(calls))
        self.rec.log("planner/time_s", self.rr.Scalars(spent))
        self._calls_seen, self._planning_seen = calls, spent

    def _log_arm(self) -> None:
        poses = self._arm.poses(self.backend.arm_q(), self.backend.gripper_opening())
        for body, (pos, quat) in poses.items():
            w, x, y, z = quat
            self.rec.log(
                f"world/robot/{body}",
                self.rr.Transform3D(translation=pos, quaternion=[x, y, z, w]),
            )

    def _log_objects(self) -> None:
        rr = self.rr
        names, centers, halves, quats = [], [], [], []
        for name in self.backend.object_names():
            pos, quat = self.backend.object_pose(name)
            w, x, y, z = quat
            names.append(name)
            centers.append(pos)
            halves.append(np.asarray(self.backend.object_size(name), float) / 2.0)
            quats.append([x, y, z, w])
        self.rec.log(
            "world/truth",
            rr.Boxes3D(
                centers=centers,
                half_sizes=halves,
                quaternions=quats,
                labels=names,
                colors=[(255, 255, 255, 255)] * len(names),
            ),
        )
        model = getattr(self.agent, "model", None)
        known = dict(getattr(model, "known", {}) or {})
        specs = list(known.values())
        self.rec.log(
            "world/detections",
            rr.Boxes3D(
                centers=[s.pos for s in specs],
                half_sizes=[np.asarray(s.size, float) / 2.0 for s in specs],
                quaternions=[_yaw_quat_xyzw(s.yaw) for s in specs],
                labels=[s.name for s in specs],
                colors=[(255, 220, 0, 255)] * len(specs),
                fill_mode="solid",
            ),
        )

    def _log_partition(self, partition: Any) -> None:
        rr = self.rr
        for kind, colour in KIND_COLOURS.items():
            cells = [b for b in partition.boxels if _kind(b) == kind]
            c, h = _boxes([(b.lo, b.hi) for b in cells])
            self.rec.log(
                f"world/boxels/{kind}",
                rr.Boxes3D(
                    centers=c,
                    half_sizes=h,
                    colors=[colour] * len(cells),
                    labels=[b.id for b in cells],
                    show_labels=False,  # one per boxel would hide the scene; hover shows them
                ),
            )
        belief = getattr(self.agent, "belief", None)
        for state, cells in belief_groups(belief, partition).items():
            c, h = _boxes([(b.lo, b.hi) for b, _ in cells])
            self.rec.log(
                f"world/belief/{state}",
                rr.Boxes3D(
                    centers=c,
                    half_sizes=h,
                    colors=[BELIEF_COLOURS[state]] * len(cells),
                    labels=[text for _, text in cells],
                    show_labels=False,
                    fill_mode="solid" if state == "unknown" else None,
                ),
            )

    def _log_images(self, cam: Any) -> None:
        images = self.backend.render(cam.name, rgb=True, segmentation=False)
        base = f"world/cameras/{cam.name}"
        if images.rgb is not None:
            self.rec.log(f"{base}/rgb", self.rr.Image(np.ascontiguousarray(images.rgb[..., :3])))
        depth = np.asarray(images.depth, np.float32)
        points, pixels = depth_points(cam, depth)
        colours = None
        if images.rgb is not None:
            colours = images.rgb[pixels[:, 0], pixels[:, 1], :3]
        self.rec.log(
            f"world/points/{cam.name}",
            self.rr.Points3D(points, colors=colours, radii=0.002),
        )
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)  # 0 = no return
        self.rec.log(f"{base}/depth", self.rr.DepthImage(depth, meter=1.0))

    def close(self) -> Path:
        """Log how the episode ended, flush and close the file; returns its path."""
        report = getattr(self.agent, "report", None)
        if report is not None:
            self.rec.set_time("step", sequence=self.steps)
            self.rec.set_time("episode_time", duration=time.monotonic() - self._t0)
            self._log_events()
            self._log_planner()
            reason = str(getattr(report.exit_reason, "value", report.exit_reason))
            text = f"episode ended: {reason}" + (f" ({report.message})" if report.message else "")
            level = "INFO" if reason == "success" else "WARN"
            self.rec.log("log/actions", self.rr.TextLog(text, level=level))
        self.rec.flush()
        self.rec.disconnect()
        return self.path


def _kind(boxel: Any) -> str:
    kind = getattr(boxel, "kind", "free_space")
    return str(getattr(kind, "value", kind))
