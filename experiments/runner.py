"""Parallel runner: every cell in its own worker process, records appended as they finish.

The runner is generic over the *cell function*, named ``"module:function"``:
it takes a cell as a plain dict (:meth:`experiments.results.Cell.to_dict`)
and returns a record dict. The default, :func:`episode_cell`, runs one
episode through :func:`experiments.episodes.run_episode`.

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
import importlib
import multiprocessing
import multiprocessing.connection
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.episodes import package_version
from experiments.errors import ExperimentError
from experiments.output import (
    OutputLock,
    ResultsExistError,
    ResumePlan,
    backup_path,
    plan_resume,
)
from experiments.results import (
    RESULTS_FILENAME,
    Cell,
    CorruptLine,
    ResultsWriter,
    load_results,
)
from planning.agent.loop import ExitReason

#: The default cell function: one episode of :mod:`experiments.episodes`.
EPISODE_CELL = "experiments.runner:episode_cell"

#: Seconds past a cell's budget before its process group is killed.
DEFAULT_GRACE_S = 15.0

START_METHODS = ("forkserver", "spawn", "fork")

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


@dataclass(frozen=True)
class CellFunction:
    """A cell function by name, with the modules its worker processes import ahead.

    Attributes:
        spec: ``"module:function"``; the function takes a cell dict and
            returns a record dict.
        preload: modules the fork server imports once, so each cell forked
            from it does not pay for them (missing ones are skipped).
    """

    spec: str
    preload: tuple[str, ...] = ()


#: The headline's cell function, with the imports of an episode preloaded.
EPISODE = CellFunction(EPISODE_CELL, EPISODE_PRELOAD)


class RunnerError(ExperimentError):
    """Root of the runner's errors (bad cells, workers, grace, Ray)."""


class CellFunctionError(RunnerError):
    """A cell function spec cannot be resolved (``value``: the spec)."""

    @classmethod
    def of(cls, spec: str, reason: str) -> CellFunctionError:
        """The error for ``spec`` and why it does not resolve."""
        return cls(f"cell function {spec!r}: {reason}; expected 'package.module:function'", spec)


def resolve_cell_function(spec: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """Import the function named by ``"module:function"``.

    Raises:
        CellFunctionError: malformed spec, module not importable, or no such
            callable in it (the message lists the module's public callables).
    """
    if not isinstance(spec, str) or spec.count(":") != 1:
        raise CellFunctionError.of(str(spec), "not of the form module:function")
    module_name, func_name = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise CellFunctionError.of(spec, f"module not importable ({exc})") from exc
    func = getattr(module, func_name, None)
    if not callable(func):
        public = sorted(n for n, v in vars(module).items() if callable(v) and not n.startswith("_"))
        raise CellFunctionError.of(spec, f"no callable {func_name!r}; the module has {public}")
    return func


def episode_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """Cell function of the headline: run one episode and return its record.

    Args:
        cell: a :class:`~experiments.results.Cell` as a dict.

    Returns:
        ``run_episode(config).to_dict()``.
    """
    from experiments.episodes import EpisodeConfig, run_episode

    c = Cell.from_dict(cell)
    config = EpisodeConfig(
        goal=c.goal,
        difficulty=c.difficulty,
        seed=c.seed,
        variant=c.variant,
        leaf=c.leaf,
        budget=c.budget,
        backend=c.backend,
    )
    return run_episode(config).to_dict()


# ---------------------------------------------------------------------------
# One cell in one child process.

# Process groups of running children, so Ctrl-C can kill them all.
_LIVE_GROUPS: set[int] = set()
_LIVE_LOCK = threading.Lock()
_PRELOADED: set[tuple[str, str]] = set()


def _cell_child(spec: str, cell: dict[str, Any], conn: Any) -> None:
    # Own process group: the hard kill reaches what the cell started too,
    # and the terminal's Ctrl-C goes to the runner only.
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        func = resolve_cell_function(spec)
        record = func(dict(cell))
        conn.send(("ok", record))
    except BaseException as exc:  # the parent turns this into an error record
        conn.send(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc(limit=8)))
    finally:
        conn.close()


def _kill_group(pgid: int) -> None:
    # The child leads its own group (pgid == pid); a group exists only while
    # a member lives, so this never hits a recycled pid.
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def kill_running_cells() -> int:
    """SIGKILL the process groups of every running cell; returns how many."""
    with _LIVE_LOCK:
        groups = list(_LIVE_GROUPS)
    for pgid in groups:
        _kill_group(pgid)
    return len(groups)


def _context(
    start_method: str, spec: str, preload: Sequence[str] = ()
) -> multiprocessing.context.BaseContext:
    if start_method not in START_METHODS:
        raise RunnerError(
            f"start method {start_method!r} unknown; allowed: {START_METHODS}", start_method
        )
    ctx = multiprocessing.get_context(start_method)
    if start_method == "forkserver" and (start_method, spec) not in _PRELOADED:
        # The server imports the cell's module once; each cell forks from it,
        # so heavy imports (MuJoCo, OMPL, planners) are not paid per cell.
        # Only the first call's list counts: the server starts once per process.
        modules = [spec.split(":")[0], *preload]
        # Each child re-runs the main module by name; preloading it too makes runpy warn.
        main_spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        modules = [m for m in modules if main_spec is None or m != main_spec.name]
        ctx.set_forkserver_preload(modules)
        _PRELOADED.add((start_method, spec))
    return ctx


def run_cell_isolated(
    cell: dict[str, Any],
    spec: str = EPISODE_CELL,
    grace_s: float = DEFAULT_GRACE_S,
    start_method: str = "forkserver",
    stop: threading.Event | None = None,
    preload: Sequence[str] = (),
) -> dict[str, Any]:
    """Run one cell in a child process with a hard kill; always returns a record.

    Args:
        cell: the cell as a dict (needs ``budget`` in [s]).
        spec: the cell function, ``"module:function"``.
        grace_s: seconds allowed past the budget before the kill.
        start_method: multiprocessing start method.
        stop: when set (Ctrl-C, SIGTERM), the child is killed at once and the
            record returned is not a result (the caller discards it).
        preload: modules the fork server imports ahead (see :class:`CellFunction`).

    Returns:
        The finished record: the function's record, or a ``timed_out`` /
        ``error`` record built from the cell.
    """
    c = Cell.from_dict(cell)
    limit = float(c.budget) + float(grace_s)
    ctx = _context(start_method, spec, preload)
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_cell_child, args=(spec, c.to_dict(), sender), daemon=True)
    t0 = time.monotonic()
    proc.start()
    sender.close()
    with _LIVE_LOCK:
        _LIVE_GROUPS.add(proc.pid)
    message, timed_out = None, False
    try:
        message = _await_message(receiver, proc, t0 + limit, stop)
        timed_out = message is None and proc.is_alive() and time.monotonic() >= t0 + limit
        if message is not None:
            proc.join(timeout=5)  # a finished child exits on its own
    finally:
        _kill_group(proc.pid)  # the hard kill, or what a finished cell left running
        if proc.is_alive():
            proc.kill()
        proc.join(timeout=10)
        with _LIVE_LOCK:
            _LIVE_GROUPS.discard(proc.pid)
        receiver.close()
    elapsed = time.monotonic() - t0
    if message is None:
        if timed_out:
            return failure_record(
                c,
                ExitReason.TIMED_OUT,
                f"killed after {elapsed:.1f} s (budget {c.budget:g} s + grace {grace_s:g} s)",
                elapsed,
            )
        return failure_record(
            c,
            ExitReason.ERROR,
            f"worker exited without a record (exit code {proc.exitcode})",
            elapsed,
        )
    if message[0] == "error":
        return failure_record(c, ExitReason.ERROR, message[1], elapsed, traceback_text=message[2])
    record = message[1]
    if not isinstance(record, dict):
        return failure_record(
            c,
            ExitReason.ERROR,
            f"cell function returned {type(record).__name__}, expected a dict",
            elapsed,
        )
    return finish_record(c, record, elapsed)


def _await_message(
    receiver: Any, proc: Any, deadline: float, stop: threading.Event | None
) -> tuple | None:
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0 or (stop is not None and stop.is_set()):
            return None
        ready = multiprocessing.connection.wait(
            [receiver, proc.sentinel], timeout=min(remaining, 0.5)
        )
        if receiver in ready or receiver.poll():
            try:
                return receiver.recv()
            except (EOFError, OSError):
                return None
        if proc.sentinel in ready:
            return None


def _base_fields(cell: Cell) -> dict[str, Any]:
    return {
        "goal": cell.goal,
        "variant": cell.variant,
        "difficulty": cell.difficulty,
        "seed": cell.seed,
        "backend": cell.backend,
    }


def finish_record(cell: Cell, record: dict[str, Any], elapsed_s: float) -> dict[str, Any]:
    """The cell function's record plus the cell, its key and the runner's timing.

    Args:
        cell: the cell that produced it.
        record: what the cell function returned.
        elapsed_s: wall time of the worker process [s], start to record.
    """
    out = _base_fields(cell)
    out.update(record)
    out["cell"] = cell.to_dict()
    out["key"] = cell.key()
    out["runner"] = {
        "worker_wall_time_s": round(elapsed_s, 4),
        "host": socket.gethostname(),
        "version": package_version(),  # what resume compares (the git description is not)
    }
    return out


def failure_record(
    cell: Cell,
    exit_reason: ExitReason,
    message: str,
    elapsed_s: float,
    traceback_text: str | None = None,
) -> dict[str, Any]:
    """A record for a cell that produced none (killed, raised, crashed).

    Args:
        cell: the cell.
        exit_reason: :attr:`ExitReason.TIMED_OUT` or :attr:`ExitReason.ERROR`.
        message: what happened, in words.
        elapsed_s: wall time until the runner gave up [s].
        traceback_text: the worker's traceback, for ``error``.
    """
    record: dict[str, Any] = {
        "success": False,
        "exit_reason": exit_reason.value,
        "message": message,
        "error": message if exit_reason is ExitReason.ERROR else None,
        "planning_time_s": None,
        "wall_time_s": round(elapsed_s, 4),
        "replans": None,
        "planner_calls": None,
        "counts": None,
        "init_facts": None,
        "plan": [],
        "version": package_version(),
        "budget_s": float(cell.budget),
        "leaf": cell.leaf,
    }
    if traceback_text:
        record["traceback"] = traceback_text
    return finish_record(cell, record, elapsed_s)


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
            os.link(path, backup)  # never replaces a file: fails if the name exists
            path.unlink()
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
                stream = _run_ray(pending, function, workers, grace_s)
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
    stream: Iterator[dict[str, Any]], writer: ResultsWriter, summary: RunSummary, bar: _Progress
) -> None:
    """Append every record of ``stream`` as it comes; a stop keeps what is written."""
    try:
        with _stop_on_sigterm():
            for record in stream:
                writer.append(record)
                summary.exit_reasons[record.get("exit_reason")] += 1
                bar.update(record)
    except _Stop as stop:
        summary.interrupted, summary.stopped_by = True, stop.signal_name
        kill_running_cells()
        print(
            f"\n{stop.signal_name}: stopped; {summary.finished} record(s) of this run are in "
            f"{writer.path}; rerun with --resume to continue",
            file=sys.stderr,
        )
    finally:
        bar.close()
        writer.close()


class _Stop(KeyboardInterrupt):
    """Ctrl-C or SIGTERM reached the runner (``signal_name`` says which)."""

    def __init__(self, signal_name: str = "SIGINT") -> None:
        self.signal_name = signal_name
        super().__init__(signal_name)


@contextlib.contextmanager
def _stop_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM (and Ctrl-C) into :class:`_Stop` while cells run (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        try:
            yield
        except KeyboardInterrupt as exc:
            raise exc if isinstance(exc, _Stop) else _Stop("SIGINT") from None
        return

    def on_sigterm(signum: int, frame: Any) -> None:
        raise _Stop("SIGTERM")

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    except KeyboardInterrupt as exc:
        raise exc if isinstance(exc, _Stop) else _Stop("SIGINT") from None
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run_local(
    cells: Sequence[Cell], function: CellFunction, workers: int, grace_s: float, start_method: str
) -> Iterator[dict[str, Any]]:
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


def require_ray() -> None:
    """Raise :class:`RunnerError` with the install command when Ray is missing."""
    try:
        import ray  # noqa: F401
    except ImportError as exc:
        raise RunnerError(
            "--ray needs the 'ray' package: pip install 'boxel-tamp[cluster]' (or pip install ray)"
        ) from exc


#: Seconds to wait for a Ray cluster's port before giving up.
RAY_CONNECT_TIMEOUT_S = 5.0


def check_ray_reachable(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Fail fast when a Ray cluster address does not answer on its port.

    ``"local"`` and ``"auto"`` are not probed (Ray itself answers at once for
    those). ``ray://HOST[:PORT]`` is a Ray client address (port 10001 by
    default); ``HOST[:PORT]`` a cluster's GCS (port 6379 by default).

    Raises:
        RunnerError: malformed address, or nothing accepts a connection
            within ``timeout_s`` [s].
    """
    if address in ("local", "auto"):
        return
    rest, default_port = (address[6:], 10001) if address.startswith("ray://") else (address, 6379)
    host, _, port_text = rest.rpartition(":") if ":" in rest else (rest, "", "")
    try:
        port = int(port_text) if port_text else default_port
    except ValueError:
        port = -1
    if not host or not 0 < port < 65536:
        raise RunnerError(
            f"--ray: {address!r} is not allowed; use auto, local, HOST:PORT or ray://HOST:PORT",
            address,
        )
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise RunnerError(
            f"--ray: cannot reach {address!r} ({host}:{port}: {exc.strerror or exc}) within "
            f"{timeout_s:g} s; is the cluster up? (--ray local starts one here)",
            address,
        ) from exc


def connect_ray(address: str, workers: int | None = None) -> bool:
    """Connect to Ray unless already connected; returns whether this call connected.

    Args:
        address: ``"local"`` starts a Ray instance on this machine (``workers``
            CPUs, default all); ``"auto"`` joins the running cluster; anything
            else is a cluster address such as ``"ray://head:10001"``.
        workers: CPUs of a local instance.

    Raises:
        RunnerError: Ray is missing, the address does not answer, or Ray
            refuses to connect.
    """
    check_ray_reachable(address)
    require_ray()
    import ray

    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"ignore_reinit_error": True, "log_to_driver": False}
    if address == "local":
        kwargs["include_dashboard"] = False
        if workers:
            kwargs["num_cpus"] = workers
    else:
        kwargs["address"] = address
    # Workers import this package (and any cell module beside it) from the
    # driver's tree, as the driver does, even when it is not installed.
    root = str(Path(__file__).resolve().parent.parent)
    paths = [root] + [p for p in sys.path if p.startswith(root) and p != root]
    if os.environ.get("PYTHONPATH"):
        paths.append(os.environ["PYTHONPATH"])
    kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(paths)}}
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise RunnerError(f"--ray {address}: cannot connect: {exc}", address) from exc
    return True


def _run_ray(
    cells: Sequence[Cell], function: CellFunction, workers: int | None, grace_s: float
) -> Iterator[dict[str, Any]]:
    import ray

    remote = ray.remote(num_cpus=1, max_retries=0)(run_cell_isolated)
    in_flight = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    queue = list(cells)
    refs: dict[Any, Cell] = {}
    try:
        while queue or refs:
            while queue and len(refs) < in_flight:
                cell = queue.pop(0)
                ref = remote.remote(
                    cell.to_dict(), function.spec, grace_s, "forkserver", None, function.preload
                )
                refs[ref] = cell
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
            for ref in ready:
                cell = refs.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as exc:
                    yield failure_record(cell, ExitReason.ERROR, f"ray task failed: {exc}", 0.0)
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
