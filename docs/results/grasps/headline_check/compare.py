"""Compare two headline runs cell by cell: ``python docs/results/grasps/headline_check/compare.py``."""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
FIELDS = ("success", "exit_reason", "plan", "init_facts", "planner_calls", "replans", "fd_calls",
          "senses")  # fmt: skip


def load(path: Path) -> dict[tuple, dict]:
    records = (json.loads(line) for line in path.read_text().splitlines() if line.strip())
    return {(r["goal"], r["difficulty"], r["seed"]): r for r in records}


def main() -> None:
    a = load(HERE / "results_main_708f614.jsonl")
    b = load(HERE / "results_wt-grasps.jsonl")
    same = diff = 0
    for key in sorted(set(a) & set(b)):
        changed = [f for f in FIELDS if a[key].get(f) != b[key].get(f)]
        if changed:
            diff += 1
            print("DIFF", key, changed)
        else:
            same += 1
    print(f"cells compared {same + diff}: identical {same}, different {diff}")
    print(f"success main {sum(r['success'] for r in a.values())}/{len(a)}, "
          f"branch {sum(r['success'] for r in b.values())}/{len(b)}")  # fmt: skip
    mean_a = sum(r["planning_time_s"] for r in a.values()) / len(a)
    mean_b = sum(r["planning_time_s"] for r in b.values()) / len(b)
    print(f"mean planning main {mean_a:.3f} s, branch {mean_b:.3f} s")


if __name__ == "__main__":
    main()
