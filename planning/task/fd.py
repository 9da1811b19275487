"""Fast Downward through unified-planning and up-fast-downward.

One :class:`FastDownward` engine per planner: configurable search (default
``lama-first``; or a search string such as weighted A* with FF), an enforced
wall-clock timeout per call, the call's total time and the planner's own time
(from Fast Downward's log), the count of initial facts, and every outcome as a
typed :class:`FDResult` carrying the planner's message on failure.

By default the calls go through :class:`planning.task.fd_resident.ResidentFastDownward`
(same binaries and options; the translator stays resident instead of two
Python interpreters starting per call); ``FDConfig(driver="subprocess")``
uses up-fast-downward's stock engine, one ``fast-downward.py`` process per call.

Optionally each call is exported as plain PDDL (domain, problem, plan) with
UP's ``PDDLWriter`` into a directory (:class:`PddlExporter`), so a user can
inspect and re-run it with any PDDL planner.
"""

from __future__ import annotations

import enum
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

from unified_planning.engines import PlanGenerationResultStatus as UPStatus
from unified_planning.io import PDDLWriter

from planning.errors import PlanningError
from planning.task.domain import ACTION_COSTS
from planning.task.fd_resident import ResidentFastDownward, register
from planning.task.problem import to_up_problem
from planning.task.sas import boxel_sas_task

__all__ = [
    "FDError",
    "FDStatus",
    "FDConfig",
    "FDResult",
    "FastDownward",
    "PddlExporter",
    "SEARCH_PRESETS",
    "DRIVERS",
    "TRANSLATORS",
]

# Named searches; anything else is passed to FD as a --search string (no spaces: UP splits on them).
SEARCH_PRESETS = {
    "lama-first": None,  # FD alias
    "wastar-ff": "eager_wastar([ff()],w=5)",
    "lazy-greedy-ff": "lazy_greedy([ff()],preferred=[ff()])",
}


# How FD is run: "resident" (translator server + direct search binary) or
# "subprocess" (up-fast-downward's stock engine: the fast-downward.py driver)
DRIVERS = ("resident", "subprocess")

# Who grounds a task given as facts (FastDownward.solve_facts) for the resident
# driver: "boxel" (planning.task.sas: our facts straight into SAS+, FD's search
# binary only) or "fast-downward" (a UP problem, PDDL, FD's own translator)
TRANSLATORS = ("boxel", "fast-downward")


class FDError(PlanningError, ValueError):
    """Bad Fast Downward configuration.

    Attributes:
        value: the offending value.
    """


class FDStatus(enum.Enum):
    """Outcome of one Fast Downward call."""

    SOLVED = "solved"
    UNSOLVABLE = "unsolvable"  # proven or search space exhausted
    TIMEOUT = "timeout"
    MEMOUT = "memout"
    UNSUPPORTED = "unsupported"
    ERROR = "error"

    @property
    def is_positive(self) -> bool:
        return self is FDStatus.SOLVED


_STATUS = {
    UPStatus.SOLVED_SATISFICING: FDStatus.SOLVED,
    UPStatus.SOLVED_OPTIMALLY: FDStatus.SOLVED,
    UPStatus.UNSOLVABLE_PROVEN: FDStatus.UNSOLVABLE,
    UPStatus.UNSOLVABLE_INCOMPLETELY: FDStatus.UNSOLVABLE,
    UPStatus.TIMEOUT: FDStatus.TIMEOUT,
    UPStatus.MEMOUT: FDStatus.MEMOUT,
    UPStatus.UNSUPPORTED_PROBLEM: FDStatus.UNSUPPORTED,
    UPStatus.INTERNAL_ERROR: FDStatus.ERROR,
}


@dataclass(frozen=True)
class FDConfig:
    """Fast Downward settings.

    Attributes:
        search: a preset name (``lama-first``, ``wastar-ff``, ``lazy-greedy-ff``)
            or a raw FD ``--search`` string.
        timeout_s: wall-clock limit per call [s] (the process is killed).
        export_dir: directory for plain-PDDL exports, or None.
        driver: ``"resident"`` (default: resident translator, search binary
            run directly; every FD process dies with the caller) or
            ``"subprocess"`` (up-fast-downward's stock engine, one driver
            process per call; unified-planning starts it in its own session,
            so a kill of the caller's process group does not reach it and a
            hard-killed caller leaves its ``/tmp/tmp*`` directory: a reference
            for comparisons, not for runs that may be killed).
        translator: how :meth:`FastDownward.solve_facts` grounds a task with
            the resident driver: ``"boxel"`` (default: :mod:`planning.task.sas`
            writes the ground task, only FD's search runs) or
            ``"fast-downward"`` (a unified-planning problem through FD's own
            translator). The subprocess driver always uses FD's translator.
    """

    search: str = "lama-first"
    timeout_s: float = 30.0
    export_dir: str | None = None
    driver: str = "resident"
    translator: str = "boxel"

    def __post_init__(self) -> None:
        if not self.search or not isinstance(self.search, str):
            raise FDError(
                f"search must be a preset {sorted(SEARCH_PRESETS)} or an FD search string",
                self.search,
            )
        if self.driver not in DRIVERS:
            raise FDError(
                f"unknown Fast Downward driver {self.driver!r}; allowed: {', '.join(DRIVERS)}",
                self.driver,
            )
        if self.translator not in TRANSLATORS:
            raise FDError(
                f"unknown translator {self.translator!r}; allowed: {', '.join(TRANSLATORS)}",
                self.translator,
            )
        if not self.timeout_s > 0:
            raise FDError(f"timeout_s must be > 0, got {self.timeout_s!r}", self.timeout_s)


@dataclass(frozen=True)
class FDResult:
    """One Fast Downward call.

    Attributes:
        status: outcome.
        actions: the plan as (action name, argument names), empty unless solved.
        cost: plan cost (stack 2, others 1), or None.
        total_time_s: wall time of the call incl. writing the PDDL [s].
        planner_time_s: Fast Downward's time [s] (translate + search): the
            driver's "Planner time" line, or with the resident driver the
            wall time of the translation and the search processes; None if
            it did not report.
        init_facts: number of true facts in the initial state.
        message: the planner's output tail on failure ('' on success).
    """

    status: FDStatus
    actions: tuple[tuple[str, tuple[str, ...]], ...]
    cost: int | None
    total_time_s: float
    planner_time_s: float | None
    init_facts: int
    message: str = ""


_PLANNER_TIME = re.compile(r"Planner time:\s*([0-9.]+)s")


class PddlExporter:
    """Writes domain, problems and plans as plain PDDL into one directory."""

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._count = 0

    def write(self, problem, actions=None) -> int:
        """Write ``domain.pddl`` and ``problem_NNN.pddl`` (and ``plan_NNN.pddl``); return NNN."""
        index = self._count
        self._count += 1
        writer = PDDLWriter(problem)
        writer.write_domain(str(self.directory / "domain.pddl"))
        writer.write_problem(str(self.directory / f"problem_{index:03d}.pddl"))
        if actions is not None:
            self.write_plan(index, actions)
        return index

    def write_plan(self, index: int, actions) -> Path:
        path = self.directory / f"plan_{index:03d}.pddl"
        lines = [f"({name} {' '.join(args)})" for name, args in actions]
        path.write_text("\n".join(lines) + ("\n" if lines else ""))
        return path


class FastDownward:
    """A Fast Downward engine with a fixed configuration."""

    def __init__(self, env, config: FDConfig = FDConfig()):
        self.env = env
        self.config = config
        preset = SEARCH_PRESETS.get(config.search, config.search)
        if config.search in SEARCH_PRESETS and preset is None:
            params = {"fast_downward_alias": config.search}
        else:
            params = {"fast_downward_search_config": preset.replace(" ", "")}  # UP splits on spaces
        if config.driver == "resident":
            register(env)  # also reachable as OneshotPlanner(name="fast-downward-resident")
            self._engine = ResidentFastDownward(**params)
        else:
            self._engine = env.factory.OneshotPlanner(name="fast-downward", params=params)
            _private_sas_file(self._engine)
        self.exporter = PddlExporter(config.export_dir) if config.export_dir else None
        self.calls = 0

    def close(self) -> None:
        self._engine.destroy()

    def __enter__(self) -> FastDownward:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def solve_facts(self, domain, tf, timeout_s: float | None = None) -> FDResult:
        """Plan for the facts ``tf`` over ``domain`` (a :class:`planning.task.domain.BoxelDomain`).

        With the resident driver and the ``boxel`` translator the task goes
        straight from the facts to SAS+ (no unified-planning problem, no
        PDDL, no translator process); otherwise through :func:`to_up_problem`
        and :meth:`solve`. Never raises for planner outcomes.
        """
        if self.config.driver != "resident" or self.config.translator != "boxel":
            return self.solve(to_up_problem(domain, tf), timeout_s)
        timeout = self.config.timeout_s if timeout_s is None else max(1e-3, float(timeout_s))
        init_facts = len(tf.init)
        self.calls += 1
        start = time.perf_counter()
        try:
            task = boxel_sas_task(tf, domain.protect_unknown_views, domain.fixed_camera)
            res = self._engine.solve_sas(task.text, timeout=timeout)
        except Exception as e:  # bad names, an unknown alias, a server that will not start
            return FDResult(
                FDStatus.ERROR, (), None, time.perf_counter() - start, None, init_facts, repr(e)
            )
        total = time.perf_counter() - start
        status = _STATUS.get(res.status, FDStatus.ERROR)
        actions = res.actions if status is FDStatus.SOLVED and res.actions is not None else ()
        cost = sum(ACTION_COSTS[name] for name, _ in actions) if status is FDStatus.SOLVED else None
        message = "" if status is FDStatus.SOLVED else _tail(res.log)
        if self.exporter is not None:
            self.exporter.write(
                to_up_problem(domain, tf), actions if status is FDStatus.SOLVED else None
            )
        return FDResult(status, actions, cost, total, res.search_s, init_facts, message)

    def solve(self, problem, timeout_s: float | None = None) -> FDResult:
        """Plan for ``problem`` within ``timeout_s`` [s] (default: the config's).

        Never raises for planner outcomes: failures come back as a status.
        """
        timeout = self.config.timeout_s if timeout_s is None else max(1e-3, float(timeout_s))
        init_facts = len(problem.explicit_initial_values)
        self.calls += 1
        start = time.perf_counter()
        try:
            res = self._engine.solve(problem, timeout=timeout)
        except Exception as e:  # UP raises for unsupported kinds and writer errors
            return FDResult(
                FDStatus.ERROR, (), None, time.perf_counter() - start, None, init_facts, repr(e)
            )
        total = time.perf_counter() - start
        log = "\n".join(m.message for m in res.log_messages or ())
        match = _PLANNER_TIME.search(log)
        planner_time = float(match.group(1)) if match else None
        status = _STATUS.get(res.status, FDStatus.ERROR)
        actions: tuple = ()
        cost = None
        if status is FDStatus.SOLVED and res.plan is not None:
            actions = tuple(
                (ai.action.name, tuple(str(p.object()) for p in ai.actual_parameters))
                for ai in res.plan.actions
            )
            cost = sum(ACTION_COSTS[name] for name, _ in actions)
        message = "" if status is FDStatus.SOLVED else _tail(log)
        if self.exporter is not None:
            self.exporter.write(problem, actions if status is FDStatus.SOLVED else None)
        return FDResult(status, actions, cost, total, planner_time, init_facts, message)


def _private_sas_file(engine) -> None:
    """Write FD's translator output beside the call's plan file (a private temp dir).

    By default FD writes ``output.sas`` into the working directory, so two
    planner processes started in the same directory overwrite each other's task
    ("Error reading task ... Unexpected end of task").
    """
    base = engine._base_cmd

    def base_cmd(plan_filename: str):
        sas = os.path.join(os.path.dirname(plan_filename), "output.sas")
        return [*base(plan_filename), "--sas-file", sas]

    engine._base_cmd = base_cmd


def _tail(log: str, lines: int = 12) -> str:
    return "\n".join(log.strip().splitlines()[-lines:])
