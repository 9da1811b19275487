"""Pairing the records of two physics backends on the same seeds, and comparing them.

Pure functions over episode records (no engine runs here): the final-state
divergence of every object, where two executed plans or event logs first
part, and per-goal summaries. :mod:`experiments.backends` runs the episodes
and writes the table and figure.
"""

from __future__ import annotations

import math
import re
import statistics
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from experiments.episodes import GOALS as EPISODE_GOALS

__all__ = [
    "BACKEND_PAIR",
    "PairedEpisode",
    "GoalSummary",
    "PARTING_KINDS",
    "object_poses",
    "quaternion_angle",
    "pose_divergence",
    "first_plan_difference",
    "first_event_difference",
    "parting_kind",
    "pair_records",
    "summarise",
]

BACKEND_PAIR = ("mujoco", "pybullet")
GOALS = EPISODE_GOALS  # the episode goals, in report order


def object_poses(final_state: Mapping[str, Any] | None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Object name -> (position (3,) [m], quaternion (4,) wxyz) from a ``final_state``.

    Accepts ``objects`` as a list of ``{"name", "pos", "quat"}`` dicts or as a
    mapping name -> ``{"pos", "quat"}``; entries without a position are skipped
    and a missing quaternion counts as identity.
    """
    if not isinstance(final_state, Mapping):
        return {}
    objects = final_state.get("objects") or []
    if isinstance(objects, Mapping):
        objects = [{"name": k, **v} for k, v in objects.items() if isinstance(v, Mapping)]
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for obj in objects:
        if not isinstance(obj, Mapping) or "name" not in obj or obj.get("pos") is None:
            continue
        quat = obj.get("quat") or (1.0, 0.0, 0.0, 0.0)
        out[str(obj["name"])] = (np.asarray(obj["pos"], float), np.asarray(quat, float))
    return out


def quaternion_angle(qa: np.ndarray, qb: np.ndarray) -> float:
    """Rotation angle between two unit quaternions (wxyz) [rad], sign-invariant."""
    na, nb = np.linalg.norm(qa), np.linalg.norm(qb)
    if na == 0 or nb == 0:
        return float("nan")
    qa, qb = qa / na, qb / nb
    chord = min(float(np.linalg.norm(qa - qb)), float(np.linalg.norm(qa + qb)))
    return 4.0 * math.asin(min(1.0, chord / 2.0))  # chord form: exact near zero, unlike acos


def pose_divergence(
    state_a: Mapping[str, Any] | None, state_b: Mapping[str, Any] | None
) -> dict[str, dict]:
    """Per-object final pose difference between two final states.

    Returns:
        name -> ``{"pos_m": distance [m], "angle_rad": rotation angle [rad]}``
        for every object present in both states (sorted by name).
    """
    a, b = object_poses(state_a), object_poses(state_b)
    out = {}
    for name in sorted(set(a) & set(b)):
        (pa, qa), (pb, qb) = a[name], b[name]
        out[name] = {"pos_m": float(np.linalg.norm(pa - pb)), "angle_rad": quaternion_angle(qa, qb)}
    return out


def first_plan_difference(plan_a: Sequence[str], plan_b: Sequence[str]) -> int | None:
    """Index of the first executed action where two plans differ; None when identical."""
    for i, (x, y) in enumerate(zip(plan_a, plan_b, strict=False)):
        if x != y:
            return i
    return None if len(plan_a) == len(plan_b) else min(len(plan_a), len(plan_b))


_EVENT_TIME = re.compile(r"^\[[0-9.]+s\]\s*")


def first_event_difference(
    events_a: Sequence[str], events_b: Sequence[str]
) -> tuple[str, str] | None:
    """The first pair of agent log lines that differ (timestamps and tracebacks ignored).

    This is where two runs of the same seed parted: e.g. a contact that moved a
    cube on one engine only. Returns None when the logs agree; a missing line
    is ``""``.
    """

    def clean(events: Sequence[str]) -> list[str]:
        lines = [_EVENT_TIME.sub("", str(e)).strip() for e in events]
        return [line for line in lines if line and not line.startswith("Traceback")]

    a, b = clean(events_a), clean(events_b)
    for x, y in zip(a, b, strict=False):
        if x != y:
            return x, y
    if len(a) != len(b):
        n = min(len(a), len(b))
        return (a[n] if len(a) > n else ""), (b[n] if len(b) > n else "")
    return None


PARTING_KINDS = {
    "initial partition": "the first partition differs while the detections agree",
    "partition after motion": "a later partition differs (object poses differ by a fraction of a mm)",
    "disturbance": "an action disturbed an object (> 1 cm) on one engine only",
    "contacts": "the contacts reported during an action differ",
    "sensing": "a sense result differs (visible fraction, blocked or empty)",
    "replan": "one engine replanned where the other went on",
    "plan": "a plan differs (sample numbering or choice)",
    "other": "another log line differs",
}


def parting_kind(lines: tuple[str, str] | None) -> str | None:
    """Classify the first differing pair of agent log lines (see :data:`PARTING_KINDS`)."""
    if lines is None:
        return None
    both = " | ".join(lines)
    if "partition (initial)" in both:
        return "initial partition"
    if "disturbed" in both:
        return "disturbance"
    if "partition (" in both:
        return "partition after motion"
    if "contacts during" in both:
        return "contacts"
    if "replanning" in both or "abandoning" in both:
        return "replan"
    if any(x.startswith("sense ") for x in lines):
        return "sensing"
    if any(x.startswith("plan ") for x in lines):
        return "plan"
    return "other"


@dataclass
class PairedEpisode:
    """One seed run on both backends.

    Attributes:
        goal, difficulty, seed, variant: the cell.
        success: backend -> success.
        exit_reason: backend -> exit reason.
        message: backend -> the episode's closing message.
        planning_time_s, wall_time_s: backend -> seconds (None when unknown).
        plan_length: backend -> executed actions.
        same_plan: the executed plans are identical.
        first_plan_difference: index of the first differing action (None = same).
        first_event_difference: the first differing agent log lines (a, b), or None.
        divergence: object -> {"pos_m", "angle_rad"} between final states.
        max_divergence_m: largest object position difference [m] (None = no objects).
    """

    goal: str
    difficulty: int
    seed: int
    variant: str
    success: dict[str, bool] = field(default_factory=dict)
    exit_reason: dict[str, str] = field(default_factory=dict)
    message: dict[str, str] = field(default_factory=dict)
    planning_time_s: dict[str, float | None] = field(default_factory=dict)
    wall_time_s: dict[str, float | None] = field(default_factory=dict)
    plan_length: dict[str, int] = field(default_factory=dict)
    same_plan: bool = False
    first_plan_difference: int | None = None
    first_event_difference: tuple[str, str] | None = None
    divergence: dict[str, dict] = field(default_factory=dict)
    max_divergence_m: float | None = None

    @property
    def agree(self) -> bool:
        """Both backends reached the same success verdict."""
        return len(set(self.success.values())) == 1

    @property
    def parting(self) -> str | None:
        """Why the two runs parted (a :data:`PARTING_KINDS` key), None when they did not."""
        return parting_kind(self.first_event_difference)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["agree"] = self.agree
        out["parting"] = self.parting
        return out


def pair_records(
    records: Iterable[Mapping[str, Any]], backends: Sequence[str] = BACKEND_PAIR
) -> list[PairedEpisode]:
    """Pair records of the same (goal, variant, difficulty, seed) across backends.

    The latest record of each (cell, backend) wins (resumed runs append).
    Seeds missing a backend are left out. Sorted by goal, difficulty, seed.
    """
    latest: dict[tuple, Mapping[str, Any]] = {}
    for r in records:
        key = (
            r["goal"],
            r.get("variant", "semantic"),
            int(r["difficulty"]),
            int(r["seed"]),
            r.get("backend", "mujoco"),
        )
        latest[key] = r
    pairs = []
    cells = sorted(
        {k[:4] for k in latest}, key=lambda k: (GOALS.index(k[0]) if k[0] in GOALS else 99, *k[1:])
    )
    for goal, variant, difficulty, seed in cells:
        recs = {b: latest.get((goal, variant, difficulty, seed, b)) for b in backends}
        if any(r is None for r in recs.values()):
            continue
        p = PairedEpisode(goal=goal, difficulty=difficulty, seed=seed, variant=variant)
        for b, r in recs.items():
            p.success[b] = bool(r.get("success"))
            p.exit_reason[b] = str(r.get("exit_reason"))
            p.message[b] = str(r.get("message") or "")
            p.planning_time_s[b] = r.get("planning_time_s")
            p.wall_time_s[b] = r.get("wall_time_s")
            p.plan_length[b] = len(r.get("plan") or [])
        a, b = (recs[x] for x in backends[:2])
        p.first_plan_difference = first_plan_difference(a.get("plan") or [], b.get("plan") or [])
        p.same_plan = p.first_plan_difference is None
        p.first_event_difference = first_event_difference(
            a.get("events") or [], b.get("events") or []
        )
        p.divergence = pose_divergence(a.get("final_state"), b.get("final_state"))
        if p.divergence:
            p.max_divergence_m = max(d["pos_m"] for d in p.divergence.values())
        pairs.append(p)
    return pairs


def _mean(values: Iterable[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return statistics.fmean(vals) if vals else None


def _median(values: Iterable[float | None]) -> float | None:
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return statistics.median(vals) if vals else None


@dataclass
class GoalSummary:
    """Aggregate of the paired episodes of one goal (or ``all``).

    Attributes:
        goal: goal name or ``all``.
        episodes: paired seeds.
        successes: backend -> successful episodes.
        exit_reasons: backend -> {exit reason: count}.
        mean_planning_s, mean_wall_s: backend -> mean seconds over all episodes.
        agreements: seeds with the same success verdict on both backends.
        same_plans: seeds whose executed plans are identical.
        median_divergence_m: median over seeds of the largest object position
            difference [m]; None without final states.
        max_divergence_m: largest object position difference of any seed [m].
    """

    goal: str
    episodes: int
    successes: dict[str, int]
    exit_reasons: dict[str, dict[str, int]]
    mean_planning_s: dict[str, float | None]
    mean_wall_s: dict[str, float | None]
    agreements: int
    same_plans: int
    median_divergence_m: float | None
    max_divergence_m: float | None

    def rate(self, backend: str) -> float:
        """Success rate of a backend [%]."""
        return 100.0 * self.successes[backend] / self.episodes if self.episodes else float("nan")


def summarise(
    pairs: Sequence[PairedEpisode], backends: Sequence[str] = BACKEND_PAIR
) -> list[GoalSummary]:
    """One :class:`GoalSummary` per goal present, then ``all``."""
    goals = [g for g in GOALS if any(p.goal == g for p in pairs)]
    goals += sorted({p.goal for p in pairs} - set(goals))
    out = []
    for goal in [*goals, "all"] if pairs else []:
        sel = [p for p in pairs if goal == "all" or p.goal == goal]
        divs = [p.max_divergence_m for p in sel if p.max_divergence_m is not None]
        out.append(
            GoalSummary(
                goal=goal,
                episodes=len(sel),
                successes={b: sum(p.success[b] for p in sel) for b in backends},
                exit_reasons={b: dict(Counter(p.exit_reason[b] for p in sel)) for b in backends},
                mean_planning_s={b: _mean(p.planning_time_s[b] for p in sel) for b in backends},
                mean_wall_s={b: _mean(p.wall_time_s[b] for p in sel) for b in backends},
                agreements=sum(p.agree for p in sel),
                same_plans=sum(p.same_plan for p in sel),
                median_divergence_m=_median(divs),
                max_divergence_m=max(divs) if divs else None,
            )
        )
    return out
