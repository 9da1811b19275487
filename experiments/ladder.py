"""The stress protocol's ladders: raise the difficulty until success falls below a threshold.

A :class:`Ladder` is one (family, goal) with its difficulties, lowest first.
Its steps are run one at a time, N seeds each, because the next step depends
on the last one: after a step whose success rate is below the threshold, or
at the top of the ladder, it stops (:func:`next_difficulty`).
:func:`run_ladders` runs all ladders' current steps together in rounds
through one ``run_step`` callable (the runner), so each round's cells share
the workers; steps whose records already stand in the results file are taken
from it and not run again.

Each cell runs two episodes (:func:`stress_cell`): the real one (the
cameras' view) and the clairvoyant one (the true scene); the record is the
real run's, with the clairvoyant run's outcome and both runs' manipulation
action counts added (:mod:`experiments.price`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from experiments.cell_process import CellFunction, failure_record
from experiments.episodes import package_version
from experiments.output import plan_resume
from experiments.price import manipulation_actions, record_price
from experiments.results import Cell
from experiments.runner import EPISODE_PRELOAD, RunSummary, episode_config
from planning.agent.report import ExitReason

__all__ = [
    "STRESS",
    "STRESS_CELL",
    "Ladder",
    "StepOutcome",
    "LadderResult",
    "ladder_cells",
    "next_difficulty",
    "run_ladders",
    "stress_cell",
    "clairvoyant_summary",
]

STRESS_CELL = "experiments.ladder:stress_cell"
#: The stress cell function, with an episode's imports (and the clairvoyant perception) preloaded.
STRESS = CellFunction(STRESS_CELL, (*EPISODE_PRELOAD, "sim.perception.clairvoyant"))

#: The perception of the baseline run.
CLAIRVOYANT = "clairvoyant"


@dataclass(frozen=True)
class Ladder:
    """One family and goal, with the difficulties it climbs.

    Attributes:
        family: scene family (``sim.scenes.FAMILIES``).
        goal: the goal.
        lowest, highest: first and last difficulty (the family's range, or
            capped by ``--max-difficulty``).
    """

    family: str
    goal: str
    lowest: int
    highest: int

    @property
    def name(self) -> str:
        """``family/goal``."""
        return f"{self.family}/{self.goal}"


def ladder_cells(
    ladder: Ladder,
    difficulty: int,
    seeds: Sequence[int],
    budget: float,
    backend: str = "mujoco",
    cameras: str = "front",
) -> list[Cell]:
    """The cells of one step: the seeds at one difficulty (variant ``semantic``, oracle view)."""
    return [
        Cell(
            ladder.goal,
            difficulty,
            seed,
            budget=budget,
            backend=backend,
            family=ladder.family,
            cameras=cameras,
        )
        for seed in seeds
    ]


@dataclass(frozen=True)
class StepOutcome:
    """What one step of a ladder gave.

    Attributes:
        difficulty: the step.
        successes: seeds whose real run succeeded.
        n: seeds of the step.
    """

    difficulty: int
    successes: int
    n: int

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else 0.0


def next_difficulty(ladder: Ladder, done: Sequence[StepOutcome], threshold: float) -> int | None:
    """The next step to run, or None when the ladder is finished.

    Args:
        ladder: the ladder.
        done: its steps run so far, in order.
        threshold: success rate in (0, 1] below which the ladder stops.
    """
    if not done:
        return ladder.lowest
    last = done[-1]
    if last.rate < threshold or last.difficulty >= ladder.highest:
        return None
    return last.difficulty + 1


@dataclass
class LadderResult:
    """How a ladder ended.

    Attributes:
        ladder: the ladder.
        steps: its outcomes, in order.
        fell_below: the first difficulty whose success was below the threshold,
            or None when it never was (the top was reached) or the run stopped early.
    """

    ladder: Ladder
    steps: list[StepOutcome]
    fell_below: int | None = None


#: ``run_step(cells, first) -> RunSummary``: run cells through the runner; ``first`` is
#: True for the first call of this invocation (the user's --resume/--overwrite apply).
StepRunner = Callable[[list[Cell], bool], RunSummary]


def run_ladders(
    ladders: Sequence[Ladder],
    seeds: Sequence[int],
    budget: float,
    threshold: float,
    run_step: StepRunner,
    load_records: Callable[[], list[dict[str, Any]]],
    *,
    backend: str = "mujoco",
    cameras: str = "front",
    resume: bool = False,
) -> tuple[list[LadderResult], list[RunSummary]]:
    """Climb every ladder in rounds: each round runs every unfinished ladder's next step.

    Args:
        ladders: the ladders.
        seeds: seeds of every step.
        budget: wall-clock budget per episode [s].
        threshold: success rate below which a ladder stops.
        run_step: runs a round's cells (the runner, see :data:`StepRunner`).
        load_records: the results file's records, one per key (latest).
        backend: physics backend.
        cameras: the real runs' cameras (``front``, ``hand``, ``front,hand``).
        resume: steps whose every record stands (the runner's resume rule)
            are read from the file instead of run.

    Returns:
        Each ladder's result, and the summary of every runner call made
        (the last one ``interrupted`` when the run was stopped).
    """
    results = [LadderResult(ladder, []) for ladder in ladders]
    summaries: list[RunSummary] = []
    while True:
        pending = _advance_recorded(
            results, seeds, budget, threshold, (backend, cameras), resume, load_records
        )
        if not pending:
            return results, summaries
        cells = [c for _, step_cells in pending for c in step_cells]
        summary = run_step(cells, not summaries)
        summaries.append(summary)
        if summary.interrupted:
            return results, summaries
        resume = True  # every later call continues this run's file
        by_key = {r.get("key"): r for r in load_records()}
        for result, step_cells in pending:
            _record_step(result, step_cells, by_key, threshold)


def _advance_recorded(results, seeds, budget, threshold, where, resume, load_records):
    """Take every step already in the file (on resume); the next step of each unfinished ladder."""
    records = load_records() if resume else []
    by_key = {r.get("key"): r for r in records}
    version = package_version()
    pending = []
    for result in results:
        while (d := next_difficulty(result.ladder, result.steps, threshold)) is not None:
            step_cells = ladder_cells(result.ladder, d, seeds, budget, *where)
            if resume and plan_resume(records, step_cells, version).done == {
                c.key() for c in step_cells
            }:
                _record_step(result, step_cells, by_key, threshold)
                continue
            pending.append((result, step_cells))
            break
    return pending


def _record_step(
    result: LadderResult, cells: Sequence[Cell], by_key: Mapping[Any, dict], threshold: float
) -> None:
    records = [by_key[c.key()] for c in cells if c.key() in by_key]
    outcome = StepOutcome(
        cells[0].difficulty, sum(bool(r.get("success")) for r in records), len(cells)
    )
    result.steps.append(outcome)
    if outcome.rate < threshold and result.fell_below is None:
        result.fell_below = outcome.difficulty


def clairvoyant_summary(record: Mapping[str, Any]) -> dict[str, Any]:
    """The fields of a clairvoyant run's record that a stress record keeps."""
    return {
        "success": bool(record.get("success")),
        "exit_reason": record.get("exit_reason"),
        "message": record.get("message"),
        "manipulation_actions": manipulation_actions(record.get("plan")),
        "planning_time_s": record.get("planning_time_s"),
        "wall_time_s": record.get("wall_time_s"),
        "plan": list(record.get("plan") or []),
    }


def stress_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Cell function of the stress protocol: the real episode, then the clairvoyant one.

    The scene is generated once and both runs act in it, with the same
    planner and budget (the cell's); the hard kill of a stress cell allows for
    both (see ``experiments.stress``). A scene that cannot be generated gives
    an ``error`` record at once, without a clairvoyant run.

    Returns:
        The real run's episode record plus ``scene_objects`` (objects of the
        ground-truth scene), ``manipulation_actions``, ``clairvoyant``
        (:func:`clairvoyant_summary`, or None), ``price_of_not_knowing`` (a
        ratio or None) and ``price_status`` (``experiments.price.PriceStatus``).
    """
    from experiments.episodes import run_episode
    from sim.scenes import SceneGenerationError, generate_scene

    config = episode_config(cell)
    started = time.monotonic()
    try:
        scene = generate_scene(config.goal, config.difficulty, config.seed, family=config.family)
    except SceneGenerationError as exc:  # the episode would fail the same way, twice
        record = failure_record(
            Cell.from_dict(cell),
            ExitReason.ERROR,
            f"SceneGenerationError: {exc}",
            time.monotonic() - started,
        )
        record.update(scene_objects=None, manipulation_actions=0, clairvoyant=None)
    else:
        record = run_episode(config, scene).to_dict()
        # the clairvoyant run sees everything from the start: no camera to move
        seer = run_episode(
            dataclasses.replace(config, perception=CLAIRVOYANT, cameras="front", rerun=None), scene
        )
        record["scene_objects"] = len(scene.objects)
        record["manipulation_actions"] = manipulation_actions(record.get("plan"))
        record["clairvoyant"] = clairvoyant_summary(seer.to_dict())
    price = record_price(record)
    record["price_of_not_knowing"] = price.ratio
    record["price_status"] = str(price.status)
    return record
