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

The report is always written: lines of the results file that are not valid
records (bad JSON, missing or wrong-typed fields) are skipped, counted and
listed in it, never dropped silently; a figure without data says "no data".
The numbers come from :mod:`experiments.aggregate`, the figures from
:mod:`experiments.figures`.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.aggregate import (
    GOAL_ORDER,
    THESIS_BUDGET_S,
    VARIANT_ORDER,
    TableRow,
    exit_reason_counts,
    group_by,
    mean_counts,
    mean_or_none,
    ordered,
    replan_reason_means,
    table_5_1,
)
from experiments.errors import ExperimentError
from experiments.figures import write_figures
from experiments.results import EXIT_REASONS, RESULTS_FILENAME, CorruptLine, load_results


class ReportError(ExperimentError):
    """The report cannot be written (``value``: the output directory)."""


def _goals(records: Sequence[dict[str, Any]]) -> list[str]:
    return ordered((r["goal"] for r in records), GOAL_ORDER)


def _variants(records: Sequence[dict[str, Any]]) -> list[str]:
    return ordered((r["variant"] for r in records), VARIANT_ORDER)


def fmt_pct(value: float | None) -> str:
    """A fraction as a percentage with one decimal, or ``-``."""
    return "-" if value is None else f"{100 * value:.1f} %"


def fmt_num(value: float | None, digits: int = 2) -> str:
    """A number with ``digits`` decimals, or ``-``."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def render_table_5_1(rows: Sequence[TableRow]) -> str:
    """Table 5.1 as a markdown table (a perception column when any row is not the oracle's)."""
    by_perception = any(row.perception != "oracle" for row in rows)
    head = "| goal | variant | perception |" if by_perception else "| goal | variant |"
    lines = [
        f"{head} n | success | thesis success | ratio | mean plan time [s] "
        "(successes) | thesis plan time [s] | ratio |",
        "|---|---|" + ("---|" if by_perception else "") + "---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        label = f"| {row.goal} | {row.variant} |" + (
            f" {row.perception} |" if by_perception else ""
        )
        lines.append(
            f"{label} {row.n} | {fmt_pct(row.success_rate)} "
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


def _replan_table(records) -> str:
    """Mean replans per episode by reason, per goal and variant (records that carry them)."""
    groups = group_by(records, "goal", "variant")
    means = {key: replan_reason_means(group) for key, group in groups.items()}
    means = {key: m for key, m in means.items() if m is not None}
    if not means:
        return "No record carries `replan_reasons` (made before they were recorded)."
    reasons = sorted({k for m in means.values() for k in m})
    lines = [
        "| goal | variant | replans | " + " | ".join(reasons) + " |",
        "|---|---|---:|" + "---:|" * len(reasons),
    ]
    for goal in _goals(records):
        for variant in _variants([r for r in records if r["goal"] == goal]):
            m = means.get((goal, variant))
            if m is None:
                continue
            lines.append(
                f"| {goal} | {variant} | {sum(m.values()):.2f} | "
                + " | ".join(f"{m.get(k, 0.0):.2f}" for k in reasons)
                + " |"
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
    figures_problem: str | None = None,
) -> str:
    """The whole ``report.md`` text (``figures_problem``: why figures are missing, if they are)."""
    budgets = sorted(
        {float(r.get("budget_s") or (r.get("cell") or {}).get("budget") or 0) for r in records}
        - {0.0}
    )
    walls = [r["wall_time_s"] for r in records if r.get("wall_time_s") is not None]
    versions = sorted({str(r.get("version")) for r in records if r.get("version")})
    families = sorted({str(r.get("family") or "thesis") for r in records}) or ["thesis"]
    parts = [
        "# Headline results",
        "",
        f"Scene family: {', '.join(families)}"
        + (" (the thesis's scenes)." if families == ["thesis"] else "."),
        "",
        f"Recomputed from `{source.name}` ({len(records)} cell record(s), one per cell key) by "
        "`python -m experiments.report`. Budgets per episode: "
        + (", ".join(f"{b:g} s" for b in budgets) or "unknown")
        + f" (thesis: {THESIS_BUDGET_S:g} s, 90 episodes per row). "
        + f"Sum of episode wall times: {sum(walls):.0f} s."
        + (f" Code version(s): {', '.join(versions[:3])}." if versions else ""),
        "",
    ]
    if not records:
        parts += [
            f"**No valid record to report** in `{source}`: the file is missing or empty, or "
            "every line was skipped (listed below). The tables are empty and the figures say "
            '"no data".',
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
        "## Replans per episode, by reason (means)",
        "",
        "Every planner call after the first has one reason: what a sense showed "
        "(`sense_*`), a primitive that failed physically (`execution_failed`), a "
        "disturbed object, a lift out of contact, or the unprotected retry of a "
        "view-protecting call that found nothing.",
        "",
        _replan_table(records),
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
    if figures_problem:
        parts += [f"Figures not written: {figures_problem}", ""]
    return "\n".join(parts)


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`build_report` wrote.

    Attributes:
        report: ``OUT/report.md``.
        figures: the figure files (each says "no data" when it has none).
        records: valid records reported (one per cell key).
        skipped_lines: lines of the results file skipped as invalid.
    """

    report: Path
    figures: list[Path]
    records: int
    skipped_lines: int


def build_report(out_dir: str | os.PathLike[str]) -> ReportFiles:
    """Rebuild ``OUT/report.md`` and ``OUT/figures/*.png`` from ``OUT/results.jsonl``.

    Always writes the report, also without a single valid record: invalid
    lines are skipped and listed, empty figures say "no data".

    Args:
        out_dir: the run's output directory.

    Raises:
        ReportError: ``report.md`` itself cannot be written.
    """
    out_dir = Path(out_dir)
    loaded = load_results(out_dir)
    records = loaded.latest()
    figures: list[Path] = []
    problem = None
    try:
        figures = write_figures(records, out_dir / "figures")
    except OSError as exc:
        problem = f"{type(exc).__name__}: {exc}"
    source = loaded.path or out_dir / RESULTS_FILENAME
    text = render_report(records, loaded.corrupt, figures, out_dir, source, problem)
    report = out_dir / "report.md"
    try:
        report.write_text(text)
    except OSError as exc:
        raise ReportError(f"cannot write {str(report)!r}: {exc.strerror or exc}", report) from exc
    return ReportFiles(report, figures, len(records), len(loaded.corrupt))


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
    """CLI entry point; 0 with records, 1 without a valid record (the report is written anyway)."""
    args = build_parser().parse_args(argv)
    if not Path(args.out).is_dir():  # a typo must not create a folder with an empty report
        print(f"error: {args.out!r} is not a directory holding results.jsonl", file=sys.stderr)
        return 1
    try:
        files = build_report(args.out)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for line in load_results(args.out).corrupt:
        print(f"warning: skipped {line}", file=sys.stderr)
    print(
        f"wrote {files.report} ({files.records} record(s), {files.skipped_lines} line(s) "
        f"skipped) and {len(files.figures)} figure(s) in {files.report.parent / 'figures'}"
    )
    if not files.records:
        print(f"error: no valid record in {args.out}; the report says so", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
