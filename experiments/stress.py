"""The stress protocol: ``python -m experiments.stress``.

Per scene family and goal (a *ladder*, :mod:`experiments.ladder`) it raises
the difficulty one step at a time from the family's lowest, N seeds per
step, until a step's success rate falls below the threshold or the family's
(or ``--max-difficulty``'s) maximum is reached. Every episode also runs
clairvoyant (the true scene, hidden objects included) for the price of not
knowing (:mod:`experiments.price`). Cells go through the headline's runner:
own worker process per cell, hard kill, ``OUT/results.jsonl``, ``--resume``
(finished steps are read from the file and not run again), a tqdm bar per
round, ``--ray``. Then ``OUT/report.md``, ``OUT/report.json`` and
``OUT/figures/stress_<family>.png`` (:mod:`experiments.stress_report`).

A stress cell runs two episodes of ``--budget`` each, so its hard kill comes
``--grace`` seconds after twice the budget.

The defaults are every registered family and its goals, 8 seeds, 60 s
budget; the thesis family alone (120 cells) took 34 min with 1 worker on a
2-core machine loaded about sixfold (docs/results/stress/thesis/).
A run at the thesis's scale: ``--seeds 30 --budget 1800``.

Examples::

    python -m experiments.stress
    python -m experiments.stress --families thesis --goals holding --seeds 4 --workers 1
    python -m experiments.stress --families thesis --seeds 30 --budget 1800 --ray auto
    python -m experiments.stress --resume            # continue an interrupted run
    python -m experiments.stress_report out/stress   # rebuild the report
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from boxels.hand_camera import CAMERA_SETTINGS
from experiments.cli_args import (
    FlagError,
    add_runner_flags,
    check_budget,
    check_runner_flags,
    parse_choices,
    parse_seeds,
    run_cells_from_args,
)
from experiments.episodes import BACKEND_NAMES, GOALS, difficulty_range
from experiments.errors import ExperimentError
from experiments.ladder import STRESS, Ladder, LadderResult, run_ladders
from experiments.results import Cell, load_results
from experiments.runner import RunSummary
from experiments.stress_report import DEFAULT_THRESHOLD, build_stress_report, check_threshold
from sim.scenes import FAMILIES

DEFAULT_SEEDS = 8
DEFAULT_BUDGET_S = 60.0
DEFAULT_OUT = "out/stress"


def build_parser() -> argparse.ArgumentParser:
    """CLI of the stress protocol."""
    families = ",".join(FAMILIES)
    p = argparse.ArgumentParser(
        prog="python -m experiments.stress",
        description=(
            "Raise each family's difficulty per goal until success falls below the threshold; "
            "each episode also runs clairvoyant for the price of not knowing. Writes "
            "OUT/results.jsonl, OUT/report.md, OUT/report.json and OUT/figures/."
        ),
        epilog=__doc__.split("Examples::", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--families",
        default=families,
        help=f"comma list of scene families (default all: {families})",
    )
    p.add_argument(
        "--goals",
        default=None,
        help=f"comma list of goals (default: every goal of each family; any of {', '.join(GOALS)})",
    )
    p.add_argument(
        "--seeds",
        default=str(DEFAULT_SEEDS),
        help=f"seeds per step: a count N (0..N-1), a list or a range (default {DEFAULT_SEEDS})",
    )
    p.add_argument(
        "--budget",
        type=float,
        default=DEFAULT_BUDGET_S,
        metavar="SECONDS",
        help=f"wall-clock budget per episode, each of the two runs (default {DEFAULT_BUDGET_S:g})",
    )
    p.add_argument(
        "--max-difficulty",
        type=int,
        default=None,
        metavar="D",
        help="highest step of any ladder (default: each family's maximum)",
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=DEFAULT_THRESHOLD,
        help=f"success rate below which a ladder stops, in (0, 1] (default {DEFAULT_THRESHOLD:g})",
    )
    p.add_argument("--backend", choices=BACKEND_NAMES, default="mujoco", help="physics backend")
    p.add_argument(
        "--cameras",
        choices=CAMERA_SETTINGS,
        metavar="|".join(CAMERA_SETTINGS),
        default="front",
        help="the real runs' cameras: front (default), hand or front,hand "
        "(the clairvoyant run needs none)",
    )
    add_runner_flags(p, DEFAULT_OUT, STRESS.spec)
    p.add_argument("--dry-run", action="store_true", help="list the ladders and exit")
    return p


def ladders_from_args(args: argparse.Namespace) -> list[Ladder]:
    """The ladders the flags ask for, every flag checked first.

    Raises:
        FlagError: the first bad flag, with what is valid.
    """
    families = parse_choices("--families", args.families, tuple(FAMILIES))
    offered = {f: tuple(FAMILIES[f].difficulties) for f in families}
    every_goal = tuple(dict.fromkeys(g for goals in offered.values() for g in goals))
    goals = every_goal if args.goals is None else parse_choices("--goals", args.goals, every_goal)
    parse_seeds("--seeds", args.seeds)
    check_budget(args.budget)
    check_threshold(args.threshold)
    check_runner_flags(args)
    ladders = []
    for family in families:
        for goal in (g for g in goals if g in offered[family]):
            lo, hi = difficulty_range(goal, family)
            ladders.append(Ladder(family, goal, lo, hi))
    if args.max_difficulty is not None:
        lowest = max(ladder.lowest for ladder in ladders)
        if args.max_difficulty < lowest:
            starts = ", ".join(f"{lad.name} {lad.lowest}" for lad in ladders)
            raise FlagError(
                "--max-difficulty",
                args.max_difficulty,
                f"an integer >= {lowest}, so every ladder has a step (lowest steps: {starts})",
            )
        ladders = [
            Ladder(lad.family, lad.goal, lad.lowest, min(lad.highest, args.max_difficulty))
            for lad in ladders
        ]
    return ladders


def write_summary(
    out: Path,
    args: argparse.Namespace,
    results: Sequence[LadderResult],
    summaries: Sequence[RunSummary],
    wall_time_s: float,
) -> Path:
    """``OUT/summary.json``: the command, wall time, cells run and each ladder's steps."""
    reasons: Counter = Counter()
    for s in summaries:
        reasons.update(s.exit_reasons)
    data = {
        "command": " ".join(["python -m experiments.stress", *sys.argv[1:]]),
        "wall_time_s": round(wall_time_s, 2),
        "workers": args.workers or (None if args.ray else os.cpu_count()),
        "ray": args.ray,
        "threshold": args.threshold,
        "budget_s": args.budget,
        "rounds": len(summaries),
        "cells_run": sum(s.finished for s in summaries),
        "cells_skipped": sum(s.skipped for s in summaries),
        "interrupted": any(s.interrupted for s in summaries),
        "exit_reasons_this_run": dict(reasons),
        "ladders": [
            {
                "family": r.ladder.family,
                "goal": r.ladder.goal,
                "range": [r.ladder.lowest, r.ladder.highest],
                "steps": [[s.difficulty, s.successes, s.n] for s in r.steps],
                "fell_below": r.fell_below,
            }
            for r in results
        ],
    }
    path = out / "summary.json"
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI entry point.

    Returns:
        0 when the run finished, 2 on bad arguments or an unusable output or cluster, 130/143 when stopped
        (records so far are kept; rerun with ``--resume``).
    """
    args = build_parser().parse_args(argv)
    try:
        ladders = ladders_from_args(args)
    except FlagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seeds = parse_seeds("--seeds", args.seeds)
    if args.dry_run:
        for lad in ladders:
            print(f"{lad.name} {lad.lowest}-{lad.highest}")
        print(f"{len(ladders)} ladder(s), {len(seeds)} seed(s) per step", file=sys.stderr)
        return 0
    out = Path(args.out)
    print(
        f"stress: {len(ladders)} ladder(s) ({', '.join(lad.name for lad in ladders)}), "
        f"{len(seeds)} seed(s) per step, budget {args.budget:g} s x 2 runs, threshold "
        f"{100 * args.threshold:g} %, results in {out / 'results.jsonl'}",
        file=sys.stderr,
    )
    # a stress cell runs two episodes: kill it only past both budgets and the grace
    runner_args = argparse.Namespace(**{**vars(args), "grace": args.grace + args.budget})
    rounds = [0]

    def run_step(cells: list[Cell], first: bool) -> RunSummary:
        rounds[0] += 1
        steps = sorted({f"{c.family}/{c.goal} d{c.difficulty}" for c in cells})
        step_args = runner_args
        if not first:  # later rounds continue this run's file
            step_args = argparse.Namespace(
                **{**vars(runner_args), "resume": True, "overwrite": False}
            )
        print(f"round {rounds[0]}: {', '.join(steps)}", file=sys.stderr)
        return run_cells_from_args(cells, step_args, STRESS, desc=f"stress round {rounds[0]}")

    started = time.monotonic()
    try:
        results, summaries = run_ladders(
            ladders,
            seeds,
            args.budget,
            args.threshold,
            run_step,
            lambda: load_results(out).latest(),
            backend=args.backend,
            cameras=args.cameras,
            resume=args.resume,
        )
    except ExperimentError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    wall = time.monotonic() - started
    out.mkdir(parents=True, exist_ok=True)
    write_summary(out, args, results, summaries, wall)
    files = build_stress_report(out, args.threshold)
    for r in results:
        steps = " ".join(f"d{s.difficulty} {s.successes}/{s.n}" for s in r.steps)
        end = f"below threshold at d{r.fell_below}" if r.fell_below is not None else "top reached"
        print(f"{r.ladder.name}: {steps}; {end}")
    print(f"\nreport: {files.report} ({len(files.figures)} figure(s) in {out / 'figures'})")
    print(
        f"wall time {wall:.0f} s: {sum(s.finished for s in summaries)} cell(s) run in "
        f"{len(summaries)} round(s)",
        file=sys.stderr,
    )
    return summaries[-1].exit_code if summaries else 0


if __name__ == "__main__":
    sys.exit(main())
