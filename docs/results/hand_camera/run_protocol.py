"""The hand-camera protocol: thesis and immovable families, front vs front,hand, same seeds.

Run from the repository root (about 25 minutes on one core)::

    PYTHONPATH=. MUJOCO_GL=egl python docs/results/hand_camera/run_protocol.py [OUT]

writes OUT/results.jsonl (default docs/results/hand_camera), one record per
cell: goals holding and find-and-tray-stack, difficulties 2-4, seeds 0-7,
oracle perception, MuJoCo, budget 120 s, one worker; then
``summarize.py`` turns it into summary.json and the report's table.
"""

from __future__ import annotations

import sys
from pathlib import Path

from experiments.results import Cell
from experiments.runner import run_cells

GOALS = ("holding", "find-and-tray-stack")
DIFFICULTIES = (2, 3, 4)
SEEDS = range(8)
FAMILIES = ("thesis", "immovable")
CAMERAS = ("front,hand", "front")


def cells() -> list[Cell]:
    return [
        Cell(goal, d, seed, "semantic", budget=120.0, family=family, cameras=cameras)
        for family in FAMILIES
        for goal in GOALS
        for d in DIFFICULTIES
        for seed in SEEDS
        for cameras in CAMERAS
    ]


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent
    summary = run_cells(cells(), out, workers=1, resume=True, desc="hand camera")
    print(summary)
