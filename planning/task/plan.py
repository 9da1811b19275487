"""What a task-planner call returns: status, bound actions and their continuous values."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planning.motion.grasps import Grasp
from planning.motion.kinematics import KinSolution
from planning.task.problem import TaskFacts

__all__ = ["PlanStatus", "PlannedAction", "PlanResult"]


class PlanStatus(enum.Enum):
    """Outcome of a planner call."""

    SOLVED = "solved"
    NO_PLAN = "no_plan"  # no plan with the samples available at the highest effort
    TIMED_OUT = "timed_out"
    ERROR = "error"

    @property
    def is_positive(self) -> bool:
        return self is PlanStatus.SOLVED


@dataclass(frozen=True)
class PlannedAction:
    """One action of a bound plan, with its continuous values.

    Attributes:
        name: ``sense``, ``move``, ``pick``, ``place`` or ``stack``.
        args: the PDDL arguments (real names).
        object: the object sensed / picked / placed / stacked (None for move).
        boxel: the boxel sensed, picked from or placed in; for stack the support.
        box: that boxel's world box (lo (3,), hi (3,)) [m], or None for a support.
        q: target arm configuration (7,) [rad] (the move's goal; the approach
            configuration of pick/place/stack).
        trajectory: (N, 7) [rad] waypoints of a move.
        grasp: the grasp of a pick/place/stack.
        solution: the IK record of a pick/place/stack (object pose, contact
            point, exclusions, attachment).
    """

    name: str
    args: tuple[str, ...]
    object: str | None = None
    boxel: str | None = None
    box: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    q: np.ndarray | None = None
    trajectory: np.ndarray | None = None
    grasp: Grasp | None = None
    solution: KinSolution | None = None

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"name": self.name, "args": list(self.args)}
        if self.object is not None:
            d["object"] = self.object
        if self.boxel is not None:
            d["boxel"] = self.boxel
        if self.q is not None:
            d["q"] = [round(float(v), 6) for v in self.q]
        if self.trajectory is not None:
            d["waypoints"] = int(len(self.trajectory))
        return d

    def __str__(self) -> str:
        return f"({self.name} {' '.join(self.args)})"


@dataclass
class PlanResult:
    """Result of one planning request.

    Attributes:
        status: outcome.
        plan: bound actions (empty unless solved).
        planning_time_s: wall time of the request [s].
        fd_time_s: wall time inside Fast Downward calls [s].
        planner_calls: Fast Downward calls made.
        init_facts: true initial facts of each Fast Downward call.
        effort: the highest effort level reached.
        stream_calls: stream name -> evaluations.
        refuted: stream name -> plans Fast Downward found that failed when
            bound, by the stream whose sample failed first (each cost
            another Fast Downward call).
        message: why it failed ('' when solved).
        facts: the final problem with the real facts the plan relies on (for validation).
        views_protected: False when no plan kept every unknown shadow visible
            and this plan may put an object where it blocks one (it stays
            unknown: the agent must clear it again before sensing it).
    """

    status: PlanStatus
    plan: list[PlannedAction] = field(default_factory=list)
    planning_time_s: float = 0.0
    fd_time_s: float = 0.0
    planner_calls: int = 0
    init_facts: list[int] = field(default_factory=list)
    effort: int = 0
    stream_calls: dict[str, int] = field(default_factory=dict)
    refuted: dict[str, int] = field(default_factory=dict)
    message: str = ""
    facts: TaskFacts | None = None
    views_protected: bool = True

    def to_dict(self) -> dict:
        return {
            "status": self.status.value,
            "plan": [a.to_dict() for a in self.plan],
            "planning_time_s": self.planning_time_s,
            "fd_time_s": self.fd_time_s,
            "planner_calls": self.planner_calls,
            "init_facts": list(self.init_facts),
            "effort": self.effort,
            "stream_calls": dict(self.stream_calls),
            "refuted": dict(self.refuted),
            "message": self.message,
            "views_protected": self.views_protected,
        }
