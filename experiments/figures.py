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


def figure_anytime(records, path: Path) -> Path:
    """Figure 5.4: cumulative solve rate vs wall-clock budget, one panel per goal."""
    if not records:
        return no_data_figure(
            "Cumulative solve rate vs wall-clock budget (cf. thesis Fig. 5.4)", path
        )
    plt = pyplot()
    goals = _goals(records)
    horizon = max(
        [float(r.get("budget_s") or (r.get("cell") or {}).get("budget") or 0.0) for r in records]
        + [float(r.get("wall_time_s") or 0.0) for r in records]
        + [1.0]
    )
    budgets = [horizon * i / 200 for i in range(201)]
    fig, axes = plt.subplots(1, len(goals), figsize=(4.2 * len(goals), 3.4), squeeze=False)
    for ax, goal in zip(axes[0], goals, strict=True):
        for variant in _variants(records):
            group = [r for r in records if r["goal"] == goal and r["variant"] == variant]
            if group:
                rates = [100 * v for v in cumulative_solve_rate(group, budgets)]
                ax.step(budgets, rates, where="post", label=variant, color=_color(variant))
        ax.set_title(goal)
        ax.set_xlabel("wall-clock budget [s]")
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("cumulative solve rate [%]")
    axes[0][-1].legend(fontsize=8, loc="lower right")
    fig.suptitle("Cumulative solve rate vs wall-clock budget (cf. thesis Fig. 5.4)")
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
    "holding": "occluders n_occ",
    "stack": "stack height h",
    "find-and-tray-stack": "occluders n_occ",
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
    ax.legend(fontsize=8)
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
    axes[0][0].set_ylabel("mean planning time, successes [s]")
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
        ax.set_title(goal)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("mean boxels per episode")
    axes[0][-1].legend(fontsize=8)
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
    ax.set_ylabel("episodes")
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
    ax.set_yscale("log")
    ax.set_ylabel("mean grounded init facts")
    ax.legend(fontsize=8)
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
        ("fig5_4_anytime_solve_rate.png", functools.partial(figure_anytime, records))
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
