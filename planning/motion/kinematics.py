"""Where the arm must be to pick, place or stack: the ``compute-kin`` and
``compute-stack-kin`` streams, and the straight descents to contact.

The functions work on plain data (``ObjectSpec``, boxes as ``(lo, hi)``
arrays, grasps) and yield :class:`KinSolution` records: the approach
configuration plus what motion planning must exclude (the target at a pick)
and the attachment the grasp produces. They solve with
:class:`planning.motion.ik.ArmIK`.

* :func:`compute_kin` (object ``o`` in boxel ``b`` with grasp ``g``): a pick
  when ``o``'s centre lies in ``b`` (the object where it is), otherwise a
  place: ``o`` resting on ``b``'s bottom face, centred on its footprint
  first, then (:func:`placement_positions`) at the spot of the cell the arm
  reaches best, when that is elsewhere: a large free cell at the table's far
  edge can have its centre out of reach and most of its floor in reach.
* :func:`compute_stack_kin` (``o`` on ``support`` with ``g``): ``o``'s bottom
  on the support's current top face, centred on it.
* :func:`descent` computes the contact configuration and the straight-line
  descent from the approach, each waypoint seeded from the previous one so
  the arm stays in the branch the planner validated; :func:`lift_path` lifts
  the hand straight up until it is clear.

Example:
    >>> from boxels.scene import ObjectSpec
    >>> from planning.motion.grasps import sample_grasps
    >>> from planning.motion.ik import ArmIK
    >>> ik = ArmIK()
    >>> cube = ObjectSpec("c", size=(0.05, 0.05, 0.05), pos=(0.5, 0.1, 0.025))
    >>> grasp = next(sample_grasps(cube))
    >>> sol = next(compute_kin(ik, cube, grasp, cube.aabb()))
    >>> sol.kind, sol.exclude
    ('pick', frozenset({'c'}))
    >>> d = descent(ik, sol)
    >>> d.ok, d.waypoints.shape[1]
    (True, 7)
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from boxels.scene import ObjectSpec
from planning.motion.collision import Attachment, CollisionWorld
from planning.motion.grasps import Grasp
from planning.motion.ik import ArmIK, IKError

__all__ = [
    "Descent",
    "KinSolution",
    "compute_kin",
    "compute_stack_kin",
    "descent",
    "lift_path",
    "way_out",
    "placement_on_boxel",
    "placement_positions",
    "top_down_in_reach",
    "measure_top_down_reach",
    "REACH_MARGIN_M",
    "REACH_NEAR_MARGIN_M",
    "TOP_DOWN_REACH",
    "placement_on_support",
    "placement_yaw",
]


@dataclass(frozen=True)
class KinSolution:
    """A configuration yielded by ``compute-kin`` / ``compute-stack-kin``.

    Attributes:
        q: arm configuration at the approach pose (7,) [rad]; motions are
            planned to and from it.
        kind: ``"pick"``, ``"place"`` or ``"stack"``.
        object_name: the object grasped or carried.
        grasp: the grasp used.
        object_pos: object centre at the pick/placement [m], shape (3,).
        object_yaw: object yaw at the pick/placement [rad].
        approach_pos: grasp-point position at the approach pose [m], shape (3,).
        contact_pos: grasp-point position at contact [m], shape (3,).
        rotation: gripper rotation (3, 3) for both poses.
        exclude: world objects motion planning must ignore at this
            configuration (the target at a top-grasp pick, whose approach
            pose is right above it; nothing for side grasps, approached from
            beside the target).
        attachment: the held object once this grasp is closed (carried to a
            place/stack configuration; carried away from a pick after it).
        support: the support object of a stack, else None.
        way_in: grasp-point corners from the approach pose to contact [m]
            (top grasps: the two ends of the straight descent; side grasps
            also the corner below the pre-grasp pose or above the placement).
        way_out: corners of the way out after closing (a pick) or releasing
            (a place or stack) [m], or None when it is ``way_in`` reversed.
    """

    q: np.ndarray
    kind: str
    object_name: str
    grasp: Grasp
    object_pos: np.ndarray
    object_yaw: float
    approach_pos: np.ndarray
    contact_pos: np.ndarray
    rotation: np.ndarray
    exclude: frozenset[str]
    attachment: Attachment
    support: str | None = None
    way_in: tuple[np.ndarray, ...] = ()
    way_out: tuple[np.ndarray, ...] | None = None


@dataclass(frozen=True)
class Descent:
    """The straight-line approach-to-contact motion of a grasp.

    Attributes:
        ok: every waypoint solved (and was collision-free when checked).
        contact_q: arm configuration at contact (7,) [rad], None when not ok.
        waypoints: (N, 7) [rad] from the approach configuration to contact
            (reverse it to lift); up to the failure point when not ok.
        reason: why it failed ("" when ok).
        colliding_pair: the colliding (geom, geom) pair when a collision stopped it.
    """

    ok: bool
    contact_q: np.ndarray | None
    waypoints: np.ndarray
    reason: str = ""
    colliding_pair: tuple[str, str] | None = field(default=None)


def placement_on_boxel(
    obj: ObjectSpec, boxel: tuple[Sequence[float], Sequence[float]]
) -> np.ndarray:
    """Centre [m] of ``obj`` centred on a boxel's footprint, resting on its bottom face."""
    lo, hi = (np.asarray(v, dtype=float) for v in boxel)
    if (
        lo.shape != (3,)
        or hi.shape != (3,)
        or np.any(hi < lo)
        or not np.all(np.isfinite(np.r_[lo, hi]))
    ):
        raise IKError(
            f"a boxel is (lo, hi) with 3 finite numbers each and hi >= lo, got {boxel!r}", boxel
        )
    return np.array([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, lo[2] + obj.size[2] / 2.0])


#: Where a top-down grasp point is in reach of the Panda (``assets/panda_mjcf``):
#: rows ``(z, r_min, r_max)`` [m], the height above the base and the horizontal
#: distance from the base's vertical axis between which :meth:`ArmIK.solutions`
#: (default ``IKConfig``) finds a solution. Top-down reach depends on (r, z)
#: only, within joint 1's range (+-166 deg of azimuth): joint 1 turns the arm
#: and joint 7 the fingers to any closing yaw. Measured by bisection to 2 mm
#: at azimuth 0 (:func:`measure_top_down_reach`; a test re-checks rows and
#: heights between rows against the solver).
TOP_DOWN_REACH: tuple[tuple[float, float, float], ...] = (
    (0.000, 0.083, 0.798),
    (0.025, 0.101, 0.801),
    (0.050, 0.218, 0.803),
    (0.075, 0.237, 0.807),
    (0.100, 0.247, 0.807),
    (0.125, 0.250, 0.807),
    (0.150, 0.247, 0.807),
    (0.175, 0.238, 0.805),
    (0.200, 0.228, 0.803),
    (0.225, 0.216, 0.800),
    (0.250, 0.198, 0.796),
    (0.275, 0.175, 0.791),
    (0.300, 0.177, 0.786),
    (0.325, 0.109, 0.779),
    (0.350, 0.095, 0.770),
    (0.375, 0.077, 0.761),
    (0.400, 0.057, 0.752),
    (0.425, 0.033, 0.740),
    (0.450, 0.020, 0.728),
    (0.475, 0.020, 0.715),
    (0.500, 0.020, 0.699),
)
#: [m] slack beyond :data:`TOP_DOWN_REACH`'s ``r_max`` before a target counts as out of
#: reach. Of 900 random targets from 4 mm inside to 16 mm beyond the envelope (heights
#: 0-0.5 m, azimuths +-150 deg, any closing yaw) the solver reached none farther out than
#: 1.2 mm; a target it cannot reach that this lets through costs the lazy search a refuted
#: plan (17 of the 61 refuted plans of a 12-occluder clutter episode at the former 15 mm).
REACH_MARGIN_M = 0.005
#: [m] slack inside :data:`TOP_DOWN_REACH`'s ``r_min`` (the near limit, not re-measured).
REACH_NEAR_MARGIN_M = 0.015
_REACH = np.array(TOP_DOWN_REACH)


def top_down_in_reach(
    position: Sequence[float],
    margin: float = REACH_MARGIN_M,
    near_margin: float = REACH_NEAR_MARGIN_M,
) -> bool:
    """Whether a top-down grasp point (base frame [m]) may be in the arm's reach.

    False only when it lies outside the envelope of the two rows of
    :data:`TOP_DOWN_REACH` around its height (the smaller ``r_min``, the
    larger ``r_max``), widened by ``margin`` outwards and ``near_margin``
    inwards: between rows the reach is not linear (``r_min`` jumps from 0.10
    to 0.22 m between 2.5 and 5 cm). Heights outside the table's range count
    as in reach (nothing is known there, so nothing is refused).
    """
    p = np.asarray(position, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise IKError(f"a grasp point is 3 finite numbers [m], got {position!r}", position)
    x, y, z = (float(v) for v in p)
    if not (_REACH[0, 0] <= z <= _REACH[-1, 0]):
        return True
    r = math.hypot(x, y)
    j = min(int(np.searchsorted(_REACH[:, 0], z, side="right")), len(_REACH) - 1)
    rows = _REACH[max(j - 1, 0) : j + 1]
    return float(rows[:, 1].min()) - near_margin <= r <= float(rows[:, 2].max()) + margin


def measure_top_down_reach(
    ik: ArmIK, heights: Sequence[float], tol: float = 0.002
) -> list[tuple[float, float, float]]:
    """``(z, r_min, r_max)`` rows like :data:`TOP_DOWN_REACH`, measured with ``ik``.

    Bisection at azimuth 0 and the natural closing yaw: ``r_max`` in
    [0.55, 1.0] m, ``r_min`` in [0.02, 0.55] m (0.55 m is in reach at every
    height of the table). About 10 s for 21 heights.
    """

    def ok(r: float, z: float) -> bool:
        pos = [r, 0.0, z]
        return next(ik.solutions(pos, ik.natural_closing_yaw(pos)), None) is not None

    rows = []
    for z in heights:
        lo, hi = 0.55, 1.0  # lo in reach, hi not
        while hi - lo > tol:
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if ok(mid, z) else (lo, mid)
        near, far = 0.02, 0.55  # far in reach
        if ok(near, z):
            far = near
        while far - near > tol:
            mid = (near + far) / 2
            near, far = (near, mid) if ok(mid, z) else (mid, far)
        rows.append((float(z), round(far, 3), round(lo, 3)))
    return rows


#: [m] distance from the arm's base (the world origin) at which a placement is
#: reached best: well inside the Panda's top-down reach (about 0.8 m at table height).
PLACE_REACH_M = 0.6
#: Grid of candidate spots per axis inside a cell for :func:`placement_positions`.
_PLACE_GRID = 9


def placement_positions(
    obj: ObjectSpec, boxel: tuple[Sequence[float], Sequence[float]], yaw: float | None = None
) -> list[np.ndarray]:
    """Where ``obj`` may be set down in a boxel, in the order compute-kin tries them [m].

    First the footprint's centre (:func:`placement_on_boxel`). Then, when it
    is more than 1 cm away, the spot whose distance from the arm's base is
    nearest :data:`PLACE_REACH_M` among a 9 x 9 grid of the centres that keep
    the object's footprint (at ``yaw``, default :func:`placement_yaw` of its
    own) inside the cell; ties go to the spot nearest the cell's centre.
    Every spot rests on the cell's bottom face with the footprint inside the
    cell, so whatever the cell promises (free; not blocking a view, tested on
    the cell's footprint up to the object's top) holds at each.
    """
    centre = placement_on_boxel(obj, boxel)
    lo, hi = (np.asarray(v, dtype=float) for v in boxel)
    yaw = placement_yaw(obj.yaw) if yaw is None else yaw
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    sx, sy = float(obj.size[0]), float(obj.size[1])
    half = 0.5 * np.array([c * sx + s * sy, s * sx + c * sy])
    a = np.minimum(lo[:2] + half, centre[:2])
    b = np.maximum(hi[:2] - half, centre[:2])
    xs, ys = np.meshgrid(np.linspace(a[0], b[0], _PLACE_GRID), np.linspace(a[1], b[1], _PLACE_GRID))
    spots = np.column_stack([xs.ravel(), ys.ravel()])
    off = np.abs(np.hypot(spots[:, 0], spots[:, 1]) - PLACE_REACH_M)
    to_centre = np.hypot(*(spots - centre[:2]).T)
    best = spots[np.lexsort((to_centre, np.round(off, 6)))[0]]
    out = [centre]
    if float(np.hypot(*(best - centre[:2]))) > 0.01:
        out.append(np.array([best[0], best[1], centre[2]]))
    return out


def placement_yaw(yaw: float) -> float:
    """Yaw [rad] at which ``place`` sets an object down: the multiple of pi/2 nearest ``yaw``.

    Square to the table's axes its footprint is its size (or swapped), the
    extents ``boxel_fits`` checks (``Belief.fits`` swaps them for an odd multiple),
    and the wrist turns at most 45 degrees on the way.
    """
    return math.remainder(round(yaw / (math.pi / 2)) * (math.pi / 2), 2 * math.pi)


def placement_on_support(obj: ObjectSpec, support: ObjectSpec) -> tuple[np.ndarray, float]:
    """Centre [m] and yaw [rad] of ``obj`` resting centred on ``support``'s current top face.

    The yaw is the support's face direction (support yaw + k * pi/2) nearest
    the object's current yaw, so the tower stays aligned and the wrist turns least.
    """
    top = support.pos[2] + support.size[2] / 2.0
    k = round((obj.yaw - support.yaw) / (math.pi / 2))
    yaw = math.remainder(support.yaw + k * math.pi / 2, 2 * math.pi)
    return np.array([support.pos[0], support.pos[1], top + obj.size[2] / 2.0]), yaw


def _kin_solutions(
    ik: ArmIK,
    obj: ObjectSpec,
    grasp: Grasp,
    pos: np.ndarray,
    yaw: float,
    kind: str,
    support: str | None,
) -> Iterator[KinSolution]:
    if grasp.object_name != obj.name:
        raise IKError(f"grasp is for {grasp.object_name!r}, not for object {obj.name!r}", grasp)
    placed = obj.moved(tuple(pos), yaw)
    approach = grasp.approach_position(placed)
    contact = grasp.contact_position(placed)
    closing = grasp.closing_yaw(placed)
    rot = grasp.rotation(placed)
    attachment = Attachment.from_grasp(obj, grasp)
    # a top grasp's approach pose is right over the target (motion may graze it); a side
    # grasp's is beside it, so motion planning keeps the target as an obstacle
    exclude = frozenset({obj.name}) if kind == "pick" and grasp.is_top else frozenset()
    if kind == "pick":
        way_in, way_out = grasp.pick_points(placed), grasp.lift_points(placed)
    else:
        way_in, way_out = grasp.place_points(placed), grasp.retreat_points(placed)
    ways = (tuple(way_in), None if way_out is None else tuple(way_out))
    found = ik.solutions(approach, closing) if grasp.is_top else ik.solutions_at(approach, rot)
    for res in found:
        yield KinSolution(
            res.q,
            kind,
            obj.name,
            grasp,
            pos,
            yaw,
            approach,
            contact,
            rot,
            exclude,
            attachment,
            support,
            *ways,
        )


def compute_kin(
    ik: ArmIK,
    obj: ObjectSpec,
    grasp: Grasp,
    boxel: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Iterator[KinSolution]:
    """The ``compute-kin`` stream: approach configurations for ``obj`` at ``boxel``.

    Args:
        ik: the solver.
        obj: the object as believed (current pose).
        grasp: a grasp of ``obj``.
        boxel: ``(lo, hi)`` [m]. When it contains ``obj``'s centre (or is
            None) this is a pick at the current pose; otherwise a place:
            ``obj`` centred on the boxel's footprint, on its bottom face, at
            :func:`placement_yaw` of its current yaw, and then, if elsewhere,
            at the cell's spot best in reach (:func:`placement_positions`).

    Yields:
        distinct :class:`KinSolution` s, one per seed that converges.
    """
    centre = np.asarray(obj.pos, dtype=float)
    if boxel is None:
        kind, pos = "pick", centre
    else:
        lo, hi = (np.asarray(v, dtype=float) for v in boxel)
        if (
            lo.shape == (3,)
            and hi.shape == (3,)
            and np.all(centre >= lo - 1e-6)
            and np.all(centre <= hi + 1e-6)
        ):
            kind, pos = "pick", centre
        else:
            yaw = placement_yaw(obj.yaw)
            lift = np.array([0.0, 0.0, grasp.approach_clearance])
            for pos in placement_positions(obj, boxel, yaw):
                if grasp.is_top and not top_down_in_reach(pos + lift):
                    continue  # no solution there: spare the solver its seeds
                yield from _kin_solutions(ik, obj, grasp, pos, yaw, "place", None)
            return
    yield from _kin_solutions(ik, obj, grasp, pos, obj.yaw, kind, None)


def compute_stack_kin(
    ik: ArmIK, obj: ObjectSpec, support: ObjectSpec, grasp: Grasp
) -> Iterator[KinSolution]:
    """The ``compute-stack-kin`` stream: approach configurations to put ``obj`` on ``support``.

    The end-effector height comes from the support's current top face (as
    believed), so towers of any height place exactly: ``obj``'s bottom rests
    on it, centred, aligned with the support's faces.
    """
    if support.name == obj.name:
        raise IKError(f"an object cannot be stacked on itself ({obj.name!r})", obj.name)
    pos, yaw = placement_on_support(obj, support)
    yield from _kin_solutions(ik, obj, grasp, pos, yaw, "stack", support.name)


def descent(
    ik: ArmIK,
    solution: KinSolution,
    world: CollisionWorld | None = None,
    *,
    step: float = 0.01,
    max_joint_jump: float = 0.25,
) -> Descent:
    """Contact configuration and straight-line descent waypoints of a grasp.

    Each waypoint is solved by IK seeded from the previous one (starting at
    the approach configuration), so the arm stays in the branch the planner
    validated; a joint jump larger than ``max_joint_jump`` [rad] between
    waypoints counts as a branch switch and fails.

    Args:
        ik: the solver.
        solution: the approach configuration to descend from.
        world: when given, waypoints are collision-checked: at a pick the
            target is excluded; at a place/stack the held object is attached
            and the final waypoint (resting on the support) is not checked
            against the world. Checked with zero safety margin.
        step: spacing of the waypoints along the line [m].
        max_joint_jump: largest allowed joint change between waypoints [rad].
    """
    corners = solution.way_in or (solution.approach_pos, solution.contact_pos)
    targets = _line_targets(corners, step)
    n = len(targets)
    waypoints = [solution.q.copy()]
    q = solution.q
    follow = not solution.grasp.is_top  # posture at the previous waypoint (top: home, as before)
    for i, target in enumerate(targets, start=1):
        res = ik.solve(
            target,
            solution.rotation,
            q,
            max_iters=60 if follow else None,
            posture=q if follow else None,
        )
        if not res.success:
            return Descent(
                False,
                None,
                np.array(waypoints),
                f"IK failed {i}/{n} of the way down (error {res.pos_error:.4f} m)",
            )
        if np.max(np.abs(res.q - q)) > max_joint_jump:
            return Descent(
                False, None, np.array(waypoints), f"branch switch {i}/{n} of the way down"
            )
        q = res.q
        waypoints.append(q)
    path = np.array(waypoints)
    if world is not None:
        if solution.kind == "pick":
            ctx = world.context(exclude=solution.exclude | {solution.object_name})
            checked = path
        else:
            ctx = world.context(attachment=solution.attachment, exclude=solution.exclude)
            checked = path[:-1]
        with ctx, world.margin(0.0):
            for k, wq in enumerate(checked):
                if not world.check(wq):
                    pair = world.colliding_pair(wq)
                    return Descent(
                        False, None, path[: k + 1], f"collision at waypoint {k}/{n}", pair
                    )
    return Descent(True, q.copy(), path)


def _line_targets(corners: Sequence[np.ndarray], step: float) -> list[np.ndarray]:
    """Points every <= ``step`` [m] along the polyline through ``corners``, the first corner left out.

    A two-corner polyline gives exactly the straight descent's points.
    """
    out: list[np.ndarray] = []
    for a, c in zip(corners[:-1], corners[1:], strict=True):
        a, c = np.asarray(a, dtype=float), np.asarray(c, dtype=float)
        length = float(np.linalg.norm(c - a))
        if length < 1e-9 and out:
            continue
        n = max(1, math.ceil(length / step))
        out.extend(a + (c - a) * (i / n) for i in range(1, n + 1))
    return out


def way_out(
    ik: ArmIK,
    solution: KinSolution,
    contact_q: Sequence[float],
    *,
    step: float = 0.01,
    max_joint_jump: float = 0.25,
) -> np.ndarray | None:
    """Waypoints (N, 7) [rad] of the way out after closing or releasing, from ``contact_q``.

    A side grasp lifts the object (after a pick) or backs the open hand out
    (after a place) along ``solution.way_out``, ending at the approach pose;
    None when the way out is the descent reversed (top grasps) or IK fails on
    it (the caller then reverses the descent).
    """
    if solution.way_out is None:
        return None
    q = np.asarray(contact_q, dtype=float)
    waypoints = [q.copy()]
    for target in _line_targets(solution.way_out, step):
        res = ik.solve(target, solution.rotation, q, posture=q)
        if not res.success or np.max(np.abs(res.q - q)) > max_joint_jump:
            return None
        q = res.q
        waypoints.append(q)
    return np.array(waypoints[1:]) if len(waypoints) > 1 else None


def lift_path(
    ik: ArmIK,
    q: Sequence[float],
    world: CollisionWorld | None = None,
    *,
    max_lift: float = 0.15,
    step: float = 0.01,
    max_joint_jump: float = 0.25,
) -> np.ndarray | None:
    """Waypoints lifting the gripper straight up from ``q`` until the arm is clear.

    Each waypoint is ``step`` [m] above the previous one, at the same hand
    orientation, solved by IK seeded from the previous waypoint. The path
    ends at the first waypoint that ``world`` finds collision-free (with the
    world's safety margin, as motion planning checks its start); without a
    world, at ``max_lift``.

    This is how the agent gets the arm out of contact it cannot plan from:
    say a released object leaned on the fingers and now overlaps them in the
    belief, so every motion from the current configuration starts in
    collision.

    Args:
        ik: the solver.
        q: the current arm configuration (7,) [rad] (the first waypoint).
        world: collision world in the state to escape from, or None.
        max_lift: highest lift tried [m].
        step: spacing of the waypoints [m].
        max_joint_jump: largest joint change between waypoints [rad] (a
            bigger one is a branch switch: no path).

    Returns:
        ``(N, 7)`` waypoints from ``q``, or None when IK fails, the branch
        switches, or no waypoint up to ``max_lift`` is clear.
    """
    q = np.asarray(q, dtype=float)
    pos, rot = ik.forward(q)
    waypoints = [q.copy()]
    current = q
    for i in range(1, max(1, math.ceil(max_lift / step - 1e-9)) + 1):
        target = pos + np.array([0.0, 0.0, min(i * step, max_lift)])
        res = ik.solve(target, rot, current)
        if not res.success or np.max(np.abs(res.q - current)) > max_joint_jump:
            return None
        current = res.q
        waypoints.append(current.copy())
        if world is not None and world.check(current):
            return np.array(waypoints)
    return np.array(waypoints) if world is None else None
