"""Free-space resolution sweep (thesis Section 5.4.6): ``python -m experiments.sweep``.

Runs the ``semantic`` variant with different free-space leaf floors, the
arms of the thesis: 1 mm, 1 cm, 5 cm, auto, 10 cm, 1.5x and 2x auto, on the
same runner as the headline (own worker process per cell, hard kill,
``OUT/results.jsonl``, ``--resume``). Then writes ``OUT/report.md`` with
success and success-only planning time per arm and the figures
``OUT/figures/fig5_10_boxel_count_vs_leaf.png`` (mean boxel count, total and
free space, per arm, labelled by the mean effective leaf) and
``OUT/figures/sweep_success_time.png``.

The ``1.5x``/``2x`` arms scale the automatic leaf of each scene (largest
*visible* object footprint + 1 cm, as the agent computes it from its first
detections). Defaults are small (holding and find-and-tray-stack,
difficulties 2 and 3, 1 seed, 60 s budget: 28 cells); the thesis ran 30
seeds per difficulty at 1800 s.

Examples::

    python -m experiments.sweep
    python -m experiments.sweep --arms 1cm,auto,2x --seeds 5 --out out/sweep5
    python -m experiments.sweep --report-only out/sweep
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments.aggregate import GOAL_ORDER, mean_counts, mean_or_none, ordered
from experiments.cell_process import CellFunction
from experiments.cli_args import (
    FlagError,
    add_runner_flags,
    check_budget,
    check_cell_count,
    check_difficulties,
    check_runner_flags,
    parse_choices,
    parse_ints,
    parse_seeds,
    run_cells_from_args,
)
from experiments.episodes import BACKEND_NAMES, GOALS
from experiments.errors import ExperimentError
from experiments.figures import no_data_figure, pyplot, save_figure
from experiments.report import ReportError, ReportFiles, fmt_num, fmt_pct
from experiments.rerun_cells import add_rerun_flags, with_recordings
from experiments.results import Cell, load_results
from experiments.runner import EPISODE_PRELOAD, episode_cell

#: Arm label -> (fixed leaf [m] or None, multiple of the auto leaf or None). Order = leaf order.
ARMS: dict[str, tuple[float | None, float | None]] = {
    "1mm": (0.001, None),
    "1cm": (0.01, None),
    "5cm": (0.05, None),
    "auto": (None, None),
    "10cm": (0.10, None),
    "1.5x": (None, 1.5),
    "2x": (None, 2.0),
}
SWEEP_CELL = "experiments.sweep:sweep_cell"
#: The sweep's cell function: an episode's imports plus the partition's (for the scaled arms).
SWEEP = CellFunction(SWEEP_CELL, (*EPISODE_PRELOAD, "boxels.partition"))
DEFAULT_GOALS = ("holding", "find-and-tray-stack")
DEFAULT_DIFFICULTIES = (2, 3)
DEFAULT_SEEDS = 1
DEFAULT_BUDGET_S = 60.0
DEFAULT_OUT = "out/sweep"


def sweep_cells(
    arms: Sequence[str],
    goals: Sequence[str],
    difficulties: Sequence[int],
    seeds: Sequence[int],
    budget: float,
    backend: str = "mujoco",
) -> list[Cell]:
    """The sweep's cells (variant ``semantic``), seed-major, one per arm x goal x difficulty x seed."""
    cells = []
    for seed in seeds:
        for difficulty in difficulties:
            for goal in goals:
                for arm in arms:
                    leaf, scale = ARMS[arm]
                    cells.append(
                        Cell(
                            goal,
                            difficulty,
                            seed,
                            "semantic",
                            leaf=leaf,
                            budget=budget,
                            backend=backend,
                            arm=arm,
                            leaf_scale=scale,
                        )
                    )
    return cells


def scaled_auto_leaf(goal: str, difficulty: int, seed: int, scale: float) -> float:
    """``scale`` times the automatic leaf of the scene's visible objects [m]."""
    from boxels.partition import auto_leaf
    from sim.scenes import generate_scene

    scene = generate_scene(goal, difficulty, seed)
    visible = dataclasses.replace(scene, objects=[o for o in scene.objects if not o.hidden])
    return float(scale) * auto_leaf(visible)


def sweep_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Cell function of the sweep: resolve the arm's leaf, run one episode, return its record."""
    c = Cell.from_dict(cell)
    leaf = c.leaf
    if c.leaf_scale is not None:
        leaf = scaled_auto_leaf(c.goal, c.difficulty, c.seed, c.leaf_scale)
    record = episode_cell(
        {**dataclasses.replace(c, leaf=leaf).to_dict(), "rerun": cell.get("rerun")}
    )
    record["arm"] = c.arm
    record["requested_leaf"] = leaf
    return record


# ---------------------------------------------------------------------------
# Report.


def _arm_of(record: dict[str, Any]) -> str:
    return str(record.get("arm") or (record.get("cell") or {}).get("arm") or "?")


def arm_rows(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (goal, arm): n, success rate, mean success-only planning time, mean leaf, mean counts."""
    rows = []
    goals = ordered((r["goal"] for r in records), GOAL_ORDER)
    for goal in goals:
        arms = ordered((_arm_of(r) for r in records if r["goal"] == goal), list(ARMS))
        for arm in arms:
            group = [r for r in records if r["goal"] == goal and _arm_of(r) == arm]
            wins = [r for r in group if r["success"]]
            counts = mean_counts(group)
            rows.append(
                {
                    "goal": goal,
                    "arm": arm,
                    "n": len(group),
                    "successes": len(wins),
                    "success_rate": len(wins) / len(group),
                    "mean_planning_time_s": mean_or_none(r.get("planning_time_s") for r in wins),
                    "mean_leaf_m": mean_or_none(
                        r.get("leaf") if r.get("leaf") is not None else r.get("requested_leaf")
                        for r in group
                    ),
                    "mean_free_space": counts["free_space"] if counts else None,
                    "mean_total": sum(counts.values()) if counts else None,
                    "timed_out": sum(r["exit_reason"] == "timed_out" for r in group),
                }
            )
    return rows


def figure_boxels_vs_leaf(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Figure 5.10: mean boxel count (total, free space) per arm, one panel per goal."""
    if not rows:
        return no_data_figure("Boxel count vs free-space leaf (cf. thesis Fig. 5.10)", path)
    plt = pyplot()
    goals = ordered((r["goal"] for r in rows), GOAL_ORDER)
    fig, axes = plt.subplots(1, len(goals), figsize=(5.0 * len(goals), 3.8), squeeze=False)
    for ax, goal in zip(axes[0], goals, strict=True):
        mine = [r for r in rows if r["goal"] == goal]
        xs = range(len(mine))
        totals = [r["mean_total"] or 0.0 for r in mine]
        free = [r["mean_free_space"] or 0.0 for r in mine]
        ax.bar([x - 0.2 for x in xs], totals, width=0.4, label="total", color="tab:blue")
        ax.bar([x + 0.2 for x in xs], free, width=0.4, label="free space", color="tab:cyan")
        labels = [
            f"{r['arm']}\n{100 * r['mean_leaf_m']:.1f} cm" if r["mean_leaf_m"] else r["arm"]
            for r in mine
        ]
        ax.set_xticks(list(xs), labels, fontsize=7)
        ax.set_title(goal)
        ax.set_ylabel("mean boxels per episode")
        ax.grid(axis="y", alpha=0.3)
    axes[0][-1].legend(fontsize=8)
    fig.suptitle("Boxel count vs free-space leaf (cf. thesis Fig. 5.10)")
    return save_figure(fig, path)


def figure_success_time(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Success rate and mean success-only planning time per arm, one line per goal."""
    if not rows:
        return no_data_figure("Resolution sweep: success and planning time per arm", path)
    plt = pyplot()
    arms = ordered((r["arm"] for r in rows), list(ARMS))
    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(10.0, 3.6))
    for goal in ordered((r["goal"] for r in rows), GOAL_ORDER):
        mine = {r["arm"]: r for r in rows if r["goal"] == goal}
        xs = [i for i, a in enumerate(arms) if a in mine]
        ax_s.plot(xs, [100 * mine[arms[i]]["success_rate"] for i in xs], marker="o", label=goal)
        times = [(i, mine[arms[i]]["mean_planning_time_s"]) for i in xs]
        times = [(i, t) for i, t in times if t is not None]
        ax_t.plot([i for i, _ in times], [t for _, t in times], marker="o", label=goal)
    for ax, label in ((ax_s, "success rate [%]"), (ax_t, "mean planning time, successes [s]")):
        ax.set_xticks(range(len(arms)), arms)
        ax.set_xlabel("leaf arm")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    ax_s.set_ylim(0, 105)
    ax_s.legend(fontsize=8)
    fig.suptitle("Resolution sweep: success and planning time per arm")
    return save_figure(fig, path)


def build_sweep_report(out_dir: str | os.PathLike[str]) -> ReportFiles:
    """Rebuild ``OUT/report.md`` and the sweep figures from ``OUT/results.jsonl``.

    Always writes the report; invalid lines are skipped and listed, figures
    without data say "no data".

    Raises:
        ReportError: ``report.md`` cannot be written.
    """
    out_dir = Path(out_dir)
    loaded = load_results(out_dir)
    records = loaded.latest()
    rows = arm_rows(records)
    figures = [
        figure_boxels_vs_leaf(rows, out_dir / "figures" / "fig5_10_boxel_count_vs_leaf.png"),
        figure_success_time(rows, out_dir / "figures" / "sweep_success_time.png"),
    ]
    lines = [
        "# Free-space resolution sweep",
        "",
        f"Recomputed from `results.jsonl` ({len(records)} record(s)) by "
        "`python -m experiments.sweep --report-only`. Variant `semantic`; the leaf is the "
        "arm's floor (1.5x / 2x: multiples of each scene's auto leaf).",
        "",
    ]
    if not records:
        lines += ["**No valid record to report**; the table is empty.", ""]
    if loaded.corrupt:
        lines += [f"**{len(loaded.corrupt)} corrupt line(s) skipped:**", ""]
        lines += [f"- {c}" for c in loaded.corrupt] + [""]
    lines += [
        "| goal | arm | mean leaf [cm] | n | success | mean plan time [s] (successes) | "
        "timed out | mean boxels | mean free-space boxels |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        leaf_cm = None if r["mean_leaf_m"] is None else 100 * r["mean_leaf_m"]
        lines.append(
            f"| {r['goal']} | {r['arm']} | {fmt_num(leaf_cm, 1)} | {r['n']} | "
            f"{fmt_pct(r['success_rate'])} ({r['successes']}/{r['n']}) | "
            f"{fmt_num(r['mean_planning_time_s'])} | {r['timed_out']} | "
            f"{fmt_num(r['mean_total'], 1)} | {fmt_num(r['mean_free_space'], 1)} |"
        )
    walls = [r["wall_time_s"] for r in records if r.get("wall_time_s") is not None]
    if walls:
        lines += ["", f"Median episode wall time {statistics.median(walls):.1f} s."]
    lines += ["", "## Figures", ""]
    lines += [f"![{f.stem}]({os.path.relpath(f, out_dir)})" for f in figures]
    report = out_dir / "report.md"
    try:
        report.write_text("\n".join(lines) + "\n")
    except OSError as exc:
        raise ReportError(f"cannot write {str(report)!r}: {exc.strerror or exc}", report) from exc
    return ReportFiles(report, figures, len(records), len(loaded.corrupt))


# ---------------------------------------------------------------------------
# CLI.


def build_parser() -> argparse.ArgumentParser:
    """CLI of the sweep."""
    p = argparse.ArgumentParser(
        prog="python -m experiments.sweep",
        description="Free-space resolution sweep of the semantic variant (thesis 5.4.6): "
        "arms 1mm, 1cm, 5cm, auto, 10cm, 1.5x, 2x auto; writes OUT/results.jsonl, "
        "OUT/report.md, OUT/figures/.",
        epilog=__doc__.split("Examples::", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--arms", default=",".join(ARMS), help=f"comma list of arms (default {','.join(ARMS)})"
    )
    p.add_argument("--goals", default=",".join(DEFAULT_GOALS), help="comma list of goals")
    p.add_argument(
        "--difficulties", default=",".join(map(str, DEFAULT_DIFFICULTIES)), help="default 2,3"
    )
    p.add_argument("--seeds", default=str(DEFAULT_SEEDS), help="a count N, a list or a range")
    p.add_argument("--budget", type=float, default=DEFAULT_BUDGET_S, metavar="SECONDS")
    p.add_argument("--backend", choices=BACKEND_NAMES, default="mujoco")
    add_runner_flags(p, DEFAULT_OUT, SWEEP.spec)
    add_rerun_flags(p)
    p.add_argument("--dry-run", action="store_true", help="list the cells and exit")
    p.add_argument(
        "--report-only", metavar="OUT", default=None, help="only rebuild the report of OUT"
    )
    return p


def cells_from_args(args: argparse.Namespace) -> list[Cell]:
    """The sweep's cells, every flag checked first (raises :class:`FlagError`)."""
    arms = parse_choices("--arms", args.arms, tuple(ARMS))
    goals = parse_choices("--goals", args.goals, GOALS)
    difficulties = parse_ints("--difficulties", args.difficulties)
    check_difficulties("--difficulties", args.difficulties, difficulties, goals)
    seeds = parse_seeds("--seeds", args.seeds)
    check_cell_count(args.seeds, arms, goals, difficulties, seeds)
    check_budget(args.budget)
    check_runner_flags(args)
    cells = sweep_cells(arms, goals, difficulties, seeds, args.budget, args.backend)
    return with_recordings(cells, args)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; 0 done, 1 no valid record to report, 2 bad input, 130/143 stopped."""
    args = build_parser().parse_args(argv)
    if args.report_only:
        if not Path(args.report_only).is_dir():
            print(
                f"error: {args.report_only!r} is not a directory holding results.jsonl",
                file=sys.stderr,
            )
            return 1
        try:
            files = build_sweep_report(args.report_only)
        except ReportError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(f"wrote {files.report} and {len(files.figures)} figure(s)")
        return 0 if files.records else 1
    try:
        cells = cells_from_args(args)
    except FlagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        for cell in cells:
            print(cell.key())
        return 0
    started = time.monotonic()
    try:
        summary = run_cells_from_args(cells, args, SWEEP, desc="sweep")
    except ExperimentError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if summary.finished or summary.skipped:
        files = build_sweep_report(args.out)
        print(files.report.read_text())
    print(
        f"wall time {time.monotonic() - started:.0f} s: {summary.finished} cell(s) run, "
        f"{summary.skipped} skipped; exit reasons {dict(summary.exit_reasons)}",
        file=sys.stderr,
    )
    return summary.exit_code


if __name__ == "__main__":
    sys.exit(main())
