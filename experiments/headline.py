"""The headline protocol (thesis Chapter 5): ``python -m experiments.headline``.

Runs goals x variants x difficulties x seeds, one episode per cell, each in
its own worker process under a wall-clock budget, appends every record to
``OUT/results.jsonl`` as it finishes, then rebuilds ``OUT/report.md`` and
``OUT/figures/*.png`` (Table 5.1 beside the thesis's values, Figures
5.4-5.12) and prints Table 5.1.

The defaults (3 goals x 3 variants x difficulties 2, 3, 4 x 8 seeds = 216
cells, 120 s budget) take about 3-5 minutes on 2 cores (measured on the
shared 2-core machine: 152 s at commit b935d60, 7 min 03 s at 767acf6, 9 min
at 0.1.0's aa5db21; 0.7 to 1.4 s of wall time per cell with 2 workers). The thesis's
full protocol is ``--seeds 30 --budget 1800`` (810 cells); on a cluster add
``--ray auto``.

Examples::

    python -m experiments.headline
    python -m experiments.headline --goals holding --variants semantic,uniform --seeds 5
    python -m experiments.headline --seeds 30 --budget 1800 --out out/full --ray auto
    python -m experiments.headline --resume          # continue an interrupted run
    python -m experiments.headline --family clutter --difficulties 8,12 --seeds 8
    python -m experiments.headline --rerun-dir out/rrd --rerun-cells holding:2:0   # record cells
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from boxels.hand_camera import CAMERA_SETTINGS
from experiments.cli_args import (
    FlagError,
    add_runner_flags,
    check_budget,
    check_cell_count,
    check_cell_settings,
    check_difficulties,
    check_runner_flags,
    parse_choices,
    parse_ints,
    parse_seeds,
    run_cells_from_args,
)
from experiments.episodes import BACKEND_NAMES, GOALS, PERCEPTIONS, VARIANTS
from experiments.errors import ExperimentError
from experiments.rerun_cells import add_rerun_flags, with_recordings
from experiments.results import Cell
from experiments.runner import EPISODE, RunSummary
from sim.scenes import DEFAULT_FAMILY, FAMILIES
from sim.scenes.families import ranges_text

DEFAULT_DIFFICULTIES = (2, 3, 4)
DEFAULT_SEEDS = 8
DEFAULT_BUDGET_S = 120.0
DEFAULT_OUT = "out/headline"


def headline_cells(
    goals: Sequence[str],
    variants: Sequence[str],
    difficulties: Sequence[int],
    seeds: Sequence[int],
    budget: float,
    backend: str = "mujoco",
    cameras: str = "front",
    family: str = DEFAULT_FAMILY,
    perception: str = "oracle",
) -> list[Cell]:
    """The protocol's cells, seed-major so a partial run covers every (goal, variant).

    Args:
        goals, variants, difficulties, seeds: the axes.
        budget: wall-clock budget per episode [s].
        backend: physics backend.
        cameras: ``front``, ``hand`` or ``front,hand``.
        family: the scene family of every cell (one family per run).
        perception: ``oracle`` or ``depth`` (see ``experiments.episode --perception``).
    """
    return [
        Cell(
            goal,
            difficulty,
            seed,
            variant,
            budget=budget,
            backend=backend,
            cameras=cameras,
            family=family,
            perception=perception,
        )
        for seed in seeds
        for difficulty in difficulties
        for goal in goals
        for variant in variants
    ]


def build_parser() -> argparse.ArgumentParser:
    """CLI of the headline protocol."""
    p = argparse.ArgumentParser(
        prog="python -m experiments.headline",
        description=(
            "Run the thesis's headline evaluation (goals x variants x difficulties x seeds, one "
            "episode per cell) and write OUT/results.jsonl, OUT/report.md and OUT/figures/. "
            "Defaults: about 3-5 minutes on 2 cores. The thesis's protocol: --seeds 30 --budget 1800."
        ),
        epilog=__doc__.split("Examples::", 1)[1] if "Examples::" in __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--family",
        default=DEFAULT_FAMILY,
        help=f"scene family of every cell, one per run: {', '.join(FAMILIES)} "
        f"(default {DEFAULT_FAMILY}; see python -m sim.scenes generate --help)",
    )
    p.add_argument(
        "--goals",
        default=None,
        help=f"comma list of goals (default: all the family builds; thesis: {','.join(GOALS)})",
    )
    p.add_argument(
        "--variants",
        default=",".join(VARIANTS),
        help=f"comma list of variants (default all: {','.join(VARIANTS)})",
    )
    p.add_argument(
        "--difficulties",
        default=",".join(map(str, DEFAULT_DIFFICULTIES)),
        help="comma list or range of difficulties: occluders (thesis: holding 1-6, "
        "find-and-tray-stack 1-5) or tower height (thesis: stack 2-5), per family ("
        + "; ".join(f"{name}: {ranges_text(name)}" for name in FAMILIES)
        + "); default 2,3,4",
    )
    p.add_argument(
        "--seeds",
        default=str(DEFAULT_SEEDS),
        help=f"a count N (seeds 0..N-1), a list 0,4,7 or a range 10-19; default {DEFAULT_SEEDS}",
    )
    p.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET_S,
        metavar="SECONDS",
        help=f"wall-clock budget per episode (default {DEFAULT_BUDGET_S:g}; thesis 1800)",
    )
    p.add_argument("--backend", choices=BACKEND_NAMES, default="mujoco", help="physics backend")
    p.add_argument(
        "--cameras",
        choices=CAMERA_SETTINGS,
        metavar="|".join(CAMERA_SETTINGS),
        default="front",
        help="front (the fixed camera, default), hand (the wrist camera only) or front,hand",
    )
    p.add_argument(
        "--perception",
        choices=PERCEPTIONS,
        default="oracle",
        help="oracle: ray casts at the true poses (the thesis's); depth: rendered depth and "
        "colour images (docs/depth_perception.md); clairvoyant: every object at its true "
        "pose and no unknown space (the stress protocol's baseline); default oracle",
    )
    add_runner_flags(p, DEFAULT_OUT, EPISODE.spec)
    add_rerun_flags(p)
    p.add_argument("--no-report", action="store_true", help="do not rebuild the report at the end")
    p.add_argument("--dry-run", action="store_true", help="list the cells and exit")
    return p


def cells_from_args(args: argparse.Namespace) -> list[Cell]:
    """The cells the flags ask for, every flag checked first.

    Raises:
        FlagError: the first bad flag, with what is valid.
    """
    if args.family not in FAMILIES:
        raise FlagError("--family", args.family, f"valid values: {', '.join(FAMILIES)}")
    family_goals = tuple(FAMILIES[args.family].difficulties)
    goals = parse_choices("--goals", args.goals or ",".join(family_goals), GOALS)
    variants = parse_choices("--variants", args.variants, VARIANTS)
    difficulties = parse_ints("--difficulties", args.difficulties)
    check_difficulties("--difficulties", args.difficulties, difficulties, goals, args.family)
    seeds = parse_seeds("--seeds", args.seeds)
    check_cell_count(args.seeds, goals, variants, difficulties, seeds)
    check_budget(args.budget)
    check_runner_flags(args)
    cells = headline_cells(
        goals,
        variants,
        difficulties,
        seeds,
        args.budget,
        args.backend,
        args.cameras,
        args.family,
        args.perception,
    )
    check_cell_settings(cells)
    return with_recordings(cells, args)


def write_summary(out: Path, summary: RunSummary, args: argparse.Namespace) -> Path:
    """``OUT/summary.json``: the run's counts, wall time and Table 5.1 rows."""
    from experiments.aggregate import table_5_1
    from experiments.results import load_results

    records = load_results(out).latest()
    data = {
        "command": " ".join(["python -m experiments.headline", *sys.argv[1:]]),
        "family": args.family,
        "wall_time_s": round(summary.wall_time_s, 2),
        "workers": args.workers or (None if args.ray else os.cpu_count()),
        "ray": args.ray,
        "cells": summary.total,
        "skipped": summary.skipped,
        "rerun": summary.rerun,
        "finished": summary.finished,
        "interrupted": summary.interrupted,
        "stopped_by": summary.stopped_by,
        "exit_reasons_this_run": dict(summary.exit_reasons),
        "corrupt_lines": [str(c) for c in summary.corrupt],
        "table_5_1": [asdict(r) for r in table_5_1(records)] if records else [],
    }
    path = out / "summary.json"
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI entry point.

    Returns:
        0 when the run finished, 2 on bad arguments, an unwritable or busy
        output, or an unusable Ray cluster; 130 after Ctrl-C and 143 after
        SIGTERM (records so far are kept; rerun with ``--resume``).
    """
    args = build_parser().parse_args(argv)
    try:
        cells = cells_from_args(args)
    except FlagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        for cell in cells:
            print(cell.key())
        print(f"{len(cells)} cells", file=sys.stderr)
        return 0
    out = Path(args.out)
    print(
        f"headline: family {args.family}, {len(cells)} cells, budget {args.budget:g} s, "
        f"{'ray ' + args.ray if args.ray else f'{args.workers or os.cpu_count()} worker(s)'}, "
        f"results in {out / 'results.jsonl'}",
        file=sys.stderr,
    )
    started = time.monotonic()
    try:
        summary = run_cells_from_args(cells, args, EPISODE, desc="headline")
    except ExperimentError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_summary(out, summary, args)
    if not args.no_report and (summary.finished or summary.skipped):
        from experiments.aggregate import table_5_1
        from experiments.report import build_report, render_table_5_1
        from experiments.results import load_results

        files = build_report(out)
        print(render_table_5_1(table_5_1(load_results(out).latest())))
        print(f"\nreport: {files.report} ({len(files.figures)} figures in {out / 'figures'})")
    print(
        f"wall time {time.monotonic() - started:.0f} s: {summary.finished} cell(s) run, "
        f"{summary.skipped} skipped (already done); exit reasons {dict(summary.exit_reasons)}",
        file=sys.stderr,
    )
    return summary.exit_code


if __name__ == "__main__":
    sys.exit(main())
