"""Small real cell functions for the runner tests (``tests.runner_cells:NAME``).

Each takes a cell dict and behaves like one kind of episode: returns a record,
sleeps past its budget, raises, dies without a record, or starts a child
process that must die with it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any


def record_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """A record in the episode contract's shape; success on even seeds."""
    success = cell["seed"] % 2 == 0
    return {
        "goal": cell["goal"],
        "variant": cell["variant"],
        "difficulty": cell["difficulty"],
        "seed": cell["seed"],
        "backend": cell["backend"],
        "success": success,
        "exit_reason": "success" if success else "no_plan_found",
        "planning_time_s": 0.5 + cell["seed"],
        "wall_time_s": 1.0 + cell["seed"],
        "replans": 0,
        "planner_calls": 1,
        "counts": {"object": 3, "shadow": 2, "free_space": 10 * cell["difficulty"]},
        "init_facts": 100 + cell["difficulty"],
        "plan": ["(pick a)"],
        "version": "test",
        "pid": os.getpid(),
    }


def sleepy_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Ignores its budget: sleeps ten times as long, then returns a record."""
    time.sleep(10 * float(cell["budget"]))
    return record_cell(cell)


def slow_seed_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Sleeps 0.3 s per seed, then returns a record (for interruption tests)."""
    time.sleep(0.3 * (1 + cell["seed"]))
    return record_cell(cell)


def raising_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Raises a ValueError naming the seed."""
    raise ValueError(f"planner exploded on seed {cell['seed']}")


def dying_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Exits the process abruptly (as a segfault would), leaving no record."""
    os._exit(3)


def spawning_sleeper_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Starts a grandchild that would outlive the cell, writes its pid, then hangs."""
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    with open(cell["arm"], "w") as handle:  # the test passes a pid file path as the arm
        handle.write(str(child.pid))
    time.sleep(600)
    return record_cell(cell)


def leaf_record_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """A record whose free-space count follows the arm's leaf (auto = 0.08 m), as a sweep's would."""
    leaf = cell["leaf"] if cell["leaf"] is not None else 0.08 * (cell["leaf_scale"] or 1.0)
    record = record_cell(cell)
    record["leaf"] = leaf
    record["arm"] = cell["arm"]
    record["counts"] = {"object": 3, "shadow": 2, "free_space": int(round(0.4 / leaf))}
    return record


def rerun_echo_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """record_cell's record plus the recording file the cell was handed (``rerun``), if any."""
    record = record_cell(cell)
    record["rerun_given"] = cell.get("rerun")
    return record


def temp_making_sleeper_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Makes multiprocessing's pymp-* folder and a temp file, writes where to ``arm``, then hangs."""
    import multiprocessing.util
    import tempfile

    made = [multiprocessing.util.get_temp_dir(), tempfile.mkstemp(prefix="cell-")[1]]
    Path(cell["arm"]).write_text("\n".join(made))
    time.sleep(30)
    return {}


def ladder_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """record_cell's record, succeeding when seed + difficulty < 3 (success falls as a ladder climbs)."""
    record = record_cell(cell)
    record["success"] = cell["seed"] + cell["difficulty"] < 3
    record["exit_reason"] = "success" if record["success"] else "no_plan_found"
    record["family"] = cell["family"]
    return record
