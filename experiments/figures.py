"""Figures of episode records (thesis Figures 5.4-5.12) and the matplotlib plumbing.

:func:`pyplot` gives the headless pyplot module and :func:`save_figure` writes
and closes a figure; every figure of the headline (:func:`write_figures`) and
of the sweep goes through them. A figure whose data is empty says "no data"
instead of failing, so a report is always written.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from experiments.aggregate import (
    COUNT_KINDS,
    GOAL_ORDER,
    VARIANT_ORDER,
    cumulative_solve_rate,
    exit_reason_counts,
    mean_counts,
    mean_or_none,
    ordered,
    planning_time_by_difficulty,
    success_by_difficulty,
)
from experiments.results import EXIT_REASONS

VARIANT_COLORS = {"semantic": "tab:blue", "semantic+mbs0.05": "tab:orange", "uniform": "tab:green"}
EXIT_COLORS = {
    "success": "tab:green",
    "timed_out": "tab:orange",
    "no_plan_found": "tab:red",
    "search_exhausted": "tab:purple",
    "false_success": "tab:brown",
    "release_failed": "tab:pink",
    "error": "tab:gray",
}
NO_DATA = "no data"


def pyplot():
    """``matplotlib.pyplot`` on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _goals(records):
    return ordered((r["goal"] for r in records), GOAL_ORDER)


def _variants(records):
    return ordered((r["variant"] for r in records), VARIANT_ORDER)


def _color(variant: str) -> str | None:
    return VARIANT_COLORS.get(variant)


#: Shortest time on Figure 5.4's log axis [s]: nothing here solves faster.
ANYTIME_FLOOR_S = 0.1


def anytime_budgets(records, points: int = 241) -> list[float]:
    """Budgets [s] for Figure 5.4, spaced evenly on a log axis.

    From :data:`ANYTIME_FLOOR_S` (or half the fastest success, if faster) to
    the largest budget or wall time of ``records``.
    """
    horizon = max(
        [float(r.get("budget_s") or (r.get("cell") or {}).get("budget") or 0.0) for r in records]
        + [float(r.get("wall_time_s") or 0.0) for r in records]
        + [1.0]
    )
    fastest = [
        float(r["wall_time_s"]) for r in records if r.get("success") and r.get("wall_time_s")
    ]
    lo = min([ANYTIME_FLOOR_S] + [t / 2 for t in fastest if t > 0])
    ratio = (horizon / lo) ** (1.0 / (points - 1))
    return [lo * ratio**i for i in range(points)]


def figure_anytime(records, path: Path) -> Path:
    """Figure 5.4: cumulative solve rate vs wall-clock time (log axis), one panel per goal.

    On a linear axis up to the budget everything here is squeezed into the
    first seconds; a log axis shows the spread from tenths of a second to
    the budget.
    """
    title = "Episodes solved within t seconds of wall-clock time (cf. thesis Fig. 5.4)"
    if not records:
        return no_data_figure(title, path)
    plt = pyplot()
    goals = _goals(records)
    budgets = anytime_budgets(records)
    fig, axes = plt.subplots(1, len(goals), figsize=(4.4 * len(goals), 3.6), squeeze=False)
    for ax, goal in zip(axes[0], goals, strict=True):
        for variant in _variants(records):
            group = [r for r in records if r["goal"] == goal and r["variant"] == variant]
            if group:
                rates = [100 * v for v in cumulative_solve_rate(group, budgets)]
                ax.step(
                    budgets,
                    rates,
                    where="post",
                    label=f"{variant} (n={len(group)})",
                    color=_color(variant),
                )
        ax.set_xscale("log")
        ax.set_xlim(budgets[0], budgets[-1])
        ax.set_title(goal)
        ax.set_xlabel("wall-clock time per episode [s] (log scale)")
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("episodes solved [%]")
    axes[0][0].legend(fontsize=8, loc="upper left", title="variant")
    fig.suptitle(title)
    return save_figure(fig, path)


def figure_table_5_1(records, path: Path) -> Path:
    """Table 5.1 as a figure: success rate and mean success-only planning time, ours vs the thesis.

    Two panels, one bar pair per (goal, variant): ours (solid) and the
    thesis's (hatched, 90 episodes per row, 1800 s budget). Planning time is
    on a log axis (ours are seconds, the thesis's minutes).
    """
    from experiments.aggregate import table_5_1

    title = "Table 5.1: this implementation vs the thesis"
    rows = table_5_1(records) if records else []
    if not rows:
        return no_data_figure(title, path)
    plt = pyplot()
    labels = [f"{r.goal}\n{r.variant}" for r in rows]
    xs = list(range(len(rows)))
    w = 0.38
    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(max(9.0, 1.25 * len(rows) + 4), 4.4))
    colours = [_color(r.variant) for r in rows]
    ax_s.bar([x - w / 2 for x in xs], [100 * r.success_rate for r in rows], w, color=colours)
    ax_s.bar(
        [x + w / 2 for x in xs],
        [100 * (r.thesis_success_rate or 0.0) for r in rows],
        w,
        color="white",
        edgecolor=colours,
        hatch="//",
    )
    ax_s.set_ylim(0, 125)  # room for the legend above the 100 % bars
    ax_s.set_yticks(range(0, 101, 20))
    ax_s.set_ylabel("success rate [%]")
    ax_s.set_title("success rate")
    ours_t = [
        (x - w / 2, r.mean_planning_time_s, c)
        for x, r, c in zip(xs, rows, colours, strict=True)
        if r.mean_planning_time_s
    ]
    theirs_t = [
        (x + w / 2, r.thesis_planning_time_s, c)
        for x, r, c in zip(xs, rows, colours, strict=True)
        if r.thesis_planning_time_s
    ]
    ax_t.bar([x for x, _, _ in ours_t], [t for _, t, _ in ours_t], w, color=[c for *_, c in ours_t])
    ax_t.bar(
        [x for x, _, _ in theirs_t],
        [t for _, t, _ in theirs_t],
        w,
        color="white",
        edgecolor=[c for *_, c in theirs_t],
        hatch="//",
    )
    if ours_t or theirs_t:
        ax_t.set_yscale("log")
    ax_t.set_ylabel("mean planning time of successes [s] (log scale)")
    ax_t.set_title("planning time (successful episodes)")
    for ax in (ax_s, ax_t):
        ax.set_xticks(xs, labels, fontsize=7, rotation=30, ha="right")
        ax.set_xlabel("goal / variant")
        ax.grid(axis="y", alpha=0.3, which="both")
    from matplotlib.patches import Patch

    n = sum(r.n for r in rows)
    budgets = sorted({float(r.get("budget_s") or 0) for r in records} - {0.0})
    budget = f", {'/'.join(f'{b:g}' for b in budgets)} s budget" if budgets else ""
    ax_s.legend(
        handles=[
            Patch(color="0.5", label=f"ours (n={n} episodes{budget})"),
            Patch(
                facecolor="white",
                edgecolor="0.3",
                hatch="//",
                label="thesis (90 episodes per row, 1800 s budget)",
            ),
        ],
        fontsize=8,
        loc="upper center",
        ncol=2,
    )
    fig.suptitle(title)
    return save_figure(fig, path)


def _grouped_bars(ax, data: dict[str, dict[int, float | None]], variants, ylabel: str) -> None:
    difficulties = sorted({d for per in data.values() for d in per})
    width = 0.8 / max(1, len(variants))
    for i, variant in enumerate(variants):
        xs, ys = [], []
        for j, d in enumerate(difficulties):
            value = data.get(variant, {}).get(d)
            if value is not None:
                xs.append(j + (i - (len(variants) - 1) / 2) * width)
                ys.append(value)
        ax.bar(xs, ys, width=width, label=variant, color=_color(variant))
    ax.set_xticks(range(len(difficulties)), [str(d) for d in difficulties])
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)


DIFFICULTY_LABEL = {
    "holding": "occluders n_occ [count]",
    "stack": "stack height h [cubes]",
    "find-and-tray-stack": "occluders n_occ [count]",
}


def figure_success_vs_difficulty(records, goal: str, path: Path, number: str) -> Path:
    """Figures 5.5-5.7: success rate vs difficulty for one goal, bars per variant."""
    plt = pyplot()
    counts = success_by_difficulty(records, goal)
    data = {v: {d: 100 * s / n for d, (s, n) in per.items()} for v, per in counts.items()}
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    _grouped_bars(ax, data, ordered(data, VARIANT_ORDER), "success rate [%]")
    ax.set_ylim(0, 105)
    ax.set_xlabel(DIFFICULTY_LABEL.get(goal, "difficulty"))
    ax.legend(fontsize=8, title="variant")
    n = sum(n for per in counts.values() for _, n in per.values())
    ax.set_title(f"{goal}: success vs difficulty (n={n}; cf. thesis Fig. {number})")
    return save_figure(fig, path)


def figure_planning_time_vs_difficulty(records, path: Path) -> Path:
    """Figure 5.8: mean success-only planning time vs difficulty, one panel per goal."""
    if not records:
        return no_data_figure("Planning time vs difficulty (cf. thesis Fig. 5.8)", path)
    plt = pyplot()
    goals = _goals(records)
    fig, axes = plt.subplots(1, len(goals), figsize=(4.2 * len(goals), 3.4), squeeze=False)
    for ax, goal in zip(axes[0], goals, strict=True):
        data = planning_time_by_difficulty(records, goal)
        ax.set_xticks(sorted({d for per in data.values() for d in per}))
        for variant in ordered(data, VARIANT_ORDER):
            points = sorted((d, t) for d, t in data[variant].items() if t is not None)
            if points:
                ax.plot(
                    [d for d, _ in points],
                    [t for _, t in points],
                    marker="o",
                    label=variant,
                    color=_color(variant),
                )
        ax.set_title(goal)
        ax.set_xlabel(DIFFICULTY_LABEL.get(goal, "difficulty"))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("mean planning time of successes [s]")
    for ax in axes[0]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle("Planning time vs difficulty (cf. thesis Fig. 5.8)")
    return save_figure(fig, path)


def figure_boxel_counts(records, path: Path) -> Path:
    """Figure 5.9: mean boxel count by kind per variant (stacked), one panel per goal."""
    if not records:
        return no_data_figure("Boxel counts by kind (cf. thesis Fig. 5.9)", path)
    plt = pyplot()
    goals = _goals(records)
    fig, axes = plt.subplots(1, len(goals), figsize=(4.2 * len(goals), 3.6), squeeze=False)
    colors = {"object": "tab:red", "shadow": "tab:gray", "free_space": "tab:cyan"}
    for ax, goal in zip(axes[0], goals, strict=True):
        variants = _variants([r for r in records if r["goal"] == goal])
        bottoms = [0.0] * len(variants)
        for kind in COUNT_KINDS:
            heights = []
            for variant in variants:
                means = mean_counts(
                    [r for r in records if r["goal"] == goal and r["variant"] == variant]
                )
                heights.append(means[kind] if means else 0.0)
            ax.bar(range(len(variants)), heights, bottom=bottoms, label=kind, color=colors[kind])
            bottoms = [b + h for b, h in zip(bottoms, heights, strict=True)]
        ax.set_xticks(range(len(variants)), variants, rotation=15, fontsize=8)
        ax.set_xlabel("variant")
        ax.set_title(goal)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("mean boxels in the first partition [count]")
    axes[0][-1].legend(fontsize=8, title="boxel kind")
    fig.suptitle("Boxel counts by kind (cf. thesis Fig. 5.9)")
    return save_figure(fig, path)


def figure_exit_reasons(records, path: Path) -> Path:
    """Figure 5.12: stacked exit-reason counts per (goal, variant)."""
    if not records:
        return no_data_figure("Exit reasons per (goal, variant) (cf. thesis Fig. 5.12)", path)
    plt = pyplot()
    groups = [
        (g, v) for g in _goals(records) for v in _variants([r for r in records if r["goal"] == g])
    ]
    per_group = [
        exit_reason_counts([r for r in records if (r["goal"], r["variant"]) == gv]) for gv in groups
    ]
    reasons = ordered((k for c in per_group for k in c), EXIT_REASONS)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(groups) + 2), 4.2))
    bottoms = [0] * len(groups)
    for reason in reasons:
        heights = [c.get(reason, 0) for c in per_group]
        ax.bar(
            range(len(groups)), heights, bottom=bottoms, label=reason, color=EXIT_COLORS.get(reason)
        )
        bottoms = [b + h for b, h in zip(bottoms, heights, strict=True)]
    ax.set_xticks(range(len(groups)), [f"{g}\n{v}" for g, v in groups], fontsize=7, rotation=30)
    ax.set_ylabel("episodes [count]")
    ax.set_xlabel("goal / variant")
    ax.legend(title="exit_reason", fontsize=8, bbox_to_anchor=(1.01, 1), loc="upper left")
    ax.set_title("Exit reasons per (goal, variant) (cf. thesis Fig. 5.12)")
    return save_figure(fig, path)


def figure_init_facts(records, path: Path) -> Path:
    """Mean grounded initial facts of the first planner call per variant, per goal (log scale)."""
    plt = pyplot()
    data: dict[str, dict[int, float | None]] = {}
    goals = _goals(records)
    for variant in _variants(records):
        data[variant] = {
            i: mean_or_none(
                r.get("init_facts")
                for r in records
                if r["goal"] == goal and r["variant"] == variant
            )
            for i, goal in enumerate(goals)
        }
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    width = 0.8 / max(1, len(data))
    drawn = 0
    for i, variant in enumerate(data):
        points = [(j, v) for j, v in data[variant].items() if v is not None and v > 0]
        drawn += len(points)
        ax.bar(
            [j + (i - (len(data) - 1) / 2) * width for j, _ in points],
            [v for _, v in points],
            width=width,
            label=variant,
            color=_color(variant),
        )
    title = "Grounded initial facts per variant (thesis: ~300 vs 11 000-14 000 on stack)"
    if not drawn:  # every episode failed before its first planner call: nothing to log-scale
        mark_no_data(ax, f"{NO_DATA} (no record has init_facts > 0)")
        ax.set_title(title)
        return save_figure(fig, path)
    ax.set_xticks(range(len(goals)), goals)
    ax.set_xlabel("goal")
    ax.set_yscale("log")
    ax.set_ylabel("mean grounded initial facts [count] (log scale)")
    ax.legend(fontsize=8, title="variant")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(title)
    return save_figure(fig, path)


def save_figure(fig, path: Path) -> Path:
    """Lay out, write (creating the directory) and close ``fig``; returns ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


def mark_no_data(ax, reason: str = NO_DATA) -> None:
    """Write ``reason`` across an empty panel instead of leaving it blank."""
    ax.text(0.5, 0.5, reason, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def no_data_figure(title: str, path: Path, reason: str = NO_DATA) -> Path:
    """A one-panel figure titled ``title`` that says ``reason`` (no records to draw)."""
    fig, ax = pyplot().subplots(figsize=(5.2, 3.0))
    mark_no_data(ax, reason)
    ax.set_title(title)
    return save_figure(fig, path)


def write_figures(records: Sequence[dict[str, Any]], figures_dir: Path) -> list[Path]:
    """All headline figures into ``figures_dir``; returns their paths.

    A figure that cannot be drawn from these records is written as a panel
    naming the error (and a warning goes to stderr), so the others and the
    report still appear.
    """
    numbers = {"holding": "5.5", "stack": "5.6", "find-and-tray-stack": "5.7"}
    jobs: list[tuple[str, Callable[[Path], Path]]] = [
        ("table5_1_comparison.png", functools.partial(figure_table_5_1, records)),
        ("fig5_4_anytime_solve_rate.png", functools.partial(figure_anytime, records)),
    ]
    for goal in _goals(records):
        number = numbers.get(goal, "5.5-5.7")
        name = f"fig{number.replace('.', '_')}_success_vs_difficulty_{goal}.png"
        jobs.append(
            (name, lambda path, g=goal, n=number: figure_success_vs_difficulty(records, g, path, n))
        )
    jobs += [
        (
            "fig5_8_planning_time.png",
            functools.partial(figure_planning_time_vs_difficulty, records),
        ),
        ("fig5_9_boxel_counts.png", functools.partial(figure_boxel_counts, records)),
        ("fig5_12_exit_reasons.png", functools.partial(figure_exit_reasons, records)),
        ("init_facts.png", functools.partial(figure_init_facts, records)),
    ]
    return [draw_or_explain(figures_dir / name, draw) for name, draw in jobs]


def draw_or_explain(path: Path, draw: Callable[[Path], Path]) -> Path:
    """``draw(path)``, or when it fails a panel at ``path`` naming the error (and a warning)."""
    try:
        return draw(path)
    except OSError:
        raise  # the directory is unwritable: a placeholder would fail the same way
    except Exception as exc:
        pyplot().close("all")
        reason = f"not drawn: {type(exc).__name__}: {exc}"
        print(f"warning: figure {path.name} {reason}", file=sys.stderr)
        return no_data_figure(path.stem, path, reason[:90])
