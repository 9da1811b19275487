"""Report of a stress run: ``python -m experiments.stress_report OUT [--threshold T]``.

Writes ``OUT/report.md``, ``OUT/report.json`` and one figure per family.

Rebuilt from ``OUT/results.jsonl`` alone (one record per cell key, the last
one written; :mod:`experiments.ladder` writes them). Per family, goal and
difficulty: episodes, success, false successes (a claimed success the
physics check refused; reported, never hidden), mean and p90 planning time
(over all episodes of the real run, failures included), mean wall time and
the price of not knowing (:mod:`experiments.price`); per ladder, the first
difficulty whose success fell below the threshold; per family, the exponent
``k`` of planning time ~ n^k (n = objects of the scene), fitted by least
squares on log-log axes over the episodes.

Like the headline's report it is always written: invalid lines are skipped
and listed, empty data gives empty tables and figures that say "no data".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments.aggregate import GOAL_ORDER, exit_reason_counts, group_by, mean_or_none, ordered
from experiments.cli_args import FlagError
from experiments.figures import draw_or_explain, no_data_figure, pyplot, save_figure
from experiments.price import step_price
from experiments.report import ReportError, ReportFiles, _errors_section, fmt_num, fmt_pct
from experiments.results import RESULTS_FILENAME, load_results

__all__ = [
    "DEFAULT_THRESHOLD",
    "StepRow",
    "Exponent",
    "record_family",
    "step_rows",
    "fell_below",
    "fit_exponent",
    "build_stress_report",
    "check_threshold",
]

#: Success rate below which a ladder stops (the issue's 50 %).
DEFAULT_THRESHOLD = 0.5


def record_family(record: dict[str, Any]) -> str:
    """The scene family of a record (a killed cell's record has it only in its cell), with
    its cameras and backend when not the defaults (``immovable [front,hand]``), so runs
    of one family with other settings in the same folder get rows of their own."""
    cell = record.get("cell") if isinstance(record.get("cell"), dict) else {}
    family = str(record.get("family") or cell.get("family") or "thesis")
    settings = [
        str(v)
        for key, default in (("cameras", "front"), ("backend", "mujoco"))
        if (v := record.get(key) or cell.get(key) or default) != default
    ]
    return f"{family} [{', '.join(settings)}]" if settings else family


def _percentile(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


@dataclass(frozen=True)
class StepRow:
    """One step (family, goal, difficulty) of the report.

    Attributes:
        family, goal, difficulty: the step.
        n, successes, false_successes: episodes, successes (physics-checked),
            claimed successes the physics check refused.
        mean_planning_time_s, p90_planning_time_s: over all real runs [s].
        mean_wall_time_s: real runs' wall time [s].
        price: mean price of not knowing, or None; price_n: episodes with a price.
        price_missing: episodes without a price, by reason (``PriceStatus``).
        clairvoyant_successes: clairvoyant runs that succeeded.
    """

    family: str
    goal: str
    difficulty: int
    n: int
    successes: int
    false_successes: int
    mean_planning_time_s: float | None
    p90_planning_time_s: float | None
    mean_wall_time_s: float | None
    price: float | None
    price_n: int
    price_missing: dict[str, int]
    clairvoyant_successes: int

    @property
    def success_rate(self) -> float:
        return self.successes / self.n if self.n else 0.0


def step_rows(records: Sequence[dict[str, Any]]) -> list[StepRow]:
    """One row per (family, goal, difficulty), families sorted, goals in the thesis's order."""
    keyed = [{**r, "_family": record_family(r)} for r in records]
    groups = group_by(keyed, "_family", "goal", "difficulty")
    rows = []
    for family in sorted({f for f, _, _ in groups}):
        goals = ordered((g for f, g, _ in groups if f == family), GOAL_ORDER)
        for goal in goals:
            for difficulty in sorted(d for f, g, d in groups if (f, g) == (family, goal)):
                group = groups[(family, goal, difficulty)]
                plans = [
                    float(r["planning_time_s"]) for r in group if _number(r.get("planning_time_s"))
                ]
                price = step_price(group)
                seers = [r["clairvoyant"] for r in group if isinstance(r.get("clairvoyant"), dict)]
                rows.append(
                    StepRow(
                        family=family,
                        goal=goal,
                        difficulty=difficulty,
                        n=len(group),
                        successes=sum(bool(r["success"]) for r in group),
                        false_successes=sum(r["exit_reason"] == "false_success" for r in group),
                        mean_planning_time_s=mean_or_none(plans),
                        p90_planning_time_s=_percentile(plans, 90),
                        mean_wall_time_s=mean_or_none(
                            r["wall_time_s"] for r in group if _number(r.get("wall_time_s"))
                        ),
                        price=price.mean,
                        price_n=price.n,
                        price_missing={s: n for s, n in price.statuses.items() if s != "ok"},
                        clairvoyant_successes=sum(bool(s.get("success")) for s in seers),
                    )
                )
    return rows


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def fell_below(rows: Sequence[StepRow], threshold: float) -> dict[tuple[str, str], int | None]:
    """(family, goal) -> the lowest difficulty whose success rate is below ``threshold`` (or None)."""
    out: dict[tuple[str, str], int | None] = {}
    for row in rows:
        key = (row.family, row.goal)
        out.setdefault(key, None)
        if out[key] is None and row.success_rate < threshold:
            out[key] = row.difficulty
    return out


@dataclass(frozen=True)
class Exponent:
    """Planning time ~ c * n^k, fitted on log-log axes over one family's episodes.

    Attributes:
        family: the family.
        k: the exponent, or None when it cannot be fitted (``why`` says why).
        log_c: intercept ln c [ln s], or None.
        r2: coefficient of determination of the log-log fit, or None.
        episodes: episodes in the fit (planning time > 0 and an object count).
        object_counts: distinct object counts among them.
        why: why there is no fit, or "".
    """

    family: str
    k: float | None
    log_c: float | None
    r2: float | None
    episodes: int
    object_counts: list[int]
    why: str = ""


def fit_exponent(family: str, records: Sequence[dict[str, Any]]) -> Exponent:
    """Least-squares fit of ln(planning time) = k ln(n) + ln c over ``records``."""
    points = [
        (int(r["scene_objects"]), float(r["planning_time_s"]))
        for r in records
        if _number(r.get("scene_objects"))
        and r["scene_objects"] > 0
        and _number(r.get("planning_time_s"))
        and r["planning_time_s"] > 0
    ]
    counts = sorted({n for n, _ in points})
    if len(counts) < 2:
        why = f"needs >= 2 distinct object counts, got {counts or 'none'}"
        return Exponent(family, None, None, None, len(points), counts, why)
    x = np.log([n for n, _ in points])
    y = np.log([t for _, t in points])
    k, log_c = np.polyfit(x, y, 1)
    residual = float(np.sum((y - (k * x + log_c)) ** 2))
    total = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - residual / total if total > 0 else None
    return Exponent(family, float(k), float(log_c), r2, len(points), counts)


def _difficulty_label(family: str) -> str:
    from sim.scenes import FAMILIES

    fam = FAMILIES.get(family)
    if fam is None:
        return "difficulty"
    meanings = "; ".join(f"{g}: {m}" for g, m in fam.difficulty_meaning.items())
    return f"difficulty ({meanings})"


def figure_family(family: str, rows: Sequence[StepRow], threshold: float, path: Path) -> Path:
    """Success rate and planning time (mean, p90 dashed) vs difficulty, one line per goal."""
    rows = [r for r in rows if r.family == family]
    title = f"Stress, family {family}: success and planning time vs difficulty"
    if not rows:
        return no_data_figure(title, path)
    plt = pyplot()
    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(10.5, 3.9))
    for i, goal in enumerate(ordered((r.goal for r in rows), GOAL_ORDER)):
        colour = f"C{i}"
        steps = [r for r in rows if r.goal == goal]
        xs = [r.difficulty for r in steps]
        n = sum(r.n for r in steps)
        ax_s.plot(
            xs, [100 * r.success_rate for r in steps], "o-", color=colour, label=f"{goal} (n={n})"
        )
        timed = [r for r in steps if r.mean_planning_time_s is not None]
        for kind, style in (("mean", "o-"), ("p90", "--")):
            ax_t.plot(
                [r.difficulty for r in timed],
                [
                    r.mean_planning_time_s if kind == "mean" else r.p90_planning_time_s
                    for r in timed
                ],
                style,
                color=colour,
                label=f"{goal} {kind}",
            )
    ax_s.axhline(
        100 * threshold, color="0.5", lw=1, ls=":", label=f"threshold {100 * threshold:g} %"
    )
    ax_s.set_ylim(0, 105)
    ax_s.set_ylabel("success rate [%]")
    ax_t.set_ylabel("planning time per episode [s]")
    for ax in (ax_s, ax_t):
        ax.set_xlabel(_difficulty_label(family), fontsize=8)
        ax.grid(alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(title)
    return save_figure(fig, path)


def _step_table(rows: Sequence[StepRow]) -> str:
    lines = [
        "| family | goal | difficulty | episodes | success | false success | plan time mean [s] | "
        "plan time p90 [s] | wall time mean [s] | price of not knowing (n) | no price | "
        "clairvoyant success |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        missing = ", ".join(f"{n} {s}" for s, n in sorted(r.price_missing.items())) or "-"
        lines.append(
            f"| {r.family} | {r.goal} | {r.difficulty} | {r.n} | "
            f"{fmt_pct(r.success_rate)} ({r.successes}/{r.n}) | {r.false_successes} | "
            f"{fmt_num(r.mean_planning_time_s)} | {fmt_num(r.p90_planning_time_s)} | "
            f"{fmt_num(r.mean_wall_time_s)} | {fmt_num(r.price)} ({r.price_n}) | {missing} | "
            f"{r.clairvoyant_successes}/{r.n} |"
        )
    return "\n".join(lines)


def _ladder_lines(rows: Sequence[StepRow], threshold: float) -> list[str]:
    lines = []
    for (family, goal), d in fell_below(rows, threshold).items():
        top = max(r.difficulty for r in rows if (r.family, r.goal) == (family, goal))
        lines.append(
            f"- {family} / {goal}: success first fell below {100 * threshold:g} % at difficulty {d}"
            if d is not None
            else f"- {family} / {goal}: never below {100 * threshold:g} % up to difficulty {top} "
            "(the highest step run)"
        )
    return lines or ["No ladder has records."]


def _price_lines(records: Sequence[dict[str, Any]], rows: Sequence[StepRow]) -> list[str]:
    """Per family and goal: the mean price over every priced episode, and the worst step."""
    lines = []
    keyed = [{**r, "_family": record_family(r)} for r in records]
    for (family, goal), group in sorted(group_by(keyed, "_family", "goal").items()):
        price = step_price(group)
        priced = [r for r in rows if (r.family, r.goal) == (family, goal) and r.price is not None]
        worst = max(priced, key=lambda r: r.price, default=None)
        lines.append(
            f"- {family} / {goal}: {fmt_num(price.mean)} over {price.n} episode(s) with a price"
            + (f"; worst at difficulty {worst.difficulty} ({worst.price:.2f})" if worst else "")
            + (f"; without a price: {price.explained()}" if price.explained() else "")
        )
    return lines or ["No episode has records."]


def _exit_reason_lines(records: Sequence[dict[str, Any]]) -> list[str]:
    """Per family and goal, the real runs' exit reasons counted; then the error messages."""
    keyed = [{**r, "_family": record_family(r)} for r in records]
    lines = [
        f"- {family} / {goal}: "
        + ", ".join(f"{n} {reason}" for reason, n in exit_reason_counts(group).most_common())
        for (family, goal), group in sorted(group_by(keyed, "_family", "goal").items())
    ]
    return [*lines, "", _errors_section(records)] if lines else ["No episode has records."]


def _exponent_lines(exponents: Sequence[Exponent]) -> list[str]:
    lines = []
    for e in exponents:
        if e.k is None:
            lines.append(f"- {e.family}: not fitted ({e.why}; {e.episodes} episode(s))")
        else:
            lines.append(
                f"- {e.family}: k = {e.k:.2f} (planning time ~ {math.exp(e.log_c):.3g} s x n^{e.k:.2f}; "
                f"R^2 {fmt_num(e.r2)}; {e.episodes} episodes, n = {e.object_counts[0]}-"
                f"{e.object_counts[-1]} objects)"
            )
    return lines or ["No family has records."]


def build_stress_report(
    out_dir: str | os.PathLike[str], threshold: float = DEFAULT_THRESHOLD
) -> ReportFiles:
    """Rebuild ``OUT/report.md``, ``OUT/report.json`` and ``OUT/figures/stress_<family>.png``.

    Always writes the report, also without a valid record.

    Raises:
        ReportError: the report cannot be written.
    """
    out_dir = Path(out_dir)
    loaded = load_results(out_dir)
    records = loaded.latest()
    rows = step_rows(records)
    families = sorted({record_family(r) for r in records})
    exponents = [fit_exponent(f, [r for r in records if record_family(r) == f]) for f in families]
    figures = [
        draw_or_explain(
            out_dir
            / "figures"
            / f"stress_{re.sub(r'[^A-Za-z0-9_-]+', '_', family).strip('_')}.png",
            lambda path, f=family: figure_family(f, rows, threshold, path),
        )
        for family in families
    ]
    source = loaded.path or out_dir / RESULTS_FILENAME
    lines = [
        "# Stress protocol",
        "",
        f"Recomputed from `{source.name}` ({len(records)} episode record(s), one per cell key). "
        "Each episode ran twice on the same scene: with the cameras' view (the row's numbers) "
        "and clairvoyant (every object at its true pose, no shadows). Planning time is over all "
        "episodes of a step, failures included. The price of not knowing is the mean over the "
        "step's episodes of (pick + place + stack actions) / (those of the clairvoyant run), "
        "taken only where both runs succeeded; the other episodes are counted under *no price*. "
        "A success is counted only when the physics goal check passed; *false success* counts "
        "claimed successes it refused.",
        "",
    ]
    if not records:
        lines += [f"**No valid record to report** in `{source}`; the tables are empty.", ""]
    if loaded.corrupt:
        lines += [
            f"**{len(loaded.corrupt)} corrupt line(s) in the results file were skipped:**",
            "",
        ]
        lines += [f"- {c}" for c in loaded.corrupt] + [""]
    lines += ["## Where success fell below the threshold", "", *_ladder_lines(rows, threshold), ""]
    lines += ["## Per step", "", _step_table(rows), ""]
    lines += ["## Exit reasons (real runs)", "", *_exit_reason_lines(records), ""]
    lines += ["## Price of not knowing", "", *_price_lines(records, rows), ""]
    lines += [
        "## Planning time vs object count",
        "",
        "Least squares of ln(planning time) on ln(n), n = objects of the ground-truth scene, "
        "over the family's episodes with planning time > 0.",
        "",
        *_exponent_lines(exponents),
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{f.stem}]({os.path.relpath(f, out_dir)})" for f in figures]
    data = {
        "source": source.name,
        "threshold": threshold,
        "records": len(records),
        "corrupt_lines": [str(c) for c in loaded.corrupt],
        "fell_below": [
            {"family": f, "goal": g, "difficulty": d}
            for (f, g), d in fell_below(rows, threshold).items()
        ],
        "steps": [{**asdict(r), "success_rate": r.success_rate} for r in rows],
        "exponents": [asdict(e) for e in exponents],
        "episodes": [_episode_entry(r) for r in records],
    }
    report = out_dir / "report.md"
    try:
        report.write_text("\n".join(lines) + "\n")
        (out_dir / "report.json").write_text(json.dumps(data, indent=1) + "\n")
    except OSError as exc:
        raise ReportError(f"cannot write {str(report)!r}: {exc.strerror or exc}", report) from exc
    return ReportFiles(report, figures, len(records), len(loaded.corrupt))


def _episode_entry(record: dict[str, Any]) -> dict[str, Any]:
    from experiments.price import record_price

    price = record_price(record)
    seer = record.get("clairvoyant") if isinstance(record.get("clairvoyant"), dict) else {}
    return {
        "key": record.get("key"),
        "family": record_family(record),
        "goal": record["goal"],
        "difficulty": record["difficulty"],
        "seed": record["seed"],
        "success": record["success"],
        "exit_reason": record["exit_reason"],
        "scene_objects": record.get("scene_objects"),
        "planning_time_s": record.get("planning_time_s"),
        "manipulation_actions": price.real_actions,
        "clairvoyant_success": seer.get("success"),
        "clairvoyant_actions": price.clairvoyant_actions,
        "price_of_not_knowing": price.ratio,
        "price_status": str(price.status),
    }


def check_threshold(threshold: float) -> float:
    """``--threshold`` as given, when it is a success rate in (0, 1] (NaN is not)."""
    if not (0 < threshold <= 1):
        raise FlagError("--threshold", threshold, "a success rate in (0, 1], e.g. 0.5")
    return threshold


def build_parser() -> argparse.ArgumentParser:
    """CLI of the stress report."""
    parser = argparse.ArgumentParser(
        prog="python -m experiments.stress_report",
        description="Rebuild OUT/report.md, OUT/report.json and OUT/figures/stress_*.png of a "
        "stress run from OUT/results.jsonl.",
        epilog="Example: python -m experiments.stress_report out/stress --threshold 0.8",
    )
    parser.add_argument("out", help="output directory holding results.jsonl")
    parser.add_argument(
        "--threshold",
        type=float,
        default=DEFAULT_THRESHOLD,
        help=f"success rate the ladders are judged by, in (0, 1] (default {DEFAULT_THRESHOLD:g})",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; 0 with records, 1 without a valid record (the report is written anyway), 2 bad flags."""
    args = build_parser().parse_args(argv)
    try:
        check_threshold(args.threshold)
    except FlagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not Path(args.out).is_dir():  # a typo must not create a folder with an empty report
        print(f"error: {args.out!r} is not a directory holding results.jsonl", file=sys.stderr)
        return 1
    try:
        files = build_stress_report(args.out, args.threshold)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(
        f"wrote {files.report} ({files.records} record(s), {files.skipped_lines} line(s) "
        f"skipped) and {len(files.figures)} figure(s)"
    )
    return 0 if files.records else 1


if __name__ == "__main__":
    sys.exit(main())
