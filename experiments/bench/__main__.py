"""Benchmarks that print their figures: ``python -m experiments.bench SUITE [--json]``.

Suites live in their own modules (``experiments.bench.<suite>``), each with a
``main(argv) -> int``; this entry point only dispatches, so suites can be run
and extended independently.
"""

from __future__ import annotations

import importlib
import sys

SUITES = {
    "partition": "experiments.bench.partition",
    "world": "experiments.bench.world",
    "components": "experiments.bench.components",
    "planner": "experiments.bench.planner",
    "grasps": "experiments.bench.grasps",
    "perception": "experiments.bench.perception",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        print("\nsuites:", ", ".join(SUITES))
        print("each suite takes --json (machine-readable figures on stdout) and --help")
        return 0 if argv else 2
    suite, rest = argv[0], argv[1:]
    if suite not in SUITES:
        print(f"unknown suite {suite!r}; allowed: {', '.join(SUITES)}", file=sys.stderr)
        return 2
    module = importlib.import_module(SUITES[suite])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
