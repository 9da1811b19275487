"""Execute plan actions on a physics backend: move, pick, place, stack.

IK and motion planning live in ``planning``; these primitives take the joint
waypoints the planner computed and run them with the backend's servos, then
report what physically happened (tracking, unintended contacts, objects
disturbed, whether the grasp or release worked). Collisions are reported,
never recovered from here: the agent decides.

What the planner supplies (all joint waypoints (N, 7) [rad], consecutive
rows close enough that a straight joint-space line between them is safe):

- move: ``path`` from (about) the current configuration to the goal.
- pick (:class:`PickMotion`): ``approach`` from the current configuration to
  the pre-grasp (gripper open, above the object, z-axis down); ``descend``
  from the pre-grasp to the grasp configuration (the grasp site at the grasp
  point, a straight-line Cartesian descent sampled densely; for a side grasp
  the hand points sideways and comes in along its approach axis); ``lift``
  from the grasp back up (default: ``descend`` reversed; a side grasp lifts
  and backs out instead of dragging the object back along the table).
- place / stack (:class:`PlaceMotion`): ``approach`` carrying the object to
  the pre-place pose, ``descend`` to where the object's bottom meets its
  support (ideally 2-5 mm above it: the object drops onto it), ``retreat`` up
  after release (default: ``descend`` reversed).

Sequence: pick = open, approach, descend (slow), check the object is between
the fingers, close, attach, lift, check it is held. place = approach,
descend (slow), detach, open, settle, retreat, check it rests (on its
support, for stack).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim import checks
from sim.engines.base import PhysicsBackend, TrackingReport
from sim.errors import SimError
from sim.perception.oracle import quat_to_matrix

__all__ = [
    "ExecutionError",
    "ExecutionResult",
    "PickMotion",
    "PlaceMotion",
    "ExecutionSpeeds",
    "execute_move",
    "execute_pick",
    "execute_place",
    "execute_stack",
    "grasp_offset",
]

_DISTURB_TOL = 0.01  # [m] an object that moved more than this was disturbed


class ExecutionError(SimError, ValueError):
    """A primitive was called with invalid input (not a physical failure).

    Attributes:
        value: the offending value.
    """


@dataclass(frozen=True)
class ExecutionSpeeds:
    """Reference joint speeds [rad/s] for free motion and for contact phases."""

    travel: float = 1.0
    contact: float = 0.3


@dataclass(frozen=True)
class PickMotion:
    """Joint waypoints of a pick (see the module doc). Arrays (N, 7) [rad]."""

    approach: np.ndarray
    descend: np.ndarray
    lift: np.ndarray | None = None


@dataclass(frozen=True)
class PlaceMotion:
    """Joint waypoints of a place or stack (see the module doc). Arrays (N, 7) [rad]."""

    approach: np.ndarray
    descend: np.ndarray
    retreat: np.ndarray | None = None


@dataclass(frozen=True)
class ExecutionResult:
    """What executing one action did.

    Attributes:
        action: ``move``, ``pick``, ``place`` or ``stack``.
        success: the physical outcome the action promised holds.
        reason: ``ok`` or why not (``missed_grasp``, ``not_between_fingers``,
            ``not_lifted``, ``release_failed``, ``not_on_support``,
            ``not_holding``, ``tracking``).
        obj: the object acted on (None for move).
        tracking: one report per trajectory segment run.
        collisions: unintended contacts seen (sorted name pairs).
        disturbed: other objects that moved more than 1 cm.
        held: the held object afterwards.
        opening: gripper opening afterwards [m].
        details: numbers behind the verdict (e.g. the on() check).
    """

    action: str
    success: bool
    reason: str
    obj: str | None = None
    tracking: tuple[TrackingReport, ...] = ()
    collisions: tuple[tuple[str, str], ...] = ()
    disturbed: tuple[str, ...] = ()
    held: str | None = None
    opening: float = 0.0
    details: dict = field(default_factory=dict)

    @property
    def max_tracking_error(self) -> float:
        return max((r.max_error for r in self.tracking), default=0.0)

    def to_dict(self) -> dict:
        return {
            "action": self.action,
            "success": self.success,
            "reason": self.reason,
            "obj": self.obj,
            "max_tracking_error": self.max_tracking_error,
            "collisions": [list(c) for c in self.collisions],
            "disturbed": list(self.disturbed),
            "held": self.held,
            "opening": self.opening,
            "details": self.details,
        }


# --- helpers -----------------------------------------------------------------------------


def _as_path(path, what: str) -> np.ndarray:
    arr = np.asarray(path, float)
    if arr.ndim != 2 or arr.shape[1] != 7 or len(arr) == 0 or not np.all(np.isfinite(arr)):
        raise ExecutionError(
            f"{what} must be a finite (N, 7) array of joint waypoints [rad], got shape {arr.shape}",
            arr.shape,
        )
    return arr


def _run(
    backend: PhysicsBackend, path: np.ndarray, speed: float, reports: list, contacts: set
) -> TrackingReport:
    start = backend.arm_q()
    lo, hi = getattr(backend, "_arm_lo", None), getattr(backend, "_arm_hi", None)
    if lo is not None and hi is not None:  # the measured state may overshoot a limit by ~1 mrad
        start = np.clip(start, lo, hi)
    report = backend.follow_trajectory(np.vstack([start[None], path]), max_joint_speed=speed)
    reports.append(report)
    contacts.update(report.contacts)
    return report


def _poses(backend: PhysicsBackend) -> dict[str, np.ndarray]:
    return {n: backend.object_pose(n)[0] for n in backend.object_names()}


def _disturbed(before: dict, after: dict, skip: set[str]) -> tuple[str, ...]:
    return tuple(
        sorted(
            n
            for n in before
            if n not in skip and np.linalg.norm(after[n] - before[n]) > _DISTURB_TOL
        )
    )


def _unintended(
    contacts: set, obj: str | None, allow_obj: bool, expected: frozenset[str] = frozenset()
) -> tuple[tuple[str, str], ...]:
    """Drop expected contacts: the acted-on object with the gripper (grasping) and with the
    surfaces in ``expected`` (what it rests on when picked, its support when placed)."""
    gripper = {"hand", "left_finger", "right_finger"}
    out = []
    for a, b in sorted(contacts):
        if allow_obj and obj in (a, b):
            other = b if a == obj else a
            if other in gripper or other in expected:
                continue
        out.append((a, b))
    return tuple(out)


def _resting_on(backend: PhysicsBackend, obj: str) -> frozenset[str]:
    """What ``obj`` rests on now: the table when its bottom is within 5 mm of it, objects it
    is on (``checks.is_on``), and any non-robot contact the backend reports."""
    out = set()
    if checks.object_bounds(backend, obj)[0][2] - backend.scene.table_height < 0.005:
        out.add("table")
    out |= {o for o in backend.object_names() if o != obj and checks.is_on(backend, obj, o)}
    try:
        pairs = backend.contacts()
    except NotImplementedError:
        pairs = []
    robot = {"hand", "left_finger", "right_finger"} | {f"link{i}" for i in range(8)}
    out |= {(b if a == obj else a) for a, b in pairs if obj in (a, b)} - robot
    return frozenset(out)


def grasp_offset(backend: PhysicsBackend, obj: str) -> np.ndarray:
    """The object's centre in the gripper-site frame (3,) [m]: x, y across the fingers' plane, z along the approach."""
    pos, quat = backend.gripper_pose()
    rot = quat_to_matrix(quat)
    return rot.T @ (backend.object_pose(obj)[0] - pos)


def _between_fingers(backend: PhysicsBackend, obj: str) -> tuple[bool, np.ndarray]:
    """Object centre within the finger span (site y, opening/2), under the pads (site z), and
    not off to the side (site x within half the object)."""
    off = grasp_offset(backend, obj)
    size = backend.object_size(obj)
    if _points_down(backend):
        half_min = float(np.min(size[:2])) / 2
        ok = (
            abs(off[1]) < backend.gripper_opening() / 2
            and abs(off[0]) < half_min
            and abs(off[2]) < float(size[2]) / 2 + 0.01
        )
        return bool(ok), off
    # a side grasp: gripper x is about vertical, z horizontal into the object
    rot = quat_to_matrix(backend.gripper_pose()[1])
    vertical = abs(float(rot[2, 0])) * float(size[2]) / 2 + 0.01
    ok = (
        abs(off[1]) < backend.gripper_opening() / 2
        and abs(off[0]) < max(vertical, float(np.min(size[:2])) / 2)
        and abs(off[2]) < float(np.max(size[:2])) / 2 + 0.01
    )
    return bool(ok), off


def _points_down(backend: PhysicsBackend) -> bool:
    """Whether the gripper's approach axis points about straight down (a top grasp)."""
    return float(quat_to_matrix(backend.gripper_pose()[1])[2, 2]) < -0.9


def _grasp_width(backend: PhysicsBackend, obj: str) -> float:
    """The closed finger gap a grasp of ``obj`` should leave [m].

    A box held top-down or from a side: its smaller horizontal side (the one
    that fits); a cylinder: its diameter; a mesh: the gap is its local width,
    unknown here, so only fully closed fingers (< 5 mm) count as a miss.
    """
    spec = backend.scene.object(obj)
    shape = getattr(spec, "shape", "box")
    if shape == "cylinder":
        return 2.0 * float(spec.radius)
    if shape == "mesh":
        return 0.015
    return float(np.min(backend.object_size(obj)[:2]))


# --- primitives -----------------------------------------------------------------------------


def execute_move(
    backend: PhysicsBackend, path, *, speeds: ExecutionSpeeds = ExecutionSpeeds()
) -> ExecutionResult:
    """Follow a free-space (or transfer, when holding) path.

    Returns:
        ExecutionResult with success = the end configuration was reached
        (final tracking error < 0.01 rad) and a held object is still held.
    """
    path = _as_path(path, "path")
    held = backend.held_object()
    before = _poses(backend)
    reports, contacts = [], set()
    report = _run(backend, path, speeds.travel, reports, contacts)
    skip = {held} if held else set()
    disturbed = _disturbed(before, _poses(backend), skip)
    ok, reason = report.final_error < 0.01, "ok"
    if not ok:
        reason = "tracking"
    elif held and not checks.is_holding(backend, held, min_lift=0.0):
        ok, reason = False, "not_holding"
    return ExecutionResult(
        "move",
        ok,
        reason,
        held,
        tuple(reports),
        _unintended(contacts, held, True),
        disturbed,
        backend.held_object(),
        backend.gripper_opening(),
    )


def execute_pick(
    backend: PhysicsBackend,
    obj: str,
    motion: PickMotion,
    *,
    speeds: ExecutionSpeeds = ExecutionSpeeds(),
    min_lift: float = 0.01,
) -> ExecutionResult:
    """Pick ``obj``: open, approach, descend, close, attach, lift; verify it is held.

    Raises:
        ExecutionError: bad waypoints, unknown object, or already holding something.
    """
    if obj not in backend.object_names():
        raise ExecutionError(f"no object named {obj!r}; objects: {backend.object_names()}", obj)
    if backend.held_object() is not None:
        raise ExecutionError(f"cannot pick {obj!r} while holding {backend.held_object()!r}", obj)
    approach = _as_path(motion.approach, "approach")
    descend = _as_path(motion.descend, "descend")
    lift = _as_path(motion.lift if motion.lift is not None else descend[::-1], "lift")
    before = _poses(backend)
    supports = _resting_on(backend, obj)
    reports, contacts = [], set()
    backend.open_gripper()
    _run(backend, approach, speeds.travel, reports, contacts)
    _run(backend, descend, speeds.contact, reports, contacts)

    def result(ok: bool, reason: str, **details) -> ExecutionResult:
        return ExecutionResult(
            "pick",
            ok,
            reason,
            obj,
            tuple(reports),
            _unintended(contacts, obj, True, supports),
            _disturbed(before, _poses(backend), {obj}),
            backend.held_object(),
            backend.gripper_opening(),
            details,
        )

    inside, off = _between_fingers(backend, obj)
    if not inside:
        _run(backend, lift, speeds.contact, reports, contacts)
        return result(False, "not_between_fingers", offset=off.tolist())
    opening = backend.close_gripper()
    width = _grasp_width(backend, obj)
    if opening < width - 0.01:  # fingers closed past the object: they missed it
        backend.open_gripper()
        _run(backend, lift, speeds.contact, reports, contacts)
        return result(False, "missed_grasp", opening=opening, width=width)
    backend.attach(obj)
    _run(backend, lift, speeds.contact, reports, contacts)
    held = checks.is_holding(backend, obj, min_lift=min_lift)
    if not held:
        return result(False, "not_lifted", **held.details)
    return result(True, "ok", opening=opening, offset=off.tolist())


def _release(
    backend: PhysicsBackend,
    action: str,
    motion: PlaceMotion,
    speeds: ExecutionSpeeds,
    support: str | None,
) -> ExecutionResult:
    obj = backend.held_object()
    if obj is None:
        raise ExecutionError(f"{action} needs a held object; the gripper holds nothing", None)
    approach = _as_path(motion.approach, "approach")
    descend = _as_path(motion.descend, "descend")
    retreat = _as_path(motion.retreat if motion.retreat is not None else descend[::-1], "retreat")
    before = _poses(backend)
    reports, contacts = [], set()
    _run(backend, approach, speeds.travel, reports, contacts)
    _run(backend, descend, speeds.contact, reports, contacts)
    backend.detach()
    backend.open_gripper()
    backend.settle(0.5)
    _run(backend, retreat, speeds.contact, reports, contacts)
    backend.settle(0.5)
    skip = {obj} | ({support} if support else set())
    disturbed = _disturbed(before, _poses(backend), skip)
    details: dict = {}
    ok, reason = True, "ok"
    if backend.held_object() is not None or checks.touching_gripper(backend, obj):
        ok, reason = False, "release_failed"
    elif support is not None:
        on = checks.is_on(backend, obj, support)
        details = dict(on.details)
        if not on:
            ok, reason = False, "not_on_support"
    else:
        rest = checks.resting(backend, obj)
        details = dict(rest.details)
        if not rest:
            ok, reason = False, "not_resting"
    expected = frozenset({support} if support else {"table"})
    return ExecutionResult(
        action,
        ok,
        reason,
        obj,
        tuple(reports),
        _unintended(contacts, obj, True, expected),
        disturbed,
        backend.held_object(),
        backend.gripper_opening(),
        details,
    )


def execute_place(
    backend: PhysicsBackend, motion: PlaceMotion, *, speeds: ExecutionSpeeds = ExecutionSpeeds()
) -> ExecutionResult:
    """Place the held object: approach, descend, detach, open, settle, retreat; verify it rests upright."""
    return _release(backend, "place", motion, speeds, None)


def execute_stack(
    backend: PhysicsBackend,
    support: str,
    motion: PlaceMotion,
    *,
    speeds: ExecutionSpeeds = ExecutionSpeeds(),
) -> ExecutionResult:
    """Stack the held object on ``support`` (a cube or the tray); verify ``on(obj, support)``.

    Raises:
        ExecutionError: unknown support or nothing held.
    """
    if support not in backend.object_names():
        raise ExecutionError(
            f"no support named {support!r}; objects: {backend.object_names()}", support
        )
    return _release(backend, "stack", motion, speeds, support)
