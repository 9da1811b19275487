"""Compare two results files cell by cell: ``python -m experiments.compare A.jsonl B.jsonl``.

For every cell key (goal, variant, difficulty, seed, backend) present in both
files it checks whether the exit reason and the executed plan are the same,
so a refactoring or an optimisation can show it changed no episode (timing
aside). Prints a summary line, the cells that differ, and with ``--json`` one
JSON object with the counts and the differing keys.

Exit status: 0 when every common cell agrees, 1 when some differ, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.results import load_results

__all__ = ["Comparison", "compare_records", "main"]

_KEY = ("goal", "variant", "difficulty", "seed", "backend")


@dataclass
class Comparison:
    """How two sets of records agree.

    Attributes:
        common: cell keys present in both.
        only_a, only_b: keys present in one file only.
        same_exit: common cells with the same exit reason.
        same_plan: common cells with the same executed plan.
        differing: common cells whose exit reason or plan differ, with both exit reasons.
    """

    common: int = 0
    only_a: list[tuple] = field(default_factory=list)
    only_b: list[tuple] = field(default_factory=list)
    same_exit: int = 0
    same_plan: int = 0
    differing: list[dict[str, Any]] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        return self.common > 0 and not self.differing

    def to_dict(self) -> dict[str, Any]:
        return {
            "common": self.common,
            "same_exit_reason": self.same_exit,
            "same_plan": self.same_plan,
            "only_a": [list(k) for k in self.only_a],
            "only_b": [list(k) for k in self.only_b],
            "differing": self.differing,
        }


def _by_key(records: list[dict[str, Any]]) -> dict[tuple, dict[str, Any]]:
    return {tuple(r.get(k) for k in _KEY): r for r in records}


def compare_records(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> Comparison:
    """Compare two record lists by cell key (the last record of a key wins, as in resume)."""
    ka, kb = _by_key(a), _by_key(b)
    out = Comparison(only_a=sorted(set(ka) - set(kb)), only_b=sorted(set(kb) - set(ka)))
    for key in sorted(set(ka) & set(kb)):
        ra, rb = ka[key], kb[key]
        out.common += 1
        same_exit = str(ra.get("exit_reason")) == str(rb.get("exit_reason"))
        same_plan = list(ra.get("plan") or []) == list(rb.get("plan") or [])
        out.same_exit += same_exit
        out.same_plan += same_plan
        if not (same_exit and same_plan):
            out.differing.append(
                {
                    "cell": dict(zip(_KEY, key, strict=True)),
                    "exit_reason": [ra.get("exit_reason"), rb.get("exit_reason")],
                    "plan_lengths": [len(ra.get("plan") or []), len(rb.get("plan") or [])],
                }
            )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.compare",
        description="Compare two results.jsonl files cell by cell (exit reason and executed "
        "plan). Exit 0 when every common cell agrees, 1 when some differ.",
    )
    parser.add_argument("a", type=Path, help="first results.jsonl (or its folder)")
    parser.add_argument("b", type=Path, help="second results.jsonl (or its folder)")
    parser.add_argument("--json", action="store_true", help="also print the comparison as JSON")
    args = parser.parse_args(argv)
    loaded = []
    for path in (args.a, args.b):
        path = path / "results.jsonl" if path.is_dir() else path
        if not path.is_file():
            print(f"error: no results file at {path}", file=sys.stderr)
            return 2
        loaded.append(load_results(path))
    (ra, bad_a), (rb, bad_b) = ((res.latest(), res.corrupt) for res in loaded)
    cmp = compare_records(ra, rb)
    print(
        f"cells in both: {cmp.common}; same exit reason: {cmp.same_exit}; "
        f"same executed plan: {cmp.same_plan}; only in A: {len(cmp.only_a)}; "
        f"only in B: {len(cmp.only_b)}; skipped lines: {len(bad_a)} / {len(bad_b)}"
    )
    for d in cmp.differing:
        print(f"differs: {d['cell']} exit {d['exit_reason']} plan lengths {d['plan_lengths']}")
    if args.json:
        print(json.dumps(cmp.to_dict()))
    return 0 if cmp.identical else 1


if __name__ == "__main__":
    sys.exit(main())
