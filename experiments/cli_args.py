"""Flags the protocol CLIs share (headline, sweep): parsing, checking, running.

Every value is checked before any cell runs; a bad one raises
:class:`FlagError`, whose message is one line naming the flag, the value and
what is valid (the CLIs print it and exit 2).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

from experiments.cell_process import DEFAULT_GRACE_S, CellFunction
from experiments.episodes import difficulty_range
from experiments.errors import SettingError
from experiments.results import Cell
from experiments.runner import RunSummary, episode_config, run_cells
from sim.scenes import DEFAULT_FAMILY, FAMILIES

__all__ = [
    "MAX_VALUES",
    "MAX_CELLS",
    "FlagError",
    "parse_choices",
    "parse_ints",
    "parse_seeds",
    "check_family_goals",
    "check_difficulties",
    "check_cell_count",
    "check_budget",
    "check_grace",
    "check_workers",
    "add_runner_flags",
    "check_runner_flags",
    "run_cells_from_args",
]

#: Most values one list flag may expand to (``--seeds 0-999999999`` is refused, not run).
MAX_VALUES = 100_000

#: Most cells one run may have (the thesis's full protocol is 810).
MAX_CELLS = 100_000


class FlagError(SettingError):
    """A command-line flag holds a value that is not allowed (``name`` is the flag)."""


def parse_choices(option: str, text: str, allowed: Sequence[str]) -> tuple[str, ...]:
    """A comma-separated list of names, each one of ``allowed`` (order kept, no repeats)."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise FlagError(option, text, f"give one or more of: {', '.join(allowed)}")
    for name in names:
        if name not in allowed:
            raise FlagError(option, name, f"valid values: {', '.join(allowed)}")
    return tuple(dict.fromkeys(names))


def _int(option: str, text: str, whole: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise FlagError(option, whole, "expected integers like 2,3,4 or a range like 0-9") from None


def parse_ints(option: str, text: str, *, count_means_range: bool = False) -> tuple[int, ...]:
    """Integers from ``"2,3,4"``, ranges ``"0-9"``, or (seeds) a count ``"30"`` = 0..29.

    Args:
        option: the flag, for messages.
        text: the value.
        count_means_range: a single integer N means ``0..N-1``.

    Raises:
        FlagError: not integers, a reversed range, or more than :data:`MAX_VALUES` values.
    """
    text = text.strip()
    too_many = f"at most {MAX_VALUES} values"
    if count_means_range and text.isdigit():
        count = int(text)
        if count < 1:
            raise FlagError(option, text, "a seed count must be >= 1")
        if count > MAX_VALUES:
            raise FlagError(option, text, f"{too_many} (a count of {count} was given)")
        return tuple(range(count))
    values: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if "-" in part[1:]:  # a range; a leading "-" is a sign
            cut = part.index("-", 1)
            lo, hi = _int(option, part[:cut], text), _int(option, part[cut + 1 :], text)
            if hi < lo:
                raise FlagError(option, text, f"the range {part} is empty; write LOW-HIGH")
            if len(values) + hi - lo + 1 > MAX_VALUES:
                raise FlagError(option, text, f"{too_many} (this gives {hi - lo + 1})")
            values.extend(range(lo, hi + 1))
        else:
            values.append(_int(option, part, text))
            if len(values) > MAX_VALUES:
                raise FlagError(option, text, too_many)
    if not values:
        raise FlagError(option, text, "expected at least one integer")
    return tuple(dict.fromkeys(values))


def parse_seeds(option: str, text: str) -> tuple[int, ...]:
    """Seeds: a count, a list or a range (:func:`parse_ints`), each >= 0."""
    seeds = parse_ints(option, text, count_means_range=True)
    if min(seeds) < 0:
        raise FlagError(option, text, "seeds are integers >= 0")
    return seeds


def check_family_goals(family: str, goals: Sequence[str]) -> None:
    """Every goal must be one the scene family builds.

    Raises:
        FlagError: ``--goals``, naming the family's goals (or ``--family``, naming the families).
    """
    if family not in FAMILIES:
        raise FlagError("--family", family, f"valid values: {', '.join(FAMILIES)}")
    offered = tuple(FAMILIES[family].difficulties)
    for goal in goals:
        if goal not in offered:
            raise FlagError("--goals", goal, f"family {family} builds: {', '.join(offered)}")


def check_difficulties(
    option: str,
    text: str,
    difficulties: Sequence[int],
    goals: Sequence[str],
    family: str = DEFAULT_FAMILY,
) -> None:
    """Every difficulty must suit every goal of ``family`` (the limits are :mod:`sim.scenes`'s).

    Raises:
        FlagError: naming each goal's valid range (or the goals the family builds).
    """
    check_family_goals(family, goals)
    ranges = {goal: difficulty_range(goal, family) for goal in goals}
    if any(not lo <= d <= hi for lo, hi in ranges.values() for d in difficulties):
        valid = ", ".join(f"{goal} {lo}-{hi}" for goal, (lo, hi) in ranges.items())
        where = "" if family == DEFAULT_FAMILY else f" in family {family}"
        raise FlagError(option, text, f"valid difficulties{where}: {valid}")


def check_cell_count(text: str, *axes: Sequence[object]) -> None:
    """The product of the axes' lengths must be at most :data:`MAX_CELLS` (blamed on ``--seeds``)."""
    count = math.prod(len(axis) for axis in axes)
    if count > MAX_CELLS:
        raise FlagError(
            "--seeds", text, f"at most {MAX_CELLS} cells per run; these flags give {count}"
        )


def check_budget(budget: float) -> float:
    """``--budget`` as given, when it is a finite number of seconds > 0 (NaN is not)."""
    if not (0 < budget < math.inf):
        raise FlagError("--budget", budget, "a finite number of seconds > 0")
    return budget


def check_grace(grace: float) -> float:
    """``--grace`` as given, when it is a finite number of seconds >= 0 (NaN is not)."""
    if not (0 <= grace < math.inf):
        raise FlagError("--grace", grace, "a finite number of seconds >= 0")
    return grace


def check_workers(workers: int | None) -> int | None:
    """``--workers`` as given: None (the default) or an integer >= 1."""
    if workers is not None and workers < 1:
        raise FlagError("--workers", workers, "an integer >= 1")
    return workers


def add_runner_flags(p: argparse.ArgumentParser, default_out: str, cell_spec: str) -> None:
    """The runner's flags: --workers, --out, --resume, --overwrite, --ray, --grace, --no-progress."""
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="episodes in parallel (default: the cores; with --ray: the cluster's CPUs)",
    )
    p.add_argument("--out", default=default_out, help=f"output directory (default {default_out})")
    p.add_argument(
        "--resume",
        action="store_true",
        help="skip cells already in OUT/results.jsonl; cells that ended in error or were made "
        "with another budget or version run again",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="move an existing OUT/results.jsonl aside (kept as a .bak) and start over",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run the cells as Ray tasks: 'auto' (the running cluster), 'local' (start Ray "
        "here) or an address (HOST:PORT, ray://HOST:PORT); needs the 'cluster' extra",
    )
    p.add_argument(
        "--grace",
        type=float,
        default=DEFAULT_GRACE_S,
        metavar="SECONDS",
        help=f"hard-kill a cell this long past its budget (default {DEFAULT_GRACE_S:g})",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--cell-fn", default=cell_spec, help=argparse.SUPPRESS)  # for tests


def check_cell_settings(cells: Sequence[Cell]) -> None:
    """Settings that only clash together (``--cameras hand`` with ``--perception depth``, say)
    are refused here, before any cell runs, as the episode itself would refuse them.

    Raises:
        FlagError: naming the flag of the clashing field and what is allowed.
    """
    for cell in cells[:1]:  # every cell of a run shares these settings
        try:
            episode_config(cell.to_dict())
        except SettingError as exc:
            raise FlagError(f"--{exc.name.replace('_', '-')}", exc.value, exc.allowed) from exc


def check_runner_flags(args: argparse.Namespace) -> None:
    """Check the flags of :func:`add_runner_flags` (raises :class:`FlagError`)."""
    check_workers(args.workers)
    check_grace(args.grace)
    if args.resume and args.overwrite:
        raise FlagError("--overwrite", True, "use either --resume or --overwrite")


def run_cells_from_args(
    cells: Sequence[Cell], args: argparse.Namespace, cell_fn: CellFunction, desc: str
) -> RunSummary:
    """Run ``cells`` with the flags of :func:`add_runner_flags`.

    Args:
        cells: the cells to run.
        args: the parsed flags.
        cell_fn: the protocol's cell function; a ``--cell-fn`` naming another
            one (tests) runs that instead, without preload.
        desc: label of the progress bar.

    Raises:
        ResultsError: the output cannot be written, is in use, or already holds records.
        RunnerError: the cell function or the Ray cluster is unusable.
    """
    function = cell_fn if args.cell_fn == cell_fn.spec else CellFunction(args.cell_fn)
    return run_cells(
        cells,
        args.out,
        cell_fn=function,
        workers=args.workers,
        resume=args.resume,
        overwrite=args.overwrite,
        grace_s=args.grace,
        ray_address=args.ray,
        progress=not args.no_progress,
        desc=desc,
    )
