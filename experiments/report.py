"""Report of a results file: ``python -m experiments.report OUT``.

Rebuilds ``OUT/report.md`` and ``OUT/figures/*.png`` from
``OUT/results.jsonl`` alone (one record per cell key, the last one written),
in the form of the thesis's Section 5.4:

- Table 5.1: success rate and mean success-only planning time per
  (goal, variant), with n, beside the thesis's published values and the
  ratio ours / thesis;
- Figure 5.4: cumulative solve rate vs wall-clock budget;
- Figures 5.5-5.7: success rate vs difficulty, one per goal;
- Figure 5.8: mean success-only planning time vs difficulty;
- Figure 5.9: mean boxel counts by kind per variant;
- Figure 5.12: exit-reason breakdown per (goal, variant);
- grounded initial facts per variant.

Corrupt lines of the results file are listed in the report, never dropped
silently.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.results import EXIT_REASONS, CorruptLine, load_results

GOAL_ORDER = ("holding", "stack", "find-and-tray-stack")
VARIANT_ORDER = ("semantic", "semantic+mbs0.05", "uniform")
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


class ReportError(Exception):
    """The report cannot be built (for example: no records).

    Attributes:
        path: the results file or output directory concerned.
    """

    def __init__(self, path: Path, reason: str) -> None:
        self.path = Path(path)
        super().__init__(f"{str(path)!r}: {reason}")


# ---------------------------------------------------------------------------
# Numbers (pure functions of the records).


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


def group_by(records: Iterable[dict[str, Any]], *fields: str) -> dict[tuple, list[dict[str, Any]]]:
    """Records grouped by the values of ``fields``."""
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        groups[tuple(record.get(f) for f in fields)].append(record)
    return groups


def table_5_1(records: Sequence[dict[str, Any]]) -> list[TableRow]:
    """Table 5.1 rows, in the thesis's goal order then variant order."""
    groups = group_by(records, "goal", "variant")
    rows = []
    for goal in ordered((g for g, _ in groups), GOAL_ORDER):
        for variant in ordered((v for g, v in groups if g == goal), VARIANT_ORDER):
            group = groups[(goal, variant)]
            wins = [r for r in group if r["success"]]
            rate = len(wins) / len(group)
            mean_time = mean_or_none(r.get("planning_time_s") for r in wins)
            thesis = THESIS_TABLE_5_1.get((goal, variant))
            rows.append(
                TableRow(
                    goal=goal,
                    variant=variant,
                    n=len(group),
                    successes=len(wins),
                    success_rate=rate,
                    mean_planning_time_s=mean_time,
                    thesis_success_rate=thesis[0] if thesis else None,
                    thesis_planning_time_s=thesis[1] if thesis else None,
                    success_ratio=rate / thesis[0] if thesis else None,
                    time_ratio=(mean_time / thesis[1])
                    if thesis and mean_time is not None
                    else None,
                )
            )
    return rows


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


# ---------------------------------------------------------------------------
# Figures.


def _pyplot():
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
    plt = _pyplot()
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
    return _save(fig, path)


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
    plt = _pyplot()
    counts = success_by_difficulty(records, goal)
    data = {v: {d: 100 * s / n for d, (s, n) in per.items()} for v, per in counts.items()}
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    _grouped_bars(ax, data, ordered(data, VARIANT_ORDER), "success rate [%]")
    ax.set_ylim(0, 105)
    ax.set_xlabel(DIFFICULTY_LABEL.get(goal, "difficulty"))
    ax.legend(fontsize=8)
    n = sum(n for per in counts.values() for _, n in per.values())
    ax.set_title(f"{goal}: success vs difficulty (n={n}; cf. thesis Fig. {number})")
    return _save(fig, path)


def figure_planning_time_vs_difficulty(records, path: Path) -> Path:
    """Figure 5.8: mean success-only planning time vs difficulty, one panel per goal."""
    plt = _pyplot()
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
    return _save(fig, path)


def figure_boxel_counts(records, path: Path) -> Path:
    """Figure 5.9: mean boxel count by kind per variant (stacked), one panel per goal."""
    plt = _pyplot()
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
    return _save(fig, path)


def figure_exit_reasons(records, path: Path) -> Path:
    """Figure 5.12: stacked exit-reason counts per (goal, variant)."""
    plt = _pyplot()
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
    return _save(fig, path)


def figure_init_facts(records, path: Path) -> Path:
    """Mean grounded initial facts of the first planner call per variant, per goal (log scale)."""
    plt = _pyplot()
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
    for i, variant in enumerate(data):
        points = [(j, v) for j, v in data[variant].items() if v]
        ax.bar(
            [j + (i - (len(data) - 1) / 2) * width for j, _ in points],
            [v for _, v in points],
            width=width,
            label=variant,
            color=_color(variant),
        )
    ax.set_xticks(range(len(goals)), goals)
    ax.set_yscale("log")
    ax.set_ylabel("mean grounded init facts")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("Grounded initial facts per variant (thesis: ~300 vs 11 000-14 000 on stack)")
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def write_figures(records: Sequence[dict[str, Any]], figures_dir: Path) -> list[Path]:
    """All headline figures into ``figures_dir``; returns their paths."""
    numbers = {"holding": "5.5", "stack": "5.6", "find-and-tray-stack": "5.7"}
    paths = [figure_anytime(records, figures_dir / "fig5_4_anytime_solve_rate.png")]
    for goal in _goals(records):
        number = numbers.get(goal, "5.5-5.7")
        name = f"fig{number.replace('.', '_')}_success_vs_difficulty_{goal}.png"
        paths.append(figure_success_vs_difficulty(records, goal, figures_dir / name, number))
    paths.append(
        figure_planning_time_vs_difficulty(records, figures_dir / "fig5_8_planning_time.png")
    )
    paths.append(figure_boxel_counts(records, figures_dir / "fig5_9_boxel_counts.png"))
    paths.append(figure_exit_reasons(records, figures_dir / "fig5_12_exit_reasons.png"))
    paths.append(figure_init_facts(records, figures_dir / "init_facts.png"))
    return paths


# ---------------------------------------------------------------------------
# Markdown.


def fmt_pct(value: float | None) -> str:
    """A fraction as a percentage with one decimal, or ``-``."""
    return "-" if value is None else f"{100 * value:.1f} %"


def fmt_num(value: float | None, digits: int = 2) -> str:
    """A number with ``digits`` decimals, or ``-``."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def render_table_5_1(rows: Sequence[TableRow]) -> str:
    """Table 5.1 as a markdown table."""
    lines = [
        "| goal | variant | n | success | thesis success | ratio | mean plan time [s] "
        "(successes) | thesis plan time [s] | ratio |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row.goal} | {row.variant} | {row.n} | {fmt_pct(row.success_rate)} "
            f"({row.successes}/{row.n}) | {fmt_pct(row.thesis_success_rate)} | "
            f"{fmt_num(row.success_ratio)} | {fmt_num(row.mean_planning_time_s)} | "
            f"{fmt_num(row.thesis_planning_time_s)} | {fmt_num(row.time_ratio, 3)} |"
        )
    return "\n".join(lines)


def _per_difficulty_table(records) -> str:
    lines = [
        "| goal | variant | difficulty | n | success | mean plan time [s] (successes) | "
        "median wall time [s] |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    groups = group_by(records, "goal", "variant", "difficulty")
    for goal in _goals(records):
        for variant in _variants([r for r in records if r["goal"] == goal]):
            for difficulty in sorted(d for g, v, d in groups if (g, v) == (goal, variant)):
                group = groups[(goal, variant, difficulty)]
                wins = [r for r in group if r["success"]]
                walls = [r["wall_time_s"] for r in group if r.get("wall_time_s") is not None]
                lines.append(
                    f"| {goal} | {variant} | {difficulty} | {len(group)} | "
                    f"{fmt_pct(len(wins) / len(group))} | "
                    f"{fmt_num(mean_or_none(r.get('planning_time_s') for r in wins))} | "
                    f"{fmt_num(statistics.median(walls) if walls else None)} |"
                )
    return "\n".join(lines)


def _exit_reason_table(records) -> str:
    groups = group_by(records, "goal", "variant")
    reasons = ordered((str(r["exit_reason"]) for r in records), EXIT_REASONS)
    lines = [
        "| goal | variant | " + " | ".join(reasons) + " |",
        "|---|---|" + "---:|" * len(reasons),
    ]
    for goal in _goals(records):
        for variant in _variants([r for r in records if r["goal"] == goal]):
            counts = exit_reason_counts(groups[(goal, variant)])
            lines.append(
                f"| {goal} | {variant} | "
                + " | ".join(str(counts.get(k, 0)) for k in reasons)
                + " |"
            )
    return "\n".join(lines)


def _compactness_table(records) -> str:
    lines = [
        "| goal | variant | object | shadow | free_space | total | init facts |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    groups = group_by(records, "goal", "variant")
    for goal in _goals(records):
        for variant in _variants([r for r in records if r["goal"] == goal]):
            group = groups[(goal, variant)]
            means = mean_counts(group)
            facts = mean_or_none(r.get("init_facts") for r in group)
            if means is None:
                lines.append(f"| {goal} | {variant} | - | - | - | - | {fmt_num(facts, 0)} |")
                continue
            lines.append(
                f"| {goal} | {variant} | {means['object']:.1f} | {means['shadow']:.1f} | "
                f"{means['free_space']:.1f} | {sum(means.values()):.1f} | {fmt_num(facts, 0)} |"
            )
    return "\n".join(lines)


def _errors_section(records) -> str:
    errors = [r for r in records if r["exit_reason"] == "error"]
    if not errors:
        return "No episode ended in `error`."
    messages = Counter(str(r.get("message") or r.get("error") or "?")[:160] for r in errors)
    lines = [f"{len(errors)} episode(s) ended in `error`; messages (count):", ""]
    lines += [f"- {count} x `{message}`" for message, count in messages.most_common(10)]
    return "\n".join(lines)


def render_report(
    records: Sequence[dict[str, Any]],
    corrupt: Sequence[CorruptLine],
    figures: Sequence[Path],
    out_dir: Path,
    source: Path,
) -> str:
    """The whole ``report.md`` text."""
    budgets = sorted(
        {float(r.get("budget_s") or (r.get("cell") or {}).get("budget") or 0) for r in records}
        - {0.0}
    )
    walls = [r["wall_time_s"] for r in records if r.get("wall_time_s") is not None]
    versions = sorted({str(r.get("version")) for r in records if r.get("version")})
    parts = [
        "# Headline results",
        "",
        f"Recomputed from `{source.name}` ({len(records)} cell record(s), one per cell key) by "
        "`python -m experiments.report`. Budgets per episode: "
        + (", ".join(f"{b:g} s" for b in budgets) or "unknown")
        + f" (thesis: {THESIS_BUDGET_S:g} s, 90 episodes per row). "
        + f"Sum of episode wall times: {sum(walls):.0f} s."
        + (f" Code version(s): {', '.join(versions[:3])}." if versions else ""),
        "",
    ]
    if corrupt:
        parts += [f"**{len(corrupt)} corrupt line(s) in the results file were skipped:**", ""]
        parts += [f"- {c}" for c in corrupt]
        parts.append("")
    parts += [
        "## Table 5.1: success rate and mean success-only planning time",
        "",
        "Planning time is the time inside planner calls, summed over replans, averaged over "
        "successful episodes only. Ratios are ours / thesis.",
        "",
        render_table_5_1(table_5_1(records)),
        "",
        "## Per difficulty",
        "",
        _per_difficulty_table(records),
        "",
        "## Exit reasons",
        "",
        _exit_reason_table(records),
        "",
        _errors_section(records),
        "",
        "## Representation compactness (means per episode, first partition)",
        "",
        _compactness_table(records),
        "",
        "## Figures",
        "",
    ]
    for figure in figures:
        parts.append(f"![{figure.stem}]({os.path.relpath(figure, out_dir)})")
        parts.append("")
    return "\n".join(parts)


def build_report(out_dir: str | os.PathLike[str]) -> tuple[Path, list[Path]]:
    """Rebuild ``OUT/report.md`` and ``OUT/figures/*.png`` from ``OUT/results.jsonl``.

    Args:
        out_dir: the run's output directory.

    Returns:
        The report path and the figure paths.

    Raises:
        ReportError: the results file has no valid record.
    """
    out_dir = Path(out_dir)
    loaded = load_results(out_dir)
    records = loaded.latest()
    if not records:
        detail = f"; {len(loaded.corrupt)} corrupt line(s)" if loaded.corrupt else ""
        raise ReportError(loaded.path or out_dir, f"no valid records to report{detail}")
    figures = write_figures(records, out_dir / "figures")
    text = render_report(records, loaded.corrupt, figures, out_dir, loaded.path)
    report = out_dir / "report.md"
    report.write_text(text)
    return report, figures


def build_parser() -> argparse.ArgumentParser:
    """CLI of the report."""
    parser = argparse.ArgumentParser(
        prog="python -m experiments.report",
        description="Rebuild OUT/report.md and OUT/figures/*.png from OUT/results.jsonl.",
        epilog="Example: python -m experiments.report out/headline",
    )
    parser.add_argument("out", help="output directory holding results.jsonl")
    return parser


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; 0 on success, 1 without records."""
    args = build_parser().parse_args(argv)
    try:
        report, figures = build_report(args.out)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    corrupt = load_results(args.out).corrupt
    for line in corrupt:
        print(f"warning: corrupt {line}", file=sys.stderr)
    print(f"wrote {report} and {len(figures)} figure(s) in {report.parent / 'figures'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
