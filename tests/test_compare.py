"""experiments.compare: two results files cell by cell."""

from __future__ import annotations

import json
import subprocess
import sys

from experiments.compare import compare_records


def _rec(seed, plan, reason="success"):
    return {
        "goal": "holding",
        "variant": "semantic",
        "difficulty": 2,
        "seed": seed,
        "backend": "mujoco",
        "exit_reason": reason,
        "plan": plan,
        "success": reason == "success",
        "planning_time_s": 0.5,
        "wall_time_s": 1.0,
    }


def test_same_cells_agree_and_a_changed_plan_or_exit_is_named():
    a = [_rec(0, ["(pick a)"]), _rec(1, ["(pick b)"]), _rec(2, [])]
    b = [_rec(0, ["(pick a)"]), _rec(1, ["(pick c)"]), _rec(3, [], "timed_out")]
    cmp = compare_records(a, b)
    assert (cmp.common, cmp.same_exit, cmp.same_plan) == (2, 2, 1)
    assert [d["cell"]["seed"] for d in cmp.differing] == [1] and not cmp.identical
    assert [k[3] for k in cmp.only_a] == [2] and [k[3] for k in cmp.only_b] == [3]
    assert compare_records(a[:1], b[:1]).identical


def test_cli_exit_status_says_whether_every_common_cell_agrees(tmp_path):
    for name, recs in (("a", [_rec(0, ["x"])]), ("b", [_rec(0, ["x"])]), ("c", [_rec(0, ["y"])])):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.jsonl").write_text("\n".join(json.dumps(r) for r in recs))
    run = lambda x, y: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "experiments.compare", str(tmp_path / x), str(tmp_path / y)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    same, other, missing = run("a", "b"), run("a", "c"), run("a", "nope")
    assert same.returncode == 0 and "same executed plan: 1" in same.stdout
    assert other.returncode == 1 and "differs:" in other.stdout
    assert missing.returncode == 2 and "no results file" in missing.stderr
