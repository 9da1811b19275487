"""Fast Downward without its per-call interpreter starts: a unified-planning engine.

up-fast-downward runs each call as ``python fast-downward.py``, whose driver
starts a second interpreter for the translator (``python -m
fast_downward.translate``) and then the search binary. On this machine the
two interpreter starts (with their imports) cost about 0.25 s of a 0.35 s call
at semantic scale, where translation itself takes about 0.06 s and search
under 0.01 s.

:class:`ResidentFastDownward` is the same planner with the same binaries,
options and exit codes, minus that overhead:

- the translator runs in a resident server (:mod:`planning.task._fd_translate_server`)
  started once per process, which imports it once and forks a fresh child
  per call, so every call starts from untouched translator state and an
  overrunning translation is killed like any process;
- the search binary (``downward``) is run directly on the translator's
  ``output.sas``, with the search options the driver would pass (aliases
  come from Fast Downward's own alias table); the server starts it too, so
  every Fast Downward process is the server's child.

Nothing outlives the caller: the server and its children stay in the
caller's process group (a kill of the group reaches them), each child dies
with the server (``PR_SET_PDEATHSIG``), and the server kills its child and
exits when the caller dies. A call's files live in a per-process work
directory (``$TMPDIR/fd-PID-START-*``) that is removed at exit, by the server
when the caller is killed, and otherwise (the whole group killed at once) by
:func:`sweep_stale_workdirs` at the next start of any process that plans.

It is a unified-planning ``PDDLPlanner``: UP's ``PDDLWriter`` writes the
task, UP parses the plan back (names mapped through the writer), and the
result is a ``PlanGenerationResult`` with FD's status codes mapped as
up-fast-downward maps them. It registers with UP's factory as
``fast-downward-resident``; :class:`planning.task.fd.FastDownward` uses it by
default (``FDConfig(driver="resident")``). Its :meth:`ResidentFastDownward.solve_sas`
skips the translator for a caller that grounds the task itself
(:mod:`planning.task.sas`, the lazy search's default): the same server runs
only the search binary on that task.

Limits: single-plan searches (the plan is read from the plan file or, for
iterated searches, the last numbered one); no portfolios; POSIX only (fork);
the parent-death signal is Linux only (elsewhere the server's own watch of
its parent remains).
"""

from __future__ import annotations

import atexit
import importlib.resources
import importlib.util
import json
import multiprocessing.util
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import unified_planning as up
from unified_planning.engines import PlanGenerationResultStatus as UPStatus
from unified_planning.engines.results import LogLevel, LogMessage, PlanGenerationResult
from unified_planning.io import PDDLReader, PDDLWriter
from up_fast_downward import FastDownwardPDDLPlanner

__all__ = [
    "ResidentFastDownward",
    "SasSearchResult",
    "TranslatorServer",
    "translator_server",
    "work_root",
    "sweep_stale_workdirs",
    "search_options_for_alias",
    "register",
    "ENGINE_NAME",
]

ENGINE_NAME = "fast-downward-resident"

_DOWNWARD = importlib.resources.files("up_fast_downward").joinpath("downward")
_BIN_DIR = Path(str(_DOWNWARD.joinpath("builds/release/bin")))
_SEARCH_BIN = _BIN_DIR / "downward"
_SERVER = Path(__file__).with_name("_fd_translate_server.py")

# FD exit codes (driver/returncodes.py) the translator phase can end with
_TRANSLATE_OUT_OF_MEMORY = 20
_TRANSLATE_OUT_OF_TIME = 21


def _load_aliases() -> dict[str, list[str]]:
    """Fast Downward's own alias table (``driver/aliases.py``), loaded under a private name."""
    driver = Path(str(_DOWNWARD.joinpath("driver")))
    spec = importlib.util.spec_from_file_location(
        "_up_fd_driver", driver / "__init__.py", submodule_search_locations=[str(driver)]
    )
    package = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("_up_fd_driver", package)
    spec.loader.exec_module(package)
    aliases = importlib.import_module("_up_fd_driver.aliases")
    return aliases.ALIASES


_ALIASES: dict[str, list[str]] | None = None


def search_options_for_alias(alias: str) -> list[str]:
    """The search-component options Fast Downward's driver uses for ``alias``.

    Raises:
        ValueError: unknown alias, or a portfolio alias (not supported here).
    """
    global _ALIASES
    if _ALIASES is None:
        _ALIASES = _load_aliases()
    if alias not in _ALIASES:
        raise ValueError(
            f"unknown Fast Downward alias {alias!r} (portfolio aliases are not supported "
            f"by {ENGINE_NAME}); allowed: {', '.join(sorted(_ALIASES))}"
        )
    return list(_ALIASES[alias])


class TranslatorError(RuntimeError):
    """The resident translator server could not be started or stopped answering."""


class TranslatorServer:
    """One resident Fast Downward process host (see :mod:`planning.task._fd_translate_server`).

    It translates, and runs the search binary, in children it forks per call.
    Thread-safe: calls are serialised. A server that died (killed, crashed)
    is restarted on the next call.

    Args:
        workdir: a directory the server removes if this process dies (where
            the calls' files are), or None.
    """

    def __init__(self, workdir: str | None = None) -> None:
        self.workdir = workdir
        self._proc: subprocess.Popen | None = None
        self._buf = b""
        self._lock = threading.Lock()
        self.starts = 0

    @property
    def pid(self) -> int | None:
        """The server's process id while it runs."""
        return self._proc.pid if self.alive() else None

    def _start(self) -> None:
        # Same process group as the caller (no new session): a kill of the
        # caller's group reaches the server and its children. The server
        # exits when this process dies and ignores SIGINT itself.
        cmd = [sys.executable, "-s", str(_SERVER), str(_BIN_DIR), str(os.getpid())]
        self._proc = subprocess.Popen(
            cmd + ([self.workdir] if self.workdir else []),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        self._buf = b""
        self.starts += 1
        hello = self._readline(time.monotonic() + 30.0)
        if hello is None or not json.loads(hello).get("ready"):
            self.close()
            raise TranslatorError(
                f"the Fast Downward translator server did not start (got {hello!r}); "
                f"check that {_BIN_DIR / 'fast_downward'} exists"
            )

    def _readline(self, deadline: float | None) -> str | None:
        """One line from the server, or None at end of output or at ``deadline``.

        Reads the pipe's file descriptor directly into our own buffer: a
        buffered file object could swallow the next reply while ``select``
        waits on the (then empty) descriptor.
        """
        fd = self._proc.stdout.fileno()
        while b"\n" not in self._buf:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([fd], [], [], wait)
            if not ready:
                return None
            chunk = os.read(fd, 65536)
            if not chunk:
                return None
            self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        return line.decode("utf-8", errors="replace")

    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def translate(
        self, args: list[str], log_path: str, cwd: str, deadline: float | None
    ) -> tuple[int, bool]:
        """Run the translator on ``args``; return ``(returncode, timed_out)``.

        Output goes to ``log_path``. At ``deadline`` (``time.monotonic()``)
        the translation is killed and ``timed_out`` is True.
        """
        return self._call({"args": args, "log": log_path, "cwd": cwd}, deadline)

    def search(
        self, cmd: list[str], stdin_path: str, log_path: str, cwd: str, deadline: float | None
    ) -> tuple[int, bool]:
        """Run ``cmd`` (the search binary) reading ``stdin_path``; return ``(returncode, timed_out)``.

        Output (stdout and stderr) goes to ``log_path``; at ``deadline`` the
        process is killed and ``timed_out`` is True.
        """
        request = {"exec": cmd, "stdin": stdin_path, "log": log_path, "cwd": cwd}
        return self._call(request, deadline)

    def _call(self, request: dict, deadline: float | None) -> tuple[int, bool]:
        with self._lock:
            if not self.alive():
                self._start()
            try:
                return self._exchange(request, deadline)
            except BaseException:
                # e.g. Ctrl-C mid-call: replies may be pending, so start afresh next time
                self.close(kill=True)
                raise

    def _exchange(self, request: dict, deadline: float | None) -> tuple[int, bool]:
        try:
            self._proc.stdin.write(json.dumps(request).encode() + b"\n")
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError):
            self.close()
            raise TranslatorError("the translator server died before the request") from None
        started = self._readline(time.monotonic() + 30.0)
        if started is None or "pid" not in json.loads(started):
            self.close()
            raise TranslatorError(f"the translator server did not start a child: {started!r}")
        pid = json.loads(started)["pid"]
        done = self._readline(deadline)
        timed_out = False
        if done is None and self.alive():  # overran: kill only this call's child
            # (its pid cannot be reused yet: the server reaps it only after
            # it died, and replies before waiting for the next request)
            timed_out = True
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            done = self._readline(time.monotonic() + 10.0)
        if done is None:
            self.close()
            raise TranslatorError("the translator server stopped answering")
        return int(json.loads(done)["returncode"]), timed_out

    def close(self, kill: bool = False) -> None:
        """Stop the server: ask it to quit (or SIGKILL it, and so its child, if ``kill``)."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if kill:
            proc.kill()
        else:  # "quit": we live on, so the server must not remove our files
            try:
                proc.stdin.write(b'{"quit": true}\n')
            except OSError:
                pass
        try:
            proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()


# Work directories: $TMPDIR/fd-PID-START-XXXXXXXX, START the owner's start time
# (so a recycled pid does not make a dead owner look alive)
_WORKDIR_PREFIX = "fd-"
_WORKDIR_NAME = re.compile(r"^fd-(\d+)-(\d+)-[^/]+$")


def _start_token(pid: int) -> str | None:
    """The start time of process ``pid`` as a string, or None if it is gone (or a zombie)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except FileNotFoundError:
        return None
    except OSError:  # no procfs here: existence is all we can tell
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return None
        except PermissionError:
            pass
        return "0"
    # the command name (field 2) may hold spaces and ')'; then state (3) ... starttime (22)
    fields = stat[stat.rindex(b")") + 2 :].split()
    if fields[0] in (b"Z", b"X"):  # exited, not yet reaped: it will never plan again
        return None
    return fields[19].decode()


def sweep_stale_workdirs(tmp: str | None = None) -> list[str]:
    """Remove this user's Fast Downward work directories whose owner process is dead.

    A process killed together with its server (SIGKILL to the whole process
    group) cannot clean up after itself; whoever plans next does, here.

    Args:
        tmp: the directory to sweep (default: :func:`tempfile.gettempdir`).

    Returns:
        The directories removed.
    """
    tmp = tmp or tempfile.gettempdir()
    removed = []
    try:
        entries = list(os.scandir(tmp))
    except OSError:
        return removed
    for entry in entries:
        match = _WORKDIR_NAME.match(entry.name)
        if match is None:
            continue
        try:
            if not entry.is_dir(follow_symlinks=False) or entry.stat().st_uid != os.getuid():
                continue
        except OSError:
            continue
        pid, token = int(match.group(1)), match.group(2)
        if _start_token(pid) != token:
            shutil.rmtree(entry.path, ignore_errors=True)
            removed.append(entry.path)
    return removed


_SERVER_LOCK = threading.Lock()
_SERVER_INSTANCE: TranslatorServer | None = None
_SERVER_PID: int | None = None
_WORK_ROOT: str | None = None
_WORK_ROOT_PID: int | None = None


def work_root() -> str:
    """This process's work directory for Fast Downward calls (made, after a sweep, on first use)."""
    with _SERVER_LOCK:
        return _work_root_locked()


def _work_root_locked() -> str:
    global _WORK_ROOT, _WORK_ROOT_PID
    pid = os.getpid()
    if _WORK_ROOT is None or _WORK_ROOT_PID != pid:  # first use, or a forked child
        sweep_stale_workdirs()
        token = _start_token(pid) or "0"
        _WORK_ROOT = tempfile.mkdtemp(prefix=f"{_WORKDIR_PREFIX}{pid}-{token}-")
        _WORK_ROOT_PID = pid
        # multiprocessing children end in os._exit, which skips atexit; their
        # finalizers still run (the runner's cells are such children)
        multiprocessing.util.Finalize(None, _close_server, exitpriority=10)
    elif not os.path.isdir(_WORK_ROOT):  # someone cleaned the temp dir under us
        os.makedirs(_WORK_ROOT, mode=0o700, exist_ok=True)
    return _WORK_ROOT


def translator_server() -> TranslatorServer:
    """The process-wide translator server (a fresh one after a fork)."""
    global _SERVER_INSTANCE, _SERVER_PID
    with _SERVER_LOCK:
        if _SERVER_INSTANCE is None or _SERVER_PID != os.getpid():
            _SERVER_PID = os.getpid()
            _SERVER_INSTANCE = TranslatorServer(workdir=_work_root_locked())
        return _SERVER_INSTANCE


@atexit.register
def _close_server() -> None:
    """Remove this process's work directory and stop its server (idempotent).

    Files first: a kill between the two then leaves only a server, which
    follows its dying parent anyway.
    """
    if _WORK_ROOT is not None and _WORK_ROOT_PID == os.getpid():
        shutil.rmtree(_WORK_ROOT, ignore_errors=True)
    if _SERVER_INSTANCE is not None and _SERVER_PID == os.getpid():
        _SERVER_INSTANCE.close()


def _read(path: str) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read()
    except OSError:
        return ""


class ResidentFastDownward(FastDownwardPDDLPlanner):
    """up-fast-downward's planner with a resident translator and a direct search call.

    Accepts up-fast-downward's parameters (``fast_downward_alias``,
    ``fast_downward_search_config``, ``fast_downward_translate_options``,
    ``fast_downward_search_time_limit``, ``log_level``); the anytime ones are
    accepted and ignored (one-shot planning only).
    """

    @property
    def name(self) -> str:
        return "Fast Downward (resident translator)"

    def _plan_from_str(self, problem, plan_str, get_item_named):
        # UP builds a new PDDLReader (a full PDDL grammar, ~20 ms) per plan;
        # reading a plan needs none of it, so one reader per environment serves
        reader = getattr(self, "_reader", None)
        if reader is None or reader._env is not problem.environment:
            reader = self._reader = PDDLReader(problem.environment)
        return reader.parse_plan_string(problem, plan_str, get_item_named)

    def _search_options(self) -> list[str]:
        if self._fd_search_config:
            return ["--search", *self._fd_search_config.split()]
        return search_options_for_alias(self._fd_alias or "lama-first")

    def _solve(self, problem, heuristic=None, timeout=None, output_stream=None):
        assert isinstance(problem, up.model.Problem)
        deadline = None if timeout is None else time.monotonic() + float(timeout)
        self._writer = PDDLWriter(problem, self._needs_requirements, self._rewrite_bool_assignments)
        server = translator_server()
        with tempfile.TemporaryDirectory(prefix="call-", dir=work_root()) as tmp:
            domain = os.path.join(tmp, "domain.pddl")
            task = os.path.join(tmp, "problem.pddl")
            sas = os.path.join(tmp, "output.sas")
            plan_file = os.path.join(tmp, "plan.txt")
            self._writer.write_domain(domain)
            self._writer.write_problem(task)
            search = self._search_options()  # an unknown alias fails before any process runs

            t0 = time.monotonic()
            args = [domain, task, "--sas-file", sas, *(self._fd_translate_options or [])]
            log_path = os.path.join(tmp, "translate.log")
            rc, timed_out = server.translate(args, log_path, tmp, deadline)
            t1 = time.monotonic()
            logs = [_read(log_path)]
            if timed_out or rc != 0:
                status = (
                    UPStatus.TIMEOUT
                    if timed_out or rc == _TRANSLATE_OUT_OF_TIME
                    else UPStatus.MEMOUT
                    if rc == _TRANSLATE_OUT_OF_MEMORY
                    else UPStatus.INTERNAL_ERROR
                )
                logs.append(
                    f"translate exit code: {rc}{' (killed at the timeout)' if timed_out else ''}"
                )
                return self._result(status, None, logs, t1 - t0, 0.0)

            cmd = [str(_SEARCH_BIN), *search, "--internal-plan-file", plan_file]
            remaining = None if deadline is None else max(1e-3, deadline - time.monotonic())
            if self._fd_search_time_limit is not None:  # the driver's --search-time-limit
                limit = _seconds(self._fd_search_time_limit)
                remaining = limit if remaining is None else min(remaining, limit)
            search_log = os.path.join(tmp, "search.log")
            search_deadline = None if remaining is None else time.monotonic() + remaining
            rc, timed_out = server.search(cmd, sas, search_log, tmp, search_deadline)
            t2 = time.monotonic()
            logs.append(_read(search_log))
            plan = None
            found = _plan_path(plan_file)
            if found is not None:
                plan = self._plan_from_file(problem, found, self._writer.get_item_named)
            if timed_out:
                logs.append("search killed at the timeout")
                return self._result(UPStatus.TIMEOUT, plan, logs, t1 - t0, t2 - t1)
            status = self._result_status(problem, plan, rc, None)
            if status is UPStatus.INTERNAL_ERROR:
                logs.append(f"search exit code: {rc}")
            return self._result(status, plan, logs, t1 - t0, t2 - t1)

    def solve_sas(self, sas_text: str, timeout: float | None = None) -> SasSearchResult:
        """Run the search binary on a ground task already in SAS+ form (no translator).

        For callers that ground the task themselves (:mod:`planning.task.sas`);
        same server, options, exit codes and kill-safety as :meth:`solve`.

        Args:
            sas_text: the task, as Fast Downward's translator would write ``output.sas``.
            timeout: wall-clock limit [s], or None.
        """
        deadline = None if timeout is None else time.monotonic() + float(timeout)
        search = self._search_options()  # an unknown alias fails before any process runs
        server = translator_server()
        with tempfile.TemporaryDirectory(prefix="call-", dir=work_root()) as tmp:
            sas = os.path.join(tmp, "output.sas")
            with open(sas, "w") as f:
                f.write(sas_text)
            plan_file = os.path.join(tmp, "plan.txt")
            cmd = [str(_SEARCH_BIN), *search, "--internal-plan-file", plan_file]
            if self._fd_search_time_limit is not None:
                limit = time.monotonic() + _seconds(self._fd_search_time_limit)
                deadline = limit if deadline is None else min(deadline, limit)
            log_path = os.path.join(tmp, "search.log")
            t0 = time.monotonic()
            rc, timed_out = server.search(cmd, sas, log_path, tmp, deadline)
            search_s = time.monotonic() - t0
            log = _read(log_path)
            found = _plan_path(plan_file)
            actions = _plan_actions(_read(found)) if found is not None else None
        if timed_out:
            status = UPStatus.TIMEOUT
            log += "\nsearch killed at the timeout"
        else:
            status = _search_status(rc, actions is not None)
            if status is UPStatus.INTERNAL_ERROR:
                log += f"\nsearch exit code: {rc}"
        log += f"\nSearch wall time: {search_s:.4f}s\nPlanner time: {search_s:.4f}s\n"
        return SasSearchResult(status, actions if status in _SOLVED else None, log, search_s)

    def _result(self, status, plan, logs, translate_s, search_s) -> PlanGenerationResult:
        planner = translate_s + search_s
        text = "\n".join(x for x in logs if x)
        text += f"\nTranslate wall time: {translate_s:.4f}s\nSearch wall time: {search_s:.4f}s"
        text += f"\nPlanner time: {planner:.4f}s\n"
        return PlanGenerationResult(
            status,
            plan,
            engine_name=self.name,
            log_messages=[LogMessage(LogLevel.INFO, text)],
            metrics={"engine_internal_time": str(planner)},
        )


@dataclass(frozen=True)
class SasSearchResult:
    """One search on a SAS+ task (:meth:`ResidentFastDownward.solve_sas`).

    Attributes:
        status: unified-planning's status, mapped from FD's exit code as for :meth:`solve`.
        actions: the plan as (operator name, argument names), or None.
        log: the search's output and its wall time.
        search_s: wall time of the search process [s].
    """

    status: UPStatus
    actions: tuple[tuple[str, tuple[str, ...]], ...] | None
    log: str
    search_s: float


_SOLVED = (UPStatus.SOLVED_SATISFICING, UPStatus.SOLVED_OPTIMALLY)


def _search_status(rc: int, plan_found: bool) -> UPStatus:
    """FD's search exit code as up-fast-downward maps it (satisficing, with a metric)."""
    if rc in (0, 1, 2, 3):
        return UPStatus.SOLVED_SATISFICING if plan_found else UPStatus.UNSOLVABLE_INCOMPLETELY
    if rc in (10, 11):
        return UPStatus.UNSOLVABLE_PROVEN
    if rc in (12, 13):
        return UPStatus.UNSOLVABLE_INCOMPLETELY
    if rc == 34:
        return UPStatus.UNSUPPORTED_PROBLEM
    if rc in (21, 23):
        return UPStatus.TIMEOUT
    if rc in (20, 22, 24):
        return UPStatus.MEMOUT
    return UPStatus.INTERNAL_ERROR


def _plan_actions(text: str) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """``(name arg ...)`` lines of a plan file as (name, args); comments skipped."""
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("(") and line.endswith(")"):
            name, *args = line[1:-1].split()
            out.append((name, tuple(args)))
    return tuple(out)


def _seconds(limit) -> float:
    """A driver-style time limit (``30``, ``30s``, ``5m``, ``1h``) in seconds."""
    text = str(limit).strip().lower()
    scale = {"s": 1.0, "m": 60.0, "h": 3600.0}.get(text[-1:], None)
    try:
        return float(text[:-1]) * scale if scale else float(text)
    except ValueError:
        raise ValueError(
            f"bad search time limit {limit!r}; allowed: seconds, or N[s|m|h]"
        ) from None


def _plan_path(plan_file: str) -> str | None:
    """The plan the search wrote: ``plan_file``, or the last ``plan_file.N`` of an iterated search."""
    if os.path.isfile(plan_file):
        return plan_file
    n = 1
    while os.path.isfile(f"{plan_file}.{n}"):
        n += 1
    return f"{plan_file}.{n - 1}" if n > 1 else None


def register(env=None) -> None:
    """Make ``OneshotPlanner(name="fast-downward-resident")`` available in ``env``'s factory."""
    env = env or up.environment.get_environment()
    if ENGINE_NAME not in env.factory.engines:
        env.factory.add_engine(ENGINE_NAME, __name__, "ResidentFastDownward")
