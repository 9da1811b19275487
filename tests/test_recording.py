"""Rerun recordings (experiments.recording): written, then read back with Rerun's own tools."""

from __future__ import annotations

import builtins
import re
import sys
from collections import Counter, defaultdict
from types import SimpleNamespace

import pytest

from experiments import recording

rr = pytest.importorskip("rerun", reason="rerun-sdk (the [viz] extra) is not installed")
from rerun.chunk import RrdReader  # noqa: E402

from planning.agent.report import AgentReport  # noqa: E402

#: Entities logged at every step and once more at the end (how the episode ended).
TO_THE_END = ("/log/actions", "/planner/calls", "/planner/time_s")
#: Entities logged at every step.
PER_STEP = (
    "/world/belief/holds",
    "/world/belief/known_empty",
    "/world/belief/unknown",
    "/world/boxels/free_space",
    "/world/boxels/object",
    "/world/boxels/shadow",
    "/world/cameras/front/depth",
    "/world/cameras/front/rgb",
    "/world/points/front",
    "/world/detections",
    "/world/truth",
    *(f"/world/robot/{b}" for b in (*(f"link{i}" for i in range(8)), "hand")),
    "/world/robot/left_finger",
    "/world/robot/right_finger",
)
#: Entities logged once.
STATIC = ("/world", "/world/workspace", "/world/table", "/world/cameras/front", "/log/episode")


def read_back(path):
    """Rows and step values per entity path, read with rerun-sdk's RRD reader."""
    rows: Counter = Counter()
    steps: dict[str, set[int]] = defaultdict(set)
    for chunk in RrdReader(path).stream():
        rows[chunk.entity_path] += chunk.num_rows
        batch = chunk.to_record_batch()
        if "step" in batch.schema.names:
            steps[chunk.entity_path] |= set(batch.column("step").to_pylist())
    return rows, steps


def blueprint_entities(path) -> set[str]:
    """Entity paths of the file's one blueprint store (the viewer's default layout)."""
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    return {c.entity_path for c in reader.stream(store=reader.blueprints()[0])}


def cli_checks(path) -> int:
    """``rerun rrd verify`` passes and ``rerun rrd stats`` counts the entity paths."""
    verify = recording.rerun_cli("rrd", "verify", str(path))
    assert verify.returncode == 0, verify.stderr
    assert "verified without error" in verify.stdout + verify.stderr
    stats = recording.rerun_cli("rrd", "stats", str(path))
    assert stats.returncode == 0, stats.stderr
    found = re.search(r"num_entity_paths = (\d+)", stats.stdout + stats.stderr)
    assert found, stats.stdout
    return int(found.group(1))


@pytest.fixture(scope="module")
def episode_world():
    """A holding scene's backend and a world model after the first look (no planner)."""
    from planning.agent.model import WorldModel
    from sim.engines.registry import make_backend
    from sim.scenes import generate_scene
    from sim.world import SimWorld

    scene = generate_scene("holding", 2, 0)
    backend = make_backend("mujoco", scene)
    model = WorldModel(scene)
    model.update(SimWorld(backend, scene.cameras).detect())
    model.refresh()
    yield scene, backend, model
    backend.close()


def test_recorder_writes_every_entity_per_step(tmp_path, episode_world):
    scene, backend, model = episode_world
    report = AgentReport(planner_calls=0, events=["[0.00s] partition (initial)"])
    agent = SimpleNamespace(model=model, belief=model.belief, report=report)
    path = tmp_path / "ep.rrd"
    rec = recording.RerunRecorder(backend, scene, path)
    rec.bind(agent)
    rec.capture(model.partition, "start")
    report.planner_calls, report.planning_time_s = 1, 0.25
    report.events.append("[0.30s] plan 1: (sense hid0 b4)")
    rec.capture(model.partition, "(sense hid0 b4)")
    rec.capture(model.partition, "(move q0 q1 b0 t1)")
    assert rec.close() == path

    rows, steps = read_back(path)
    for entity in PER_STEP:
        assert steps[entity] == {0, 1, 2}, entity
    for entity in TO_THE_END:
        assert steps[entity] == {0, 1, 2, 3}, entity
    for entity in STATIC:
        assert rows[entity] >= 1, entity
        assert entity not in steps, entity
    assert rows["/log/actions"] == 4  # three steps and the end
    assert steps["/log/planner"] == {1}  # the one planner call, at the step after it
    assert rows["/log/events"] == 2
    meshes = [e for e in rows if re.fullmatch(r"/world/robot/\w+/visual_\d+", e)]
    assert len(meshes) >= 11  # at least one visual mesh per body
    assert cli_checks(path) == len(rows) + len(blueprint_entities(path))


def test_belief_groups_cover_the_partition(episode_world):
    _, _, model = episode_world
    groups = recording.belief_groups(model.belief, model.partition)
    ids = [b.id for cells in groups.values() for b, _ in cells]
    assert sorted(ids) == sorted(b.id for b in model.partition.boxels)
    assert groups["unknown"], "the hidden target makes the shadows unknown"
    assert {_label.split(": ")[1] for _, _label in groups["unknown"]} == {"hid0?"}
    held = {label.split(": ")[1] for _, label in groups["holds"]}
    assert held == set(model.known)  # every detected object sits in its own boxel


@pytest.fixture
def without_rerun(monkeypatch):
    """``import rerun`` fails as it does where rerun-sdk is not installed."""
    real_import = builtins.__import__

    def no_rerun(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "rerun", raising=False)
    monkeypatch.setattr(builtins, "__import__", no_rerun)


def test_missing_rerun_names_the_extra(without_rerun):
    with pytest.raises(recording.RerunMissingError) as err:
        recording.import_rerun()
    assert "pip install -e '.[viz]'" in str(err.value)


def test_episode_cli_without_rerun_exits_2_naming_the_extra(tmp_path, capsys, without_rerun):
    from experiments.episode import main

    path = tmp_path / "ep.rrd"
    code = main(["--goal", "holding", "--difficulty", "2", "--seed", "0", "--rerun", str(path)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --rerun:")
    assert "rerun-sdk, which is not installed: pip install -e '.[viz]'" in err[0]
    assert not path.exists()


def test_episode_cli_refuses_a_bad_rerun_file_before_running(tmp_path, capsys):
    from experiments.episode import main

    code = main(["--goal", "holding", "--difficulty", "2", "--seed", "0", "--rerun", "x.mp4"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("error: --rerun: 'x.mp4' is not allowed;")
    assert "must end in .rrd" in err[0]


def test_cli_env_switches_analytics_off():
    env = recording.rerun_cli_env()
    assert env["CI"] == "true" and env["TELEMETRY_ENABLED"] == "false"


@pytest.mark.slow
def test_episode_recording_has_one_step_per_action(tmp_path):
    from experiments.episodes import EpisodeConfig, run_episode

    path = tmp_path / "holding.rrd"
    result = run_episode(EpisodeConfig(goal="holding", difficulty=2, seed=0, rerun=path))
    assert result.success, result.message
    rows, steps = read_back(path)
    frames = len(result.plan) + 1  # the first partition, then one per executed action
    for entity in PER_STEP:
        assert steps[entity] == set(range(frames)), entity
    for entity in TO_THE_END:
        assert steps[entity] == set(range(frames + 1)), entity
    assert rows["/log/actions"] == frames + 1  # and how it ended
    assert rows["/planner/call_time_s"] >= 1
    motions = {i + 1 for i, a in enumerate(result.plan) if not a.startswith("(sense")}
    assert steps["/world/commanded/hand_path"] >= motions  # every move, pick and place
    assert any(f"rerun: {path}" in e for e in result.events)
    assert cli_checks(path) == len(rows) + len(blueprint_entities(path))


# -- chosen cells of a protocol run (--rerun-dir, --rerun-cells) ------------------------------


def _cells():
    from experiments.headline import headline_cells

    return headline_cells(["holding", "stack"], ["semantic", "uniform"], [2], [0, 1], 10.0)


@pytest.mark.parametrize(
    ("spec", "keys"),
    [
        ("1", ["holding|semantic|d2|s0|mujoco"]),
        ("3", ["holding|semantic|d2|s0|mujoco", "holding|uniform|d2|s0|mujoco",
               "stack|semantic|d2|s0|mujoco"]),
        ("stack:2:1", ["stack|semantic|d2|s1|mujoco", "stack|uniform|d2|s1|mujoco"]),
    ],
)  # fmt: skip
def test_rerun_cells_choose_by_count_or_goal_difficulty_seed(spec, keys):
    from experiments.rerun_cells import select_cells

    assert [c.key() for c in select_cells(spec, _cells())] == keys
    assert len(select_cells("all", _cells())) == 8


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("0", "a count must be >= 1"),
        ("holding:2", "give N, 'all' or GOAL:DIFFICULTY:SEED"),
        ("holding:two:0", "DIFFICULTY and SEED must be integers"),
        ("holding:5:0", "no cell of this run matches"),
    ],
)
def test_bad_rerun_cells_say_what_is_valid(spec, message):
    from experiments.cli_args import FlagError
    from experiments.rerun_cells import select_cells

    with pytest.raises(FlagError) as err:
        select_cells(spec, _cells())
    assert message in str(err.value)


def test_with_recordings_names_one_file_per_chosen_cell_and_keeps_keys(tmp_path):
    from experiments.cli_args import FlagError
    from experiments.rerun_cells import RecordedCell, with_recordings

    cells = _cells()
    args = SimpleNamespace(rerun_dir=str(tmp_path / "rrd"), rerun_cells="holding:2:1")
    out = with_recordings(cells, args)
    assert [c.key() for c in out] == [c.key() for c in cells]  # resume sees the same cells
    recorded = [c for c in out if isinstance(c, RecordedCell)]
    assert [c.rerun for c in recorded] == [
        str(tmp_path / "rrd" / "holding_semantic_d2_s1_mujoco.rrd"),
        str(tmp_path / "rrd" / "holding_uniform_d2_s1_mujoco.rrd"),
    ]
    assert recorded[0].to_dict()["rerun"] == recorded[0].rerun  # what the cell function gets
    with pytest.raises(FlagError, match="it needs --rerun-dir DIR"):
        with_recordings(cells, SimpleNamespace(rerun_dir=None, rerun_cells="1"))


def test_headline_refuses_rerun_cells_without_a_dir_before_any_cell(tmp_path):
    from experiments.headline import main

    out = tmp_path / "out"
    assert main(["--rerun-cells", "2", "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()


@pytest.mark.slow
def test_sweep_cell_hands_the_recording_to_the_episode(tmp_path):
    from experiments.sweep import sweep_cell

    path = tmp_path / "arm.rrd"
    cell = {"goal": "holding", "difficulty": 2, "seed": 0, "variant": "semantic", "arm": "auto",
            "budget": 60.0, "rerun": str(path)}  # fmt: skip
    record = sweep_cell(cell)
    assert record["success"], record["message"]
    rows, steps = read_back(path)
    assert steps["/world/robot/hand"] == set(range(len(record["plan"]) + 1))


def test_headline_records_the_chosen_cells_only(tmp_path):
    import json
    import os
    import subprocess
    from pathlib import Path

    tests = Path(__file__).resolve().parent
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tests.parent), str(tests)]))
    out, rrd = tmp_path / "out", tmp_path / "rrd"
    done = subprocess.run(
        [sys.executable, "-m", "experiments.headline", "--goals", "holding", "--variants",
         "semantic,uniform", "--difficulties", "2", "--seeds", "2", "--out", str(out),
         "--rerun-dir", str(rrd), "--rerun-cells", "holding:2:1", "--no-report",
         "--no-progress", "--workers", "1", "--cell-fn", "runner_cells:rerun_echo_cell"],
        capture_output=True, text=True, timeout=120, env=env, cwd=tests.parent,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    named = {r["key"]: r["rerun_given"] for r in records}
    assert named == {
        "holding|semantic|d2|s0|mujoco": None,
        "holding|uniform|d2|s0|mujoco": None,
        "holding|semantic|d2|s1|mujoco": str(rrd / "holding_semantic_d2_s1_mujoco.rrd"),
        "holding|uniform|d2|s1|mujoco": str(rrd / "holding_uniform_d2_s1_mujoco.rrd"),
    }


def test_depth_points_land_on_the_table_and_the_cube_tops(episode_world):
    import numpy as np

    from experiments.episode_video import project_points

    scene, backend, _ = episode_world
    cam = scene.cameras[0]
    images = backend.render(cam.name, rgb=False, segmentation=False)
    points, pixels = recording.depth_points(cam, images.depth, stride=1)
    assert len(points) > 0.5 * cam.width * cam.height  # the table fills most of the view
    assert np.percentile(points[:, 2], 50) == pytest.approx(scene.table_height, abs=1e-3)
    uv, front = project_points(cam, points[:500])  # back to the pixels they came from
    assert front.all()
    assert np.abs(uv - (pixels[:500, ::-1] + 0.5)).max() < 1e-6
    occ = scene.object("occ0")
    near = np.linalg.norm(points[:, :2] - np.asarray(occ.pos[:2]), axis=1) < 0.01
    assert points[near, 2].max() == pytest.approx(occ.pos[2] + occ.size[2] / 2, abs=2e-3)
