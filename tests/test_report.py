"""Report: numbers recomputed from hand-written records, figures written, corrupt lines listed."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from experiments.aggregate import (
    THESIS_TABLE_5_1,
    cumulative_solve_rate,
    mean_counts,
    replan_reason_means,
    success_by_difficulty,
    table_5_1,
)
from experiments.report import build_report, render_table_5_1
from experiments.results import load_results


def _rec(
    goal, variant, difficulty, seed, success, planning, wall, reason=None, counts=None, facts=None
):
    return {
        "goal": goal,
        "variant": variant,
        "difficulty": difficulty,
        "seed": seed,
        "backend": "mujoco",
        "success": success,
        "exit_reason": reason or ("success" if success else "timed_out"),
        "planning_time_s": planning,
        "wall_time_s": wall,
        "replans": 0,
        "planner_calls": 1,
        "counts": counts or {"object": 3, "shadow": 2, "free_space": 20},
        "init_facts": facts if facts is not None else 300,
        "plan": [],
        "version": "hand",
        "budget_s": 120.0,
    }


RECORDS = [
    _rec("holding", "semantic", 2, 0, True, 2.0, 5.0),
    _rec("holding", "semantic", 2, 1, True, 4.0, 9.0),
    _rec("holding", "semantic", 3, 0, False, 50.0, 120.5),
    _rec("holding", "semantic", 3, 1, True, 6.0, 12.0),
    _rec(
        "holding",
        "uniform",
        2,
        0,
        True,
        30.0,
        40.0,
        counts={"object": 3, "shadow": 2, "free_space": 300},
        facts=12000,
    ),
    _rec("holding", "uniform", 2, 1, False, None, 121.0, "error"),
    _rec("stack", "semantic", 2, 0, False, 1.0, 3.0, "no_plan_found"),
]


def _write(path, records, extra_lines=()):
    lines = [json.dumps(r) for r in records] + list(extra_lines)
    path.write_text("\n".join(lines) + "\n")


def test_table_5_1_numbers_are_exact():
    rows = {(r.goal, r.variant): r for r in table_5_1(RECORDS)}
    assert list(rows) == [("holding", "semantic"), ("holding", "uniform"), ("stack", "semantic")]
    sem = rows[("holding", "semantic")]
    assert (sem.n, sem.successes, sem.success_rate) == (4, 3, 0.75)
    assert sem.mean_planning_time_s == pytest.approx(4.0)  # (2 + 4 + 6) / 3, failure excluded
    assert sem.thesis_success_rate == 0.656 and sem.thesis_planning_time_s == 134.30
    assert sem.success_ratio == pytest.approx(0.75 / 0.656)
    assert sem.time_ratio == pytest.approx(4.0 / 134.30)
    uni = rows[("holding", "uniform")]
    assert (uni.n, uni.success_rate, uni.mean_planning_time_s) == (2, 0.5, 30.0)
    stack = rows[("stack", "semantic")]
    assert (
        stack.success_rate == 0.0
        and stack.mean_planning_time_s is None
        and stack.time_ratio is None
    )


def test_table_5_1_has_one_row_per_perception_and_a_perception_column_only_then():
    depth = [
        {
            **_rec("holding", "semantic", 2, 0, False, 1.0, 3.0, "no_plan_found"),
            "perception": "depth",
        },
        {**_rec("holding", "semantic", 2, 1, True, 3.0, 6.0), "perception": "depth"},
    ]
    rows = table_5_1(RECORDS + depth)
    assert [(r.goal, r.variant, r.perception, r.n, r.successes) for r in rows[:2]] == [
        ("holding", "semantic", "oracle", 4, 3),
        ("holding", "semantic", "depth", 2, 1),
    ]
    text = render_table_5_1(rows)
    assert "| holding | semantic | depth | 2 | 50.0 % (1/2) | 65.6 % |" in text
    assert "| perception |" not in render_table_5_1(table_5_1(RECORDS))


def test_per_difficulty_counts_and_solve_rate_and_compactness():
    by_d = success_by_difficulty(RECORDS, "holding")
    assert by_d["semantic"] == {2: (2, 2), 3: (1, 2)}
    assert by_d["uniform"] == {2: (1, 2)}
    semantic = [r for r in RECORDS if r["goal"] == "holding" and r["variant"] == "semantic"]
    assert cumulative_solve_rate(semantic, [4.9, 5.0, 10.0, 200.0]) == [0.0, 0.25, 0.5, 0.75]
    assert mean_counts([r for r in RECORDS if r["variant"] == "uniform"]) == {
        "object": 3.0,
        "shadow": 2.0,
        "free_space": 160.0,  # (300 + 20) / 2
    }


def test_report_cli_rebuilds_markdown_and_figures_from_the_records(tmp_path):
    # a re-run of one cell: the later record is the one reported
    stale = _rec("stack", "semantic", 2, 0, True, 99.0, 99.0)
    _write(tmp_path / "results.jsonl", [stale, *RECORDS], extra_lines=['{"goal": "holding", oops'])
    done = subprocess.run(
        [sys.executable, "-m", "experiments.report", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "line 9: invalid JSON" in done.stderr
    text = (tmp_path / "report.md").read_text()
    assert (
        "| holding | semantic | 4 | 75.0 % (3/4) | 65.6 % | 1.14 | 4.00 | 134.30 | 0.030 |" in text
    )
    assert (
        "| holding | uniform | 2 | 50.0 % (1/2) | 47.8 % | 1.05 | 30.00 | 438.53 | 0.068 |" in text
    )
    assert "| stack | semantic | 1 | 0.0 % (0/1) | 64.4 % | 0.00 | - | 17.16 | - |" in text
    assert "1 corrupt line(s)" in text and "line 9: invalid JSON" in text
    assert "| holding | semantic | 3 | 2 | 50.0 % | 6.00 | 66.25 |" in text
    figures = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert len(figures) >= 5
    assert "fig5_4_anytime_solve_rate.png" in figures
    assert "fig5_12_exit_reasons.png" in figures
    assert all((tmp_path / "figures" / f).stat().st_size > 5000 for f in figures)
    for name in figures:
        assert f"(figures/{name})" in text


def test_a_file_without_valid_records_still_gets_a_report_saying_so(tmp_path):
    (tmp_path / "results.jsonl").write_text("garbage\n")
    files = build_report(tmp_path)
    assert (files.records, files.skipped_lines) == (0, 1)
    text = files.report.read_text()
    assert "**No valid record to report**" in text
    assert "1 corrupt line(s)" in text and "line 1: invalid JSON" in text
    assert all(f.exists() for f in files.figures) and len(files.figures) == 6


def test_thesis_table_has_every_goal_and_variant():
    goals = {g for g, _ in THESIS_TABLE_5_1}
    variants = {v for _, v in THESIS_TABLE_5_1}
    assert goals == {"holding", "stack", "find-and-tray-stack"}
    assert variants == {"semantic", "semantic+mbs0.05", "uniform"}


def test_figures_show_the_records(tmp_path):
    _write(tmp_path / "results.jsonl", RECORDS)
    files = build_report(tmp_path)
    report, figures = files.report, files.figures
    assert report == tmp_path / "report.md"
    assert len(load_results(tmp_path).records) == len(RECORDS)
    assert {p.parent for p in figures} == {tmp_path / "figures"}
    assert (
        len(figures) == 8
    )  # Table 5.1, 5.4, 5.5, 5.6 (two goals present), 5.8, 5.9, 5.12, init facts


def test_report_without_any_init_facts_is_written_with_no_data_figures(tmp_path):
    # issue 13, case 1: every cell errored or was killed, so no record has init_facts > 0
    failed = [
        {**_rec("holding", "semantic", 2, s, False, None, 1.0, "error"), "init_facts": None}
        for s in range(2)
    ] + [_rec("stack", "uniform", 3, 0, False, None, 130.0, "timed_out", facts=0)]
    _write(tmp_path / "results.jsonl", failed)
    files = build_report(tmp_path)
    assert files.records == 3 and files.skipped_lines == 0
    assert (tmp_path / "figures" / "init_facts.png").stat().st_size > 2000
    text = files.report.read_text()
    assert "| holding | semantic | 2 | 0.0 % (0/2) |" in text
    assert "2 episode(s) ended in `error`" in text


def test_one_wrong_typed_field_skips_its_line_and_the_report_counts_it(tmp_path):
    # issue 13, case 1: '"wall_time_s": "abc"' on one line used to kill the whole report
    bad = {**_rec("holding", "semantic", 3, 5, True, 1.0, 2.0), "wall_time_s": "abc"}
    _write(tmp_path / "results.jsonl", [*RECORDS, bad])
    done = subprocess.run(
        [sys.executable, "-m", "experiments.report", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "warning: skipped line 8: wall_time_s must be a number or null, got 'abc'" in (
        done.stderr
    )
    assert "(7 record(s), 1 line(s) skipped)" in done.stdout
    text = (tmp_path / "report.md").read_text()
    assert "1 corrupt line(s)" in text and "wall_time_s must be a number or null" in text
    assert "| holding | semantic | 4 | 75.0 % (3/4) |" in text  # the bad line is not counted


def test_report_cli_without_records_writes_the_report_and_exits_1(tmp_path):
    (tmp_path / "results.jsonl").write_text('{"cut": \n')
    done = subprocess.run(
        [sys.executable, "-m", "experiments.report", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1
    assert "no valid record" in done.stderr
    assert "**No valid record to report**" in (tmp_path / "report.md").read_text()


def test_a_figure_that_fails_becomes_a_panel_naming_the_error(tmp_path, capsys):
    from experiments.figures import draw_or_explain

    def broken(path):
        raise ValueError("Data cannot be log-scaled")

    path = draw_or_explain(tmp_path / "f.png", broken)
    assert path.stat().st_size > 2000
    assert "warning: figure f.png not drawn: ValueError: Data cannot be log-scaled" in (
        capsys.readouterr().err
    )


def test_report_of_a_missing_folder_creates_nothing(tmp_path):
    missing = tmp_path / "typo"
    done = subprocess.run(
        [sys.executable, "-m", "experiments.report", str(missing)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1
    assert f"error: '{missing}' is not a directory holding results.jsonl" in done.stderr
    assert not missing.exists()


def test_replans_are_reported_by_reason(tmp_path):
    with_reasons = [dict(r) for r in RECORDS[:2]]
    with_reasons[0]["replan_reasons"] = {"sense_empty": 2, "execution_failed": 1}
    with_reasons[1]["replan_reasons"] = {"sense_empty": 1}
    assert replan_reason_means(with_reasons) == {"execution_failed": 0.5, "sense_empty": 1.5}
    assert replan_reason_means(RECORDS) is None  # older records carry no reasons
    _write(tmp_path / "results.jsonl", with_reasons + RECORDS[2:])
    text = build_report(tmp_path).report.read_text()
    section = text.split("## Replans per episode, by reason (means)")[1].split("##")[0]
    assert "| goal | variant | replans | execution_failed | sense_empty |" in section
    assert "| holding | semantic | 2.00 | 0.50 | 1.50 |" in section


def test_anytime_budgets_span_a_log_axis_up_to_the_budget():
    from experiments.figures import ANYTIME_FLOOR_S, anytime_budgets

    records = [
        {"success": True, "wall_time_s": 2.0, "budget_s": 120.0},
        {"success": True, "wall_time_s": 0.05, "budget_s": 120.0},
    ]
    budgets = anytime_budgets(records, points=5)
    assert budgets[0] == pytest.approx(0.025)  # half the fastest success, below the floor
    assert budgets[-1] == pytest.approx(120.0)
    ratios = [b / a for a, b in zip(budgets, budgets[1:], strict=False)]
    assert ratios == pytest.approx([ratios[0]] * 4)  # evenly spaced in log
    assert anytime_budgets([{"success": False, "wall_time_s": 3.0}])[0] == ANYTIME_FLOOR_S


def test_table_5_1_figure_is_written_beside_the_thesis_values(tmp_path):
    from experiments.figures import figure_table_5_1

    records = [
        {"goal": "holding", "variant": v, "difficulty": 2, "seed": s, "success": s % 2 == 0,
         "exit_reason": "success", "planning_time_s": 0.5, "wall_time_s": 1.0, "budget_s": 120.0}
        for v in ("semantic", "uniform") for s in range(4)
    ]  # fmt: skip
    path = figure_table_5_1(records, tmp_path / "t.png")
    assert path.stat().st_size > 10_000
    assert figure_table_5_1([], tmp_path / "empty.png").stat().st_size > 2000  # says "no data"
