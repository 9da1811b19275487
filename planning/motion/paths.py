"""Joint-space motion planning with OMPL RRT-Connect: the ``plan-motion`` stream.

:class:`MotionPlanner` plans for any validity test over 7-D joint vectors
(a callable ``q -> bool``, True when ``q`` is collision-free); the stream
function :func:`plan_motion` binds it to a :class:`planning.motion.collision.CollisionWorld`
with the held object and excluded bodies of the query. A query:

1. checks both endpoints (typed failure ``start_in_collision`` /
   ``goal_in_collision`` carrying the colliding pair when known);
2. tries the straight joint-space segment, checked every ``resolution`` rad;
3. otherwise runs RRT-Connect (OMPL 2.x, nanobind bindings) until a time
   budget (``ob.timedPlannerTerminationCondition``; never a float to
   ``solve()``, which starts a watchdog thread) or a budget of validity
   checks ends, with edges checked at ``resolution``;
4. shortens the path with ``PathSimplifier.ropeShortcutPath`` (the full
   ``simplifySolution`` is several times slower for little gain).

Each RRT query re-seeds OMPL's generator and builds fresh OMPL objects, so
the same query gives the same trajectory. OMPL logging is silenced unless
``MotionConfig.quiet`` is False.

Example:
    >>> import numpy as np
    >>> lo, hi = -np.ones(7) * 2.9, np.ones(7) * 2.9
    >>> wall = lambda q: not (-0.3 < q[0] < 0.3 and q[1] < 1.0)   # a wall in C-space
    >>> planner = MotionPlanner(wall, lo, hi)
    >>> res = planner.plan(np.r_[-1.0, np.zeros(6)], np.r_[1.0, np.zeros(6)])
    >>> res.ok, res.direct, res.trajectory.shape[1]
    (True, False, 7)
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from planning.errors import PlanningError

if TYPE_CHECKING:
    from planning.motion.collision import Attachment, CollisionWorld

__all__ = [
    "MotionConfig",
    "MotionError",
    "MotionPlanner",
    "MotionResult",
    "MotionStatus",
    "interpolate_path",
    "path_is_free",
    "plan_motion",
    "START_LIMIT_TOL",
]

#: How far [rad] a start configuration (a measured state) may read past a joint
#: limit before it is an error; within it the start is clipped to the limits.
START_LIMIT_TOL = 1e-2


class MotionError(PlanningError, ValueError):
    """A motion query is malformed (wrong shape, non-finite, outside joint limits)."""


class MotionStatus(enum.Enum):
    """Outcome of a motion query."""

    SUCCESS = "success"
    START_IN_COLLISION = "start_in_collision"
    GOAL_IN_COLLISION = "goal_in_collision"
    NO_PATH = "no_path_within_budget"


@dataclass(frozen=True)
class MotionConfig:
    """Settings of a motion query.

    Attributes:
        resolution: largest joint-space step between collision checks along an
            edge [rad] (Euclidean in 7-D, so no joint moves more per step).
        time_budget: RRT-Connect wall-clock budget [s].
        max_checks: RRT-Connect budget in state-validity checks (the search
            stops at whichever budget ends first; this one makes the outcome
            independent of machine load).
        range: RRT-Connect extension step [rad].
        shortcut: shorten the found path with rope shortcutting.
        try_direct: try the straight segment before searching.
        seed: OMPL random seed for each search (> 0).
        quiet: silence OMPL's console logging.
    """

    resolution: float = 0.05
    time_budget: float = 0.5
    max_checks: int = 30000
    range: float = 0.6
    shortcut: bool = True
    try_direct: bool = True
    seed: int = 1
    quiet: bool = True

    def __post_init__(self) -> None:
        for name in ("resolution", "time_budget", "range"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise MotionError(f"MotionConfig.{name} must be a finite number > 0, got {v!r}", v)
        if (
            isinstance(self.max_checks, bool)
            or not isinstance(self.max_checks, int)
            or self.max_checks <= 0
        ):
            raise MotionError(
                f"MotionConfig.max_checks must be an integer > 0, got {self.max_checks!r}",
                self.max_checks,
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed <= 0:
            raise MotionError(
                f"MotionConfig.seed must be an integer > 0, got {self.seed!r}", self.seed
            )


@dataclass(frozen=True)
class MotionResult:
    """Result of a motion query.

    Attributes:
        status: :class:`MotionStatus`.
        trajectory: waypoints (N, 7) [rad] from start to goal, or None on failure;
            consecutive waypoints are joined by straight joint-space segments.
        time_s: wall-clock time of the query [s].
        direct: True when the straight segment was free (no search run).
        colliding_pair: for an endpoint failure, the colliding (geom, geom)
            names when the checker can tell, else None.
    """

    status: MotionStatus
    trajectory: np.ndarray | None = None
    time_s: float = 0.0
    direct: bool = False
    colliding_pair: tuple[str, str] | None = field(default=None)

    @property
    def ok(self) -> bool:
        return self.status is MotionStatus.SUCCESS

    @property
    def reason(self) -> str:
        """Human-readable outcome."""
        if self.colliding_pair is not None:
            return f"{self.status.value}: {self.colliding_pair[0]} touches {self.colliding_pair[1]}"
        return self.status.value


def interpolate_path(path: np.ndarray, max_step: float) -> np.ndarray:
    """Waypoints densified so consecutive points are at most ``max_step`` apart.

    Args:
        path: waypoints (N, D).
        max_step: largest Euclidean step [rad].

    Returns:
        (M, D) array with M >= N, containing every input waypoint.
    """
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or len(path) == 0:
        raise MotionError(f"path must have shape (N, D) with N >= 1, got {path.shape}", path.shape)
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, math.ceil(np.linalg.norm(b - a) / max_step))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)


def path_is_free(is_valid: Callable[[np.ndarray], bool], path: np.ndarray, max_step: float) -> bool:
    """Whether every point of the densified path passes ``is_valid``."""
    return all(is_valid(q) for q in interpolate_path(path, max_step))


class MotionPlanner:
    """RRT-Connect in a box of joint space for a validity test.

    Args:
        is_valid: ``q (D,) -> bool``, True when q is collision-free. It may
            reuse its argument's memory only during the call.
        lower: lower joint limits (D,) [rad].
        upper: upper joint limits (D,) [rad].
        config: :class:`MotionConfig`.
        explain: optional ``q -> (name, name) | None`` naming a colliding pair,
            used to annotate endpoint failures.
    """

    def __init__(
        self,
        is_valid: Callable[[np.ndarray], bool],
        lower: Sequence[float],
        upper: Sequence[float],
        config: MotionConfig | None = None,
        explain: Callable[[np.ndarray], tuple[str, str] | None] | None = None,
    ):
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        if (
            self.lower.shape != self.upper.shape
            or self.lower.ndim != 1
            or np.any(self.upper <= self.lower)
        ):
            raise MotionError(
                f"joint limits must be 1-D with upper > lower, got {lower} / {upper}",
                (lower, upper),
            )
        self.dim = len(self.lower)
        self.config = config or MotionConfig()
        self.is_valid = is_valid
        self.explain = explain
        if self.config.quiet:
            ou.setLogLevel(ou.LOG_NONE)
        self._buf = np.zeros(self.dim)

    # -- validation -----------------------------------------------------------
    def _as_config(self, q: Sequence[float], what: str, tol: float = 1e-6) -> np.ndarray:
        """``q`` checked (shape, finite, within the limits up to ``tol`` [rad]) and clipped to them."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.dim,):
            raise MotionError(f"{what} must have shape ({self.dim},), got {arr.shape}", q)
        if not np.all(np.isfinite(arr)):
            raise MotionError(f"{what} must be finite, got {arr.tolist()}", q)
        if np.any(arr < self.lower - tol) or np.any(arr > self.upper + tol):
            bad = int(np.argmax((arr < self.lower - tol) | (arr > self.upper + tol)))
            raise MotionError(
                f"{what}[{bad}] = {arr[bad]:.4f} rad lies outside the joint limits "
                f"[{self.lower[bad]:.4f}, {self.upper[bad]:.4f}]",
                q,
            )
        return np.clip(arr, self.lower, self.upper)

    def segment_is_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight segment a-b is free, checked every ``resolution`` rad."""
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / self.config.resolution))
        d = (b - a) / n
        q = self._buf
        for i in range(1, n):
            np.add(a, i * d, out=q)
            if not self.is_valid(q):
                return False
        return True

    # -- planning -------------------------------------------------------------
    def plan(self, start: Sequence[float], goal: Sequence[float]) -> MotionResult:
        """Plan a collision-free path from ``start`` to ``goal``.

        Raises:
            MotionError: an endpoint has the wrong shape, is not finite or
                violates the joint limits.
        """
        t0 = time.perf_counter()
        # the start is a measured state: a joint may read a little past its limit
        # (PyBullet let joint 7 overshoot by under 1e-4 rad); it is clipped back
        qs = self._as_config(start, "start", START_LIMIT_TOL)
        qg = self._as_config(goal, "goal")
        for q, status in (
            (qs, MotionStatus.START_IN_COLLISION),
            (qg, MotionStatus.GOAL_IN_COLLISION),
        ):
            if not self.is_valid(q.copy()):
                pair = self.explain(q) if self.explain is not None else None
                return MotionResult(status, None, time.perf_counter() - t0, False, pair)
        if self.config.try_direct and self.segment_is_free(qs, qg):
            return MotionResult(
                MotionStatus.SUCCESS, np.vstack([qs, qg]), time.perf_counter() - t0, True
            )
        path = self._search(qs, qg)
        status = MotionStatus.SUCCESS if path is not None else MotionStatus.NO_PATH
        return MotionResult(status, path, time.perf_counter() - t0, False)

    def _search(self, qs: np.ndarray, qg: np.ndarray) -> np.ndarray | None:
        cfg = self.config
        # A fresh seed before creating the OMPL objects makes each search reproducible.
        ou.RNG.setSeed(cfg.seed)
        space = ob.RealVectorStateSpace(self.dim)
        bounds = ob.RealVectorBounds(self.dim)
        for i in range(self.dim):
            bounds.setLow(i, float(self.lower[i]))
            bounds.setHigh(i, float(self.upper[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        buf = np.zeros(self.dim)
        dim, is_valid = self.dim, self.is_valid
        checks = [0]
        max_checks = cfg.max_checks

        def valid(state: ob.State) -> bool:
            checks[0] += 1
            for i in range(dim):
                buf[i] = state[i]
            return bool(is_valid(buf))

        def out_of_checks() -> bool:
            return checks[0] >= max_checks

        ss.setStateValidityChecker(valid)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(cfg.resolution / space.getMaximumExtent())
        planner = og.RRTConnect(si)
        planner.setRange(cfg.range)
        ss.setPlanner(planner)
        start, goal = space.allocState(), space.allocState()
        for i in range(self.dim):
            start[i] = float(qs[i])
            goal[i] = float(qg[i])
        ss.setStartAndGoalStates(start, goal)
        ss.setup()
        ptc = ob.plannerOrTerminationCondition(
            ob.timedPlannerTerminationCondition(cfg.time_budget),
            ob.PlannerTerminationCondition(out_of_checks),
        )
        ss.solve(ptc)
        if not ss.haveExactSolutionPath():
            return None
        path = ss.getSolutionPath()
        if cfg.shortcut:
            og.PathSimplifier(si).ropeShortcutPath(path)
        n = path.getStateCount()
        out = np.empty((n, self.dim))
        for k in range(n):
            s = path.getState(k)
            for i in range(self.dim):
                out[k, i] = s[i]
        # Endpoints exactly as given (OMPL copies them, but keep bit-exact values).
        out[0], out[-1] = qs, qg
        return out


def plan_motion(
    world: CollisionWorld,
    start: Sequence[float],
    goal: Sequence[float],
    *,
    attachment: Attachment | None = None,
    exclude: Sequence[str] = (),
    config: MotionConfig | None = None,
) -> MotionResult:
    """The ``plan-motion`` stream: a collision-free arm path between two configurations.

    Args:
        world: the collision model of the belief.
        start: start arm configuration (7,) [rad].
        goal: goal arm configuration (7,) [rad].
        attachment: the held object, if any (checked against the world).
        exclude: world objects ignored for this query (e.g. the pick target).
        config: :class:`MotionConfig`.

    Returns:
        :class:`MotionResult`; ``trajectory`` (N, 7) on success.
    """
    with world.context(attachment=attachment, exclude=exclude):
        planner = MotionPlanner(
            world.check, world.lower, world.upper, config, explain=world.colliding_pair
        )
        return planner.plan(start, goal)
