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
  come from Fast Downward's own alias table).

It is a unified-planning ``PDDLPlanner``: UP's ``PDDLWriter`` writes the
task, UP parses the plan back (names mapped through the writer), and the
result is a ``PlanGenerationResult`` with FD's status codes mapped as
up-fast-downward maps them. It registers with UP's factory as
``fast-downward-resident``; :class:`planning.task.fd.FastDownward` uses it by
default (``FDConfig(driver="resident")``).

Limits: single-plan searches (the plan is read from the plan file or, for
iterated searches, the last numbered one); no portfolios; POSIX only (fork).
"""

from __future__ import annotations

import atexit
import importlib.resources
import importlib.util
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import unified_planning as up
from unified_planning.engines import PlanGenerationResultStatus as UPStatus
from unified_planning.engines.results import LogLevel, LogMessage, PlanGenerationResult
from unified_planning.io import PDDLReader, PDDLWriter
from up_fast_downward import FastDownwardPDDLPlanner

__all__ = [
    "ResidentFastDownward",
    "TranslatorServer",
    "translator_server",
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
    """One resident translator process (see :mod:`planning.task._fd_translate_server`).

    Thread-safe: calls are serialised. A server that died (killed, crashed)
    is restarted on the next call.
    """

    def __init__(self) -> None:
        self._proc: subprocess.Popen | None = None
        self._buf = b""
        self._lock = threading.Lock()
        self.starts = 0

    def _start(self) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-s", str(_SERVER), str(_BIN_DIR)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # a Ctrl-C to the user's process group does not hit it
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
        with self._lock:
            if not self.alive():
                self._start()
            request = json.dumps({"args": args, "log": log_path, "cwd": cwd})
            try:
                self._proc.stdin.write(request.encode() + b"\n")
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
            if done is None and self.alive():  # overran: kill the child, collect its status
                # (its pid cannot be reused yet unless the server reaped it in
                # the microseconds since the deadline passed without a reply)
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

    def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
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


_SERVER_LOCK = threading.Lock()
_SERVER_INSTANCE: TranslatorServer | None = None
_SERVER_PID: int | None = None


def translator_server() -> TranslatorServer:
    """The process-wide translator server (a fresh one after a fork)."""
    global _SERVER_INSTANCE, _SERVER_PID
    with _SERVER_LOCK:
        if _SERVER_INSTANCE is None or _SERVER_PID != os.getpid():
            _SERVER_INSTANCE = TranslatorServer()
            _SERVER_PID = os.getpid()
        return _SERVER_INSTANCE


@atexit.register
def _close_server() -> None:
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
        with tempfile.TemporaryDirectory(prefix="fd-") as tmp:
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
            rc, timed_out = translator_server().translate(args, log_path, tmp, deadline)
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
            with open(sas, "rb") as sas_in:
                proc = subprocess.Popen(
                    cmd,
                    stdin=sas_in,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    cwd=tmp,
                    start_new_session=True,
                )
                try:
                    out, _ = proc.communicate(timeout=remaining)
                    timed_out = False
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    out, _ = proc.communicate()
                    timed_out = True
            t2 = time.monotonic()
            logs.append(out.decode("utf-8", errors="replace"))
            plan = None
            found = _plan_path(plan_file)
            if found is not None:
                plan = self._plan_from_file(problem, found, self._writer.get_item_named)
            if timed_out:
                logs.append("search killed at the timeout")
                return self._result(UPStatus.TIMEOUT, plan, logs, t1 - t0, t2 - t1)
            status = self._result_status(problem, plan, proc.returncode, None)
            if status is UPStatus.INTERNAL_ERROR:
                logs.append(f"search exit code: {proc.returncode}")
            return self._result(status, plan, logs, t1 - t0, t2 - t1)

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
