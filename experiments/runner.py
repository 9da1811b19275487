"""Parallel runner: every cell in its own worker process, records appended as they finish.

The runner is generic over the *cell function*
(:class:`experiments.cell_process.CellFunction`, ``"module:function"``): it
takes a cell as a plain dict (:meth:`experiments.results.Cell.to_dict`) and
returns a record dict. The default, :func:`episode_cell`, runs one episode
through :func:`experiments.episodes.run_episode`. One cell in one process is
:mod:`experiments.cell_process`; Ray tasks are :mod:`experiments.ray_cluster`.

Guarantees:

- Each cell runs in a fresh child process in its own process group; past
  ``budget + grace`` seconds the whole group (the child and anything it
  started, such as Fast Downward) is killed with SIGKILL and the cell is
  recorded with ``exit_reason = "timed_out"``.
- A cell function that raises is recorded with ``exit_reason = "error"`` and
  the exception's message; a child that dies without a record (segfault,
  ``os._exit``) likewise, with its exit code.
- Each record is appended to ``OUT/results.jsonl`` as soon as it arrives, in
  one ``os.write`` (see :class:`experiments.results.ResultsWriter`); Ctrl-C
  or SIGTERM kills the running cells and loses nothing already finished;
  ``resume`` skips cells whose record stands and runs again those that ended
  in ``error`` or were made with another budget or package version
  (:func:`experiments.output.plan_resume`).
- One run per output folder at a time (:class:`experiments.output.OutputLock`);
  ``overwrite`` moves old results to a backup name no other backup has.
- ``ray_address`` runs the same cells as Ray tasks (each task still isolates
  its cell in a child process with the same hard kill); the driver writes the
  same results file with the same resume semantics.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Generator, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.cell_process import (
    DEFAULT_GRACE_S,
    CellFunction,
    RunnerError,
    kill_running_cells,
    resolve_cell_function,
    run_cell_isolated,
)
from experiments.episodes import package_version
from experiments.output import (
    OutputLock,
    ResultsExistError,
    ResumePlan,
    backup_path,
    plan_resume,
)
from experiments.ray_cluster import connect_ray, run_on_ray
from experiments.results import (
    RESULTS_FILENAME,
    Cell,
    CorruptLine,
    ResultsWriter,
    load_results,
)

__all__ = [
    "EPISODE_CELL",
    "EPISODE_PRELOAD",
    "EPISODE",
    "STOP_EXIT_CODES",
    "episode_cell",
    "episode_config",
    "RunSummary",
    "prepare_output",
    "run_cells",
]

#: The default cell function: one episode of :mod:`experiments.episodes`.
EPISODE_CELL = "experiments.runner:episode_cell"

#: Modules an episode imports (~2 s in all, half of it unified-planning):
#: the fork server imports them once instead of every cell.
EPISODE_PRELOAD: tuple[str, ...] = (
    "experiments.episodes",
    "mujoco",
    "mink",
    "ompl",
    "unified_planning.shortcuts",
    "up_fast_downward",
    "sim.scenes",
    "sim.engines.mujoco",
    "sim.perception.oracle",
    "planning.agent.loop",
    "planning.task.search",
)


#: The headline's cell function, with the imports of an episode preloaded.
EPISODE = CellFunction(EPISODE_CELL, EPISODE_PRELOAD)


def episode_config(cell: dict[str, Any]) -> Any:
    """The :class:`~experiments.episodes.EpisodeConfig` a cell dict asks for.

    Args:
        cell: a :class:`~experiments.results.Cell` as a dict; a ``rerun`` key
            (:class:`experiments.rerun_cells.RecordedCell`) names a Rerun
            recording to write.
    """
    from experiments.episodes import EpisodeConfig

    c = Cell.from_dict(cell)
    return EpisodeConfig(
        goal=c.goal,
        difficulty=c.difficulty,
        seed=c.seed,
        variant=c.variant,
        leaf=c.leaf,
        budget=c.budget,
        backend=c.backend,
        family=c.family,
        perception=c.perception,
        cameras=c.cameras,
        rerun=cell.get("rerun"),
    )


def episode_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Cell function of the headline: run one episode and return its record.

    Args:
        cell: a cell dict (see :func:`episode_config`).

    Returns:
        ``run_episode(episode_config(cell)).to_dict()``.
    """
    from experiments.episodes import run_episode

    return run_episode(episode_config(cell)).to_dict()


# ---------------------------------------------------------------------------
# Many cells.


#: Exit codes after a stop: Ctrl-C (SIGINT) and SIGTERM, 128 + the signal number.
STOP_EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}


@dataclass
class RunSummary:
    """What a run did.

    Attributes:
        results_path: the results file.
        total: cells asked for.
        skipped: cells whose record stands (resume).
        rerun: recorded cells run again (resume), key -> why.
        exit_reasons: counts of exit reasons over this run's records.
        interrupted: the run was stopped (Ctrl-C or SIGTERM) before all cells finished.
        stopped_by: ``"SIGINT"`` or ``"SIGTERM"`` when interrupted, else None.
        corrupt: rejected lines found in the file on resume.
        wall_time_s: wall time of the run [s].
    """

    results_path: Path
    total: int = 0
    skipped: int = 0
    rerun: dict[str, str] = field(default_factory=dict)
    exit_reasons: Counter = field(default_factory=Counter)
    interrupted: bool = False
    stopped_by: str | None = None
    corrupt: list[CorruptLine] = field(default_factory=list)
    wall_time_s: float = 0.0

    @property
    def finished(self) -> int:
        """Cells run to a record in this run (one exit reason each)."""
        return sum(self.exit_reasons.values())

    @property
    def exit_code(self) -> int:
        """0 for a complete run, 130 after Ctrl-C, 143 after SIGTERM."""
        return STOP_EXIT_CODES.get(self.stopped_by or "", 130) if self.interrupted else 0


def prepare_output(
    out_dir: str | os.PathLike[str],
    cells: Sequence[Cell],
    *,
    resume: bool,
    overwrite: bool = False,
) -> tuple[ResultsWriter, ResumePlan, list[CorruptLine]]:
    """Open the results file for appending before any cell runs (the caller holds the lock).

    Args:
        out_dir: output directory (created).
        cells: the cells of this run (resume decides per cell).
        resume: keep existing records; plan which cells stand and which run again.
        overwrite: move an existing results file to a fresh :func:`backup_path`.

    Returns:
        The writer, the resume plan (empty without ``resume``), and the corrupt
        lines found.

    Raises:
        ResultsPathError: the directory or file cannot be written.
        ResultsExistError: records exist and neither ``resume`` nor ``overwrite``.
    """
    path = Path(out_dir) / RESULTS_FILENAME
    writer = ResultsWriter(path)  # fails early on an unwritable directory
    loaded = load_results(path)
    if loaded.records or loaded.corrupt:
        if overwrite:
            writer.close()
            backup = backup_path(path)
            try:
                os.link(path, backup)  # never replaces a file: fails if the name exists
                path.unlink()
            except OSError:  # no hard links here; the lock keeps other runs out meanwhile
                path.rename(backup)
            print(f"moved the old results to {backup}", file=sys.stderr)
            return ResultsWriter(path), ResumePlan(), []
        if not resume:
            writer.close()
            raise ResultsExistError(
                f"{str(path)!r} already holds {len(loaded.records)} record(s); pass --resume to "
                "continue that run or --overwrite to move it aside and start over",
                path,
            )
    plan = plan_resume(loaded.records, cells, package_version()) if resume else ResumePlan()
    return writer, plan, loaded.corrupt


class _Progress:
    """tqdm bar on stderr: ETA plus the running success rate per goal."""

    def __init__(self, total: int, done: int, enabled: bool, desc: str) -> None:
        self._counts: dict[str, list[int]] = defaultdict(lambda: [0, 0])
        self._bar = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(
                total=total,
                initial=done,
                desc=desc,
                unit="cell",
                file=sys.stderr,
                dynamic_ncols=True,
            )

    def seed(self, records: Sequence[dict[str, Any]]) -> None:
        for record in records:
            self._count(record)
        self._show()

    def _count(self, record: dict[str, Any]) -> None:
        tally = self._counts[str(record.get("goal"))]
        tally[0] += bool(record.get("success"))
        tally[1] += 1

    def _show(self) -> None:
        if self._bar is not None and self._counts:
            self._bar.set_postfix_str(
                " ".join(
                    f"{g} {s}/{n} ({100 * s / n:.0f}%)"
                    for g, (s, n) in sorted(self._counts.items())
                ),
                refresh=False,
            )

    def update(self, record: dict[str, Any]) -> None:
        self._count(record)
        self._show()
        if self._bar is not None:
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run_cells(
    cells: Sequence[Cell],
    out_dir: str | os.PathLike[str],
    *,
    cell_fn: CellFunction | str = EPISODE,
    workers: int | None = None,
    resume: bool = False,
    overwrite: bool = False,
    grace_s: float = DEFAULT_GRACE_S,
    ray_address: str | None = None,
    progress: bool = True,
    start_method: str = "forkserver",
    desc: str = "cells",
) -> RunSummary:
    """Run cells in parallel, appending each record to ``OUT/results.jsonl``.

    Everything is checked, and the folder locked, before the first cell runs.

    Args:
        cells: the cells; keys must be unique.
        out_dir: output directory.
        cell_fn: the cell function (a ``"module:function"`` string has no preload).
        workers: parallel workers (default: the machine's cores); with Ray,
            the number of tasks in flight (default: the cluster's CPUs).
        resume: skip cells whose record stands; run again those that ended in
            ``error`` or were made with another budget or package version.
        overwrite: move an existing results file aside first.
        grace_s: seconds past each cell's budget before the hard kill (>= 0).
        ray_address: ``"local"`` (start Ray here), ``"auto"`` (join the
            running cluster) or a cluster address; ``None`` runs locally.
        progress: show the tqdm bar on stderr.
        start_method: multiprocessing start method of the cell processes.
        desc: label of the progress bar.

    Returns:
        The :class:`RunSummary`; ``interrupted`` is set after Ctrl-C or SIGTERM.

    Raises:
        RunnerError: duplicate cells, bad workers or grace, an unresolvable
            cell function, or an unreachable Ray cluster.
        OutputInUseError: another run holds the output folder.
        ResultsPathError / ResultsExistError: see :func:`prepare_output`.
    """
    t0 = time.monotonic()
    function = cell_fn if isinstance(cell_fn, CellFunction) else CellFunction(cell_fn)
    _check_run([c.key() for c in cells], function, workers, grace_s)
    started_ray = connect_ray(ray_address, workers) if ray_address is not None else False
    try:
        with OutputLock(out_dir) as lock:
            if lock.took_over:
                print(f"warning: {lock.took_over}", file=sys.stderr)
            writer, plan, corrupt = prepare_output(
                out_dir, cells, resume=resume, overwrite=overwrite
            )
            summary = RunSummary(writer.path, len(cells), corrupt=corrupt, rerun=dict(plan.rerun))
            for line in corrupt:
                print(f"warning: {writer.path}: {line}", file=sys.stderr)
            if plan.message():
                print(plan.message(), file=sys.stderr)
            pending = [c for c in cells if c.key() not in plan.done]
            summary.skipped = len(cells) - len(pending)
            bar = _Progress(len(cells), summary.skipped, progress, desc)
            if plan.done:
                previous = {r.get("key"): r for r in load_results(writer.path).latest()}
                bar.seed([previous[k] for k in plan.done if k in previous])
            if ray_address is None:
                n = workers or os.cpu_count() or 1
                stream = _run_local(pending, function, n, grace_s, start_method)
            else:
                stream = run_on_ray(pending, function, workers, grace_s)
            _drain(stream, writer, summary, bar)
    finally:
        if started_ray:
            import ray

            ray.shutdown()
    summary.wall_time_s = time.monotonic() - t0
    return summary


def _check_run(
    keys: Sequence[str], function: CellFunction, workers: int | None, grace_s: float
) -> None:
    duplicates = sorted(k for k, n in Counter(keys).items() if n > 1)
    if duplicates:
        raise RunnerError(f"duplicate cells: {duplicates[:5]}", duplicates)
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise RunnerError(f"workers={workers!r} is not allowed; must be an integer >= 1", workers)
    if not (isinstance(grace_s, (int, float)) and 0 <= grace_s < float("inf")):
        raise RunnerError(
            f"grace_s={grace_s!r} is not allowed; a finite number of seconds >= 0", grace_s
        )
    if function.spec.split(":")[0] != __name__:
        resolve_cell_function(function.spec)  # fail before any cell runs


def _drain(
    stream: Generator[dict[str, Any], None, None],
    writer: ResultsWriter,
    summary: RunSummary,
    bar: _Progress,
) -> None:
    """Append every record of ``stream`` as it comes; a stop keeps what is written."""
    signals = _StopSignals()
    try:
        with signals:
            for record in stream:
                with signals.deferred():  # written and counted, or neither
                    writer.append(record)
                    summary.exit_reasons[record.get("exit_reason")] += 1
                bar.update(record)
    except _Stop as stop:
        summary.interrupted, summary.stopped_by = True, stop.signal_name
        stream.close()  # the stream's own cleanup: no new cell starts, running ones are killed
        kill_running_cells()
        print(
            f"\n{stop.signal_name}: stopped; {summary.finished} record(s) of this run are in "
            f"{writer.path}; rerun with --resume to continue",
            file=sys.stderr,
        )
    finally:
        stream.close()
        bar.close()
        writer.close()


class _Stop(KeyboardInterrupt):
    """Ctrl-C or SIGTERM reached the runner (``signal_name`` says which)."""

    def __init__(self, signal_name: str = "SIGINT") -> None:
        self.signal_name = signal_name
        super().__init__(signal_name)


class _StopSignals:
    """While cells run, SIGINT and SIGTERM raise :class:`_Stop` (main thread only).

    Inside :meth:`deferred` a signal waits until the block ends, so a record
    is never written without being counted; a second signal during the
    cleanup is ignored.
    """

    NAMES = ("SIGINT", "SIGTERM")

    def __init__(self) -> None:
        self._previous: dict[int, Any] = {}
        self._deferring = False
        self._pending: str | None = None

    def _on_signal(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        for sig in self._previous:  # one stop is enough; the cleanup must run through
            signal.signal(sig, signal.SIG_IGN)
        if self._deferring:
            self._pending = name
            return
        raise _Stop(name)

    def __enter__(self) -> _StopSignals:
        if threading.current_thread() is threading.main_thread():
            for name in self.NAMES:
                sig = getattr(signal, name)
                self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
        if exc_type is KeyboardInterrupt:  # a Ctrl-C that came before our handler
            raise _Stop("SIGINT") from None

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Hold a stop until the block is done."""
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False
        if self._pending is not None:
            raise _Stop(self._pending)


def _run_local(
    cells: Sequence[Cell], function: CellFunction, workers: int, grace_s: float, start_method: str
) -> Generator[dict[str, Any], None, None]:
    stop = threading.Event()

    def one(cell: Cell) -> dict[str, Any] | None:
        if stop.is_set():
            return None
        record = run_cell_isolated(
            cell.to_dict(), function.spec, grace_s, start_method, stop, function.preload
        )
        return None if stop.is_set() else record  # killed by Ctrl-C/SIGTERM: not a result

    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="cell")
    futures: set[Future] = {pool.submit(one, c) for c in cells}
    try:
        while futures:
            finished, futures = wait(futures, timeout=0.5, return_when=FIRST_COMPLETED)
            for future in finished:
                record = future.result()
                if record is not None:
                    yield record
    finally:
        if futures:
            stop.set()
            kill_running_cells()
        pool.shutdown(wait=True, cancel_futures=True)
