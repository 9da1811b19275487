"""What an episode of the agent ends with: its exit reason and its report."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

__all__ = ["ExitReason", "ReplanReason", "AgentReport"]


class ExitReason(StrEnum):
    """Why an episode ended: the one list of exit reasons."""

    SUCCESS = "success"
    TIMED_OUT = "timed_out"
    NO_PLAN_FOUND = "no_plan_found"
    SEARCH_EXHAUSTED = "search_exhausted"
    FALSE_SUCCESS = "false_success"
    RELEASE_FAILED = "release_failed"
    ERROR = "error"


class ReplanReason(StrEnum):
    """Why the agent asked the planner again (every planner call after the first has one).

    ``sense_found``: the sought object was found, but later actions relied on
    its assumed pose. ``sense_empty``, ``sense_revealed``, ``sense_occupied``,
    ``sense_blocked``: a look contradicted the optimistic assumption (the
    region was empty, held another object, held only known objects, or could
    not be seen). ``execution_failed``: a primitive failed physically or had no
    straight descent. ``disturbed``: an action moved another known object.
    ``contact_escape``: the arm was lifted out of contact before planning.
    ``unprotected_retry``: the view-protecting call found nothing in time and
    was retried with unprotected places. ``focus_widened``: a call offered only
    the focused shadows found nothing in time; the next call is offered other
    shadows (:mod:`planning.agent.focus`).
    """

    SENSE_FOUND = "sense_found"
    SENSE_EMPTY = "sense_empty"
    SENSE_REVEALED = "sense_revealed"
    SENSE_OCCUPIED = "sense_occupied"
    SENSE_BLOCKED = "sense_blocked"
    EXECUTION_FAILED = "execution_failed"
    DISTURBED = "disturbed"
    CONTACT_ESCAPE = "contact_escape"
    UNPROTECTED_RETRY = "unprotected_retry"
    FOCUS_WIDENED = "focus_widened"


@dataclass
class AgentReport:
    """What the agent did in one episode.

    Attributes:
        exit_reason: why it ended.
        message: the reason in words (the error text for ``error``).
        planning_time_s: wall time inside planner calls [s].
        planner_calls: planner calls made.
        replan_reasons: planner calls after the first, counted by
            :class:`ReplanReason` value (they sum to ``planner_calls - 1``).
        fd_calls: Fast Downward calls inside all planner calls (a failed stream
            makes the lazy search call it again).
        refuted: stream name -> plans of those calls that a stream of that name
            refuted when they were bound (``PlanResult.refuted``, summed).
        counts: boxel counts of the first partition.
        init_facts: grounded initial facts of the first planner call.
        plan: executed actions, in order.
        leaf: leaf size of the first partition [m].
        senses: sense actions executed (the fixed camera).
        looks: look actions executed (the hand camera).
        focused_calls: planner calls offered only the focused shadows.
        repartitions: partitions built after the first.
        events: observations, contradictions and replans, in order.
        final_state: physical snapshot at the end.
    """

    exit_reason: ExitReason = ExitReason.ERROR
    message: str = ""
    planning_time_s: float = 0.0
    planner_calls: int = 0
    replan_reasons: dict[str, int] = field(default_factory=dict)
    fd_calls: int = 0
    refuted: dict[str, int] = field(default_factory=dict)
    counts: dict[str, int] = field(
        default_factory=lambda: {"object": 0, "shadow": 0, "free_space": 0}
    )
    init_facts: int = 0
    plan: list[str] = field(default_factory=list)
    leaf: float | None = None
    senses: int = 0
    looks: int = 0
    focused_calls: int = 0
    repartitions: int = 0
    events: list[str] = field(default_factory=list)
    final_state: dict[str, Any] = field(default_factory=dict)
