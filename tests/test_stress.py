"""Stress protocol: ladders, resume, the price of not knowing, clairvoyance, flags, report."""

from __future__ import annotations

import json
import subprocess
import time

import pytest

from experiments.ladder import Ladder, StepOutcome, ladder_cells, next_difficulty
from experiments.price import (
    PriceStatus,
    manipulation_actions,
    price_of_not_knowing,
    record_price,
    step_price,
)
from experiments.results import load_results
from experiments.stress_report import build_stress_report, fit_exponent, step_rows
from sim.scenes import FAMILIES

HOLDING = Ladder("thesis", "holding", 1, 6)


def _main(capsys, *args: str) -> subprocess.CompletedProcess:
    """``experiments.stress.main(args)`` in this process (the cells still run in their own)."""
    from experiments.stress import main

    code = main(list(args))
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, captured.out, captured.err)


# --- ladder logic ------------------------------------------------------------------------


def test_a_ladder_starts_at_its_lowest_step_and_climbs_while_success_holds():
    assert next_difficulty(HOLDING, [], 0.5) == 1
    assert next_difficulty(HOLDING, [StepOutcome(1, 8, 8)], 0.5) == 2
    assert next_difficulty(HOLDING, [StepOutcome(1, 8, 8), StepOutcome(2, 4, 8)], 0.5) == 3


def test_a_ladder_stops_after_a_step_below_the_threshold():
    assert next_difficulty(HOLDING, [StepOutcome(1, 8, 8), StepOutcome(2, 3, 8)], 0.5) is None
    assert next_difficulty(HOLDING, [StepOutcome(1, 4, 8)], 0.6) is None


def test_a_ladder_stops_at_its_maximum():
    assert next_difficulty(HOLDING, [StepOutcome(6, 8, 8)], 0.5) is None
    capped = Ladder("thesis", "stack", 2, 3)
    assert next_difficulty(capped, [StepOutcome(2, 8, 8), StepOutcome(3, 8, 8)], 0.5) is None


def test_step_cells_are_the_seeds_at_one_difficulty_of_the_family():
    cells = ladder_cells(Ladder("thesis", "stack", 2, 5), 3, [0, 5], 30.0)
    assert [c.key() for c in cells] == [
        "stack|semantic|d3|s0|mujoco",
        "stack|semantic|d3|s5|mujoco",
    ]
    assert {(c.family, c.perception, c.budget) for c in cells} == {("thesis", "oracle", 30.0)}
    looking = ladder_cells(Ladder("immovable", "holding", 1, 4), 2, [1], 30.0, cameras="front,hand")
    assert [c.key() for c in looking] == [
        "holding|semantic|d2|s1|mujoco|family=immovable|cameras=front,hand"
    ]


def test_the_cli_climbs_until_success_falls_below_the_threshold(capsys, tmp_path):
    # ladder_cell succeeds when seed + difficulty < 3: seeds 0,1 give 100, 50, 0 % at d1-d3
    out = tmp_path / "run"
    done = _main(capsys,
        "--families", "thesis", "--goals", "holding", "--seeds", "2", "--out", str(out),
        "--no-progress", "--cell-fn", "runner_cells:ladder_cell",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "thesis/holding: d1 2/2 d2 1/2 d3 0/2; below threshold at d3" in done.stdout
    assert sorted(r["difficulty"] for r in load_results(out).records) == [1, 1, 2, 2, 3, 3]
    text = (out / "report.md").read_text()
    assert "- thesis / holding: success first fell below 50 % at difficulty 3" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ladders"][0]["fell_below"] == 3 and summary["rounds"] == 3
    from experiments.stress_report import main as report_main

    assert report_main([str(out), "--threshold", "0.6"]) == 0
    assert "fell below 60 % at difficulty 2" in (out / "report.md").read_text()


def test_every_ladder_climbs_in_the_same_rounds_and_stops_at_the_cap(capsys, tmp_path):
    out = tmp_path / "run"
    done = _main(capsys,
        "--families", "thesis", "--seeds", "1", "--max-difficulty", "2", "--out", str(out),
        "--no-progress", "--cell-fn", "runner_cells:ladder_cell",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "thesis/holding: d1 1/1 d2 1/1; top reached" in done.stdout
    assert "thesis/stack: d2 1/1; top reached" in done.stdout
    assert (
        "round 1: thesis/find-and-tray-stack d1, thesis/holding d1, thesis/stack d2" in done.stderr
    )
    assert json.loads((out / "summary.json").read_text())["rounds"] == 2


def test_resume_reads_finished_steps_from_the_file_and_runs_only_new_ones(capsys, tmp_path):
    out = tmp_path / "run"
    flags = ("--families", "thesis", "--goals", "holding", "--seeds", "2", "--out", str(out))
    flags += ("--no-progress",)
    first = _main(capsys, *flags, "--max-difficulty", "2", "--cell-fn", "runner_cells:ladder_cell")
    assert first.returncode == 0, first.stderr
    before = (out / "results.jsonl").read_text()
    again = _main(
        capsys, *flags, "--max-difficulty", "3", "--resume", "--cell-fn", "runner_cells:ladder_cell"
    )
    assert again.returncode == 0, again.stderr
    after = (out / "results.jsonl").read_text()
    assert after.startswith(before)  # nothing of steps 1-2 was written again
    assert [json.loads(line)["difficulty"] for line in after[len(before) :].splitlines()] == [3, 3]
    assert "round 1: thesis/holding d3" in again.stderr
    assert json.loads((out / "summary.json").read_text())["cells_run"] == 2
    nothing = _main(
        capsys, *flags, "--max-difficulty", "3", "--resume", "--cell-fn", "runner_cells:ladder_cell"
    )
    assert nothing.returncode == 0 and "0 cell(s) run in 0 round(s)" in nothing.stderr
    assert (out / "results.jsonl").read_text() == after


# --- price of not knowing ------------------------------------------------------------------


def test_only_picks_places_and_stacks_count_as_manipulation():
    plan = ["(move q0 q1 t0)", "(pick occ0 b2 g1 q3)", "(sense b7 target)", "(place occ0 b9 g1 q4)"]
    assert manipulation_actions(plan + ["(stack target base b1 g2 q5)"]) == 3
    assert manipulation_actions([]) == 0 and manipulation_actions(None) == 0


def test_the_price_is_real_over_clairvoyant_actions_when_both_succeed():
    assert price_of_not_knowing(True, 7, True, 2).ratio == 3.5
    assert price_of_not_knowing(True, 7, True, 2).status is PriceStatus.OK


@pytest.mark.parametrize(
    ("real_ok", "seer_ok", "seer_actions", "status"),
    [
        (False, True, 2, PriceStatus.REAL_FAILED),
        (True, False, 5, PriceStatus.CLAIRVOYANT_FAILED),
        (True, True, 0, PriceStatus.CLAIRVOYANT_ZERO),
        (True, None, None, PriceStatus.NO_CLAIRVOYANT),
    ],
)
def test_episodes_without_a_price_say_why_and_divide_nothing(
    real_ok, seer_ok, seer_actions, status
):
    price = price_of_not_knowing(real_ok, 4, seer_ok, seer_actions)
    assert price.ratio is None and price.status is status


def test_a_step_price_is_the_mean_over_priced_episodes_with_the_rest_counted():
    def rec(success, plan, seer):
        return {"success": success, "plan": plan, "clairvoyant": seer}

    picks = ["(pick a)"] * 3
    records = [
        rec(True, picks, {"success": True, "manipulation_actions": 1}),  # 3.0
        rec(True, picks[:2], {"success": True, "manipulation_actions": 2}),  # 1.0
        rec(True, picks, {"success": True, "manipulation_actions": 0}),  # zero: no ratio
        rec(True, picks, {"success": False, "manipulation_actions": 9}),
        rec(False, picks, {"success": True, "manipulation_actions": 1}),
        {"success": False, "plan": []},  # a killed cell: no clairvoyant run
    ]
    price = step_price(records)
    assert price.mean == 2.0 and price.n == 2
    assert price.explained() == (
        "1 clairvoyant_zero, 1 clairvoyant_failed, 1 real_failed, 1 no_clairvoyant"
    )
    assert record_price(records[0]).real_actions == 3


# --- clairvoyant perception -------------------------------------------------------------------


def test_clairvoyance_sees_hidden_objects_and_its_partition_has_no_shadows():
    from experiments.episodes import variant_settings
    from planning.agent.model import WorldModel
    from planning.agent.world import sees_everything
    from sim.engines.mujoco import MujocoBackend
    from sim.perception.clairvoyant import ClairvoyantPerception
    from sim.scenes import generate_scene
    from sim.world import SimWorld

    scene = generate_scene("holding", 3, 0)
    hidden = {o.name for o in scene.objects if o.hidden}
    assert hidden  # the thesis's holding scenes hide their target
    backend = MujocoBackend(scene)
    try:
        oracle = SimWorld(backend, scene.cameras)
        seer = SimWorld(backend, scene.cameras, ClairvoyantPerception(backend))
        assert not sees_everything(oracle) and sees_everything(seer)
        assert hidden.isdisjoint(o.name for o in oracle.detect())
        seen = seer.detect()
        assert [o.name for o in seen] == [o.name for o in scene.objects]
        assert not any(o.hidden for o in seen)
        for model_of, shadows in ((oracle, True), (seer, False)):
            model = WorldModel(
                scene, variant_settings("semantic"), sees_everything=model_of is seer
            )
            model.update(model_of.detect())
            model.refresh()
            assert (model.partition.counts["shadow"] > 0) is shadows
            assert (not model.sought) is (model_of is seer)
        target = scene.object(scene.goal["target"])
        lo, hi = target.aabb()
        look = seer.sense_region(lo, hi, target.name, {o.name for o in seen})
        assert (look.status, look.visible_fraction, look.blocked_by) == ("found", 1.0, ())
        empty = seer.sense_region((0.26, -0.34, 0.30), (0.30, -0.30, 0.34), target.name, set())
        assert empty.status == "empty"
        revealed = seer.sense_region(lo, hi, None, set())
        assert (revealed.status, revealed.revealed) == ("revealed", (target.name,))
    finally:
        backend.close()


def test_a_scene_that_cannot_be_generated_is_one_error_without_a_clairvoyant_run(monkeypatch):
    from experiments.ladder import stress_cell
    from experiments.results import Cell
    from sim.scenes import FAMILIES, SceneFamily, SceneGenerationError

    def build(goal, difficulty, seed, workspace, cameras):
        raise SceneGenerationError(f"no valid {goal} scene for seed {seed}", seed)

    family = SceneFamily("broken", "never builds", {"holding": (1, 2)}, {"holding": "n"}, build)
    monkeypatch.setitem(FAMILIES, "broken", family)
    record = stress_cell(Cell("holding", 2, 7, family="broken").to_dict())
    assert record["exit_reason"] == "error" and record["success"] is False
    assert record["message"] == "SceneGenerationError: no valid holding scene for seed 7"
    assert record["clairvoyant"] is None and record["scene_objects"] is None
    assert (record["price_status"], record["price_of_not_knowing"]) == ("no_clairvoyant", None)
    assert record["key"] == "holding|semantic|d2|s7|mujoco|family=broken"


# --- flags ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (
            ("--families", "thesis,moon"),
            f"--families: 'moon' is not allowed; valid values: {', '.join(FAMILIES)}",
        ),
        (
            ("--goals", "fly"),
            "--goals: 'fly' is not allowed; valid values: holding, stack, find-and-tray-stack",
        ),
        (("--seeds", "-3"), "--seeds: '-3' is not allowed; seeds are integers >= 0"),
        (("--budget", "0"), "--budget: 0.0 is not allowed; a finite number of seconds > 0"),
        (("--threshold", "1.5"), "--threshold: 1.5 is not allowed; a success rate in (0, 1]"),
        (("--threshold", "nan"), "--threshold: nan is not allowed; a success rate in (0, 1]"),
        (
            ("--families", "thesis", "--max-difficulty", "1"),
            "--max-difficulty: 1 is not allowed; an integer >= 2, so every ladder has a step "
            "(lowest steps: thesis/holding 1, thesis/stack 2, thesis/find-and-tray-stack 1)",
        ),
        (("--workers", "0"), "--workers: 0 is not allowed; an integer >= 1"),
    ],
)
def test_bad_flags_fail_in_one_line_before_any_cell_runs(capsys, tmp_path, flags, expected):
    out = tmp_path / "out"
    started = time.monotonic()
    done = _main(capsys, *flags, "--out", str(out), "--cell-fn", "runner_cells:ladder_cell")
    assert done.returncode == 2
    assert done.stderr.startswith("error: ") and expected in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert time.monotonic() - started < 30
    assert not out.exists()


def test_a_finished_run_is_not_overwritten_without_resume(capsys, tmp_path):
    out = tmp_path / "run"
    flags = ("--families", "thesis", "--goals", "stack", "--seeds", "1", "--max-difficulty", "2")
    flags += ("--out", str(out))
    cell_fn = ("--cell-fn", "runner_cells:ladder_cell", "--no-progress")
    assert _main(capsys, *flags, *cell_fn).returncode == 0
    again = _main(capsys, *flags, *cell_fn)
    assert again.returncode == 2 and "already holds 1 record(s); pass --resume" in again.stderr


# --- report ---------------------------------------------------------------------------------


def _stress_record(difficulty, seed, success, planning, objects, seer_actions=1, **extra):
    return {
        "goal": "holding", "variant": "semantic", "difficulty": difficulty, "seed": seed,
        "family": "thesis", "success": success,
        "exit_reason": "success" if success else "timed_out",
        "planning_time_s": planning, "wall_time_s": 2 * planning, "plan": ["(pick a)"] * 3,
        "scene_objects": objects,
        "clairvoyant": {"success": True, "manipulation_actions": seer_actions},
        **extra,
    }  # fmt: skip


def test_planning_time_exponent_is_the_log_log_slope():
    records = [_stress_record(1, s, True, 0.01 * n**2, n) for s, n in enumerate((2, 3, 5, 8))]
    fit = fit_exponent("thesis", records)
    assert fit.k == pytest.approx(2.0) and fit.r2 == pytest.approx(1.0)
    assert fit.object_counts == [2, 3, 5, 8] and fit.episodes == 4
    one = fit_exponent("thesis", records[:1])
    assert one.k is None and one.why == "needs >= 2 distinct object counts, got [2]"


def test_step_rows_count_false_successes_and_p90(tmp_path):
    records = [_stress_record(2, s, True, float(s + 1), 3) for s in range(9)]
    records.append(_stress_record(2, 9, False, 10.0, 3, exit_reason="false_success"))
    (row,) = step_rows(records)
    assert (row.n, row.successes, row.false_successes) == (10, 9, 1)
    assert row.mean_planning_time_s == 5.5 and row.p90_planning_time_s == pytest.approx(9.1)
    assert row.price == 3.0 and row.price_n == 9 and row.price_missing == {"real_failed": 1}


def test_the_report_survives_corrupt_lines_and_says_so(tmp_path):
    lines = [
        json.dumps(_stress_record(1, 0, True, 0.2, 2)),
        json.dumps(_stress_record(2, 0, False, 0.4, 3, seer_actions=0)),
        '{"goal": "holding", "wall_time_s": "abc"',
        json.dumps({**_stress_record(3, 0, True, 0.5, 4), "wall_time_s": "abc"}),
    ]
    (tmp_path / "results.jsonl").write_text("\n".join(lines) + "\n")
    files = build_stress_report(tmp_path)
    text = files.report.read_text()
    assert files.records == 2 and files.skipped_lines == 2
    assert "**2 corrupt line(s) in the results file were skipped:**" in text
    assert "- thesis / holding: success first fell below 50 % at difficulty 2" in text
    assert (
        "| thesis | holding | 1 | 1 | 100.0 % (1/1) | 0 | 0.20 | 0.20 | 0.40 | 3.00 (1) | - |"
        in text
    )
    assert "| 0.0 % (0/1) | 0 | 0.40 | 0.40 | 0.80 | - (0) | 1 real_failed | 1/1 |" in text
    assert (
        "- thesis / holding: 3.00 over 1 episode(s) with a price; worst at difficulty 1 (3.00); "
        "without a price: 1 real_failed" in text
    )
    assert "- thesis / holding: 1 success, 1 timed_out\n\nNo episode ended in `error`." in text
    data = json.loads((tmp_path / "report.json").read_text())
    assert [e["price_status"] for e in data["episodes"]] == ["ok", "real_failed"]
    assert (tmp_path / "figures" / "stress_thesis.png").stat().st_size > 2000


def test_the_report_of_no_records_is_written_and_says_so(capsys, tmp_path):
    files = build_stress_report(tmp_path)
    text = files.report.read_text()
    assert files.records == 0 and "**No valid record to report**" in text
    assert "No ladder has records." in text and "No family has records." in text
    from experiments.stress_report import main as report_main

    assert report_main([str(tmp_path)]) == 1
    assert report_main([str(tmp_path / "typo")]) == 1 and not (tmp_path / "typo").exists()
    assert report_main([str(tmp_path), "--threshold", "2"]) == 2


# --- end to end -----------------------------------------------------------------------------


@pytest.mark.slow
def test_a_real_stress_run_records_both_runs_and_their_price(capsys, tmp_path):
    out = tmp_path / "real"
    done = _main(
        capsys,
        "--families", "thesis", "--goals", "holding", "--seeds", "1", "--max-difficulty", "2",
        "--budget", "60", "--workers", "1", "--out", str(out), "--no-progress",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    records = load_results(out).records
    assert [(r["difficulty"], r["success"]) for r in records] == [(1, True), (2, True)]
    for r in records:
        assert r["family"] == "thesis" and r["perception"] == "oracle"
        assert r["clairvoyant"]["success"] is True
        assert r["clairvoyant"]["manipulation_actions"] == 1  # the target is simply picked
        assert r["manipulation_actions"] == manipulation_actions(r["plan"]) >= 1
        assert r["price_of_not_knowing"] == r["manipulation_actions"]
        assert r["price_status"] == "ok" and r["scene_objects"] == r["difficulty"] + 1
    assert "thesis/holding: d1 1/1 d2 1/1; top reached" in done.stdout
    assert (out / "figures" / "stress_thesis.png").exists()


def test_runs_with_other_cameras_or_backends_in_one_folder_get_rows_of_their_own():
    records = [
        _stress_record(1, 0, True, 1.0, 3),
        _stress_record(1, 1, False, 2.0, 3, cameras="front,hand"),
        _stress_record(1, 2, True, 3.0, 3, backend="pybullet", cameras="front,hand"),
    ]
    rows = step_rows(records)
    assert [(r.family, r.n, r.successes) for r in rows] == [
        ("thesis", 1, 1),
        ("thesis [front,hand, pybullet]", 1, 1),
        ("thesis [front,hand]", 1, 0),
    ]
