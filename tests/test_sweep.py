"""Resolution sweep: arms, cells, report numbers from records, the CLI over the runner."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.results import load_results
from experiments.sweep import ARMS, arm_rows, build_sweep_report, sweep_cells

TESTS_DIR = Path(__file__).resolve().parent
ROOT = TESTS_DIR.parent


def test_arms_are_the_thesis_floors_in_leaf_order():
    assert list(ARMS) == ["1mm", "1cm", "5cm", "auto", "10cm", "1.5x", "2x"]
    assert ARMS["1mm"] == (0.001, None) and ARMS["auto"] == (None, None)
    assert ARMS["2x"] == (None, 2.0)


def test_sweep_cells_cover_every_arm_with_distinct_keys():
    cells = sweep_cells(list(ARMS), ["holding"], [2, 3], [0, 1], 30.0)
    assert len(cells) == 7 * 2 * 2
    assert len({c.key() for c in cells}) == len(cells)
    one_cm = next(c for c in cells if c.arm == "1cm")
    assert (one_cm.leaf, one_cm.leaf_scale, one_cm.variant) == (0.01, None, "semantic")
    assert one_cm.key() == "holding|semantic|d2|s0|mujoco|leaf=0.01|arm=1cm"


def test_sweep_cli_runs_arms_and_reports_counts_per_leaf(tmp_path):
    out = tmp_path / "sweep"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(TESTS_DIR)]))
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.sweep",
            "--goals",
            "holding",
            "--seeds",
            "2",
            "--difficulties",
            "2",
            "--arms",
            "1cm,auto,2x",
            "--budget",
            "5",
            "--out",
            str(out),
            "--cell-fn",
            "runner_cells:leaf_record_cell",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    records = load_results(out).records
    assert len(records) == 6
    rows = {r["arm"]: r for r in arm_rows(records)}
    assert list(rows) == ["1cm", "auto", "2x"]
    assert rows["1cm"]["mean_free_space"] == 40.0 and rows["1cm"]["mean_total"] == 45.0
    assert rows["2x"]["mean_leaf_m"] == pytest.approx(0.16)
    assert rows["auto"]["success_rate"] == 0.5  # seeds 0 and 1: even seeds succeed
    text = (out / "report.md").read_text()
    assert "| holding | 1cm | 1.0 | 2 | 50.0 % (1/2) | 0.50 | 0 | 45.0 | 40.0 |" in text
    assert (out / "figures" / "fig5_10_boxel_count_vs_leaf.png").stat().st_size > 5000
    assert (out / "figures" / "sweep_success_time.png").exists()


@pytest.mark.parametrize(
    ("flag", "value", "expected"),
    [
        ("--arms", "3cm", "--arms: '3cm' is not allowed; valid values: 1mm, 1cm, 5cm, auto, 10cm, 1.5x, 2x"),
        # issue 13, case 2
        ("--difficulties", "99", "--difficulties: '99' is not allowed; valid difficulties: holding 1-6, find-and-tray-stack 1-5"),
        ("--seeds", "-3", "--seeds: '-3' is not allowed; seeds are integers >= 0"),
        ("--grace", "-100", "--grace: -100.0 is not allowed; a finite number of seconds >= 0"),
        ("--grace", "nan", "--grace: nan is not allowed"),
        ("--seeds", "0-999999999", "at most 100000 values"),
    ],
)  # fmt: skip
def test_bad_flags_say_what_is_valid_and_run_nothing(tmp_path, flag, value, expected):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.sweep",
            f"{flag}={value}",
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert done.returncode == 2
    assert expected in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_sweep_report_of_records_without_data_is_written(tmp_path):
    # issue 13, case 1 for the sweep: a bad line and no usable record still give a report
    (tmp_path / "results.jsonl").write_text('{"goal": "holding", oops\n')
    files = build_sweep_report(tmp_path)
    assert (files.records, files.skipped_lines) == (0, 1)
    assert "**No valid record to report**" in files.report.read_text()
    assert all(f.stat().st_size > 2000 for f in files.figures)


def test_scaled_auto_leaf_multiplies_the_visible_auto_leaf():
    pytest.importorskip("sim.scenes", reason="sim.scenes (scene generator) not in the tree yet")
    from boxels.partition import auto_leaf
    from experiments.sweep import scaled_auto_leaf
    from sim.scenes import generate_scene

    scene = generate_scene("holding", 2, 0)
    base = scaled_auto_leaf("holding", 2, 0, 1.0)
    assert scaled_auto_leaf("holding", 2, 0, 2.0) == pytest.approx(2 * base)
    assert base <= auto_leaf(scene) + 1e-12  # hidden objects do not count
