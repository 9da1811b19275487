"""Numbers of a set of episode records: Table 5.1, per-difficulty rates, means.

Pure functions of records (dicts as :func:`experiments.results.load_results`
returns them, already validated), shared by the report, its figures and the
sweep.
"""

from __future__ import annotations

import statistics
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

GOAL_ORDER = ("holding", "stack", "find-and-tray-stack")
VARIANT_ORDER = ("semantic", "semantic+mbs0.05", "uniform")
PERCEPTION_ORDER = ("oracle", "depth")
COUNT_KINDS = ("object", "shadow", "free_space")

#: Thesis Table 5.1 (90 episodes per row, 1800 s budget): (success rate, mean
#: success-only planning time [s]).
THESIS_TABLE_5_1: dict[tuple[str, str], tuple[float, float]] = {
    ("find-and-tray-stack", "semantic"): (0.756, 124.62),
    ("find-and-tray-stack", "semantic+mbs0.05"): (0.722, 82.14),
    ("find-and-tray-stack", "uniform"): (0.344, 692.11),
    ("holding", "semantic"): (0.656, 134.30),
    ("holding", "semantic+mbs0.05"): (0.667, 56.64),
    ("holding", "uniform"): (0.478, 438.53),
    ("stack", "semantic"): (0.644, 17.16),
    ("stack", "semantic+mbs0.05"): (0.644, 3.10),
    ("stack", "uniform"): (0.356, 924.13),
}
THESIS_BUDGET_S = 1800.0


def ordered(values: Iterable[str], order: Sequence[str]) -> list[str]:
    """Distinct values, known ones in ``order`` first, others sorted after."""
    values = set(values)
    return [v for v in order if v in values] + sorted(values - set(order))


def mean_or_none(values: Iterable[float | None]) -> float | None:
    """Mean of the non-None values, or None when there are none."""
    kept = [float(v) for v in values if v is not None]
    return statistics.fmean(kept) if kept else None


@dataclass(frozen=True)
class TableRow:
    """One (goal, variant) row of Table 5.1.

    Attributes:
        goal, variant: the cell group.
        n: records in the group.
        successes: records with ``success`` true.
        success_rate: successes / n.
        mean_planning_time_s: mean ``planning_time_s`` over successes [s];
            None without successes.
        thesis_success_rate, thesis_planning_time_s: the thesis's values, or None.
        success_ratio: ours / thesis success rate, or None.
        time_ratio: ours / thesis planning time, or None.
        perception: the perception that produced the records (``oracle``, ``depth``).
    """

    goal: str
    variant: str
    n: int
    successes: int
    success_rate: float
    mean_planning_time_s: float | None
    thesis_success_rate: float | None
    thesis_planning_time_s: float | None
    success_ratio: float | None
    time_ratio: float | None
    perception: str = "oracle"


def group_by(records: Iterable[dict[str, Any]], *fields: str) -> dict[tuple, list[dict[str, Any]]]:
    """Records grouped by the values of ``fields``."""
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        groups[tuple(record.get(f) for f in fields)].append(record)
    return groups


def table_5_1(records: Sequence[dict[str, Any]]) -> list[TableRow]:
    """Table 5.1 rows, in the thesis's goal order then variant order, one per perception."""
    with_perception = [{**r, "perception": r.get("perception") or "oracle"} for r in records]
    groups = group_by(with_perception, "goal", "variant", "perception")
    rows = []
    for goal in ordered((g for g, _, _ in groups), GOAL_ORDER):
        for variant in ordered((v for g, v, _ in groups if g == goal), VARIANT_ORDER):
            seen = (p for g, v, p in groups if (g, v) == (goal, variant))
            for perception in ordered(seen, PERCEPTION_ORDER):
                rows.append(_row(goal, variant, perception, groups[(goal, variant, perception)]))
    return rows


def _row(goal: str, variant: str, perception: str, group: list[dict[str, Any]]) -> TableRow:
    wins = [r for r in group if r["success"]]
    rate = len(wins) / len(group)
    mean_time = mean_or_none(r.get("planning_time_s") for r in wins)
    thesis = THESIS_TABLE_5_1.get((goal, variant))
    return TableRow(
        goal=goal,
        variant=variant,
        n=len(group),
        successes=len(wins),
        success_rate=rate,
        mean_planning_time_s=mean_time,
        thesis_success_rate=thesis[0] if thesis else None,
        thesis_planning_time_s=thesis[1] if thesis else None,
        success_ratio=rate / thesis[0] if thesis else None,
        time_ratio=(mean_time / thesis[1]) if thesis and mean_time is not None else None,
        perception=perception,
    )


def success_by_difficulty(
    records: Sequence[dict[str, Any]], goal: str
) -> dict[str, dict[int, tuple[int, int]]]:
    """{variant: {difficulty: (successes, n)}} for one goal."""
    out: dict[str, dict[int, tuple[int, int]]] = defaultdict(dict)
    for (g, variant, difficulty), group in group_by(
        records, "goal", "variant", "difficulty"
    ).items():
        if g == goal:
            out[variant][difficulty] = (sum(bool(r["success"]) for r in group), len(group))
    return out


def planning_time_by_difficulty(
    records: Sequence[dict[str, Any]], goal: str
) -> dict[str, dict[int, float | None]]:
    """{variant: {difficulty: mean success-only planning time [s] or None}} for one goal."""
    out: dict[str, dict[int, float | None]] = defaultdict(dict)
    for (g, variant, difficulty), group in group_by(
        records, "goal", "variant", "difficulty"
    ).items():
        if g == goal:
            out[variant][difficulty] = mean_or_none(
                r.get("planning_time_s") for r in group if r["success"]
            )
    return out


def mean_counts(records: Sequence[dict[str, Any]]) -> dict[str, float] | None:
    """Mean boxel count per kind over records that carry ``counts``; None if none do."""
    with_counts = [r["counts"] for r in records if isinstance(r.get("counts"), dict)]
    if not with_counts:
        return None
    return {k: statistics.fmean(float(c.get(k, 0)) for c in with_counts) for k in COUNT_KINDS}


def replan_reason_means(records: Sequence[dict[str, Any]]) -> dict[str, float] | None:
    """Mean replans per episode by reason over records that carry ``replan_reasons``; None if none do.

    Records from before the field existed (or with a malformed one) are left out.
    """
    rows = [r["replan_reasons"] for r in records if isinstance(r.get("replan_reasons"), dict)]
    if not rows:
        return None
    total: Counter = Counter()
    for row in rows:
        total.update({str(k): float(v) for k, v in row.items() if isinstance(v, (int, float))})
    return {k: v / len(rows) for k, v in sorted(total.items())}


def exit_reason_counts(records: Sequence[dict[str, Any]]) -> Counter:
    """Exit reasons counted."""
    return Counter(str(r["exit_reason"]) for r in records)


def cumulative_solve_rate(
    records: Sequence[dict[str, Any]], budgets: Sequence[float]
) -> list[float]:
    """Fraction of records solved within each wall-clock budget [s] (successes by ``wall_time_s``)."""
    times = sorted(
        float(r["wall_time_s"])
        for r in records
        if r["success"] and r.get("wall_time_s") is not None
    )
    n = len(records)
    out = []
    for budget in budgets:
        solved = sum(1 for t in times if t <= budget)
        out.append(solved / n if n else 0.0)
    return out
