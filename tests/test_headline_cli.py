"""Headline CLI: defaults, bad input fails before any episode, a run writes results and report."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.cli_args import FlagError, parse_choices, parse_ints
from experiments.headline import headline_cells
from experiments.results import load_results

TESTS_DIR = Path(__file__).resolve().parent
ROOT = TESTS_DIR.parent


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(TESTS_DIR)]))
    return subprocess.run(
        [sys.executable, "-m", "experiments.headline", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )


def test_default_protocol_is_216_cells_over_every_goal_variant_difficulty():
    done = _run("--dry-run")
    assert done.returncode == 0, done.stderr
    keys = done.stdout.split()
    assert len(keys) == 216 and "216 cells" in done.stderr
    assert keys[0] == "holding|semantic|d2|s0|mujoco"
    assert "find-and-tray-stack|uniform|d4|s7|mujoco" in keys
    cells = headline_cells(["stack"], ["uniform"], [2], [0], 120.0)
    assert cells[0].budget == 120.0 and cells[0].backend == "mujoco"


def test_perception_flag_puts_the_perception_in_every_cell():
    done = _run("--dry-run", "--perception", "depth", "--variants", "semantic", "--seeds", "1")
    assert done.returncode == 0, done.stderr
    keys = done.stdout.split()
    assert len(keys) == 9 and keys[0] == "holding|semantic|d2|s0|mujoco|perception=depth"
    cells = headline_cells(["stack"], ["semantic"], [2], [0], 120.0, perception="depth")
    assert cells[0].perception == "depth"


def test_full_protocol_flags_give_810_cells():
    done = _run("--dry-run", "--seeds", "30", "--budget", "1800")
    assert done.returncode == 0 and len(done.stdout.split()) == 810


@pytest.mark.parametrize(
    ("flag", "value", "expected"),
    [
        (
            "--goals",
            "holding,fly",
            "--goals: 'fly' is not allowed; valid values: holding, stack, find-and-tray-stack",
        ),
        (
            "--variants",
            "octree",
            "--variants: 'octree' is not allowed; valid values: semantic, semantic+mbs0.05, uniform",
        ),
        ("--seeds", "a-b", "--seeds: 'a-b' is not allowed; expected integers"),
        # issue 13, case 2: out-of-range values no longer start cells that all fail
        (
            "--difficulties",
            "99",
            "--difficulties: '99' is not allowed; valid difficulties: holding 1-6, stack 2-5, "
            "find-and-tray-stack 1-5",
        ),
        ("--difficulties", "1", "valid difficulties: holding 1-6, stack 2-5"),
        ("--seeds", "-3", "--seeds: '-3' is not allowed; seeds are integers >= 0"),
        ("--grace", "-100", "--grace: -100.0 is not allowed; a finite number of seconds >= 0"),
        ("--grace", "nan", "--grace: nan is not allowed; a finite number of seconds >= 0"),
        ("--budget", "nan", "--budget: nan is not allowed; a finite number of seconds > 0"),
        # issue 13, case 6: a huge seed range fails at once instead of hanging
        (
            "--seeds",
            "0-999999999",
            "--seeds: '0-999999999' is not allowed; at most 100000 values (this gives 1000000000)",
        ),
        ("--seeds", "50000", "at most 100000 cells per run; these flags give 1350000"),
        # settings that clash only together are refused before any cell runs, not in each cell
        (
            "--cameras",
            "hand --perception depth",
            "--cameras: 'hand' is not allowed; the hand camera works with --perception oracle only",
        ),
    ],
)
def test_bad_values_list_what_is_valid_and_run_nothing(tmp_path, flag, value, expected):
    out = tmp_path / "out"
    started = time.monotonic()
    flags = f"{flag}={value}".split(" ")
    done = _run(*flags, "--out", str(out), "--cell-fn", "runner_cells:record_cell")
    assert done.returncode == 2
    assert expected in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1  # one line naming the valid range
    assert time.monotonic() - started < 30
    assert not out.exists()


def test_a_run_whose_every_cell_errors_still_writes_the_report(tmp_path):
    # issue 13, case 1: no record has init_facts > 0; the log-scaled figure used to crash
    out = tmp_path / "run"
    done = _run(
        "--goals", "holding,stack", "--variants", "semantic", "--difficulties", "2",
        "--seeds", "2", "--budget", "5", "--out", str(out),
        "--cell-fn", "runner_cells:raising_cell", "--no-progress",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert [r["exit_reason"] for r in load_results(out).records] == ["error"] * 4
    text = (out / "report.md").read_text()
    assert "| holding | semantic | 2 | 0.0 % (0/2) |" in text
    assert "4 episode(s) ended in `error`" in text
    assert (out / "figures" / "init_facts.png").stat().st_size > 2000


def test_unwritable_output_fails_before_any_episode(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    done = _run(
        "--out",
        str(blocker / "out"),
        "--goals",
        "holding",
        "--seeds",
        "1",
        "--cell-fn",
        "runner_cells:record_cell",
    )
    assert done.returncode == 2
    assert f"cannot write results at '{blocker / 'out'}'" in done.stderr
    assert "Not a directory" in done.stderr
    assert "headline:" in done.stderr and "wall time" not in done.stderr  # nothing ran


def test_a_run_writes_records_report_figures_and_resumes(tmp_path):
    out = tmp_path / "run"
    args = [
        "--goals",
        "holding,stack",
        "--variants",
        "semantic,uniform",
        "--difficulties",
        "2,3",
        "--seeds",
        "2",
        "--budget",
        "5",
        "--workers",
        "2",
        "--out",
        str(out),
        "--cell-fn",
        "runner_cells:record_cell",
    ]
    done = _run(*args)
    assert done.returncode == 0, done.stderr
    loaded = load_results(out)
    assert len(loaded.records) == 16 and loaded.corrupt == []
    assert (
        "| holding | semantic | 4 | 50.0 % (2/4) | 65.6 % | 0.76 | 0.50 | 134.30 | 0.004 |"
        in done.stdout
    )
    assert "headline:" in done.stderr  # progress bar and summary go to stderr
    figures = list((out / "figures").glob("*.png"))
    assert len(figures) >= 5
    summary = json.loads((out / "summary.json").read_text())
    assert summary["finished"] == 16 and summary["table_5_1"][0]["n"] == 4
    again = _run(*args)
    assert again.returncode == 2 and "--resume" in again.stderr
    resumed = _run(*args[:-4], "--seeds", "3", *args[-4:], "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert "8 cell(s) run, 16 skipped" in resumed.stderr
    assert len(load_results(out).records) == 24


def test_argument_parsers():
    assert parse_ints("--seeds", "3", count_means_range=True) == (0, 1, 2)
    assert parse_ints("--seeds", "10-12,4", count_means_range=True) == (10, 11, 12, 4)
    assert parse_ints("--difficulties", "2,3,4") == (2, 3, 4)
    assert parse_choices("--goals", "stack,stack,holding", ("holding", "stack")) == (
        "stack",
        "holding",
    )
    with pytest.raises(FlagError) as info:
        parse_choices("--goals", "", ("holding",))
    assert info.value.name == "--goals" and info.value.value == ""


def test_a_second_headline_into_a_busy_folder_is_refused(tmp_path):
    # issue 13, case 3: two runs into one folder used to write every cell twice
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(TESTS_DIR)]))
    args = ["--goals", "holding", "--variants", "semantic", "--difficulties", "2", "--seeds", "6",
            "--budget", "30", "--workers", "1", "--out", str(out), "--no-progress", "--no-report",
            "--cell-fn", "runner_cells:slow_seed_cell"]  # fmt: skip
    first = subprocess.Popen(
        [sys.executable, "-m", "experiments.headline", *args],
        stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (out / "results.jsonl").exists():
            time.sleep(0.05)
        second = _run(*args, "--resume")
        assert second.returncode == 2
        assert f"is in use by another run (pid {first.pid} on " in second.stderr
        assert "wall time" not in second.stderr  # it ran nothing
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=60)
    keys = [r["key"] for r in load_results(out).records]
    assert len(keys) == len(set(keys))  # no cell written twice
