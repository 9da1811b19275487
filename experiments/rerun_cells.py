"""Rerun recordings of chosen cells of a protocol run (``--rerun-dir``, ``--rerun-cells``).

The protocol CLIs (headline, sweep) add :func:`add_rerun_flags` and pass their
cells through :func:`with_recordings` before any cell runs. A chosen cell
becomes a :class:`RecordedCell`: the same cell (same key, so ``--resume``
sees no difference) that also names its recording file; the runner hands it
to the cell function as a dict and :func:`experiments.runner.episode_cell`
passes ``rerun`` on to the episode.

``--rerun-cells`` chooses the cells:

- ``N`` (default 1): the first N cells in run order;
- ``all``: every cell;
- ``GOAL:DIFFICULTY:SEED[,...]``: every cell of that goal, difficulty and seed
  (each variant, or each sweep arm).

Recordings are ``DIR/<cell key>.rrd`` (the key's ``|`` become ``_``), for
example ``DIR/holding_semantic_d2_s0_mujoco.rrd``. A cell skipped by
``--resume`` is not recorded again.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from experiments.cli_args import FlagError
from experiments.episodes import GOALS
from experiments.results import Cell

__all__ = [
    "RecordedCell",
    "add_rerun_flags",
    "recording_name",
    "select_cells",
    "with_recordings",
]


@dataclass(frozen=True)
class RecordedCell(Cell):
    """A cell whose episode is also written to a Rerun recording.

    Attributes:
        rerun: the ``.rrd`` file (absolute path) the episode is recorded to.
    """

    rerun: str | None = None


def add_rerun_flags(p: argparse.ArgumentParser) -> None:
    """The flags ``--rerun-dir DIR`` and ``--rerun-cells SPEC``."""
    p.add_argument(
        "--rerun-dir",
        metavar="DIR",
        default=None,
        help="write Rerun recordings (.rrd) of chosen cells into DIR (needs the [viz] extra)",
    )
    p.add_argument(
        "--rerun-cells",
        metavar="SPEC",
        default=None,
        help="which cells --rerun-dir records: N (the first N cells, default 1), 'all', or "
        "GOAL:DIFFICULTY:SEED[,...] (every variant or arm of those)",
    )


def recording_name(cell: Cell) -> str:
    """The recording's file name: the cell key with ``|`` and unsafe characters as ``_``."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", cell.key()) + ".rrd"


def select_cells(spec: str, cells: Sequence[Cell]) -> list[Cell]:
    """The cells ``spec`` chooses (see the module doc), in run order.

    Raises:
        FlagError: a malformed spec, or one that chooses no cell of this run.
    """
    text = spec.strip()
    if text == "all":
        return list(cells)
    if text.isdigit():
        n = int(text)
        if n < 1:
            raise FlagError("--rerun-cells", spec, "a count must be >= 1")
        return list(cells[:n])
    wanted = set()
    for part in (t.strip() for t in text.split(",") if t.strip()):
        fields = part.split(":")
        if len(fields) != 3 or fields[0] not in GOALS:
            raise FlagError(
                "--rerun-cells",
                spec,
                f"give N, 'all' or GOAL:DIFFICULTY:SEED[,...] with GOAL one of {', '.join(GOALS)}",
            )
        try:
            wanted.add((fields[0], int(fields[1]), int(fields[2])))
        except ValueError:
            raise FlagError(
                "--rerun-cells", spec, f"{part!r}: DIFFICULTY and SEED must be integers"
            ) from None
    if not wanted:
        raise FlagError("--rerun-cells", spec, "give N, 'all' or GOAL:DIFFICULTY:SEED[,...]")
    chosen = [c for c in cells if (c.goal, c.difficulty, c.seed) in wanted]
    if not chosen:
        raise FlagError("--rerun-cells", spec, "no cell of this run matches")
    return chosen


def with_recordings(cells: Sequence[Cell], args: argparse.Namespace) -> list[Cell]:
    """``cells`` with the chosen ones recorded into ``--rerun-dir``; checked before any cell runs.

    Raises:
        FlagError: ``--rerun-cells`` without ``--rerun-dir``, a bad spec,
            rerun-sdk missing, or a directory that cannot be written.
    """
    if args.rerun_dir is None:
        if args.rerun_cells is not None:
            raise FlagError("--rerun-cells", args.rerun_cells, "it needs --rerun-dir DIR")
        return list(cells)
    from experiments.recording import RerunRecorderError, check_rerun_path

    chosen = {c.key() for c in select_cells(args.rerun_cells or "1", cells)}
    folder = Path(args.rerun_dir).resolve()
    try:
        check_rerun_path(folder / "probe.rrd")
    except RerunRecorderError as exc:
        raise FlagError("--rerun-dir", args.rerun_dir, str(exc)) from exc
    return [
        RecordedCell(**c.to_dict(), rerun=str(folder / recording_name(c)))
        if c.key() in chosen
        else c
        for c in cells
    ]
