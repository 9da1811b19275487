"""Headline CLI: defaults, bad input fails before any episode, a run writes results and report."""

from __future__ import annotations

import json
import os
import subprocess
import sys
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
    ],
)
def test_bad_values_list_what_is_valid_and_run_nothing(tmp_path, flag, value, expected):
    out = tmp_path / "out"
    done = _run(flag, value, "--out", str(out), "--cell-fn", "runner_cells:record_cell")
    assert done.returncode == 2
    assert expected in done.stderr
    assert not out.exists()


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
