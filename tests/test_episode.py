"""One-episode runs end to end (generated scenes, real MuJoCo/FD/mink/OMPL) and the CLI.

Each test checks the episode record (the fields of docs/contracts.md), not only
the exit reason.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from boxels.settings import PartitionSettings

os.environ.setdefault("MUJOCO_GL", "egl")

from experiments.episode import main  # noqa: E402
from experiments.episodes import (  # noqa: E402
    EpisodeConfig,
    EpisodeConfigError,
    code_version,
    run_episode,
    variant_settings,
)
from planning.agent.report import ExitReason  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RECORD_KEYS = {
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
    "fd_calls",
    "refuted_plans",
    "counts",
    "init_facts",
    "plan",
    "version",
    "goal_spec",
    "final_state",
}


def objects_by_name(record: dict) -> dict:
    return {o["name"]: o for o in record["final_state"]["objects"]}


def check_common(record: dict, config: EpisodeConfig) -> None:
    assert RECORD_KEYS <= set(record)
    assert record["goal"] == config.goal and record["seed"] == config.seed
    assert record["difficulty"] == config.difficulty and record["variant"] == config.variant
    assert record["backend"] == "mujoco"
    assert record["version"].startswith("0.1.0")
    assert record["replans"] == max(0, record["planner_calls"] - 1)
    assert 0.0 < record["planning_time_s"] < record["wall_time_s"]
    assert set(record["counts"]) == {"object", "shadow", "free_space"}
    assert record["init_facts"] > 0
    # each refuted plan was one of the Fast Downward calls
    assert sum(record["refuted_plans"].values()) <= record["fd_calls"]
    json.dumps(record)  # JSON-ready


def test_holding_episode_succeeds_and_holds_the_target():
    config = EpisodeConfig("holding", 2, 0)
    rec = run_episode(config).to_dict()
    check_common(rec, config)
    assert rec["success"] is True and rec["exit_reason"] == "success", rec["message"]
    target = rec["goal_spec"]["target"]
    assert rec["final_state"]["held"] == target
    assert rec["plan"][-1].startswith(f"(pick {target}")
    assert rec["senses"] >= 1 and any(a.startswith("(sense ") for a in rec["plan"])
    assert rec["counts"]["shadow"] >= 2


def test_stack_episode_builds_the_tower():
    config = EpisodeConfig("stack", 2, 1)
    rec = run_episode(config).to_dict()
    check_common(rec, config)
    assert rec["success"] is True, rec["message"]
    objs = objects_by_name(rec)
    for top, support in rec["goal_spec"]["on"]:
        a, b = objs[top], objs[support]
        assert abs((a["pos"][2] - a["size"][2] / 2) - (b["pos"][2] + b["size"][2] / 2)) < 0.01
        assert np.hypot(a["pos"][0] - b["pos"][0], a["pos"][1] - b["pos"][1]) < 0.02
    assert rec["senses"] == 0  # nothing hidden in a stack scene
    assert sum(a.startswith("(stack ") for a in rec["plan"]) == len(rec["goal_spec"]["on"])


@pytest.mark.slow
def test_find_and_tray_stack_episode(tmp_path):
    config = EpisodeConfig("find-and-tray-stack", 2, 0, export_pddl=tmp_path / "pddl")
    rec = run_episode(config).to_dict()
    check_common(rec, config)
    assert rec["success"] is True, rec["message"]
    objs = objects_by_name(rec)
    spec = rec["goal_spec"]
    assert (
        objs[spec["target"]]["pos"][2] > objs[spec["base"]]["pos"][2] > objs[spec["tray"]]["pos"][2]
    )
    assert rec["senses"] >= 1
    problems = sorted((tmp_path / "pddl").rglob("problem_*.pddl"))
    assert (tmp_path / "pddl" / "domain.pddl").exists() and len(problems) >= rec["planner_calls"]


def test_false_success_when_a_placement_is_bad():
    # After the tower's last stack, a "bad placement" slides the top cube off its
    # support: the symbolic plan is done, the physics check must say no.
    config = EpisodeConfig("stack", 2, 1)

    def slide_top_cube_off(partition, label):
        if label.startswith("(stack "):
            top = label.split()[1]
            backend = slide_top_cube_off.backend
            pos, quat = backend.object_pose(top)
            backend.set_object_pose(top, (pos[0], pos[1] + 0.09, 0.025), quat)

    from sim.engines import registry as sim_backend

    made = sim_backend.make_backend

    def make_and_remember(name, scene, **options):
        b = made(name, scene, **options)
        slide_top_cube_off.backend = b
        return b

    sim_backend.make_backend = make_and_remember
    try:
        rec = run_episode(config, on_step=slide_top_cube_off).to_dict()
    finally:
        sim_backend.make_backend = made
    check_common(rec, config)
    assert rec["success"] is False and rec["exit_reason"] == "false_success"
    assert "physics check failed" in rec["message"]
    top, support = rec["goal_spec"]["on"][0]
    objs = objects_by_name(rec)
    assert objs[top]["pos"][2] < 0.03  # on the table, not on its support


def test_tiny_budget_times_out_with_a_record():
    config = EpisodeConfig("holding", 3, 2, budget=0.05)
    rec = run_episode(config).to_dict()
    assert rec["exit_reason"] == "timed_out" and rec["success"] is False
    assert rec["wall_time_s"] < 30.0
    assert "budget spent" in rec["message"]
    assert rec["final_state"]["held"] is None


def test_errors_become_records_not_crashes():
    from sim.scenes import generate_scene

    scene = generate_scene("stack", 2, 0)
    rec = run_episode(EpisodeConfig("holding", 2, 0), scene=scene).to_dict()
    assert rec["exit_reason"] == "error" and rec["success"] is False
    assert "its kind must be 'holding'" in rec["message"]


def test_config_validation_names_the_field():
    with pytest.raises(
        EpisodeConfigError, match="variant: 'fancy' is not allowed; allowed: semantic"
    ):
        EpisodeConfig("holding", 2, 0, variant="fancy")
    with pytest.raises(EpisodeConfigError, match="budget"):
        EpisodeConfig("holding", 2, 0, budget=0)
    with pytest.raises(EpisodeConfigError, match="goal"):
        EpisodeConfig("juggle", 2, 0)


def test_variant_settings():
    assert variant_settings("semantic") == PartitionSettings()
    assert variant_settings("semantic+mbs0.05") == PartitionSettings(min_boxel_size=0.05)
    assert variant_settings("uniform", 0.08) == PartitionSettings("uniform", 0.08)
    with pytest.raises(EpisodeConfigError, match="allowed: semantic, semantic"):
        variant_settings("semantic+mbs0.07")  # a form boxels reads, not one of the protocol's


def test_the_leaf_is_checked_once_by_the_partition_settings():
    with pytest.raises(
        EpisodeConfigError, match=r"^leaf: 1e-05 is not allowed; must be >= 0.0001 m"
    ):
        EpisodeConfig("holding", 2, 0, leaf=1e-5)
    cfg = EpisodeConfig("holding", 2, 0, variant="semantic+mbs0.05", leaf=0.03)
    assert cfg.partition_settings() == PartitionSettings(leaf=0.03, min_boxel_size=0.05)


def test_code_version_has_package_version():
    v = code_version()
    assert v.startswith("0.1.0")


def test_cli_json_last_line_and_summary(capsys):
    code = main(["--goal", "stack", "--difficulty", "2", "--seed", "1", "--json"])
    out, err = capsys.readouterr()
    rec = json.loads(out.strip().splitlines()[-1])
    assert code == (0 if rec["success"] else 1)
    assert rec["goal"] == "stack" and rec["exit_reason"] in {"success", "false_success"}
    assert "stack d=2 seed=1 semantic [mujoco]" in err and "planning" in err


def test_cli_rejects_bad_arguments():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.episode",
            "--goal",
            "holding",
            "--difficulty",
            "2",
            "--seed",
            "0",
            "--budget",
            "-1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "budget" in proc.stderr


@pytest.mark.slow
def test_video_has_frames(tmp_path):
    out = tmp_path / "ep.mp4"
    rec = run_episode(EpisodeConfig("stack", 2, 1, video=out)).to_dict()
    assert rec["success"] is True
    written = list(tmp_path.glob("ep.*"))
    assert len(written) == 1
    import imageio.v3 as iio

    frames = iio.imread(written[0], index=None)
    assert frames.shape[0] >= 1 + len(rec["plan"]) and frames.shape[-1] == 3


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--difficulty", "99", "--seed", "0"], "--difficulty: 99 is not allowed; holding difficulties are 1-6"),
        (["--difficulty", "2", "--seed", "-1"], "--seed: -1 is not allowed; seeds are integers >= 0"),
        (["--difficulty", "2", "--seed", "0", "--leaf", "nan"], "--leaf: nan is not allowed"),
    ],
)  # fmt: skip
def test_cli_out_of_range_values_exit_2_with_one_line(capsys, args, expected):
    # issue 13, case 2: these used to print a traceback and exit 1
    assert main(["--goal", "holding", *args]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"error: {expected}" or err.startswith(f"error: {expected}")
    assert len(err.strip().splitlines()) == 1


def test_difficulty_limits_are_the_scene_generators():
    from experiments.episodes import difficulty_range
    from sim.scenes import generate_scene

    for goal in ("holding", "stack", "find-and-tray-stack"):
        lo, hi = difficulty_range(goal)
        EpisodeConfig(goal, lo, 0)
        EpisodeConfig(goal, hi, 0)
        with pytest.raises(EpisodeConfigError, match=f"{goal} difficulties are {lo}-{hi}"):
            EpisodeConfig(goal, hi + 1, 0)
        with pytest.raises(ValueError):
            generate_scene(goal, hi + 1, 0)


@pytest.mark.parametrize("flag", ["--video", "--export-pddl"])
def test_cli_unwritable_outputs_are_refused_before_the_episode(tmp_path, capsys, flag):
    # issue 13, case 6: found before the episode runs, not after it
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    target = blocker / ("ep.gif" if flag == "--video" else "pddl")
    argv = ["--goal", "stack", "--difficulty", "2", "--seed", "1", flag, str(target)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {flag}: '{target}' is not allowed; cannot write in")
    assert "Not a directory" in err and "planning" not in err  # no episode summary


def test_cli_unknown_video_format_is_refused_with_the_allowed_ones(tmp_path, capsys):
    argv = [
        "--goal",
        "stack",
        "--difficulty",
        "2",
        "--seed",
        "1",
        "--video",
        str(tmp_path / "e.avi"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "unknown extension '.avi'; allowed: .mp4" in err and ".gif" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "e.avi").exists()


def test_run_episode_with_an_unwritable_video_fails_before_planning(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    result = run_episode(EpisodeConfig("stack", 2, 1, video=blocker / "ep.gif"))
    assert result.exit_reason is ExitReason.ERROR and result.planner_calls == 0
    assert "cannot write in" in result.message
    record = result.to_dict()
    assert type(record["exit_reason"]) is str and record["exit_reason"] == "error"
    assert json.loads(json.dumps(record))["exit_reason"] == "error"


def test_perception_and_noise_are_checked_with_the_allowed_values():
    with pytest.raises(EpisodeConfigError, match="allowed: oracle, depth"):
        EpisodeConfig("holding", 2, 0, perception="lidar")
    with pytest.raises(EpisodeConfigError, match=r"in \[0, 0.05\] m"):
        EpisodeConfig("holding", 2, 0, perception="depth", noise=-0.001)


@pytest.mark.slow
def test_a_depth_perception_episode_records_its_perception():
    result = run_episode(EpisodeConfig("holding", 2, 20, perception="depth"))
    record = result.to_dict()
    assert (record["perception"], record["noise"]) == ("depth", 0.002)
    assert result.exit_reason is ExitReason.SUCCESS, result.message
    assert record["plan"][-1].startswith("(pick ")
