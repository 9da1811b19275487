"""One cell in its own child process, with a hard kill: the runner's unit of isolation.

A *cell function*, named ``"module:function"`` (:class:`CellFunction`), takes
a cell as a plain dict (:meth:`experiments.results.Cell.to_dict`) and returns
a record dict. :func:`run_cell_isolated` runs it in a fresh child process that
leads its own process group; past ``budget + grace`` seconds the whole group
(the child and anything it started) is killed with SIGKILL and the cell is
recorded ``timed_out``. A function that raises, or a child that dies without
a record, gives an ``error`` record with the message or the exit code.
"""

from __future__ import annotations

import importlib
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from experiments.episodes import package_version
from experiments.errors import ExperimentError
from experiments.results import Cell
from planning.agent.report import ExitReason

__all__ = [
    "DEFAULT_GRACE_S",
    "START_METHODS",
    "CellFunction",
    "RunnerError",
    "CellFunctionError",
    "resolve_cell_function",
    "run_cell_isolated",
    "kill_running_cells",
    "finish_record",
    "failure_record",
]

#: Seconds past a cell's budget before its process group is killed.
DEFAULT_GRACE_S = 15.0

START_METHODS = ("forkserver", "spawn", "fork")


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


# ---------------------------------------------------------------------------
# One cell in one child process.

# Process groups of running children, so Ctrl-C can kill them all.
_LIVE_GROUPS: set[int] = set()
_LIVE_LOCK = threading.Lock()
_PRELOADED: set[tuple[str, str]] = set()


def _cell_child(spec: str, cell: dict[str, Any], conn: Any, tmpdir: str) -> None:
    # Own process group: the hard kill reaches what the cell started too,
    # and the terminal's Ctrl-C goes to the runner only.
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Every temporary file of the cell (multiprocessing's pymp-*, Fast Downward's
    # work dirs, those of processes it starts) goes into a folder the parent
    # removes when the cell ends, killed or not.
    os.environ["TMPDIR"] = tmpdir
    tempfile.tempdir = tmpdir
    # a forked child inherits the fork server's cached pymp-* folder: use its own
    multiprocessing.current_process()._config.pop("tempdir", None)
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


def _sweep_planner_files() -> None:
    """Remove the Fast Downward work files of a cell killed with its planner (owner dead)."""
    try:
        from planning.task.fd_resident import sweep_stale_workdirs

        sweep_stale_workdirs()
    except Exception:  # cleaning up must never cost the cell's record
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
    spec: str,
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
    # keys a Cell does not hold (a RecordedCell's ``rerun``) go on to the cell function
    given = {**cell, **c.to_dict()}
    tmpdir = tempfile.mkdtemp(prefix="boxel-cell-")
    proc = ctx.Process(target=_cell_child, args=(spec, given, sender, tmpdir), daemon=True)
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
        shutil.rmtree(tmpdir, ignore_errors=True)
        if message is None:
            _sweep_planner_files()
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
