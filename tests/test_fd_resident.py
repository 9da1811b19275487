"""Tests of planning.task.fd_resident: the resident-translator Fast Downward engine.

Real Fast Downward throughout (translator and search binary of
up-fast-downward); the stock engine is the reference the resident one must
agree with.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import fd_slow_tasks  # tests/ is on sys.path under pytest, as for runner_cells
import pytest
from unified_planning.engines import PlanGenerationResultStatus as UPStatus
from unified_planning.engines import SequentialPlanValidator
from unified_planning.environment import Environment, get_environment
from unified_planning.io import PDDLWriter

from planning.task.domain import BoxelDomain
from planning.task.fd import FastDownward, FDConfig, FDStatus
from planning.task.fd_resident import (
    ENGINE_NAME,
    ResidentFastDownward,
    TranslatorServer,
    _start_token,
    search_options_for_alias,
    sweep_stale_workdirs,
    translator_server,
    work_root,
)
from planning.task.problem import TaskFacts, to_up_problem


@pytest.fixture(scope="module")
def domain():
    env = Environment()
    env.credits_stream = None
    return BoxelDomain.build(env)


def _chain_problem(n: int, reachable: bool = True, dense: bool = False) -> TaskFacts:
    """Configurations q0..qn, motions qi -> qi+1 (all pairs if ``dense``); only qn reaches the cube.

    ``move`` cannot follow ``move`` (``just_moved``), so a plan exists only
    through a direct motion q0 -> qn: with ``dense`` it is ``move(q0, qn)``,
    ``pick``; without, for n > 1, there is none.
    """
    tf = TaskFacts()
    qs = [f"q{i}" for i in range(n + 1)]
    ts = [f"t{i}" for i in range(n)]
    tf.objects.update(Boxel=["b0", "b1"], Obj=["c"], Config=qs, Grasp=["g0"], Trajectory=ts)
    tf.init |= {
        ("is_object", "b0"),
        ("is_free_space", "b1"),
        ("obj_at_boxel", "c", "b0"),
        ("obj_at_boxel_KIF", "c", "b0"),
        ("obj_pose_known", "c"),
        ("clear", "c"),
        ("on_table", "c"),
        ("handempty",),
        ("at_config", "q0"),
        ("valid_grasp", "c", "g0"),
        ("config_for_boxel", qs[-1], "b0"),
    }
    if dense:
        ts = [f"t{i}_{j}" for i in range(n + 1) for j in range(n + 1) if i != j]
        tf.objects["Trajectory"] = ts
        tf.init |= {("motion", f"q{t[1:].split('_')[0]}", f"q{t.split('_')[1]}", t) for t in ts}
    else:
        tf.init |= {("motion", qs[i], qs[i + 1], ts[i]) for i in range(n)}
    if reachable:
        tf.init.add(("kin_solution", "c", "b0", "g0", qs[-1]))
    tf.goal = [("holding", "c")]
    return tf


def test_agrees_with_the_stock_engine_and_validates(domain):
    problem = to_up_problem(domain, _chain_problem(4, dense=True))
    with FastDownward(domain.env, FDConfig(driver="resident")) as res_fd:
        resident = res_fd.solve(problem)
    with FastDownward(domain.env, FDConfig(driver="subprocess")) as stock_fd:
        stock = stock_fd.solve(problem)
    assert resident.status is stock.status is FDStatus.SOLVED
    assert resident.actions == stock.actions
    assert resident.actions == (
        ("move", ("q0", "q4", "b0", "t0_4")),
        ("pick", ("c", "b0", "g0", "q4")),
    )
    # the UP plan itself is valid (UP 1.3's validator grounds in the global environment)
    env = get_environment()
    env.credits_stream = None
    global_problem = to_up_problem(BoxelDomain.build(env), _chain_problem(4, dense=True))
    up_res = ResidentFastDownward().solve(global_problem, timeout=30)
    assert up_res.status is UPStatus.SOLVED_SATISFICING
    with SequentialPlanValidator(environment=env) as validator:
        assert validator.validate(global_problem, up_res.plan).status.name == "VALID"
    log = up_res.log_messages[0].message
    assert "Translate wall time:" in log and "Planner time:" in log and "Solution found" in log


def test_unsolvable_and_search_errors_keep_fds_words(domain):
    engine = ResidentFastDownward()
    res = engine.solve(to_up_problem(domain, _chain_problem(2)), timeout=30)
    assert res.status in (UPStatus.UNSOLVABLE_PROVEN, UPStatus.UNSOLVABLE_INCOMPLETELY)
    bad = ResidentFastDownward(fast_downward_search_config="no_such_search()")
    res = bad.solve(to_up_problem(domain, _chain_problem(2, dense=True)), timeout=30)
    assert res.status is UPStatus.INTERNAL_ERROR
    assert "no_such_search" in res.log_messages[0].message


def test_bad_translator_option_is_an_error_with_the_translators_message(domain):
    engine = ResidentFastDownward(fast_downward_translate_options=["--no-such-option"])
    res = engine.solve(to_up_problem(domain, _chain_problem(2, dense=True)), timeout=30)
    assert res.status is UPStatus.INTERNAL_ERROR
    message = res.log_messages[0].message
    assert "--no-such-option" in message and "translate exit code" in message


def test_unknown_alias_names_the_allowed_ones():
    with pytest.raises(ValueError, match="lama-first"):
        search_options_for_alias("lama-fast")
    assert search_options_for_alias("lama-first")[0] == "--search"


def test_translation_timeout_kills_the_child_and_the_server_survives(domain):
    server = TranslatorServer()
    try:
        big = to_up_problem(domain, _chain_problem(60, dense=True))
        # translating 60 x 60 motions takes far longer than 1 ms
        with tempfile.TemporaryDirectory() as tmp:
            writer = PDDLWriter(big)
            writer.write_domain(os.path.join(tmp, "d.pddl"))
            writer.write_problem(os.path.join(tmp, "p.pddl"))
            args = [os.path.join(tmp, "d.pddl"), os.path.join(tmp, "p.pddl")]
            args += ["--sas-file", os.path.join(tmp, "o.sas")]
            rc, timed_out = server.translate(
                args, os.path.join(tmp, "log"), tmp, time.monotonic() + 0.001
            )
            assert timed_out and rc == -signal.SIGKILL
            rc, timed_out = server.translate(args, os.path.join(tmp, "log"), tmp, None)
            assert rc == 0 and not timed_out and os.path.getsize(os.path.join(tmp, "o.sas")) > 0
        assert server.starts == 1
    finally:
        server.close()


def test_a_killed_server_is_restarted(domain):
    problem = to_up_problem(domain, _chain_problem(3, dense=True))
    engine = ResidentFastDownward()
    assert engine.solve(problem, timeout=30).status is UPStatus.SOLVED_SATISFICING
    server = translator_server()
    before = server.starts
    os.kill(server._proc.pid, signal.SIGKILL)
    server._proc.wait()
    assert engine.solve(problem, timeout=30).status is UPStatus.SOLVED_SATISFICING
    assert server.starts == before + 1


def test_concurrent_calls_from_threads_are_serialised_correctly(domain):
    problems = {n: to_up_problem(domain, _chain_problem(n, dense=True)) for n in (2, 3, 4, 5)}
    results: dict[int, str] = {}

    def run(n):
        res = ResidentFastDownward().solve(problems[n], timeout=60)
        results[n] = str(res.plan.actions[0].actual_parameters[1])

    threads = [threading.Thread(target=run, args=(n,)) for n in problems]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == {n: f"q{n}" for n in problems}  # each thread got its own task's plan


def test_registered_with_unified_plannings_factory(domain):
    with FastDownward(domain.env):  # registers the engine in this environment
        pass
    problem = to_up_problem(domain, _chain_problem(2, dense=True))
    with domain.env.factory.OneshotPlanner(name=ENGINE_NAME) as planner:
        res = planner.solve(problem, timeout=30)
    assert res.status is UPStatus.SOLVED_SATISFICING and len(res.plan.actions) == 2


def test_replies_already_in_the_pipe_are_not_lost(tmp_path):
    # both replies of a quick request sit in the pipe before the client reads:
    # the second must come from the client's buffer, not a wait on the fd
    import json

    server = TranslatorServer()
    try:
        server.translate(["--help"], str(tmp_path / "warm.log"), str(tmp_path), None)  # starts it
        request = {"args": ["--no-such-option"], "log": str(tmp_path / "log"), "cwd": str(tmp_path)}
        server._proc.stdin.write(json.dumps(request).encode() + b"\n")
        server._proc.stdin.flush()
        time.sleep(3.0)  # the child has failed and both lines were written (slow when loaded)
        first = json.loads(server._readline(time.monotonic() + 5.0))
        t0 = time.monotonic()
        second = json.loads(server._readline(time.monotonic() + 5.0))
        assert time.monotonic() - t0 < 1.0
        assert second == {"pid": first["pid"], "returncode": 2}  # argparse's exit code
        assert "error:" in (tmp_path / "log").read_text()  # the translator said why
    finally:
        server.close()


# -- nothing outlives the caller ---------------------------------------------------------------

_REPO = Path(__file__).resolve().parents[1]
_TASKS = Path(__file__).with_name("fd_slow_tasks.py")
needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, ppid) of a live process, None if it is gone or a zombie."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_bytes()
    except OSError:
        return None
    state, ppid = raw[raw.rindex(b")") + 2 :].split()[:2]
    return None if state in (b"Z", b"X") else (state.decode(), int(ppid))


def _descendants(pid: int) -> list[int]:
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None:
            parents.setdefault(st[1], []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        kids = parents.get(todo.pop(), [])
        found += kids
        todo += kids
    return found


def _exe(pid: int) -> str:
    try:
        return os.path.basename(os.readlink(f"/proc/{pid}/exe"))
    except OSError:
        return ""


def _processes_using(directory: Path) -> list[int]:
    """Live processes whose working directory or command line mentions ``directory``."""
    hits = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or _stat(int(entry.name)) is None:
            continue
        try:
            cwd = os.readlink(entry / "cwd")
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if cwd.startswith(str(directory)) or str(directory) in cmdline:
            hits.append(int(entry.name))
    return hits


def _until(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def _start_caller(kind: str, tmp: Path) -> subprocess.Popen:
    """A Python process planning ``kind`` with TMPDIR=tmp, leading its own group (as a runner cell)."""
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONPATH": str(_REPO)}
    return subprocess.Popen(
        [sys.executable, str(_TASKS), kind],
        cwd=_REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def _busy_fd_processes(caller: subprocess.Popen, kind: str) -> list[int]:
    """Wait until Fast Downward is at work in ``kind``'s phase; return the caller's descendants."""

    def working() -> bool:
        kids = _descendants(caller.pid)
        if kind == "search":
            return any(_exe(pid) == "downward" for pid in kids)
        return len(kids) >= 2  # the server and its translate child

    assert _until(working, 60.0), f"Fast Downward never reached the {kind} phase"
    time.sleep(0.5)  # well inside the call (both tasks take far longer)
    return _descendants(caller.pid)


@needs_proc
@pytest.mark.parametrize("kind", ["translate", "search"])
@pytest.mark.parametrize("kill", ["group", "caller"])
def test_a_killed_caller_leaves_no_fast_downward_process_and_no_files(tmp_path, kind, kill):
    caller = _start_caller(kind, tmp_path)
    try:
        fd_pids = _busy_fd_processes(caller, kind)
        assert len(fd_pids) >= 2 and list(tmp_path.glob("fd-*"))
        if kill == "group":  # what the runner does to a cell past its budget
            os.killpg(caller.pid, signal.SIGKILL)
        else:  # only the caller: its helpers must notice and follow
            os.kill(caller.pid, signal.SIGKILL)
        caller.wait(timeout=10)
        assert _until(lambda: all(_stat(pid) is None for pid in fd_pids), 5.0), [
            (pid, _stat(pid), _exe(pid)) for pid in fd_pids if _stat(pid) is not None
        ]
        assert _processes_using(tmp_path) == []
        if kill == "caller":  # the server removed the caller's files before it exited
            assert _until(lambda: not list(tmp_path.iterdir()), 5.0), list(tmp_path.iterdir())
        else:  # nobody of the group was left to clean: the next process that plans sweeps
            assert (
                [p.name for p in tmp_path.iterdir()]
                == [p.name for p in tmp_path.glob("fd-*")]
                != []
            )
            nxt = _start_caller("quick", tmp_path)
            out, _ = nxt.communicate(timeout=120)
            assert nxt.returncode == 0 and b"SOLVED_SATISFICING" in out
            assert list(tmp_path.iterdir()) == []
    finally:
        if caller.poll() is None:
            os.killpg(caller.pid, signal.SIGKILL)
            caller.wait()
        caller.stdout.close()


@needs_proc
def test_ctrl_c_to_the_group_ends_every_fast_downward_process(tmp_path):
    caller = _start_caller("translate", tmp_path)
    try:
        fd_pids = _busy_fd_processes(caller, "translate")
        os.killpg(caller.pid, signal.SIGINT)  # a terminal's Ctrl-C
        caller.wait(timeout=20)
        assert _until(lambda: all(_stat(pid) is None for pid in fd_pids), 5.0)
        assert list(tmp_path.iterdir()) == []  # the interpreter's exit removed its files
    finally:
        if caller.poll() is None:
            os.killpg(caller.pid, signal.SIGKILL)
            caller.wait()
        caller.stdout.close()


@needs_proc
def test_search_timeout_kills_only_that_calls_search(tmp_path):
    server = translator_server()
    engine = ResidentFastDownward(fast_downward_search_config=fd_slow_tasks.BLIND_SEARCH)
    engine.solve(fd_slow_tasks.toggles(2), timeout=30)  # the server runs
    pid, starts = server.pid, server.starts
    t0 = time.monotonic()
    res = engine.solve(fd_slow_tasks.toggles(30), timeout=1.5)
    assert res.status is UPStatus.TIMEOUT and time.monotonic() - t0 < 5.0
    assert "search killed at the timeout" in res.log_messages[0].message
    assert server.pid == pid and server.starts == starts  # the server lives on
    assert _descendants(pid) == []  # and its search child is gone
    res = engine.solve(fd_slow_tasks.toggles(4), timeout=30)
    assert res.status is UPStatus.SOLVED_SATISFICING and server.starts == starts


@needs_proc
def test_killing_the_server_alone_kills_its_search(domain):
    """The search is the server's child with PDEATHSIG: it must not run on as an orphan."""
    from planning.task.fd_resident import TranslatorError

    server = translator_server()
    engine = ResidentFastDownward(fast_downward_search_config=fd_slow_tasks.BLIND_SEARCH)
    engine.solve(fd_slow_tasks.toggles(2), timeout=30)
    outcome: list = []

    def run():
        try:
            outcome.append(engine.solve(fd_slow_tasks.toggles(30), timeout=120))
        except TranslatorError as exc:
            outcome.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    pid = server.pid
    assert _until(lambda: any(_exe(k) == "downward" for k in _descendants(pid)), 30.0)
    search = [k for k in _descendants(pid) if _exe(k) == "downward"]
    os.kill(pid, signal.SIGKILL)
    thread.join(timeout=30)
    assert isinstance(outcome[0], TranslatorError)  # FastDownward.solve turns it into ERROR
    assert _until(lambda: all(_stat(k) is None for k in search), 5.0)
    res = engine.solve(fd_slow_tasks.toggles(3), timeout=30)  # a fresh server takes over
    assert res.status is UPStatus.SOLVED_SATISFICING


def test_a_server_started_from_a_finished_thread_lives_on(domain):
    # (a parent-death signal on the server would fire when that thread ends)
    server = TranslatorServer()
    try:
        problem = to_up_problem(domain, _chain_problem(2, dense=True))
        with tempfile.TemporaryDirectory() as tmp:
            writer = PDDLWriter(problem)
            writer.write_domain(os.path.join(tmp, "d.pddl"))
            writer.write_problem(os.path.join(tmp, "p.pddl"))
            args = [os.path.join(tmp, "d.pddl"), os.path.join(tmp, "p.pddl")]
            args += ["--sas-file", os.path.join(tmp, "o.sas")]
            thread = threading.Thread(
                target=server.translate, args=(args, os.path.join(tmp, "log"), tmp, None)
            )
            thread.start()
            thread.join()
            time.sleep(0.5)
            assert server.alive() and server.starts == 1
            assert server.translate(args, os.path.join(tmp, "log"), tmp, None) == (0, False)
            assert server.starts == 1
    finally:
        server.close()


def test_sweep_removes_work_dirs_of_dead_owners_only(tmp_path):
    live = tmp_path / f"fd-{os.getpid()}-{_start_token(os.getpid())}-live"
    recycled = tmp_path / f"fd-{os.getpid()}-1-old"  # our pid, another process's start time
    dead_proc = subprocess.Popen([sys.executable, "-c", "pass"])
    dead_proc.wait()
    dead = tmp_path / f"fd-{dead_proc.pid}-{_start_token(os.getpid())}-dead"
    other = tmp_path / "fd-notours"
    for d in (live, recycled, dead, other):
        (d / "call-x").mkdir(parents=True)
    removed = sweep_stale_workdirs(str(tmp_path))
    assert sorted(removed) == sorted([str(recycled), str(dead)])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name])


@needs_proc
def test_a_zombie_owner_counts_as_dead(tmp_path):
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        assert _until(lambda: _stat(child.pid) is None, 10.0)  # exited, not reaped: a zombie
        raw = Path(f"/proc/{child.pid}/stat").read_bytes()
        token = raw[raw.rindex(b")") + 2 :].split()[19].decode()
        stale = tmp_path / f"fd-{child.pid}-{token}-zombie"
        stale.mkdir()
        assert sweep_stale_workdirs(str(tmp_path)) == [str(stale)]
    finally:
        child.wait()


@needs_proc
def test_a_multiprocessing_child_cleans_up_when_it_ends(tmp_path):
    # the runner's cells are forkserver children: they end in os._exit, past atexit
    import multiprocessing

    ctx = multiprocessing.get_context("forkserver")
    with ctx.Pool(1) as pool:
        assert pool.apply(fd_slow_tasks.solve_quick_in, (str(tmp_path),)) == "SOLVED_SATISFICING"
        worker = pool._pool[0].pid
        server = [p for p in _descendants(worker)]
        assert server and list(tmp_path.glob("fd-*"))  # the worker keeps its server between tasks
    # Pool.__exit__ terminates the worker (SIGTERM): its server follows, its files go
    assert _until(lambda: all(_stat(p) is None for p in server), 5.0)
    assert _until(lambda: not list(tmp_path.iterdir()), 5.0), list(tmp_path.iterdir())


@needs_proc
@pytest.mark.parametrize("goal", ["holding", "stack"])
def test_runner_cells_leave_no_fast_downward_behind(tmp_path, goal):
    """The real runner: a finished cell, and one killed (its group) at budget + grace mid-search."""
    from experiments.runner import run_cell_isolated

    # the killed cell's budget leaves time for imports (~1.5 s) and the server's start, so
    # the kill lands mid-search, with the search's work dir made, on a loaded machine too;
    # the finished cell's leaves that time and its quick search (it ends long before)
    budget = 30.0 if goal == "holding" else 8.0
    cell = {"goal": goal, "difficulty": 1, "seed": 0, "budget": budget, "arm": str(tmp_path)}
    record = run_cell_isolated(cell, "fd_slow_tasks:fd_cell", grace_s=0.5)
    if goal == "holding":
        assert record["success"] is True
        assert list(tmp_path.iterdir()) == []  # the cell cleaned up as it ended
    else:
        assert record["exit_reason"] == "timed_out"
        assert sweep_stale_workdirs(str(tmp_path)) != []  # swept at the next start
        assert list(tmp_path.iterdir()) == []
    # the server's command line names its work dir; the search runs inside it
    assert _until(lambda: _processes_using(tmp_path) == [], 5.0)


def test_calls_use_the_process_work_dir_and_clean_up(domain):
    root = Path(work_root())
    assert root.name.startswith(f"fd-{os.getpid()}-") and root.is_dir()
    res = ResidentFastDownward().solve(to_up_problem(domain, _chain_problem(2, dense=True)))
    assert res.status is UPStatus.SOLVED_SATISFICING
    assert list(root.iterdir()) == []  # each call's directory is removed after it
    assert translator_server().workdir == str(root)
