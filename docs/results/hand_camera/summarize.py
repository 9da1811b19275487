"""Summarise the hand-camera protocol's records: success, manipulation actions, looks, planning time.

Run from the repository root::

    python docs/results/hand_camera/summarize.py [DIR]

reads DIR/results.jsonl (default: this folder) and writes DIR/summary.json
and DIR/table.md. Manipulation actions are the executed picks, places and
stacks. Ratios compare the two camera settings on the cells (family, goal,
difficulty, seed) where both succeeded, so each pair is the same scene.
"""

from __future__ import annotations

import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path

MANIPULATION = ("(pick ", "(place ", "(stack ")


def manipulations(record: dict) -> int:
    return sum(1 for a in record["plan"] if a.startswith(MANIPULATION))


def load(path: Path) -> dict[tuple, dict]:
    out = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        out[(r["family"], r["goal"], r["difficulty"], r["seed"], r["cameras"])] = r
    return out


def _mean(xs: list[float]) -> float | None:
    return round(statistics.fmean(xs), 3) if xs else None


def summarize(records: dict[tuple, dict]) -> dict:
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for (family, goal, d, _, cameras), r in records.items():
        groups[(family, goal, cameras)].append(r)
        groups[(family, goal, cameras, d)].append(r)
    rows = {}
    for key, rs in sorted(groups.items(), key=lambda kv: tuple(map(str, kv[0]))):
        exits: dict[str, int] = defaultdict(int)
        for r in rs:
            exits[r["exit_reason"]] += 1
        rows["|".join(map(str, key))] = {
            "episodes": len(rs),
            "successes": sum(r["success"] for r in rs),
            "success_rate": round(sum(r["success"] for r in rs) / len(rs), 3),
            "mean_looks": _mean([r["looks"] for r in rs]),
            "mean_senses": _mean([r["senses"] for r in rs]),
            "mean_manipulations": _mean([manipulations(r) for r in rs]),
            "mean_planning_time_s": _mean([r["planning_time_s"] for r in rs]),
            "exit_reasons": dict(exits),
        }
    pairs = {}
    for family in sorted({k[0] for k in records}):
        for goal in sorted({k[1] for k in records if k[0] == family}):
            both = [
                (records[k], records[(*k[:4], "front")])
                for k in records
                if k[:2] == (family, goal)
                and k[4] == "front,hand"
                and (*k[:4], "front") in records
                and records[k]["success"]
                and records[(*k[:4], "front")]["success"]
            ]
            if not both:
                continue
            hand_m = [manipulations(h) for h, _ in both]
            front_m = [manipulations(f) for _, f in both]
            hand_t = [h["planning_time_s"] for h, _ in both]
            front_t = [f["planning_time_s"] for _, f in both]
            pairs[f"{family}|{goal}"] = {
                "cells_both_succeeded": len(both),
                "mean_manipulations_front_hand": _mean(hand_m),
                "mean_manipulations_front": _mean(front_m),
                "manipulation_ratio": round(sum(hand_m) / sum(front_m), 3)
                if sum(front_m)
                else None,
                "mean_looks_front_hand": _mean([h["looks"] for h, _ in both]),
                "mean_planning_time_front_hand_s": _mean(hand_t),
                "mean_planning_time_front_s": _mean(front_t),
                "planning_time_ratio": round(sum(hand_t) / sum(front_t), 3),
            }
    return {"groups": rows, "same_seed_pairs": pairs}


def table(summary: dict) -> str:
    lines = [
        "| family | goal | cameras | d | success | looks | senses | manipulations | planning [s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, g in summary["groups"].items():
        parts = key.split("|")
        family, goal, cameras = parts[:3]
        d = parts[3] if len(parts) > 3 else "all"
        lines.append(
            f"| {family} | {goal} | {cameras} | {d} | {g['successes']}/{g['episodes']} | "
            f"{g['mean_looks']} | {g['mean_senses']} | {g['mean_manipulations']} | "
            f"{g['mean_planning_time_s']} |"
        )
    lines += [
        "",
        "| family, goal | pairs | manipulations front,hand / front (ratio) | looks | "
        "planning [s] front,hand / front (ratio) |",
        "|---|---|---|---|---|",
    ]
    for key, p in summary["same_seed_pairs"].items():
        lines.append(
            f"| {key.replace('|', ', ')} | {p['cells_both_succeeded']} | "
            f"{p['mean_manipulations_front_hand']} / {p['mean_manipulations_front']} "
            f"({p['manipulation_ratio']}) | {p['mean_looks_front_hand']} | "
            f"{p['mean_planning_time_front_hand_s']} / {p['mean_planning_time_front_s']} "
            f"({p['planning_time_ratio']}) |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent
    summary = summarize(load(folder / "results.jsonl"))
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (folder / "table.md").write_text(table(summary))
    print(table(summary))
