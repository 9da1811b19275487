"""Physics goal checks: what decides success versus false success.

Each check reads the backend's physical state (object poses, the held
object, contacts) and returns a :class:`CheckResult` (truthy when it holds)
with the numbers behind the verdict. ``goal_satisfied`` applies a scene's goal
spec; ``final_state`` is the snapshot stored with each episode record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.engines.base import PhysicsBackend
from sim.errors import SimError
from sim.perception.oracle import quat_to_matrix

__all__ = [
    "CheckError",
    "CheckResult",
    "object_bounds",
    "is_holding",
    "is_on",
    "resting",
    "touching_gripper",
    "tower_standing",
    "goal_satisfied",
    "final_state",
    "ON_Z_TOL",
    "ON_XY_MARGIN",
    "UPRIGHT_TOL",
]

ON_Z_TOL = 0.01  # [m] a's bottom within this of b's top
ON_XY_MARGIN = 0.005  # [m] a's centre at least this far inside b's top face
UPRIGHT_TOL = math.radians(10.0)  # an object tilted more than this has toppled
_GRIPPER_BODIES = ("hand", "left_finger", "right_finger")


class CheckError(SimError, ValueError):
    """A check was asked about an unknown object or an unknown goal kind.

    Attributes:
        value: the offending value.
    """


@dataclass(frozen=True)
class CheckResult:
    """Verdict of one check. Truthy when ``ok``; ``reason`` says why not."""

    ok: bool
    reason: str = "ok"
    details: dict = field(default_factory=dict)

    def __bool__(self) -> bool:
        return self.ok


def _known(backend: PhysicsBackend, name: str) -> None:
    if name not in backend.object_names():
        raise CheckError(f"no object named {name!r}; objects: {backend.object_names()}", name)


def object_bounds(backend: PhysicsBackend, name: str) -> tuple[np.ndarray, np.ndarray]:
    """World AABB (lo, hi) [m] of an object's box at its current pose."""
    _known(backend, name)
    pos, quat = backend.object_pose(name)
    half = backend.object_size(name) / 2
    rot = np.abs(quat_to_matrix(quat))
    ext = rot @ half
    return pos - ext, pos + ext


def _tilt(quat) -> float:
    """Angle between the object's nearest-to-vertical axis and world z [rad]."""
    rot = quat_to_matrix(quat)
    return float(math.acos(min(1.0, float(np.max(np.abs(rot[2, :]))))))


def is_holding(
    backend: PhysicsBackend, obj: str, *, min_lift: float = 0.01, max_offset: float = 0.06
) -> CheckResult:
    """``obj`` is the held object, lifted clear of the table, and at the gripper.

    Args:
        min_lift: its lowest point must be this far above the table [m].
        max_offset: its centre must be within this of the grasp site [m].
    """
    _known(backend, obj)
    lo, _ = object_bounds(backend, obj)
    clearance = float(lo[2] - backend.scene.table_height)
    offset = float(np.linalg.norm(backend.object_pose(obj)[0] - backend.gripper_pose()[0]))
    details = {"held": backend.held_object(), "clearance": clearance, "offset": offset}
    if backend.held_object() != obj:
        return CheckResult(False, "not_attached", details)
    if offset > max_offset:
        return CheckResult(False, "not_at_gripper", details)
    if clearance < min_lift:
        return CheckResult(False, "not_lifted", details)
    return CheckResult(True, "ok", details)


def is_on(
    backend: PhysicsBackend,
    a: str,
    b: str,
    *,
    z_tol: float = ON_Z_TOL,
    xy_margin: float = ON_XY_MARGIN,
) -> CheckResult:
    """``a`` rests on ``b``: a's bottom on b's top (within ``z_tol``), a's centre over b's top
    face (at least ``xy_margin`` inside it), a upright, and a not held."""
    _known(backend, a)
    _known(backend, b)
    a_lo, _ = object_bounds(backend, a)
    _, b_hi = object_bounds(backend, b)
    a_pos, a_quat = backend.object_pose(a)
    b_pos, b_quat = backend.object_pose(b)
    gap = float(a_lo[2] - b_hi[2])
    # a's centre in b's frame, against b's half extents
    local = quat_to_matrix(b_quat).T @ (a_pos - b_pos)
    half = backend.object_size(b) / 2
    inside = float(np.min(half[:2] - np.abs(local[:2])))
    tilt = _tilt(a_quat)
    details = {"gap": gap, "inside": inside, "tilt": tilt, "b_tilt": _tilt(b_quat)}
    if backend.held_object() == a:
        return CheckResult(False, "still_held", details)
    if abs(gap) > z_tol:
        return CheckResult(False, "not_touching" if gap > 0 else "below_top", details)
    if inside < xy_margin:
        return CheckResult(False, "off_centre", details)
    if tilt > UPRIGHT_TOL:
        return CheckResult(False, "tilted", details)
    return CheckResult(True, "ok", details)


def resting(backend: PhysicsBackend, obj: str) -> CheckResult:
    """``obj`` is not held, upright, and supported (on the table or on another object)."""
    _known(backend, obj)
    lo, _ = object_bounds(backend, obj)
    tilt = _tilt(backend.object_pose(obj)[1])
    height = float(lo[2] - backend.scene.table_height)
    details = {"tilt": tilt, "bottom_above_table": height}
    if backend.held_object() == obj:
        return CheckResult(False, "still_held", details)
    if tilt > UPRIGHT_TOL:
        return CheckResult(False, "tilted", details)
    if height > 0.005:
        supports = [
            o
            for o in backend.object_names()
            if o != obj and is_on(backend, obj, o, xy_margin=-0.02)
        ]
        details["supports"] = supports
        if not supports:
            return CheckResult(False, "unsupported", details)
    return CheckResult(True, "ok", details)


def touching_gripper(backend: PhysicsBackend, obj: str) -> bool:
    """True when the hand or a finger touches ``obj`` (contacts; geometric fallback)."""
    _known(backend, obj)
    try:
        pairs = backend.contacts()
    except NotImplementedError:
        off = np.linalg.norm(backend.object_pose(obj)[0] - backend.gripper_pose()[0])
        return bool(
            off < 0.02
            and backend.gripper_opening() < float(np.min(backend.object_size(obj)[:2])) + 0.002
        )
    return any(obj in p and (set(p) & set(_GRIPPER_BODIES)) for p in pairs)


def tower_standing(backend: PhysicsBackend, on_pairs, *, settle: float = 0.5) -> CheckResult:
    """Settle, then every ``[top, support]`` pair must hold ``is_on``."""
    pairs = [tuple(p) for p in on_pairs]
    for p in pairs:
        if len(p) != 2:
            raise CheckError(f"on pairs must be [top, support], got {list(p)!r}", list(p))
    if settle > 0:
        backend.settle(settle)
    results = {f"{a}/{b}": is_on(backend, a, b) for a, b in pairs}
    failed = [k for k, r in results.items() if not r]
    details = {k: {"ok": r.ok, "reason": r.reason, **r.details} for k, r in results.items()}
    if failed:
        return CheckResult(False, f"failed: {', '.join(failed)}", details)
    return CheckResult(True, "ok", details)


def goal_satisfied(backend: PhysicsBackend, goal: dict, *, settle: float = 0.5) -> CheckResult:
    """Physically check a scene goal spec (see ``boxels.scene.SceneSpec``).

    holding: ``is_holding(target)``; stack and find-and-tray-stack: every
    ``on`` pair after settling (the tower still stands).

    Raises:
        CheckError: empty or unknown goal kind, or a goal missing its fields.
    """
    kind = goal.get("kind") if isinstance(goal, dict) else None
    if kind == "holding":
        if "target" not in goal:
            raise CheckError(f"holding goal needs 'target', got {goal!r}", goal)
        return is_holding(backend, goal["target"])
    if kind in ("stack", "find-and-tray-stack"):
        if "on" not in goal:
            raise CheckError(f"{kind} goal needs 'on' pairs, got {goal!r}", goal)
        return tower_standing(backend, goal["on"], settle=settle)
    raise CheckError(
        f"unknown goal kind {kind!r}; allowed: holding, stack, find-and-tray-stack", goal
    )


def final_state(backend: PhysicsBackend) -> dict:
    """Snapshot for episode records: objects (name, size, pos, quat), held object,
    gripper (pos, quat, opening), arm configuration and table height. JSON-ready."""
    pos, quat = backend.gripper_pose()
    objects = []
    for name in backend.object_names():
        p, q = backend.object_pose(name)
        objects.append(
            {
                "name": name,
                "size": [float(v) for v in backend.object_size(name)],
                "pos": [float(v) for v in p],
                "quat": [float(v) for v in q],
            }
        )
    return {
        "objects": objects,
        "held": backend.held_object(),
        "gripper": {
            "pos": [float(v) for v in pos],
            "quat": [float(v) for v in quat],
            "opening": float(backend.gripper_opening()),
        },
        "arm_q": [float(v) for v in backend.arm_q()],
        "table_height": float(backend.scene.table_height),
        "backend": backend.name,
    }
