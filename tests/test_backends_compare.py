"""Tests of experiments.backends: pairing records, divergence, table and figure."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments.backend_pairs import (
    first_event_difference,
    first_plan_difference,
    object_poses,
    pair_records,
    parting_kind,
    pose_divergence,
    quaternion_angle,
    summarise,
)
from experiments.backends import comparison_cells, main


def record(
    backend, seed, success, *, goal="holding", reason=None, plan=("pick a",), dx=0.0, yaw=0.0
):
    half = yaw / 2
    return {
        "goal": goal,
        "variant": "semantic",
        "difficulty": 2,
        "seed": seed,
        "backend": backend,
        "success": success,
        "exit_reason": reason or ("success" if success else "timed_out"),
        "message": "" if success else "ran out of time",
        "planning_time_s": 1.0 + seed,
        "wall_time_s": 3.0 + seed,
        "plan": list(plan),
        "final_state": {
            "objects": [
                {
                    "name": "a",
                    "size": [0.05] * 3,
                    "pos": [0.5 + dx, 0.0, 0.025],
                    "quat": [math.cos(half), 0, 0, math.sin(half)],
                },
                {"name": "b", "size": [0.05] * 3, "pos": [0.4, 0.1, 0.025], "quat": [1, 0, 0, 0]},
            ]
        },
    }


def test_quaternion_angle_is_sign_invariant():
    q = np.array([math.cos(0.1), 0, 0, math.sin(0.1)])
    assert quaternion_angle(q, q) == pytest.approx(0.0, abs=1e-7)
    assert quaternion_angle(q, -q) == pytest.approx(0.0, abs=1e-7)
    assert quaternion_angle(np.array([1.0, 0, 0, 0]), q) == pytest.approx(0.2)


def test_object_poses_accepts_lists_and_mappings():
    listed = object_poses({"objects": [{"name": "a", "pos": [1, 2, 3]}]})
    mapped = object_poses({"objects": {"a": {"pos": [1, 2, 3], "quat": [1, 0, 0, 0]}}})
    for poses in (listed, mapped):
        np.testing.assert_allclose(poses["a"][0], [1, 2, 3])
        np.testing.assert_allclose(poses["a"][1], [1, 0, 0, 0])
    assert object_poses(None) == {} and object_poses({"error": "x"}) == {}


def test_pose_divergence_per_object():
    div = pose_divergence(
        record("mujoco", 0, True)["final_state"],
        record("pybullet", 0, True, dx=0.003, yaw=0.1)["final_state"],
    )
    assert div["a"]["pos_m"] == pytest.approx(0.003)
    assert div["a"]["angle_rad"] == pytest.approx(0.1)
    assert div["b"] == {"pos_m": 0.0, "angle_rad": pytest.approx(0.0, abs=1e-7)}


def test_first_event_difference_ignores_timestamps():
    a = [
        "[0.25s] partition: 2 object",
        "[1.19s] contacts: [['hid0', 'left_finger']]",
        "[1.20s] disturbed ['hid0']",
    ]
    b = [
        "[0.50s] partition: 2 object",
        "[1.15s] contacts: [['hid0', 'left_finger']]",
        "[1.17s] sense hid1: empty",
    ]
    assert first_event_difference(a, b) == ("disturbed ['hid0']", "sense hid1: empty")
    assert first_event_difference(a[:2], b[:2]) is None
    assert first_event_difference(a, a[:2]) == ("disturbed ['hid0']", "")


def test_parting_kinds():
    assert parting_kind(None) is None
    assert (
        parting_kind(("partition (initial): 2 object", "partition (initial): 3 object"))
        == "initial partition"
    )
    assert (
        parting_kind(("carrying on: (pick a) disturbed ['b']", "sense b in b4: empty"))
        == "disturbance"
    )
    assert (
        parting_kind(("partition (stale): 4 object", "partition (stale): 5 object"))
        == "partition after motion"
    )
    assert parting_kind(("sense h in b4: empty", "sense h in b4: blocked")) == "sensing"
    assert parting_kind(("plan 2: (move q0 q45)", "plan 2: (move q0 q46)")) == "plan"


def test_first_plan_difference():
    assert first_plan_difference(["a", "b"], ["a", "b"]) is None
    assert first_plan_difference(["a", "b"], ["a", "c"]) == 1
    assert first_plan_difference(["a"], ["a", "b"]) == 1


def test_pairing_uses_latest_records_and_drops_unpaired_seeds():
    records = [
        record("mujoco", 0, False),
        record("mujoco", 0, True),  # resumed run: the later record wins
        record("pybullet", 0, True, dx=0.002),
        record("mujoco", 1, True),
        record("pybullet", 1, False, plan=("pick b",)),
        record("mujoco", 2, True),  # no pybullet record: unpaired
    ]
    pairs = pair_records(records)
    assert [(p.seed, p.agree) for p in pairs] == [(0, True), (1, False)]
    assert pairs[0].max_divergence_m == pytest.approx(0.002)
    assert pairs[1].first_plan_difference == 0 and not pairs[1].same_plan
    summary = {s.goal: s for s in summarise(pairs)}
    assert summary["holding"].successes == {"mujoco": 2, "pybullet": 1}
    assert summary["holding"].rate("pybullet") == pytest.approx(50.0)
    assert summary["all"].exit_reasons["pybullet"] == {"success": 1, "timed_out": 1}
    assert summary["holding"].mean_planning_s["mujoco"] == pytest.approx(1.5)


def test_comparison_cells_put_both_backends_on_each_seed():
    cells = comparison_cells(["stack"], [2, 3], range(2), 30.0)
    assert len(cells) == 8
    assert [c.backend for c in cells[:2]] == ["mujoco", "pybullet"]
    assert {(c.difficulty, c.seed) for c in cells} == {(2, 0), (2, 1), (3, 0), (3, 1)}
    assert len({c.key() for c in cells}) == 8


def test_report_only_writes_pairs_table_and_figure(tmp_path, capsys):
    records = [
        record("mujoco", 0, True),
        record("pybullet", 0, True, dx=0.004),
        record("mujoco", 0, True, goal="stack"),
        record("pybullet", 0, False, goal="stack", reason="false_success"),
    ]
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    assert main(["--out", str(tmp_path), "--report-only"]) == 0
    rows = [json.loads(line) for line in (tmp_path / "pairs.jsonl").read_text().splitlines()]
    assert [(r["goal"], r["agree"]) for r in rows] == [("holding", True), ("stack", False)]
    table = (tmp_path / "backends.md").read_text()
    assert "| holding | 1 | 100.0 (1) | 100.0 (1) | 0.0 | 1/1 |" in table
    assert "stack d=2 seed=0: mujoco success" in table and "pybullet false_success" in table
    assert "agent logs identical" in table
    assert (tmp_path / "backends.png").stat().st_size > 1000
    assert "wrote" in capsys.readouterr().out


def test_bad_arguments_are_refused(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--seeds", "0"]) == 2
    assert "--seeds: 0 is not allowed; a seed count from 1 to 100000" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--difficulties", "9"]) == 2  # issue 13, case 2
    assert "valid difficulties: holding 1-6, stack 2-5" in capsys.readouterr().err
    assert main(["--out", str(tmp_path), "--first-seed", "-1"]) == 2
    assert "--first-seed: -1 is not allowed; seeds are integers >= 0" in capsys.readouterr().err
