"""Compare physics backends on the same seeds: ``python -m experiments.backends``.

Every (goal, difficulty, seed) runs twice, once on MuJoCo and once on
PyBullet, with the same planner and the same seeded scene: the planner's
collision/IK model is its own MuJoCo model built from the belief, so only the
physics that executes the plan (and perceives the scene) changes. Episodes go
through :func:`experiments.runner.run_cells` (one child process each, hard
kill past the budget, resume), their records to ``OUT/results.jsonl``.

Then each seed's two records are paired and compared:

- success and exit reason on each backend, and whether they agree;
- planning time (inside planner calls) and wall time [s];
- whether the executed plans are the same, and where they first differ;
- divergence: for every object in both final states, the distance between
  its final positions [m] and the angle between its final orientations [rad].

Outputs: ``OUT/pairs.jsonl`` (one paired row per seed), ``OUT/backends.md``
(summary table per goal plus every disagreement with both exit reasons and
messages) and ``OUT/backends.png`` (success per goal and backend; divergence
per goal). ``--report-only`` rebuilds them from an existing results file.

Examples::

    python -m experiments.backends --goals holding stack --seeds 3 --difficulties 2 --budget 60
    python -m experiments.backends --out out/backends --report-only
    python -m experiments.backends --bench
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from experiments.backend_pairs import (
    BACKEND_PAIR,
    PARTING_KINDS,
    PairedEpisode,
    pair_records,
    summarise,
)
from experiments.cli_args import (
    MAX_VALUES,
    FlagError,
    check_budget,
    check_difficulties,
    check_workers,
)
from experiments.episodes import GOALS as EPISODE_GOALS
from experiments.episodes import VARIANTS

__all__ = [
    "write_table",
    "write_figure",
    "comparison_cells",
    "bench_backends",
    "main",
]

GOALS = EPISODE_GOALS  # the episode goals, in report order


# --- outputs ----------------------------------------------------------------------


def _fmt(v: float | None, digits: int = 2) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _reasons(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{k} {n}" for k, n in sorted(counts.items(), key=lambda kv: -kv[1])) or "-"


def _parting(p: PairedEpisode, a: str, b: str) -> str:
    if p.first_event_difference is None:
        return "; agent logs identical"
    x, y = (t[:200] or "(log ends)" for t in p.first_event_difference)
    return f"; logs first differ at: {a} `{x}` / {b} `{y}`"


def write_table(
    pairs: Sequence[PairedEpisode], path: Path, backends: Sequence[str] = BACKEND_PAIR
) -> str:
    """Write the markdown report (summary per goal, then every disagreement); returns its text."""
    a, b = backends[:2]
    lines = [
        f"# Physics backends: {a} vs {b}",
        "",
        f"Same seeds, same planner; {len(pairs)} paired episode(s). Success in %, times are means "
        "over all episodes [s], divergence is the largest final object position difference "
        "per seed [mm] (median / max over seeds).",
        "",
        f"| goal | n | success {a} | success {b} | diff [pts] | agree | same plan | "
        f"plan {a} [s] | plan {b} [s] | wall {a} [s] | wall {b} [s] | divergence [mm] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summarise(pairs, backends):
        med = None if s.median_divergence_m is None else 1000 * s.median_divergence_m
        mx = None if s.max_divergence_m is None else 1000 * s.max_divergence_m
        lines.append(
            f"| {s.goal} | {s.episodes} | {_fmt(s.rate(a), 1)} ({s.successes[a]}) | "
            f"{_fmt(s.rate(b), 1)} ({s.successes[b]}) | {_fmt(s.rate(b) - s.rate(a), 1)} | "
            f"{s.agreements}/{s.episodes} | {s.same_plans}/{s.episodes} | "
            f"{_fmt(s.mean_planning_s[a])} | {_fmt(s.mean_planning_s[b])} | "
            f"{_fmt(s.mean_wall_s[a])} | {_fmt(s.mean_wall_s[b])} | {_fmt(med, 1)} / {_fmt(mx, 1)} |"
        )
    lines += ["", "## Exit reasons", "", f"| goal | {a} | {b} |", "|---|---|---|"]
    for s in summarise(pairs, backends):
        lines.append(
            f"| {s.goal} | {_reasons(s.exit_reasons[a])} | {_reasons(s.exit_reasons[b])} |"
        )
    lines += ["", "## Disagreements (success differs)", ""]
    disagreements = [p for p in pairs if not p.agree]
    if not disagreements:
        lines.append("None.")
    for p in disagreements:
        lines.append(
            f"- {p.goal} d={p.difficulty} seed={p.seed}: {a} {p.exit_reason[a]} "
            f"({p.message[a][:160] or '-'}); {b} {p.exit_reason[b]} ({p.message[b][:160] or '-'}); "
            f"plans {'identical' if p.same_plan else f'differ from action {p.first_plan_difference}'}; "
            f"max divergence {_fmt(None if p.max_divergence_m is None else 1000 * p.max_divergence_m, 1)} mm"
            + _parting(p, a, b)
        )
    lines += ["", "## Where the two runs of a seed part (first differing agent log line)", ""]
    goals = [g for g in GOALS if any(p.goal == g for p in pairs)]
    lines += [f"| cause | {' | '.join(goals)} | meaning |", "|---|" + "---|" * len(goals) + "---|"]
    kinds = Counter((p.goal, p.parting) for p in pairs)
    lines.append(
        "| logs identical | "
        + " | ".join(str(kinds[(g, None)]) for g in goals)
        + " | the same course on both |"
    )
    for kind, meaning in PARTING_KINDS.items():
        if any(kinds[(g, kind)] for g in goals):
            lines.append(
                f"| {kind} | "
                + " | ".join(str(kinds[(g, kind)]) for g in goals)
                + f" | {meaning} |"
            )
    parted = [p for p in pairs if p.agree and p.first_event_difference is not None]
    lines += ["", "## Same verdict, different course (agent logs part)", ""]
    if not parted:
        lines.append("None.")
    for p in parted:
        lines.append(
            f"- {p.goal} d={p.difficulty} seed={p.seed} ({p.exit_reason[a]})" + _parting(p, a, b)
        )
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    return text


def write_figure(
    pairs: Sequence[PairedEpisode], path: Path, backends: Sequence[str] = BACKEND_PAIR
) -> None:
    """Success per goal and backend (bars) and per-seed divergence per goal (points, log mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summaries = [s for s in summarise(pairs, backends) if s.goal != "all"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    x = np.arange(len(summaries))
    width = 0.38
    for i, backend in enumerate(backends[:2]):
        rates = [s.rate(backend) for s in summaries]
        bars = ax1.bar(x + (i - 0.5) * width, rates, width, label=backend)
        for bar, s in zip(bars, summaries, strict=True):
            ax1.annotate(
                f"{s.successes[backend]}/{s.episodes}",
                (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                ha="center",
                va="bottom",
                fontsize=8,
            )
    ax1.set_xticks(x, [s.goal for s in summaries])
    ax1.set_ylim(0, 125)
    ax1.set_yticks(range(0, 101, 20))
    ax1.set_ylabel("success [%]")
    ax1.set_title("success on the same seeds")
    ax1.legend(loc="upper center", ncol=2, fontsize=8)
    for i, s in enumerate(summaries):
        sel = [p for p in pairs if p.goal == s.goal and p.max_divergence_m is not None]
        vals = np.maximum([1000 * p.max_divergence_m for p in sel], 1e-3)
        jitter = np.linspace(-0.15, 0.15, len(sel)) if len(sel) > 1 else np.zeros(len(sel))
        for same_course in (True, False):
            mask = np.array([(p.parting is None) == same_course for p in sel], bool)
            if not mask.any():
                continue
            colours = [
                "tab:green" if p.agree else "tab:red" for p, m in zip(sel, mask, strict=True) if m
            ]
            ax2.scatter(
                (i + jitter)[mask],
                vals[mask],
                s=22,
                marker="o" if same_course else "^",
                facecolors=colours if same_course else "none",
                edgecolors=colours,
                label=("same course" if same_course else "courses part") if i == 0 else None,
            )
    ax2.set_yscale("log")
    ax2.set_xticks(x, [s.goal for s in summaries])
    ax2.set_xlim(-0.5, max(len(summaries) - 0.5, 0.5))
    ax2.set_ylabel("max final object position difference [mm]")
    ax2.set_title("per-seed divergence (red: verdicts differ)")
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- engine costs -------------------------------------------------------------------


def bench_backends(
    repeats: int = 7, goal: str = "holding", difficulty: int = 3, seed: int = 0
) -> dict:
    """Median costs of each backend on one generated scene.

    Measures: world build [ms]; one physics step with the arm holding [us];
    a 1 s joint-space move (simulated/wall time ratio); one ray of a
    1024-ray batch from the camera [us]; a camera frame (RGB, depth,
    segmentation) [ms]; the oracle ``detect`` [ms].
    """
    import time

    from sim.engines.registry import make_backend
    from sim.perception.oracle import detect
    from sim.scenes import generate_scene

    scene = generate_scene(goal, difficulty, seed)
    cam = scene.cameras[0]
    rng = np.random.default_rng(0)
    targets = rng.uniform([0.25, -0.35, 0.0], [0.8, 0.35, 0.2], size=(1024, 3))
    out = {}
    for name in BACKEND_PAIR:
        costs: dict[str, list[float]] = {
            k: [] for k in ("build_ms", "step_us", "move_rt", "ray_us", "render_ms", "detect_ms")
        }
        for _ in range(repeats):
            t = time.perf_counter()
            backend = make_backend(name, scene)
            costs["build_ms"].append(1e3 * (time.perf_counter() - t))
            try:
                q0 = backend.arm_q()
                t = time.perf_counter()
                backend.step(200)
                costs["step_us"].append(1e6 * (time.perf_counter() - t) / 200)
                t = time.perf_counter()
                report = backend.follow_trajectory(np.array([q0 + 0.5, q0]), max_joint_speed=1.0)
                costs["move_rt"].append(report.duration / (time.perf_counter() - t))
                origins = np.repeat(np.asarray(cam.pos, float)[None], len(targets), axis=0)
                t = time.perf_counter()
                backend.ray_cast(origins, targets)
                costs["ray_us"].append(1e6 * (time.perf_counter() - t) / len(targets))
                backend.render(cam.name)
                t = time.perf_counter()
                backend.render(cam.name)
                costs["render_ms"].append(1e3 * (time.perf_counter() - t))
                t = time.perf_counter()
                detect(backend)
                costs["detect_ms"].append(1e3 * (time.perf_counter() - t))
            finally:
                backend.close()
        out[name] = {k: statistics.median(v) for k, v in costs.items()}
    return {
        "scene": f"{goal} d={difficulty} seed={seed}",
        "camera": f"{cam.width}x{cam.height}",
        "repeats": repeats,
        "backends": out,
    }


def print_bench(result: dict) -> None:
    """The bench figures as a small table on stdout."""
    rows = [
        ("build_ms", "world build [ms]"),
        ("step_us", "physics step [us]"),
        ("move_rt", "1 s move: sim time / wall time"),
        ("ray_us", "ray cast, per ray of 1024 [us]"),
        ("render_ms", f"camera frame {result['camera']} [ms]"),
        ("detect_ms", "oracle detect [ms]"),
    ]
    names = list(result["backends"])
    print(f"scene {result['scene']}, medians of {result['repeats']}")
    print(f"| figure | {' | '.join(names)} |")
    print("|---|" + "---|" * len(names))
    for key, label in rows:
        print(
            f"| {label} | " + " | ".join(f"{result['backends'][n][key]:.3g}" for n in names) + " |"
        )


# --- running ------------------------------------------------------------------------


def comparison_cells(
    goals: Sequence[str],
    difficulties: Sequence[int],
    seeds: Sequence[int],
    budget: float,
    variant: str = "semantic",
) -> list:
    """The runner cells: every (goal, difficulty, seed) on each backend, adjacent."""
    from experiments.results import Cell

    return [
        Cell(goal=g, difficulty=d, seed=s, variant=variant, budget=budget, backend=b)
        for g in goals
        for d in difficulties
        for s in seeds
        for b in BACKEND_PAIR
    ]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m experiments.backends",
        description=(
            "Run the same seeded episodes on MuJoCo and on PyBullet and compare them: success, "
            "exit reasons, planning and wall time, and the final pose difference of every object. "
            "Writes OUT/results.jsonl (episode records), OUT/pairs.jsonl (one row per seed), "
            "OUT/backends.md (tables) and OUT/backends.png (figure)."
        ),
        epilog="Example: python -m experiments.backends --goals holding --seeds 3 --difficulties 2 --budget 60",
    )
    p.add_argument(
        "--goals", nargs="+", choices=GOALS, default=list(GOALS), help="goals (default: all three)"
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=8,
        metavar="N",
        help="seeds 0..N-1 per cell (default 8, as the headline)",
    )
    p.add_argument("--first-seed", type=int, default=0, metavar="S", help="first seed (default 0)")
    p.add_argument(
        "--difficulties",
        nargs="+",
        type=int,
        default=[2, 3, 4],
        metavar="D",
        help="difficulties (default: 2 3 4, as the headline)",
    )
    p.add_argument(
        "--budget",
        type=float,
        default=120.0,
        metavar="S",
        help="wall budget per episode [s] (default 120)",
    )
    p.add_argument(
        "--variant",
        choices=VARIANTS,
        default="semantic",
        help="partition variant (default semantic)",
    )
    p.add_argument(
        "--out",
        default="out/backends",
        metavar="DIR",
        help="output directory (default out/backends)",
    )
    p.add_argument(
        "--workers", type=int, default=1, help="parallel episodes (default 1: timings comparable)"
    )
    p.add_argument(
        "--resume", action="store_true", help="skip episodes already in OUT/results.jsonl"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="move an existing OUT/results.jsonl aside first"
    )
    p.add_argument(
        "--report-only", action="store_true", help="only rebuild the outputs from OUT/results.jsonl"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--bench",
        action="store_true",
        help="only measure each engine's costs (build, step, move, rays, camera) on one scene; "
        "--json prints them as JSON",
    )
    p.add_argument("--json", action="store_true", help="with --bench: JSON on stdout")
    return p


def check_flags(args: argparse.Namespace) -> None:
    """Every flag checked before any episode runs (raises :class:`FlagError`)."""
    if not 1 <= args.seeds <= MAX_VALUES:
        raise FlagError("--seeds", args.seeds, f"a seed count from 1 to {MAX_VALUES}")
    if args.first_seed < 0:
        raise FlagError("--first-seed", args.first_seed, "seeds are integers >= 0")
    text = " ".join(map(str, args.difficulties))
    check_difficulties("--difficulties", text, args.difficulties, args.goals)
    check_budget(args.budget)
    check_workers(args.workers)
    if args.resume and args.overwrite:
        raise FlagError("--overwrite", True, "use either --resume or --overwrite")


def report(out: Path) -> list[PairedEpisode]:
    """Pair the records of ``OUT/results.jsonl`` and write pairs.jsonl, backends.md, backends.png."""
    from experiments.results import RESULTS_FILENAME, load_results

    loaded = load_results(out / RESULTS_FILENAME)
    for line in loaded.corrupt:
        print(f"warning: {out / RESULTS_FILENAME}: {line}", file=sys.stderr)
    pairs = pair_records(loaded.records)
    with open(out / "pairs.jsonl", "w") as fh:
        for p in pairs:
            fh.write(json.dumps(p.to_dict()) + "\n")
    text = write_table(pairs, out / "backends.md")
    if pairs:
        write_figure(pairs, out / "backends.png")
    print(text)
    print(
        f"wrote {out / 'pairs.jsonl'}, {out / 'backends.md'}"
        + (f", {out / 'backends.png'}" if pairs else "")
    )
    return pairs


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        check_flags(args)
    except FlagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.bench:
        result = bench_backends()
        if args.json:
            print(json.dumps(result))
        else:
            print_bench(result)
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        from experiments.errors import ExperimentError
        from experiments.runner import run_cells

        seeds = range(args.first_seed, args.first_seed + args.seeds)
        cells = comparison_cells(args.goals, args.difficulties, seeds, args.budget, args.variant)
        try:
            summary = run_cells(
                cells,
                out,
                workers=args.workers,
                resume=args.resume,
                overwrite=args.overwrite,
                progress=not args.no_progress,
                desc="backends",
            )
        except ExperimentError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(
            f"{summary.finished} episode(s) run, {summary.skipped} skipped, in {summary.wall_time_s:.1f} s",
            file=sys.stderr,
        )
        if summary.interrupted:
            return summary.exit_code
    report(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
