"""Runner: real worker processes, hard kill, error records, resume, Ctrl-C, Ray."""

from __future__ import annotations

import datetime
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.cell_process import (
    CellFunctionError,
    RunnerError,
    resolve_cell_function,
    run_cell_isolated,
)
from experiments.episodes import package_version
from experiments.output import (
    LOCK_FILENAME,
    OutputInUseError,
    OutputLock,
    ResultsExistError,
    backup_path,
)
from experiments.ray_cluster import RAY_CONNECT_TIMEOUT_S, connect_ray
from experiments.results import Cell, load_results
from experiments.runner import run_cells

TESTS_DIR = Path(__file__).resolve().parent
ROOT = TESTS_DIR.parent


def _cells(n: int, budget: float = 5.0, goal: str = "holding") -> list[Cell]:
    return [Cell(goal, 2, seed, budget=budget) for seed in range(n)]


def test_each_cell_runs_in_its_own_process_and_is_recorded(tmp_path):
    summary = run_cells(
        _cells(4) + _cells(2, goal="stack"),
        tmp_path,
        cell_fn="runner_cells:record_cell",
        workers=2,
        progress=False,
    )
    assert (summary.total, summary.finished, summary.skipped) == (6, 6, 0)
    assert summary.exit_reasons == {"success": 3, "no_plan_found": 3}
    loaded = load_results(tmp_path)
    assert loaded.corrupt == []
    assert len(loaded.records) == 6
    pids = {r["pid"] for r in loaded.records}
    assert os.getpid() not in pids and len(pids) == 6
    record = next(r for r in loaded.records if r["goal"] == "stack" and r["seed"] == 1)
    assert record["key"] == "stack|semantic|d2|s1|mujoco"
    assert record["cell"]["budget"] == 5.0
    assert record["exit_reason"] == "no_plan_found" and record["planning_time_s"] == 1.5


def test_a_cell_past_budget_and_grace_is_killed_and_recorded_timed_out():
    record = run_cell_isolated(
        Cell("holding", 3, 1, budget=0.3).to_dict(), "runner_cells:sleepy_cell", grace_s=0.4
    )
    assert record["exit_reason"] == "timed_out"
    assert record["success"] is False
    assert "budget 0.3 s + grace 0.4 s" in record["message"]
    # killed: the cell would have slept 3 s before returning a record
    assert record["runner"]["worker_wall_time_s"] < 3.0
    assert (record["goal"], record["difficulty"], record["seed"]) == ("holding", 3, 1)


def test_a_killed_cell_leaves_no_temporary_files(tmp_path):
    # issue 13, case 5: multiprocessing's pymp-* and every other temp file of the cell
    where = tmp_path / "made.txt"
    # the budget leaves a loaded machine time to start the worker and make the files
    cell = Cell("holding", 2, 0, budget=3.0, arm=str(where))
    record = run_cell_isolated(cell.to_dict(), "runner_cells:temp_making_sleeper_cell", grace_s=1.0)
    assert record["exit_reason"] == "timed_out"
    made = where.read_text().splitlines()
    assert len(made) == 2 and any("pymp-" in m for m in made)
    assert all(Path(m).parent.name.startswith("boxel-cell-") for m in made), made
    assert not any(Path(m).exists() for m in made) and not Path(made[0]).parent.exists()


def test_the_hard_kill_reaches_processes_the_cell_started(tmp_path):
    pid_file = tmp_path / "grandchild.pid"
    cell = Cell("holding", 2, 0, budget=3.0, arm=str(pid_file))
    record = run_cell_isolated(cell.to_dict(), "runner_cells:spawning_sleeper_cell", grace_s=1.0)
    assert record["exit_reason"] == "timed_out"
    grandchild = int(pid_file.read_text())
    for _ in range(50):
        try:
            os.kill(grandchild, 0)
        except ProcessLookupError:
            break
        # a killed but not yet reaped orphan shows as a zombie
        status = Path(f"/proc/{grandchild}/status")
        if status.exists() and "zombie" in status.read_text():
            break
        time.sleep(0.1)
    else:
        os.kill(grandchild, signal.SIGKILL)
        pytest.fail(f"grandchild {grandchild} survived the hard kill")


def test_a_raising_cell_is_recorded_as_error_with_its_message():
    record = run_cell_isolated(Cell("stack", 2, 3).to_dict(), "runner_cells:raising_cell")
    assert record["exit_reason"] == "error"
    assert record["error"] == "ValueError: planner exploded on seed 3"
    assert "raising_cell" in record["traceback"]


def test_a_worker_that_dies_without_a_record_is_an_error_with_its_exit_code():
    record = run_cell_isolated(Cell("stack", 2, 0).to_dict(), "runner_cells:dying_cell")
    assert record["exit_reason"] == "error"
    assert record["message"] == "worker exited without a record (exit code 3)"


def test_resume_skips_cells_already_done(tmp_path):
    run_cells(_cells(3), tmp_path, cell_fn="runner_cells:record_cell", workers=2, progress=False)
    first = {r["key"]: r["pid"] for r in load_results(tmp_path).records}
    summary = run_cells(
        _cells(5),
        tmp_path,
        cell_fn="runner_cells:record_cell",
        workers=2,
        resume=True,
        progress=False,
    )
    assert (summary.skipped, summary.finished) == (3, 2)
    records = load_results(tmp_path).records
    assert len(records) == 5
    assert {r["key"]: r["pid"] for r in records[:3]} == first


def test_existing_results_need_resume_or_overwrite(tmp_path):
    run_cells(_cells(1), tmp_path, cell_fn="runner_cells:record_cell", progress=False)
    with pytest.raises(ResultsExistError, match="already holds 1 record"):
        run_cells(_cells(1), tmp_path, cell_fn="runner_cells:record_cell", progress=False)
    summary = run_cells(
        _cells(2), tmp_path, cell_fn="runner_cells:record_cell", overwrite=True, progress=False
    )
    assert summary.finished == 2
    backups = list(tmp_path.glob("results.jsonl.*.bak"))
    assert len(backups) == 1 and len(load_results(backups[0]).records) == 1


def test_bad_inputs_fail_before_any_cell_runs(tmp_path):
    with pytest.raises(CellFunctionError, match="no callable 'nope'"):
        run_cells(_cells(1), tmp_path, cell_fn="runner_cells:nope", progress=False)
    with pytest.raises(CellFunctionError, match="not of the form module:function"):
        resolve_cell_function("runner_cells.record_cell")
    with pytest.raises(RunnerError, match="duplicate cells"):
        run_cells(_cells(1) * 2, tmp_path, cell_fn="runner_cells:record_cell", progress=False)
    with pytest.raises(RunnerError, match="workers=0 is not allowed"):
        run_cells(
            _cells(1), tmp_path, cell_fn="runner_cells:record_cell", workers=0, progress=False
        )
    assert not (tmp_path / "results.jsonl").exists()


INTERRUPT_SCRIPT = """
import sys
sys.path[:0] = [{root!r}, {tests!r}]
from experiments.results import Cell
from experiments.runner import run_cells
if __name__ == "__main__":
    cells = [Cell("holding", 2, s, budget=30.0) for s in range(8)]
    s = run_cells(cells, {out!r}, cell_fn="runner_cells:slow_seed_cell", workers=2,
                  resume=True, progress=False)
    print("interrupted" if s.interrupted else "complete", s.finished, flush=True)
"""


def test_ctrl_c_loses_nothing_finished_and_resume_completes(tmp_path):
    script = tmp_path / "run.py"
    script.write_text(
        INTERRUPT_SCRIPT.format(root=str(ROOT), tests=str(TESTS_DIR), out=str(tmp_path))
    )
    proc = subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    results = tmp_path / "results.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
        results.exists() and results.read_text().count("\n") >= 2
    ):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert out.split()[0] == "interrupted", err
    finished = int(out.split()[1])
    loaded = load_results(tmp_path)
    assert loaded.corrupt == []
    assert 2 <= len(loaded.records) == finished < 8
    assert "rerun with --resume" in err
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert done.stdout.split() == ["complete", str(8 - finished)], done.stderr
    assert sorted(r["seed"] for r in load_results(tmp_path).records) == list(range(8))


@pytest.mark.slow
def test_ray_runs_the_same_cells_into_the_same_file_and_resumes(tmp_path):
    ray = pytest.importorskip("ray", reason="ray is the optional 'cluster' extra")
    run_cells(_cells(2), tmp_path, cell_fn="runner_cells:record_cell", progress=False)
    assert connect_ray("local", workers=2)  # one local instance for both runs below
    try:
        _ray_runs(tmp_path)
    finally:
        ray.shutdown()


def _ray_runs(tmp_path):
    summary = run_cells(
        _cells(3) + [Cell("stack", 2, 0, budget=30.0)],  # room for a worker on a loaded machine
        tmp_path,
        cell_fn="runner_cells:record_cell",
        workers=2,
        resume=True,
        ray_address="local",
        progress=False,
    )
    assert (summary.skipped, summary.finished) == (2, 2)
    loaded = load_results(tmp_path)
    assert loaded.corrupt == []
    assert sorted(r["key"] for r in loaded.records) == sorted(
        c.key() for c in _cells(3) + [Cell("stack", 2, 0)]
    )
    ray_records = loaded.records[2:]
    assert all(r["pid"] != os.getpid() for r in ray_records)
    killed = run_cells(
        [Cell("holding", 4, 0, budget=0.3)],
        tmp_path,
        cell_fn="runner_cells:sleepy_cell",
        grace_s=0.5,
        resume=True,
        ray_address="local",
        progress=False,
    )
    assert killed.exit_reasons == {"timed_out": 1}


CONTRACT_FIELDS = {
    "goal",
    "variant",
    "difficulty",
    "seed",
    "backend",
    "success",
    "exit_reason",
    "planning_time_s",
    "wall_time_s",
    "replans",
    "planner_calls",
    "counts",
    "init_facts",
    "plan",
    "version",
    "goal_spec",
    "final_state",
}


@pytest.mark.slow
def test_the_default_cell_function_runs_a_real_episode(tmp_path):
    pytest.importorskip("planning.agent.loop")
    cell = Cell("stack", 2, 0, "semantic", budget=60.0)
    summary = run_cells([cell], tmp_path, workers=1, progress=False)
    assert summary.finished == 1
    (record,) = load_results(tmp_path).records
    assert CONTRACT_FIELDS <= set(record)
    assert record["key"] == cell.key() and record["cell"]["budget"] == 60.0
    assert record["exit_reason"] in {
        "success",
        "timed_out",
        "no_plan_found",
        "search_exhausted",
        "false_success",
        "release_failed",
        "error",
    }
    assert record["wall_time_s"] <= record["runner"]["worker_wall_time_s"]


# ---------------------------------------------------------------------------
# Issue 13: resume, backups, one run per folder, SIGTERM, unreachable Ray.


def _rewrite(path: Path, change) -> None:
    records = load_results(path).records
    path.write_text("".join(json.dumps(change(r)) + "\n" for r in records))


def test_resume_runs_again_error_other_budget_and_other_version_records_and_says_so(
    tmp_path, capsys
):
    run_cells(_cells(4), tmp_path, cell_fn="runner_cells:record_cell", workers=2, progress=False)

    def spoil(record):
        if record["seed"] == 0:
            record.update(exit_reason="error", success=False)
        if record["seed"] == 1:
            record["cell"]["budget"] = 60.0
        if record["seed"] == 2:
            record["runner"]["version"] = "0.0.1"
        return record

    _rewrite(tmp_path / "results.jsonl", spoil)
    capsys.readouterr()
    summary = run_cells(
        _cells(4),
        tmp_path,
        cell_fn="runner_cells:record_cell",
        workers=2,
        resume=True,
        progress=False,
    )
    assert (summary.skipped, summary.finished) == (1, 3)
    assert summary.rerun == {
        "holding|semantic|d2|s0|mujoco": "ended in error",
        "holding|semantic|d2|s1|mujoco": "made with budget 60 s (now 5 s)",
        "holding|semantic|d2|s2|mujoco": f"made with version 0.0.1 (now {package_version()})",
    }
    err = capsys.readouterr().err
    assert "resume: running 3 recorded cell(s) again: " in err and "1 ended in error" in err
    latest = {r["seed"]: r for r in load_results(tmp_path).latest()}
    assert latest[0]["exit_reason"] == "success" and latest[1]["cell"]["budget"] == 5.0


def test_overwrites_in_the_same_second_keep_every_backup(tmp_path):
    for n in range(1, 4):
        run_cells(
            _cells(n), tmp_path, cell_fn="runner_cells:record_cell", overwrite=True, progress=False
        )
    backups = sorted(tmp_path.glob("results.jsonl.*.bak"))
    assert len(backups) == 2  # the first run had nothing to move aside
    assert sorted(len(load_results(b).records) for b in backups) == [1, 2]
    now = datetime.datetime(2026, 1, 2, 3, 4, 5, 678901)
    first = backup_path(tmp_path / "results.jsonl", now)
    assert first.name == "results.jsonl.20260102-030405.678901.bak"
    first.write_text("taken")
    assert backup_path(tmp_path / "results.jsonl", now).name == (
        "results.jsonl.20260102-030405.678901-1.bak"
    )


HOLD_LOCK = """
import sys, time
sys.path[:0] = [{root!r}]
from experiments.output import OutputLock
with OutputLock({out!r}):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_a_second_run_into_a_folder_in_use_is_refused_with_the_owners_pid(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK.format(root=str(ROOT), out=str(tmp_path))],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OutputInUseError, match=f"in use by another run \\(pid {holder.pid} "):
            run_cells(_cells(1), tmp_path, cell_fn="runner_cells:record_cell", progress=False)
        assert not (tmp_path / "results.jsonl").exists()
    finally:
        holder.kill()
        holder.wait()
    # the holder died without cleaning up: its lock is stale and is taken over
    assert (tmp_path / LOCK_FILENAME).exists()
    lock = OutputLock(tmp_path).acquire()
    try:
        assert f"took over the stale lock {tmp_path / LOCK_FILENAME} of pid {holder.pid}" in (
            lock.took_over
        )
        assert "no longer running" in lock.took_over
    finally:
        lock.release()
    assert not (tmp_path / LOCK_FILENAME).exists()


def test_a_stale_lock_is_taken_over_with_a_message(tmp_path, capsys):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / LOCK_FILENAME).write_text(f"pid={dead.pid} host=elsewhere started=yesterday\n")
    summary = run_cells(_cells(2), tmp_path, cell_fn="runner_cells:record_cell", progress=False)
    assert summary.finished == 2
    err = capsys.readouterr().err
    assert f"warning: took over the stale lock {tmp_path / LOCK_FILENAME} of pid {dead.pid}" in err
    assert not (tmp_path / LOCK_FILENAME).exists()  # released at the end


def test_sigterm_stops_like_ctrl_c_keeps_records_and_exits_143(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(TESTS_DIR)]))
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiments.headline", "--goals", "holding", "--variants",
         "semantic", "--difficulties", "2", "--seeds", "8", "--budget", "30", "--workers", "2",
         "--out", str(out), "--cell-fn", "runner_cells:slow_seed_cell", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    results = out / "results.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
        results.exists() and results.read_text().count("\n") >= 2
    ):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    finished = len(load_results(out).records)
    assert 2 <= finished < 8 and load_results(out).corrupt == []
    assert f"SIGTERM: stopped; {finished} record(s) of this run are in {results}" in err
    assert "rerun with --resume" in err
    assert not (out / LOCK_FILENAME).exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_by"] == "SIGTERM" and summary["finished"] == finished


@pytest.mark.parametrize("address", ["127.0.0.1:1", "ray://127.0.0.1:1"])
def test_an_unreachable_ray_address_fails_fast_before_the_output_is_touched(tmp_path, address):
    started = time.monotonic()
    with pytest.raises(RunnerError, match=f"--ray: cannot reach '{re.escape(address)}'"):
        run_cells(
            _cells(1),
            tmp_path / "out",
            cell_fn="runner_cells:record_cell",
            ray_address=address,
            progress=False,
        )
    assert time.monotonic() - started < RAY_CONNECT_TIMEOUT_S + 1
    assert not (tmp_path / "out").exists()


def test_grace_must_be_a_finite_number_of_seconds(tmp_path):
    for grace in (-100.0, float("nan"), float("inf")):
        with pytest.raises(RunnerError, match="grace_s=.* is not allowed"):
            run_cells(
                _cells(1), tmp_path, cell_fn="runner_cells:record_cell", grace_s=grace,
                progress=False,
            )  # fmt: skip
    assert not (tmp_path / "results.jsonl").exists()


def test_a_stop_during_a_record_write_waits_until_the_record_is_counted():
    from experiments.runner import _Stop, _StopSignals

    before = signal.getsignal(signal.SIGTERM)
    steps = []
    signals = _StopSignals()
    with pytest.raises(_Stop) as info:
        with signals:
            with signals.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)  # the handler runs here and must not raise yet
                steps.append("written and counted")
            steps.append("never reached")
    assert steps == ["written and counted"] and info.value.signal_name == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is before  # handlers restored
